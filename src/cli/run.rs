//! `roller-hil run LAUNCH.toml`: parses the arguments, applies them over
//! the launch file and drives the library's session through its lifecycle
//! (`session::realtime`: open → start → run → stop), then reports.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;

use anyhow::Result;
use clap::Args;

use roller_hil::analysis::kinematics;
use roller_hil::config::launch::{Launch, ZenohSettings, parse_launch};
use roller_hil::config::rig::read_file;
use roller_hil::model::dynamics::Geometry;
use roller_hil::record::Record;
use roller_hil::rt::runloop::StatusRecord;
use roller_hil::session::monitor::RigMonitor;
use roller_hil::session::realtime::{self, Outcome, RunOptions, Session};
use roller_hil::session::recorder::Progress;

use super::{ModelArgs, TransportArgs};

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Launch file (see launch/*.toml and docs/launch.md).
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
    /// Serve the live view to Foxglove on HOST:PORT (overrides `[foxglove] listen`); `off` disables it.
    #[arg(long)]
    pub foxglove_listen: Option<String>,
}

/// The command line over the launch file: a script can point a session anywhere.
fn apply_overrides(launch: &mut Launch, a: &RunArgs) -> Result<()> {
    if let Some(p) = &a.record {
        launch.mcap = Some(p.clone());
    }
    match a.foxglove_listen.as_deref() {
        Some("off") => launch.foxglove = None,
        Some(addr) => launch.foxglove = Some(addr.to_string()),
        None => {}
    }
    if let Some(i) = &a.transport.can_interface {
        match launch.can.as_mut() {
            Some(c) => c.interface = i.clone(),
            None => anyhow::bail!("--can-interface {i}: the launch file has no [can] section saying what to send"),
        }
    }
    if !a.transport.zenoh_listen.is_empty() || !a.transport.zenoh_connect.is_empty() {
        let z = launch.zenoh.get_or_insert_with(|| ZenohSettings::peer(Vec::new(), Vec::new(), "rig1"));
        if !a.transport.zenoh_listen.is_empty() {
            z.listen = a.transport.zenoh_listen.clone();
        }
        if !a.transport.zenoh_connect.is_empty() {
            z.connect = a.transport.zenoh_connect.clone();
        }
    }
    Ok(())
}

/// Loop statistics once a second: a progress bar on a terminal, status
/// lines otherwise, nothing with `--quiet`.
struct StatusLines {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
}

impl StatusLines {
    fn new(quiet: bool, ticks: u64) -> Self {
        let bar = (!quiet && std::io::IsTerminal::is_terminal(&std::io::stderr())).then(|| {
            let b = indicatif::ProgressBar::new(ticks);
            b.set_style(
                indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {percent}% {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            b
        });
        Self { bar, quiet }
    }
}

impl Progress for StatusLines {
    fn status(&mut self, s: &StatusRecord) {
        if let Some(b) = &self.bar {
            b.set_position(s.ticks);
            b.set_message(format!(
                "{} lateness p99 {:.0} µs, compute p99 {:.0} µs, overruns {}, rx rejected {}",
                s.state.name(),
                s.lateness_p99_us,
                s.compute_p99_us,
                s.overruns,
                s.rx_rejected
            ));
        } else if !self.quiet {
            eprintln!(
                "[{:7.1} s] {:<9} ticks {:>7}  lateness p50 {:>5.0} p99 {:>5.0} max {:>6.0} µs  compute p99 {:>5.0} µs  overruns {}  rx rejected {}  io errors {}",
                s.t_s,
                s.state.name(),
                s.ticks,
                s.lateness_p50_us,
                s.lateness_p99_us,
                s.lateness_max_us,
                s.compute_p99_us,
                s.overruns,
                s.rx_rejected,
                s.io_errors
            );
        }
    }

    fn finish(&mut self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let launch_text = read_file(&a.launch)?;
    let mut launch = parse_launch(&a.launch, &launch_text)?;
    apply_overrides(&mut launch, &a)?;
    let (params, _, scenario) = ModelArgs::of_launch(&launch).load()?;
    let scenario = realtime::at_rate(scenario, launch.rate_hz);
    let opts = RunOptions {
        duration_s: a.duration,
        inputs: a.inputs.clone(),
        fast: a.fast,
        auto_start: a.auto_start,
        drive: None,
    };
    let mut session = Session::open(launch.clone(), &launch_text, &params, &scenario, &opts)?;
    for w in &session.terrain_warnings {
        eprintln!("warning: {w}");
    }
    if let Some(rig) = session.shaker() {
        let auto = a.auto_start || launch.shaker.as_ref().is_some_and(|s| s.auto_start);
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
    session.set_progress(Box::new(StatusLines::new(a.quiet, session.ticks())));
    session.start()?;
    eprintln!(
        "run {}: {} / {} at {} Hz ({} substeps), {} s, bus {}, overrun policy {:?}",
        launch.file.display(),
        scenario.name,
        launch.mount.name(),
        launch.rate_hz,
        scenario.substeps,
        session.duration_s(),
        session.bus_name(),
        launch.policy
    );
    session.run()?;
    let o = session.stop()?;
    report(&launch, &o);
    if let Some(csv) = &launch.csv {
        iso_summary(csv, &params, o.report.ticks as f64 * scenario.dt_tick_s);
    }
    if let (Some((g, _)), Some(m)) = (&o.rig, o.recorded.monitor.as_ref()) {
        rig_summary(g, m, launch.shaker.as_ref().and_then(|s| s.report.as_deref()), &params, scenario.dt_tick_s);
    }
    if let Some(p) = &launch.mcap {
        eprintln!(
            "recording: {} (open it in Foxglove or with `mcap`; replay it with `roller-hil replay`)",
            p.display()
        );
    }
    Ok(ExitCode::from(o.exit_code()))
}

/// The end-of-run summary on stderr: recording, real-time setup, loop
/// timing, model fault, bus counters and saturated sensors.
fn report(launch: &Launch, o: &Outcome) {
    let report = &o.report;
    if let (Some(p), Some(m)) = (&launch.mcap, o.recorded.mcap.as_ref()) {
        let drops = report.dropped_records + o.counters.log_dropped.load(Ordering::Relaxed);
        let parts = match m.parts.len() {
            0 | 1 => String::new(),
            n => format!(" and {} parts after it, to {}", n - 1, m.parts[n - 1].display()),
        };
        eprintln!("recorded {} messages to {}{parts} ({drops} dropped)", m.messages, p.display());
    }
    if let Some(f) = &o.foxglove {
        eprintln!("foxglove: served {} messages on port {} ({} dropped at its queue)", f.sent, f.port, f.dropped);
    }
    for (ok, n) in &o.rt_notes {
        eprintln!("rt setup: {}{n}", if *ok { "" } else { "warning: " });
    }
    let (lat, comp) = (&report.lateness, &report.compute);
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
    if launch.can.is_some() {
        eprintln!("bus {}: {}; loop {}", o.bus_name, o.counters.to_json(), o.loop_counters.to_json());
    }
    let clipped: Vec<String> = roller_hil::io::bridge::FULL_SCALE_CHANNELS
        .iter()
        .zip(&o.loop_counters.full_scale_samples)
        .filter_map(|(n, a)| {
            let k = a.load(Ordering::Relaxed);
            (k > 0).then(|| format!("{n} {k}"))
        })
        .collect();
    if !clipped.is_empty() {
        eprintln!(
            "warning: measured samples at full scale (a saturated accelerometer: RMS and PSD there read low): {}",
            clipped.join(", ")
        );
    }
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
                "  warning: the setpoint stream had {} gap(s) while running (longest {:.0} ms, ending at rig tick {}): the rig held through them and the lightly damped cab rang afterwards, so the comparison includes that disturbance",
                m.gaps.count, m.gaps.longest_ms, m.gaps.longest_at_tick
            );
        }
        if m.not_kept > 0 {
            eprintln!(
                "  note: the compare report covers the first {} full-gain samples; {} later ones were compared live only",
                roller_hil::session::monitor::MAX_REPORT_SAMPLES,
                m.not_kept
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
pub(super) fn end_of_run_options(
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
        sensors: kinematics::sensors_at(Geometry::new(params).floor_sensor_xy_m()),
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
