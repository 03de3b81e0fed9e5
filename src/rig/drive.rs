//! Drive-file iteration, the pure part (MTS RPC / LMS TWR style): the
//! identification drive, the regularised inverse of the rig's FRF, and the
//! update law `d_{k+1} = d_k + β·H⁺·(r − y_k)` per frequency line.
//!
//! Pure: sampled signals and an FRF in, drives out. Playing a drive on the
//! rig and the files are `session::drive`'s.
//!
//! Choices, and why:
//! - **Inverse:** Tikhonov per line, `H⁺ = (HᴴH + (λ·σ_max)² I)⁻¹ Hᴴ`
//!   through the SVD (`σᵢ / (σᵢ² + (λσ_max)²)`), λ relative to the line's
//!   largest singular value. Unlike truncation it is continuous in `H`
//!   from line to line, and its gain is bounded by `1 / (2λσ_max)`, so an
//!   ill-conditioned line (two actuators the floors cannot tell apart)
//!   gets a small correction instead of a huge one.
//! - **Coherence gate:** lines where any output's multiple coherence is
//!   below the threshold are left uncorrected: there the FRF is noise, and
//!   inverting noise injects it into the drive.
//! - **Growth cap:** per line, one iteration may not grow a drive's
//!   amplitude beyond `cap ×` its previous amplitude (plus a floor of
//!   1 % of the channel's largest line), which keeps an FRF error at one
//!   line from running away before the next measurement corrects it.

use nalgebra::DMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use realfft::RealFftPlanner;

use crate::analysis::frf::{C64, Frf};
use crate::rig::limiter::{Limiter, Limits};

/// One actuator's drive: displacement, and the velocity and acceleration
/// the setpoint mode sends with it (central differences).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Drive {
    pub dt_s: f64,
    /// Per actuator, m.
    pub disp_m: [Vec<f64>; 4],
}

impl Drive {
    pub fn len(&self) -> usize {
        self.disp_m[0].len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Velocity of actuator `i` at sample `k`, m/s.
    pub fn vel_m_s(&self, i: usize, k: usize) -> f64 {
        (self.at(i, k + 1) - self.at(i, k.wrapping_sub(1))) / (2.0 * self.dt_s)
    }

    /// Acceleration of actuator `i` at sample `k`, m/s².
    pub fn accel_m_s2(&self, i: usize, k: usize) -> f64 {
        (self.at(i, k + 1) - 2.0 * self.at(i, k) + self.at(i, k.wrapping_sub(1))) / (self.dt_s * self.dt_s)
    }

    /// Displacement of actuator `i` at sample `k`; 0 (at rest) outside the
    /// drive on either side, the same for velocity and acceleration.
    fn at(&self, i: usize, k: usize) -> f64 {
        self.disp_m[i].get(k).copied().unwrap_or(0.0)
    }

    /// Samples a limiter with `limits` would alter, per actuator.
    pub fn clipped_samples(&self, limits: &[Limits; 4]) -> [usize; 4] {
        std::array::from_fn(|i| {
            let mut l = Limiter::new(limits[i], self.dt_s);
            self.disp_m[i].iter().filter(|&&d| (l.step(d).pos_m - d).abs() > 1e-6 * limits[i].stroke_m).count()
        })
    }
}

/// The identification drive: independent band-limited random noise per
/// actuator in `[f_lo, f_hi]` Hz, flat in velocity (displacement ∝ 1/f,
/// so neither the low lines lack displacement nor the high ones blow the
/// acceleration limit), tapered over 0.5 s at both ends, each channel
/// scaled so that its peak displacement, velocity and acceleration stay
/// within `level` × its limits.
pub fn noise_drive(limits: &[Limits; 4], level: f64, n: usize, dt_s: f64, band_hz: (f64, f64), seed: u64) -> Drive {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let fs = 1.0 / dt_s;
    let mut planner = RealFftPlanner::<f64>::new();
    let inv = planner.plan_fft_inverse(n);
    let disp_m = std::array::from_fn(|_| {
        let mut spec = inv.make_input_vec();
        for (k, c) in spec.iter_mut().enumerate() {
            let f = k as f64 * fs / n as f64;
            if f >= band_hz.0 && f <= band_hz.1 && k > 0 && k < n / 2 {
                let phase = 2.0 * std::f64::consts::PI * rng.random::<f64>();
                *c = C64::from_polar(1.0 / f, phase);
            }
        }
        let mut x = inv.make_output_vec();
        // Sized by the plan: processing cannot fail.
        if inv.process(&mut spec, &mut x).is_err() {
            x.fill(0.0);
        }
        taper(&mut x, (0.5 * fs) as usize);
        x
    });
    let mut d = Drive { dt_s, disp_m };
    for i in 0..4 {
        let (p, v, a) = peaks(&d, i);
        let l = limits[i];
        let s = level * (l.stroke_m / p).min(l.max_velocity_m_s / v).min(l.max_accel_m_s2 / a);
        if s.is_finite() {
            d.disp_m[i].iter_mut().for_each(|x| *x *= s);
        }
    }
    d
}

/// Peak |displacement|, |velocity|, |acceleration| of actuator `i`.
pub fn peaks(d: &Drive, i: usize) -> (f64, f64, f64) {
    (0..d.len()).fold((0.0, 0.0, 0.0), |(p, v, a), k| {
        (p.max(d.disp_m[i][k].abs()), v.max(d.vel_m_s(i, k).abs()), a.max(d.accel_m_s2(i, k).abs()))
    })
}

/// A raised-cosine fade over the first and last `m` samples.
pub fn taper(x: &mut [f64], m: usize) {
    let n = x.len();
    let m = m.min(n / 2);
    for k in 0..m {
        let w = 0.5 * (1.0 - (std::f64::consts::PI * k as f64 / m as f64).cos());
        x[k] *= w;
        x[n - 1 - k] *= w;
    }
}

/// Tikhonov-regularised inverse of `h` (outputs × inputs), λ relative to
/// its largest singular value. Inputs × outputs.
pub fn regularised_inverse(h: &DMatrix<C64>, lambda: f64) -> DMatrix<C64> {
    let svd = h.clone().svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else { return DMatrix::zeros(h.ncols(), h.nrows()) };
    let s_max = svd.singular_values.iter().copied().fold(0.0, f64::max);
    let eps2 = (lambda * s_max).powi(2);
    let mut sinv = DMatrix::<C64>::zeros(v_t.nrows(), u.ncols());
    for (k, &s) in svd.singular_values.iter().enumerate() {
        if s > 0.0 {
            sinv[(k, k)] = C64::new(s / (s * s + eps2), 0.0);
        }
    }
    v_t.adjoint() * sinv * u.adjoint()
}

/// How the inverse is formed and the update applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InverseOptions {
    /// Tikhonov λ, relative to each line's largest singular value.
    pub lambda: f64,
    /// Lines with any output's coherence below this are not corrected.
    pub min_coherence: f64,
    /// Corrected band, Hz.
    pub band_hz: (f64, f64),
    /// Largest amplitude growth of a line per iteration (× previous).
    pub growth_cap: f64,
}

impl Default for InverseOptions {
    fn default() -> Self {
        Self { lambda: 0.05, min_coherence: 0.5, band_hz: (0.5, 50.0), growth_cap: 2.0 }
    }
}

/// Real FFT of each channel (length `n` each).
fn spectra(x: &[Vec<f64>]) -> Vec<Vec<C64>> {
    let n = x.first().map_or(0, Vec::len);
    let fft = RealFftPlanner::<f64>::new().plan_fft_forward(n);
    x.iter()
        .map(|c| {
            let (mut buf, mut out) = (c.clone(), fft.make_output_vec());
            if fft.process(&mut buf, &mut out).is_err() {
                out.fill(C64::new(0.0, 0.0));
            }
            out
        })
        .collect()
}

fn inverse_spectra(s: &mut [Vec<C64>], n: usize) -> Vec<Vec<f64>> {
    let inv = RealFftPlanner::<f64>::new().plan_fft_inverse(n);
    s.iter_mut()
        .map(|c| {
            // A real signal's DC and Nyquist lines are real.
            c[0].im = 0.0;
            if n.is_multiple_of(2)
                && let Some(last) = c.last_mut()
            {
                last.im = 0.0;
            }
            let mut out = inv.make_output_vec();
            if inv.process(c, &mut out).is_err() {
                out.fill(0.0);
            }
            out.iter_mut().for_each(|v| *v /= n as f64);
            out
        })
        .collect()
}

/// `H⁺·e` over the whole record: the drive correction (4 channels) for the
/// output error `e` (one channel per FRF output), zero outside the band
/// and on incoherent lines.
pub fn correction_spectra(frf: &Frf, e: &[Vec<f64>], dt_s: f64, o: &InverseOptions) -> Vec<Vec<C64>> {
    let n = e.first().map_or(0, Vec::len);
    let es = spectra(e);
    let nb = n / 2 + 1;
    let mut out = vec![vec![C64::new(0.0, 0.0); nb]; frf.inputs()];
    for k in 1..nb {
        let f = k as f64 / (n as f64 * dt_s);
        if f < o.band_hz.0 || f > o.band_hz.1 {
            continue;
        }
        let (h, coh) = frf.at(f);
        if coh < o.min_coherence {
            continue;
        }
        let pinv = regularised_inverse(&h, o.lambda);
        let ek = DMatrix::from_iterator(es.len(), 1, es.iter().map(|c| c[k]));
        let d = pinv * ek;
        for (i, ch) in out.iter_mut().enumerate() {
            ch[k] = d[(i, 0)];
        }
    }
    out
}

/// Ends of the reference faded in and out, s: the FFT's circular wrap
/// then joins two zeros instead of a target's two unrelated ends, and the
/// drive (the plant's non-causal inverse) has room to start early.
pub const TAPER_S: f64 = 0.5;

/// Ends of every drive faded in and out, s: a drive starts and ends at rest
/// (the rig jumps nowhere). Short, inside the reference's own fade, so that
/// it barely fights the update law.
pub const DRIVE_TAPER_S: f64 = 0.05;

/// What the iteration reproduces: the target band-limited to the
/// corrected band and faded in and out over [`TAPER_S`].
pub fn reference(target: &[Vec<f64>], dt_s: f64, band_hz: (f64, f64)) -> Vec<Vec<f64>> {
    let mut r = band_limited(target, dt_s, band_hz);
    r.iter_mut().for_each(|c| taper(c, (TAPER_S / dt_s) as usize));
    r
}

/// Lead-in and run-out of every drive around the target's span, s. The
/// inverse of the cab's lightly damped modes (ζ ≈ 1 %, decaying over
/// 2–3 s) rings before and after what it reproduces; without room, the
/// FFT's circular wrap folds that ringing onto the target's first and last
/// seconds (travel stalled at 20 % there, with 2 % in between). The
/// error in the pads is "don't care": only the target's span is corrected.
pub const PAD_S: f64 = 3.0;

/// Samples of [`PAD_S`].
pub fn pad_samples(dt_s: f64) -> usize {
    (PAD_S / dt_s).round() as usize
}

/// `x` with [`PAD_S`] of zeros before and after.
pub fn padded(x: &[Vec<f64>], dt_s: f64) -> Vec<Vec<f64>> {
    let p = pad_samples(dt_s);
    x.iter()
        .map(|c| {
            let mut v = vec![0.0; c.len() + 2 * p];
            v[p..p + c.len()].copy_from_slice(c);
            v
        })
        .collect()
}

/// The target span of a (padded) response.
pub fn target_span(y: &[Vec<f64>], n: usize, dt_s: f64) -> Vec<Vec<f64>> {
    let p = pad_samples(dt_s);
    y.iter().map(|c| c.get(p..p + n).map_or_else(|| vec![f64::NAN; n], <[f64]>::to_vec)).collect()
}

/// The first drive, `d0 = H⁺·r`, for a reference `r` (see [`reference`]),
/// with [`PAD_S`] before and after it.
pub fn first_drive(frf: &Frf, r: &[Vec<f64>], dt_s: f64, o: &InverseOptions) -> Drive {
    let r = padded(r, dt_s);
    let n = r.first().map_or(0, Vec::len);
    let mut s = correction_spectra(frf, &r, dt_s, o);
    to_drive(inverse_spectra(&mut s, n), dt_s)
}

/// `d_{k+1} = d_k + β·H⁺·(r − y_k)`, each line's growth capped; `error`
/// is on the target's span (the drive's pads are don't-care).
pub fn next_drive(frf: &Frf, d: &Drive, error: &[Vec<f64>], beta: f64, o: &InverseOptions) -> Drive {
    let n = d.len();
    let old = spectra(&d.disp_m);
    let delta = correction_spectra(frf, &padded(error, d.dt_s), d.dt_s, o);
    let mut new: Vec<Vec<C64>> = old
        .iter()
        .zip(&delta)
        .map(|(dk, dd)| {
            let floor = 0.01 * dk.iter().map(|c| c.norm()).fold(0.0, f64::max);
            dk.iter()
                .zip(dd)
                .map(|(a, b)| {
                    let c = a + b * beta;
                    let cap = o.growth_cap * a.norm() + floor;
                    if c.norm() > cap { c * (cap / c.norm()) } else { c }
                })
                .collect()
        })
        .collect();
    to_drive(inverse_spectra(&mut new, n), d.dt_s)
}

/// The channels as a drive, faded in and out over [`DRIVE_TAPER_S`].
fn to_drive(mut ch: Vec<Vec<f64>>, dt_s: f64) -> Drive {
    ch.iter_mut().for_each(|c| taper(c, (DRIVE_TAPER_S / dt_s) as usize));
    let mut it = ch.into_iter();
    let mut next = || it.next().unwrap_or_default();
    Drive { dt_s, disp_m: [next(), next(), next(), next()] }
}

/// `x` with everything outside `band_hz` removed (FFT mask).
pub fn band_limited(x: &[Vec<f64>], dt_s: f64, band_hz: (f64, f64)) -> Vec<Vec<f64>> {
    let n = x.first().map_or(0, Vec::len);
    let mut s = spectra(x);
    for c in &mut s {
        for (k, v) in c.iter_mut().enumerate() {
            let f = k as f64 / (n as f64 * dt_s);
            if f < band_hz.0 || f > band_hz.1 {
                *v = C64::new(0.0, 0.0);
            }
        }
    }
    inverse_spectra(&mut s, n)
}

/// RMS error of `y` against `r` per channel in `band_hz` (the band the
/// iteration corrects: what lies outside it, a drive cannot reach), % of
/// the band-limited target's RMS.
pub fn rms_error_pct(r: &[Vec<f64>], y: &[Vec<f64>], dt_s: f64, band_hz: (f64, f64)) -> Vec<f64> {
    let (r, y) = (band_limited(r, dt_s, band_hz), band_limited(y, dt_s, band_hz));
    r.iter()
        .zip(&y)
        .map(|(r, y)| {
            let (e2, r2) = r.iter().zip(y).fold((0.0, 0.0), |(e, s), (a, b)| (e + (a - b) * (a - b), s + a * a));
            if r2 > 0.0 { 100.0 * (e2 / r2).sqrt() } else { f64::NAN }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::frf::estimate_h1;

    fn limits() -> [Limits; 4] {
        [Limits { stroke_m: 0.1, max_velocity_m_s: 1.0, max_accel_m_s2: 40.0 }; 4]
    }

    #[test]
    fn the_noise_drive_never_exceeds_its_share_of_the_limits() {
        for (seed, level) in [(1, 0.3), (2, 0.1), (3, 1.0)] {
            let d = noise_drive(&limits(), level, 20_000, 1e-3, (0.5, 50.0), seed);
            for i in 0..4 {
                let (p, v, a) = peaks(&d, i);
                let l = limits()[i];
                assert!(p <= level * l.stroke_m * (1.0 + 1e-9), "{p}");
                assert!(v <= level * l.max_velocity_m_s * (1.0 + 1e-9), "{v}");
                assert!(a <= level * l.max_accel_m_s2 * (1.0 + 1e-9), "{a}");
                // One limit is met with equality: the drive uses its share.
                let used = (p / l.stroke_m).max(v / l.max_velocity_m_s).max(a / l.max_accel_m_s2);
                assert!((used - level).abs() < 1e-9, "{used}");
            }
            assert_eq!(d.clipped_samples(&limits()), [0; 4]);
        }
    }

    #[test]
    fn the_regularised_inverse_is_stable_on_an_ill_conditioned_line() {
        // Two nearly equal columns: σ_min / σ_max ≈ 1e-9.
        let c = |re: f64| C64::new(re, 0.0);
        let h = DMatrix::from_row_slice(2, 2, &[c(1.0), c(1.0 + 1e-9), c(1.0), c(1.0)]);
        let p = regularised_inverse(&h, 0.05);
        let gain = p.iter().map(|x| x.norm()).fold(0.0, f64::max);
        let s_max = h.clone().svd(false, false).singular_values[0];
        assert!(gain <= 1.0 / (2.0 * 0.05 * s_max) + 1e-9, "bounded gain: {gain}");
        // On a well-conditioned line it is close to the true inverse.
        let w = DMatrix::from_row_slice(2, 2, &[c(2.0), c(0.5), c(-0.3), c(1.5)]);
        let err =
            (regularised_inverse(&w, 1e-4) * &w - DMatrix::identity(2, 2)).iter().map(|x| x.norm()).fold(0.0, f64::max);
        assert!(err < 1e-6, "{err}");
    }

    /// A linear coupled plant: each output a different FIR of each input.
    fn plant(d: &Drive) -> Vec<Vec<f64>> {
        let taps = [[0.6, 0.3, -0.1], [0.2, -0.1, 0.05], [0.1, 0.1, 0.0], [-0.05, 0.02, 0.01]];
        (0..4)
            .map(|o| {
                (0..d.len())
                    .map(|k| {
                        let mut y = 0.0;
                        for i in 0..4 {
                            let t = taps[(o + 4 - i) % 4];
                            for (m, b) in t.iter().enumerate() {
                                if k >= m {
                                    y += 1000.0 * b * d.disp_m[i][k - m];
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
    fn the_update_law_converges_on_a_linear_mimo_plant() {
        let dt = 1e-3;
        let noise = noise_drive(&limits(), 0.3, 60_000, dt, (0.5, 50.0), 5);
        let y = plant(&noise);
        let xs: Vec<&[f64]> = noise.disp_m.iter().map(Vec::as_slice).collect();
        let ys: Vec<&[f64]> = y.iter().map(Vec::as_slice).collect();
        let frf = estimate_h1(&xs, &ys, 1000.0, 2048).unwrap();
        // A target the plant can reach: the response to another drive.
        let o = InverseOptions::default();
        let target = reference(&plant(&noise_drive(&limits(), 0.2, 16_384, dt, (1.0, 40.0), 9)), dt, o.band_hz);
        let mut d = first_drive(&frf, &target, dt, &o);
        let mut errors = Vec::new();
        for _ in 0..6 {
            let y = target_span(&plant(&d), target[0].len(), dt);
            let e: Vec<Vec<f64>> =
                target.iter().zip(&y).map(|(r, y)| r.iter().zip(y).map(|(a, b)| a - b).collect()).collect();
            errors.push(rms_error_pct(&target, &y, dt, o.band_hz).into_iter().fold(0.0, f64::max));
            d = next_drive(&frf, &d, &e, 0.5, &o);
        }
        assert!(errors.windows(2).all(|w| w[1] <= w[0] * 1.001), "the error decreases: {errors:?}");
        assert!(*errors.last().unwrap() < 2.0, "{errors:?}");
    }
}
