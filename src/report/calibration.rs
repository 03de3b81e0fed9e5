//! The calibration report: `summary.json`, the calibrated rig and scenario
//! files, and `report/index.html` with the objective against evaluation,
//! the parameter table (initial, fitted, bounds, standard error,
//! sensitivity), the residuals or published figures before and after, the
//! warnings, and PSD overlays of target, initial and calibrated model per
//! mount and signal (SVG beside the page, so it opens offline).
//!
//! Numbers in, bytes out; the caller says where.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::{Value, json};

use super::compare::{ReportError, esc, psd_unit, write};
use super::json::num_or_null;
use super::plot::{self, Curve, PALETTE, PsdPlot};
use crate::analysis::calibration::{Evaluation, Figure, Outcome, SignalSummary, TargetSummary};
use crate::analysis::fit::Scale;
use crate::analysis::metrics::PAPER_BAND_HZ;
use crate::config::calibration::CalibrationSpec;
use crate::model::MountKind;

/// Facts of the run the outcome does not hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunFacts {
    pub wall_s: f64,
    pub threads: usize,
}

/// A calibrated pair of files for one mount.
pub struct CalibratedFiles {
    pub mount: MountKind,
    pub rig: String,
    pub scenario: String,
}

fn figures_json(initial: &[Figure], best: &[Figure]) -> Value {
    initial
        .iter()
        .zip(best)
        .map(|(a, b)| {
            json!({"name": a.name, "target": num_or_null(a.target), "initial": num_or_null(a.model),
                   "final": num_or_null(b.model), "log_residual_initial": num_or_null(a.set.raw[0]),
                   "log_residual_final": num_or_null(b.set.raw[0])})
        })
        .collect()
}

/// The document `summary.json` holds.
pub fn summary_json(spec: &CalibrationSpec, out: &Outcome, facts: RunFacts) -> Value {
    let params: Vec<Value> = out
        .parameters
        .iter()
        .zip(&spec.parameters)
        .map(|(p, s)| {
            json!({"path": p.path, "mount": p.mount.map(MountKind::name), "initial": p.initial, "fitted": p.fitted,
                   "min": p.min, "max": p.max, "scale": if s.bounds.scale == Scale::Log { "log" } else { "linear" },
                   "tied": s.tied.iter().map(ToString::to_string).collect::<Vec<_>>(),
                   "std_error": p.std_error.map_or(Value::Null, num_or_null),
                   "sensitivity": num_or_null(p.sensitivity), "at_bound": p.at_bound})
        })
        .collect();
    let residuals: Vec<Value> = out
        .initial
        .sets
        .iter()
        .zip(&out.best.sets)
        .map(|(a, b)| json!({"name": a.name, "weight": a.weight, "rms_initial": num_or_null(a.mean_square().sqrt()), "rms_final": num_or_null(b.mean_square().sqrt())}))
        .collect();
    let (target, figures) = match &out.target {
        TargetSummary::Record { origin, .. } => (json!({"record": origin}), Value::Null),
        TargetSummary::Figures { origin, initial, best } => (json!({"figures": origin}), figures_json(initial, best)),
    };
    let evaluations = out.history.len();
    json!({
        "calibration": spec.file,
        "target": target,
        "mounts": spec.model.mounts.iter().map(|m| m.name()).collect::<Vec<_>>(),
        "seeds": {"first": spec.model.seed, "count": spec.model.seeds},
        "parameters": params,
        "objective": {"initial": num_or_null(out.initial.objective), "final": num_or_null(out.best.objective),
                      "signals": spec.objective.signals.iter().map(|(s, w)| json!({"name": s, "weight": w})).collect::<Vec<_>>()},
        "evaluations": evaluations,
        "jacobian_evaluations": out.jacobian_evaluations,
        "budget": spec.budget,
        "converged": out.converged,
        "termination": out.termination,
        "residual_variance": out.local.residual_variance.map_or(Value::Null, num_or_null),
        "residuals": residuals,
        "figures": figures,
        "warnings": out.warnings,
        "history": out.history.iter().map(|e| num_or_null(e.objective)).collect::<Vec<_>>(),
        "wall_s": facts.wall_s,
        "evaluations_per_s": (evaluations + out.jacobian_evaluations) as f64 / facts.wall_s.max(1e-9),
        "threads": facts.threads,
    })
}

/// Writes `summary.json`, the calibrated files and `report/` into `dir`.
pub fn write_all(
    dir: &Path,
    spec: &CalibrationSpec,
    out: &Outcome,
    files: &[CalibratedFiles],
    facts: RunFacts,
) -> Result<(), ReportError> {
    let report = dir.join("report");
    std::fs::create_dir_all(&report)
        .map_err(|source| ReportError::Io { path: report.display().to_string(), source })?;
    let summary = summary_json(spec, out, facts);
    write(dir, "summary.json", format!("{summary:#}\n").as_bytes())?;
    for f in files {
        let suffix = if files.len() > 1 { format!("-{}", f.mount.name()) } else { String::new() };
        write(dir, &format!("calibrated-rig{suffix}.toml"), f.rig.as_bytes())?;
        write(dir, &format!("calibrated-scenario{suffix}.toml"), f.scenario.as_bytes())?;
    }
    let mut html = String::from(
        "<!doctype html><meta charset=utf-8><title>Calibration</title><style>body{font-family:sans-serif;max-width:1000px;margin:auto}td,th{padding:2px 8px;text-align:right}th:first-child,td:first-child{text-align:left}</style>",
    );
    let _ = write!(
        html,
        "<h1>Calibration: {}</h1><p>{}. Objective {:.4e} → {:.4e} after {} evaluations (+{} for the Jacobian), {:.1} s on {} threads. <a href=\"../summary.json\">summary.json</a></p>",
        esc(&spec.file),
        if out.converged { "Converged" } else { "Not converged" },
        out.initial.objective,
        out.best.objective,
        out.history.len(),
        out.jacobian_evaluations,
        facts.wall_s,
        facts.threads
    );
    html += &parameter_table(out);
    if !out.warnings.is_empty() {
        html += "<h2>Warnings</h2><ul>";
        for w in &out.warnings {
            let _ = write!(html, "<li>{}</li>", esc(w));
        }
        html += "</ul>";
    }
    html += "<h2>Objective against evaluation</h2>";
    html += &objective_chart(&out.history);
    html += &residual_table(out);
    html += "<h2>PSD: target, initial and calibrated</h2>";
    for (c, case) in out.best.cases.iter().flatten().enumerate() {
        for (i, s) in case.signals.iter().enumerate() {
            let stem = format!("psd_{}_{}", case.mount.name(), s.name);
            psd_overlay(&report, &stem, &format!("{}: {}", case.mount.name(), s.name), out, c, i)?;
            let _ = write!(html, "<p><img src=\"{stem}.svg\" width=900></p>");
        }
    }
    write(&report, "index.html", html.as_bytes())
}

fn parameter_table(out: &Outcome) -> String {
    let mut h = String::from(
        "<h2>Parameters</h2><table><tr><th>path</th><th>mount</th><th>initial</th><th>fitted</th><th>min</th><th>max</th><th>std error</th><th>sensitivity ‖∂r/∂q‖</th></tr>",
    );
    for p in &out.parameters {
        let se = p.std_error.map_or("–".to_string(), |v| format!("{v:.3e}"));
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{:.4e}</td><td>{}{:.4e}</td><td>{:.3e}</td><td>{:.3e}</td><td>{se}</td><td>{:.3e}</td></tr>",
            esc(&p.path),
            p.mount.map_or("all", MountKind::name),
            p.initial,
            if p.at_bound { "⚠ " } else { "" },
            p.fitted,
            p.min,
            p.max,
            p.sensitivity
        );
    }
    h + "</table>"
}

fn residual_table(out: &Outcome) -> String {
    if let TargetSummary::Figures { initial, best, .. } = &out.target {
        let mut h = String::from(
            "<h2>Published figures</h2><p>Band maxima in the signal's PSD unit (paper band 0.79–2.6 Hz), weighted-RMS changes in %.</p><table><tr><th>figure</th><th>paper</th><th>initial</th><th>calibrated</th></tr>",
        );
        for (a, b) in initial.iter().zip(best) {
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td></tr>",
                esc(&a.name),
                a.target,
                a.model,
                b.model
            );
        }
        return h + "</table>";
    }
    let mut h = String::from(
        "<h2>Residuals (RMS per set)</h2><table><tr><th>set</th><th>weight</th><th>initial</th><th>calibrated</th></tr>",
    );
    for (a, b) in out.initial.sets.iter().zip(&out.best.sets) {
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{:.4}</td><td>{:.4}</td></tr>",
            esc(&a.name),
            a.weight,
            a.mean_square().sqrt(),
            b.mean_square().sqrt()
        );
    }
    h + "</table>"
}

/// An inline SVG: each evaluation's objective (dots) and the best so far
/// (line), log scale.
fn objective_chart(history: &[Evaluation]) -> String {
    let (w, h, m) = (700.0, 280.0, 50.0);
    let finite: Vec<f64> = history.iter().map(|e| e.objective).filter(|v| v.is_finite() && *v > 0.0).collect();
    let hi = finite.iter().copied().fold(f64::MIN_POSITIVE, f64::max);
    let lo = finite.iter().copied().fold(hi, f64::min).min(hi / 10.0);
    let (l0, l1) = (lo.log10().floor(), hi.log10().ceil().max(lo.log10().floor() + 1.0));
    let n = history.len().max(2) as f64 - 1.0;
    let x = |k: usize| m + (w - 2.0 * m) * k as f64 / n;
    let y = |v: f64| h - m - (h - 2.0 * m) * (v.max(lo).log10() - l0) / (l1 - l0);
    let mut s = format!("<svg width={w} height={h} xmlns=\"http://www.w3.org/2000/svg\" font-size=12>");
    let _ = write!(
        s,
        "<text x=4 y={m}>1e{l1}</text><text x=4 y={}>1e{l0}</text><text x={m} y={}>evaluation</text>",
        h - m,
        h - 8.0
    );
    let mut best = f64::INFINITY;
    let mut line = Vec::new();
    for (k, e) in history.iter().enumerate() {
        if e.objective.is_finite() {
            let _ = write!(s, "<circle cx={:.1} cy={:.1} r=2 fill=\"#999\"/>", x(k), y(e.objective));
        }
        best = best.min(e.objective);
        if best.is_finite() {
            line.push(format!("{:.1},{:.1}", x(k), y(best)));
        }
    }
    let _ = write!(s, "<polyline fill=none stroke=\"#d62728\" stroke-width=2 points=\"{}\"/></svg>", line.join(" "));
    s
}

fn signal_of(e: &Evaluation, case: usize, i: usize) -> Option<&SignalSummary> {
    e.cases.as_ref().ok()?.get(case)?.signals.get(i)
}

fn psd_overlay(dir: &Path, stem: &str, title: &str, out: &Outcome, case: usize, i: usize) -> Result<(), ReportError> {
    let (Some(init), Some(best)) = (signal_of(&out.initial, case, i), signal_of(&out.best, case, i)) else {
        return Ok(());
    };
    let marker: (Vec<f64>, Vec<f64>);
    let mut curves = Vec::new();
    match &out.target {
        TargetSummary::Record { signals, .. } => {
            if let Some(m) = signals.get(i) {
                curves.push(Curve { label: "measured".into(), f_hz: &m.psd.f, value: &m.psd.value, color: PALETTE[0] });
            }
        }
        TargetSummary::Figures { initial, .. } => {
            let mount = out.best.cases.as_ref().ok().and_then(|c| c.get(case)).map(|c| c.mount);
            let tag = match mount {
                Some(MountKind::Rubber) => "(R)",
                Some(MountKind::Hydraulic) => "(H)",
                Some(MountKind::Pneumatic) => "(P)",
                None => "",
            };
            let target =
                initial.iter().find(|f| f.name.starts_with(&init.name) && f.name.ends_with(tag)).map(|f| f.target);
            marker = (vec![PAPER_BAND_HZ.0, PAPER_BAND_HZ.1], vec![target.unwrap_or(f64::NAN); 2]);
            curves.push(Curve {
                label: "paper band maximum".into(),
                f_hz: &marker.0,
                value: &marker.1,
                color: PALETTE[0],
            });
        }
    }
    curves.push(Curve { label: "initial".into(), f_hz: &init.psd.f, value: &init.psd.value, color: PALETTE[1] });
    curves.push(Curve { label: "calibrated".into(), f_hz: &best.psd.f, value: &best.psd.value, color: PALETTE[2] });
    let p = PsdPlot {
        title: title.into(),
        y_label: psd_unit(&init.name).into(),
        curves,
        f_range_hz: (0.3, 30.0),
        band_hz: Some(PAPER_BAND_HZ),
    };
    write(dir, &format!("{stem}.svg"), plot::svg(&p, (900, 520))?.as_bytes())
}
