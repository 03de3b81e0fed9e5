//! Tick-cost benchmark: median / p99 / max of one 1 ms control tick for each
//! scenario × mount, and the real-time factor of a full 55 s offline run:
//! in this process on one thread, and as `roller-hil simulate` writing its
//! CSV file (the binary must be built: `cargo build --release`).
//!
//! Run with `cargo bench --bench tick`; results go to `benches/results/tick.json`.
//! Timing is per tick with a monotonic clock after a warm-up past the
//! start-up ramp. Travel/rubber is measured first and again last so the
//! machine's drift during the run is visible in the same file.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::time::Instant;

use roller_hil::config::rig;
use roller_hil::csvout;
use roller_hil::model::{MountKind, Simulator};
use roller_hil::session::{self, TerrainSource};

const WARMUP_TICKS: u64 = 2_500;
const MEASURED_TICKS: usize = 20_000;

fn build(scenario: &str, mount: MountKind, duration_s: f64) -> Simulator {
    let (p, _, s) = rig::embedded(scenario).expect("embedded presets");
    session::build(&p, &s, mount, TerrainSource::Synthetic { seed: 1 }, duration_s).expect("session")
}

struct TickStats {
    median_us: f64,
    p99_us: f64,
    max_us: f64,
    mean_us: f64,
}

fn tick_stats(scenario: &str, mount: MountKind) -> TickStats {
    let mut sim = build(scenario, mount, 30.0);
    for _ in 0..WARMUP_TICKS {
        sim.step_tick().expect("no fault");
    }
    let mut ns = Vec::with_capacity(MEASURED_TICKS);
    for _ in 0..MEASURED_TICKS {
        let t0 = Instant::now();
        let o = sim.step_tick().expect("no fault");
        ns.push(t0.elapsed().as_nanos() as f64);
        std::hint::black_box(o);
    }
    let mean = ns.iter().sum::<f64>() / ns.len() as f64;
    ns.sort_by(f64::total_cmp);
    let q = |p: f64| ns[((ns.len() - 1) as f64 * p).round() as usize] / 1e3;
    TickStats { median_us: q(0.5), p99_us: q(0.99), max_us: q(1.0), mean_us: mean / 1e3 }
}

/// Median travel/rubber tick, µs, as the 1 kHz loop runs it: after a 1 ms
/// absolute sleep (`rehearse`: with the loop's `[loop] spin_us` rehearsal
/// in a 50 µs window before the deadline), against back to back above.
/// A tick right after a sleep finds its caches and predictors cold.
fn after_sleep_median_us(rehearse: bool) -> f64 {
    use roller_hil::rt::clock;
    let mut sim = build("travel", MountKind::Rubber, 30.0);
    for _ in 0..WARMUP_TICKS {
        sim.step_tick().expect("no fault");
    }
    let n = 5_000;
    let mut ns = Vec::with_capacity(n);
    let mut deadline = clock::now_ns();
    for _ in 0..n {
        deadline += 1_000_000;
        if rehearse {
            clock::sleep_until(deadline - 50_000);
            sim.rehearse_tick();
            clock::spin_until(deadline);
        } else {
            clock::sleep_until(deadline);
        }
        let t0 = Instant::now();
        std::hint::black_box(sim.step_tick().expect("no fault"));
        ns.push(t0.elapsed().as_nanos() as f64);
    }
    ns.sort_by(f64::total_cmp);
    ns[n / 2] / 1e3
}

/// Wall time of a whole offline run including CSV formatting (no disk).
fn offline_rtf(scenario: &str, mount: MountKind, duration_s: f64) -> f64 {
    let t0 = Instant::now();
    let mut sim = build(scenario, mount, duration_s);
    let mut buf = Vec::with_capacity(1 << 10);
    let mut bytes = 0usize;
    for _ in 0..session::ticks_for(duration_s, sim.dt_tick_s()) {
        let o = sim.step_tick().expect("no fault");
        buf.clear();
        csvout::push_row(&mut buf, &o, 3);
        bytes += buf.len();
    }
    std::hint::black_box(bytes);
    duration_s / t0.elapsed().as_secs_f64()
}

/// `roller-hil simulate` itself (the model on one thread, the CSV text and
/// its file on another) over 55 s of `scenario` into a temporary file: the
/// best wall time of three runs as a real-time factor, or `None` without a
/// release binary.
fn simulate_cli_rtf(scenario: &str) -> Option<f64> {
    let bin = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/release/roller-hil");
    let out = std::env::temp_dir().join(format!("roller-hil-bench-{scenario}.csv"));
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t0 = Instant::now();
        let o = std::process::Command::new(&bin)
            .args(["simulate", "--quiet", "--scenario", scenario, "--duration", "55", "--out"])
            .arg(&out)
            .output()
            .ok()?;
        if !o.status.success() {
            return None;
        }
        best = best.min(t0.elapsed().as_secs_f64());
    }
    let _ = std::fs::remove_file(&out);
    Some(55.0 / best)
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument is not supported.
    let scenarios = ["travel", "compact-28", "compact-35"];
    let first = tick_stats("travel", MountKind::Rubber);
    let mut rows = Vec::new();
    for sc in scenarios {
        for m in MountKind::ALL {
            let s = tick_stats(sc, m);
            println!(
                "{sc:>10} {:>9}: tick median {:6.2} µs  p99 {:6.2} µs  max {:7.1} µs",
                m.name(),
                s.median_us,
                s.p99_us,
                s.max_us
            );
            rows.push(serde_json::json!({
                "scenario": sc, "mount": m.name(), "median_us": s.median_us, "p99_us": s.p99_us,
                "max_us": s.max_us, "mean_us": s.mean_us,
            }));
        }
    }
    let mut rtf = Vec::new();
    for sc in scenarios {
        let f = offline_rtf(sc, MountKind::Rubber, 55.0);
        let cli = simulate_cli_rtf(sc);
        println!(
            "{sc:>10} rubber: 55 s offline run at {f:.1}x real time in one thread; `simulate` to a file {}",
            cli.map_or("(no release binary)".into(), |c| format!("{c:.1}x"))
        );
        rtf.push(serde_json::json!({"scenario": sc, "mount": "rubber", "duration_s": 55.0, "real_time_factor": f,
            "simulate_cli_real_time_factor": cli}));
    }
    let (cold, rehearsed) = (after_sleep_median_us(false), after_sleep_median_us(true));
    println!(
        "    travel    rubber: tick median after a 1 ms sleep {cold:.2} µs, rehearsed before the deadline {rehearsed:.2} µs"
    );
    let last = tick_stats("travel", MountKind::Rubber);
    let drift = last.median_us / first.median_us - 1.0;
    println!(
        "noise: travel/rubber median {:.2} µs at start, {:.2} µs at end ({:+.1} %)",
        first.median_us,
        last.median_us,
        drift * 100.0
    );
    let out = serde_json::json!({
        "bench": "tick",
        "cpu": common::cpu_description(),
        "threads_available": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
        "warmup_ticks": WARMUP_TICKS,
        "measured_ticks": MEASURED_TICKS,
        "ticks": rows,
        "offline": rtf,
        "after_sleep": {"scenario": "travel", "mount": "rubber", "sleep_ms": 1.0, "median_us": cold,
                        "rehearsed_median_us": rehearsed, "rehearse_window_us": 50.0},
        "noise": {"travel_rubber_median_start_us": first.median_us, "travel_rubber_median_end_us": last.median_us, "relative_drift": drift},
        // Issue 13's targets, for the reader; the bench asserts none.
        "targets": {"travel_median_us": 3.0, "travel_p99_us": 6.0, "compaction_median_us": 8.0,
                    "offline_travel_real_time_factor": 250.0, "offline_compaction_real_time_factor": 80.0},
    });
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/results");
    let path = dir.join("tick.json");
    if let Err(e) = std::fs::create_dir_all(&dir).and_then(|_| std::fs::write(&path, format!("{out:#}\n"))) {
        eprintln!("could not write {}: {e}", path.display());
        std::process::exit(1);
    }
    println!("wrote {}", path.display());
}
