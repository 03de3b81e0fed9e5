//! `roller-hil calibrate CAL.toml`: fit the parameters a calibration file
//! names to its measured record or figures, and write the calibrated files
//! and the report into its `[output] dir`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;

use roller_hil::config::calibration::parse_calibration;
use roller_hil::config::rig::read_file;
use roller_hil::report::calibration::{self as report, CalibratedFiles, RunFacts};
use roller_hil::session::calibrate::{self, Calibration, Progress};

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// The calibration file (see docs/calibration.md).
    pub file: PathBuf,
    /// Worker threads (default: one per core). The fit does not depend on it.
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn bar(quiet: bool, budget: usize) -> Option<indicatif::ProgressBar> {
    (!quiet).then(|| {
        let b = indicatif::ProgressBar::new(budget as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} evaluations, best {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    })
}

pub fn run(a: CalibrateArgs) -> Result<ExitCode> {
    let spec = parse_calibration(&a.file, &read_file(&a.file)?)?;
    let out_dir = spec.output_dir.clone();
    let cal = Calibration::open(spec)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.jobs)
        .thread_name(|i| format!("calibrate-{i}"))
        .build()
        .context("starting the worker threads")?;
    let progress = bar(a.quiet, cal.spec.budget);
    let on_progress = |p: Progress| {
        if let Some(b) = &progress {
            b.set_position(p.evaluations as u64);
            b.set_message(format!("{:.4e}", p.best_objective));
        }
    };
    let started = std::time::Instant::now();
    let outcome = calibrate::run(&cal, &pool, &on_progress)?;
    let facts = RunFacts { wall_s: started.elapsed().as_secs_f64(), threads: pool.current_num_threads() };
    if let Some(b) = progress {
        b.finish_and_clear();
    }
    let files = cal
        .spec
        .model
        .mounts
        .iter()
        .map(|&mount| {
            let (rig, scenario) = cal.texts(&outcome.best.theta, mount)?;
            Ok(CalibratedFiles { mount, rig, scenario })
        })
        .collect::<Result<Vec<_>, roller_hil::config::edit::EditError>>()?;
    report::write_all(&out_dir, &cal.spec, &outcome, &files, facts)?;

    println!(
        "{} after {} evaluations (+{} for the Jacobian) in {:.1} s: objective {:.4e} -> {:.4e}",
        if outcome.converged { "converged" } else { "stopped" },
        outcome.history.len(),
        outcome.jacobian_evaluations,
        facts.wall_s,
        outcome.initial.objective,
        outcome.best.objective
    );
    println!("{:<44} {:>11} {:>11} {:>11}", "parameter", "initial", "fitted", "std error");
    for p in &outcome.parameters {
        let se = p.std_error.map_or("-".to_string(), |v| format!("{v:.3e}"));
        let name = match p.mount {
            Some(m) => format!("{} [{}]", p.path, m.name()),
            None => p.path.clone(),
        };
        println!("{name:<44} {:>11.4e} {:>11.4e} {se:>11}", p.initial, p.fitted);
    }
    for w in &outcome.warnings {
        eprintln!("warning: {w}");
    }
    println!("report: {}", out_dir.join("report/index.html").display());
    Ok(ExitCode::SUCCESS)
}
