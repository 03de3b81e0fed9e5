//! The validation tolerances file of `compare --tolerances FILE`.
//!
//! ```toml
//! [tolerances]
//! weighted_rms_pct = 15.0        # |sim − meas| / meas, %
//! peak_frequency_hz = 0.2        # matched peak frequency error
//! peak_search_radius_hz = 1.0    # optional
//! unmatched_peaks_fail = false   # optional
//! [peaks]                        # optional: peak picking
//! min_prominence_db = 6.0
//! f_min_hz = 0.5
//! f_max_hz = 40.0
//! max_peaks = 6
//! ```

use super::doc::TomlDoc;
use super::error::ConfigError;
use crate::analysis::compare::Tolerances;
use crate::analysis::peaks::PeakOptions;

/// Parses a tolerances file; absent optional keys keep their defaults.
pub fn parse_tolerances(file: &str, text: &str) -> Result<(Tolerances, PeakOptions), ConfigError> {
    let doc = TomlDoc::parse(file, text)?;
    let root = doc.root();
    let mut tol = Tolerances::default();
    let mut peaks = PeakOptions::default();
    let positive = |s: &super::doc::Section, key: &str| -> Result<f64, ConfigError> {
        let v = s.number(key)?;
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(ConfigError::NonPhysical {
                file: file.into(),
                line: 0,
                key: key.into(),
                value: v.to_string(),
                why: "must be a non-negative number".into(),
            })
        }
    };
    let t = root.table("tolerances")?;
    tol.weighted_rms_pct = positive(&t, "weighted_rms_pct")?;
    tol.peak_frequency_hz = positive(&t, "peak_frequency_hz")?;
    if t.has("peak_search_radius_hz") {
        tol.peak_search_radius_hz = positive(&t, "peak_search_radius_hz")?;
    }
    if t.has("unmatched_peaks_fail") {
        tol.unmatched_peaks_fail = t.boolean("unmatched_peaks_fail")?;
    }
    t.finish()?;
    if root.has("peaks") {
        let p = root.table("peaks")?;
        for (key, slot) in [
            ("min_prominence_db", &mut peaks.min_prominence_db),
            ("f_min_hz", &mut peaks.f_min_hz),
            ("f_max_hz", &mut peaks.f_max_hz),
        ] {
            if p.has(key) {
                *slot = positive(&p, key)?;
            }
        }
        if p.has("max_peaks") {
            peaks.max_peaks = p.count("max_peaks", 1000)? as usize;
        }
        p.finish()?;
    }
    root.finish()?;
    Ok((tol, peaks))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_refuses_typos() {
        let (t, p) = parse_tolerances(
            "t.toml",
            "[tolerances]\nweighted_rms_pct = 10\npeak_frequency_hz = 0.3\n[peaks]\nmax_peaks = 4\n",
        )
        .unwrap();
        assert_eq!((t.weighted_rms_pct, t.peak_frequency_hz, p.max_peaks), (10.0, 0.3, 4));
        let e =
            parse_tolerances("t.toml", "[tolerances]\nweighted_rms_pct = 10\npeak_frequency_hz = 0.3\npeak_freq = 1\n")
                .unwrap_err();
        assert!(e.to_string().contains("unknown key `tolerances.peak_freq`"), "{e}");
    }
}
