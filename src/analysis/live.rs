//! Streaming comparison of measured against simulated signals, for a
//! running closed loop: ISO 2631-1 weighted RMS through the causal IIR
//! weightings, and a running Welch PSD (4096-sample Hann segments, 50 %
//! overlap) of each side with its peak in 0.5–80 Hz.
//!
//! Pure: samples in, a summary out. It allocates only in `new`; the
//! recorder thread feeds it, never the loop thread. The 14 periodograms of
//! a segment are spread over 14 pushes: done at once, with fresh buffers
//! each, they were a CPU and page-fault burst that stalled the bridge loop
//! for 10-12 ms in the single-vCPU UML guest, at the first segment of
//! every run.

use super::psd::SegmentPeriodogram;
use super::record::default_weighting;
use super::weighting::{IirWeighting, Weighting};

/// The compared signals: simulated column names (the measured side is the
/// rig's seat, floor sensors, and the pitch and roll derived from them), in
/// the order of the channel table.
pub const LIVE_SIGNALS: [&str; 7] = super::channels::COLUMNS;

const SEGMENT: usize = 4096;

struct Side {
    w: IirWeighting,
    sum_sq: f64,
    /// The newest SEGMENT samples, a ring whose oldest sample is at `head`
    /// once full.
    ring: Vec<f64>,
    head: usize,
    /// Sum of the segments' periodograms, unscaled (only its peak is used).
    psd_sum: Vec<f64>,
}

impl Side {
    fn new(w: Weighting, fs: f64, bins: usize) -> Self {
        Self { w: IirWeighting::new(w, fs), sum_sq: 0.0, ring: vec![0.0; SEGMENT], head: 0, psd_sum: vec![0.0; bins] }
    }
}

/// One signal's live figures.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveSignal {
    pub name: &'static str,
    pub weighting: Weighting,
    pub measured_weighted_rms: f64,
    pub simulated_weighted_rms: f64,
    /// (measured − simulated) / simulated, %.
    pub deviation_pct: f64,
    /// PSD peak in 0.5–80 Hz (after at least one segment).
    pub measured_peak_hz: Option<f64>,
    pub simulated_peak_hz: Option<f64>,
}

/// The comparison so far.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveSummary {
    /// Samples compared.
    pub samples: u64,
    pub window_s: f64,
    pub psd_segments: u32,
    pub signals: Vec<LiveSignal>,
}

/// The streaming comparator.
pub struct LiveCompare {
    fs_hz: f64,
    sides: Vec<(Side, Side)>,
    samples: u64,
    since_segment: usize,
    segments: u32,
    periodogram: SegmentPeriodogram,
    /// Periodograms of the current segment still to add, one per push.
    pending: usize,
}

impl LiveCompare {
    pub fn new(fs_hz: f64) -> Self {
        let periodogram = SegmentPeriodogram::new(SEGMENT);
        let bins = periodogram.bins();
        let sides = LIVE_SIGNALS
            .iter()
            .map(|n| {
                let w = default_weighting(n);
                (Side::new(w, fs_hz, bins), Side::new(w, fs_hz, bins))
            })
            .collect();
        Self { fs_hz, sides, samples: 0, since_segment: 0, segments: 0, periodogram, pending: 0 }
    }

    /// One sample of every signal, in [`LIVE_SIGNALS`] order. A non-finite
    /// sample (a sensor gone stale) skips the whole instant.
    pub fn push(&mut self, measured: &[f64; 7], simulated: &[f64; 7]) {
        if measured.iter().chain(simulated).any(|v| !v.is_finite()) {
            return;
        }
        self.samples += 1;
        self.since_segment += 1;
        for (k, (m, s)) in self.sides.iter_mut().enumerate() {
            for (side, x) in [(&mut *m, measured[k]), (&mut *s, simulated[k])] {
                let y = side.w.process(x);
                side.sum_sq += y * y;
                side.ring[side.head] = x;
                side.head = (side.head + 1) % SEGMENT;
            }
        }
        if self.samples as usize >= SEGMENT && self.since_segment >= SEGMENT / 2 {
            self.since_segment = 0;
            self.segments += 1;
            self.pending = 2 * self.sides.len();
        }
        // One periodogram per push: a segment's fourteen end up at most 13
        // samples apart, which a 4096-sample segment does not notice.
        if self.pending > 0 {
            self.pending -= 1;
            let (m, s) = &mut self.sides[self.pending / 2];
            let side = if self.pending.is_multiple_of(2) { m } else { s };
            self.periodogram.add(&side.ring, side.head, &mut side.psd_sum);
        }
    }

    fn peak_hz(&self, side: &Side) -> Option<f64> {
        if self.segments == 0 {
            return None;
        }
        let df = self.fs_hz / SEGMENT as f64;
        side.psd_sum
            .iter()
            .enumerate()
            .filter(|(k, _)| (0.5..=80.0).contains(&(*k as f64 * df)))
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(k, _)| k as f64 * df)
    }

    pub fn summary(&self) -> LiveSummary {
        let n = self.samples.max(1) as f64;
        let signals = LIVE_SIGNALS
            .iter()
            .zip(&self.sides)
            .map(|(name, (m, s))| {
                let (mr, sr) = ((m.sum_sq / n).sqrt(), (s.sum_sq / n).sqrt());
                LiveSignal {
                    name,
                    weighting: m.w.weighting,
                    measured_weighted_rms: mr,
                    simulated_weighted_rms: sr,
                    deviation_pct: if sr > 0.0 { 100.0 * (mr - sr) / sr } else { 0.0 },
                    measured_peak_hz: self.peak_hz(m),
                    simulated_peak_hz: self.peak_hz(s),
                }
            })
            .collect();
        LiveSummary {
            samples: self.samples,
            window_s: self.samples as f64 / self.fs_hz,
            psd_segments: self.segments,
            signals,
        }
    }
}

impl LiveSummary {
    /// The JSON document published on `roller/<rig>/compare/live` and recorded as `/compare/live`.
    pub fn to_json(&self, t_s: f64) -> serde_json::Value {
        serde_json::json!({
            "t_s": t_s,
            "samples": self.samples,
            "window_s": self.window_s,
            "psd_segments": self.psd_segments,
            "signals": self.signals.iter().map(|s| serde_json::json!({
                "name": s.name,
                "weighting": s.weighting.name(),
                "measured_weighted_rms": s.measured_weighted_rms,
                "simulated_weighted_rms": s.simulated_weighted_rms,
                "deviation_pct": s.deviation_pct,
                "measured_peak_hz": s.measured_peak_hz,
                "simulated_peak_hz": s.simulated_peak_hz,
            })).collect::<Vec<_>>(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn equal_streams_agree_and_a_scaled_stream_shows_its_gain_and_peak() {
        let fs = 1000.0;
        let mut same = LiveCompare::new(fs);
        let mut scaled = LiveCompare::new(fs);
        for k in 0..20_000 {
            let t = k as f64 / fs;
            let x = (2.0 * PI * 4.0 * t).sin() + 0.3 * (2.0 * PI * 11.0 * t).sin();
            let sim = [x; 7];
            same.push(&sim, &sim);
            scaled.push(&[1.2 * x; 7], &sim);
        }
        let a = same.summary();
        assert!(a.signals.iter().all(|s| s.deviation_pct.abs() < 1e-9));
        let b = scaled.summary();
        for s in &b.signals {
            assert!((s.deviation_pct - 20.0).abs() < 1e-6, "{}: {}", s.name, s.deviation_pct);
            let p = s.measured_peak_hz.unwrap();
            assert!((p - 4.0).abs() < 0.25, "peak {p}");
        }
        assert!(b.psd_segments >= 8 && (b.window_s - 20.0).abs() < 1e-9);
        // A stale instant is skipped, not averaged in.
        let mut c = LiveCompare::new(fs);
        c.push(&[f64::NAN; 7], &[1.0; 7]);
        assert_eq!(c.summary().samples, 0);
        c.push(&[1.0; 7], &[1.0; 7]);
        assert_eq!(c.summary().signals[0].measured_peak_hz, None, "no peak before a whole segment");
    }
}
