//! `roller-hil drive identify|iterate|play`: parses and calls
//! `session::drive_run`, and says what happened.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use roller_hil::config::launch::parse_launch;
use roller_hil::config::rig::read_file;
use roller_hil::io::drive_files::{self, read_frf, read_target, write_frf};
use roller_hil::report::drive::{IterationReport, frf_plots, iteration_report};
use roller_hil::rig::drive::InverseOptions;
use roller_hil::session::drive::DrivePlan;
use roller_hil::session::drive_run::{IdentifyOptions, IterateOptions, Iterated, RigContext, identify, iterate};
use roller_hil::session::realtime;

use super::ModelArgs;

#[derive(Args)]
pub struct DriveArgs {
    #[command(subcommand)]
    cmd: DriveCmd,
}

#[derive(Subcommand)]
enum DriveCmd {
    /// Drive random noise on all four actuators and estimate the rig's 4x4 FRF (floor acceleration per actuator displacement).
    Identify(IdentifyArgs),
    /// Iterate drives until the rig reproduces a target's four floor accelerations.
    Iterate(IterateArgs),
    /// Play a drive file on the rig through the controller and record the response.
    Play(PlayArgs),
}

#[derive(Args)]
struct IdentifyArgs {
    /// A launch file with a [shaker_rig] section and its bus.
    launch: PathBuf,
    /// Noise duration, s (14 Welch segments at the default segment).
    #[arg(long, default_value_t = 120.0)]
    duration: f64,
    /// Fraction of each actuator's stroke, velocity and acceleration limit the noise may use.
    #[arg(long, default_value_t = 0.3)]
    level: f64,
    /// Welch segment, s (the FRF's line spacing is its inverse: 0.12 Hz
    /// resolves the cab's 1 %-damped modes well enough to iterate travel).
    #[arg(long, default_value_t = 8.192)]
    segment: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where to write the FRF (plots beside it).
    #[arg(long)]
    out: PathBuf,
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Args)]
struct IterateArgs {
    launch: PathBuf,
    /// The FRF from `drive identify`.
    #[arg(long)]
    frf: PathBuf,
    /// CSV with t_s and floor1..4_accel_m_s2 (field data or `simulate` output).
    #[arg(long)]
    target: PathBuf,
    /// Updates after the first drive, at most.
    #[arg(long, default_value_t = 8)]
    iterations: usize,
    /// Update gain beta.
    #[arg(long, default_value_t = 0.5)]
    gain: f64,
    /// Stop when every floor channel's RMS error is at most this, %.
    #[arg(long, default_value_t = 5.0)]
    tolerance: f64,
    /// Tikhonov lambda, relative to each line's largest singular value.
    #[arg(long, default_value_t = 0.05)]
    lambda: f64,
    /// FRF lines with a floor's coherence below this are not corrected.
    #[arg(long, default_value_t = 0.5)]
    min_coherence: f64,
    /// Play drives the limiter would clip on more than 5 % of their samples.
    #[arg(long)]
    allow_clipping: bool,
    /// Plays of a drive again, at most, when its play lost more than 2 % of
    /// the floor samples (0: update from every play, gaps interpolated; for
    /// a link known to lose that many).
    #[arg(long, default_value_t = 2)]
    replays: usize,
    /// Output directory: drive_k.csv, response_k.csv, report/.
    #[arg(long)]
    out: PathBuf,
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Args)]
struct PlayArgs {
    launch: PathBuf,
    /// A drive_k.csv from `drive iterate`.
    #[arg(long)]
    drive: PathBuf,
    /// The target to compare the response with (optional).
    #[arg(long)]
    target: Option<PathBuf>,
    /// Where to write the response CSV.
    #[arg(long)]
    out: PathBuf,
    /// With --target: where to write the compare report of the response
    /// against the target (default: a `report` directory beside --out).
    #[arg(long)]
    report: Option<PathBuf>,
}

pub fn run(a: DriveArgs) -> Result<ExitCode> {
    match a.cmd {
        DriveCmd::Identify(a) => run_identify(a),
        DriveCmd::Iterate(a) => run_iterate(a),
        DriveCmd::Play(a) => run_play(a),
    }
}

fn context(launch_path: &std::path::Path, quiet: bool) -> Result<RigContext> {
    let text = read_file(launch_path)?;
    let launch = parse_launch(launch_path, &text)?;
    let (params, _, scenario) = ModelArgs::of_launch(&launch).load()?;
    let scenario = realtime::at_rate(scenario, launch.rate_hz);
    let mut ctx = RigContext::new(launch, text, params, scenario)?;
    ctx.quiet = quiet;
    Ok(ctx)
}

fn run_identify(a: IdentifyArgs) -> Result<ExitCode> {
    if !(a.level > 0.0 && a.level <= 1.0) {
        bail!("--level must be in (0, 1]: it is the fraction of each limit the noise may use");
    }
    if !(a.duration >= 4.0 * a.segment) {
        bail!("--duration must be at least 4 segments ({} s) for a Welch average", 4.0 * a.segment);
    }
    let ctx = context(&a.launch, a.quiet)?;
    let o = IdentifyOptions {
        duration_s: a.duration,
        level: a.level,
        segment_s: a.segment,
        seed: a.seed,
        ..IdentifyOptions::default()
    };
    let id = identify(&ctx, &o, utc_now())?;
    write_frf(&a.out, &id.file)?;
    let dir = a.out.parent().filter(|p| !p.as_os_str().is_empty()).map_or_else(|| PathBuf::from("."), PathBuf::from);
    frf_plots(&dir, &id.frf)?;
    let coherent = |lo: f64, hi: f64| {
        let lines: Vec<&Vec<f64>> =
            id.frf.f_hz.iter().zip(&id.frf.coherence).filter(|(f, _)| **f >= lo && **f <= hi).map(|(_, c)| c).collect();
        let good = lines.iter().filter(|c| c.iter().all(|g| *g >= 0.9)).count();
        (good, lines.len())
    };
    let (g, n) = coherent(0.5, 50.0);
    eprintln!(
        "FRF: {} segments, {g} of {n} lines in 0.5-50 Hz with every floor's coherence >= 0.9; {:?} floor samples interpolated; {} (plots frf_magnitude, frf_coherence beside it)",
        id.frf.segments,
        id.interpolated,
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn run_iterate(a: IterateArgs) -> Result<ExitCode> {
    let ctx = context(&a.launch, a.quiet)?;
    let (_, frf) = read_frf(&a.frf, &ctx.rig)?;
    let target = read_target(&a.target, ctx.launch.rate_hz)?;
    let inverse = InverseOptions { lambda: a.lambda, min_coherence: a.min_coherence, ..InverseOptions::default() };
    let o = IterateOptions {
        iterations: a.iterations,
        gain: a.gain,
        tolerance_pct: a.tolerance,
        inverse,
        allow_clipping: a.allow_clipping,
        replays: a.replays,
    };
    let done = iterate(&ctx, &frf, &target, target.model_setpoints.clone(), &o, &a.out)?;
    let report_dir = a.out.join("report");
    iteration_report(&report_dir, &report_of(&done, ctx.dt_s(), &o))?;
    match (&done.stopped, done.converged) {
        (Some(why), _) => {
            eprintln!("stopped: {why}\nreport: {}", report_dir.join("index.html").display());
            Ok(ExitCode::from(4))
        }
        (None, c) => {
            let last = done.iterations.last().map(|i| i.rms_error_pct.clone()).unwrap_or_default();
            eprintln!(
                "{} after {} plays: RMS error {:?} % (tolerance {} %)\nreport: {}",
                if c { "converged" } else { "not converged" },
                done.iterations.len(),
                last.iter().map(|e| (e * 100.0).round() / 100.0).collect::<Vec<_>>(),
                a.tolerance,
                report_dir.join("index.html").display()
            );
            Ok(ExitCode::from(if c { 0 } else { 1 }))
        }
    }
}

fn report_of<'a>(d: &'a Iterated, dt_s: f64, o: &IterateOptions) -> IterationReport<'a> {
    let summary = serde_json::json!({
        "iterations": d.iterations.iter().map(|i| serde_json::json!({
            "k": i.k,
            "rms_error_pct": i.rms_error_pct,
            "clipped_samples": i.clipped_samples,
            "interpolated_samples": i.interpolated,
        })).collect::<Vec<_>>(),
        "converged": d.converged,
        "tolerance_pct": o.tolerance_pct,
        "gain": o.gain,
        "lambda": o.inverse.lambda,
        "min_coherence": o.inverse.min_coherence,
        "band_hz": [o.inverse.band_hz.0, o.inverse.band_hz.1],
        "open_loop_rms_error_pct": d.open_loop_error_pct,
        "stopped": d.stopped,
    });
    IterationReport {
        target: &d.reference,
        first: d.first_response.as_deref(),
        last: d.last_response.as_deref(),
        dt_s,
        errors_pct: d.iterations.iter().map(|i| i.rms_error_pct.clone()).collect(),
        open_loop_error_pct: d.open_loop_error_pct.as_deref(),
        tolerance_pct: o.tolerance_pct,
        converged: d.converged,
        stopped: d.stopped.as_deref(),
        clipped: d.iterations.iter().map(|i| i.clipped_samples).collect(),
        summary,
    }
}

fn run_play(a: PlayArgs) -> Result<ExitCode> {
    let ctx = context(&a.launch, false)?;
    let drive = drive_files::read_drive(&a.drive, ctx.launch.rate_hz)?;
    let clipped = drive.clipped_samples(&ctx.rig.actuators.map(|x| x.limits));
    let mut plan = DrivePlan::new(drive);
    let target = a.target.as_ref().map(|t| read_target(t, ctx.launch.rate_hz)).transpose()?;
    if let Some(t) = &target {
        plan.target_floors = Some(std::sync::Arc::new(t.floors_m_s2.clone()));
    }
    let (r, o) = ctx.play(plan, &ctx.launch)?;
    drive_files::write_response(&a.out, 0.0, ctx.dt_s(), &r.floors_m_s2, &r.seat_m_s2)?;
    eprintln!(
        "played {} s (clipped {clipped:?}); response {}; {:?} samples interpolated",
        o.report.ticks as f64 * ctx.dt_s(),
        a.out.display(),
        r.interpolated
    );
    if let Some(t) = &target {
        // A drive from `drive iterate` carries its pads around the target's span.
        let n = t.floors_m_s2[0].len();
        let pad = roller_hil::rig::drive::pad_samples(ctx.dt_s());
        let y = if r.floors_m_s2[0].len() == n + 2 * pad {
            roller_hil::rig::drive::target_span(&r.floors_m_s2, n, ctx.dt_s())
        } else {
            r.floors_m_s2.clone()
        };
        let band = InverseOptions::default().band_hz;
        let reference = roller_hil::rig::drive::reference(&t.floors_m_s2, ctx.dt_s(), band);
        let e = roller_hil::rig::drive::rms_error_pct(&reference, &y, ctx.dt_s(), band);
        eprintln!(
            "RMS error against the target {:?} %",
            e.iter().map(|e| (e * 100.0).round() / 100.0).collect::<Vec<_>>()
        );
        let dir = a.report.clone().unwrap_or_else(|| a.out.with_file_name("report"));
        compare_report(&ctx, &y, &reference, &dir)?;
    }
    if let Some(p) = &ctx.launch.mcap {
        eprintln!("recording: {}", p.display());
    }
    Ok(ExitCode::from(o.exit_code()))
}

/// The validation report (`compare`'s) of the response against the reference.
fn compare_report(
    ctx: &RigContext,
    response: &[Vec<f64>],
    reference: &[Vec<f64>],
    dir: &std::path::Path,
) -> Result<()> {
    use roller_hil::analysis::record::FLOORS;
    let rec = |origin: &str, cols: &[Vec<f64>]| roller_hil::record::Record {
        origin: origin.into(),
        fs_hz: 1.0 / ctx.dt_s(),
        t_s: (0..cols[0].len()).map(|k| k as f64 * ctx.dt_s()).collect(),
        columns: FLOORS.iter().zip(cols).map(|(n, c)| (n.to_string(), c.clone())).collect(),
    };
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let span_s = response[0].len() as f64 * ctx.dt_s();
    // As `run`'s rig report: above 20 Hz a rig's floor PSD peaks are its
    // sensor noise as much as the target's.
    let peaks = roller_hil::analysis::peaks::PeakOptions { f_max_hz: 20.0, ..Default::default() };
    let opt = super::run::end_of_run_options(&ctx.params, 0.0, (span_s / 2.0).clamp(1.0, 8.192), peaks);
    let tol = roller_hil::analysis::compare::Tolerances::default();
    let c = super::analyze::compare_and_report(
        &rec("rig (response)", response),
        "rig (response)",
        &rec("target (reference)", reference),
        "target (reference)",
        &opt,
        &tol,
        None,
        dir,
    )?;
    eprintln!("compare report ({}): {}", if c.pass() { "PASS" } else { "FAIL" }, dir.join("index.html").display());
    Ok(())
}

/// The current UTC date and time, ISO 8601 (for the FRF file).
fn utc_now() -> String {
    let s = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = ((s / 86_400) as i64, s % 86_400);
    // Civil from days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}
