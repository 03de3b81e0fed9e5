//! The `analyze --json` document.

use serde_json::{Value, json};

use crate::analysis::ensemble::{EnsembleAnalysis, Spread};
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

/// A number, or `null` for NaN (an interval of one member, a missing band).
pub fn num_or_null(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// `{"n", "mean", "sd", "min", "max", "ci95": [lo, hi]}`; undefined parts are `null`.
pub fn spread_json(s: &Spread) -> Value {
    json!({
        "n": s.n,
        "mean": num_or_null(s.mean),
        "sd": num_or_null(s.sd),
        "min": num_or_null(s.min),
        "max": num_or_null(s.max),
        "ci95": [num_or_null(s.ci95.0), num_or_null(s.ci95.1)],
    })
}

/// `{"members": N, "window_s": [t0, t1], "signals": {name: {"weighted_rms": spread, "vdv", "band_max_psd", "band_max_f_hz"}}}`.
pub fn ensemble_json(e: &EnsembleAnalysis) -> Value {
    let mut signals = serde_json::Map::new();
    for s in &e.signals {
        signals.insert(
            s.name.clone(),
            json!({
                "weighted_rms": spread_json(&s.weighted_rms),
                "vdv": spread_json(&s.vdv),
                "band_max_psd": spread_json(&s.band_max_psd),
                "band_max_f_hz": spread_json(&s.band_max_f_hz),
            }),
        );
    }
    json!({"members": e.members, "window_s": [e.mean.window_s.0, e.mean.window_s.1], "signals": signals})
}
