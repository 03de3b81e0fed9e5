//! `simulate --seeds N`: N terrain realisations in parallel, one CSV per
//! member in the output directory, and the ensemble's statistics (printed
//! and in `ensemble.json`).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};

use roller_hil::analysis::ensemble;
use roller_hil::analysis::record::{self as rec_analysis, AnalyzeOptions};
use roller_hil::batch;
use roller_hil::csvout;
use roller_hil::model::dynamics::Geometry;
use roller_hil::model::{MountKind, Params, Scenario};
use roller_hil::record::Record;
use roller_hil::report;
use roller_hil::session::{self, TerrainSource};

use super::SimulateArgs;

/// The member file of `seed` in `dir`.
pub fn member_path(dir: &Path, scenario: &str, mount: MountKind, seed: u64) -> PathBuf {
    dir.join(format!("{scenario}-{}-seed{seed}.csv", mount.name()))
}

pub fn run(
    params: &Params,
    scenario: &Scenario,
    mount: MountKind,
    duration_s: f64,
    a: &SimulateArgs,
    n: usize,
) -> Result<ExitCode> {
    let dir = &a.out;
    anyhow::ensure!(dir.as_os_str() != "-", "--seeds writes one CSV per member: --out must be a directory");
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let seeds = batch::seeds(a.seed, n);
    let ticks = session::ticks_for(duration_s, scenario.dt_tick_s);
    let decimals = csvout::time_decimals(scenario.dt_tick_s);
    let started = std::time::Instant::now();
    let results = batch::par_members(&seeds, a.jobs, |&seed| -> Result<Record> {
        let path = member_path(dir, &scenario.name, mount, seed);
        let origin = path.display().to_string();
        let mut sim = session::build(params, scenario, mount, TerrainSource::Synthetic { seed }, duration_s)
            .with_context(|| origin.clone())?;
        let file = File::create(&path).with_context(|| format!("creating {origin}"))?;
        let mut w = BufWriter::with_capacity(1 << 20, file);
        writeln!(w, "{}", csvout::header()).with_context(|| format!("writing {origin}"))?;
        let mut buf = Vec::with_capacity(512);
        let rec = batch::ride_record(&mut sim, ticks, &origin, &mut |o| {
            buf.clear();
            csvout::push_row(&mut buf, o, decimals);
            w.write_all(&buf)
        });
        // A faulted member keeps the rows before its fault, as a single run does.
        w.flush().with_context(|| format!("writing {origin}"))?;
        Ok(rec?)
    })?;
    let wall_s = started.elapsed().as_secs_f64();
    let mut records = Vec::with_capacity(n);
    let mut failed = Vec::new();
    for r in results {
        match r {
            Ok(rec) => records.push(rec),
            Err(e) => failed.push(format!("{e:#}")),
        }
    }
    if !failed.is_empty() {
        anyhow::bail!("{} of {n} members failed:\n  {}", failed.len(), failed.join("\n  "));
    }
    if !a.quiet {
        eprintln!(
            "{n} members of {duration_s} s ({} / {}, seeds {}…{}) in {wall_s:.2} s wall: {:.0}x real time in all; CSVs in {}",
            scenario.name,
            mount.name(),
            seeds[0],
            seeds[n - 1],
            n as f64 * duration_s / wall_s,
            dir.display()
        );
    }
    summarize(params, &records, dir, a.quiet)
}

/// The default analysis (5 s skipped, 10 s Welch segments) of every member,
/// summarised; a run too short for it still keeps its CSVs.
fn summarize(params: &Params, records: &[Record], dir: &Path, quiet: bool) -> Result<ExitCode> {
    let opt = AnalyzeOptions::standard(roller_hil::analysis::kinematics::sensors_at(
        Geometry::new(params).floor_sensor_xy_m(),
    ));
    let analyses: Result<Vec<_>, _> = records.iter().map(|r| rec_analysis::analyze(r, &opt)).collect();
    let analyses = match analyses {
        Ok(a) => a,
        Err(e) => {
            eprintln!("no ensemble statistics: {e} (the analysis skips 5 s and needs a 10 s segment after it)");
            return Ok(ExitCode::SUCCESS);
        }
    };
    let e = ensemble::summarize(&analyses, &opt.peaks)?;
    let path = dir.join("ensemble.json");
    std::fs::write(&path, format!("{:#}\n", report::json::ensemble_json(&e)))
        .with_context(|| format!("writing {}", path.display()))?;
    if !quiet {
        print!("{}", report::ensemble::table(&dir.display().to_string(), &e));
        eprintln!("statistics in {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
