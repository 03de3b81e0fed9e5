//! Calibration files (`CAL.toml`): what was measured, which model, which
//! parameters within which bounds, the objective, the optimiser's budget and
//! where the results go.
//!
//! Parsing is pure and checks everything that can be checked without the
//! rig and scenario files: bounds, scales, weights, budget. Whether a
//! parameter path exists is checked where the files are loaded (the
//! calibration session), against the line kept here. Relative paths are
//! relative to the calibration file's directory, as in launch files.

use std::path::{Path, PathBuf};

use super::doc::{Check, Section, TomlDoc};
use super::error::ConfigError;
use crate::analysis::fit::{Bounds, Scale};
use crate::analysis::objective::BandWidth;
use crate::model::MountKind;

/// What the fit aims at.
#[derive(Debug, Clone, PartialEq)]
pub enum Measured {
    /// Named-column CSV records (the `analyze` columns): one, or several
    /// runs of the same test (a measured ensemble, whose mean PSD and
    /// weighted RMS are the target). The analysis skips `skip_s` of each.
    Record { files: Vec<PathBuf>, skip_s: f64 },
    /// Published figures in the format of `rig/paper_results.toml`: the
    /// section `scenario` of `file`.
    Figures { file: PathBuf, scenario: String },
}

/// Which file a parameter lives in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    Rig,
    Scenario,
}

/// A dotted path into the rig or scenario file.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamPath {
    pub target: Target,
    /// The path inside the file (`cab_mounts.rear.c_r`).
    pub key: String,
}

impl ParamPath {
    /// Parses `rig.<path>` or `scenario.<path>`.
    pub fn parse(s: &str) -> Option<Self> {
        let (head, key) = s.split_once('.')?;
        let target = match head {
            "rig" => Target::Rig,
            "scenario" => Target::Scenario,
            _ => return None,
        };
        (!key.is_empty() && key.split('.').all(|seg| !seg.is_empty())).then(|| Self { target, key: key.into() })
    }
}

impl std::fmt::Display for ParamPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let head = match self.target {
            Target::Rig => "rig",
            Target::Scenario => "scenario",
        };
        write!(f, "{head}.{}", self.key)
    }
}

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterSpec {
    pub path: ParamPath,
    pub bounds: Bounds,
    /// Paths that move by the same factor (log) or offset (linear) as this
    /// one, from their own initial values (front and rear of a mount pair).
    pub tied: Vec<ParamPath>,
    /// The mount whose model it applies to; `None`: every mount.
    pub mount: Option<MountKind>,
    /// Where the search starts; `None`: the value in the file.
    pub initial: Option<f64>,
    /// Line of its `[[parameter]]` table, for errors found later.
    pub line: usize,
}

/// Which residuals make up the objective.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObjectiveKinds {
    pub log_psd: bool,
    pub wrms: bool,
}

/// The objective.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectiveSpec {
    pub kinds: ObjectiveKinds,
    pub band_hz: (f64, f64),
    pub bands: BandWidth,
    /// Signal names with their weights.
    pub signals: Vec<(String, f64)>,
    /// Welch segment length, s.
    pub segment_s: f64,
}

/// The model side.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSpec {
    /// A preset name or a resolved scenario file path.
    pub scenario: String,
    pub mounts: Vec<MountKind>,
    pub rig: Option<PathBuf>,
    pub terrain_classes: Option<PathBuf>,
    /// Simulated time per run; `None`: the scenario's.
    pub duration_s: Option<f64>,
    pub seed: u64,
    pub seeds: usize,
}

/// A whole calibration file.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationSpec {
    pub file: String,
    pub measured: Measured,
    pub model: ModelSpec,
    pub parameters: Vec<ParameterSpec>,
    pub objective: ObjectiveSpec,
    /// Optimiser evaluations at most (each is one ensemble of every mount).
    pub budget: usize,
    /// Convergence: the simplex's objective spread below this fraction of
    /// the initial objective.
    pub tolerance: f64,
    /// Initial simplex step in unit coordinates (fraction of each range).
    pub initial_step: f64,
    pub output_dir: PathBuf,
}

fn bad(s: &Section, key: &str, value: impl std::fmt::Display, why: &str) -> ConfigError {
    ConfigError::NonPhysical {
        file: s.file().to_string(),
        line: s.line(),
        key: key.into(),
        value: value.to_string(),
        why: why.into(),
    }
}

fn mount_of(s: &Section, key: &str) -> Result<MountKind, ConfigError> {
    Ok(match s.choice(key, &["rubber", "hydraulic", "pneumatic"])?.as_str() {
        "hydraulic" => MountKind::Hydraulic,
        "pneumatic" => MountKind::Pneumatic,
        _ => MountKind::Rubber,
    })
}

fn mount_list(s: &Section) -> Result<Vec<MountKind>, ConfigError> {
    let names = s.strings("mount")?;
    let mut out = Vec::new();
    for n in &names {
        let m = match n.as_str() {
            "rubber" => MountKind::Rubber,
            "hydraulic" => MountKind::Hydraulic,
            "pneumatic" => MountKind::Pneumatic,
            _ => return Err(bad(s, "model.mount", n, "must be rubber, hydraulic or pneumatic")),
        };
        if out.contains(&m) {
            return Err(bad(s, "model.mount", n, "is listed twice"));
        }
        out.push(m);
    }
    if out.is_empty() {
        return Err(bad(s, "model.mount", "[]", "names no mount"));
    }
    Ok(out)
}

/// Parses a calibration file; `file` resolves relative paths.
pub fn parse_calibration(file: &Path, text: &str) -> Result<CalibrationSpec, ConfigError> {
    let name = file.display().to_string();
    let doc = TomlDoc::parse(&name, text)?;
    let root = doc.root();
    let base = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let path = |p: String| -> PathBuf {
        let p = PathBuf::from(p);
        if p.is_absolute() { p } else { base.join(p) }
    };
    let model = model_spec(&root.table("model")?, &path)?;
    let measured = measured_spec(&root.table("measured")?, &path, &model)?;
    let parameters = root.tables("parameter")?.iter().map(parameter_spec).collect::<Result<Vec<_>, _>>()?;
    let objective = objective_spec(&root.table("objective")?, &measured)?;
    let o = root.table("optimizer")?;
    let budget = o.count("budget", 1_000_000)? as usize;
    if budget < parameters.len() + 1 {
        return Err(bad(
            &o,
            "optimizer.budget",
            budget,
            &format!("must be at least the number of parameters + 1 ({})", parameters.len() + 1),
        ));
    }
    let tolerance = if o.has("tolerance") { o.checked("tolerance", "1", Check::Within(0.0, 1.0))? } else { 1e-8 };
    let initial_step =
        if o.has("initial_step") { o.checked("initial_step", "1", Check::Within(1e-3, 0.5))? } else { 0.2 };
    o.finish()?;
    let out = root.table("output")?;
    let output_dir = path(out.string("dir")?);
    out.finish()?;
    root.finish()?;
    Ok(CalibrationSpec {
        file: name,
        measured,
        model,
        parameters,
        objective,
        budget,
        tolerance,
        initial_step,
        output_dir,
    })
}

fn model_spec(m: &Section, path: &dyn Fn(String) -> PathBuf) -> Result<ModelSpec, ConfigError> {
    let scenario = m.string("scenario")?;
    let scenario = if scenario.ends_with(".toml") { path(scenario).display().to_string() } else { scenario };
    let mounts =
        if m.has("mount") && m.strings("mount").is_ok() { mount_list(m)? } else { vec![mount_of(m, "mount")?] };
    let rig = m.opt_string("rig")?.map(path);
    let terrain_classes = m.opt_string("terrain_classes")?.map(path);
    let duration_s = if m.has("duration_s") { Some(m.checked("duration_s", "s", Check::Positive)?) } else { None };
    let seed = if m.has("seed") { m.count("seed", u64::MAX)? } else { 1 };
    let seeds = if m.has("seeds") { m.count("seeds", 1000)? as usize } else { 1 };
    m.finish()?;
    Ok(ModelSpec { scenario, mounts, rig, terrain_classes, duration_s, seed, seeds })
}

fn measured_spec(s: &Section, path: &dyn Fn(String) -> PathBuf, model: &ModelSpec) -> Result<Measured, ConfigError> {
    let files = if !s.has("file") {
        None
    } else if let Ok(list) = s.strings("file") {
        Some(list)
    } else {
        Some(vec![s.string("file")?])
    };
    let m = match (files, s.opt_string("figures")?) {
        (Some(f), None) => {
            if model.mounts.len() > 1 {
                return Err(bad(
                    s,
                    "measured.file",
                    f.join(", "),
                    "measured records fit one mount; [model] names several",
                ));
            }
            if f.is_empty() {
                return Err(bad(s, "measured.file", "[]", "names no record"));
            }
            let skip_s = if s.has("skip_s") { s.checked("skip_s", "s", Check::NonNegative)? } else { 5.0 };
            Measured::Record { files: f.into_iter().map(path).collect(), skip_s }
        }
        (None, Some(f)) => {
            let scenario = match s.opt_string("scenario")? {
                Some(sc) => sc,
                None => model.scenario.clone(),
            };
            Measured::Figures { file: path(f), scenario }
        }
        (Some(_), Some(_)) => return Err(bad(s, "measured", "file and figures", "give one of them, not both")),
        (None, None) => return Err(bad(s, "measured", "{}", "needs `file` (a record) or `figures` (target figures)")),
    };
    s.finish()?;
    Ok(m)
}

fn parameter_spec(p: &Section) -> Result<ParameterSpec, ConfigError> {
    let key = "parameter.path";
    let text = p.string("path")?;
    let parsed = |t: &str| {
        ParamPath::parse(t).ok_or_else(|| bad(p, key, t, "must be `rig.<table>.<key>` or `scenario.<table>.<key>`"))
    };
    let path = parsed(&text)?;
    let min = p.checked("min", "", Check::Finite)?;
    let max = p.checked("max", "", Check::Finite)?;
    let scale = match p.choice("scale", &["log", "linear"])?.as_str() {
        "log" => Scale::Log,
        _ => Scale::Linear,
    };
    if !(min < max) {
        return Err(bad(
            p,
            "parameter.min",
            format!("{min} .. {max}"),
            &format!("{text}: bounds are inverted or empty"),
        ));
    }
    if scale == Scale::Log && !(min > 0.0) {
        return Err(bad(p, "parameter.min", min, &format!("{text}: a log-scale parameter needs positive bounds")));
    }
    let tied =
        if p.has("tied") { p.strings("tied")?.iter().map(|t| parsed(t)).collect::<Result<_, _>>()? } else { vec![] };
    let mount = if p.has("mount") { Some(mount_of(p, "mount")?) } else { None };
    let initial = if p.has("initial") { Some(p.checked("initial", "", Check::Finite)?) } else { None };
    p.finish()?;
    Ok(ParameterSpec { path, bounds: Bounds { min, max, scale }, tied, mount, initial, line: p.line() })
}

fn objective_spec(o: &Section, measured: &Measured) -> Result<ObjectiveSpec, ConfigError> {
    let kinds = match o.choice("kind", &["log_psd", "wrms", "log_psd+wrms"])?.as_str() {
        "log_psd" => ObjectiveKinds { log_psd: true, wrms: false },
        "wrms" => ObjectiveKinds { log_psd: false, wrms: true },
        _ => ObjectiveKinds { log_psd: true, wrms: true },
    };
    if kinds.wrms && matches!(measured, Measured::Figures { .. }) {
        return Err(bad(
            o,
            "objective.kind",
            "wrms",
            "target figures give weighted-RMS changes between mounts, not absolute values; use log_psd (band maxima and changes)",
        ));
    }
    let band_hz = if o.has("band_hz") {
        match o.numbers("band_hz")?.as_slice() {
            [lo, hi] if *lo > 0.0 && lo < hi && hi.is_finite() => (*lo, *hi),
            v => return Err(bad(o, "objective.band_hz", format!("{v:?}"), "must be [lo, hi] Hz with 0 < lo < hi")),
        }
    } else {
        (0.5, 20.0)
    };
    let bands =
        match if o.has("bands") { o.choice("bands", &["third_octave", "octave"])? } else { "third_octave".into() }
            .as_str()
        {
            "octave" => BandWidth::Octave,
            _ => BandWidth::ThirdOctave,
        };
    let names = o.strings("signals")?;
    if names.is_empty() {
        return Err(bad(o, "objective.signals", "[]", "names no signal"));
    }
    let weights = if o.has("weights") { o.numbers("weights")? } else { vec![1.0; names.len()] };
    if weights.len() != names.len() || weights.iter().any(|w| !(*w > 0.0 && w.is_finite())) {
        return Err(bad(o, "objective.weights", format!("{weights:?}"), "one positive weight per signal"));
    }
    let segment_s = if o.has("segment_s") { o.checked("segment_s", "s", Check::Positive)? } else { 10.0 };
    o.finish()?;
    Ok(ObjectiveSpec { kinds, band_hz, bands, signals: names.into_iter().zip(weights).collect(), segment_s })
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAL: &str = r#"
[measured]
file = "measured.csv"
[model]
scenario = "travel"
mount = "hydraulic"
duration_s = 30
seed = 1
seeds = 2
[[parameter]]
path = "rig.cab_mounts.rear.c_r"
min = 10.0
max = 1000.0
scale = "log"
tied = ["rig.cab_mounts.front.c_r"]
[[parameter]]
path = "scenario.terrain.roughness_scale"
min = 0.05
max = 5.0
scale = "log"
[objective]
kind = "log_psd"
band_hz = [0.5, 20.0]
signals = ["seat_accel_m_s2", "cab_pitch_accel_rad_s2", "cab_roll_accel_rad_s2"]
[optimizer]
budget = 200
[output]
dir = "out/cal"
"#;

    fn parse(text: &str) -> Result<CalibrationSpec, ConfigError> {
        parse_calibration(Path::new("/cal/c.toml"), text)
    }

    #[test]
    fn the_issue_example_parses() {
        let c = parse(CAL).unwrap();
        assert_eq!(c.measured, Measured::Record { files: vec!["/cal/measured.csv".into()], skip_s: 5.0 });
        let two = parse(&CAL.replace("file = \"measured.csv\"", "file = [\"a.csv\", \"b.csv\"]")).unwrap();
        assert!(matches!(two.measured, Measured::Record { files, .. } if files.len() == 2));
        assert_eq!((c.model.mounts.as_slice(), c.model.seeds, c.budget), ([MountKind::Hydraulic].as_slice(), 2, 200));
        assert_eq!(c.parameters[0].path.to_string(), "rig.cab_mounts.rear.c_r");
        assert_eq!(c.parameters[0].tied[0].key, "cab_mounts.front.c_r");
        assert_eq!(c.parameters[0].initial, None);
        let started = parse(&CAL.replacen("scale = \"log\"", "scale = \"log\"\ninitial = 50", 1)).unwrap();
        assert_eq!(started.parameters[0].initial, Some(50.0));
        assert_eq!(c.parameters[1].path.target, Target::Scenario);
        assert_eq!(c.objective.signals.len(), 3);
        assert_eq!(c.output_dir, PathBuf::from("/cal/out/cal"));
    }

    #[test]
    fn bad_input_is_refused_with_its_line() {
        let cases = [
            ("min = 10.0\nmax = 1000.0", "min = 1000.0\nmax = 10.0", "inverted"),
            ("min = 0.05", "min = 0.0", "positive bounds"),
            ("budget = 200", "budget = 2", "at least"),
            ("path = \"rig.cab_mounts.rear.c_r\"", "path = \"cab_mounts.rear.c_r\"", "rig.<table>"),
            ("min = 10.0", "min = \"ten\"", "a number"),
            ("kind = \"log_psd\"", "kind = \"psd\"", "not one of"),
            ("seeds = 2", "seeds = 0", "integer in [1, 1000]"),
        ];
        for (from, to, what) in cases {
            assert!(CAL.contains(from), "{from}");
            let e = parse(&CAL.replacen(from, to, 1)).unwrap_err().to_string();
            assert!(e.contains(what) && e.starts_with("/cal/c.toml:"), "{what}: {e}");
            assert!(!e.starts_with("/cal/c.toml:0:"), "{e}");
        }
    }

    #[test]
    fn figures_name_several_mounts_and_refuse_absolute_rms() {
        let text = CAL
            .replace("file = \"measured.csv\"", "figures = \"../rig/paper_results.toml\"")
            .replace("mount = \"hydraulic\"", "mount = [\"rubber\", \"hydraulic\", \"pneumatic\"]");
        let c = parse(&text).unwrap();
        assert_eq!(c.model.mounts.len(), 3);
        assert_eq!(
            c.measured,
            Measured::Figures { file: "/cal/../rig/paper_results.toml".into(), scenario: "travel".into() }
        );
        let e = parse(&text.replace("kind = \"log_psd\"", "kind = \"wrms\"")).unwrap_err().to_string();
        assert!(e.contains("not absolute"), "{e}");
        let e = parse(&CAL.replace("mount = \"hydraulic\"", "mount = [\"rubber\", \"hydraulic\"]")).unwrap_err();
        assert!(e.to_string().contains("measured records fit one mount"), "{e}");
    }
}
