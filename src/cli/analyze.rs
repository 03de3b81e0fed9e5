//! `roller-hil analyze` and `roller-hil compare`: ISO 2631-1 analysis of
//! recorded or simulated CSV, and the measured-vs-simulated validation report.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use roller_hil::analysis::compare::{self, Tolerances};
use roller_hil::analysis::ensemble::{self, EnsembleAnalysis};
use roller_hil::analysis::record::{self as rec_analysis, AnalyzeOptions, Kinematics, RecordAnalysis};
use roller_hil::analysis::weighting::Weighting;
use roller_hil::config::rig;
use roller_hil::config::tolerances::parse_tolerances;
use roller_hil::model::dynamics::Geometry;
use roller_hil::record::Record;
use roller_hil::report;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum KinematicsArg {
    /// Exact pair formulas (corrected eq. 37).
    Pairs,
    /// Least-squares rigid-plane fit through all four sensors.
    Lsq,
}

/// Window, PSD and weighting options shared by analyze, compare and study.
#[derive(Args, Clone, Debug)]
pub struct AnalysisArgs {
    /// Start of the analysed window, s after the first sample.
    #[arg(long, default_value_t = 5.0)]
    pub skip: f64,
    /// Length of the analysed window, s (default: to the end).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Welch segment length, s.
    #[arg(long, default_value_t = 10.0)]
    pub segment_s: f64,
    /// Weighting override, COLUMN=Wk|Wd|We|Wc (repeatable).
    #[arg(long = "weighting", value_name = "COL=W")]
    pub weighting: Vec<String>,
    /// How pitch and roll are derived from the floor sensors when absent.
    #[arg(long, value_enum, default_value = "pairs")]
    pub kinematics: KinematicsArg,
    /// Rig file giving the floor sensor positions (default: embedded rig/xs120.toml).
    #[arg(long = "sensor-rig")]
    pub sensor_rig: Option<PathBuf>,
}

impl AnalysisArgs {
    pub fn options(&self) -> Result<AnalyzeOptions> {
        let params = match &self.sensor_rig {
            Some(p) => rig::parse_rig(&p.display().to_string(), &rig::read_file(p)?)?,
            None => rig::parse_rig("rig/xs120.toml (embedded)", rig::EMBEDDED_RIG)?,
        };
        let mut overrides = Vec::new();
        for w in &self.weighting {
            let (col, name) = w.split_once('=').with_context(|| format!("--weighting `{w}`: expected COLUMN=W"))?;
            let wt = Weighting::parse(name.trim())
                .with_context(|| format!("--weighting `{w}`: `{name}` is not one of Wk, Wd, We, Wc"))?;
            overrides.push((col.trim().to_string(), wt));
        }
        anyhow::ensure!(self.skip >= 0.0 && self.skip.is_finite(), "--skip must be a non-negative number of seconds");
        anyhow::ensure!(self.segment_s > 0.0 && self.segment_s.is_finite(), "--segment-s must be positive");
        if let Some(d) = self.duration {
            anyhow::ensure!(d > 0.0 && d.is_finite(), "--duration must be positive");
        }
        Ok(AnalyzeOptions {
            skip_s: self.skip,
            duration_s: self.duration,
            segment_s: self.segment_s,
            weighting_overrides: overrides,
            kinematics: match self.kinematics {
                KinematicsArg::Pairs => Kinematics::Pairs,
                KinematicsArg::Lsq => Kinematics::LeastSquares,
            },
            ..AnalyzeOptions::standard(roller_hil::analysis::kinematics::sensors_at(
                Geometry::new(&params).floor_sensor_xy_m(),
            ))
        })
    }
}

pub fn load_record(path: &Path) -> Result<Record> {
    let name = path.display().to_string();
    Ok(Record::from_csv(&name, &rig::read_file(path)?)?)
}

/// The runs named by `paths`: files as given, directories as every `*.csv`
/// in them (sorted by name, not recursive).
pub fn run_paths(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("reading directory {}", p.display()))?
                .map(|e| e.map(|e| e.path()))
                .collect::<Result<Vec<_>, _>>()
                .with_context(|| format!("reading directory {}", p.display()))?
                .into_iter()
                .filter(|f| f.extension().is_some_and(|x| x == "csv") && f.is_file())
                .collect();
            anyhow::ensure!(!found.is_empty(), "{}: a directory of runs holds no .csv file", p.display());
            found.sort();
            out.extend(found);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// Analyses every run of `paths` with `opt`; a directory or several files
/// make an ensemble.
fn analyze_runs(paths: &[PathBuf], opt: &AnalyzeOptions) -> Result<Vec<(String, RecordAnalysis)>> {
    run_paths(paths)?
        .iter()
        .map(|p| Ok((p.display().to_string(), rec_analysis::analyze(&load_record(p)?, opt)?)))
        .collect()
}

#[derive(Args, Debug)]
pub struct AnalyzeArgs {
    /// CSV with a `t_s` column and named acceleration columns (as `simulate` writes).
    /// Several files, or a directory of them, are an ensemble: their statistics are printed.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Print the full analysis as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub analysis: AnalysisArgs,
}

pub fn run_analyze(a: AnalyzeArgs) -> Result<ExitCode> {
    let opt = a.analysis.options()?;
    let mut runs = analyze_runs(&a.files, &opt)?;
    if runs.len() == 1 && !a.files[0].is_dir() {
        let (name, an) = runs.remove(0);
        if a.json {
            println!("{}", report::json::analysis_json(&an));
        } else {
            print_table(&name, &an);
        }
        return Ok(ExitCode::SUCCESS);
    }
    let (names, analyses): (Vec<String>, Vec<RecordAnalysis>) = runs.into_iter().unzip();
    let e = ensemble::summarize(&analyses, &opt.peaks)?;
    if a.json {
        let mut doc = report::json::ensemble_json(&e);
        doc["runs"] = serde_json::json!(names);
        println!("{doc}");
    } else {
        print!(
            "{}",
            report::ensemble::table(&format!("{} runs ({} … {})", names.len(), names[0], names[names.len() - 1]), &e)
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn print_table(name: &str, an: &RecordAnalysis) {
    println!("{name}: fs {:.1} Hz, window {:.3}–{:.3} s", an.fs_hz, an.window_s.0, an.window_s.1);
    println!(
        "{:<26} {:>3} {:>13} {:>10} {:>10} {:>10} {:>6} {:>10}  {:<22} peaks [Hz]",
        "signal", "W", "source", "a_w", "VDV", "MTVV", "CF", "rms", "band max (0.79–2.6 Hz)"
    );
    for s in &an.signals {
        let band = s.band_max.map(|b| format!("{:.3e} @ {:.2} Hz", b.psd, b.f_hz)).unwrap_or_default();
        let peaks: Vec<String> = s.peaks.iter().map(|p| format!("{:.2}", p.at.f_hz)).collect();
        println!(
            "{:<26} {:>3} {:>13} {:>10.4} {:>10.4} {:>10.4} {:>6.2} {:>10.4}  {:<22} {}",
            s.name,
            s.weighting.name(),
            s.source.name(),
            s.weighted_rms,
            s.vdv,
            s.mtvv,
            s.crest_factor,
            s.rms,
            band,
            peaks.join(" ")
        );
    }
    if let Some(r) = an.signals.iter().find_map(|s| s.fit_residual_rms) {
        println!(
            "pitch and roll derived from the floor sensors; rigid-plane fit residual RMS {r:.4} m/s² (a large value flags a faulty sensor or a flexing floor)"
        );
    }
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// The measured record (CSV), or a directory of measured runs.
    pub measured: PathBuf,
    /// The simulated record (CSV), or a directory of runs (an ensemble, e.g. `simulate --seeds`).
    pub simulated: PathBuf,
    /// Directory to write the report into (created if missing).
    #[arg(long)]
    pub report: PathBuf,
    /// Tolerances TOML (default: weighted RMS 15 %, peak frequency 0.2 Hz).
    #[arg(long)]
    pub tolerances: Option<PathBuf>,
    /// Compare only these signals (comma-separated; default: all both records have).
    #[arg(long, value_delimiter = ',')]
    pub signals: Vec<String>,
    #[command(flatten)]
    pub analysis: AnalysisArgs,
}

/// Analyses both records, compares them, writes the report into `dir` and
/// prints the table. Shared by `compare` and the rig session's report at stop.
#[allow(clippy::too_many_arguments)]
pub fn compare_and_report(
    measured: &Record,
    mname: &str,
    simulated: &Record,
    sname: &str,
    opt: &rec_analysis::AnalyzeOptions,
    tol: &Tolerances,
    only: Option<&[String]>,
    dir: &Path,
) -> Result<compare::Comparison> {
    let measured = rec_analysis::analyze(measured, opt)?;
    let simulated = rec_analysis::analyze(simulated, opt)?;
    compare_analyses(&measured, mname, &simulated, sname, tol, only, dir)
}

/// Compares two analyses (single runs or ensemble means), writes the report
/// into `dir` and prints the table.
fn compare_analyses(
    measured: &RecordAnalysis,
    mname: &str,
    simulated: &RecordAnalysis,
    sname: &str,
    tol: &Tolerances,
    only: Option<&[String]>,
    dir: &Path,
) -> Result<compare::Comparison> {
    let cmp = compare::compare(measured, simulated, tol, only);
    anyhow::ensure!(!cmp.signals.is_empty(), "the two records share no acceleration signal to compare");
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    report::compare::write_report(
        dir,
        &report::compare::CompareInputs {
            measured_name: mname,
            simulated_name: sname,
            measured,
            simulated,
            comparison: &cmp,
            tolerances: tol,
        },
    )?;
    println!("{:<26} {:>10} {:>10} {:>9}  peaks (measured→simulated Hz)", "signal", "meas a_w", "sim a_w", "dev");
    for s in &cmp.signals {
        let peaks: Vec<String> = s
            .peaks
            .iter()
            .map(|p| match p.other {
                Some(o) => format!("{:.2}→{:.2}", p.reference.at.f_hz, o.at.f_hz),
                None => format!("{:.2}→–", p.reference.at.f_hz),
            })
            .collect();
        println!(
            "{:<26} {:>10.4} {:>10.4} {:>+8.2}%  {} {}",
            s.name,
            s.measured_weighted_rms,
            s.simulated_weighted_rms,
            s.deviation_pct,
            peaks.join(" "),
            if s.pass() { "" } else { "FAIL" }
        );
    }
    Ok(cmp)
}

pub fn run_compare(a: CompareArgs) -> Result<ExitCode> {
    let mut opt = a.analysis.options()?;
    let tol = match &a.tolerances {
        Some(p) => {
            let (t, peaks) = parse_tolerances(&p.display().to_string(), &rig::read_file(p)?)?;
            opt.peaks = peaks;
            t
        }
        None => Tolerances::default(),
    };
    let (mname, sname) = (a.measured.display().to_string(), a.simulated.display().to_string());
    let only = (!a.signals.is_empty()).then_some(a.signals.as_slice());
    let cmp = if a.measured.is_dir() || a.simulated.is_dir() {
        let side = |p: &PathBuf| -> Result<Side> {
            let runs = analyze_runs(std::slice::from_ref(p), &opt)?;
            let (names, analyses): (Vec<String>, Vec<RecordAnalysis>) = runs.into_iter().unzip();
            Ok(Side { stats: ensemble::summarize(&analyses, &opt.peaks)?, names })
        };
        let (m, s) = (side(&a.measured)?, side(&a.simulated)?);
        let cmp = compare_analyses(&m.stats.mean, &mname, &s.stats.mean, &sname, &tol, only, &a.report)?;
        ensemble_verdicts(&m, &s, &cmp, &a.report)?;
        cmp
    } else {
        compare_and_report(
            &load_record(&a.measured)?,
            &mname,
            &load_record(&a.simulated)?,
            &sname,
            &opt,
            &tol,
            only,
            &a.report,
        )?
    };
    let verdict = if cmp.pass() { "PASS" } else { "FAIL" };
    println!("{verdict}: report in {}", a.report.join("index.html").display());
    Ok(if cmp.pass() { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

/// One side of a comparison of ensembles: its runs and their statistics.
struct Side {
    names: Vec<String>,
    stats: EnsembleAnalysis,
}

/// For a comparison of ensembles (or a run against an ensemble): each
/// side's statistics, and per signal where the measured mean lies in the
/// simulated spread. Printed and written to `ensemble.json` in the report.
fn ensemble_verdicts(m: &Side, s: &Side, cmp: &compare::Comparison, dir: &Path) -> Result<()> {
    println!(
        "\nThe table above compares ensemble means (the mean PSD, the members' mean weighted RMS); the verdict uses its tolerances."
    );
    for (label, side) in [("measured", m), ("simulated", s)] {
        if side.names.len() > 1 {
            print!("{}", report::ensemble::table(label, &side.stats));
        }
    }
    let mut rows = Vec::new();
    println!("{:<26} {:>10} {:>22} {:>8}  measured within simulated", "signal", "meas a_w", "sim a_w mean ± sd", "z");
    for c in &cmp.signals {
        let (Some(ms), Some(ss)) = (m.stats.signal(&c.name), s.stats.signal(&c.name)) else { continue };
        let (x, sim) = (ms.weighted_rms.mean, ss.weighted_rms);
        let z = (x - sim.mean) / sim.sd;
        let (in_range, in_ci) = (x >= sim.min && x <= sim.max, sim.ci_contains(x));
        println!(
            "{:<26} {:>10.4} {:>13.4} ± {:<7.4} {:>+8.2}  min–max: {}, 95 % interval of the mean: {}",
            c.name,
            x,
            sim.mean,
            sim.sd,
            z,
            if in_range { "yes" } else { "no" },
            if sim.n >= 2 && in_ci { "yes" } else { "no" }
        );
        rows.push(serde_json::json!({"signal": c.name, "measured_weighted_rms": x, "z": report::json::num_or_null(z), "within_min_max": in_range, "within_ci95": sim.n >= 2 && in_ci}));
    }
    let doc = serde_json::json!({
        "measured": {"runs": m.names, "stats": report::json::ensemble_json(&m.stats)},
        "simulated": {"runs": s.names, "stats": report::json::ensemble_json(&s.stats)},
        "signals": rows,
    });
    let path = dir.join("ensemble.json");
    std::fs::write(&path, format!("{doc:#}\n")).with_context(|| format!("writing {}", path.display()))
}
