//! The drive-iteration reports: the FRF's magnitude and coherence plots,
//! and the iteration report (`summary.json`, `index.html` with the error
//! per channel against iteration, PSD overlays of target and response for
//! the first and last iteration, a short time overlay, and the ISO 2631-1
//! weighted RMS of target and response).
//!
//! Numbers in, bytes out; the caller says where.

use std::fmt::Write as _;
use std::path::Path;

use super::compare::ReportError;
use super::plot::{self, Curve, PALETTE, PsdPlot};
use crate::analysis::frf::Frf;
use crate::analysis::psd::welch;
use crate::analysis::record::FLOORS;
use crate::analysis::weighting::{Weighting, apply_exact};

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), ReportError> {
    let path = dir.join(name);
    std::fs::write(&path, bytes).map_err(|source| ReportError::Io { path: path.display().to_string(), source })
}

fn both(dir: &Path, stem: &str, p: &PsdPlot) -> Result<(), ReportError> {
    plot::png(p, (900, 560), &dir.join(format!("{stem}.png")))?;
    write(dir, &format!("{stem}.svg"), plot::svg(p, (900, 560))?.as_bytes())
}

/// `frf_magnitude.{png,svg}` (|H| of each floor to the actuator under it)
/// and `frf_coherence.{png,svg}`.
pub fn frf_plots(dir: &Path, frf: &Frf) -> Result<(), ReportError> {
    let mags: Vec<Vec<f64>> = (0..4).map(|i| frf.h.iter().map(|m| m[(i, i)].norm()).collect()).collect();
    let cohs: Vec<Vec<f64>> = (0..4).map(|o| frf.coherence.iter().map(|c| c[o]).collect()).collect();
    fn curves<'a>(f_hz: &'a [f64], v: &'a [Vec<f64>], what: &str) -> Vec<Curve<'a>> {
        (0..4).map(|i| Curve { label: format!("{what} {}", i + 1), f_hz, value: &v[i], color: PALETTE[i] }).collect()
    }
    let mag = PsdPlot {
        title: "rig FRF: floor n per actuator n".into(),
        y_label: "|H| [(m/s²)/m]".into(),
        curves: curves(&frf.f_hz, &mags, "floor/actuator"),
        f_range_hz: (0.5, 50.0),
        band_hz: None,
    };
    both(dir, "frf_magnitude", &mag)?;
    let coh = PsdPlot {
        title: "multiple coherence per floor".into(),
        y_label: "γ²".into(),
        curves: curves(&frf.f_hz, &cohs, "floor"),
        f_range_hz: (0.5, 50.0),
        band_hz: None,
    };
    both(dir, "frf_coherence", &coh)
}

/// What the iteration report shows.
pub struct IterationReport<'a> {
    pub target: &'a [Vec<f64>],
    pub first: Option<&'a [Vec<f64>]>,
    pub last: Option<&'a [Vec<f64>]>,
    pub dt_s: f64,
    /// `[k][channel]`, %.
    pub errors_pct: Vec<Vec<f64>>,
    pub open_loop_error_pct: Option<&'a [f64]>,
    pub tolerance_pct: f64,
    pub converged: bool,
    pub stopped: Option<&'a str>,
    pub clipped: Vec<[usize; 4]>,
    pub summary: serde_json::Value,
}

fn weighted_rms(x: &[f64], fs: f64) -> f64 {
    let y = apply_exact(Weighting::Wk, x, fs);
    (y.iter().map(|v| v * v).sum::<f64>() / y.len().max(1) as f64).sqrt()
}

/// `summary.json` and `index.html` with their figures.
pub fn iteration_report(dir: &Path, r: &IterationReport) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io { path: dir.display().to_string(), source })?;
    write(dir, "summary.json", format!("{:#}\n", r.summary).as_bytes())?;
    let fs = 1.0 / r.dt_s;
    let mut html = String::from(
        "<!doctype html><meta charset=utf-8><title>Drive iteration</title><style>body{font-family:sans-serif;max-width:1000px;margin:auto}td,th{padding:2px 8px;text-align:right}</style>",
    );
    let verdict = if r.converged { "converged" } else { "not converged" };
    let _ = write!(
        html,
        "<h1>Drive iteration: {verdict}</h1><p>Tolerance {} % RMS error per floor channel.",
        r.tolerance_pct
    );
    if let Some(s) = r.stopped {
        let _ = write!(html, " <b>Stopped early:</b> {}", escape(s));
    }
    html.push_str("</p><h2>RMS error per channel (%)</h2><table><tr><th>iteration</th>");
    for f in FLOORS {
        let _ = write!(html, "<th>{f}</th>");
    }
    html.push_str("<th>clipped samples</th></tr>");
    if let Some(ol) = r.open_loop_error_pct {
        html.push_str("<tr><td>open loop (model setpoints)</td>");
        for e in ol {
            let _ = write!(html, "<td>{e:.2}</td>");
        }
        html.push_str("<td></td></tr>");
    }
    for (k, e) in r.errors_pct.iter().enumerate() {
        let _ = write!(html, "<tr><td>{k}</td>");
        for e in e {
            let _ = write!(html, "<td>{e:.2}</td>");
        }
        let _ = write!(html, "<td>{:?}</td></tr>", r.clipped.get(k).copied().unwrap_or_default());
    }
    html.push_str("</table>");
    html.push_str(&error_chart(&r.errors_pct, r.tolerance_pct));
    html.push_str("<h2>ISO 2631-1 weighted RMS (W<sub>k</sub>), m/s²</h2><table><tr><th>channel</th><th>target</th><th>last response</th><th>deviation %</th></tr>");
    for (c, name) in FLOORS.iter().enumerate() {
        let t = weighted_rms(&r.target[c], fs);
        let y = r.last.map_or(f64::NAN, |l| weighted_rms(&l[c], fs));
        let _ =
            write!(html, "<tr><td>{name}</td><td>{t:.4}</td><td>{y:.4}</td><td>{:+.2}</td></tr>", 100.0 * (y - t) / t);
    }
    html.push_str("</table><h2>PSD: target, first and last response</h2>");
    for (c, name) in FLOORS.iter().enumerate() {
        psd_overlay(dir, r, c, name)?;
        let _ = write!(html, "<p><img src=\"psd_{name}.svg\" width=900></p>");
    }
    html.push_str("<h2>Time: target and last response, 0.5 s</h2>");
    if let Some(last) = r.last {
        for (c, name) in FLOORS.iter().enumerate() {
            html.push_str(&time_chart(name, &r.target[c], &last[c], r.dt_s));
        }
    }
    write(dir, "index.html", html.as_bytes())
}

fn psd_overlay(dir: &Path, r: &IterationReport, c: usize, name: &str) -> Result<(), ReportError> {
    let nseg = 2048.min(r.target[c].len() / 2).max(64);
    let p = |x: &[f64]| welch(x, 1.0 / r.dt_s, nseg).ok();
    let t = p(&r.target[c]);
    let first = r.first.and_then(|f| p(&f[c]));
    let last = r.last.and_then(|l| p(&l[c]));
    let mut curves = Vec::new();
    for (label, psd, color) in
        [("target", &t, PALETTE[0]), ("iteration 0", &first, PALETTE[1]), ("last", &last, PALETTE[2])]
    {
        if let Some(psd) = psd {
            curves.push(Curve { label: label.into(), f_hz: &psd.f, value: &psd.value, color });
        }
    }
    let plot = PsdPlot {
        title: format!("{name}: PSD"),
        y_label: "PSD [(m/s²)²/Hz]".into(),
        curves,
        f_range_hz: (0.5, 100.0),
        band_hz: Some((0.5, 50.0)),
    };
    both(dir, &format!("psd_{name}"), &plot)
}

/// An inline SVG line chart: the error of each channel against iteration.
fn error_chart(errors: &[Vec<f64>], tol: f64) -> String {
    let (w, h, m) = (600.0, 260.0, 40.0);
    let top = errors.iter().flatten().copied().filter(|v| v.is_finite()).fold(tol, f64::max) * 1.1;
    let kmax = (errors.len().max(2) - 1) as f64;
    let x = |k: f64| m + (w - 2.0 * m) * k / kmax;
    let y = |e: f64| h - m - (h - 2.0 * m) * e / top;
    let mut s = format!("<svg width={w} height={h} xmlns=\"http://www.w3.org/2000/svg\" font-size=12>");
    let _ = write!(s, "<line x1={m} y1={0} x2={1} y2={0} stroke=gray stroke-dasharray=4/>", y(tol), w - m);
    let _ = write!(s, "<text x={} y={}>tolerance {tol} %</text>", w - m - 110.0, y(tol) - 4.0);
    let _ = write!(s, "<text x=4 y={}>{top:.0} %</text><text x={m} y={}>iteration</text>", m, h - 8.0);
    for c in 0..4 {
        let pts: Vec<String> = errors
            .iter()
            .enumerate()
            .map(|(k, e)| format!("{:.1},{:.1}", x(k as f64), y(e.get(c).copied().unwrap_or(0.0))))
            .collect();
        let p = PALETTE[c];
        let _ = write!(
            s,
            "<polyline fill=none stroke=\"rgb({},{},{})\" stroke-width=2 points=\"{}\"/>",
            p.0,
            p.1,
            p.2,
            pts.join(" ")
        );
    }
    s.push_str("</svg>");
    s
}

/// An inline SVG of the first 0.5 s after the first second.
fn time_chart(name: &str, target: &[f64], resp: &[f64], dt_s: f64) -> String {
    let k0 = ((1.0 / dt_s) as usize).min(target.len().saturating_sub(1));
    let k1 = (k0 + (0.5 / dt_s) as usize).min(target.len()).min(resp.len());
    let (w, h) = (900.0, 160.0);
    let peak = target[k0..k1].iter().chain(&resp[k0..k1]).fold(1e-12, |a: f64, v| a.max(v.abs()));
    let line = |x: &[f64], color: &str| {
        let pts: Vec<String> = x[k0..k1]
            .iter()
            .enumerate()
            .map(|(i, v)| format!("{:.1},{:.1}", w * i as f64 / (k1 - k0).max(1) as f64, h / 2.0 - 0.45 * h * v / peak))
            .collect();
        format!("<polyline fill=none stroke={color} stroke-width=1.5 points=\"{}\"/>", pts.join(" "))
    };
    format!(
        "<p>{name} (±{peak:.2} m/s², {:.1}-{:.1} s; blue target, red response)</p><svg width={w} height={h} xmlns=\"http://www.w3.org/2000/svg\">{}{}</svg>",
        k0 as f64 * dt_s,
        k1 as f64 * dt_s,
        line(target, "#1f77b4"),
        line(resp, "#d62728")
    )
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}
