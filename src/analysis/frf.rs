//! Multiple-input frequency response estimation: the H1 estimator
//! `H = G_yx G_xx⁻¹` from Welch-averaged auto- and cross-spectra (Hann
//! segments, 50 % overlap, mean removed per segment), with the multiple
//! coherence of each output. This is how a four-poster rig's 4×4 FRF
//! (floor acceleration per actuator displacement) is identified from
//! uncorrelated random drives (Bendat & Piersol, *Random Data*, ch. 7).
//!
//! Pure: sampled signals in, spectra out; no files.

use nalgebra::{Complex, DMatrix};
use realfft::RealFftPlanner;

use super::psd::hann;

pub type C64 = Complex<f64>;

/// Why an FRF could not be estimated.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FrfError {
    #[error("no inputs or no outputs")]
    Empty,
    #[error("signal {index} has {len} samples, signal 0 has {expected}")]
    Lengths { index: usize, len: usize, expected: usize },
    #[error("{len} samples are fewer than two segments of {segment}")]
    TooShort { len: usize, segment: usize },
    #[error("signal {signal}, sample {index} is not finite")]
    NonFinite { signal: usize, index: usize },
}

/// An estimated FRF on the Welch line grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Frf {
    pub f_hz: Vec<f64>,
    /// Per line, outputs × inputs.
    pub h: Vec<DMatrix<C64>>,
    /// Per line, the multiple coherence of each output (0..1); 0 at DC and
    /// where the input spectral matrix is singular.
    pub coherence: Vec<Vec<f64>>,
    /// Averaged segments.
    pub segments: usize,
}

impl Frf {
    pub fn inputs(&self) -> usize {
        self.h.first().map_or(0, |m| m.ncols())
    }

    pub fn outputs(&self) -> usize {
        self.h.first().map_or(0, |m| m.nrows())
    }

    /// `H` at `f_hz`, linear in real and imaginary parts between lines
    /// (clamped at the ends), and the lower coherence of the two lines.
    pub fn at(&self, f_hz: f64) -> (DMatrix<C64>, f64) {
        let df = self.f_hz.get(1).map_or(1.0, |f1| f1 - self.f_hz[0]);
        let x = ((f_hz - self.f_hz[0]) / df).clamp(0.0, (self.f_hz.len() - 1) as f64);
        let k = (x.floor() as usize).min(self.f_hz.len().saturating_sub(2));
        let w = (x - k as f64).clamp(0.0, 1.0);
        let k1 = (k + 1).min(self.f_hz.len() - 1);
        let h = &self.h[k] * C64::new(1.0 - w, 0.0) + &self.h[k1] * C64::new(w, 0.0);
        let coh = |j: usize| self.coherence[j].iter().copied().fold(1.0, f64::min);
        (h, coh(k).min(coh(k1)))
    }
}

fn check(signals: &[&[f64]], offset: usize, expected: usize) -> Result<(), FrfError> {
    for (i, s) in signals.iter().enumerate() {
        if s.len() != expected {
            return Err(FrfError::Lengths { index: offset + i, len: s.len(), expected });
        }
        if let Some(index) = s.iter().position(|v| !v.is_finite()) {
            return Err(FrfError::NonFinite { signal: offset + i, index });
        }
    }
    Ok(())
}

/// H1 estimate of the system from `inputs` to `outputs` (all sampled at
/// `fs_hz`, equal lengths), segments of `nseg` samples.
pub fn estimate_h1(inputs: &[&[f64]], outputs: &[&[f64]], fs_hz: f64, nseg: usize) -> Result<Frf, FrfError> {
    let (ni, no) = (inputs.len(), outputs.len());
    let Some(len) = inputs.first().map(|s| s.len()) else { return Err(FrfError::Empty) };
    if no == 0 {
        return Err(FrfError::Empty);
    }
    check(inputs, 0, len)?;
    check(outputs, ni, len)?;
    if nseg < 8 || len < 2 * nseg {
        return Err(FrfError::TooShort { len, segment: nseg });
    }
    let win = hann(nseg);
    let fft = RealFftPlanner::<f64>::new().plan_fft_forward(nseg);
    let (mut buf, mut scratch) = (fft.make_input_vec(), fft.make_scratch_vec());
    let nb = nseg / 2 + 1;
    let mut spec: Vec<Vec<C64>> = vec![fft.make_output_vec(); ni + no];
    let mut gxx = vec![DMatrix::<C64>::zeros(ni, ni); nb];
    let mut gyx = vec![DMatrix::<C64>::zeros(no, ni); nb];
    let mut gyy = vec![vec![0.0; no]; nb];
    let mut segments = 0;
    let mut start = 0;
    while start + nseg <= len {
        for (c, s) in inputs.iter().chain(outputs).enumerate() {
            let seg = &s[start..start + nseg];
            let mean = seg.iter().sum::<f64>() / nseg as f64;
            for ((b, &v), &w) in buf.iter_mut().zip(seg).zip(&win) {
                *b = (v - mean) * w;
            }
            // The buffers were sized by the plan, so processing cannot fail.
            if fft.process_with_scratch(&mut buf, &mut spec[c], &mut scratch).is_err() {
                spec[c].fill(C64::new(0.0, 0.0));
            }
        }
        for k in 0..nb {
            for a in 0..ni {
                for b in 0..ni {
                    gxx[k][(a, b)] += spec[a][k] * spec[b][k].conj();
                }
            }
            for o in 0..no {
                let y = spec[ni + o][k];
                gyy[k][o] += y.norm_sqr();
                for b in 0..ni {
                    gyx[k][(o, b)] += y * spec[b][k].conj();
                }
            }
        }
        segments += 1;
        start += nseg / 2;
    }
    let df = fs_hz / nseg as f64;
    let mut h = Vec::with_capacity(nb);
    let mut coherence = Vec::with_capacity(nb);
    for k in 0..nb {
        // The segments' means were removed: the DC line carries no information.
        let inverse = if k == 0 { None } else { gxx[k].clone().try_inverse() };
        match inverse {
            Some(inv) => {
                let hk = &gyx[k] * inv;
                let explained = &hk * gyx[k].adjoint();
                coherence.push((0..no).map(|o| coherence_of(explained[(o, o)].re, gyy[k][o])).collect());
                h.push(hk);
            }
            None => {
                h.push(DMatrix::zeros(no, ni));
                coherence.push(vec![0.0; no]);
            }
        }
    }
    Ok(Frf { f_hz: (0..nb).map(|k| k as f64 * df).collect(), h, coherence, segments })
}

fn coherence_of(explained: f64, total: f64) -> f64 {
    if total > 0.0 && explained.is_finite() { (explained / total).clamp(0.0, 1.0) } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A 4×4 FIR system: taps[o][i][n].
    fn fir(seed: u64) -> Vec<Vec<Vec<f64>>> {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        (0..4).map(|_| (0..4).map(|_| (0..6).map(|_| r.random::<f64>() - 0.5).collect()).collect()).collect()
    }

    fn filter(taps: &[Vec<Vec<f64>>], x: &[Vec<f64>], noise: f64, r: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
        let n = x[0].len();
        (0..taps.len())
            .map(|o| {
                (0..n)
                    .map(|k| {
                        let mut y = noise * (r.random::<f64>() - 0.5);
                        for (i, xi) in x.iter().enumerate() {
                            for (m, b) in taps[o][i].iter().enumerate() {
                                if k >= m {
                                    y += b * xi[k - m];
                                }
                            }
                        }
                        y
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn h1_recovers_a_known_four_by_four_fir_system_within_one_percent_where_coherent() {
        let taps = fir(3);
        let mut r = ChaCha8Rng::seed_from_u64(11);
        let n = 1 << 18;
        let x: Vec<Vec<f64>> = (0..4).map(|_| (0..n).map(|_| r.random::<f64>() - 0.5).collect()).collect();
        let y = filter(&taps, &x, 0.01, &mut r);
        let xs: Vec<&[f64]> = x.iter().map(Vec::as_slice).collect();
        let ys: Vec<&[f64]> = y.iter().map(Vec::as_slice).collect();
        let frf = estimate_h1(&xs, &ys, 1000.0, 2048).unwrap();
        assert_eq!((frf.inputs(), frf.outputs()), (4, 4));
        let mut checked = 0;
        for (k, f) in frf.f_hz.iter().enumerate() {
            for o in 0..4 {
                if frf.coherence[k][o] < 0.99 {
                    continue;
                }
                for i in 0..4 {
                    let truth: C64 = taps[o][i]
                        .iter()
                        .enumerate()
                        .map(|(m, b)| C64::from_polar(*b, -2.0 * std::f64::consts::PI * f * m as f64 / 1000.0))
                        .sum();
                    let err = (frf.h[k][(o, i)] - truth).norm();
                    // Relative to the row's largest entry: a near-zero
                    // entry has no meaningful relative error of its own.
                    let scale = (0..4).map(|j| frf.h[k][(o, j)].norm()).fold(0.0, f64::max);
                    assert!(err <= 0.01 * scale, "line {k} ({f} Hz) H[{o}][{i}] {} vs {truth}", frf.h[k][(o, i)]);
                    checked += 1;
                }
            }
        }
        assert!(checked > 3000, "most lines are coherent: {checked}");
    }

    #[test]
    fn an_input_that_never_moves_gives_zero_coherence_not_a_bogus_frf() {
        let n = 4096;
        let x0: Vec<f64> = (0..n).map(|k| ((k * 7919) % 97) as f64).collect();
        let zero = vec![0.0; n];
        let frf = estimate_h1(&[&x0, &zero], &[&x0], 1000.0, 256).unwrap();
        assert!(frf.coherence.iter().all(|c| c[0] == 0.0));
        assert_eq!(
            estimate_h1(&[&x0[..100]], &[&x0], 1000.0, 256),
            Err(FrfError::Lengths { index: 1, len: n, expected: 100 })
        );
    }
}
