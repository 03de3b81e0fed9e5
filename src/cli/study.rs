//! `roller-hil study`: the paper's three-mount comparison for one scenario.
//! Runs rubber, hydraulic and pneumatic in parallel threads on the same
//! terrain, analyses seat, pitch and roll, and writes the paper-style tables
//! (band maximum as in Tables 5 and 8, weighted-RMS changes) and figures
//! beside the paper's own values.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;

use roller_hil::analysis::metrics::PAPER_BAND_HZ;
use roller_hil::analysis::record::{self as rec_analysis, RecordAnalysis};
use roller_hil::config::paper::{EMBEDDED_PAPER, PaperResults, parse_paper};
use roller_hil::model::MountKind;
use roller_hil::record::Record;
use roller_hil::report::compare::psd_unit;
use roller_hil::report::plot::{self, Curve, PsdPlot};
use roller_hil::session::{self, TerrainSource};

use super::ModelArgs;
use super::analyze::AnalysisArgs;

#[derive(Args, Debug)]
pub struct StudyArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Seed of the synthetic terrain shared by the three runs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated time per run, s (default: the scenario's, 55 s).
    #[arg(long = "sim-duration")]
    pub sim_duration: Option<f64>,
    /// Output directory (default: study-SCENARIO).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub analysis: AnalysisArgs,
}

const SIGNALS: [(&str, &str); 3] = [("seat_accel_m_s2", "seat"), ("cab_pitch_accel_rad_s2", "pitch"), ("cab_roll_accel_rad_s2", "roll")];
const MOUNTS: [(MountKind, &str); 3] = [(MountKind::Rubber, "R"), (MountKind::Hydraulic, "H"), (MountKind::Pneumatic, "P")];

fn pct(a: f64, b: f64) -> f64 {
    (a - b) / b * 100.0
}

fn fmt_pct(v: f64) -> String {
    if v.is_nan() { "–".into() } else { format!("{v:+.2} %") }
}

pub fn run(a: StudyArgs) -> Result<ExitCode> {
    let (params, _, scenario) = a.model.load()?;
    let duration_s = a.sim_duration.unwrap_or(scenario.duration_s);
    let opt = a.analysis.options()?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from(format!("study-{}", scenario.name)));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let paper = parse_paper("rig/paper_results.toml (embedded)", EMBEDDED_PAPER, &scenario.name)?;

    let started = std::time::Instant::now();
    let records: Vec<Result<Record>> = std::thread::scope(|scope| {
        let handles: Vec<_> = MOUNTS
            .iter()
            .map(|&(mount, _)| {
                let (params, scenario) = (&params, &scenario);
                scope.spawn(move || -> Result<Record> {
                    let mut sim = session::build(params, scenario, mount, TerrainSource::Synthetic { seed: a.seed }, duration_s)?;
                    let ticks = session::ticks_for(duration_s, scenario.dt_tick_s) as usize;
                    let mut t = Vec::with_capacity(ticks);
                    let mut cols = vec![Vec::with_capacity(ticks); 3];
                    for _ in 0..ticks {
                        let o = sim.step_tick().map_err(|f| anyhow::anyhow!("{} mounts: {f}", mount.name()))?;
                        t.push(o.t_s);
                        cols[0].push(o.seat_accel_m_s2);
                        cols[1].push(o.cab_pitch_accel_rad_s2);
                        cols[2].push(o.cab_roll_accel_rad_s2);
                    }
                    Ok(Record {
                        origin: format!("{} / {}", scenario.name, mount.name()),
                        fs_hz: 1.0 / scenario.dt_tick_s,
                        t_s: t,
                        columns: SIGNALS.iter().map(|(n, _)| n.to_string()).zip(cols).collect(),
                    })
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a simulation thread panicked")))).collect()
    });
    let mut analyses: Vec<RecordAnalysis> = Vec::new();
    for r in records {
        analyses.push(rec_analysis::analyze(&r?, &opt)?);
    }
    let wall = started.elapsed().as_secs_f64();

    let get = |m: usize, sig: &str| analyses[m].signal(sig).context("signal missing from the analysis");
    let mut table = String::new();
    let _ = writeln!(
        table,
        "{} ({} s simulated per mount, seed {}, window {:.0}–{:.0} s)\n",
        scenario.name, duration_s, a.seed, analyses[0].window_s.0, analyses[0].window_s.1
    );
    let _ = writeln!(table, "Maximum PSD in {}–{} Hz (paper Tables 5 and 8):", PAPER_BAND_HZ.0, PAPER_BAND_HZ.1);
    let _ = writeln!(table, "| signal | mount | f [Hz] | paper f [Hz] | max PSD | paper max PSD | ratio |\n|---|---|---|---|---|---|---|");
    let mut json_band = Vec::new();
    for (si, (sig, short)) in SIGNALS.iter().enumerate() {
        for (mi, (_, m)) in MOUNTS.iter().enumerate() {
            let s = get(mi, sig)?;
            let (f, v) = s.band_max.map(|b| (b.f_hz, b.psd)).unwrap_or((f64::NAN, f64::NAN));
            let (pf, pv) = paper.as_ref().map(|p: &PaperResults| (p.band_f_hz[si][mi], p.band_psd[si][mi])).unwrap_or((f64::NAN, f64::NAN));
            let _ = writeln!(table, "| {short} | {m} | {f:.2} | {pf:.2} | {v:.4} | {pv:.4} | {:.1}× |", v / pv);
            json_band.push(json!({"signal": short, "mount": m, "f_hz": f, "psd": v, "paper_f_hz": pf, "paper_psd": pv}));
        }
    }
    let _ = writeln!(table, "\nWeighted RMS (seat Wk, pitch and roll We) and its change between mounts:");
    let _ = writeln!(
        table,
        "| signal | R | H | P | H vs R | paper | P vs R | paper | H vs P | paper |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    let mut json_rms = Vec::new();
    for (si, (sig, short)) in SIGNALS.iter().enumerate() {
        let aw: Vec<f64> = (0..3).map(|m| get(m, sig).map(|s| s.weighted_rms)).collect::<Result<_>>()?;
        let (hr, pr, hp) = (pct(aw[1], aw[0]), pct(aw[2], aw[0]), pct(aw[1], aw[2]));
        let nan3 = [f64::NAN; 3];
        let (phr, ppr, php) = paper.as_ref().map(|p| (p.h_vs_r_pct, p.p_vs_r_pct, p.h_vs_p_pct)).unwrap_or((nan3, nan3, nan3));
        let _ = writeln!(
            table,
            "| {short} | {:.4} | {:.4} | {:.4} | {} | {} | {} | {} | {} | {} |",
            aw[0],
            aw[1],
            aw[2],
            fmt_pct(hr),
            fmt_pct(phr[si]),
            fmt_pct(pr),
            fmt_pct(ppr[si]),
            fmt_pct(hp),
            fmt_pct(php[si])
        );
        json_rms.push(json!({
            "signal": short, "weighted_rms": {"R": aw[0], "H": aw[1], "P": aw[2]},
            "h_vs_r_pct": hr, "p_vs_r_pct": pr, "h_vs_p_pct": hp,
            "paper": {"h_vs_r_pct": nan_null(phr[si]), "p_vs_r_pct": nan_null(ppr[si]), "h_vs_p_pct": nan_null(php[si])},
        }));
    }
    let _ = writeln!(
        table,
        "\nThe absolute levels are far above the paper's, as MODEL.md §12 predicts for Tables 1–4 as printed; \
         the mount-to-mount changes are the comparable part. Paper source: {}.\n",
        paper.as_ref().map(|p| p.source.as_str()).unwrap_or("none for this scenario")
    );
    print!("{table}");

    let mut md = format!("# Study: {}\n\n{table}\n", scenario.name);
    for (sig, short) in SIGNALS {
        let curves: Vec<Curve> = MOUNTS
            .iter()
            .enumerate()
            .map(|(mi, (mount, m))| {
                let s = analyses[mi].signal(sig).context("signal missing")?;
                Ok(Curve {
                    label: format!("{m} ({}), a_w = {:.4}", mount.name(), s.weighted_rms),
                    f_hz: &s.psd.f,
                    value: &s.psd.value,
                    color: plot::PALETTE[mi],
                })
            })
            .collect::<Result<_>>()?;
        let p = PsdPlot {
            title: format!("{}: {short}", scenario.name),
            y_label: psd_unit(sig).into(),
            curves,
            f_range_hz: (0.5, 80.0),
            band_hz: Some(PAPER_BAND_HZ),
        };
        std::fs::write(out.join(format!("{short}.svg")), plot::svg(&p, (900, 520))?)?;
        plot::png(&p, (900, 520), &out.join(format!("{short}.png")))?;
        let _ = writeln!(md, "![{short}]({short}.png)\n");
    }
    std::fs::write(out.join("study.md"), md)?;
    let doc = json!({
        "scenario": scenario.name, "seed": a.seed, "duration_s": duration_s,
        "window_s": [analyses[0].window_s.0, analyses[0].window_s.1],
        "band_max": json_band, "weighted_rms": json_rms,
    });
    std::fs::write(out.join("study.json"), format!("{doc:#}\n"))?;
    eprintln!("three mounts simulated and analysed in {wall:.1} s; wrote {}/study.md, study.json and seat/pitch/roll .png/.svg", out.display());
    Ok(ExitCode::SUCCESS)
}

fn nan_null(v: f64) -> serde_json::Value {
    if v.is_nan() { serde_json::Value::Null } else { json!(v) }
}
