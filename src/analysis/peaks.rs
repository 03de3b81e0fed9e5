//! Resonance-peak picking on a PSD by topographic prominence (in dB), and
//! matching of peaks between two spectra.

use super::metrics::SpectralPoint;
use super::psd::Psd;

/// Peak-picking options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakOptions {
    /// Minimum prominence, dB.
    pub min_prominence_db: f64,
    /// Frequency range searched, Hz.
    pub f_min_hz: f64,
    pub f_max_hz: f64,
    /// At most this many peaks, the most prominent kept.
    pub max_peaks: usize,
}

impl Default for PeakOptions {
    fn default() -> Self {
        Self { min_prominence_db: 6.0, f_min_hz: 0.5, f_max_hz: 40.0, max_peaks: 6 }
    }
}

/// A picked peak.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    pub at: SpectralPoint,
    /// Prominence, dB.
    pub prominence_db: f64,
}

/// Local maxima of the PSD with prominence ≥ the threshold, ascending in
/// frequency. Prominence is the height above the higher of the two lowest
/// points between the peak and the nearest higher sample on either side
/// (or the end of the searched range).
pub fn find_peaks(p: &Psd, opt: &PeakOptions) -> Vec<Peak> {
    let idx: Vec<usize> = (0..p.f.len()).filter(|&k| p.f[k] >= opt.f_min_hz && p.f[k] <= opt.f_max_hz).collect();
    let db: Vec<f64> = idx.iter().map(|&k| 10.0 * p.value[k].max(1e-300).log10()).collect();
    let n = db.len();
    let mut out = Vec::new();
    for i in 1..n.saturating_sub(1) {
        if !(db[i] > db[i - 1] && db[i] >= db[i + 1]) {
            continue;
        }
        let mut left_min = db[i];
        for j in (0..i).rev() {
            if db[j] > db[i] {
                break;
            }
            left_min = left_min.min(db[j]);
        }
        let mut right_min = db[i];
        for &v in &db[i + 1..] {
            if v > db[i] {
                break;
            }
            right_min = right_min.min(v);
        }
        let prom = db[i] - left_min.max(right_min);
        if prom >= opt.min_prominence_db {
            let k = idx[i];
            out.push(Peak { at: SpectralPoint { f_hz: p.f[k], psd: p.value[k] }, prominence_db: prom });
        }
    }
    out.sort_by(|a, b| b.prominence_db.total_cmp(&a.prominence_db));
    out.truncate(opt.max_peaks);
    out.sort_by(|a, b| a.at.f_hz.total_cmp(&b.at.f_hz));
    out
}

/// A reference peak and its nearest counterpart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakMatch {
    pub reference: Peak,
    /// `None` when nothing lies within the search radius.
    pub other: Option<Peak>,
}

impl PeakMatch {
    /// `other − reference` frequency, Hz.
    pub fn df_hz(&self) -> Option<f64> {
        self.other.map(|o| o.at.f_hz - self.reference.at.f_hz)
    }
}

/// Matches every reference peak to the nearest peak of `other` within `radius_hz`.
pub fn match_peaks(reference: &[Peak], other: &[Peak], radius_hz: f64) -> Vec<PeakMatch> {
    reference
        .iter()
        .map(|r| {
            let best = other
                .iter()
                .filter(|o| (o.at.f_hz - r.at.f_hz).abs() <= radius_hz)
                .min_by(|a, b| (a.at.f_hz - r.at.f_hz).abs().total_cmp(&(b.at.f_hz - r.at.f_hz).abs()));
            PeakMatch { reference: *r, other: best.copied() }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn psd(values: &[f64]) -> Psd {
        Psd { f: (0..values.len()).map(|k| k as f64 * 0.5).collect(), value: values.to_vec(), segments: 1 }
    }

    #[test]
    fn prominent_peaks_only() {
        // Peaks at 1.5 Hz (tall), 3.0 Hz (small ripple on a slope), 4.5 Hz.
        let p = psd(&[1.0, 1.0, 1.0, 100.0, 1.0, 2.0, 2.1, 2.0, 1.0, 30.0, 1.0, 1.0]);
        let peaks = find_peaks(&p, &PeakOptions { f_min_hz: 0.0, ..Default::default() });
        let f: Vec<f64> = peaks.iter().map(|k| k.at.f_hz).collect();
        assert_eq!(f, vec![1.5, 4.5]);
        assert!((peaks[0].prominence_db - 20.0).abs() < 1e-9);
    }

    #[test]
    fn matching_reports_the_frequency_error() {
        let mk = |f: f64| Peak { at: SpectralPoint { f_hz: f, psd: 1.0 }, prominence_db: 10.0 };
        let m = match_peaks(&[mk(2.0), mk(8.0)], &[mk(2.1), mk(12.0)], 1.0);
        assert!((m[0].df_hz().unwrap() - 0.1).abs() < 1e-12);
        assert!(m[1].other.is_none());
    }
}
