//! Loop benchmark: wake-up lateness of the 1 kHz loop (p50, p99, max) over
//! 60 s on the host, next to cyclictest run in the same session with the same
//! priority; tick compute time including the codec and queue pushes; and the
//! codec's cost per frame. Writes `benches/results/loop.json`.
//!
//! `cargo bench --bench loop` (root, or CAP_SYS_NICE, for SCHED_FIFO).
//! `ROLLER_BENCH_SECONDS` shortens the runs.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::can::inputs::InputDecoder;
use roller_hil::can::outputs::{LoopStatus, OutputEncoder};
use roller_hil::config::rig;
use roller_hil::io::bridge::QueueIo;
use roller_hil::io::bus::{self, BusCounters, NullBus};
use roller_hil::model::{MountKind, TickOutputs};
use roller_hil::rt::pacing::OverrunPolicy;
use roller_hil::rt::runloop::{self, LoopConfig};
use roller_hil::rt::setup::{self, RtSettings};
use roller_hil::session::{self, TerrainSource};

const PRIORITY: i32 = 80;
/// The spinning run's `spin_ns`.
const SPIN_NS: u64 = 50_000;
/// The third run's `spin_ns`: the loop and its TX thread spin through half
/// of each 1 ms period, the most `[loop] spin_us` allows, as a rig PC with
/// a core of its own per thread could afford.
const POLL_NS: u64 = 500_000;
/// Value vectors the codec timing cycles through.
const VALUE_SETS: usize = 64;

/// What a loop run steps and writes: the whole tick, or one of its two
/// halves, so that the compute splits into the model's share and the
/// codec's and queues' share measured the same way.
#[derive(Clone, Copy, PartialEq)]
enum Part {
    /// The model, the codec, the TX ring and its thread, as the bridge runs.
    Whole,
    /// The model alone (`NoIo`: nothing encoded or queued).
    Model,
    /// The codec and queues alone, for one fixed tick's outputs (no model).
    Io,
    /// A fixed chain of arithmetic as long as the whole tick's hot mean
    /// (no model, no I/O): what this machine alone adds to a p99 of a few
    /// µs, as cyclictest is for the lateness.
    Busy,
}

/// A tick source that runs a fixed dependent chain of multiply-adds, for
/// [`Part::Busy`]: the same instructions every tick, from registers only.
struct Busy {
    iters: u64,
    x: f64,
}

impl Busy {
    fn chain(iters: u64, mut x: f64) -> f64 {
        for _ in 0..iters {
            x = std::hint::black_box(x * 0.999_999_9 + 1e-9);
        }
        x
    }

    /// Iterations that take `ns` on this machine, hot.
    fn calibrated(ns: f64) -> Self {
        let n = 2_000_000;
        let t0 = Instant::now();
        let x = Self::chain(n, 1.0);
        let per_iter_ns = t0.elapsed().as_nanos() as f64 / n as f64;
        Self { iters: (ns / per_iter_ns).round() as u64, x }
    }
}

impl runloop::TickSource for Busy {
    fn step_tick(&mut self) -> Result<TickOutputs, roller_hil::model::Fault> {
        self.x = Self::chain(self.iters, self.x);
        Ok(TickOutputs::default())
    }
}

/// A tick source that repeats one tick's outputs, for [`Part::Io`].
struct Fixed(TickOutputs);

impl runloop::TickSource for Fixed {
    fn step_tick(&mut self) -> Result<TickOutputs, roller_hil::model::Fault> {
        self.0.tick += 1;
        Ok(self.0)
    }
}

fn loop_run(seconds: u64, spin_ns: u64, part: Part) -> serde_json::Value {
    loop_run_with(seconds, spin_ns, part, 0.0, false).0
}

/// `busy_ns`: the length of [`Part::Busy`]'s chain. With `trace`, also
/// each tick's compute, ns, in tick order (from the loop's own records).
fn loop_run_with(seconds: u64, spin_ns: u64, part: Part, busy_ns: f64, trace: bool) -> (serde_json::Value, Vec<u64>) {
    let (p, _, s) = rig::embedded("travel").unwrap();
    let mut sim =
        session::build(&p, &s, MountKind::Rubber, TerrainSource::Synthetic { seed: 1 }, seconds as f64 + 1.0).unwrap();
    let mut fixed = Fixed(sim.step_tick().unwrap());
    let mut busy = if part == Part::Busy { Busy::calibrated(busy_ns) } else { Busy { iters: 0, x: 1.0 } };
    let db = Database::parse("d", EMBEDDED_DBC).unwrap();
    let names: Vec<String> = roller_hil::can::outputs::ALL_OUTPUT_MESSAGES.iter().map(|s| s.to_string()).collect();
    let enc = OutputEncoder::new(&db, &names, 1.0).unwrap();
    let counters = Arc::new(BusCounters::default());
    let (tx, mut tx_rx) = roller_hil::io::bus::tx_ring(8192);
    // As the session wires it: the TX thread anticipates each tick's frames in the loop's window.
    tx_rx.anticipate(1_000_000, spin_ns);
    let (_rx_producer, rx) = rtrb::RingBuffer::new(64);
    let stop_io = Arc::new(AtomicBool::new(false));
    let bus: Arc<dyn bus::Bus> = Arc::new(NullBus);
    let txt = {
        let (b, q, c, s) = (Arc::clone(&bus), tx_rx, Arc::clone(&counters), Arc::clone(&stop_io));
        std::thread::spawn(move || bus::tx_thread(b, q, None, c, s))
    };
    let mut io = QueueIo::new(enc, &db, tx, rx, Arc::clone(&counters), kin(), 50);
    let cfg = LoopConfig {
        period_ns: 1_000_000,
        policy: OverrunPolicy::Skip,
        max_ticks: Some(seconds * 1000),
        status_every_ticks: 1000,
        start_delay_ns: 50_000_000,
        fast: false,
        spin_ns,
    };
    let (rec_tx, mut rec_rx) = roller_hil::rt::ring::ring(if trace { seconds as usize * 1000 + 1000 } else { 1 });
    let (report, notes) = std::thread::spawn(move || {
        let notes = setup::apply(&RtSettings { fifo_priority: Some(PRIORITY), mlockall: true, cpu: None });
        let stop = AtomicBool::new(false);
        let mut recs = [rec_tx];
        let recs: &mut [_] = if trace { &mut recs } else { &mut [] };
        let report = match part {
            Part::Whole => runloop::run(&mut sim, &cfg, &mut io, recs, None, &stop),
            Part::Model => runloop::run(&mut sim, &cfg, &mut runloop::NoIo, recs, None, &stop),
            Part::Io => runloop::run(&mut fixed, &cfg, &mut io, recs, None, &stop),
            Part::Busy => runloop::run(&mut busy, &cfg, &mut runloop::NoIo, recs, None, &stop),
        };
        (report, notes)
    })
    .join()
    .unwrap();
    let per_tick: Vec<u64> = std::iter::from_fn(|| rec_rx.pop()).map(|r| r.compute_ns).collect();
    stop_io.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = txt.join();
    let (l, c) = (&report.lateness, &report.compute);
    let json = serde_json::json!({
        "seconds": seconds, "spin_us": spin_ns as f64 / 1e3, "ticks": report.ticks, "overruns": report.overruns, "skipped_ticks": report.skipped_ticks,
        "lateness_us": {"p50": l.quantile_us(0.5), "p99": l.quantile_us(0.99), "max": l.max_us(), "mean": l.mean_us()},
        "compute_us": {"p50": c.quantile_us(0.5), "p99": c.quantile_us(0.99), "max": c.max_us(), "mean": c.mean_us()},
        "tx_frames": counters.tx_frames.load(std::sync::atomic::Ordering::Relaxed),
        "rt_setup": notes.iter().map(|(ok, n)| serde_json::json!({"granted": ok, "note": n})).collect::<Vec<_>>(),
    });
    (json, per_tick)
}

/// Repeats of the spinning whole loop for [`intrinsic`].
const REPEATS: usize = 3;

/// The loop's compute without this machine's noise: the model and the
/// codec are deterministic, so tick k does the same work in every run,
/// while a stall lands on tick k in one run at a time. The minimum over
/// runs of each tick's compute keeps the spread of the work over ticks
/// and drops most of the machine's. Quantiles exact (sorted ns).
fn intrinsic(runs: &[Vec<u64>]) -> serde_json::Value {
    let n = runs.iter().map(Vec::len).min().unwrap_or(0);
    let mut min_ns: Vec<u64> = (0..n).map(|k| runs.iter().map(|r| r[k]).min().unwrap_or(0)).collect();
    min_ns.sort_unstable();
    let q =
        |p: f64| min_ns.get(((n as f64 * p).ceil() as usize).saturating_sub(1)).map_or(f64::NAN, |&ns| ns as f64 / 1e3);
    let mean = min_ns.iter().sum::<u64>() as f64 / n.max(1) as f64 / 1e3;
    serde_json::json!({"runs": runs.len(), "ticks": n, "compute_us": {"p50": q(0.5), "p99": q(0.99), "p999": q(0.999), "max": q(1.0), "mean": mean}})
}

/// cyclictest with the same period and priority; p50/p99 from its histogram.
fn cyclictest(seconds: u64) -> serde_json::Value {
    let out = std::process::Command::new("cyclictest")
        .args([
            "-p",
            &PRIORITY.to_string(),
            "-m",
            "-i",
            "1000",
            "-l",
            &(seconds * 1000).to_string(),
            "-q",
            "-h",
            "5000",
        ])
        .output();
    let Ok(out) = out else {
        return serde_json::json!({"error": "cyclictest not found (apt-get install rt-tests)"});
    };
    let text = String::from_utf8_lossy(&out.stdout);
    let mut hist = Vec::new();
    let mut max = None;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max = rest.split_whitespace().next().and_then(|v| v.parse::<f64>().ok());
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() == 2
            && !line.starts_with('#')
            && let (Ok(us), Ok(n)) = (f[0].parse::<u64>(), f[1].parse::<u64>())
        {
            hist.push((us, n));
        }
    }
    let total: u64 = hist.iter().map(|h| h.1).sum();
    let q = |p: f64| {
        let target = (total as f64 * p).ceil() as u64;
        let mut acc = 0;
        for (us, n) in &hist {
            acc += n;
            if acc >= target {
                // Bin `us` holds latencies in [us, us+1): report the upper edge, as the loop does.
                return (*us + 1) as f64;
            }
        }
        f64::NAN
    };
    serde_json::json!({"samples": total, "p50_us": q(0.5), "p99_us": q(0.99), "max_us": max})
}

fn codec_ns_per_frame() -> serde_json::Value {
    let db = Database::parse("d", EMBEDDED_DBC).unwrap();
    let mut rows = Vec::new();
    for name in ["SEAT_ACCEL", "CAB_ANGULAR_ACCEL", "ALL_OUTPUTS_FD", "RIG_FEEDBACK_1"] {
        let m = db.message(name).unwrap();
        let vals: Vec<f64> = m.signals.iter().map(|s| 0.3 * s.max + 0.7 * s.min).collect();
        // Values that change from frame to frame, as measured ones do: one
        // value encoded over and over lets the CPU predict every branch.
        let sets: Vec<Vec<f64>> = (0..VALUE_SETS)
            .map(|j| {
                let u = |i: usize| ((j * 2_654_435_761 + i * 40_503) % 10_007) as f64 / 10_007.0;
                m.signals.iter().enumerate().map(|(i, s)| vals[i] + 0.01 * u(i) * (s.max - s.min)).collect()
            })
            .collect();
        let n = 1_000_000u32;
        let t0 = Instant::now();
        let mut acc = 0u64;
        for k in 0..n {
            let (f, _) = m.encode(std::hint::black_box(&sets[k as usize % VALUE_SETS]), (k & 15) as u8);
            acc += u64::from(f.data[0]);
        }
        let enc_ns = t0.elapsed().as_nanos() as f64 / f64::from(n);
        let (f, _) = m.encode(&vals, 1);
        let mut out = vec![0.0; m.signals.len()];
        let t0 = Instant::now();
        for _ in 0..n {
            m.decode(std::hint::black_box(f.payload()), &mut out);
            acc += out[0] as u64;
        }
        let dec_ns = t0.elapsed().as_nanos() as f64 / f64::from(n);
        // Full receive path (length, E2E check, decode) for messages the bridge receives.
        let rx_ns = if m.transmitter != "ROLLER_HIL" {
            let frames: Vec<_> = (0..16u8).map(|c| m.encode(&vals, c).0).collect();
            let mut dec = InputDecoder::new(db.clone());
            let t0 = Instant::now();
            for k in 0..n as usize {
                let _ = std::hint::black_box(dec.accept(&frames[k % 16]));
            }
            t0.elapsed().as_nanos() as f64 / f64::from(n)
        } else {
            f64::NAN
        };
        std::hint::black_box(acc);
        println!(
            "codec {name:>18}: encode {enc_ns:6.1} ns, decode {dec_ns:6.1} ns, validate+decode {rx_ns:6.1} ns per frame"
        );
        rows.push(serde_json::json!({"message": name, "signals": m.signals.len(), "encode_ns": enc_ns, "decode_ns": dec_ns, "validate_decode_ns": rx_ns}));
    }
    // A whole 1 kHz tick's encoding.
    let names: Vec<String> = roller_hil::can::outputs::ALL_OUTPUT_MESSAGES.iter().map(|s| s.to_string()).collect();
    let mut enc = OutputEncoder::new(&db, &names, 1.0).unwrap();
    let st = LoopStatus::default();
    let t0 = Instant::now();
    let n = 200_000u64;
    let mut bytes = 0u64;
    for tick in 0..n {
        let a = 1e-3 * (tick * 2_654_435_761 % 10_007) as f64;
        let o = TickOutputs {
            tick,
            seat_accel_m_s2: a,
            cab_pitch_accel_rad_s2: -0.7 * a,
            cab_roll_accel_rad_s2: 0.3 * a,
            floor_accel_m_s2: [a, -a, 0.5 * a, 0.9 * a],
            rf_mount_disp_m: [1e-4 * a; 4],
            rf_mount_vel_m_s: [-1e-3 * a; 4],
            rf_mount_accel_m_s2: [0.8 * a; 4],
            ..Default::default()
        };
        enc.encode_tick(tick, &o, &st, |f| bytes += u64::from(f.len));
    }
    let tick_ns = t0.elapsed().as_nanos() as f64 / n as f64;
    std::hint::black_box(bytes);
    println!("codec: one tick's frames (5 x 1 kHz + status) encoded in {tick_ns:.0} ns");
    serde_json::json!({"per_message": rows, "tick_encode_ns": tick_ns})
}

fn main() {
    let seconds: u64 = std::env::var("ROLLER_BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    let codec = codec_ns_per_frame();
    println!("loop: {seconds} s at 1 kHz, SCHED_FIFO {PRIORITY} ...");
    let ours = loop_run(seconds, 0, Part::Whole);
    println!("loop: {ours}");
    // The same loop spinning the last 50 µs before each deadline (`[loop] spin_us = 50`).
    println!("loop, spin 50 µs: {seconds} s at 1 kHz, SCHED_FIFO {PRIORITY} ...");
    let (spinning, first) = loop_run_with(seconds, SPIN_NS, Part::Whole, 0.0, true);
    println!("loop, spin 50 µs: {spinning}");
    let mut traces = vec![first];
    for k in 1..REPEATS {
        let (r, t) = loop_run_with(seconds, SPIN_NS, Part::Whole, 0.0, true);
        println!("loop, spin 50 µs, repeat {k}: {r}");
        traces.push(t);
    }
    let intrinsic = intrinsic(&traces);
    println!("loop, spin 50 µs, per-tick minimum over {REPEATS} runs: {intrinsic}");
    // Half a period spun: on this VM a sleeping core gives the next tick
    // back slower, the shorter the sleep the less, so this run shows how
    // much of the compute the sleeps cost.
    println!("loop, spin 500 µs: {seconds} s at 1 kHz, SCHED_FIFO {PRIORITY} ...");
    let polling = loop_run(seconds, POLL_NS, Part::Whole);
    println!("loop, spin 500 µs: {polling}");
    // Where the compute goes: each half alone, the way the whole was run.
    let mut split = serde_json::Map::new();
    for (name, spin, part) in [
        ("model_sleeping", 0, Part::Model),
        ("io_sleeping", 0, Part::Io),
        ("model_spinning", SPIN_NS, Part::Model),
        ("io_spinning", SPIN_NS, Part::Io),
    ] {
        let r = loop_run(seconds, spin, part);
        println!("loop, {name}: {r}");
        split.insert(name.into(), r);
    }
    // The machine's own share of the p99: fixed work as long as the
    // spinning whole tick's mean, paced the same way.
    let busy_ns = spinning["compute_us"]["mean"].as_f64().unwrap_or(4.0) * 1e3;
    let busy = loop_run_with(seconds, SPIN_NS, Part::Busy, busy_ns, false).0;
    println!("loop, fixed work of {busy_ns:.0} ns, spinning: {busy}");
    split.insert("fixed_work_spinning".into(), busy);
    println!("cyclictest: {seconds} s at 1 kHz, priority {PRIORITY} ...");
    let ct = cyclictest(seconds);
    println!("cyclictest: {ct}");
    let ratio = ours["lateness_us"]["p99"].as_f64().unwrap_or(f64::NAN) / ct["p99_us"].as_f64().unwrap_or(f64::NAN);
    println!("lateness p99 ratio loop / cyclictest: {ratio:.2} (target <= 1.5)");
    let cpu = common::cpu_description();
    let doc = serde_json::json!({"bench": "loop", "cpu": cpu, "loop": ours, "loop_spin": spinning, "loop_poll": polling, "compute_split": split, "loop_spin_intrinsic": intrinsic, "cyclictest": ct, "p99_ratio": ratio, "codec": codec,
        "note": "same session, same priority, same 1 ms period; cyclictest alone on the machine, the loop with its TX thread"});
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/results");
    let _ = std::fs::create_dir_all(&dir);
    if let Err(e) = std::fs::write(dir.join("loop.json"), format!("{doc:#}\n")) {
        eprintln!("writing loop.json: {e}");
        std::process::exit(1);
    }
}

fn kin() -> roller_hil::analysis::kinematics::FloorKinematics {
    let (p, _, _) = roller_hil::config::rig::embedded("travel").unwrap();
    roller_hil::analysis::kinematics::FloorKinematics::new(roller_hil::analysis::kinematics::sensors_at(
        roller_hil::model::dynamics::Geometry::new(&p).floor_sensor_xy_m(),
    ))
    .unwrap()
}
