//! Welch power spectral density, one-sided, density-scaled (MODEL.md §10).
//!
//! Periodic Hann window, 50 % overlap, per-segment mean removed, segments
//! averaged, trailing samples dropped; every bin but DC and Nyquist doubled.

use realfft::RealFftPlanner;

/// Why a PSD could not be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PsdError {
    #[error("record of {len} samples is shorter than one segment of {segment}")]
    TooShort { len: usize, segment: usize },
    #[error("segment length must be at least 2, got {0}")]
    BadSegment(usize),
    #[error("sample {index} is not finite")]
    NonFinite { index: usize },
}

/// A one-sided PSD.
#[derive(Debug, Clone, PartialEq)]
pub struct Psd {
    /// Bin frequencies, in the unit of `fs` (Hz, or rad/m for a spatial rate in rad/m).
    pub f: Vec<f64>,
    /// Density, signal unit² per unit of `f`.
    pub value: Vec<f64>,
    /// Number of averaged segments.
    pub segments: usize,
}

/// One Hann-windowed periodogram at a time, with its plan and buffers made
/// once: [`SegmentPeriodogram::add`] allocates nothing (a streaming caller
/// on a small machine must not page-fault fresh buffers per segment).
pub struct SegmentPeriodogram {
    win: Vec<f64>,
    fft: std::sync::Arc<dyn realfft::RealToComplex<f64>>,
    buf: Vec<f64>,
    spec: Vec<realfft::num_complex::Complex<f64>>,
    scratch: Vec<realfft::num_complex::Complex<f64>>,
}

impl SegmentPeriodogram {
    pub fn new(nseg: usize) -> Self {
        let win = hann(nseg);
        let fft = RealFftPlanner::<f64>::new().plan_fft_forward(nseg);
        let (buf, spec, scratch) = (fft.make_input_vec(), fft.make_output_vec(), fft.make_scratch_vec());
        Self { win, fft, buf, spec, scratch }
    }

    /// Bins of one periodogram (`nseg / 2 + 1`).
    pub fn bins(&self) -> usize {
        self.spec.len()
    }

    /// Adds `|X_k|²` of the segment `ring[head..] ++ ring[..head]` (oldest
    /// first; mean removed, Hann-windowed) to `acc`, unscaled.
    pub fn add(&mut self, ring: &[f64], head: usize, acc: &mut [f64]) {
        let n = self.win.len();
        if ring.len() != n || head >= n {
            return;
        }
        let mean = ring.iter().sum::<f64>() / n as f64;
        let ordered = ring[head..].iter().chain(&ring[..head]);
        for ((b, &v), &w) in self.buf.iter_mut().zip(ordered).zip(&self.win) {
            *b = (v - mean) * w;
        }
        // The buffers were sized by the plan, so processing cannot fail.
        if self.fft.process_with_scratch(&mut self.buf, &mut self.spec, &mut self.scratch).is_ok() {
            for (a, c) in acc.iter_mut().zip(&self.spec) {
                *a += c.norm_sqr();
            }
        }
    }
}

/// The periodic Hann window of `n` samples.
pub fn hann(n: usize) -> Vec<f64> {
    (0..n).map(|k| 0.5 * (1.0 - (2.0 * std::f64::consts::PI * k as f64 / n as f64).cos())).collect()
}

/// Welch PSD of `x` sampled at `fs`, segments of `nseg` samples.
pub fn welch(x: &[f64], fs: f64, nseg: usize) -> Result<Psd, PsdError> {
    if nseg < 2 {
        return Err(PsdError::BadSegment(nseg));
    }
    if x.len() < nseg {
        return Err(PsdError::TooShort { len: x.len(), segment: nseg });
    }
    if let Some(index) = x.iter().position(|v| !v.is_finite()) {
        return Err(PsdError::NonFinite { index });
    }
    let win = hann(nseg);
    let wss: f64 = win.iter().map(|w| w * w).sum();
    let scale = 1.0 / (fs * wss);
    let mut planner = RealFftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(nseg);
    let mut buf = fft.make_input_vec();
    let mut spec = fft.make_output_vec();
    let nbins = nseg / 2 + 1;
    let mut acc = vec![0.0; nbins];
    let step = nseg / 2;
    let mut segments = 0;
    let mut start = 0;
    while start + nseg <= x.len() {
        let seg = &x[start..start + nseg];
        let mean = seg.iter().sum::<f64>() / nseg as f64;
        for (b, (&v, &w)) in buf.iter_mut().zip(seg.iter().zip(&win)) {
            *b = (v - mean) * w;
        }
        // The buffers were sized by the plan, so processing cannot fail.
        if fft.process(&mut buf, &mut spec).is_ok() {
            for (a, c) in acc.iter_mut().zip(&spec) {
                *a += c.norm_sqr();
            }
        }
        segments += 1;
        start += step.max(1);
    }
    let nyquist = if nseg.is_multiple_of(2) { Some(nbins - 1) } else { None };
    let value = acc
        .iter()
        .enumerate()
        .map(|(k, a)| {
            let one_sided = if k == 0 || Some(k) == nyquist { 1.0 } else { 2.0 };
            a * scale * one_sided / segments as f64
        })
        .collect();
    let f = (0..nbins).map(|k| k as f64 * fs / nseg as f64).collect();
    Ok(Psd { f, value, segments })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_streaming_periodogram_of_a_rotated_ring_matches_welch_on_one_segment() {
        let n = 256;
        let x: Vec<f64> = (0..n).map(|k| (0.37 * k as f64).sin() + 0.01 * (k % 7) as f64).collect();
        // The same samples as a ring whose oldest sample sits at 100.
        let head = 100;
        let mut ring = vec![0.0; n];
        for (k, v) in x.iter().enumerate() {
            ring[(head + k) % n] = *v;
        }
        let mut p = SegmentPeriodogram::new(n);
        let mut acc = vec![0.0; p.bins()];
        p.add(&ring, head, &mut acc);
        let w = welch(&x, 1.0, n).unwrap();
        let scale = 1.0 / hann(n).iter().map(|w| w * w).sum::<f64>();
        for k in 1..n / 2 {
            assert!((2.0 * acc[k] * scale - w.value[k]).abs() <= 1e-12 * w.value[k].max(1e-300) + 1e-15, "bin {k}");
        }
    }

    #[test]
    fn model_md_test_vector() {
        let x: Vec<f64> = (0..64)
            .map(|n| {
                let n = n as f64;
                (0.2 * std::f64::consts::PI * n).sin() + 0.5 * (0.54 * std::f64::consts::PI * n).cos() + 0.01 * n
            })
            .collect();
        let p = welch(&x, 10.0, 16).unwrap();
        let want = [6.4844381284e-2, 4.3360140706e-1, 4.3411249700e-1, 3.5489523500e-2];
        for (k, w) in want.iter().enumerate() {
            assert!(((p.value[k] - w) / w).abs() < 1e-9, "bin {k}: {} vs {w}", p.value[k]);
        }
    }

    #[test]
    fn parseval_for_white_noise() {
        // A deterministic pseudo-random sequence; the PSD integral is its variance.
        let mut s = 12345u64;
        let x: Vec<f64> = (0..100_000)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect();
        let p = welch(&x, 1000.0, 1000).unwrap();
        let df = p.f[1] - p.f[0];
        let integral: f64 = p.value.iter().sum::<f64>() * df;
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64;
        assert!((integral / var - 1.0).abs() < 0.01, "{integral} vs {var}");
    }

    #[test]
    fn rejects_bad_input() {
        assert_eq!(welch(&[1.0; 10], 1.0, 16), Err(PsdError::TooShort { len: 10, segment: 16 }));
        let mut x = vec![0.0; 32];
        x[7] = f64::NAN;
        assert_eq!(welch(&x, 1.0, 16), Err(PsdError::NonFinite { index: 7 }));
    }
}
