//! ISO 2631-1 (Annex A) frequency weightings Wk, Wd, We, Wc (MODEL.md §10),
//! two ways: the exact analog gain, applied offline in the frequency
//! domain, and cascaded biquads (bilinear transform, pre-warped per
//! section) for streaming at the loop rate.
//!
//! Pure: plain numbers in and out; the streaming filter allocates only at
//! construction.

use std::f64::consts::PI;

use realfft::RealFftPlanner;
use realfft::num_complex::Complex64;

/// A named ISO 2631-1 weighting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Weighting {
    /// Vertical, seated/standing/recumbent (z axis).
    Wk,
    /// Horizontal (x, y axes).
    Wd,
    /// Rotational (roll, pitch, yaw) on a seat.
    We,
    /// Seat-back (x axis).
    Wc,
}

impl Weighting {
    pub const ALL: [Weighting; 4] = [Weighting::Wk, Weighting::Wd, Weighting::We, Weighting::Wc];

    pub fn name(self) -> &'static str {
        match self {
            Weighting::Wk => "Wk",
            Weighting::Wd => "Wd",
            Weighting::We => "We",
            Weighting::Wc => "Wc",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|w| w.name().eq_ignore_ascii_case(s))
    }

    /// Corner parameters of MODEL.md §10's table.
    fn corners(self) -> Corners {
        let base = |f3: f64, q4: f64| Corners { f1: 0.4, f2: 100.0, f3, f4: f3, q4, step: None };
        match self {
            Weighting::Wk => Corners { step: Some((2.37, 0.91, 3.35, 0.91)), ..base(12.5, 0.63) },
            Weighting::Wd => base(2.0, 0.63),
            Weighting::We => base(1.0, 0.63),
            Weighting::Wc => base(8.0, 0.63),
        }
    }

    /// The exact analog response `H(j2πf)`.
    pub fn response(self, f_hz: f64) -> Complex64 {
        let c = self.corners();
        let s = Complex64::new(0.0, 2.0 * PI * f_hz);
        let w = |f: f64| 2.0 * PI * f;
        let q12 = std::f64::consts::FRAC_1_SQRT_2;
        let (w1, w2, w3, w4) = (w(c.f1), w(c.f2), w(c.f3), w(c.f4));
        let hh = s * s / (s * s + s * w1 / q12 + w1 * w1);
        let hl = w2 * w2 / (s * s + s * w2 / q12 + w2 * w2);
        let ht = (1.0 + s / w3) / (1.0 + s / (c.q4 * w4) + s * s / (w4 * w4));
        let mut h = hh * hl * ht;
        if let Some((f5, q5, f6, q6)) = c.step {
            let (w5, w6) = (w(f5), w(f6));
            h *= (s * s + s * w5 / q5 + w5 * w5) / (s * s + s * w6 / q6 + w6 * w6);
        }
        h
    }

    /// `|H(j2πf)|`.
    pub fn gain(self, f_hz: f64) -> f64 {
        self.response(f_hz).norm()
    }
}

#[derive(Debug, Clone, Copy)]
struct Corners {
    f1: f64,
    f2: f64,
    f3: f64,
    f4: f64,
    q4: f64,
    /// Upward step `(f5, Q5, f6, Q6)`; `None` where the table says ∞.
    step: Option<(f64, f64, f64, f64)>,
}

/// Applies the exact analog weighting to a whole record in the frequency
/// domain (one real FFT of the full length; the record is treated as
/// periodic, which is exact for a whole number of periods).
pub fn apply_exact(w: Weighting, x: &[f64], fs_hz: f64) -> Vec<f64> {
    let n = x.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let mut planner = RealFftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(n);
    let inv = planner.plan_fft_inverse(n);
    let mut buf = x.to_vec();
    let mut spec = fwd.make_output_vec();
    // Lengths come from the plans, so these cannot fail.
    let _ = fwd.process(&mut buf, &mut spec);
    let last = spec.len() - 1;
    for (k, c) in spec.iter_mut().enumerate() {
        let f = k as f64 * fs_hz / n as f64;
        *c *= w.response(f) / n as f64;
        // realfft requires a real DC (and Nyquist, for even n) bin.
        if k == 0 || (n.is_multiple_of(2) && k == last) {
            c.im = 0.0;
        }
    }
    let mut out = inv.make_output_vec();
    let _ = inv.process(&mut spec, &mut out);
    out
}

/// Applies the exact analog weighting as a causal (linear) convolution:
/// the record's mean is removed (every weighting has zero DC gain), then it
/// is zero-padded by `pad_s` seconds so the circular FFT product cannot wrap
/// the filter's response from the end of the record into its start. The
/// first seconds carry the filter's start-up, as a real instrument's would.
pub fn apply_exact_causal(w: Weighting, x: &[f64], fs_hz: f64, pad_s: f64) -> Vec<f64> {
    let n = x.len();
    if n == 0 {
        return Vec::new();
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let pad = (pad_s * fs_hz).ceil() as usize;
    // A length with small prime factors keeps the FFT fast.
    let mut len = n + pad;
    while !small_primes_only(len) {
        len += 1;
    }
    let mut buf = vec![0.0; len];
    for (b, v) in buf.iter_mut().zip(x) {
        *b = v - mean;
    }
    let mut y = apply_exact(w, &buf, fs_hz);
    y.truncate(n);
    y
}

fn small_primes_only(mut n: usize) -> bool {
    for p in [2, 3, 5, 7] {
        while n.is_multiple_of(p) {
            n /= p;
        }
    }
    n == 1
}

/// One second-order section, direct form II transposed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    pub b: [f64; 3],
    /// `a[0]` is 1.
    pub a: [f64; 3],
    z: [f64; 2],
}

impl Biquad {
    /// Bilinear transform of `(b2 s² + b1 s + b0)/(a2 s² + a1 s + a0)`,
    /// pre-warped so that the response is exact at `f_warp_hz`.
    pub fn bilinear(num: [f64; 3], den: [f64; 3], fs_hz: f64, f_warp_hz: f64) -> Self {
        let wp = 2.0 * PI * f_warp_hz;
        let k = wp / (wp / (2.0 * fs_hz)).tan();
        let map = |c: [f64; 3]| {
            let [c0, c1, c2] = c;
            let kk = k * k;
            [c2 * kk + c1 * k + c0, 2.0 * (c0 - c2 * kk), c2 * kk - c1 * k + c0]
        };
        let (b, a) = (map(num), map(den));
        let a0 = a[0];
        Self { b: [b[0] / a0, b[1] / a0, b[2] / a0], a: [1.0, a[1] / a0, a[2] / a0], z: [0.0; 2] }
    }

    /// Filters one sample. Real-time safe.
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.z[0];
        self.z[0] = self.b[1] * x - self.a[1] * y + self.z[1];
        self.z[1] = self.b[2] * x - self.a[2] * y;
        y
    }

    /// Digital response at `f_hz`.
    pub fn response(&self, f_hz: f64, fs_hz: f64) -> Complex64 {
        let z1 = Complex64::from_polar(1.0, -2.0 * PI * f_hz / fs_hz);
        let z2 = z1 * z1;
        (self.b[0] + self.b[1] * z1 + self.b[2] * z2) / (1.0 + self.a[1] * z1 + self.a[2] * z2)
    }
}

/// A weighting as a cascade of biquads, for per-sample use.
#[derive(Debug, Clone, PartialEq)]
pub struct IirWeighting {
    pub weighting: Weighting,
    pub fs_hz: f64,
    sections: [Biquad; 4],
    n: usize,
}

impl IirWeighting {
    /// Designs the cascade for sample rate `fs_hz` (MODEL.md §10: cascaded
    /// second-order sections; a single high-order polynomial is unusable).
    pub fn new(weighting: Weighting, fs_hz: f64) -> Self {
        let c = weighting.corners();
        let w = |f: f64| 2.0 * PI * f;
        let q12 = std::f64::consts::FRAC_1_SQRT_2;
        let (w1, w2, w3, w4) = (w(c.f1), w(c.f2), w(c.f3), w(c.f4));
        // Coefficients as [c0, c1, c2] of c2 s² + c1 s + c0.
        let mut s = [Biquad::bilinear([0.0; 3], [1.0, 0.0, 0.0], fs_hz, 1.0); 4];
        s[0] = Biquad::bilinear([0.0, 0.0, 1.0], [w1 * w1, w1 / q12, 1.0], fs_hz, c.f1);
        s[1] = Biquad::bilinear([w2 * w2, 0.0, 0.0], [w2 * w2, w2 / q12, 1.0], fs_hz, c.f2);
        s[2] = Biquad::bilinear([1.0, 1.0 / w3, 0.0], [1.0, 1.0 / (c.q4 * w4), 1.0 / (w4 * w4)], fs_hz, c.f4);
        let mut n = 3;
        if let Some((f5, q5, f6, q6)) = c.step {
            let (w5, w6) = (w(f5), w(f6));
            s[3] = Biquad::bilinear([w5 * w5, w5 / q5, 1.0], [w6 * w6, w6 / q6, 1.0], fs_hz, (f5 * f6).sqrt());
            n = 4;
        }
        Self { weighting, fs_hz, sections: s, n }
    }

    /// Filters one sample. Real-time safe.
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        let mut y = x;
        for s in &mut self.sections[..self.n] {
            y = s.process(y);
        }
        y
    }

    /// Clears the filter state.
    pub fn reset(&mut self) {
        for s in &mut self.sections {
            s.z = [0.0; 2];
        }
    }

    /// Digital response of the cascade at `f_hz`.
    pub fn response(&self, f_hz: f64) -> Complex64 {
        self.sections[..self.n].iter().fold(Complex64::new(1.0, 0.0), |acc, s| acc * s.response(f_hz, self.fs_hz))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_md_weighting_vectors() {
        let cases = [
            (
                Weighting::Wk,
                [(1.0, 0.48247), (2.0, 0.53141), (4.0, 0.96718), (8.0, 1.03637), (16.0, 0.76870)].as_slice(),
            ),
            (Weighting::We, [(0.5, 0.86238), (1.0, 0.87976), (2.0, 0.51153)].as_slice()),
            (Weighting::Wd, [(1.0, 1.01102), (2.0, 0.89024), (4.0, 0.51191)].as_slice()),
        ];
        for (w, pts) in cases {
            for &(f, g) in pts {
                let got = w.gain(f);
                assert!((got / g - 1.0).abs() < 1e-3, "{} at {f} Hz: {got} vs {g}", w.name());
            }
        }
    }

    #[test]
    fn iir_matches_exact_within_half_a_db_to_80_hz_at_1_khz() {
        for w in Weighting::ALL {
            let iir = IirWeighting::new(w, 1000.0);
            let mut worst = 0.0f64;
            let mut f = 0.5;
            while f <= 80.0 {
                let db = 20.0 * (iir.response(f).norm() / w.gain(f)).log10();
                worst = worst.max(db.abs());
                f *= 1.02;
            }
            assert!(worst < 0.5, "{}: worst deviation {worst:.3} dB", w.name());
        }
    }

    #[test]
    fn iir_time_domain_equals_its_response() {
        // A 4 Hz sine through the Wk cascade settles to |H_iir(4 Hz)|.
        let mut iir = IirWeighting::new(Weighting::Wk, 1000.0);
        let n = 30_000;
        let y: Vec<f64> = (0..n).map(|k| iir.process((2.0 * PI * 4.0 * k as f64 / 1000.0).sin())).collect();
        let tail = &y[20_000..];
        let rms = (tail.iter().map(|v| v * v).sum::<f64>() / tail.len() as f64).sqrt();
        let want = iir.response(4.0).norm() / 2f64.sqrt();
        assert!((rms / want - 1.0).abs() < 1e-4, "{rms} vs {want}");
    }

    #[test]
    fn causal_exact_equals_the_iir_after_start_up() {
        // Both are causal realisations of nearly the same filter: after the
        // start-up they agree to the IIR's small frequency warping.
        let fs = 1000.0;
        let x: Vec<f64> = (0..20_000)
            .map(|k| (2.0 * PI * 3.0 * k as f64 / fs).sin() + 0.3 * (2.0 * PI * 11.0 * k as f64 / fs).cos())
            .collect();
        let a = apply_exact_causal(Weighting::Wk, &x, fs, 10.0);
        let mut iir = IirWeighting::new(Weighting::Wk, fs);
        let b: Vec<f64> = x.iter().map(|&v| iir.process(v)).collect();
        let err = a[10_000..].iter().zip(&b[10_000..]).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(err < 0.02, "max difference {err}");
    }

    #[test]
    fn exact_application_scales_a_sine_by_the_gain() {
        let fs = 1000.0;
        let x: Vec<f64> = (0..60_000).map(|k| (2.0 * PI * 4.0 * k as f64 / fs).sin()).collect();
        let y = apply_exact(Weighting::Wk, &x, fs);
        let rms = (y.iter().map(|v| v * v).sum::<f64>() / y.len() as f64).sqrt();
        assert!((rms - 0.683900).abs() < 1e-6, "{rms}");
    }
}
