//! The source paper's published results (`rig/paper_results.toml`), which
//! `study` prints beside its own numbers.

use super::doc::TomlDoc;
use super::error::ConfigError;

/// `rig/paper_results.toml`, compiled in.
pub const EMBEDDED_PAPER: &str = include_str!("../../rig/paper_results.toml");

/// One scenario's published values; triples are (R, H, P), NaN = not given.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperResults {
    pub source: String,
    /// Band maximum frequency and PSD per signal (seat, pitch, roll).
    pub band_f_hz: [[f64; 3]; 3],
    pub band_psd: [[f64; 3]; 3],
    /// Weighted RMS change, % per signal (seat, pitch, roll).
    pub h_vs_r_pct: [f64; 3],
    pub p_vs_r_pct: [f64; 3],
    pub h_vs_p_pct: [f64; 3],
}

fn triple(s: &super::doc::Section, key: &str) -> Result<[f64; 3], ConfigError> {
    let v = s.numbers(key)?;
    v.try_into().map_err(|v: Vec<f64>| ConfigError::NonPhysical {
        file: s.file().to_string(),
        line: 0,
        key: key.into(),
        value: format!("{} values", v.len()),
        why: "expected three values (R, H, P)".into(),
    })
}

/// The published results of `scenario`, if the file has them.
pub fn parse_paper(file: &str, text: &str, scenario: &str) -> Result<Option<PaperResults>, ConfigError> {
    let doc = TomlDoc::parse(file, text)?;
    let root = doc.root();
    if !root.has(scenario) {
        return Ok(None);
    }
    let s = root.table(scenario)?;
    let mut band_f_hz = [[f64::NAN; 3]; 3];
    let mut band_psd = [[f64::NAN; 3]; 3];
    for (i, sig) in ["seat", "pitch", "roll"].iter().enumerate() {
        band_f_hz[i] = triple(&s, &format!("{sig}_band_f_hz"))?;
        band_psd[i] = triple(&s, &format!("{sig}_band_psd"))?;
    }
    let r = PaperResults {
        source: s.string("source")?,
        band_f_hz,
        band_psd,
        h_vs_r_pct: triple(&s, "h_vs_r_pct")?,
        p_vs_r_pct: triple(&s, "p_vs_r_pct")?,
        h_vs_p_pct: triple(&s, "h_vs_p_pct")?,
    };
    s.finish()?;
    Ok(Some(r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_paper_values_parse() {
        for sc in ["travel", "compact-28", "compact-35"] {
            let p = parse_paper("p", EMBEDDED_PAPER, sc).unwrap().unwrap();
            assert!(p.band_psd[0][0] > 0.0);
        }
        let t = parse_paper("p", EMBEDDED_PAPER, "travel").unwrap().unwrap();
        assert_eq!(t.h_vs_r_pct, [-32.48, -26.31, -63.03]);
        assert!(t.p_vs_r_pct[0].is_nan());
    }
}
