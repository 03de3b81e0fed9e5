//! The drive-iteration workflow on a live rig (MTS RPC / LMS TWR): identify
//! the rig's FRF with a noise drive, iterate drives until the rig
//! reproduces a target, play a drive. Each play is one real-time session
//! of [`Session`], so every drive goes through the rig controller (ARM,
//! START, fades, limits, watchdogs, fault ramps) as the model's motion does.
//!
//! This module wires plays, files and reports; the numbers are
//! `rig::drive`'s and `analysis::frf`'s, the files `io::drive_files`'s.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::drive::{DrivePlan, Response};
use super::realtime::{Outcome, RunError, RunOptions, Session};
use crate::analysis::frf::{self, Frf, FrfError};
use crate::config::launch::Launch;
use crate::io::drive_files::{self, DriveFileError, FrfFile, Target};
use crate::model::{Params, Scenario};
use crate::rig::description::ShakerRig;
use crate::rig::drive::{self as law, Drive, InverseOptions};
use crate::rig::state::FaultCause;

/// Why a drive workflow stopped.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(transparent)]
    File(#[from] DriveFileError),
    #[error("FRF estimate: {0}")]
    Frf(#[from] FrfError),
    #[error("{0}")]
    Report(#[from] crate::report::compare::ReportError),
    #[error("{}: the launch file drives no shaker rig (no [shaker_rig] section)", .0.display())]
    NoRig(PathBuf),
    #[error(
        "the rig never reached full gain within {0} s: is the rig (or `roller-hil rig-emulator`) running and connected?"
    )]
    NeverStarted(f64),
    #[error(
        "the rig controller faulted ({}) before the drive began, {attempts} time(s); no drive sample was played",
        cause.map_or("no cause", FaultCause::name)
    )]
    StartFaulted { cause: Option<FaultCause>, attempts: usize },
    #[error("the rig left RUNNING during the play: {0}; it was ramped to neutral by the controller")]
    Fault(String),
    #[error(
        "drive {k}: the limiter would clip {pct:.1} % of the samples of actuator {actuator} (more than 5 %); lower the target or the gain, or pass --allow-clipping"
    )]
    Clipping { k: usize, actuator: usize, pct: f64 },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

/// The launch, model and rig every play of a workflow shares.
pub struct RigContext {
    pub launch: Launch,
    pub launch_text: String,
    pub params: Params,
    pub scenario: Scenario,
    pub rig: ShakerRig,
    /// No progress lines.
    pub quiet: bool,
}

impl RigContext {
    pub fn new(launch: Launch, launch_text: String, params: Params, scenario: Scenario) -> Result<Self, DriveError> {
        let s = launch.shaker.as_ref().ok_or_else(|| DriveError::NoRig(launch.file.clone()))?;
        let rig = crate::config::shaker::load_shaker(s.file.as_deref()).map_err(RunError::from)?;
        Ok(Self { launch, launch_text, params, scenario, rig, quiet: false })
    }

    pub fn dt_s(&self) -> f64 {
        self.scenario.dt_tick_s
    }

    fn say(&self, line: &str) {
        if !self.quiet {
            eprintln!("{line}");
        }
    }

    /// Plays `plan`; the rig's response on the drive's time base. A start
    /// that faulted on a link or timing cause before drive sample 0 is
    /// tried again in a fresh session, up to [`START_ATTEMPTS`] in all:
    /// no drive sample reached the rig, and the controller ramped it to
    /// neutral. A fault during the play is never retried.
    pub fn play(&self, plan: DrivePlan, launch: &Launch) -> Result<(Response, Outcome), DriveError> {
        let mut attempt = 1;
        loop {
            let (r, o) = self.play_once(plan.clone(), launch)?;
            match r.start_fault {
                None if !r.started => return Err(DriveError::NeverStarted(plan.wait_limit_s)),
                None => return Ok((r, o)),
                Some(cause) if attempt < START_ATTEMPTS && cause.is_some_and(FaultCause::is_transient) => {
                    self.say(&format!(
                        "the rig controller faulted ({}) before the drive began: starting again ({} of {START_ATTEMPTS})",
                        cause.map_or("no cause", FaultCause::name),
                        attempt + 1
                    ));
                    attempt += 1;
                }
                Some(cause) => return Err(DriveError::StartFaulted { cause, attempts: attempt }),
            }
        }
    }

    fn play_once(&self, plan: DrivePlan, launch: &Launch) -> Result<(Response, Outcome), DriveError> {
        let wait = plan.wait_limit_s;
        let opts = RunOptions { auto_start: true, drive: Some(plan), ..RunOptions::default() };
        let mut s = Session::open(launch.clone(), &self.launch_text, &self.params, &self.scenario, &opts)?;
        s.start()?;
        s.run()?;
        let o = s.stop()?;
        let r = o.recorded.response.clone().ok_or(DriveError::NeverStarted(wait))?;
        if let Some(f) = &r.fault {
            return Err(DriveError::Fault(f.clone()));
        }
        Ok((r, o))
    }

    /// The launch with its per-run recordings off (an iteration writes its
    /// own drive and response files; each play would overwrite them).
    fn quiet_launch(&self) -> Launch {
        let mut l = self.launch.clone();
        (l.mcap, l.csv, l.foxglove) = (None, None, None);
        if let Some(c) = l.can.as_mut() {
            c.candump_log = None;
        }
        l
    }

    fn limits(&self) -> [crate::rig::limiter::Limits; 4] {
        self.rig.actuators.map(|a| a.limits)
    }
}

/// Starts of one play at most when the controller faulted on a transient
/// cause before the drive began: the single-vCPU vcan guest beside a busy
/// host stalls for up to 400 ms (floor bursts of 406 frames), longer than
/// a 50 ms feedback timeout, now and then during a 2 s fade-in.
pub const START_ATTEMPTS: usize = 3;

/// `drive identify` settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentifyOptions {
    pub duration_s: f64,
    /// Fraction of each actuator limit the noise may use.
    pub level: f64,
    pub band_hz: (f64, f64),
    /// Welch segment, s.
    pub segment_s: f64,
    pub seed: u64,
}

impl Default for IdentifyOptions {
    fn default() -> Self {
        Self { duration_s: 120.0, level: 0.3, band_hz: (0.5, 50.0), segment_s: 8.192, seed: 1 }
    }
}

/// What identification measured.
pub struct Identified {
    pub file: FrfFile,
    pub frf: Frf,
    pub interpolated: [usize; 2],
}

/// Drives noise on all four actuators and estimates the 4×4 H1 FRF.
pub fn identify(ctx: &RigContext, o: &IdentifyOptions, date_utc: String) -> Result<Identified, DriveError> {
    let dt = ctx.dt_s();
    let n = (o.duration_s / dt).round() as usize;
    let drive = law::noise_drive(&ctx.limits(), o.level, n, dt, o.band_hz, o.seed);
    let rms: Vec<f64> = drive.disp_m.iter().map(|d| (d.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt()).collect();
    ctx.say(&format!(
        "identify: {:.1} s of noise in {}-{} Hz at {:.0} % of the limits, drive RMS {:?} mm",
        o.duration_s,
        o.band_hz.0,
        o.band_hz.1,
        100.0 * o.level,
        rms.iter().map(|r| (r * 1e4).round() / 10.0).collect::<Vec<_>>()
    ));
    let (r, _) = ctx.play(DrivePlan::new(drive.clone()), &ctx.quiet_launch())?;
    let nseg = ((o.segment_s / dt).round() as usize).max(64);
    let xs: Vec<&[f64]> = drive.disp_m.iter().map(Vec::as_slice).collect();
    let ys: Vec<&[f64]> = r.floors_m_s2.iter().map(Vec::as_slice).collect();
    let frf = frf::estimate_h1(&xs, &ys, 1.0 / dt, nseg)?;
    let file = FrfFile::new(&frf, &ctx.rig, 1.0 / dt, rms, date_utc);
    Ok(Identified { file, frf, interpolated: r.interpolated })
}

/// `drive iterate` settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterateOptions {
    pub iterations: usize,
    /// β of the update law.
    pub gain: f64,
    /// Per-channel RMS error to stop at, %.
    pub tolerance_pct: f64,
    pub inverse: InverseOptions,
    pub allow_clipping: bool,
    /// Plays of a drive again at most when a play lost more than
    /// [`MAX_LOST_FRACTION`] of its floor samples.
    pub replays: usize,
}

/// One iteration's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Iteration {
    pub k: usize,
    pub rms_error_pct: Vec<f64>,
    pub clipped_samples: [usize; 4],
    pub interpolated: [usize; 2],
}

/// What iterating did, including where and why it stopped early.
#[derive(Debug, Clone, PartialEq)]
pub struct Iterated {
    pub iterations: Vec<Iteration>,
    pub converged: bool,
    /// The error of the model's own setpoints played open loop, when the
    /// target carries them (`simulate` output).
    pub open_loop_error_pct: Option<Vec<f64>>,
    pub stopped: Option<String>,
    /// What was reproduced: the target in the corrected band, its ends faded.
    pub reference: Vec<Vec<f64>>,
    /// First and last responses, for the report.
    pub first_response: Option<Vec<Vec<f64>>>,
    pub last_response: Option<Vec<Vec<f64>>>,
}

/// Iterates drives until every floor channel is within the tolerance or
/// the iterations are spent; writes `drive_k.csv` and `response_k.csv`
/// into `out`. A fault stops it: what was done is returned with why.
pub fn iterate(
    ctx: &RigContext,
    frf: &Frf,
    target: &Target,
    model_setpoints: Option<Drive>,
    o: &IterateOptions,
    out: &Path,
) -> Result<Iterated, DriveError> {
    std::fs::create_dir_all(out).map_err(|source| DriveError::Io { path: out.to_path_buf(), source })?;
    let dt = ctx.dt_s();
    let r = &law::reference(&target.floors_m_s2, dt, o.inverse.band_hz);
    let mut done = Iterated {
        iterations: Vec::new(),
        converged: false,
        open_loop_error_pct: None,
        stopped: None,
        reference: r.clone(),
        first_response: None,
        last_response: None,
    };
    let launch = ctx.quiet_launch();
    let n = r.first().map_or(0, Vec::len);
    let padded_target = Arc::new(law::padded(r, dt));
    let plan = |d: &Drive| DrivePlan { target_floors: Some(Arc::clone(&padded_target)), ..DrivePlan::new(d.clone()) };
    if let Some(m) = model_setpoints {
        // The model's setpoints, padded like every drive (the rig at rest
        // before and after them).
        let [a, b, c, e] = <[Vec<f64>; 4]>::try_from(law::padded(&m.disp_m, dt)).unwrap_or_default();
        match play_span(ctx, plan(&Drive { dt_s: m.dt_s, disp_m: [a, b, c, e] }), &launch, r, o.inverse.band_hz) {
            Ok((_, _, err)) => done.open_loop_error_pct = Some(err),
            Err(e) => return Ok(stopped(done, "the open-loop play of the model's setpoints", e)),
        }
        ctx.say(&format!(
            "open loop (the model's setpoints): RMS error {:?} %",
            rounded(done.open_loop_error_pct.as_deref())
        ));
    }
    let mut d = law::first_drive(frf, r, dt, &o.inverse);
    for k in 0..=o.iterations {
        let clipped = d.clipped_samples(&ctx.limits());
        if let Some((i, &c)) = clipped.iter().enumerate().max_by_key(|(_, c)| **c) {
            let pct = 100.0 * c as f64 / d.len().max(1) as f64;
            if pct > 5.0 && !o.allow_clipping {
                let e = DriveError::Clipping { k, actuator: i + 1, pct };
                return Ok(stopped(done, &format!("drive {k} (refused before it played)"), e));
            }
        }
        drive_files::write_drive(&out.join(format!("drive_{k}.csv")), &d, target.t0_s - law::PAD_S)?;
        let (resp, y, err) = match play_whole(ctx, || plan(&d), &launch, (r, o.inverse.band_hz), k, o.replays) {
            Ok(x) => x,
            Err(e) => return Ok(stopped(done, &format!("iteration {k}"), e)),
        };
        let seat = law::target_span(std::slice::from_ref(&resp.seat_m_s2), n, dt).remove(0);
        drive_files::write_response(&out.join(format!("response_{k}.csv")), target.t0_s, dt, &y, &seat)?;
        ctx.say(&format!(
            "iteration {k}: RMS error {:?} %, clipped {clipped:?}, interpolated {:?} (largest floor burst {} frames, {} lost)",
            rounded(Some(&err)),
            resp.interpolated,
            resp.floor_burst_max,
            resp.floor_samples_dropped
        ));
        if k == 0 {
            done.first_response = Some(y.clone());
        }
        done.last_response = Some(y.clone());
        done.iterations.push(Iteration {
            k,
            rms_error_pct: err.clone(),
            clipped_samples: clipped,
            interpolated: resp.interpolated,
        });
        if err.iter().all(|e| *e <= o.tolerance_pct) {
            done.converged = true;
            break;
        }
        if k < o.iterations {
            let e: Vec<Vec<f64>> =
                r.iter().zip(&y).map(|(a, b)| a.iter().zip(b).map(|(x, y)| x - y).collect()).collect();
            d = law::next_drive(frf, &d, &e, o.gain, &o.inverse);
        }
    }
    Ok(done)
}

/// A play's response, its floors on the target's span (pads cut off), and
/// their RMS error per channel, %.
type Played = (Response, Vec<Vec<f64>>, Vec<f64>);

/// A play that lost more than this fraction of its measured floor samples
/// (filled by interpolation) is played again before the drive is updated
/// from it: the update would fit the gaps, not the rig. Seen on a loaded
/// 2-core host: 600-2400 of 10 000 samples lost in one play, 40-350 in the next.
const MAX_LOST_FRACTION: f64 = 0.02;
/// [`play_span`], played again (up to `replays` times) while the response
/// lost more than [`MAX_LOST_FRACTION`] of its floor samples; the last play
/// stands, and its count is reported with it.
fn play_whole(
    ctx: &RigContext,
    plan: impl Fn() -> DrivePlan,
    launch: &Launch,
    (r, band_hz): (&[Vec<f64>], (f64, f64)),
    k: usize,
    replays: usize,
) -> Result<Played, DriveError> {
    let mut played = play_span(ctx, plan(), launch, r, band_hz)?;
    for again in 1..=replays {
        let samples = played.0.floors_m_s2.first().map_or(0, Vec::len).max(1);
        let lost = played.0.interpolated.iter().copied().max().unwrap_or(0);
        if (lost as f64) <= MAX_LOST_FRACTION * samples as f64 {
            break;
        }
        ctx.say(&format!(
            "iteration {k}: the play lost {lost} of {samples} floor samples (more than {:.0} %; largest floor burst {} frames, {} lost): playing it again ({} of {})",
            MAX_LOST_FRACTION * 100.0,
            played.0.floor_burst_max,
            played.0.floor_samples_dropped,
            again + 1,
            replays + 1
        ));
        played = play_span(ctx, plan(), launch, r, band_hz)?;
    }
    Ok(played)
}

/// Plays `plan`: see [`Played`]; the error is against `r` in `band_hz`.
fn play_span(
    ctx: &RigContext,
    plan: DrivePlan,
    launch: &Launch,
    r: &[Vec<f64>],
    band_hz: (f64, f64),
) -> Result<Played, DriveError> {
    let dt = ctx.dt_s();
    let (resp, _) = ctx.play(plan, launch)?;
    let y = law::target_span(&resp.floors_m_s2, r.first().map_or(0, Vec::len), dt);
    let err = law::rms_error_pct(r, &y, dt, band_hz);
    Ok((resp, y, err))
}

fn stopped(mut done: Iterated, at: &str, e: DriveError) -> Iterated {
    done.stopped = Some(format!("{at}: {e}"));
    done
}

fn rounded(v: Option<&[f64]>) -> Vec<f64> {
    v.unwrap_or(&[]).iter().map(|x| (x * 100.0).round() / 100.0).collect()
}
