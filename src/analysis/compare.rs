//! Measured-versus-simulated comparison: weighted-RMS deviation and matched
//! resonance peaks per signal, judged against tolerances.

use super::peaks::{self, PeakMatch};
use super::record::RecordAnalysis;
use super::weighting::Weighting;

/// Pass/fail limits (defaults: 15 % weighted RMS, 0.2 Hz peak frequency).
#[derive(Debug, Clone, PartialEq)]
pub struct Tolerances {
    /// Largest allowed |simulated − measured| / measured weighted RMS, %.
    pub weighted_rms_pct: f64,
    /// Largest allowed frequency error of a matched peak, Hz.
    pub peak_frequency_hz: f64,
    /// A simulated peak farther than this from a measured one does not match it, Hz.
    pub peak_search_radius_hz: f64,
    /// Whether a measured peak without a simulated counterpart fails the signal.
    pub unmatched_peaks_fail: bool,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self { weighted_rms_pct: 15.0, peak_frequency_hz: 0.2, peak_search_radius_hz: 1.0, unmatched_peaks_fail: false }
    }
}

/// The verdict on one signal.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalComparison {
    pub name: String,
    pub weighting: Weighting,
    pub measured_weighted_rms: f64,
    pub simulated_weighted_rms: f64,
    /// `(simulated − measured) / measured`, %.
    pub deviation_pct: f64,
    pub rms_pass: bool,
    /// Measured peaks, each with its nearest simulated peak.
    pub peaks: Vec<PeakMatch>,
    /// The matched-peak tolerance applied: `peak_frequency_hz`, or one bin
    /// of the coarser of the two PSDs when that is wider (a peak is located
    /// to a bin, so a tighter tolerance would fail a one-bin difference).
    pub peak_tolerance_hz: f64,
    pub peaks_pass: bool,
}

impl SignalComparison {
    pub fn pass(&self) -> bool {
        self.rms_pass && self.peaks_pass
    }
}

/// The verdict on a pair of records.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub signals: Vec<SignalComparison>,
    /// Signals of the measured record the simulated one lacks.
    pub missing_in_simulated: Vec<String>,
}

impl Comparison {
    pub fn pass(&self) -> bool {
        !self.signals.is_empty() && self.signals.iter().all(SignalComparison::pass)
    }
}

/// Compares the signals both analyses share (or only `only`, when given).
pub fn compare(
    measured: &RecordAnalysis,
    simulated: &RecordAnalysis,
    tol: &Tolerances,
    only: Option<&[String]>,
) -> Comparison {
    let mut signals = Vec::new();
    let mut missing = Vec::new();
    for m in &measured.signals {
        if only.is_some_and(|o| !o.contains(&m.name)) {
            continue;
        }
        let Some(s) = simulated.signal(&m.name) else {
            missing.push(m.name.clone());
            continue;
        };
        let deviation_pct = if m.weighted_rms > 0.0 {
            (s.weighted_rms - m.weighted_rms) / m.weighted_rms * 100.0
        } else if s.weighted_rms == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        let matches = peaks::match_peaks(&m.peaks, &s.peaks, tol.peak_search_radius_hz);
        let bin = |f: &[f64]| if f.len() > 1 { f[1] - f[0] } else { 0.0 };
        let peak_tolerance_hz = tol.peak_frequency_hz.max(bin(&m.psd.f)).max(bin(&s.psd.f));
        let peaks_pass = matches.iter().all(|pm| match pm.df_hz() {
            Some(df) => df.abs() <= peak_tolerance_hz + 1e-9,
            None => !tol.unmatched_peaks_fail,
        });
        signals.push(SignalComparison {
            name: m.name.clone(),
            weighting: m.weighting,
            measured_weighted_rms: m.weighted_rms,
            simulated_weighted_rms: s.weighted_rms,
            deviation_pct,
            rms_pass: deviation_pct.abs() <= tol.weighted_rms_pct,
            peaks: matches,
            peak_tolerance_hz,
            peaks_pass,
        });
    }
    Comparison { signals, missing_in_simulated: missing }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::metrics::SpectralPoint;
    use crate::analysis::peaks::Peak;
    use crate::analysis::psd::Psd;
    use crate::analysis::record::{SignalAnalysis, Source};

    /// One signal whose only peak is at `f_hz`, on a PSD with `bin_hz` bins.
    fn analysis(f_hz: f64, bin_hz: f64) -> RecordAnalysis {
        let f: Vec<f64> = (0..100).map(|k| k as f64 * bin_hz).collect();
        let signal = SignalAnalysis {
            name: "seat".into(),
            weighting: Weighting::Wk,
            source: Source::Column,
            weighted_rms: 1.0,
            vdv: 1.0,
            mtvv: 1.0,
            crest_factor: 3.0,
            rms: 1.0,
            band_max: None,
            peaks: vec![Peak { at: SpectralPoint { f_hz, psd: 1.0 }, prominence_db: 10.0 }],
            psd: Psd { value: vec![0.0; f.len()], f, segments: 4 },
            fit_residual_rms: None,
        };
        RecordAnalysis { fs_hz: 1000.0, window_s: (0.0, 10.0), signals: vec![signal] }
    }

    #[test]
    fn a_one_bin_peak_difference_passes_a_tolerance_tighter_than_the_bin() {
        // Regression: the rig report failed 16.82 against 16.49 Hz with
        // 0.33 Hz bins and a 0.2 Hz tolerance, on a closed loop within 0.3 %.
        let tol = Tolerances::default();
        let bin = 1.0 / 3.0;
        let one_bin = compare(&analysis(16.0 + bin, bin), &analysis(16.0, bin), &tol, None);
        assert!((one_bin.signals[0].peak_tolerance_hz - bin).abs() < 1e-12);
        assert!(one_bin.pass(), "{:?}", one_bin.signals[0]);
        let two_bins = compare(&analysis(16.0 + 2.0 * bin, bin), &analysis(16.0, bin), &tol, None);
        assert!(!two_bins.pass());
        // With fine bins the configured tolerance rules.
        let fine = compare(&analysis(16.3, 0.05), &analysis(16.0, 0.05), &tol, None);
        assert!((fine.signals[0].peak_tolerance_hz - 0.2).abs() < 1e-12 && !fine.pass());
    }
}
