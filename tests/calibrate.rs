//! `calibrate` end to end: a synthetic truth (a record simulated with known
//! parameters) must be recovered from the defaults, and bad calibration
//! files are refused with their line.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::path::{Path, PathBuf};

use common::{bin, tmpdir};
use roller_hil::config::calibration::parse_calibration;
use roller_hil::config::rig;
use roller_hil::session::calibrate::Calibration;
use serde_json::Value;

/// The truth: roughness scale × 0.3 and rear `c_r` × 4 (29 → 116 N·s/m).
const TRUTH: [f64; 2] = [116.0, 0.3];

fn truth_files(dir: &Path) -> (PathBuf, PathBuf) {
    let rig_from = "c_r    = { value = 29,";
    assert!(rig::EMBEDDED_RIG.contains(rig_from));
    let rig = dir.join("truth-rig.toml");
    std::fs::write(&rig, rig::EMBEDDED_RIG.replacen(rig_from, "c_r    = { value = 116,", 1)).unwrap();
    let sc_text = rig::EMBEDDED_SCENARIOS[0].1;
    let sc_from = "roughness_scale = { value = 1,";
    assert!(sc_text.contains(sc_from));
    let sc = dir.join("truth-scenario.toml");
    std::fs::write(&sc, sc_text.replacen(sc_from, "roughness_scale = { value = 0.3,", 1)).unwrap();
    (rig, sc)
}

fn simulate_truth(dir: &Path, mount: &str, duration_s: f64, seed: u64, out: &Path) {
    let (rig, sc) = truth_files(dir);
    let o = bin()
        .args(["simulate", "--quiet", "--mount", mount, "--seed", &seed.to_string()])
        .args(["--duration", &duration_s.to_string()])
        .arg("--rig")
        .arg(&rig)
        .arg("--scenario")
        .arg(&sc)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn cal_text(mount: &str, duration_s: f64, seeds: usize, budget: usize) -> String {
    cal_with(r#""measured.csv""#, mount, duration_s, seeds, budget)
}

fn cal_with(files: &str, mount: &str, duration_s: f64, seeds: usize, budget: usize) -> String {
    format!(
        r#"[measured]
file = {files}
[model]
scenario = "travel"
mount = "{mount}"
duration_s = {duration_s}
seed = 1
seeds = {seeds}
[[parameter]]
path = "rig.cab_mounts.rear.c_r"
min = 10.0
max = 1000.0
scale = "log"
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
budget = {budget}
[output]
dir = "out"
"#
    )
}

fn calibrate(cal: &Path) -> Value {
    let o = bin().args(["calibrate", "--quiet"]).arg(cal).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = cal.parent().unwrap().join("out/summary.json");
    serde_json::from_str(&std::fs::read_to_string(summary).unwrap()).unwrap()
}

/// The objective of the calibration's own ensemble at the truth.
fn objective_at_truth(cal: &Path) -> f64 {
    let spec = parse_calibration(cal, &std::fs::read_to_string(cal).unwrap()).unwrap();
    let c = Calibration::open(spec).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().build().unwrap();
    c.evaluate_many(&pool, &[TRUTH.to_vec()])[0].objective
}

fn fitted(s: &Value) -> Vec<f64> {
    s["parameters"].as_array().unwrap().iter().map(|p| p["fitted"].as_f64().unwrap()).collect()
}

fn check_recovered(s: &Value, cal: &Path, tol_rel: f64) {
    let f = fitted(s);
    for (got, want) in f.iter().zip(TRUTH) {
        assert!((got / want - 1.0).abs() < tol_rel, "fitted {f:?}, truth {TRUTH:?}: {s:#}");
    }
    let (initial, last) = (s["objective"]["initial"].as_f64().unwrap(), s["objective"]["final"].as_f64().unwrap());
    let truth = objective_at_truth(cal);
    // "Within 1 % of the truth's": the fit may beat the truth (noise), but
    // may not stay above it by more than 1 % of the distance it had to go.
    assert!(last <= truth + 0.01 * (initial - truth), "objective {initial} -> {last}, truth {truth}");
    assert!(s["evaluations"].as_u64().unwrap() <= s["budget"].as_u64().unwrap());
}

#[test]
fn hydraulic_travel_recovers_roughness_and_rear_damping_from_a_synthetic_truth() {
    let dir = tmpdir("cal-hydraulic");
    simulate_truth(&dir, "hydraulic", 30.0, 1, &dir.join("measured.csv"));
    let cal = dir.join("cal.toml");
    std::fs::write(&cal, cal_text("hydraulic", 30.0, 1, 90)).unwrap();
    let s = calibrate(&cal);
    check_recovered(&s, &cal, 0.10);
    assert_eq!(s["converged"], true, "{s:#}");

    // The calibrated files are complete and carry the fitted values.
    let out = dir.join("out");
    let rig_text = std::fs::read_to_string(out.join("calibrated-rig.toml")).unwrap();
    let p = rig::parse_rig("calibrated", &rig_text).unwrap();
    assert_eq!(p.cab_mount_rear.c_r_n_s_m, fitted(&s)[0]);
    assert!(rig_text.contains("source = \"paper Table 3\""), "comments and sources survive");
    let sc_text = std::fs::read_to_string(out.join("calibrated-scenario.toml")).unwrap();
    let catalog = rig::parse_terrain("t", rig::EMBEDDED_TERRAIN).unwrap();
    rig::parse_scenario("calibrated", &sc_text, &p, &catalog).unwrap();
    let html = std::fs::read_to_string(out.join("report/index.html")).unwrap();
    assert!(html.contains("Objective against evaluation") && html.contains("rig.cab_mounts.rear.c_r"));
    assert!(out.join("report/psd_hydraulic_seat_accel_m_s2.svg").exists());
}

/// Rubber travel is chaotic: one record is one sample, so the target is a
/// measured ensemble on the model's own terrain seeds (the same tracks),
/// against a 4-member model ensemble.
#[test]
fn rubber_travel_recovers_both_parameters_from_a_four_run_ensemble() {
    let dir = tmpdir("cal-rubber");
    for seed in 1..=4 {
        simulate_truth(&dir, "rubber", 20.0, seed, &dir.join(format!("run{seed}.csv")));
    }
    let cal = dir.join("cal.toml");
    let files = r#"["run1.csv", "run2.csv", "run3.csv", "run4.csv"]"#;
    std::fs::write(&cal, cal_with(files, "rubber", 20.0, 4, 90)).unwrap();
    let s = calibrate(&cal);
    check_recovered(&s, &cal, 0.10);
    assert_eq!(s["seeds"]["count"], 4);
}

#[test]
fn bad_calibration_files_are_refused_with_their_line() {
    let dir = tmpdir("cal-bad");
    simulate_truth(&dir, "hydraulic", 8.0, 1, &dir.join("measured.csv"));
    let good = cal_text("hydraulic", 8.0, 1, 10).replace("band_hz", "segment_s = 2.0\nband_hz");
    let twice = "[[parameter]]\npath = \"rig.cab_mounts.front.c_r\"\nmin = 10.0\nmax = 1000.0\nscale = \"log\"\ntied = [\"rig.cab_mounts.rear.c_r\"]\n[objective]";
    let cases: [(&str, &str, &str); 9] = [
        (
            "scale = \"log\"\n[[parameter]]",
            "scale = \"log\"\ninitial = 5000.0\n[[parameter]]",
            "initial value 5000 lies outside [10, 1000]",
        ),
        ("[objective]", twice, "is already fitted for the hydraulic mount by the parameter on line 9"),
        (
            "path = \"rig.cab_mounts.rear.c_r\"",
            "path = \"rig.cab_mounts.rear.c_x\"",
            "cal.toml:9: parameter `rig.cab_mounts.rear.c_x`: no key",
        ),
        ("path = \"rig.cab_mounts.rear.c_r\"", "path = \"rig.meta.name\"", "is a string"),
        ("min = 10.0\nmax = 1000.0", "min = 1000.0\nmax = 10.0", "inverted"),
        ("min = 0.05", "min = -1.0", "positive bounds"),
        ("budget = 10", "budget = 2", "at least the number of parameters + 1"),
        ("min = 10.0\nmax = 1000.0", "min = 40.0\nmax = 1000.0", "initial value 29 lies outside"),
        ("segment_s = 2.0", "segment_s = 20.0", "shorter than one 20 s PSD segment"),
    ];
    for (from, to, want) in cases {
        assert!(good.contains(from), "{from}");
        let cal = dir.join("cal.toml");
        std::fs::write(&cal, good.replacen(from, to, 1)).unwrap();
        let o = bin().args(["calibrate", "--quiet"]).arg(&cal).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{want}: {err}");
        assert!(err.contains(want), "{want}: {err}");
    }
    // A record at another sample rate.
    let text = std::fs::read_to_string(dir.join("measured.csv")).unwrap();
    let halved: String =
        text.lines().enumerate().filter(|(i, _)| *i == 0 || i % 2 == 1).map(|(_, l)| format!("{l}\n")).collect();
    std::fs::write(dir.join("measured.csv"), halved).unwrap();
    let cal = dir.join("cal.toml");
    std::fs::write(&cal, &good).unwrap();
    let o = bin().args(["calibrate", "--quiet"]).arg(&cal).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("sampled at 500 Hz; the model runs at 1000 Hz"), "{err}");
}

#[test]
fn every_numeric_path_of_the_shipped_rig_and_scenarios_can_be_set() {
    use roller_hil::config::edit::NumericDoc;
    let catalog = rig::parse_terrain("t", rig::EMBEDDED_TERRAIN).unwrap();
    let base = rig::parse_rig("r", rig::EMBEDDED_RIG).unwrap();
    let doc = NumericDoc::parse(rig::EMBEDDED_RIG).unwrap();
    let paths = doc.numeric_paths();
    assert!(paths.len() > 60, "{}", paths.len());
    for path in paths {
        let mut d = doc.clone();
        let v = d.get(&path).unwrap();
        // Inside every range check of the rig file: slightly smaller.
        d.set(&path, v * 0.999).unwrap();
        let p = rig::parse_rig("edited", &d.to_string()).unwrap_or_else(|e| panic!("{path}: {e}"));
        assert_ne!(p, base, "{path}: setting it changed nothing");
    }
    for (name, text) in rig::EMBEDDED_SCENARIOS {
        let doc = NumericDoc::parse(text).unwrap();
        let sc0 = rig::parse_scenario(name, text, &base, &catalog).unwrap();
        for path in doc.numeric_paths() {
            let mut d = doc.clone();
            let v = d.get(&path).unwrap();
            d.set(&path, v * 0.999).unwrap();
            let sc = rig::parse_scenario(name, &d.to_string(), &base, &catalog)
                .unwrap_or_else(|e| panic!("{name} {path}: {e}"));
            assert_ne!(format!("{sc:?}"), format!("{sc0:?}"), "{name} {path}");
        }
    }
}

#[test]
fn a_fit_is_the_same_whatever_the_thread_count() {
    let dir = tmpdir("cal-threads");
    simulate_truth(&dir, "hydraulic", 8.0, 1, &dir.join("measured.csv"));
    let cal = dir.join("cal.toml");
    std::fs::write(&cal, cal_text("hydraulic", 8.0, 2, 12).replace("band_hz", "segment_s = 2.0\nband_hz")).unwrap();
    let fit = |threads: usize| {
        let spec = parse_calibration(&cal, &std::fs::read_to_string(&cal).unwrap()).unwrap();
        let c = Calibration::open(spec).unwrap();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let o = roller_hil::session::calibrate::run(&c, &pool, &|_| {}).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        (bits(&o.best.theta), o.history.iter().map(|e| e.objective.to_bits()).collect::<Vec<_>>())
    };
    let (one, three) = (fit(1), fit(3));
    assert_eq!(one, three);
    assert!(one.1.len() >= 3, "{} evaluations", one.1.len());
}
