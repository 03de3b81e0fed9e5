//! ISO 2631-1 vibration metrics of a (weighted) acceleration record:
//! RMS (eq. 36), VDV, MTVV (1 s running RMS), crest factor; plus the PSD
//! band maximum of the paper's Tables 5 and 8. Batch functions take slices;
//! [`RunningMetrics`] does the same per sample with preallocated state.

use super::psd::Psd;

/// The metrics of one weighted signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metrics {
    /// `√(mean a²)`.
    pub rms: f64,
    /// `(∫a⁴ dt)^¼`.
    pub vdv: f64,
    /// Largest 1 s running RMS (rectangular window, linear integration).
    pub mtvv: f64,
    /// `max|a| / rms`.
    pub crest_factor: f64,
}

/// Batch metrics of `a` sampled at `fs_hz`, running window `tau_s`.
pub fn metrics(a: &[f64], fs_hz: f64, tau_s: f64) -> Metrics {
    let mut r = RunningMetrics::new(fs_hz, tau_s);
    for &v in a {
        r.push(v);
    }
    r.metrics()
}

/// RMS of a slice.
pub fn rms(a: &[f64]) -> f64 {
    if a.is_empty() {
        return 0.0;
    }
    (a.iter().map(|v| v * v).sum::<f64>() / a.len() as f64).sqrt()
}

/// Streaming metrics: O(1) per sample, no allocation after `new`.
#[derive(Debug, Clone)]
pub struct RunningMetrics {
    dt_s: f64,
    n: u64,
    sum2: f64,
    sum4: f64,
    peak: f64,
    ring: Vec<f64>,
    head: usize,
    window_sum2: f64,
    max_window_ms: f64,
}

impl RunningMetrics {
    pub fn new(fs_hz: f64, tau_s: f64) -> Self {
        let len = ((tau_s * fs_hz).round() as usize).max(1);
        Self {
            dt_s: 1.0 / fs_hz,
            n: 0,
            sum2: 0.0,
            sum4: 0.0,
            peak: 0.0,
            ring: vec![0.0; len],
            head: 0,
            window_sum2: 0.0,
            max_window_ms: 0.0,
        }
    }

    /// Adds one sample. Real-time safe.
    #[inline]
    pub fn push(&mut self, a: f64) {
        let a2 = a * a;
        self.n += 1;
        self.sum2 += a2;
        self.sum4 += a2 * a2;
        self.peak = self.peak.max(a.abs());
        let old = self.ring[self.head];
        self.ring[self.head] = a2;
        self.head = (self.head + 1) % self.ring.len();
        self.window_sum2 += a2 - old;
        // Only full windows count toward MTVV.
        if self.n >= self.ring.len() as u64 {
            // Re-sum once per lap so rounding cannot drift over long records.
            if self.head == 0 {
                self.window_sum2 = self.ring.iter().sum();
            }
            self.max_window_ms = self.max_window_ms.max(self.window_sum2 / self.ring.len() as f64);
        }
    }

    pub fn metrics(&self) -> Metrics {
        let rms = if self.n > 0 { (self.sum2 / self.n as f64).sqrt() } else { 0.0 };
        Metrics {
            rms,
            vdv: (self.sum4 * self.dt_s).powf(0.25),
            mtvv: self.max_window_ms.max(0.0).sqrt(),
            crest_factor: if rms > 0.0 { self.peak / rms } else { 0.0 },
        }
    }
}

/// A PSD value at a frequency.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpectralPoint {
    pub f_hz: f64,
    pub psd: f64,
}

/// Largest PSD value with `lo ≤ f ≤ hi` (the paper's 0.79–2.6 Hz band).
pub fn band_max(p: &Psd, lo_hz: f64, hi_hz: f64) -> Option<SpectralPoint> {
    p.f.iter()
        .zip(&p.value)
        .filter(|(f, _)| **f >= lo_hz - 1e-9 && **f <= hi_hz + 1e-9)
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(f, v)| SpectralPoint { f_hz: *f, psd: *v })
}

/// The paper's band for Tables 5 and 8, Hz.
pub const PAPER_BAND_HZ: (f64, f64) = (0.79, 2.6);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::weighting::{Weighting, apply_exact};

    #[test]
    fn model_md_4hz_sine_vector() {
        let fs = 1000.0;
        let x: Vec<f64> = (0..60_000).map(|k| (2.0 * std::f64::consts::PI * 4.0 * k as f64 / fs).sin()).collect();
        let w = apply_exact(Weighting::Wk, &x, fs);
        let m = metrics(&w, fs, 1.0);
        assert!((m.rms - 0.683900).abs() < 5e-7, "a_w {}", m.rms);
        assert!((m.vdv - 2.106461).abs() < 5e-6, "VDV {}", m.vdv);
        assert!((m.crest_factor - 2f64.sqrt()).abs() < 1e-3, "crest {}", m.crest_factor);
        assert!((m.mtvv - m.rms).abs() < 1e-6, "a steady sine has MTVV = RMS");
    }

    #[test]
    fn mtvv_finds_the_loudest_second() {
        let fs = 100.0;
        let mut a = vec![0.1; 1000];
        for v in &mut a[400..500] {
            *v = 2.0;
        }
        let m = metrics(&a, fs, 1.0);
        assert!((m.mtvv - 2.0).abs() < 1e-12, "{}", m.mtvv);
        assert!(m.rms < 0.7);
    }
}
