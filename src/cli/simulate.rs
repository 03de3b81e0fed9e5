//! `roller-hil simulate`: an offline batch run through the same
//! `Simulator::step_tick` the real-time loop calls.

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::mpsc::{Receiver, SyncSender};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

use roller_hil::config::crg::{self, track_y_m};
use roller_hil::csvout;
use roller_hil::model::{Fault, MountKind, Phase, Simulator, TickOutputs};
use roller_hil::session::{self, TerrainSource};

use super::ModelArgs;

mod ensemble;

#[derive(Args, Debug)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Simulated time, s (default: the scenario's, 55 s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seed of the synthetic terrain.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Measured terrain profile: an ASAM OpenCRG file (`.crg`; the tracks are read at the wheel tracks' lateral positions) or CSV `s_m,left_m,right_m` on a uniform grid.
    #[arg(long)]
    pub terrain_file: Option<PathBuf>,
    /// Treat the terrain file as periodic instead of refusing a run longer than it.
    #[arg(long)]
    pub terrain_wrap: bool,
    /// Write the terrain profile used by this run: OpenCRG KDBI for a `.crg` name, else the CSV of --terrain-file.
    #[arg(long)]
    pub export_terrain: Option<PathBuf>,
    /// Output CSV (1 row per tick); `-` for standard output. With --seeds, a directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Run an ensemble of N terrain realisations (--seed, --seed+1, …), one
    /// CSV per member in the --out directory, and print their statistics.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub seeds: Option<u64>,
    /// Worker threads for --seeds (default: one per core). The files do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// No progress bar or summary.
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn run(a: SimulateArgs) -> Result<ExitCode> {
    let (params, _, scenario) = a.model.load()?;
    let mount: MountKind = a.model.mount.into();
    let duration_s = a.duration.unwrap_or(scenario.duration_s);
    anyhow::ensure!(duration_s.is_finite() && duration_s > 0.0, "--duration must be a positive number of seconds");
    if let Some(n) = a.seeds {
        anyhow::ensure!(
            a.terrain_file.is_none() && a.export_terrain.is_none(),
            "--seeds runs synthetic terrains: it takes no --terrain-file or --export-terrain"
        );
        return ensemble::run(&params, &scenario, mount, duration_s, &a, n as usize);
    }
    let source = match &a.terrain_file {
        Some(p) => {
            let (terrain, warnings) = crg::load_terrain(p, track_y_m(&params))?;
            for w in warnings {
                eprintln!("warning: {w}");
            }
            TerrainSource::Measured { terrain, wrap: a.terrain_wrap }
        }
        None => TerrainSource::Synthetic { seed: a.seed },
    };
    let mut sim = session::build(&params, &scenario, mount, source, duration_s)?;
    let eq = sim.equilibrium();
    if !a.quiet {
        eprintln!(
            "{} / {}: static equilibrium residual {:.2e} of weight ({} iterations), support {:.1} N of {:.1} N",
            scenario.name,
            mount.name(),
            eq.residual_rel,
            eq.iterations,
            eq.support_n(),
            eq.weight_n
        );
    }

    if let Some(path) = &a.export_terrain {
        // The whole profile, and for a periodic one at least the span this
        // run reads, so that the export replays the run without --terrain-wrap.
        let t = &sim.model().terrain;
        let (lo, hi) = t.range_m();
        let end = if t.is_periodic() { sim.model().terrain_span_m(duration_s).1.max(hi) } else { hi };
        let bytes = if crg::is_crg(path) {
            let [right, left] = track_y_m(&params);
            crg::to_crg(t, lo, end, right, left)
        } else {
            t.to_csv(lo, end).into_bytes()
        };
        std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))?;
    }

    let ticks = session::ticks_for(duration_s, scenario.dt_tick_s);
    let mut w = open_sink(&a.out)?;
    let bar = progress_bar(a.quiet, ticks);
    let started = Instant::now();
    let writing = || format!("writing {}", a.out.display());
    let (stats, fault) = write_rows(&mut sim, ticks, &mut w, bar.as_ref()).with_context(writing)?;
    w.flush().with_context(writing)?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if let Some(f) = fault {
        // The rows before the fault are kept; the run is reported failed.
        anyhow::bail!("{f}; {} rows before it were written to {}", sim.tick(), a.out.display());
    }
    if !a.quiet {
        let wall = started.elapsed().as_secs_f64();
        eprintln!(
            "{ticks} ticks ({duration_s} s) in {wall:.2} s wall: {:.0}x real time; peak drum soil force {:.0} N; drum-hop ticks {:?}",
            duration_s / wall,
            stats.peak_soil_n,
            stats.hop_ticks
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The CSV sink with its header: a file, or standard output for `-`.
fn open_sink(out: &std::path::Path) -> Result<BufWriter<Box<dyn Write>>> {
    let sink: Box<dyn Write> = if out.as_os_str() == "-" {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(File::create(out).with_context(|| format!("creating {}", out.display()))?)
    };
    let mut w = BufWriter::with_capacity(1 << 20, sink);
    writeln!(w, "{}", csvout::header())?;
    Ok(w)
}

/// A progress bar on a terminal, unless `quiet`.
fn progress_bar(quiet: bool, ticks: u64) -> Option<indicatif::ProgressBar> {
    (!quiet && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(ticks);
        b.set_style(
            indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {percent}% sim {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    })
}

/// What a run's summary line reports.
struct RunStats {
    hop_ticks: [u64; 2],
    peak_soil_n: f64,
}

/// Ticks per batch handed from the stepping thread to the writer.
const BATCH_TICKS: usize = 1_024;

/// Steps `ticks` ticks into `w`. The model steps on a second thread while
/// this one formats and writes the batch before: a run takes about the
/// model's time instead of the model's plus the text's (a fifth of it).
/// The rows are the same, in the same order. A model fault ends the rows
/// (returned, not an error yet).
fn write_rows(
    sim: &mut Simulator,
    ticks: u64,
    w: &mut impl Write,
    bar: Option<&indicatif::ProgressBar>,
) -> Result<(RunStats, Option<Fault>)> {
    let dt_s = sim.dt_tick_s();
    // Two batches in flight: one being formatted, one being filled.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<TickOutputs>>(2);
    std::thread::scope(|s| {
        let stepper = s.spawn(move || step_batches(sim, ticks, tx));
        // Consumes `rx`: a write error drops it, which stops the stepper.
        let written = write_batches(rx, w, dt_s, bar);
        let fault = stepper.join().map_err(|_| anyhow::anyhow!("the model thread panicked"))?;
        Ok((written?, fault))
    })
}

/// Steps the model and sends its outputs in batches, until `ticks`, a
/// fault (returned) or the writer hanging up (it reports its own error).
fn step_batches(sim: &mut Simulator, ticks: u64, tx: SyncSender<Vec<TickOutputs>>) -> Option<Fault> {
    let mut batch = Vec::with_capacity(BATCH_TICKS);
    let mut fault = None;
    for _ in 0..ticks {
        match sim.step_tick() {
            Ok(o) => batch.push(o),
            Err(f) => {
                fault = Some(f);
                break;
            }
        }
        if batch.len() == BATCH_TICKS
            && tx.send(std::mem::replace(&mut batch, Vec::with_capacity(BATCH_TICKS))).is_err()
        {
            return None;
        }
    }
    // The rows before a fault are kept. A writer gone has an error of its own.
    if !batch.is_empty() && tx.send(batch).is_err() {
        return None;
    }
    fault
}

/// Formats and writes every batch `rx` delivers; the run's statistics.
fn write_batches(
    rx: Receiver<Vec<TickOutputs>>,
    w: &mut impl Write,
    dt_s: f64,
    bar: Option<&indicatif::ProgressBar>,
) -> Result<RunStats> {
    let decimals = csvout::time_decimals(dt_s);
    let mut buf = Vec::with_capacity(BATCH_TICKS * 512);
    let mut stats = RunStats { hop_ticks: [0; 2], peak_soil_n: 0.0 };
    let mut k = 0u64;
    for batch in rx {
        buf.clear();
        for o in &batch {
            csvout::push_row(&mut buf, o, decimals);
            for j in 0..2 {
                stats.hop_ticks[j] += (o.drum_phase[j] == Phase::Hop) as u64;
            }
            stats.peak_soil_n = stats.peak_soil_n.max(o.forces.drum_soil_n[0] + o.forces.drum_soil_n[1]);
        }
        w.write_all(&buf)?;
        k += batch.len() as u64;
        if let Some(b) = bar {
            b.set_position(k);
            b.set_message(format!("{:.1} s", k as f64 * dt_s));
        }
    }
    Ok(stats)
}
