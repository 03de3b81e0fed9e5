//! `roller-hil study`: the paper's three-mount comparison for one scenario,
//! over an ensemble of terrain seeds. Every (mount, seed) member runs in
//! parallel (rayon); the three mounts of one seed share its terrain, so the
//! mount-to-mount changes are paired per seed. Writes the paper-style tables
//! (band maximum as in Tables 5 and 8, weighted-RMS changes) with the
//! ensemble's spread and 95 % intervals beside the paper's own values, and
//! the ensemble-mean PSD figures.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::{Value, json};

use roller_hil::analysis::ensemble::{self, EnsembleAnalysis, Spread};
use roller_hil::analysis::metrics::PAPER_BAND_HZ;
use roller_hil::analysis::record::{self as rec_analysis, AnalyzeOptions, RecordAnalysis};
use roller_hil::batch;
use roller_hil::config::paper::{EMBEDDED_PAPER, PaperResults, parse_paper};
use roller_hil::model::{MountKind, Params, Scenario};
use roller_hil::report::compare::psd_unit;
use roller_hil::report::ensemble::{mean_ci, range, sig4};
use roller_hil::report::json::{num_or_null, spread_json};
use roller_hil::report::plot::{self, Curve, PsdPlot};
use roller_hil::session::{self, TerrainSource};

use super::ModelArgs;
use super::analyze::AnalysisArgs;

#[derive(Args, Debug)]
pub struct StudyArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// First seed of the synthetic terrain; the three mounts of a seed share its terrain.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Terrain realisations per mount (seed, seed+1, …). Rubber travel and compaction are chaotic: one run is one sample.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub seeds: u64,
    /// Worker threads (default: one per core). The result does not depend on it.
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Simulated time per run, s (default: the scenario's, 55 s).
    #[arg(long = "sim-duration")]
    pub sim_duration: Option<f64>,
    /// Output directory (default: study-SCENARIO).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print study.json on standard output instead of the tables.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub analysis: AnalysisArgs,
}

const SIGNALS: [(&str, &str); 3] =
    [("seat_accel_m_s2", "seat"), ("cab_pitch_accel_rad_s2", "pitch"), ("cab_roll_accel_rad_s2", "roll")];
const MOUNTS: [(MountKind, &str); 3] =
    [(MountKind::Rubber, "R"), (MountKind::Hydraulic, "H"), (MountKind::Pneumatic, "P")];
/// The mount pairs whose weighted-RMS change the paper reports: (a, b) is "a vs b".
const CHANGES: [(usize, usize, &str); 3] = [(1, 0, "H vs R"), (2, 0, "P vs R"), (1, 2, "H vs P")];

/// One mount's ensemble and its members, in seed order.
struct MountEnsemble {
    members: Vec<RecordAnalysis>,
    stats: EnsembleAnalysis,
}

pub fn run(a: StudyArgs) -> Result<ExitCode> {
    let (params, _, scenario) = a.model.load()?;
    let duration_s = a.sim_duration.unwrap_or(scenario.duration_s);
    anyhow::ensure!(duration_s.is_finite() && duration_s > 0.0, "--sim-duration must be a positive number of seconds");
    let opt = a.analysis.options()?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from(format!("study-{}", scenario.name)));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let paper = parse_paper("rig/paper_results.toml (embedded)", EMBEDDED_PAPER, &scenario.name)?;
    let seeds = batch::seeds(a.seed, a.seeds as usize);

    let started = std::time::Instant::now();
    let mounts = simulate_members(&params, &scenario, &seeds, duration_s, &opt, a.jobs)?;
    let wall_s = started.elapsed().as_secs_f64();

    let window = mounts[0].stats.mean.window_s;
    let mut table = format!(
        "{} ({duration_s} s simulated per run, {} seed(s) {}…{} per mount, window {:.0}–{:.0} s)\n\n",
        scenario.name,
        seeds.len(),
        seeds[0],
        seeds[seeds.len() - 1],
        window.0,
        window.1
    );
    if seeds.len() > 1 {
        table += "Cells: ensemble mean [95 % interval of the mean, Student t]; sd is the members' sample standard deviation.\n\n";
    }
    let json_band = band_table(&mut table, &mounts, paper.as_ref())?;
    let json_rms = rms_table(&mut table, &mounts)?;
    let json_changes = change_table(&mut table, &mounts, paper.as_ref())?;
    let _ = writeln!(
        table,
        "\nThe absolute levels are far above the paper's, as MODEL.md §12 predicts for Tables 1–4 as printed; \
         the mount-to-mount changes are the comparable part. Paper source: {}.\n",
        paper.as_ref().map(|p| p.source.as_str()).unwrap_or("none for this scenario")
    );

    let md = write_plots(&out, &scenario.name, &mounts, format!("# Study: {}\n\n{table}\n", scenario.name))?;
    std::fs::write(out.join("study.md"), md).with_context(|| format!("writing {}/study.md", out.display()))?;
    let doc = json!({
        "scenario": scenario.name, "seed": a.seed, "seeds": seeds, "duration_s": duration_s,
        "window_s": [window.0, window.1], "wall_s": wall_s,
        "band_max": json_band, "weighted_rms": json_rms, "changes": json_changes,
    });
    std::fs::write(out.join("study.json"), format!("{doc:#}\n"))
        .with_context(|| format!("writing {}/study.json", out.display()))?;
    if a.json {
        println!("{doc:#}");
    } else {
        print!("{table}");
    }
    eprintln!(
        "{} runs ({} seed(s) × 3 mounts) simulated and analysed in {wall_s:.1} s; wrote {}/study.md, study.json and seat/pitch/roll .png/.svg",
        3 * seeds.len(),
        seeds.len(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Runs every (mount, seed) member in parallel and summarises each mount.
fn simulate_members(
    params: &Params,
    scenario: &Scenario,
    seeds: &[u64],
    duration_s: f64,
    opt: &AnalyzeOptions,
    jobs: usize,
) -> Result<Vec<MountEnsemble>> {
    let items: Vec<(MountKind, u64)> = MOUNTS.iter().flat_map(|&(m, _)| seeds.iter().map(move |&s| (m, s))).collect();
    let ticks = session::ticks_for(duration_s, scenario.dt_tick_s);
    let results = batch::par_members(&items, jobs, |&(mount, seed)| -> Result<RecordAnalysis> {
        let origin = format!("{} / {} / seed {seed}", scenario.name, mount.name());
        let mut sim = session::build(params, scenario, mount, TerrainSource::Synthetic { seed }, duration_s)
            .with_context(|| origin.clone())?;
        let mut rec = batch::ride_record(&mut sim, ticks, &origin, &mut |_| Ok(()))?;
        rec.columns.truncate(SIGNALS.len());
        Ok(rec_analysis::analyze(&rec, opt)?)
    })?;
    let mut all = results.into_iter();
    let mut mounts = Vec::with_capacity(MOUNTS.len());
    for _ in MOUNTS {
        let members: Vec<RecordAnalysis> = all.by_ref().take(seeds.len()).collect::<Result<_>>()?;
        let stats = ensemble::summarize(&members, &opt.peaks)?;
        mounts.push(MountEnsemble { members, stats });
    }
    Ok(mounts)
}

fn spread<'a>(m: &'a MountEnsemble, sig: &str) -> Result<&'a ensemble::SignalSpread> {
    m.stats.signal(sig).with_context(|| format!("signal {sig} missing from the analysis"))
}

fn inside(s: &Spread, paper: f64) -> &'static str {
    if s.n < 2 || paper.is_nan() {
        "–"
    } else if s.ci_contains(paper) {
        "yes"
    } else {
        "no"
    }
}

/// The paper-band maximum per signal and mount (paper Tables 5 and 8).
fn band_table(t: &mut String, mounts: &[MountEnsemble], paper: Option<&PaperResults>) -> Result<Vec<Value>> {
    let _ = writeln!(t, "Maximum PSD in {}–{} Hz (paper Tables 5 and 8):", PAPER_BAND_HZ.0, PAPER_BAND_HZ.1);
    let _ = writeln!(
        t,
        "| signal | mount | f [Hz] | f range | paper f [Hz] | max PSD | sd | paper max PSD | ratio | paper in 95 % interval |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    let mut rows = Vec::new();
    for (si, (sig, short)) in SIGNALS.iter().enumerate() {
        for (mi, (_, m)) in MOUNTS.iter().enumerate() {
            let s = spread(&mounts[mi], sig)?;
            let (pf, pv) = paper.map(|p| (p.band_f_hz[si][mi], p.band_psd[si][mi])).unwrap_or((f64::NAN, f64::NAN));
            let _ = writeln!(
                t,
                "| {short} | {m} | {} | {} | {pf:.2} | {} | {} | {} | {:.1}× | {} |",
                sig4(s.band_max_f_hz.mean),
                range(&s.band_max_f_hz),
                mean_ci(&s.band_max_psd),
                sig4(s.band_max_psd.sd),
                sig4(pv),
                s.band_max_psd.mean / pv,
                inside(&s.band_max_psd, pv)
            );
            rows.push(json!({
                "signal": short, "mount": m,
                "f_hz": num_or_null(s.band_max_f_hz.mean), "psd": num_or_null(s.band_max_psd.mean),
                "f_hz_spread": spread_json(&s.band_max_f_hz), "psd_spread": spread_json(&s.band_max_psd),
                "paper_f_hz": num_or_null(pf), "paper_psd": num_or_null(pv),
                "paper_in_ci95": (s.band_max_psd.n >= 2 && !pv.is_nan()).then(|| s.band_max_psd.ci_contains(pv)),
            }));
        }
    }
    Ok(rows)
}

/// Weighted RMS and VDV per signal and mount.
fn rms_table(t: &mut String, mounts: &[MountEnsemble]) -> Result<Vec<Value>> {
    let _ = writeln!(t, "\nWeighted RMS (seat Wk, pitch and roll We) and VDV:");
    let _ = writeln!(
        t,
        "| signal | mount | a_w | a_w sd | a_w range | sd / mean | VDV | VDV sd |\n|---|---|---|---|---|---|---|---|"
    );
    let mut rows = Vec::new();
    for (sig, short) in SIGNALS {
        let mut by_mount = serde_json::Map::new();
        for (mi, (_, m)) in MOUNTS.iter().enumerate() {
            let s = spread(&mounts[mi], sig)?;
            let rel = if s.weighted_rms.n >= 2 {
                format!("{:.1} %", 100.0 * s.weighted_rms.relative_sd())
            } else {
                "–".into()
            };
            let (w, v) = (&s.weighted_rms, &s.vdv);
            let _ = writeln!(
                t,
                "| {short} | {m} | {} | {} | {} | {rel} | {} | {} |",
                mean_ci(w),
                sig4(w.sd),
                range(w),
                mean_ci(v),
                sig4(v.sd)
            );
            by_mount.insert(
                m.to_string(),
                json!({"weighted_rms": spread_json(&s.weighted_rms), "vdv": spread_json(&s.vdv)}),
            );
        }
        let mean = |mi: usize| spread(&mounts[mi], sig).map(|s| s.weighted_rms.mean);
        rows.push(json!({
            "signal": short, "weighted_rms": {"R": mean(0)?, "H": mean(1)?, "P": mean(2)?}, "by_mount": by_mount,
        }));
    }
    Ok(rows)
}

/// Weighted-RMS change between mounts, paired per seed (same terrain).
fn change_table(t: &mut String, mounts: &[MountEnsemble], paper: Option<&PaperResults>) -> Result<Vec<Value>> {
    let _ = writeln!(t, "\nWeighted RMS change between mounts, per seed on the same terrain, %:");
    let _ = writeln!(
        t,
        "| signal | change | ours | sd | range | paper | paper in 95 % interval |\n|---|---|---|---|---|---|---|"
    );
    let mut rows = Vec::new();
    for (si, (sig, short)) in SIGNALS.iter().enumerate() {
        for (ci, &(x, y, name)) in CHANGES.iter().enumerate() {
            let pct: Vec<f64> = mounts[x]
                .members
                .iter()
                .zip(&mounts[y].members)
                .map(|(mx, my)| {
                    let (ax, ay) = (
                        mx.signal(sig).map_or(f64::NAN, |s| s.weighted_rms),
                        my.signal(sig).map_or(f64::NAN, |s| s.weighted_rms),
                    );
                    (ax - ay) / ay * 100.0
                })
                .collect();
            let s = Spread::of(&pct).context("an ensemble has at least one member")?;
            let p = paper.map_or(f64::NAN, |p| [p.h_vs_r_pct, p.p_vs_r_pct, p.h_vs_p_pct][ci][si]);
            let paper_cell = if p.is_nan() { "–".to_string() } else { format!("{p:+.2}") };
            let _ = writeln!(
                t,
                "| {short} | {name} | {} | {} | {} | {paper_cell} | {} |",
                mean_ci(&s),
                sig4(s.sd),
                range(&s),
                inside(&s, p)
            );
            rows.push(json!({
                "signal": short, "change": name, "pct": spread_json(&s), "paper_pct": num_or_null(p),
                "paper_in_ci95": (s.n >= 2 && !p.is_nan()).then(|| s.ci_contains(p)),
            }));
        }
    }
    Ok(rows)
}

/// The ensemble-mean PSD of each mount per signal, as PNG and SVG; returns
/// `md` with the figures appended.
fn write_plots(out: &Path, scenario: &str, mounts: &[MountEnsemble], mut md: String) -> Result<String> {
    for (sig, short) in SIGNALS {
        let curves: Vec<Curve> = MOUNTS
            .iter()
            .enumerate()
            .map(|(mi, (mount, m))| {
                let s = mounts[mi].stats.mean.signal(sig).context("signal missing")?;
                let n = mounts[mi].stats.members;
                let label = if n > 1 {
                    format!("{m} ({}), mean of {n}, a_w = {:.4}", mount.name(), s.weighted_rms)
                } else {
                    format!("{m} ({}), a_w = {:.4}", mount.name(), s.weighted_rms)
                };
                Ok(Curve { label, f_hz: &s.psd.f, value: &s.psd.value, color: plot::PALETTE[mi] })
            })
            .collect::<Result<_>>()?;
        let p = PsdPlot {
            title: format!("{scenario}: {short}"),
            y_label: psd_unit(sig).into(),
            curves,
            f_range_hz: (0.5, 80.0),
            band_hz: Some(PAPER_BAND_HZ),
        };
        std::fs::write(out.join(format!("{short}.svg")), plot::svg(&p, (900, 520))?)?;
        plot::png(&p, (900, 520), &out.join(format!("{short}.png")))?;
        let _ = writeln!(md, "![{short}]({short}.png)\n");
    }
    Ok(md)
}
