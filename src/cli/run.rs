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

use roller_hil::can::Frame;
use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::can::inputs::{Decoded, InputDecoder};
use roller_hil::can::outputs::{BridgeState, OutputEncoder};
use roller_hil::config::launch::parse_launch;
use roller_hil::config::rig::read_file;
use roller_hil::csvout;
use roller_hil::io::bridge::QueueIo;
use roller_hil::io::bus::{self, Bus, BusCounters, LogItem, NullBus};
use roller_hil::model::MountKind;
use roller_hil::rt::runloop::{self, LoopConfig, NoIo, StatusRecord, TickIo, TickRecord};
use roller_hil::rt::setup;
use roller_hil::session::{self, TerrainSource};

use super::{ModelArgs, MountArg};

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
}

fn open_bus(iface: &str) -> Result<Arc<dyn Bus>> {
    if iface == "null" {
        return Ok(Arc::new(NullBus));
    }
    #[cfg(feature = "socketcan")]
    {
        let b = roller_hil::can::socketcan_io::SocketCanBus::open(iface)
            .with_context(|| format!("opening CAN interface {iface} (is it up? `ip link add {iface} type vcan && ip link set {iface} up`)"))?;
        Ok(Arc::new(b))
    }
    #[cfg(not(feature = "socketcan"))]
    anyhow::bail!("CAN interface {iface}: this build has no SocketCAN support (feature `socketcan`)")
}

fn create(path: &PathBuf) -> Result<BufWriter<File>> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    Ok(BufWriter::with_capacity(1 << 20, File::create(path).with_context(|| format!("creating {}", path.display()))?))
}

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let launch = parse_launch(&a.launch, &read_file(&a.launch)?)?;
    let margs = ModelArgs {
        scenario: launch.scenario.clone(),
        mount: match launch.mount {
            MountKind::Rubber => MountArg::Rubber,
            MountKind::Hydraulic => MountArg::Hydraulic,
            MountKind::Pneumatic => MountArg::Pneumatic,
        },
        rig: launch.rig.clone(),
        terrain_classes: None,
    };
    let (params, _, mut scenario) = margs.load()?;
    // The loop rate sets the control tick; the RK4 step never grows.
    let h_s = scenario.dt_tick_s / f64::from(scenario.substeps);
    scenario.dt_tick_s = 1.0 / launch.rate_hz;
    scenario.substeps = (scenario.dt_tick_s / h_s - 1e-9).ceil().max(1.0) as u32;
    let duration_s = a.duration.or(launch.duration_s).unwrap_or(scenario.duration_s);
    anyhow::ensure!(duration_s > 0.0 && duration_s.is_finite(), "--duration must be positive");
    let mut sim = session::build(&params, &scenario, launch.mount, TerrainSource::Synthetic { seed: launch.seed }, duration_s)?;
    let ticks = session::ticks_for(duration_s, scenario.dt_tick_s);

    let stop_loop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop_loop)).context("installing the SIGINT handler")?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&stop_loop)).context("installing the SIGTERM handler")?;
    let stop_io = Arc::new(AtomicBool::new(false));
    let counters = Arc::new(BusCounters::default());
    let records: Arc<ArrayQueue<TickRecord>> = Arc::new(ArrayQueue::new(16_384));
    let statuses: Arc<ArrayQueue<StatusRecord>> = Arc::new(ArrayQueue::new(256));

    // Transport and codec.
    let mut threads = Vec::new();
    let mut rx_handle = None;
    let mut log_handle = None;
    let mut io: Box<dyn TickIo + Send> = Box::new(NoIo);
    let mut bus_name = String::from("none");
    if let Some(can) = &launch.can {
        let db = match &can.dbc {
            Some(p) => Database::parse(&p.display().to_string(), &read_file(p)?)?,
            None => Database::parse("dbc/roller_hil.dbc (embedded)", EMBEDDED_DBC)?,
        };
        let encoder = OutputEncoder::new(&db, &can.send, 1000.0 / launch.rate_hz)?;
        let bus = open_bus(&can.interface)?;
        bus_name = bus.name().to_string();
        let tx: Arc<ArrayQueue<Frame>> = Arc::new(ArrayQueue::new(8_192));
        let rxq: Arc<ArrayQueue<Decoded>> = Arc::new(ArrayQueue::new(1_024));
        let log = match &can.candump_log {
            Some(p) => {
                let q = Arc::new(ArrayQueue::<LogItem>::new(1 << 16));
                let out = create(p)?;
                let (iface, qc, stop) = (can.interface.clone(), Arc::clone(&q), Arc::clone(&stop_io));
                log_handle = Some(std::thread::Builder::new().name("candump".into()).spawn(move || bus::log_thread(iface, qc, out, stop))?);
                Some(q)
            }
            None => None,
        };
        io = Box::new(QueueIo::new(encoder, db.messages.len(), Arc::clone(&tx), Arc::clone(&rxq), Arc::clone(&counters)));
        let (b, q, l, c, s) = (Arc::clone(&bus), Arc::clone(&tx), log.clone(), Arc::clone(&counters), Arc::clone(&stop_io));
        threads.push(std::thread::Builder::new().name("can-tx".into()).spawn(move || bus::tx_thread(b, q, l, c, s))?);
        let (b, l, c, s) = (Arc::clone(&bus), log, Arc::clone(&counters), Arc::clone(&stop_io));
        let decoder = InputDecoder::new(db);
        rx_handle = Some(std::thread::Builder::new().name("can-rx".into()).spawn(move || bus::rx_thread(b, decoder, rxq, l, c, s))?);
    }

    // Recorder: CSV rows and per-second status lines.
    let mut csv = match &launch.csv {
        Some(p) => {
            let mut w = create(p)?;
            writeln!(w, "{}", csvout::header())?;
            Some(w)
        }
        None => None,
    };
    let decimals = csvout::time_decimals(scenario.dt_tick_s);
    let (rq, sq, stop, quiet) = (Arc::clone(&records), Arc::clone(&statuses), Arc::clone(&stop_io), a.quiet);
    let recorder = std::thread::Builder::new().name("recorder".into()).spawn(move || -> std::io::Result<Vec<StatusRecord>> {
        let mut buf = String::with_capacity(512);
        let mut history = Vec::new();
        loop {
            let mut any = false;
            while let Some(r) = rq.pop() {
                any = true;
                if let Some(w) = csv.as_mut() {
                    buf.clear();
                    csvout::push_row(&mut buf, &r.outputs, decimals);
                    w.write_all(buf.as_bytes())?;
                }
            }
            while let Some(s) = sq.pop() {
                any = true;
                if !quiet {
                    eprintln!(
                        "[{:7.1} s] {:<9} ticks {:>7}  lateness p50 {:>5.0} p99 {:>5.0} max {:>6.0} µs  compute p99 {:>5.0} µs  overruns {}  rx rejected {}  io errors {}",
                        s.t_s, s.state.name(), s.ticks, s.lateness_p50_us, s.lateness_p99_us, s.lateness_max_us, s.compute_p99_us, s.overruns, s.rx_rejected, s.io_errors
                    );
                }
                history.push(s);
            }
            if !any {
                if stop.load(std::sync::atomic::Ordering::Relaxed) && rq.is_empty() && sq.is_empty() {
                    if let Some(w) = csv.as_mut() {
                        w.flush()?;
                    }
                    return Ok(history);
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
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
    };
    let rt = launch.rt;
    let (rq, sq, st) = (Arc::clone(&records), Arc::clone(&statuses), Arc::clone(&stop_loop));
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
        let report = runloop::run(&mut sim, &cfg, io.as_mut(), Some(&rq), Some(&sq), &st);
        (report, notes)
    })?;
    let (report, notes) = looper.join().map_err(|_| anyhow::anyhow!("the loop thread panicked"))?;
    // Let the TX thread drain the final status frames before stopping it.
    std::thread::sleep(std::time::Duration::from_millis(50));
    stop_io.store(true, std::sync::atomic::Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    let decoder = rx_handle.and_then(|h| h.join().ok());
    let logged = match log_handle.map(|h| h.join()) {
        Some(Ok(Ok(n))) => Some(n),
        Some(Ok(Err(e))) => {
            eprintln!("roller-hil: candump log: {e}");
            None
        }
        _ => None,
    };
    let history = recorder.join().map_err(|_| anyhow::anyhow!("the recorder thread panicked"))?.context("writing the CSV record")?;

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
            "rt_setup": notes.iter().map(|(ok, n)| json!({"granted": ok, "note": n})).collect::<Vec<_>>(),
            "status_history": history.iter().map(|s| json!({"t_s": s.t_s, "state": s.state.name(), "ticks": s.ticks, "overruns": s.overruns,
                "lateness_p99_us": s.lateness_p99_us, "compute_p99_us": s.compute_p99_us, "rx_rejected": s.rx_rejected, "io_errors": s.io_errors})).collect::<Vec<_>>(),
        });
        let mut w = create(p)?;
        writeln!(w, "{doc:#}")?;
        w.flush()?;
    }
    Ok(match report.state {
        BridgeState::SafeStop => ExitCode::from(3),
        _ => ExitCode::SUCCESS,
    })
}
