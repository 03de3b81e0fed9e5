//! The text table of an ensemble's statistics (`simulate --seeds`,
//! `analyze` and `compare` of several runs): per signal the mean, sample
//! standard deviation, min–max and 95 % interval of the mean of weighted
//! RMS, VDV and the paper-band PSD maximum.

use std::fmt::Write as _;

use crate::analysis::ensemble::{EnsembleAnalysis, Spread};

/// `v` with 4 significant digits (plain between 1e-3 and 1e5, else `e`
/// notation); `–` for NaN or infinity.
pub fn sig4(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        return format!("{v:.3e}");
    }
    let decimals = if a == 0.0 { 3 } else { (3 - a.log10().floor() as i32).max(0) as usize };
    format!("{v:.decimals$}")
}

/// `mean [lo, hi]`: the mean and its 95 % interval; just the mean for one run.
pub fn mean_ci(s: &Spread) -> String {
    if s.n < 2 { sig4(s.mean) } else { format!("{} [{}, {}]", sig4(s.mean), sig4(s.ci95.0), sig4(s.ci95.1)) }
}

/// `min–max` over the members; `–` for one run.
pub fn range(s: &Spread) -> String {
    if s.n < 2 { "–".into() } else { format!("{} … {}", sig4(s.min), sig4(s.max)) }
}

/// `mean ± sd [lo, hi] (min … max)`; just the mean, marked, for one run.
pub fn spread_cell(s: &Spread) -> String {
    if s.n < 2 {
        return format!("{} (one run)", sig4(s.mean));
    }
    format!("{} ± {} [{}, {}] ({})", sig4(s.mean), sig4(s.sd), sig4(s.ci95.0), sig4(s.ci95.1), range(s))
}

/// The table, one block per signal, headed by `title`.
pub fn table(title: &str, e: &EnsembleAnalysis) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{title}: {} runs, window {:.3}–{:.3} s; mean ± sample sd [95 % interval of the mean, Student t] (min–max)",
        e.members, e.mean.window_s.0, e.mean.window_s.1
    );
    for s in &e.signals {
        let w = e.mean.signal(&s.name).map(|m| m.weighting.name()).unwrap_or("?");
        let _ = writeln!(t, "{} ({w}):", s.name);
        let _ = writeln!(t, "  a_w       {}", spread_cell(&s.weighted_rms));
        let _ = writeln!(t, "  VDV       {}", spread_cell(&s.vdv));
        let _ = writeln!(t, "  band max  {}", spread_cell(&s.band_max_psd));
        let _ = writeln!(t, "  at f, Hz  {}", spread_cell(&s.band_max_f_hz));
        if s.weighted_rms.n >= 2 {
            let _ = writeln!(t, "  a_w spread: sd {:.1} % of the mean", 100.0 * s.weighted_rms.relative_sd());
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_shows_the_interval_or_says_it_is_one_run() {
        let s = Spread::of(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!(spread_cell(&s), "2.000 ± 1.000 [-0.4841, 4.484] (1.000 … 3.000)");
        assert_eq!(spread_cell(&Spread::of(&[2.5]).unwrap()), "2.500 (one run)");
        assert_eq!(mean_ci(&s), "2.000 [-0.4841, 4.484]");
    }

    #[test]
    fn four_significant_digits_at_every_scale() {
        assert_eq!(sig4(15.92761), "15.93");
        assert_eq!(sig4(0.0012345), "0.001234");
        assert_eq!(sig4(2.5e-5), "2.500e-5");
        assert_eq!(sig4(123456.0), "1.235e5");
        assert_eq!(sig4(0.0), "0.000");
        assert_eq!(sig4(f64::NAN), "–");
    }
}
