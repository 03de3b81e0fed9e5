//! The `analyze --json` document.

use serde_json::{Value, json};

use crate::analysis::record::{RecordAnalysis, SignalAnalysis};

/// One signal object: weighting, source, metrics, band maximum, peaks, PSD
/// (exactly the documented keys; the plane-fit residual of derived signals
/// is in the text output).
pub fn signal_json(s: &SignalAnalysis) -> Value {
    json!({
        "weighting": s.weighting.name(),
        "source": s.source.name(),
        "weighted_rms": s.weighted_rms,
        "vdv": s.vdv,
        "mtvv": s.mtvv,
        "crest_factor": s.crest_factor,
        "rms": s.rms,
        "band_max": s.band_max.map(|b| json!({"f_hz": b.f_hz, "psd": b.psd})),
        "peaks": s.peaks.iter().map(|p| json!({"f_hz": p.at.f_hz, "psd": p.at.psd})).collect::<Vec<_>>(),
        "psd": {"f_hz": s.psd.f, "value": s.psd.value},
    })
}

/// `{"fs_hz":…,"window_s":[t0,t1],"signals":{name: {...}, …}}`.
pub fn analysis_json(a: &RecordAnalysis) -> Value {
    let mut signals = serde_json::Map::new();
    for s in &a.signals {
        signals.insert(s.name.clone(), signal_json(s));
    }
    json!({"fs_hz": a.fs_hz, "window_s": [a.window_s.0, a.window_s.1], "signals": signals})
}
