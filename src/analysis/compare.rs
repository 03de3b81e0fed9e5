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
pub fn compare(measured: &RecordAnalysis, simulated: &RecordAnalysis, tol: &Tolerances, only: Option<&[String]>) -> Comparison {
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
        let peaks_pass = matches.iter().all(|pm| match pm.df_hz() {
            Some(df) => df.abs() <= tol.peak_frequency_hz + 1e-12,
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
            peaks_pass,
        });
    }
    Comparison { signals, missing_in_simulated: missing }
}
