//! Ensembles end to end (MODEL.md §12): `simulate --seeds`, `study --seeds`,
//! and `analyze` / `compare` of several runs.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use common::{bin, tmpdir};

fn ok(args: &[&str]) -> std::process::Output {
    let o = bin().args(args).output().unwrap();
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    o
}

/// `simulate --scenario travel --mount MOUNT --duration D` with `more`.
fn travel(mount: &str, duration: &str, more: &[&str]) -> std::process::Output {
    ok(&[&["simulate", "--scenario", "travel", "--mount", mount, "--duration", duration], more].concat())
}

/// Every member of `simulate --seeds` is the single run of its seed, bit for
/// bit, whatever the thread count.
#[test]
fn ensemble_members_equal_single_runs_whatever_the_thread_count() {
    let dir = tmpdir("ens-members");
    for jobs in ["1", "2"] {
        let out = dir.join(format!("j{jobs}"));
        travel(
            "rubber",
            "3",
            &["--quiet", "--seed", "4", "--seeds", "3", "--jobs", jobs, "--out", out.to_str().unwrap()],
        );
    }
    for seed in 4..7 {
        let single = dir.join(format!("single{seed}.csv"));
        travel("rubber", "3", &["--quiet", "--seed", &seed.to_string(), "--out", single.to_str().unwrap()]);
        let want = std::fs::read(&single).unwrap();
        for jobs in ["j1", "j2"] {
            let member = dir.join(jobs).join(format!("travel-rubber-seed{seed}.csv"));
            assert!(std::fs::read(&member).unwrap() == want, "{} differs from the single run", member.display());
        }
    }
    assert!(!dir.join("j1/travel-rubber-seed7.csv").exists(), "three members only");
}

#[test]
fn simulate_seeds_prints_and_writes_the_ensemble_statistics() {
    let dir = tmpdir("ens-stats");
    let out = dir.join("runs");
    let o = travel("hydraulic", "16", &["--seeds", "3", "--out", out.to_str().unwrap()]);
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("3 runs") && table.contains("seat_accel_m_s2 (Wk)") && table.contains("(min"), "{table}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("ensemble.json")).unwrap()).unwrap();
    let aw = &doc["signals"]["seat_accel_m_s2"]["weighted_rms"];
    assert_eq!(aw["n"], 3);
    let (mean, sd) = (aw["mean"].as_f64().unwrap(), aw["sd"].as_f64().unwrap());
    let (lo, hi) = (aw["ci95"][0].as_f64().unwrap(), aw["ci95"][1].as_f64().unwrap());
    // t(0.975, 2) = 4.3027: the interval is mean ± 4.3027·sd/√3.
    assert!(sd > 0.0 && ((hi - lo) / 2.0 - 4.302652729749462 * sd / 3f64.sqrt()).abs() < 1e-9 * mean, "{aw}");
    assert!(aw["min"].as_f64().unwrap() <= mean && mean <= aw["max"].as_f64().unwrap());

    // `analyze DIR` gives the same statistics from the files.
    let o = ok(&["analyze", "--json", out.to_str().unwrap()]);
    let again: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(again["members"], 3);
    assert_eq!(again["runs"].as_array().unwrap().len(), 3);
    let a2 = &again["signals"]["seat_accel_m_s2"]["weighted_rms"];
    assert!((a2["mean"].as_f64().unwrap() - mean).abs() < 1e-12 * mean, "{a2} vs {aw}");
}

#[test]
fn study_is_the_same_whatever_the_thread_count_and_reports_intervals() {
    let dir = tmpdir("ens-study");
    let mut docs = Vec::new();
    for jobs in ["1", "3"] {
        let out = dir.join(format!("j{jobs}"));
        ok(&[
            "study",
            "--scenario",
            "travel",
            "--sim-duration",
            "9",
            "--segment-s",
            "2",
            "--seeds",
            "3",
            "--jobs",
            jobs,
            "--out",
            out.to_str().unwrap(),
        ]);
        let mut doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
        doc.as_object_mut().unwrap().remove("wall_s");
        docs.push(doc);
    }
    assert_eq!(docs[0], docs[1]);
    let d = &docs[0];
    assert_eq!(d["seeds"], serde_json::json!([1, 2, 3]));
    let seat_r = &d["band_max"][0];
    assert_eq!((seat_r["signal"].as_str(), seat_r["mount"].as_str()), (Some("seat"), Some("R")));
    assert_eq!(seat_r["psd_spread"]["n"], 3);
    assert!(seat_r["paper_in_ci95"].is_boolean());
    let change =
        d["changes"].as_array().unwrap().iter().find(|c| c["signal"] == "seat" && c["change"] == "H vs R").unwrap();
    assert_eq!(change["paper_pct"], -32.48);
    assert!(change["pct"]["ci95"][0].as_f64().unwrap() < change["pct"]["ci95"][1].as_f64().unwrap());
}

#[test]
fn compare_against_an_ensemble_places_the_measured_run_in_its_spread() {
    let dir = tmpdir("ens-compare");
    let runs = dir.join("runs");
    travel("hydraulic", "16", &["--quiet", "--seed", "10", "--seeds", "3", "--out", runs.to_str().unwrap()]);
    // The "measured" run is one more seed of the same population.
    let measured = dir.join("measured.csv");
    travel("hydraulic", "16", &["--quiet", "--seed", "20", "--out", measured.to_str().unwrap()]);
    let report = dir.join("report");
    let o = bin()
        .args(["compare", measured.to_str().unwrap(), runs.to_str().unwrap(), "--report", report.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{text}{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("ensemble means") && text.contains("simulated: 3 runs"), "{text}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("ensemble.json")).unwrap()).unwrap();
    assert_eq!(doc["simulated"]["runs"].as_array().unwrap().len(), 3);
    let seat = doc["signals"].as_array().unwrap().iter().find(|s| s["signal"] == "seat_accel_m_s2").unwrap();
    assert!(seat["z"].as_f64().unwrap().is_finite() && seat["within_min_max"].is_boolean(), "{seat}");
    assert!(report.join("index.html").exists());
}

#[test]
fn a_directory_without_runs_is_refused_by_name() {
    let dir = tmpdir("ens-empty");
    let o = bin().args(["analyze", dir.to_str().unwrap()]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(dir.to_str().unwrap()) && err.contains("no .csv file"), "{err}");
}
