//! Calibration: fit stated model parameters, within stated bounds, to a
//! measured record or to published figures.
//!
//! - This file loads what a calibration file names (rig, scenario, terrain
//!   classes, the measured record or figures), checks every parameter path
//!   against the files it edits, and evaluates a parameter vector: the rig
//!   and scenario texts with the values written in (`config::edit`), one
//!   simulation per mount and terrain seed in parallel (rayon), the
//!   ensemble means per signal, and the residuals (`analysis::objective`).
//! - [`search`] runs the optimiser (argmin's Nelder–Mead) over the unit
//!   cube of the bounds, within the evaluation budget, then the Jacobian
//!   at the fit (`analysis::fit`).
//!
//! Nothing here prints or renders: progress goes to a callback, results
//! to an [`Outcome`] that `report::calibration` writes out.

pub mod search;

use std::path::Path;

use rayon::prelude::*;

use super::{SessionError, TerrainSource};
use crate::analysis::calibration::{CaseResult, Evaluation, Figure, SignalSummary, TargetSummary};
use crate::analysis::fit::Scale;
use crate::analysis::kinematics::sensors_at;
use crate::analysis::objective::{self, Band, ResidualSet};
use crate::analysis::record::{self as rec_analysis, AnalysisError, AnalyzeOptions};
use crate::batch::{self, BatchError};
use crate::config::ConfigError;
use crate::config::calibration::{CalibrationSpec, Measured, ParamPath, ParameterSpec, Target};
use crate::config::edit::{EditError, NumericDoc};
use crate::config::paper::{PaperResults, parse_paper};
use crate::config::rig::{self, TerrainCatalog};
use crate::model::dynamics::Geometry;
use crate::model::{MountKind, Params, Scenario};
use crate::record::{Record, RecordError};

pub use search::{Progress, run};

/// Why a calibration could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{file}:{line}: parameter `{path}`: {source}")]
    Parameter { file: String, line: usize, path: String, source: Box<EditError> },
    #[error("{file}:{line}: parameter `{path}` = {value} ({which} bound): the {target} file refuses it: {source}")]
    BoundRefused {
        file: String,
        line: usize,
        path: String,
        value: f64,
        which: &'static str,
        target: &'static str,
        source: Box<ConfigError>,
    },
    #[error(
        "{file}:{line}: parameter `{path}` is already fitted for the {mount} mount by the parameter on line {first}"
    )]
    Duplicate { file: String, line: usize, path: String, mount: &'static str, first: usize },
    #[error("{file}:{line}: parameter `{path}`: initial value {initial} lies outside [{min}, {max}]")]
    InitialOutside { file: String, line: usize, path: String, initial: f64, min: f64, max: f64 },
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("{file}: sampled at {found} Hz; the model runs at {expected} Hz (resample the record first)")]
    SampleRate { file: String, found: f64, expected: f64 },
    #[error("measured record: {0}")]
    Analysis(#[from] AnalysisError),
    #[error("{file}: the measured record has no signal `{signal}` (it has: {choices})")]
    NoSignal { file: String, signal: String, choices: String },
    #[error("{file}: signal `{signal}` has no power in the {lo_hz:.2}–{hi_hz:.2} Hz band; a log distance needs some")]
    NoPower { file: String, signal: String, lo_hz: f64, hi_hz: f64 },
    #[error("{file}: no section [{scenario}] of published figures")]
    NoFigures { file: String, scenario: String },
    #[error("{cal}: target figures exist for seat, pitch and roll only, not `{signal}`")]
    FigureSignal { cal: String, signal: String },
    #[error("the initial parameters do not run: {0}")]
    InitialFails(String),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Batch(#[from] BatchError),
    #[error("optimiser: {0}")]
    Optimizer(String),
}

/// The signals figures are published for, in `PaperResults` order.
const FIGURE_SIGNALS: [&str; 3] = ["seat_accel_m_s2", "cab_pitch_accel_rad_s2", "cab_roll_accel_rad_s2"];

/// What the fit aims at, loaded.
#[derive(Debug, Clone)]
pub enum TargetData {
    Record { origin: String, signals: Vec<SignalSummary> },
    Figures { file: String, figures: Box<PaperResults> },
}

/// A parameter resolved against the files it edits.
#[derive(Debug, Clone)]
pub struct Param {
    pub spec: ParameterSpec,
    /// Where the search starts: the file's value, or the calibration
    /// file's `initial`.
    pub initial: f64,
    /// The value in the rig or scenario file.
    pub file_value: f64,
    /// Tied paths and their values in the files.
    pub tied: Vec<(ParamPath, f64)>,
}

/// A loaded calibration, ready to evaluate parameter vectors.
pub struct Calibration {
    pub spec: CalibrationSpec,
    rig_file: String,
    rig_doc: NumericDoc,
    scenario_file: String,
    scenario_doc: NumericDoc,
    catalog: TerrainCatalog,
    pub params: Vec<Param>,
    pub target: TargetData,
    pub duration_s: f64,
    pub dt_tick_s: f64,
    bands: Vec<Band>,
    analysis: AnalyzeOptions,
}

fn read_or_embedded(path: Option<&Path>, embedded: &'static str, name: &str) -> Result<(String, String), ConfigError> {
    Ok(match path {
        Some(p) => (p.display().to_string(), rig::read_file(p)?),
        None => (format!("{name} (embedded)"), embedded.to_string()),
    })
}

impl Calibration {
    /// Loads the files, resolves every parameter and loads the target.
    pub fn open(spec: CalibrationSpec) -> Result<Self, CalibrationError> {
        let (rig_file, rig_text) = read_or_embedded(spec.model.rig.as_deref(), rig::EMBEDDED_RIG, "rig/xs120.toml")?;
        let (terrain_file, terrain_text) =
            read_or_embedded(spec.model.terrain_classes.as_deref(), rig::EMBEDDED_TERRAIN, "rig/terrain.toml")?;
        let catalog = rig::parse_terrain(&terrain_file, &terrain_text)?;
        let (scenario_file, scenario_text) =
            match rig::EMBEDDED_SCENARIOS.iter().find(|(n, _)| *n == spec.model.scenario) {
                Some((n, t)) => (format!("rig/scenarios/{n}.toml (embedded)"), t.to_string()),
                None => (spec.model.scenario.clone(), rig::read_file(Path::new(&spec.model.scenario))?),
            };
        let syntax =
            |file: &str, e: EditError| ConfigError::Syntax { file: file.into(), line: 0, message: e.to_string() };
        let rig_doc = NumericDoc::parse(&rig_text).map_err(|e| syntax(&rig_file, e))?;
        let scenario_doc = NumericDoc::parse(&scenario_text).map_err(|e| syntax(&scenario_file, e))?;
        let base = rig::parse_rig(&rig_file, &rig_text)?;
        let scenario = rig::parse_scenario(&scenario_file, &scenario_text, &base, &catalog)?;
        let duration_s = spec.model.duration_s.unwrap_or(scenario.duration_s);
        let analysis = AnalyzeOptions {
            skip_s: scenario.analysis_skip_s,
            segment_s: spec.objective.segment_s,
            ..AnalyzeOptions::standard(sensors_at(Geometry::new(&base).floor_sensor_xy_m()))
        };
        let (lo, hi) = spec.objective.band_hz;
        let mut cal = Self {
            bands: objective::bands(spec.objective.bands, lo, hi),
            params: Vec::new(),
            target: TargetData::Record { origin: String::new(), signals: Vec::new() },
            dt_tick_s: scenario.dt_tick_s,
            spec,
            rig_file,
            rig_doc,
            scenario_file,
            scenario_doc,
            catalog,
            duration_s,
            analysis,
        };
        cal.params = cal.resolve_params()?;
        cal.check_bounds()?;
        cal.target = cal.load_target()?;
        Ok(cal)
    }

    fn doc(&self, t: Target) -> &NumericDoc {
        match t {
            Target::Rig => &self.rig_doc,
            Target::Scenario => &self.scenario_doc,
        }
    }

    fn resolve_params(&self) -> Result<Vec<Param>, CalibrationError> {
        let mut out = Vec::new();
        for p in &self.spec.parameters {
            let err = |path: &ParamPath, source| CalibrationError::Parameter {
                file: self.spec.file.clone(),
                line: p.line,
                path: path.to_string(),
                source: Box::new(source),
            };
            let file_value = self.doc(p.path.target).get(&p.path.key).map_err(|e| err(&p.path, e))?;
            let initial = p.initial.unwrap_or(file_value);
            let b = p.bounds;
            if !(initial >= b.min && initial <= b.max) {
                return Err(CalibrationError::InitialOutside {
                    file: self.spec.file.clone(),
                    line: p.line,
                    path: p.path.to_string(),
                    initial,
                    min: b.min,
                    max: b.max,
                });
            }
            let mut tied = Vec::new();
            for t in &p.tied {
                tied.push((t.clone(), self.doc(t.target).get(&t.key).map_err(|e| err(t, e))?));
            }
            out.push(Param { spec: p.clone(), initial, file_value, tied });
        }
        self.check_unique(&out)?;
        Ok(out)
    }

    /// No path (tied ones included) may be written twice for one mount.
    fn check_unique(&self, params: &[Param]) -> Result<(), CalibrationError> {
        let mut seen: Vec<(String, MountKind, usize)> = Vec::new();
        for p in params {
            let paths = std::iter::once(&p.spec.path).chain(p.tied.iter().map(|(t, _)| t));
            for path in paths {
                for &m in &self.spec.model.mounts {
                    if p.spec.mount.is_some_and(|pm| pm != m) {
                        continue;
                    }
                    let key = path.to_string();
                    if let Some((_, _, first)) = seen.iter().find(|(k, sm, _)| *k == key && *sm == m) {
                        return Err(CalibrationError::Duplicate {
                            file: self.spec.file.clone(),
                            line: p.spec.line,
                            path: key,
                            mount: m.name(),
                            first: *first,
                        });
                    }
                    seen.push((key, m, p.spec.line));
                }
            }
        }
        Ok(())
    }

    /// The initial parameter vector.
    pub fn initial(&self) -> Vec<f64> {
        self.params.iter().map(|p| p.initial).collect()
    }

    /// Each bound alone must be accepted by the file it is written to, so
    /// that a search never wanders into values the model refuses.
    fn check_bounds(&self) -> Result<(), CalibrationError> {
        for (j, p) in self.params.iter().enumerate() {
            for (which, value) in [("lower", p.spec.bounds.min), ("upper", p.spec.bounds.max)] {
                let mut theta = self.initial();
                theta[j] = value;
                for &mount in &self.spec.model.mounts {
                    if let Err((target, source)) = self.model_for(&theta, mount) {
                        return Err(CalibrationError::BoundRefused {
                            file: self.spec.file.clone(),
                            line: p.spec.line,
                            path: p.spec.path.to_string(),
                            value,
                            which,
                            target,
                            source,
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// The rig and scenario texts of `mount` with `theta` written in.
    pub fn texts(&self, theta: &[f64], mount: MountKind) -> Result<(String, String), EditError> {
        let (mut rig, mut sc) = (self.rig_doc.clone(), self.scenario_doc.clone());
        for (p, &v) in self.params.iter().zip(theta) {
            if p.spec.mount.is_some_and(|m| m != mount) {
                continue;
            }
            let mut set = |path: &ParamPath, x: f64| match path.target {
                Target::Rig => rig.set(&path.key, x),
                Target::Scenario => sc.set(&path.key, x),
            };
            set(&p.spec.path, v)?;
            for (t, t0) in &p.tied {
                let moved = match p.spec.bounds.scale {
                    Scale::Log => t0 * (v / p.file_value),
                    Scale::Linear => t0 + (v - p.file_value),
                };
                set(t, moved)?;
            }
        }
        Ok((rig.to_string(), sc.to_string()))
    }

    /// The parsed model of `mount` at `theta`; the error says which file refused it.
    fn model_for(
        &self,
        theta: &[f64],
        mount: MountKind,
    ) -> Result<(Params, Scenario), (&'static str, Box<ConfigError>)> {
        let (rig_text, sc_text) = self.texts(theta, mount).map_err(|e| {
            ("rig", Box::new(ConfigError::Syntax { file: self.rig_file.clone(), line: 0, message: e.to_string() }))
        })?;
        let params = rig::parse_rig(&self.rig_file, &rig_text).map_err(|e| ("rig", Box::new(e)))?;
        let sc = rig::parse_scenario(&self.scenario_file, &sc_text, &params, &self.catalog)
            .map_err(|e| ("scenario", Box::new(e)))?;
        Ok((params, sc))
    }

    fn load_target(&self) -> Result<TargetData, CalibrationError> {
        match &self.spec.measured {
            Measured::Record { files, skip_s } => self.load_records(files, *skip_s),
            Measured::Figures { file, scenario } => {
                let name = file.display().to_string();
                let figures = parse_paper(&name, &rig::read_file(file)?, scenario)?
                    .ok_or_else(|| CalibrationError::NoFigures { file: name.clone(), scenario: scenario.clone() })?;
                for (s, _) in &self.spec.objective.signals {
                    if !FIGURE_SIGNALS.contains(&s.as_str()) {
                        return Err(CalibrationError::FigureSignal { cal: self.spec.file.clone(), signal: s.clone() });
                    }
                }
                Ok(TargetData::Figures { file: name, figures: Box::new(figures) })
            }
        }
    }

    /// The requested signals of one measured record.
    fn load_record(&self, file: &Path, skip_s: f64) -> Result<Vec<SignalSummary>, CalibrationError> {
        let name = file.display().to_string();
        let rec = Record::from_csv(&name, &rig::read_file(file)?)?;
        let expected = 1.0 / self.dt_tick_s;
        if !((rec.fs_hz - expected).abs() <= 1e-6 * expected) {
            return Err(CalibrationError::SampleRate { file: name, found: rec.fs_hz, expected });
        }
        let a = rec_analysis::analyze(&rec, &AnalyzeOptions { skip_s, ..self.analysis.clone() })?;
        let mut signals = Vec::new();
        for (s, _) in &self.spec.objective.signals {
            let sa = a.signal(s).ok_or_else(|| CalibrationError::NoSignal {
                file: name.clone(),
                signal: s.clone(),
                choices: a.signals.iter().map(|x| x.name.as_str()).collect::<Vec<_>>().join(", "),
            })?;
            let band_power = objective::band_powers(&sa.psd, &self.bands);
            if self.spec.objective.kinds.log_psd && band_power.iter().any(|p| !(*p > 0.0)) {
                let (lo_hz, hi_hz) = self.spec.objective.band_hz;
                return Err(CalibrationError::NoPower { file: name, signal: s.clone(), lo_hz, hi_hz });
            }
            signals.push(SignalSummary { band_power, ..summary_of(sa) });
        }
        Ok(signals)
    }

    /// The measured records and their mean (one record: itself).
    fn load_records(&self, files: &[std::path::PathBuf], skip_s: f64) -> Result<TargetData, CalibrationError> {
        let records = files.iter().map(|f| self.load_record(f, skip_s).map(Ok)).collect::<Result<Vec<_>, _>>()?;
        let origin = files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ");
        let mean = self.mean_of(MountKind::Rubber, &records).map_err(CalibrationError::InitialFails)?;
        Ok(TargetData::Record { origin, signals: mean.signals })
    }

    /// One member: the requested signals of one mount on one seed.
    fn member(&self, theta: &[f64], mount: MountKind, seed: u64) -> Result<Vec<SignalSummary>, String> {
        let (params, sc) = self.model_for(theta, mount).map_err(|(_, e)| e.to_string())?;
        let mut sim = super::build(&params, &sc, mount, TerrainSource::Synthetic { seed }, self.duration_s)
            .map_err(|e| e.to_string())?;
        let origin = format!("{} seed {seed}", mount.name());
        let ticks = super::ticks_for(self.duration_s, sc.dt_tick_s);
        let rec = batch::ride_record(&mut sim, ticks, &origin, &mut |_| Ok(())).map_err(|e| e.to_string())?;
        let a = rec_analysis::analyze(&rec, &self.analysis).map_err(|e| e.to_string())?;
        self.spec
            .objective
            .signals
            .iter()
            .map(|(s, _)| {
                let sa = a.signal(s).ok_or_else(|| format!("{origin}: the model has no signal `{s}`"))?;
                Ok(summary_of(sa))
            })
            .collect()
    }

    /// Evaluates every vector of `thetas`, all their (mount, seed) members
    /// in one parallel pass; results in the input order.
    pub fn evaluate_many(&self, pool: &rayon::ThreadPool, thetas: &[Vec<f64>]) -> Vec<Evaluation> {
        let mounts = &self.spec.model.mounts;
        let seeds = batch::seeds(self.spec.model.seed, self.spec.model.seeds);
        let mut jobs: Vec<(usize, MountKind, u64)> = Vec::new();
        for k in 0..thetas.len() {
            for &m in mounts {
                jobs.extend(seeds.iter().map(|&s| (k, m, s)));
            }
        }
        let runs: Vec<Result<Vec<SignalSummary>, String>> =
            pool.install(|| jobs.par_iter().map(|&(k, m, s)| self.member(&thetas[k], m, s)).collect());
        let per = mounts.len() * self.spec.model.seeds;
        thetas
            .iter()
            .zip(runs.chunks(per))
            .map(|(theta, chunk)| {
                let cases: Result<Vec<CaseResult>, String> = mounts
                    .iter()
                    .zip(chunk.chunks(self.spec.model.seeds))
                    .map(|(&mount, members)| self.mean_of(mount, members))
                    .collect();
                let sets = cases.as_ref().map(|c| self.residual_sets(c)).unwrap_or_default();
                let objective = if cases.is_ok() { objective::objective(&sets) } else { f64::INFINITY };
                Evaluation { theta: theta.clone(), cases, sets, objective }
            })
            .collect()
    }

    /// The ensemble mean of one mount's members.
    fn mean_of(&self, mount: MountKind, members: &[Result<Vec<SignalSummary>, String>]) -> Result<CaseResult, String> {
        let ok: Vec<&Vec<SignalSummary>> =
            members.iter().map(|m| m.as_ref()).collect::<Result<_, _>>().map_err(Clone::clone)?;
        let n = ok.len() as f64;
        let signals = (0..self.spec.objective.signals.len())
            .map(|i| {
                let first = &ok[0][i];
                let mut psd = first.psd.clone();
                for (k, v) in psd.value.iter_mut().enumerate() {
                    *v = ok.iter().map(|m| m[i].psd.value.get(k).copied().unwrap_or(f64::NAN)).sum::<f64>() / n;
                }
                SignalSummary {
                    name: first.name.clone(),
                    band_power: objective::band_powers(&psd, &self.bands),
                    psd,
                    weighted_rms: ok.iter().map(|m| m[i].weighted_rms).sum::<f64>() / n,
                    band_max_psd: ok.iter().map(|m| m[i].band_max_psd).sum::<f64>() / n,
                }
            })
            .collect();
        Ok(CaseResult { mount, signals })
    }

    /// The target as the outcome reports it.
    pub fn target_summary(&self, initial: &Evaluation, best: &Evaluation) -> TargetSummary {
        match &self.target {
            TargetData::Record { origin, signals } => {
                TargetSummary::Record { origin: origin.clone(), signals: signals.clone() }
            }
            TargetData::Figures { file, figures: p } => {
                let w = &self.spec.objective.signals;
                let of = |e: &Evaluation| e.cases.as_ref().map(|c| figures(p, c, w)).unwrap_or_default();
                TargetSummary::Figures { origin: file.clone(), initial: of(initial), best: of(best) }
            }
        }
    }

    /// The residual sets of an evaluation against the target.
    pub fn residual_sets(&self, cases: &[CaseResult]) -> Vec<ResidualSet> {
        let kinds = self.spec.objective.kinds;
        let weights = &self.spec.objective.signals;
        match &self.target {
            TargetData::Record { signals: meas, .. } => {
                let mut out = Vec::new();
                for (i, (name, w)) in weights.iter().enumerate() {
                    let (sim, m) = (&cases[0].signals[i], &meas[i]);
                    if kinds.log_psd {
                        out.push(objective::log_psd_set(
                            &format!("{name} band powers"),
                            *w,
                            &sim.band_power,
                            &m.band_power,
                        ));
                    }
                    if kinds.wrms {
                        out.push(objective::wrms_set(
                            &format!("{name} weighted RMS"),
                            *w,
                            sim.weighted_rms,
                            m.weighted_rms,
                        ));
                    }
                }
                out
            }
            TargetData::Figures { figures: p, .. } => figures(p, cases, weights).into_iter().map(|f| f.set).collect(),
        }
    }
}

/// A signal's PSD, weighted RMS and paper-band maximum (band powers are
/// the caller's: a member's are taken from the ensemble mean).
fn summary_of(sa: &crate::analysis::record::SignalAnalysis) -> SignalSummary {
    SignalSummary {
        name: sa.name.clone(),
        band_power: Vec::new(),
        psd: sa.psd.clone(),
        weighted_rms: sa.weighted_rms,
        band_max_psd: sa.band_max.map_or(f64::NAN, |b| b.psd),
    }
}

fn paper_column(m: MountKind) -> usize {
    match m {
        MountKind::Rubber => 0,
        MountKind::Hydraulic => 1,
        MountKind::Pneumatic => 2,
    }
}

fn short(m: MountKind) -> &'static str {
    ["R", "H", "P"][paper_column(m)]
}

/// Band maxima per mount and signal, and the weighted-RMS changes between
/// the mounts present, each as a log ratio against the published value.
pub fn figures(p: &PaperResults, cases: &[CaseResult], weights: &[(String, f64)]) -> Vec<Figure> {
    let mut out = Vec::new();
    let sig_index = |name: &str| FIGURE_SIGNALS.iter().position(|s| *s == name).unwrap_or(0);
    for c in cases {
        for (i, (name, w)) in weights.iter().enumerate() {
            let target = p.band_psd[sig_index(name)][paper_column(c.mount)];
            let model = c.signals[i].band_max_psd;
            if target.is_finite() {
                let name = format!("{name} band max ({})", short(c.mount));
                let set =
                    ResidualSet { name: name.clone(), weight: *w, raw: vec![objective::log_ratio(model, target)] };
                out.push(Figure { name, target, model, set });
            }
        }
    }
    let changes = [
        (MountKind::Hydraulic, MountKind::Rubber, &p.h_vs_r_pct),
        (MountKind::Pneumatic, MountKind::Rubber, &p.p_vs_r_pct),
        (MountKind::Hydraulic, MountKind::Pneumatic, &p.h_vs_p_pct),
    ];
    for (a, b, pct) in changes {
        let (Some(ca), Some(cb)) = (cases.iter().find(|c| c.mount == a), cases.iter().find(|c| c.mount == b)) else {
            continue;
        };
        for (i, (name, w)) in weights.iter().enumerate() {
            let target = pct[sig_index(name)];
            if target.is_finite() {
                let ratio = ca.signals[i].weighted_rms / cb.signals[i].weighted_rms;
                let name = format!("{name} weighted RMS {} vs {}", short(a), short(b));
                let raw = vec![objective::log_ratio(ratio, 1.0 + target / 100.0)];
                let set = ResidualSet { name: name.clone(), weight: *w, raw };
                out.push(Figure { name, target, model: 100.0 * (ratio - 1.0), set });
            }
        }
    }
    out
}
