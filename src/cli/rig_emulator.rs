//! `roller-hil rig-emulator LAUNCH.toml`: a separate process playing the
//! shaker rig on the launch file's CAN interface (SocketCAN, or CAN over
//! zenoh). The plant and the frames
//! are `rig::emulator`; this file wires them to the bus threads and a pacer.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;

use roller_hil::can::Frame;
use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::can::inputs::{Decoded, InputDecoder};
use roller_hil::config::launch::parse_launch;
use roller_hil::config::rig::read_file;
use roller_hil::config::shaker::{EMBEDDED_SHAKER, parse_shaker};
use roller_hil::io::bus::RxItem;
use roller_hil::rig::controller::{command_named, command_of};
use roller_hil::rig::emulator::{
    Active, FaultAt, Outgoing, RigPlant, RigTx, ServoClock, Setpoint, SetpointAssembler, parse_fault,
};
use roller_hil::rt::pacing::{OverrunPolicy, Pacer};
use roller_hil::rt::{clock, setup};

use super::{ModelArgs, open_bus};

#[derive(Args, Debug)]
pub struct EmulatorArgs {
    /// Launch file: its `[can]` interface and DBC, `[session]` model and `[shaker_rig]` file.
    pub launch: PathBuf,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Inject a fault: KIND@T with KIND one of heartbeat-stop, crc-corrupt,
    /// counter-freeze, drop, delay-<ms>, nan, out-of-range, bus-off and T in
    /// seconds from the start (repeatable).
    #[arg(long = "fault")]
    pub faults: Vec<String>,
    /// Send a rig command: arm|start|stop|reset@T (repeatable).
    #[arg(long = "command")]
    pub commands: Vec<String>,
    /// `--can-interface` overrides `[can] interface` (`zenoh` or
    /// `zenoh:<bus>` is CAN over zenoh). Over zenoh the emulator connects,
    /// by default, to where the launch file's `[zenoh]` listens plus its
    /// connect endpoints, and listens nowhere; `--zenoh-connect` and
    /// `--zenoh-listen` replace those.
    #[command(flatten)]
    pub transport: super::TransportArgs,
    /// Write what the emulator saw (bridge states, acks, counters) as JSON here.
    #[arg(long)]
    pub status: Option<PathBuf>,
    /// No per-second lines.
    #[arg(long, short)]
    pub quiet: bool,
}

fn parse_command(s: &str) -> Result<(u8, f64)> {
    let (c, t) = s.split_once('@').with_context(|| format!("--command `{s}`: expected arm|start|stop|reset@T"))?;
    let code =
        command_named(c).with_context(|| format!("--command `{s}`: `{c}` is not one of arm, start, stop, reset"))?;
    let at: f64 = t
        .parse()
        .ok()
        .filter(|x: &f64| x.is_finite() && *x >= 0.0)
        .with_context(|| format!("--command `{s}`: `{t}` is not a time in seconds"))?;
    Ok((code, at))
}

/// Indices of one setpoint message's signals.
struct SetpointSlots {
    msg: usize,
    disp: usize,
    vel: usize,
    accel: usize,
    tick: usize,
}

pub fn run(a: EmulatorArgs) -> Result<ExitCode> {
    let launch_text = read_file(&a.launch)?;
    let launch = parse_launch(&a.launch, &launch_text)?;
    let can = launch.can.as_ref().with_context(|| {
        format!("{}: the rig emulator talks CAN; the launch file has no [can] section", a.launch.display())
    })?;
    let iface = a.transport.can_interface.clone().unwrap_or_else(|| can.interface.clone());
    let db = match &can.dbc {
        Some(p) => Database::parse(&p.display().to_string(), &read_file(p)?)?,
        None => Database::parse("dbc/roller_hil.dbc (embedded)", EMBEDDED_DBC)?,
    };
    let rig = match launch.shaker.as_ref().and_then(|s| s.file.as_ref()) {
        Some(p) => parse_shaker(&p.display().to_string(), &read_file(p)?)?,
        None => parse_shaker("rig/shaker-4post.toml (embedded)", EMBEDDED_SHAKER)?,
    };
    let plan: Vec<FaultAt> =
        a.faults.iter().map(|f| parse_fault(f).map_err(anyhow::Error::msg)).collect::<Result<_>>()?;
    let mut commands: Vec<(u8, f64)> = a.commands.iter().map(|c| parse_command(c)).collect::<Result<_>>()?;
    commands.sort_by(|x, y| x.1.total_cmp(&y.1));
    if let Some(d) = a.duration {
        anyhow::ensure!(d > 0.0 && d.is_finite(), "--duration must be positive");
    }
    let (params, _, _) = ModelArgs::of_launch(&launch).load()?;
    let dt_s = 1.0 / launch.rate_hz;
    let mut plant = RigPlant::new(&rig, &params, launch.mount, dt_s);
    let mut rtx = RigTx::new(&db, &rig, dt_s)?;
    let setpoints: Vec<SetpointSlots> = (1..=4)
        .map(|n| {
            let name = format!("RIG_SETPOINT_{n}");
            let k = db.index_of(&name).with_context(|| format!("{}: no message {name}", db.origin))?;
            let m = &db.messages[k];
            let s =
                |sig: &str| m.signal_index(sig).with_context(|| format!("{}: {name} has no signal {sig}", db.origin));
            Ok(SetpointSlots {
                msg: k,
                disp: s(&format!("RigDisp{n}"))?,
                vel: s(&format!("RigVel{n}"))?,
                accel: s(&format!("RigAccel{n}"))?,
                tick: s("SetpointTick")?,
            })
        })
        .collect::<Result<_>>()?;
    let status_msg = db.index_of("BRIDGE_STATUS");
    let ack_msg = db.index_of("RIG_COMMAND_ACK");
    let sig = |k: Option<usize>, name: &str| k.and_then(|k| db.messages[k].signal_index(name));
    let (st_state, st_cause) = (sig(status_msg, "RigCtlState"), sig(status_msg, "RigFaultCause"));
    let (ack_result, ack_cmd, ack_state, ack_seq) =
        (sig(ack_msg, "AckResult"), sig(ack_msg, "AckCommand"), sig(ack_msg, "AckState"), sig(ack_msg, "AckSeq"));

    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop))
        .context("installing the SIGINT handler")?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&stop))
        .context("installing the SIGTERM handler")?;
    // Over zenoh the emulator is the bridge's peer: it connects to where the
    // bridge listens (retrying until it is up, so either may start first).
    let zenoh = match (&launch.zenoh, roller_hil::io::zenoh_bus::bus_name(&iface)) {
        (Some(z), Some(_)) => {
            let mut z = z.clone();
            z.connect = if a.transport.zenoh_connect.is_empty() {
                z.listen.iter().chain(&z.connect).cloned().collect()
            } else {
                a.transport.zenoh_connect.clone()
            };
            z.listen = a.transport.zenoh_listen.clone();
            Some((roller_hil::io::zenoh_io::open(&z)?, roller_hil::io::zenoh_io::prefix(&z)))
        }
        _ => None,
    };
    let bus = open_bus(&iface, zenoh.as_ref().map(|(s, p)| (s, p.as_str())))?;
    // One thread, non-blocking I/O: a receive and a send system call per
    // tick and no thread hand-offs (in the UML test guest a context switch
    // costs more than the whole plant step).
    let mut decoder = InputDecoder::for_node(db.clone(), "RIG");
    let mut rx_items = [RxItem::Error { bus_off: false }; 32];
    let mut outbox: Vec<Frame> = Vec::with_capacity(1024);
    let (mut rx_frames, mut rx_errors, mut tx_frames, mut tx_dropped) = (0u64, 0u64, 0u64, 0u64);
    // No mlockall: paging in the whole binary stalls a small machine (the UML
    // guest froze the bridge for ~100 ms), and the emulator is a test peer.
    let rt = setup::RtSettings {
        fifo_priority: launch.rt.fifo_priority.map(|p| (p - 1).max(1)),
        mlockall: false,
        cpu: None,
    };
    let notes = setup::apply(&rt);
    eprintln!(
        "rig-emulator {}: {} on {iface}, {} actuators at {} Hz, delay {} ms, noise {} m/s² RMS, faults {:?}",
        launch.file.display(),
        rig.name,
        rig.actuators.len(),
        rig.actuators[0].bandwidth_hz,
        rig.emulator.transport_delay_s * 1e3,
        rig.emulator.sensor_noise_m_s2,
        a.faults
    );
    let period_ns = (dt_s * 1e9).round() as u64;
    let start_ns = clock::now_ns() + 10_000_000;
    let mut pacer = Pacer::new(start_ns, period_ns, OverrunPolicy::Skip);
    let max_ticks = a.duration.map(|d| (d / dt_s).round() as u64);
    let mut delayed: VecDeque<Outgoing> = VecDeque::with_capacity(8192);
    let mut next_command = 0;
    let (mut bridge_states, mut acks, mut sent_commands, mut injected) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut last_bridge: Option<(u8, u8)> = None;
    let mut last_active = Active::default();
    let (mut frames_out, mut bus_off_errors, mut queue_full) = (0u64, 0u64, 0u64);
    let mut lateness = roller_hil::rt::stats::Histogram::new(5_000);
    let mut compute = roller_hil::rt::stats::Histogram::new(5_000);
    let mut stalls = Vec::new();
    let mut servo = ServoClock::default();
    let mut last_setpoint_ns: Option<u64> = None;
    let mut tick = 0u64;
    let mut steps = 0u64;
    let mut assembler = SetpointAssembler::default();
    let mut last_m = roller_hil::rig::emulator::Measurement::default();
    while !stop.load(Ordering::Relaxed) && max_ticks.is_none_or(|m| tick < m) {
        let deadline = pacer.deadline_ns();
        clock::sleep_until(deadline);
        let wake = clock::now_ns();
        lateness.record(wake.saturating_sub(deadline));
        // Fault and command times are wall time: skipped ticks must not delay them.
        let t_s = clock::now_ns().saturating_sub(start_ns) as f64 * 1e-9;
        let mut received: Vec<Decoded> = Vec::new();
        loop {
            match bus.recv_batch(Duration::ZERO, &mut rx_items) {
                Ok(n) => {
                    for item in &rx_items[..n] {
                        if let RxItem::Frame(f) = item {
                            rx_frames += 1;
                            if let Ok(d) = decoder.accept(f) {
                                received.push(d);
                            }
                        }
                    }
                    if n < rx_items.len() {
                        break;
                    }
                }
                Err(_) => {
                    rx_errors += 1;
                    break;
                }
            }
        }
        for d in received {
            if let Some((i, s)) = setpoints.iter().enumerate().find(|(_, s)| s.msg == d.message) {
                let v = &d.values;
                if i == 0 {
                    let now = clock::now_ns();
                    if let Some(prev) = last_setpoint_ns
                        && now - prev > 20_000_000
                        && stalls.len() < 40
                    {
                        stalls.push(json!({"t_s": t_s, "setpoint_gap_ms": (now - prev) as f64 * 1e-6, "tick8": v[s.tick] as u8}));
                    }
                    last_setpoint_ns = Some(now);
                }
                assembler.push(
                    i,
                    Setpoint { disp_m: v[s.disp], vel_m_s: v[s.vel], accel_m_s2: v[s.accel], tick8: v[s.tick] as u8 },
                );
            } else if Some(d.message) == status_msg
                && let (Some(si), Some(ci)) = (st_state, st_cause)
            {
                let now = (d.values[si] as u8, d.values[ci] as u8);
                if last_bridge != Some(now) {
                    last_bridge = Some(now);
                    bridge_states.push(json!({"t_s": t_s, "rig_state": now.0, "cause": now.1}));
                }
            } else if Some(d.message) == ack_msg
                && let (Some(r), Some(c), Some(st), Some(sq)) = (ack_result, ack_cmd, ack_state, ack_seq)
            {
                acks.push(json!({"t_s": t_s, "command": command_of(d.values[c] as u8).map(|x| format!("{x:?}").to_lowercase()),
                    "seq": d.values[sq] as u8, "result": d.values[r] as u8, "state": d.values[st] as u8}));
            }
        }
        while let Some(&(code, at)) = commands.get(next_command) {
            if at > t_s {
                break;
            }
            let (f, seq) = rtx.command(code);
            outbox.push(f);
            sent_commands.push(json!({"t_s": t_s, "code": code, "seq": seq}));
            next_command += 1;
        }
        let active = Active::at(&plan, t_s);
        if active != last_active {
            injected.push(json!({"t_s": t_s, "active": format!("{active:?}")}));
            last_active = active;
        }
        let stepped = servo.tick(tick, &mut assembler, |set| {
            if let Some(set) = set {
                for (i, s) in set.into_iter().enumerate() {
                    plant.on_setpoint(i, s);
                }
            }
            last_m = plant.step();
            steps += 1;
        });
        if stepped {
            rtx.frames(tick, &last_m, &active, dt_s, |o| {
                if o.bus_off {
                    if bus.send_bus_off().is_err() {
                        bus_off_errors += 1;
                    }
                } else if o.release_tick <= tick {
                    frames_out += 1;
                    outbox.push(o.frame);
                } else if delayed.len() < delayed.capacity() {
                    delayed.push_back(o);
                } else {
                    queue_full += 1;
                }
            });
        }
        let m = last_m;
        while delayed.front().is_some_and(|o| o.release_tick <= tick) {
            if let Some(o) = delayed.pop_front() {
                frames_out += 1;
                outbox.push(o.frame);
            }
        }
        if !a.quiet && tick.is_multiple_of(launch.rate_hz as u64 * 5) && tick > 0 {
            eprintln!(
                "[{t_s:7.1} s] setpoints received {}  frames sent {frames_out}  floor 3 {:+.3} m/s²  actuator 1 {:+.5} m",
                plant.setpoints_received, m.floor_accel_m_s2[2], m.disp_m[0]
            );
        }
        // Whatever the kernel does not take now goes next tick; a backlog
        // beyond 1024 frames is stale and dropped (counted).
        let mut sent = 0;
        while sent < outbox.len() {
            let (n, r) = bus.send_batch(&outbox[sent..]);
            sent += n;
            tx_frames += n as u64;
            match r {
                Ok(()) => {}
                Err(roller_hil::io::bus::BusError::NoBuffers) => break,
                Err(_) => {
                    tx_dropped += 1;
                    sent += 1;
                }
            }
        }
        outbox.drain(..sent.min(outbox.len()));
        if outbox.len() > 1024 {
            tx_dropped += outbox.len() as u64;
            outbox.clear();
        }
        tick += 1;
        let end = clock::now_ns();
        compute.record(end.saturating_sub(wake));
        if end.saturating_sub(wake) > 10_000_000 && stalls.len() < 20 {
            stalls.push(json!({"t_s": t_s, "compute_ms": end.saturating_sub(wake) as f64 * 1e-6}));
        }
        if wake.saturating_sub(deadline) > 10_000_000 && stalls.len() < 20 {
            stalls.push(json!({"t_s": t_s, "late_ms": wake.saturating_sub(deadline) as f64 * 1e-6}));
        }
        pacer.after_tick(end);
    }
    for (ok, n) in &notes {
        if !ok {
            eprintln!("rt setup: warning: {n}");
        }
    }
    eprintln!(
        "rig-emulator: {tick} ticks ({steps} plant steps), {} setpoints received ({} sets incomplete), {frames_out} frames sent, overruns {} (skipped {}), lateness p50 {:.0} p99 {:.0} max {:.0} µs, compute p99 {:.0} max {:.0} µs, rx rejected {}",
        plant.setpoints_received,
        assembler.incomplete_sets,
        pacer.overruns,
        pacer.skipped_ticks,
        lateness.quantile_us(0.5),
        lateness.quantile_us(0.99),
        lateness.max_us(),
        compute.quantile_us(0.99),
        compute.max_us(),
        decoder.rejected.total()
    );
    if let Some(p) = &a.status {
        let doc = json!({
            "ticks": tick,
            "plant_steps": steps,
            "setpoint_sets_skipped": servo.sets_skipped,
            "setpoint_sets_incomplete": assembler.incomplete_sets,
            "held_steps": servo.held_steps,
            "longest_hold_steps": servo.longest_hold_steps,
            "setpoints_received": plant.setpoints_received,
            "frames_sent": frames_out,
            "tx_backlog_full": queue_full,
            "tx_frames": tx_frames,
            "tx_dropped": tx_dropped,
            "rx_frames": rx_frames,
            "rx_errors": rx_errors,
            "bus_off_send_errors": bus_off_errors,
            "overruns": pacer.overruns,
            "stalls_over_10ms": stalls,
            "faults": a.faults,
            "fault_changes": injected,
            "commands_sent": sent_commands,
            "bridge_states": bridge_states,
            "acks": acks,
            "rx_rejected": decoder.rejected.total(),
        });
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        std::fs::write(p, format!("{doc:#}\n")).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
