//! Calibration objectives: how far a simulated spectrum or figure lies from
//! a measured one, as a vector of weighted residuals whose sum of squares is
//! the objective.
//!
//! - **Band powers.** A PSD is integrated over octave or third-octave bands
//!   (IEC 61260 base-10 centres `10^(k/10)` Hz, edges `f_m·10^(±1/20)` for
//!   third octaves, `×10^(±3/20)` for octaves). Each Welch bin is taken as
//!   constant over its own width, so a band that covers part of a bin gets
//!   that part: the power is continuous in the band edges and a narrow low
//!   band is never empty.
//! - **Log-PSD distance.** Per signal, the mean over bands of
//!   `(ln P_sim − ln P_meas)²`; signals are combined by their weights.
//! - **Weighted-RMS error.** Per signal, `(a_w,sim / a_w,meas − 1)²`.
//! - **Figures.** Per target value (a band maximum, a weighted-RMS change),
//!   a residual the caller forms; this module only weights them.
//!
//! Pure: numbers in, residuals out. Nothing here runs a model.

use super::psd::Psd;

/// Band width of a band set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BandWidth {
    Octave,
    ThirdOctave,
}

impl BandWidth {
    /// Steps of `10^(1/10)` between centres.
    fn step(self) -> i32 {
        match self {
            BandWidth::Octave => 3,
            BandWidth::ThirdOctave => 1,
        }
    }
}

/// One band, Hz.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    pub centre_hz: f64,
    pub lo_hz: f64,
    pub hi_hz: f64,
}

/// The bands of `width` whose (rounded) centre lies in `[lo_hz, hi_hz]`.
/// Octave centres are the third-octave ones at `k ≡ 0 (mod 3)` (1, 2, 4, 8,
/// 16 Hz, …). A nominal centre within 3 % of a limit counts as inside, so
/// that `[0.5, 20]` keeps the 0.5 Hz (0.501) and 20 Hz (19.95) bands.
pub fn bands(width: BandWidth, lo_hz: f64, hi_hz: f64) -> Vec<Band> {
    let half = f64::from(width.step()) / 20.0;
    let (k_lo, k_hi) = ((10.0 * lo_hz.log10()).floor() as i32 - 1, (10.0 * hi_hz.log10()).ceil() as i32 + 1);
    (k_lo..=k_hi)
        .filter(|k| k.rem_euclid(width.step()) == 0)
        .map(|k| {
            let c = 10f64.powf(f64::from(k) / 10.0);
            Band { centre_hz: c, lo_hz: c * 10f64.powf(-half), hi_hz: c * 10f64.powf(half) }
        })
        .filter(|b| b.centre_hz >= lo_hz * 0.97 && b.centre_hz <= hi_hz * 1.03)
        .collect()
}

/// Power of `psd` in each band (signal unit²): the PSD integrated over the
/// band, each bin constant over `[f − Δf/2, f + Δf/2]`.
pub fn band_powers(psd: &Psd, bands: &[Band]) -> Vec<f64> {
    let df = match psd.f.as_slice() {
        [a, b, ..] => b - a,
        _ => return vec![0.0; bands.len()],
    };
    bands
        .iter()
        .map(|b| {
            psd.f
                .iter()
                .zip(&psd.value)
                .map(|(f, v)| {
                    let overlap = (b.hi_hz.min(f + df / 2.0) - b.lo_hz.max(f - df / 2.0)).max(0.0);
                    v * overlap
                })
                .sum()
        })
        .collect()
}

/// `ln(sim / meas)` with both floored at the smallest normal float, so that
/// an empty band gives a large finite residual rather than NaN.
pub fn log_ratio(sim: f64, meas: f64) -> f64 {
    sim.max(f64::MIN_POSITIVE).ln() - meas.max(f64::MIN_POSITIVE).ln()
}

/// A set of residuals from one signal (or one figure): raw values and the
/// weight of the set. [`weighted`] normalises so that the objective is the
/// weighted mean over sets of each set's mean squared residual.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualSet {
    pub name: String,
    pub weight: f64,
    pub raw: Vec<f64>,
}

impl ResidualSet {
    /// Mean squared raw residual of the set.
    pub fn mean_square(&self) -> f64 {
        if self.raw.is_empty() { 0.0 } else { self.raw.iter().map(|r| r * r).sum::<f64>() / self.raw.len() as f64 }
    }
}

/// The log band-power residuals of one signal.
pub fn log_psd_set(name: &str, weight: f64, sim: &[f64], meas: &[f64]) -> ResidualSet {
    ResidualSet { name: name.into(), weight, raw: sim.iter().zip(meas).map(|(s, m)| log_ratio(*s, *m)).collect() }
}

/// The relative weighted-RMS error of one signal.
pub fn wrms_set(name: &str, weight: f64, sim: f64, meas: f64) -> ResidualSet {
    ResidualSet { name: name.into(), weight, raw: vec![sim / meas - 1.0] }
}

/// Every residual scaled by `sqrt(w_s / (W · n_s))`, `W` the sum of the
/// weights, so that the sum of squares is `Σ w_s · mean_s(r²) / W`.
pub fn weighted(sets: &[ResidualSet]) -> Vec<f64> {
    let total: f64 = sets.iter().filter(|s| !s.raw.is_empty()).map(|s| s.weight).sum();
    if !(total > 0.0) {
        return Vec::new();
    }
    sets.iter()
        .flat_map(|s| {
            let scale = (s.weight / (total * s.raw.len().max(1) as f64)).sqrt();
            s.raw.iter().map(move |r| r * scale)
        })
        .collect()
}

/// The objective: the sum of squares of [`weighted`] residuals.
pub fn objective(sets: &[ResidualSet]) -> f64 {
    weighted(sets).iter().map(|r| r * r).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(v: f64, df: f64, n: usize) -> Psd {
        Psd { f: (0..n).map(|k| k as f64 * df).collect(), value: vec![v; n], segments: 1 }
    }

    #[test]
    fn third_octave_bands_from_half_to_twenty_hertz() {
        let b = bands(BandWidth::ThirdOctave, 0.5, 20.0);
        assert_eq!(b.len(), 17);
        assert!((b[0].centre_hz - 0.501187).abs() < 1e-6 && (b[16].centre_hz - 19.952623).abs() < 1e-6);
        for w in b.windows(2) {
            assert!((w[0].hi_hz - w[1].lo_hz).abs() < 1e-12, "bands tile the axis");
        }
        let o = bands(BandWidth::Octave, 0.5, 20.0);
        let c: Vec<f64> = o.iter().map(|b| (b.centre_hz * 100.0).round() / 100.0).collect();
        assert_eq!(c, [0.5, 1.0, 2.0, 3.98, 7.94, 15.85]);
        assert!((o[1].hi_hz / o[1].lo_hz - 10f64.powf(0.3)).abs() < 1e-12);
    }

    #[test]
    fn a_flat_psd_integrates_to_its_level_times_the_band_width() {
        let p = flat(2.0, 0.1, 400);
        for b in bands(BandWidth::ThirdOctave, 0.5, 20.0) {
            let got = band_powers(&p, &[b])[0];
            assert!((got - 2.0 * (b.hi_hz - b.lo_hz)).abs() < 1e-9, "{b:?}: {got}");
        }
    }

    #[test]
    fn a_partly_covered_bin_counts_by_its_overlap() {
        // One bin of 1.0 at 1 Hz (width 0.1 Hz, 0.95..1.05); a band 1.0..2.0 holds half of it.
        let mut p = flat(0.0, 0.1, 30);
        p.value[10] = 1.0;
        let b = Band { centre_hz: 1.4, lo_hz: 1.0, hi_hz: 2.0 };
        assert!((band_powers(&p, &[b])[0] - 0.05).abs() < 1e-12);
    }

    #[test]
    fn log_distance_is_zero_for_equal_spectra_and_grows_with_the_ratio() {
        let s = log_psd_set("seat", 1.0, &[1.0, 2.0], &[1.0, 2.0]);
        assert_eq!(objective(&[s]), 0.0);
        let e = std::f64::consts::E;
        let s = log_psd_set("seat", 1.0, &[e, 1.0], &[1.0, 1.0]);
        assert!((objective(&[s]) - 0.5).abs() < 1e-12, "mean of 1² and 0²");
        assert!(log_ratio(0.0, 1.0).is_finite() && log_ratio(0.0, 1.0) < -700.0);
    }

    #[test]
    fn weights_combine_signals_as_a_weighted_mean() {
        let a = ResidualSet { name: "a".into(), weight: 3.0, raw: vec![1.0, 1.0] };
        let b = ResidualSet { name: "b".into(), weight: 1.0, raw: vec![2.0] };
        assert!((objective(&[a.clone(), b]) - (3.0 * 1.0 + 4.0) / 4.0).abs() < 1e-12);
        assert_eq!(weighted(std::slice::from_ref(&a)).len(), 2);
        let zero = ResidualSet { weight: 0.0, ..a };
        assert!(weighted(&[zero]).is_empty());
        assert!((wrms_set("w", 1.0, 1.1, 1.0).raw[0] - 0.1).abs() < 1e-12);
    }
}
