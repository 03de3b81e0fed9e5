//! Analysis of a whole record (MODEL.md §9–§10): per acceleration channel,
//! the weighting, weighted RMS / VDV / MTVV / crest factor, unweighted RMS,
//! Welch PSD, paper band maximum and resonance peaks; cab pitch and roll are
//! derived from the four floor channels when they are not columns.
//!
//! Pure: a parsed [`Record`] in, numbers out.

use super::kinematics::{FloorKinematics, KinematicsError, SensorXY};
use super::metrics::{self, PAPER_BAND_HZ, SpectralPoint};
use super::peaks::{self, Peak, PeakOptions};
use super::psd::{self, Psd};
use super::weighting::{self, Weighting};
use crate::record::Record;

pub const PITCH: &str = "cab_pitch_accel_rad_s2";
pub const ROLL: &str = "cab_roll_accel_rad_s2";
pub const FLOORS: [&str; 4] = ["floor1_accel_m_s2", "floor2_accel_m_s2", "floor3_accel_m_s2", "floor4_accel_m_s2"];

/// How pitch and roll are obtained when derived from the floor sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kinematics {
    Pairs,
    LeastSquares,
}

/// Where a signal came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Column,
    DerivedPairs,
    DerivedLsq,
}

impl Source {
    pub fn name(self) -> &'static str {
        match self {
            Source::Column => "column",
            Source::DerivedPairs => "derived-pairs",
            Source::DerivedLsq => "derived-lsq",
        }
    }
}

/// Options of [`analyze`].
#[derive(Debug, Clone, PartialEq)]
pub struct AnalyzeOptions {
    /// Start of the analysed window after the record's first sample, s.
    pub skip_s: f64,
    /// Window length, s; `None` runs to the end.
    pub duration_s: Option<f64>,
    /// Welch segment length, s.
    pub segment_s: f64,
    /// Per-column weighting overrides.
    pub weighting_overrides: Vec<(String, Weighting)>,
    pub kinematics: Kinematics,
    /// Floor sensor positions (from the rig), for deriving pitch and roll.
    pub sensors: [SensorXY; 4],
    pub peaks: PeakOptions,
    /// Running-RMS window of MTVV, s.
    pub mtvv_tau_s: f64,
}

impl AnalyzeOptions {
    /// MODEL.md §10–§11's defaults: the first 5 s skipped, to the end, 10 s
    /// Welch segments (Δf = 0.1 Hz), default weightings, pair kinematics,
    /// default peak picking, a 1 s MTVV window.
    pub fn standard(sensors: [SensorXY; 4]) -> Self {
        Self {
            skip_s: 5.0,
            duration_s: None,
            segment_s: 10.0,
            weighting_overrides: Vec::new(),
            kinematics: Kinematics::Pairs,
            sensors,
            peaks: PeakOptions::default(),
            mtvv_tau_s: 1.0,
        }
    }
}

/// Everything computed for one channel.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalAnalysis {
    pub name: String,
    pub weighting: Weighting,
    pub source: Source,
    pub weighted_rms: f64,
    pub vdv: f64,
    pub mtvv: f64,
    pub crest_factor: f64,
    /// RMS of the unweighted signal.
    pub rms: f64,
    pub band_max: Option<SpectralPoint>,
    pub peaks: Vec<Peak>,
    /// PSD of the unweighted signal.
    pub psd: Psd,
    /// Rigid-plane fit residual RMS over the window, m/s² (derived signals only).
    pub fit_residual_rms: Option<f64>,
}

/// The analysis of a record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordAnalysis {
    pub fs_hz: f64,
    /// `[t0, t1)` of the analysed window, s.
    pub window_s: (f64, f64),
    pub signals: Vec<SignalAnalysis>,
}

impl RecordAnalysis {
    pub fn signal(&self, name: &str) -> Option<&SignalAnalysis> {
        self.signals.iter().find(|s| s.name == name)
    }
}

/// Why a record could not be analysed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum AnalysisError {
    #[error(
        "{file}: window {t0:.3}..{t1:.3} s holds {len} samples, shorter than one {segment_s} s PSD segment ({segment} samples)"
    )]
    TooShort { file: String, t0: f64, t1: f64, len: usize, segment: usize, segment_s: f64 },
    #[error("{file}: no acceleration columns (names containing `accel`)")]
    NoSignals { file: String },
    #[error("{file}: --weighting names column `{column}`, which the record does not have")]
    UnknownOverride { file: String, column: String },
    #[error("{file}: floor sensor layout: {source}")]
    Sensors { file: String, source: KinematicsError },
}

/// The default weighting of a channel by its name: We for rotations, Wk for
/// vertical accelerations (seat, floor, frame).
pub fn default_weighting(name: &str) -> Weighting {
    if name.contains("pitch") || name.contains("roll") { Weighting::We } else { Weighting::Wk }
}

/// Analyses every acceleration column of `rec` over the options' window.
// Long by design: the window, the derived channels and every metric of a
// channel, in the order MODEL.md §9–§10 define them.
pub fn analyze(rec: &Record, opt: &AnalyzeOptions) -> Result<RecordAnalysis, AnalysisError> {
    let file = rec.origin.clone();
    for (col, _) in &opt.weighting_overrides {
        if rec.column(col).is_none() && !(derivable(rec) && (col == PITCH || col == ROLL)) {
            return Err(AnalysisError::UnknownOverride { file, column: col.clone() });
        }
    }
    let win = rec.window(opt.skip_s, opt.duration_s);
    let nseg = (opt.segment_s * rec.fs_hz).round() as usize;
    let dt = 1.0 / rec.fs_hz;
    let t0 = rec.t_s.get(win.start).copied().unwrap_or(rec.t_s[0] + opt.skip_s);
    let t1 = if win.is_empty() { t0 } else { rec.t_s[win.end - 1] + dt };
    if win.len() < nseg.max(2) {
        return Err(AnalysisError::TooShort { file, t0, t1, len: win.len(), segment: nseg, segment_s: opt.segment_s });
    }

    let mut channels: Vec<(String, Source, Vec<f64>, Option<f64>)> = rec
        .columns
        .iter()
        .filter(|(n, _)| n.contains("accel"))
        .map(|(n, v)| (n.clone(), Source::Column, v.clone(), None))
        .collect();
    if rec.column(PITCH).is_none() && rec.column(ROLL).is_none() && derivable(rec) {
        let kin = FloorKinematics::new(opt.sensors)
            .map_err(|source| AnalysisError::Sensors { file: file.clone(), source })?;
        let floors: Vec<&[f64]> = FLOORS.iter().filter_map(|n| rec.column(n)).collect();
        let (mut pitch, mut roll, mut res2) = (Vec::with_capacity(rec.len()), Vec::with_capacity(rec.len()), 0.0);
        for k in 0..rec.len() {
            let a = [floors[0][k], floors[1][k], floors[2][k], floors[3][k]];
            let fit = kin.fit(&a);
            if win.contains(&k) {
                res2 += fit.residual_rms_m_s2 * fit.residual_rms_m_s2;
            }
            let (p, r) = match opt.kinematics {
                Kinematics::Pairs => kin.pairs(&a),
                Kinematics::LeastSquares => (fit.pitch_rad_s2, fit.roll_rad_s2),
            };
            pitch.push(p);
            roll.push(r);
        }
        let src = match opt.kinematics {
            Kinematics::Pairs => Source::DerivedPairs,
            Kinematics::LeastSquares => Source::DerivedLsq,
        };
        let res = Some((res2 / win.len() as f64).sqrt());
        channels.push((PITCH.to_string(), src, pitch, res));
        channels.push((ROLL.to_string(), src, roll, res));
    }
    if channels.is_empty() {
        return Err(AnalysisError::NoSignals { file });
    }

    let mut signals = Vec::with_capacity(channels.len());
    for (name, source, x, fit_residual_rms) in channels {
        let weighting = opt
            .weighting_overrides
            .iter()
            .find(|(c, _)| *c == name)
            .map(|(_, w)| *w)
            .unwrap_or_else(|| default_weighting(&name));
        // Weight the whole record causally, then cut the window: the
        // filter's start-up falls into the skipped part.
        let weighted = weighting::apply_exact_causal(weighting, &x, rec.fs_hz, 10.0);
        let m = metrics::metrics(&weighted[win.clone()], rec.fs_hz, opt.mtvv_tau_s);
        let xw = &x[win.clone()];
        let p = psd::welch(xw, rec.fs_hz, nseg).map_err(|_| AnalysisError::TooShort {
            file: file.clone(),
            t0,
            t1,
            len: xw.len(),
            segment: nseg,
            segment_s: opt.segment_s,
        })?;
        signals.push(SignalAnalysis {
            band_max: metrics::band_max(&p, PAPER_BAND_HZ.0, PAPER_BAND_HZ.1),
            peaks: peaks::find_peaks(&p, &opt.peaks),
            name,
            weighting,
            source,
            weighted_rms: m.rms,
            vdv: m.vdv,
            mtvv: m.mtvv,
            crest_factor: m.crest_factor,
            rms: metrics::rms(xw),
            psd: p,
            fit_residual_rms,
        });
    }
    Ok(RecordAnalysis { fs_hz: rec.fs_hz, window_s: (t0, t1), signals })
}

fn derivable(rec: &Record) -> bool {
    FLOORS.iter().all(|n| rec.column(n).is_some())
}
