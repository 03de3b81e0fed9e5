//! `roller-hil run LAUNCH.toml`: the real-time session. This is the one
//! place where the loop, the bus threads, the recorders and the transport
//! are wired together.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use clap::Args;
use crossbeam::queue::ArrayQueue;
use serde_json::json;

use roller_hil::analysis::kinematics::FloorKinematics;
use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::can::inputs::{Decoded, InputDecoder};
use roller_hil::can::outputs::{BridgeState, OutputEncoder};
use roller_hil::config::launch::{ZenohSettings, parse_launch};
use roller_hil::config::rig::read_file;
use roller_hil::config::shaker::{EMBEDDED_SHAKER, parse_shaker};
use roller_hil::csvout;
use roller_hil::io::bridge::{QueueIo, ZenohCommand};
use roller_hil::io::bus::{self, BusCounters, LogItem};
use roller_hil::io::mcap_rec::Recorder;
use roller_hil::io::zenoh_io::{self, MeasuredSample, RigZenoh, ZenohCounters};
use roller_hil::model::dynamics::Geometry;
use roller_hil::record::Record;
use roller_hil::rig::controller::AckOut;
use roller_hil::rig::link::RigLink;
use roller_hil::rig::monitor::RigMonitor;
use roller_hil::rig::state::RigState;
use roller_hil::rt::runloop::{self, LoopConfig, NoIo, StatusRecord, TickIo, TickRecord};
use roller_hil::rt::setup;
use roller_hil::session::{self, TerrainSource};

use super::{ModelArgs, TransportArgs, open_bus};

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Launch file (see launch/*.toml and the README's launch-file reference).
    pub launch: PathBuf,
    /// Run for this many seconds (overrides the launch file).
    #[arg(long)]
    pub duration: Option<f64>,
    /// No per-second status lines.
    #[arg(long, short)]
    pub quiet: bool,
    /// Record everything to this MCAP file (overrides `[outputs] mcap`).
    #[arg(long)]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub transport: TransportArgs,
    /// Feed the measured inputs recorded in this MCAP at their ticks (a replay of a run).
    #[arg(long)]
    pub inputs: Option<PathBuf>,
    /// Faster than real time: ticks back to back, no pacing.
    #[arg(long)]
    pub fast: bool,
    /// Arm and start the shaker rig on its first valid heartbeat (as `[shaker_rig] auto_start = true`).
    #[arg(long)]
    pub auto_start: bool,
}

/// Recorder files are written in 64 KiB pieces: on a kernel without
/// preemption (the UML test guest) one large write holds the CPU long
/// enough to stall the loop (1 MiB writes stalled it by ~55 ms there).
/// What the recorder thread hands back: the status history, candump
/// lines written, MCAP messages written, and the rig monitor.
type RecorderResult = (Vec<StatusRecord>, u64, Option<u64>, Option<RigMonitor>);

fn create(path: &PathBuf) -> Result<BufWriter<File>> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    Ok(BufWriter::with_capacity(64 << 10, File::create(path).with_context(|| format!("creating {}", path.display()))?))
}

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let launch_text = read_file(&a.launch)?;
    let mut launch = parse_launch(&a.launch, &launch_text)?;
    if let Some(p) = &a.record {
        launch.mcap = Some(p.clone());
    }
    if let Some(i) = &a.transport.can_interface {
        match launch.can.as_mut() {
            Some(c) => c.interface = i.clone(),
            None => anyhow::bail!("--can-interface {i}: the launch file has no [can] section saying what to send"),
        }
    }
    if !a.transport.zenoh_listen.is_empty() || !a.transport.zenoh_connect.is_empty() {
        let z = launch.zenoh.get_or_insert_with(|| ZenohSettings {
            mode: "peer".into(),
            listen: Vec::new(),
            connect: Vec::new(),
            rig_id: "rig1".into(),
            binary: false,
            tls_root_ca: None,
            tls_listen_certificate: None,
            tls_listen_private_key: None,
        });
        if !a.transport.zenoh_listen.is_empty() {
            z.listen = a.transport.zenoh_listen.clone();
        }
        if !a.transport.zenoh_connect.is_empty() {
            z.connect = a.transport.zenoh_connect.clone();
        }
    }
    let margs = ModelArgs::of_launch(&launch);
    let (params, _, mut scenario) = margs.load()?;
    // The loop rate sets the control tick; the RK4 step never grows.
    let h_s = scenario.dt_tick_s / f64::from(scenario.substeps);
    scenario.dt_tick_s = 1.0 / launch.rate_hz;
    scenario.substeps = (scenario.dt_tick_s / h_s - 1e-9).ceil().max(1.0) as u32;
    let duration_s = a.duration.or(launch.duration_s).unwrap_or(scenario.duration_s);
    anyhow::ensure!(duration_s > 0.0 && duration_s.is_finite(), "--duration must be positive");
    let mut sim =
        session::build(&params, &scenario, launch.mount, TerrainSource::Synthetic { seed: launch.seed }, duration_s)?;
    let ticks = session::ticks_for(duration_s, scenario.dt_tick_s);

    let stop_loop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop_loop))
        .context("installing the SIGINT handler")?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&stop_loop))
        .context("installing the SIGTERM handler")?;
    let stop_io = Arc::new(AtomicBool::new(false));
    let counters = Arc::new(BusCounters::default());
    // The loop's rings: records and statuses to the recorder (and records to
    // zenoh), each a wait-free SPSC ring with the loop as its producer.
    let (records_tx, mut rq) = rtrb::RingBuffer::<TickRecord>::new(16_384);
    let (mut statuses_tx, mut sq) = rtrb::RingBuffer::<StatusRecord>::new(256);

    // Transport and codec.
    let mut threads = Vec::new();
    let mut rx_handle = None;
    let mut bus_name = String::from("none");
    let log: Arc<ArrayQueue<LogItem>> = Arc::new(ArrayQueue::new(1 << 16));
    let want_log = launch.mcap.is_some() || launch.can.as_ref().is_some_and(|c| c.candump_log.is_some());
    let db = match launch.can.as_ref().and_then(|c| c.dbc.as_ref()) {
        Some(p) => Database::parse(&p.display().to_string(), &read_file(p)?)?,
        None => Database::parse("dbc/roller_hil.dbc (embedded)", EMBEDDED_DBC)?,
    };
    let send: Vec<String> = launch.can.as_ref().map(|c| c.send.clone()).unwrap_or_default();
    let encoder = OutputEncoder::new(&db, &send, 1000.0 / launch.rate_hz)?;
    let (tx, tx_rx) = bus::tx_ring(8_192);
    let (rx_producer, rx_consumer) = rtrb::RingBuffer::<Decoded>::new(1_024);
    let kin = FloorKinematics::new(Geometry::new(&params).floor_sensors()).context("floor sensor layout of the rig")?;
    let sends_setpoints = encoder.sends_setpoints();
    let mut qio = QueueIo::new(encoder, &db, tx, rx_consumer, Arc::clone(&counters), kin, 50);
    let shaker = match &launch.shaker {
        Some(s) => Some(match &s.file {
            Some(p) => parse_shaker(&p.display().to_string(), &read_file(p)?)?,
            None => parse_shaker("rig/shaker-4post.toml (embedded)", EMBEDDED_SHAKER)?,
        }),
        None => None,
    };
    anyhow::ensure!(
        !sends_setpoints || shaker.is_some(),
        "{}: [can] send lists RIG_SETPOINT messages but there is no [shaker_rig] section: setpoints only come from the rig controller (limits, fades, watchdogs)",
        a.launch.display()
    );
    if let Some(rig) = &shaker {
        let auto = a.auto_start || launch.shaker.as_ref().is_some_and(|s| s.auto_start);
        let link = RigLink::new(&db, rig, &Geometry::new(&params).floor_sensors(), scenario.dt_tick_s, auto)?;
        qio = qio.with_rig(link);
        eprintln!(
            "shaker rig {} ({}): {:?} setpoints, fade {} s, fault ramp {} s, heartbeat timeout {} s{}",
            rig.name,
            rig.file,
            rig.setpoint_mode,
            rig.fade_s,
            rig.fault_ramp_s,
            rig.heartbeat_timeout_s,
            if auto { ", auto start" } else { "" }
        );
    }
    // One zenoh session serves the publisher thread and a CAN-over-zenoh bus.
    let zsession = match &launch.zenoh {
        Some(z) => Some((zenoh_io::open(z)?, zenoh_io::prefix(z))),
        None => None,
    };
    if let Some(can) = &launch.can {
        let bus = open_bus(&can.interface, zsession.as_ref().map(|(s, p)| (s, p.as_str())))?;
        bus_name = bus.name().to_string();
        let (b, q, l, c, s) =
            (Arc::clone(&bus), tx_rx, want_log.then(|| Arc::clone(&log)), Arc::clone(&counters), Arc::clone(&stop_io));
        // The wire period is only as steady as the TX thread: with a
        // real-time loop it runs real-time too, just below the loop.
        let tx_rt = setup::RtSettings {
            fifo_priority: launch.rt.fifo_priority.map(|p| (p - 5).max(1)),
            mlockall: false,
            cpu: None,
        };
        threads.push(std::thread::Builder::new().name("can-tx".into()).spawn(move || {
            for (ok, note) in setup::apply(&tx_rt) {
                if !ok {
                    eprintln!("can-tx: {note}");
                }
            }
            bus::tx_thread(b, q, l, c, s)
        })?);
        let (b, l, c, s) =
            (Arc::clone(&bus), want_log.then(|| Arc::clone(&log)), Arc::clone(&counters), Arc::clone(&stop_io));
        let decoder = InputDecoder::new(db.clone());
        let rq = rx_producer;
        // Real-time too: inputs (a rig's heartbeat and feedback) must not
        // starve behind ordinary threads when the CPU is busy.
        let rx_rt = setup::RtSettings {
            fifo_priority: launch.rt.fifo_priority.map(|p| (p - 8).max(1)),
            mlockall: false,
            cpu: None,
        };
        rx_handle = Some(std::thread::Builder::new().name("can-rx".into()).spawn(move || {
            for (ok, note) in setup::apply(&rx_rt) {
                if !ok {
                    eprintln!("can-rx: {note}");
                }
            }
            bus::rx_thread(b, decoder, rq, l, c, s)
        })?);
    }

    // Zenoh, on its own thread, fed by its own queues.
    let mut zticks_tx = None;
    let zstatus: Arc<ArrayQueue<StatusRecord>> = Arc::new(ArrayQueue::new(256));
    let zcounters = Arc::new(ZenohCounters::default());
    let zdocs: Arc<ArrayQueue<(&'static str, String)>> = Arc::new(ArrayQueue::new(64));
    let mut zenoh_handle = None;
    if let (Some(z), Some((session, _))) = (&launch.zenoh, zsession) {
        let (ingest, ingest_rx) = rtrb::RingBuffer::<MeasuredSample>::new(1_024);
        qio = qio.with_zenoh_ingest(ingest_rx);
        let rz = if shaker.is_some() {
            let (commands, commands_rx) = rtrb::RingBuffer::<ZenohCommand>::new(64);
            let (acks_tx, acks) = rtrb::RingBuffer::<AckOut>::new(64);
            qio = qio.with_zenoh_commands(commands_rx, acks_tx);
            Some(RigZenoh { commands, acks, docs: Arc::clone(&zdocs) })
        } else {
            None
        };
        let (zt, t) = rtrb::RingBuffer::<TickRecord>::new(16_384);
        zticks_tx = Some(zt);
        let (z, st, c, s) = (z.clone(), Arc::clone(&zstatus), Arc::clone(&zcounters), Arc::clone(&stop_io));
        zenoh_handle = Some(
            std::thread::Builder::new()
                .name("zenoh".into())
                .spawn(move || zenoh_io::run(session, z, t, st, ingest, c, s, rz))?,
        );
    }
    if let Some(p) = &a.inputs {
        match roller_hil::io::mcap_rec::read_replay(p, &db)? {
            // Everything the loop consumed, with its slots and health: the
            // session is reproduced exactly, rig included.
            Some(r) => {
                eprintln!(
                    "replaying {} recorded inputs over {} rig ticks from {}",
                    r.inputs.len(),
                    r.ticks.len(),
                    p.display()
                );
                qio = qio.with_replay(r);
            }
            // An older recording: its measured samples only.
            None => {
                let inputs = roller_hil::io::mcap_rec::read_ingest(p)?;
                eprintln!("replaying {} recorded input samples from {}", inputs.len(), p.display());
                qio = qio.with_scheduled_inputs(inputs);
            }
        }
    }
    // The loop's input log, for an exact replay of this recording.
    let mut input_log = None;
    if launch.mcap.is_some() {
        let (tx, rx) = rtrb::RingBuffer::<roller_hil::io::bridge::LoggedInput>::new(16_384);
        qio = qio.with_input_log(tx);
        input_log = Some(rx);
    }
    let message_names: Vec<String> = db.messages.iter().map(|m| m.name.clone()).collect();
    let message_signals: Vec<usize> = db.messages.iter().map(|m| m.signals.len()).collect();
    let mut io: Box<dyn TickIo + Send> = if launch.can.is_some() || launch.zenoh.is_some() || a.inputs.is_some() {
        Box::new(qio)
    } else {
        Box::new(NoIo)
    };

    // Recorder: CSV rows, MCAP, candump lines and per-second status lines.
    let mut csv = match &launch.csv {
        Some(p) => {
            let mut w = create(p)?;
            writeln!(w, "{}", csvout::header())?;
            Some(w)
        }
        None => None,
    };
    let mut candump_out = match launch.can.as_ref().and_then(|c| c.candump_log.as_ref()) {
        Some(p) => Some(create(p)?),
        None => None,
    };
    let rig_text = match &launch.rig {
        Some(p) => read_file(p)?,
        None => roller_hil::config::rig::EMBEDDED_RIG.to_string(),
    };
    let mut mcap = match &launch.mcap {
        Some(p) => Some(Recorder::create(
            p,
            &[
                ("launch.toml", launch_text.as_bytes(), "application/toml"),
                ("rig.toml", rig_text.as_bytes(), "application/toml"),
                ("roller_hil.dbc", EMBEDDED_DBC.as_bytes(), "text/plain"),
            ],
        )?),
        None => None,
    };
    let decimals = csvout::time_decimals(scenario.dt_tick_s);
    let iface = bus_name.clone();
    let forward_status = launch.zenoh.is_some().then(|| Arc::clone(&zstatus));
    let (lq, stop, quiet) = (Arc::clone(&log), Arc::clone(&stop_io), a.quiet);
    let bar = (!a.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr())).then(|| {
        let b = indicatif::ProgressBar::new(ticks);
        b.set_style(
            indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {percent}% {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let rate_hz = launch.rate_hz;
    let mut live = shaker.as_ref().map(|_| RigMonitor::new(rate_hz));
    let live_docs = launch.zenoh.is_some().then(|| Arc::clone(&zdocs));
    let recorder = std::thread::Builder::new().name("recorder".into()).spawn(move || -> Result<RecorderResult> {
        let mut buf = String::with_capacity(512);
        let mut history = Vec::new();
        let mut lines = 0u64;
        loop {
            let mut any = false;
            while let Ok(r) = rq.pop() {
                any = true;
                if let Some(l) = live.as_mut()
                    && let Some(doc) = l.push(&r)
                {
                    if let Some(m) = mcap.as_mut() {
                        m.live(&doc, r.outputs.t_s)?;
                    }
                    if let Some(q) = &live_docs {
                        let _ = q.force_push(("compare/live", doc));
                    }
                }
                if let Some(w) = csv.as_mut() {
                    buf.clear();
                    csvout::push_row(&mut buf, &r.outputs, decimals);
                    w.write_all(buf.as_bytes())?;
                }
                if let Some(m) = mcap.as_mut() {
                    m.tick(&r)?;
                }
            }
            if let (Some(q), Some(m)) = (input_log.as_mut(), mcap.as_mut()) {
                while let Ok(li) = q.pop() {
                    any = true;
                    m.input(&li, &message_names, &message_signals, li.tick as f64 / rate_hz)?;
                }
            }
            while let Some(item) = lq.pop() {
                any = true;
                if let Some(w) = candump_out.as_mut() {
                    buf.clear();
                    bus::candump_line(&mut buf, &iface, &item);
                    w.write_all(buf.as_bytes())?;
                    lines += 1;
                }
                if let Some(m) = mcap.as_mut() {
                    m.can(&item)?;
                }
            }
            while let Ok(s) = sq.pop() {
                any = true;
                if let Some(b) = &bar {
                    b.set_position(s.ticks);
                    b.set_message(format!(
                        "{} lateness p99 {:.0} µs, compute p99 {:.0} µs, overruns {}, rx rejected {}",
                        s.state.name(),
                        s.lateness_p99_us,
                        s.compute_p99_us,
                        s.overruns,
                        s.rx_rejected
                    ));
                } else if !quiet {
                    eprintln!(
                        "[{:7.1} s] {:<9} ticks {:>7}  lateness p50 {:>5.0} p99 {:>5.0} max {:>6.0} µs  compute p99 {:>5.0} µs  overruns {}  rx rejected {}  io errors {}",
                        s.t_s, s.state.name(), s.ticks, s.lateness_p50_us, s.lateness_p99_us, s.lateness_max_us, s.compute_p99_us, s.overruns, s.rx_rejected, s.io_errors
                    );
                }
                if let Some(m) = mcap.as_mut() {
                    m.stats(&s)?;
                }
                if let Some(z) = &forward_status {
                    let _ = z.force_push(s);
                }
                history.push(s);
            }
            if !any {
                if stop.load(std::sync::atomic::Ordering::Relaxed) && rq.is_empty() && sq.is_empty() && lq.is_empty() && input_log.as_ref().is_none_or(|q| q.is_empty()) {
                    if let Some(w) = csv.as_mut() {
                        w.flush()?;
                    }
                    if let Some(w) = candump_out.as_mut() {
                        w.flush()?;
                    }
                    if let Some(b) = &bar {
                        b.finish_and_clear();
                    }
                    let recorded = match mcap.take() {
                        Some(m) => Some(m.finish()?),
                        None => None,
                    };
                    return Ok((history, lines, recorded, live));
                }
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
        }
    })?;

    // The loop thread.
    let cfg = LoopConfig {
        period_ns: (1e9 / launch.rate_hz).round() as u64,
        policy: launch.policy,
        max_ticks: Some(ticks),
        status_every_ticks: launch.rate_hz.round() as u64,
        start_delay_ns: 20_000_000,
        fast: a.fast,
    };
    let rt = launch.rt;
    let st = Arc::clone(&stop_loop);
    eprintln!(
        "run {}: {} / {} at {} Hz ({} substeps), {duration_s} s, bus {bus_name}, overrun policy {:?}",
        launch.file.display(),
        scenario.name,
        launch.mount.name(),
        launch.rate_hz,
        scenario.substeps,
        launch.policy
    );
    let looper = std::thread::Builder::new().name("rt-loop".into()).spawn(move || {
        let notes = setup::apply(&rt);
        let mut rings: Vec<rtrb::Producer<TickRecord>> = std::iter::once(records_tx).chain(zticks_tx).collect();
        let report = runloop::run(&mut sim, &cfg, io.as_mut(), &mut rings, Some(&mut statuses_tx), &st);
        (report, notes, io.rig())
    })?;
    let (report, notes, rig_last) = looper.join().map_err(|_| anyhow::anyhow!("the loop thread panicked"))?;
    // Let the TX thread drain the final status frames before stopping it.
    std::thread::sleep(std::time::Duration::from_millis(50));
    stop_io.store(true, std::sync::atomic::Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    let decoder = rx_handle.and_then(|h| h.join().ok());
    if let Some(h) = zenoh_handle {
        match h.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => eprintln!("roller-hil: {e}"),
            Err(_) => eprintln!("roller-hil: the zenoh thread panicked"),
        }
    }
    let (history, lines, recorded, live) =
        recorder.join().map_err(|_| anyhow::anyhow!("the recorder thread panicked"))?.context("recording")?;
    let logged = launch.can.as_ref().and_then(|c| c.candump_log.as_ref()).map(|_| lines);
    if let (Some(p), Some(n)) = (&launch.mcap, recorded) {
        let drops = report.dropped_records + counters.log_dropped.load(std::sync::atomic::Ordering::Relaxed);
        eprintln!("recorded {n} messages to {} ({} dropped)", p.display(), drops);
    }

    for (ok, n) in &notes {
        eprintln!("rt setup: {}{n}", if *ok { "" } else { "warning: " });
    }
    let lat = &report.lateness;
    let comp = &report.compute;
    eprintln!(
        "{}: {} ticks in {:.2} s; lateness p50 {:.0} µs p99 {:.0} µs max {:.0} µs; compute p99 {:.0} µs max {:.0} µs; overruns {} (skipped {}); records dropped {}",
        report.state.name(),
        report.ticks,
        report.wall_s,
        lat.quantile_us(0.5),
        lat.quantile_us(0.99),
        lat.max_us(),
        comp.quantile_us(0.99),
        comp.max_us(),
        report.overruns,
        report.skipped_ticks,
        report.dropped_records
    );
    if let Some(f) = &report.fault {
        eprintln!("model fault: {f}");
    }
    let bus_json = counters.to_json();
    if launch.can.is_some() {
        eprintln!("bus {bus_name}: {bus_json}");
    }
    let clipped: Vec<String> = roller_hil::io::bus::FULL_SCALE_CHANNELS
        .iter()
        .zip(&counters.full_scale_samples)
        .filter_map(|(n, a)| {
            let k = a.load(std::sync::atomic::Ordering::Relaxed);
            (k > 0).then(|| format!("{n} {k}"))
        })
        .collect();
    if !clipped.is_empty() {
        eprintln!(
            "warning: measured samples at full scale (a saturated accelerometer: RMS and PSD there read low): {}",
            clipped.join(", ")
        );
    }
    if let Some(p) = &launch.status {
        let doc = json!({
            "state": report.state.name(),
            "ticks": report.ticks,
            "wall_s": report.wall_s,
            "rate_hz": launch.rate_hz,
            "overruns": report.overruns,
            "skipped_ticks": report.skipped_ticks,
            "dropped_records": report.dropped_records,
            "model_fault": report.fault.map(|f| f.to_string()),
            "lateness_us": {"p50": lat.quantile_us(0.5), "p99": lat.quantile_us(0.99), "max": lat.max_us(), "mean": lat.mean_us(),
                            "histogram": lat.bins().map(|(edge, n)| json!([edge, n])).collect::<Vec<_>>()},
            "compute_us": {"p50": comp.quantile_us(0.5), "p99": comp.quantile_us(0.99), "max": comp.max_us(), "mean": comp.mean_us()},
            "bus": bus_json,
            "zenoh": launch.zenoh.as_ref().map(|_| zcounters.to_json()),
            "mcap_messages": recorded,
            "rx_lost_frames": decoder.as_ref().map(|d| d.lost_frames()),
            "inputs": decoder.as_ref().map(|d| {
                let db = d.database();
                let mut m = serde_json::Map::new();
                for (k, last) in d.last.iter().enumerate() {
                    if let Some(dec) = last {
                        let msg = &db.messages[k];
                        let vals: serde_json::Map<String, serde_json::Value> =
                            msg.signals.iter().zip(dec.values.iter()).map(|(s, v)| (s.name.clone(), json!(v))).collect();
                        m.insert(msg.name.clone(), json!({"counter": dec.counter, "values": vals}));
                    }
                }
                m
            }),
            "candump_lines": logged,
            "rig": rig_last.map(|g| {
                let m = live.as_ref();
                json!({
                    "state": g.state.name(),
                    "cause": g.cause.map(|c| c.name()),
                    "limited_steps": g.limited_steps,
                    "fault_tick": m.and_then(|m| m.fault_tick),
                    "fault_to_neutral_s": m.and_then(|m| m.fault_to_neutral_s()),
                    "history": m.map(|m| m.changes.iter().map(|c| json!({"tick": c.tick, "state": c.state.name(), "cause": c.cause.map(|x| x.name())})).collect::<Vec<_>>()),
                    "live": m.map(|m| m.to_json(report.ticks as f64 * scenario.dt_tick_s)),
                })
            }),
            "rt_setup": notes.iter().map(|(ok, n)| json!({"granted": ok, "note": n})).collect::<Vec<_>>(),
            "status_history": history.iter().map(|s| json!({"t_s": s.t_s, "state": s.state.name(), "ticks": s.ticks, "overruns": s.overruns,
                "lateness_p99_us": s.lateness_p99_us, "compute_p99_us": s.compute_p99_us, "rx_rejected": s.rx_rejected, "io_errors": s.io_errors})).collect::<Vec<_>>(),
        });
        let mut w = create(p)?;
        writeln!(w, "{doc:#}")?;
        w.flush()?;
    }
    if let Some(csv) = &launch.csv {
        iso_summary(csv, &params, report.ticks as f64 * scenario.dt_tick_s);
    }
    let rig_faulted = rig_last.is_some_and(|g| g.state == RigState::Fault);
    if let (Some(g), Some(m)) = (rig_last, live.as_ref()) {
        rig_summary(&g, m, launch.shaker.as_ref().and_then(|s| s.report.as_deref()), &params, scenario.dt_tick_s);
    }
    if let Some(p) = &launch.mcap {
        eprintln!(
            "recording: {} (open it in Foxglove or with `mcap`; replay it with `roller-hil replay`)",
            p.display()
        );
    }
    Ok(match report.state {
        BridgeState::SafeStop => ExitCode::from(3),
        _ if rig_faulted => ExitCode::from(4),
        _ => ExitCode::SUCCESS,
    })
}

/// The rig's end of a session: state history, fault-to-neutral time, the
/// live comparison and the compare report. Reported, not returned: the run
/// itself is over.
fn rig_summary(
    g: &roller_hil::rig::controller::RigTick,
    m: &RigMonitor,
    report_dir: Option<&std::path::Path>,
    params: &roller_hil::model::Params,
    dt_s: f64,
) {
    let history: Vec<String> = m
        .changes
        .iter()
        .map(|c| {
            format!(
                "{}{} @ {:.3} s",
                c.state.name(),
                c.cause.map(|x| format!(" ({})", x.name())).unwrap_or_default(),
                c.tick as f64 * dt_s
            )
        })
        .collect();
    eprintln!("shaker rig: {}; setpoint steps limited {}", history.join(" → "), g.limited_steps);
    if let Some(s) = m.fault_to_neutral_s() {
        eprintln!("shaker rig: FAULT ({}) to neutral in {:.3} s", g.cause.map(|c| c.name()).unwrap_or("?"), s);
        if let Some((arrival, echo)) = g.fault_feedback_ages {
            eprintln!(
                "shaker rig: at the fault, oldest feedback arrived {arrival} ticks ago; floor frames echoed a setpoint {echo} ticks old"
            );
        }
    }
    let live = m.summary();
    if live.samples > 0 {
        eprintln!("live comparison over {:.1} s at full gain (measured vs simulated weighted RMS):", live.window_s);
        for s in &live.signals {
            eprintln!(
                "  {:<24} {} {:.4} vs {:.4} ({:+.2} %)",
                s.name,
                s.weighting.name(),
                s.measured_weighted_rms,
                s.simulated_weighted_rms,
                s.deviation_pct
            );
        }
        if m.gaps.count > 0 {
            eprintln!(
                "  warning: the setpoint stream had {} gap(s) while running (longest {:.0} ms): the rig held through them and the lightly damped cab rang afterwards, so the comparison includes that disturbance",
                m.gaps.count, m.gaps.longest_ms
            );
        }
    }
    let (Some(dir), Some((meas, sim))) = (report_dir, m.records()) else { return };
    let window_s = meas.t_s.len() as f64 * dt_s;
    if window_s < 2.0 {
        return eprintln!("compare report skipped: only {window_s:.1} s at full gain (needs 2 s)");
    }
    // The ride band: above 20 Hz the sensor noise floor is all a rig shows.
    let peaks = roller_hil::analysis::peaks::PeakOptions { f_max_hz: 20.0, ..Default::default() };
    let opt = end_of_run_options(params, 0.0, (window_s / 2.0).clamp(1.0, 10.0), peaks);
    let tol = roller_hil::analysis::compare::Tolerances::default();
    match super::analyze::compare_and_report(&meas, "rig (measured)", &sim, "model (simulated)", &opt, &tol, None, dir)
    {
        Ok(c) => eprintln!(
            "compare report ({}): {}",
            if c.pass() { "PASS" } else { "FAIL" },
            dir.join("index.html").display()
        ),
        Err(e) => eprintln!("compare report not written: {e:#}"),
    }
}

/// Analysis settings of the end-of-run summaries: pair kinematics on the
/// rig's floor sensors, default weightings, MTVV over 1 s.
fn end_of_run_options(
    params: &roller_hil::model::Params,
    skip_s: f64,
    segment_s: f64,
    peaks: roller_hil::analysis::peaks::PeakOptions,
) -> roller_hil::analysis::record::AnalyzeOptions {
    use roller_hil::analysis::record as ra;
    ra::AnalyzeOptions {
        skip_s,
        duration_s: None,
        segment_s,
        weighting_overrides: Vec::new(),
        kinematics: ra::Kinematics::Pairs,
        sensors: Geometry::new(params).floor_sensors(),
        peaks,
        mtvv_tau_s: 1.0,
    }
}

/// The ISO 2631-1 summary of a finished run, and PSD plots beside its CSV.
/// Reported, not returned: the run itself has already succeeded.
fn iso_summary(csv: &std::path::Path, params: &roller_hil::model::Params, duration_s: f64) {
    use roller_hil::analysis::record as ra;
    let text = match read_file(csv) {
        Ok(t) => t,
        Err(e) => return eprintln!("ISO summary skipped: {e}"),
    };
    let rec = match Record::from_csv(&csv.display().to_string(), &text) {
        Ok(r) => r,
        Err(e) => return eprintln!("ISO summary skipped: {e}"),
    };
    let skip = (duration_s / 4.0).min(5.0);
    let opt = end_of_run_options(params, skip, ((duration_s - skip) / 2.0).clamp(0.5, 10.0), Default::default());
    let an = match ra::analyze(&rec, &opt) {
        Ok(a) => a,
        Err(e) => return eprintln!("ISO summary skipped: {e}"),
    };
    eprintln!("ISO 2631-1 summary ({:.1}–{:.1} s):", an.window_s.0, an.window_s.1);
    let stem = csv.with_extension("");
    for name in ["seat_accel_m_s2", "cab_pitch_accel_rad_s2", "cab_roll_accel_rad_s2"] {
        let Some(s) = an.signal(name) else { continue };
        let band = s.band_max.map(|b| format!("{:.3e} @ {:.2} Hz", b.psd, b.f_hz)).unwrap_or_default();
        eprintln!(
            "  {name:<24} {} a_w {:.4}  VDV {:.4}  MTVV {:.4}  max PSD 0.79–2.6 Hz {band}",
            s.weighting.name(),
            s.weighted_rms,
            s.vdv,
            s.mtvv
        );
        let plot = roller_hil::report::plot::PsdPlot {
            title: name.to_string(),
            y_label: roller_hil::report::compare::psd_unit(name).into(),
            curves: vec![roller_hil::report::plot::Curve {
                label: format!("a_w = {:.4}", s.weighted_rms),
                f_hz: &s.psd.f,
                value: &s.psd.value,
                color: roller_hil::report::plot::PALETTE[0],
            }],
            f_range_hz: (0.5, 80.0),
            band_hz: Some(roller_hil::analysis::metrics::PAPER_BAND_HZ),
        };
        let path = std::path::PathBuf::from(format!("{}-{name}.png", stem.display()));
        match roller_hil::report::plot::png(&plot, (900, 520), &path) {
            Ok(()) => eprintln!("  plot: {}", path.display()),
            Err(e) => eprintln!("  plot not written: {e}"),
        }
    }
}
