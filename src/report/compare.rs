//! The validation report of `compare`: PSD overlays (PNG + SVG), a weighted
//! RMS deviation table, matched peaks, `summary.json`, `report.md` and an
//! `index.html` with the SVGs inline, so it opens offline with no assets.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::json;

use super::plot::{self, Curve, PsdPlot};
use crate::analysis::compare::{Comparison, Tolerances};
use crate::analysis::metrics::PAPER_BAND_HZ;
use crate::analysis::record::RecordAnalysis;

/// Report-writing failure, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
}

pub(super) fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), ReportError> {
    let path = dir.join(name);
    std::fs::write(&path, bytes).map_err(|source| ReportError::Io { path: path.display().to_string(), source })
}

/// Unit of a PSD from the signal name.
pub fn psd_unit(name: &str) -> &'static str {
    if name.ends_with("rad_s2") { "PSD [(rad/s²)²/Hz]" } else { "PSD [(m/s²)²/Hz]" }
}

pub(super) fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Inputs of a report.
pub struct CompareInputs<'a> {
    pub measured_name: &'a str,
    pub simulated_name: &'a str,
    pub measured: &'a RecordAnalysis,
    pub simulated: &'a RecordAnalysis,
    pub comparison: &'a Comparison,
    pub tolerances: &'a Tolerances,
}

/// Writes the whole report into `dir` (which must exist): `report.md`,
/// `index.html`, `summary.json` and one PSD overlay per signal (PNG and SVG).
pub fn write_report(dir: &Path, r: &CompareInputs) -> Result<(), ReportError> {
    let c = r.comparison;
    let verdict = if c.pass() { "PASS" } else { "FAIL" };
    let mut md = header_md(r, verdict);
    let rows_html = rms_section(r, &mut md);
    let peaks_html = peaks_section(r, &mut md);
    let _ = writeln!(md, "\n## PSD overlays\n");
    let figures_html = figures(dir, r, &mut md)?;
    write(dir, "summary.json", format!("{:#}\n", summary_json(r)).as_bytes())?;
    write(dir, "report.md", md.as_bytes())?;
    let html = html_page(r, verdict, &rows_html, &peaks_html, &figures_html);
    write(dir, "index.html", html.as_bytes())
}

/// The Markdown title and what was compared with what.
fn header_md(r: &CompareInputs, verdict: &str) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Validation report: {verdict}\n");
    let _ = writeln!(
        md,
        "- measured: `{}` (window {:.2}–{:.2} s)",
        r.measured_name, r.measured.window_s.0, r.measured.window_s.1
    );
    let _ = writeln!(
        md,
        "- simulated: `{}` (window {:.2}–{:.2} s)",
        r.simulated_name, r.simulated.window_s.0, r.simulated.window_s.1
    );
    let _ = writeln!(
        md,
        "- tolerances: weighted RMS within {} %, matched peak frequency within {} Hz or one PSD bin, whichever is wider (search radius {} Hz)\n",
        r.tolerances.weighted_rms_pct, r.tolerances.peak_frequency_hz, r.tolerances.peak_search_radius_hz
    );
    md
}

/// The weighted-RMS table: appended to `md`, returned as HTML rows.
fn rms_section(r: &CompareInputs, md: &mut String) -> String {
    let c = r.comparison;
    let _ = writeln!(
        *md,
        "## Weighted RMS\n\n| signal | weighting | measured | simulated | deviation | result |\n|---|---|---|---|---|---|"
    );
    let mut rows_html = String::new();
    for s in &c.signals {
        let ok = if s.rms_pass { "pass" } else { "FAIL" };
        let _ = writeln!(
            *md,
            "| {} | {} | {:.4} | {:.4} | {:+.2} % | {ok} |",
            s.name,
            s.weighting.name(),
            s.measured_weighted_rms,
            s.simulated_weighted_rms,
            s.deviation_pct
        );
        let _ = writeln!(
            rows_html,
            "<tr class=\"{}\"><td>{}</td><td>{}</td><td>{:.4}</td><td>{:.4}</td><td>{:+.2} %</td><td>{ok}</td></tr>",
            if s.rms_pass { "ok" } else { "bad" },
            esc(&s.name),
            s.weighting.name(),
            s.measured_weighted_rms,
            s.simulated_weighted_rms,
            s.deviation_pct
        );
    }
    if !c.missing_in_simulated.is_empty() {
        let _ = writeln!(*md, "\nNot in the simulated record: {}", c.missing_in_simulated.join(", "));
    }
    rows_html
}

/// The resonance-peak table: appended to `md`, returned as HTML rows.
fn peaks_section(r: &CompareInputs, md: &mut String) -> String {
    let c = r.comparison;
    let _ = writeln!(
        *md,
        "\n## Resonance peaks\n\n| signal | measured f [Hz] | simulated f [Hz] | error [Hz] | result |\n|---|---|---|---|---|"
    );
    let mut peaks_html = String::new();
    for s in &c.signals {
        for pm in &s.peaks {
            let (sim_f, err, ok) = match (pm.other, pm.df_hz()) {
                (Some(o), Some(df)) => {
                    let ok = df.abs() <= s.peak_tolerance_hz + 1e-9;
                    (format!("{:.2}", o.at.f_hz), format!("{df:+.2}"), if ok { "pass" } else { "FAIL" })
                }
                _ => (
                    "–".to_string(),
                    "unmatched".to_string(),
                    if r.tolerances.unmatched_peaks_fail { "FAIL" } else { "note" },
                ),
            };
            let _ = writeln!(*md, "| {} | {:.2} | {sim_f} | {err} | {ok} |", s.name, pm.reference.at.f_hz);
            let _ = writeln!(
                peaks_html,
                "<tr class=\"{}\"><td>{}</td><td>{:.2}</td><td>{sim_f}</td><td>{err}</td><td>{ok}</td></tr>",
                if ok == "FAIL" { "bad" } else { "ok" },
                esc(&s.name),
                pm.reference.at.f_hz
            );
        }
    }

    peaks_html
}

/// The PSD overlays: files in `dir`, image links appended to `md`, returned as HTML figures.
fn figures(dir: &Path, r: &CompareInputs, md: &mut String) -> Result<String, ReportError> {
    let c = r.comparison;
    let mut figures_html = String::new();
    for s in &c.signals {
        let (Some(m), Some(sim)) = (r.measured.signal(&s.name), r.simulated.signal(&s.name)) else { continue };
        let p = PsdPlot {
            title: s.name.clone(),
            y_label: psd_unit(&s.name).into(),
            curves: vec![
                Curve {
                    label: format!("measured, a_w = {:.4}", m.weighted_rms),
                    f_hz: &m.psd.f,
                    value: &m.psd.value,
                    color: plot::PALETTE[0],
                },
                Curve {
                    label: format!("simulated, a_w = {:.4}", sim.weighted_rms),
                    f_hz: &sim.psd.f,
                    value: &sim.psd.value,
                    color: plot::PALETTE[1],
                },
            ],
            f_range_hz: (0.5, 80.0),
            band_hz: Some(PAPER_BAND_HZ),
        };
        let svg = plot::svg(&p, (900, 520))?;
        write(dir, &format!("{}.svg", s.name), svg.as_bytes())?;
        plot::png(&p, (900, 520), &dir.join(format!("{}.png", s.name)))?;
        let _ = writeln!(*md, "![{0}]({0}.png)\n", s.name);
        let _ = writeln!(figures_html, "<figure>{svg}<figcaption>{}</figcaption></figure>", esc(&s.name));
    }

    Ok(figures_html)
}

/// `summary.json`: the verdict, tolerances and every signal's figures.
fn summary_json(r: &CompareInputs) -> serde_json::Value {
    let c = r.comparison;
    json!({
        "pass": c.pass(),
        "measured": r.measured_name,
        "simulated": r.simulated_name,
        "tolerances": {
            "weighted_rms_pct": r.tolerances.weighted_rms_pct,
            "peak_frequency_hz": r.tolerances.peak_frequency_hz,
            "peak_search_radius_hz": r.tolerances.peak_search_radius_hz,
            "unmatched_peaks_fail": r.tolerances.unmatched_peaks_fail,
        },
        "signals": c.signals.iter().map(|s| json!({
            "name": s.name,
            "weighting": s.weighting.name(),
            "measured_weighted_rms": s.measured_weighted_rms,
            "simulated_weighted_rms": s.simulated_weighted_rms,
            "deviation_pct": s.deviation_pct,
            "rms_pass": s.rms_pass,
            "peak_tolerance_hz": s.peak_tolerance_hz,
            "peaks_pass": s.peaks_pass,
            "pass": s.pass(),
            "peaks": s.peaks.iter().map(|pm| json!({
                "measured_f_hz": pm.reference.at.f_hz,
                "measured_psd": pm.reference.at.psd,
                "simulated_f_hz": pm.other.map(|o| o.at.f_hz),
                "simulated_psd": pm.other.map(|o| o.at.psd),
                "error_hz": pm.df_hz(),
            })).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "missing_in_simulated": c.missing_in_simulated,
    })
}

/// `index.html`: one self-contained page (inline SVG, no external assets).
fn html_page(r: &CompareInputs, verdict: &str, rows_html: &str, peaks_html: &str, figures_html: &str) -> String {
    let c = r.comparison;
    let mut html = String::new();
    let _ = writeln!(
        html,
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>roller-hil validation: {verdict}</title><style>\
body{{font-family:sans-serif;max-width:960px;margin:2em auto;color:#222}}\
.verdict{{font-size:1.6em;padding:.4em .8em;border-radius:6px;display:inline-block;color:#fff;background:{}}}\
table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #ccc;padding:.3em .7em;text-align:right}}\
td:first-child{{text-align:left}}tr.bad td{{background:#fde2e2}}figure{{margin:1.5em 0}}svg{{max-width:100%;height:auto}}\
</style></head><body><h1>Validation report</h1><p class=\"verdict\">{verdict}</p>\
<p>measured <code>{}</code> ({:.2}–{:.2} s) against simulated <code>{}</code> ({:.2}–{:.2} s).<br>\
Tolerances: weighted RMS within {} %, matched peak frequency within {} Hz or one PSD bin, whichever is wider.</p>\
<h2>Weighted RMS</h2><table><tr><th>signal</th><th>weighting</th><th>measured</th><th>simulated</th><th>deviation</th><th>result</th></tr>{rows_html}</table>\
<h2>Resonance peaks</h2><table><tr><th>signal</th><th>measured f [Hz]</th><th>simulated f [Hz]</th><th>error [Hz]</th><th>result</th></tr>{peaks_html}</table>\
<h2>PSD overlays</h2><p>Unweighted PSDs; the shaded band is the paper's 0.79–2.6 Hz.</p>{figures_html}</body></html>",
        if c.pass() { "#2e7d32" } else { "#c62828" },
        esc(r.measured_name),
        r.measured.window_s.0,
        r.measured.window_s.1,
        esc(r.simulated_name),
        r.simulated.window_s.0,
        r.simulated.window_s.1,
        r.tolerances.weighted_rms_pct,
        r.tolerances.peak_frequency_hz,
    );
    html
}
