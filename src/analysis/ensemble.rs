//! Statistics over an ensemble of runs (MODEL.md §12): rubber travel and
//! every compaction run are chaotic, so one run is one sample. Per signal
//! this gives the mean, the sample standard deviation, min–max and a 95 %
//! confidence interval of the mean (Student t) of weighted RMS, VDV and the
//! paper-band PSD maximum, and an ensemble-mean analysis (the bin-wise mean
//! PSD, its band maximum and peaks) for plots and comparisons.
//!
//! Pure: analyses in, numbers out. It never runs a model or reads a file.

use statrs::distribution::{ContinuousCDF, StudentsT};

use super::metrics::{self, PAPER_BAND_HZ};
use super::peaks::{self, PeakOptions};
use super::psd::Psd;
use super::record::{RecordAnalysis, SignalAnalysis};

/// Two-sided 95 % quantile of Student's t with `df` degrees of freedom:
/// the half-width of the mean's interval is `t·s/√n` with `df = n − 1`.
pub fn student_t_975(df: usize) -> f64 {
    if df == 0 {
        return f64::NAN;
    }
    // `StudentsT::new` only refuses a non-positive scale or freedom.
    match StudentsT::new(0.0, 1.0, df as f64) {
        Ok(t) => t.inverse_cdf(0.975),
        Err(_) => f64::NAN,
    }
}

/// The spread of one quantity over an ensemble.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    /// Members.
    pub n: usize,
    pub mean: f64,
    /// Sample standard deviation (n − 1 in the denominator); NaN for n < 2.
    pub sd: f64,
    pub min: f64,
    pub max: f64,
    /// 95 % confidence interval of the mean, Student t; NaN for n < 2.
    pub ci95: (f64, f64),
}

impl Spread {
    /// The spread of `samples`; `None` when there are none.
    pub fn of(samples: &[f64]) -> Option<Self> {
        let n = samples.len();
        if n == 0 {
            return None;
        }
        let mean = samples.iter().sum::<f64>() / n as f64;
        let (sd, half) = if n < 2 {
            (f64::NAN, f64::NAN)
        } else {
            let var = samples.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            let sd = var.sqrt();
            (sd, student_t_975(n - 1) * sd / (n as f64).sqrt())
        };
        let min = samples.iter().copied().fold(f64::INFINITY, f64::min);
        let max = samples.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Some(Self { n, mean, sd, min, max, ci95: (mean - half, mean + half) })
    }

    /// Sample standard deviation relative to the mean (coefficient of variation).
    pub fn relative_sd(&self) -> f64 {
        self.sd / self.mean.abs()
    }

    /// Whether `v` lies in the 95 % interval of the mean (false when it is undefined).
    pub fn ci_contains(&self, v: f64) -> bool {
        v >= self.ci95.0 && v <= self.ci95.1
    }
}

/// The ensemble statistics of one signal.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalSpread {
    pub name: String,
    pub weighted_rms: Spread,
    pub vdv: Spread,
    /// Paper-band (0.79–2.6 Hz) PSD maximum of each member.
    pub band_max_psd: Spread,
    /// Frequency of each member's band maximum, Hz.
    pub band_max_f_hz: Spread,
}

/// An ensemble's statistics and its mean analysis.
#[derive(Debug, Clone, PartialEq)]
pub struct EnsembleAnalysis {
    pub members: usize,
    /// Per signal common to every member, in the first member's order.
    pub signals: Vec<SignalSpread>,
    /// Weighted RMS, VDV, MTVV, crest factor and RMS are the members'
    /// means; the PSD is the bin-wise mean, with its own band maximum and
    /// peaks (the expected spectrum, not one member's).
    pub mean: RecordAnalysis,
}

impl EnsembleAnalysis {
    pub fn signal(&self, name: &str) -> Option<&SignalSpread> {
        self.signals.iter().find(|s| s.name == name)
    }
}

/// Why an ensemble could not be summarised.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnsembleError {
    #[error("an ensemble needs at least one member")]
    Empty,
    #[error(
        "member {member} ({what}) differs from member 0: runs of one ensemble need the same rate, window and PSD segment"
    )]
    Mismatch { member: usize, what: &'static str },
    #[error("the members share no signal")]
    NoCommonSignal,
}

/// Summarises `members` (analyses made with the same options). Signals
/// missing from any member are left out.
pub fn summarize(members: &[RecordAnalysis], peak_opt: &PeakOptions) -> Result<EnsembleAnalysis, EnsembleError> {
    let first = members.first().ok_or(EnsembleError::Empty)?;
    for (i, m) in members.iter().enumerate().skip(1) {
        if m.fs_hz != first.fs_hz {
            return Err(EnsembleError::Mismatch { member: i, what: "sample rate" });
        }
        let (a, b) = (m.window_s.1 - m.window_s.0, first.window_s.1 - first.window_s.0);
        if (a - b).abs() > 0.5 / first.fs_hz {
            return Err(EnsembleError::Mismatch { member: i, what: "window length" });
        }
    }
    let mut signals = Vec::new();
    let mut mean_signals = Vec::new();
    for s0 in &first.signals {
        let Some(all) = members.iter().map(|m| m.signal(&s0.name)).collect::<Option<Vec<_>>>() else {
            continue;
        };
        let (spread, mean) =
            signal_stats(&all, peak_opt).map_err(|(member, what)| EnsembleError::Mismatch { member, what })?;
        signals.push(spread);
        mean_signals.push(mean);
    }
    if signals.is_empty() {
        return Err(EnsembleError::NoCommonSignal);
    }
    let mean = RecordAnalysis { fs_hz: first.fs_hz, window_s: first.window_s, signals: mean_signals };
    Ok(EnsembleAnalysis { members: members.len(), signals, mean })
}

/// One signal's spreads and mean analysis; on a PSD grid mismatch, the member.
fn signal_stats(
    all: &[&SignalAnalysis],
    peak_opt: &PeakOptions,
) -> Result<(SignalSpread, SignalAnalysis), (usize, &'static str)> {
    let s0 = all[0];
    let nan = f64::NAN;
    let pick = |f: &dyn Fn(&SignalAnalysis) -> f64| -> Spread {
        let v: Vec<f64> = all.iter().map(|s| f(s)).collect();
        Spread::of(&v).unwrap_or(Spread { n: 0, mean: nan, sd: nan, min: nan, max: nan, ci95: (nan, nan) })
    };
    let spread = SignalSpread {
        name: s0.name.clone(),
        weighted_rms: pick(&|s| s.weighted_rms),
        vdv: pick(&|s| s.vdv),
        band_max_psd: pick(&|s| s.band_max.map_or(nan, |b| b.psd)),
        band_max_f_hz: pick(&|s| s.band_max.map_or(nan, |b| b.f_hz)),
    };
    let mut value = vec![0.0; s0.psd.value.len()];
    for (i, s) in all.iter().enumerate() {
        if s.psd.f != s0.psd.f {
            return Err((i, "PSD frequency grid"));
        }
        value.iter_mut().zip(&s.psd.value).for_each(|(acc, v)| *acc += v);
    }
    let n = all.len() as f64;
    value.iter_mut().for_each(|v| *v /= n);
    let psd = Psd { f: s0.psd.f.clone(), value, segments: all.iter().map(|s| s.psd.segments).sum() };
    let mean_of = |f: &dyn Fn(&SignalAnalysis) -> f64| all.iter().map(|s| f(s)).sum::<f64>() / n;
    let mean = SignalAnalysis {
        name: s0.name.clone(),
        weighting: s0.weighting,
        source: s0.source,
        weighted_rms: spread.weighted_rms.mean,
        vdv: spread.vdv.mean,
        mtvv: mean_of(&|s| s.mtvv),
        crest_factor: mean_of(&|s| s.crest_factor),
        rms: mean_of(&|s| s.rms),
        band_max: metrics::band_max(&psd, PAPER_BAND_HZ.0, PAPER_BAND_HZ.1),
        peaks: peaks::find_peaks(&psd, peak_opt),
        psd,
        fit_residual_rms: s0.fit_residual_rms.map(|_| mean_of(&|s| s.fit_residual_rms.unwrap_or(nan))),
    };
    Ok((spread, mean))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::record::Source;
    use crate::analysis::weighting::Weighting;

    /// Two-sided 95 % quantiles: scipy.stats.t.ppf(0.975, df), SciPy 1.17.1.
    #[test]
    fn student_t_matches_reference_quantiles() {
        let want = [
            (1, 12.706204736174694),
            (2, 4.302652729749462),
            (5, 2.5705818356363146),
            (7, 2.364624251592784),
            (15, 2.131449545559776),
            (30, 2.0422724563012378),
            (100, 1.9839715185235518),
        ];
        for (df, q) in want {
            let got = student_t_975(df);
            assert!((got - q).abs() < 1e-8 * q, "df {df}: {got} vs {q}");
        }
        assert!(student_t_975(0).is_nan());
    }

    #[test]
    fn spread_of_a_known_sample() {
        // mean 5, sample variance 32/7 (n − 1 = 7).
        let s = Spread::of(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).unwrap();
        assert_eq!((s.n, s.mean, s.min, s.max), (8, 5.0, 2.0, 9.0));
        assert!((s.sd - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        let half = 2.364624251592784 * s.sd / 8f64.sqrt();
        assert!((s.ci95.1 - 5.0 - half).abs() < 1e-9 && (5.0 - s.ci95.0 - half).abs() < 1e-9);
        assert!(s.ci_contains(5.0) && !s.ci_contains(9.0));
    }

    #[test]
    fn a_single_member_has_no_interval() {
        let s = Spread::of(&[3.0]).unwrap();
        assert_eq!(s.mean, 3.0);
        assert!(s.sd.is_nan() && s.ci95.0.is_nan() && !s.ci_contains(3.0));
        assert!(Spread::of(&[]).is_none());
    }

    fn member(a_w: f64, psd: [f64; 4]) -> RecordAnalysis {
        let p = Psd { f: vec![0.5, 1.0, 1.5, 2.0], value: psd.to_vec(), segments: 2 };
        RecordAnalysis {
            fs_hz: 1000.0,
            window_s: (5.0, 15.0),
            signals: vec![SignalAnalysis {
                name: "seat_accel_m_s2".into(),
                weighting: Weighting::Wk,
                source: Source::Column,
                weighted_rms: a_w,
                vdv: 2.0 * a_w,
                mtvv: a_w,
                crest_factor: 3.0,
                rms: a_w,
                band_max: metrics::band_max(&p, PAPER_BAND_HZ.0, PAPER_BAND_HZ.1),
                peaks: vec![],
                psd: p,
                fit_residual_rms: None,
            }],
        }
    }

    #[test]
    fn the_mean_analysis_averages_psd_bins_and_finds_its_own_band_maximum() {
        let e =
            summarize(&[member(1.0, [0.0, 4.0, 1.0, 0.0]), member(3.0, [0.0, 0.0, 3.0, 0.0])], &PeakOptions::default())
                .unwrap();
        let s = e.signal("seat_accel_m_s2").unwrap();
        assert_eq!((e.members, s.weighted_rms.mean, s.vdv.mean), (2, 2.0, 4.0));
        // Members peak at 1.0 and 1.5 Hz; the mean spectrum [0, 2, 2, 0] at 1.0 Hz.
        assert_eq!((s.band_max_f_hz.min, s.band_max_f_hz.max), (1.0, 1.5));
        assert_eq!(e.mean.signals[0].psd.value, vec![0.0, 2.0, 2.0, 0.0]);
        assert_eq!(e.mean.signals[0].band_max.map(|b| b.psd), Some(2.0));
    }

    #[test]
    fn members_of_different_windows_or_grids_are_refused() {
        let mut b = member(1.0, [0.0; 4]);
        b.window_s = (5.0, 25.0);
        assert_eq!(
            summarize(&[member(1.0, [0.0; 4]), b], &PeakOptions::default()),
            Err(EnsembleError::Mismatch { member: 1, what: "window length" })
        );
        let mut c = member(1.0, [0.0; 4]);
        c.signals[0].psd.f[1] = 1.1;
        assert_eq!(
            summarize(&[member(1.0, [0.0; 4]), c], &PeakOptions::default()),
            Err(EnsembleError::Mismatch { member: 1, what: "PSD frequency grid" })
        );
        assert_eq!(summarize(&[], &PeakOptions::default()), Err(EnsembleError::Empty));
    }
}
