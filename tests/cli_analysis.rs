//! `analyze`, `compare` and `study` end to end.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::path::{Path, PathBuf};

use common::{bin, tmpdir};

fn simulated_csv(dir: &Path, name: &str, args: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let o = bin().args(["simulate", "--quiet", "--out", out.to_str().unwrap()]).args(args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// Rewrites a CSV keeping only `keep` columns, optionally scaling every
/// non-time value by `scale`.
fn reshape(src: &Path, dst: &Path, keep: &[&str], scale: f64) {
    let text = std::fs::read_to_string(src).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let idx: Vec<usize> = keep.iter().map(|k| header.iter().position(|h| h == k).unwrap()).collect();
    let mut out = keep.join(",") + "\n";
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let row: Vec<String> = idx
            .iter()
            .map(|&i| {
                if header[i] == "t_s" {
                    f[i].to_string()
                } else {
                    format!("{:e}", f[i].parse::<f64>().unwrap() * scale)
                }
            })
            .collect();
        out += &(row.join(",") + "\n");
    }
    std::fs::write(dst, out).unwrap();
}

const MAIN: [&str; 8] = [
    "t_s",
    "seat_accel_m_s2",
    "cab_pitch_accel_rad_s2",
    "cab_roll_accel_rad_s2",
    "floor1_accel_m_s2",
    "floor2_accel_m_s2",
    "floor3_accel_m_s2",
    "floor4_accel_m_s2",
];

#[test]
fn analyze_json_has_the_documented_shape_and_derives_pitch_and_roll() {
    let dir = tmpdir("analyze-json");
    let sim = simulated_csv(&dir, "sim.csv", &["--duration", "12", "--seed", "4"]);
    let o = bin().args(["analyze", sim.to_str().unwrap(), "--json", "--segment-s", "2"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["fs_hz"].as_f64().unwrap().round(), 1000.0);
    assert_eq!(v["window_s"][0].as_f64().unwrap(), 5.0);
    assert!((v["window_s"][1].as_f64().unwrap() - 12.0).abs() < 1e-9);
    let seat = &v["signals"]["seat_accel_m_s2"];
    let keys: Vec<&str> = seat.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(
        keys,
        ["weighting", "source", "weighted_rms", "vdv", "mtvv", "crest_factor", "rms", "band_max", "peaks", "psd"]
    );
    assert_eq!(seat["weighting"], "Wk");
    assert_eq!(seat["source"], "column");
    assert_eq!(v["signals"]["cab_pitch_accel_rad_s2"]["weighting"], "We");
    assert_eq!(seat["psd"]["f_hz"].as_array().unwrap().len(), seat["psd"]["value"].as_array().unwrap().len());
    assert!(seat["weighted_rms"].as_f64().unwrap() < seat["rms"].as_f64().unwrap());

    // Drop pitch and roll: they are derived from the floors, and agree with the columns.
    let floors = dir.join("floors.csv");
    let keep: Vec<&str> = MAIN.iter().copied().filter(|c| !c.starts_with("cab_")).collect();
    reshape(&sim, &floors, &keep, 1.0);
    for (kin, src) in [("pairs", "derived-pairs"), ("lsq", "derived-lsq")] {
        let o = bin()
            .args(["analyze", floors.to_str().unwrap(), "--json", "--segment-s", "2", "--kinematics", kin])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let d: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let p = &d["signals"]["cab_pitch_accel_rad_s2"];
        assert_eq!(p["source"], src);
        let (a, b) = (
            p["weighted_rms"].as_f64().unwrap(),
            v["signals"]["cab_pitch_accel_rad_s2"]["weighted_rms"].as_f64().unwrap(),
        );
        assert!((a / b - 1.0).abs() < 1e-6, "{kin}: derived {a} vs column {b}");
    }

    // Overrides and the half-open window.
    let o = bin()
        .args(["analyze", sim.to_str().unwrap(), "--json", "--segment-s", "2", "--skip", "6", "--duration", "4"])
        .args(["--weighting", "seat_accel_m_s2=Wd"])
        .output()
        .unwrap();
    let w: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(w["signals"]["seat_accel_m_s2"]["weighting"], "Wd");
    assert_eq!(w["window_s"][0].as_f64().unwrap(), 6.0);
    assert!((w["window_s"][1].as_f64().unwrap() - 10.0).abs() < 1e-9);
}

#[test]
fn analyze_bad_input_names_file_and_line() {
    let dir = tmpdir("analyze-bad");
    let cases = [
        ("dup.csv", "t_s,a_accel,a_accel\n0,1,1\n", "dup.csv:1: duplicate column `a_accel`"),
        ("not.csv", "time,a_accel\n0,1\n", "not.csv:1: missing column `t_s`"),
        ("nan.csv", "t_s,a_accel\n0,1\n0.001,nan\n", "nan.csv:3: column `a_accel`"),
        ("gap.csv", "t_s,a_accel\n0,1\n0.001,1\n0.003,1\n", "gap.csv:4: t_s is not uniform"),
    ];
    for (name, text, want) in cases {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let o = bin().args(["analyze", p.to_str().unwrap(), "--skip", "0"]).output().unwrap();
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{name}: {err}");
    }
    let short = dir.join("short.csv");
    let mut t = String::from("t_s,seat_accel_m_s2\n");
    for k in 0..3000 {
        t += &format!("{:.3},{}\n", k as f64 / 1000.0, (k as f64 * 0.1).sin());
    }
    std::fs::write(&short, t).unwrap();
    let o = bin().args(["analyze", short.to_str().unwrap(), "--skip", "0"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("short.csv") && err.contains("shorter than one 10 s PSD segment"), "{err}");
}

#[test]
fn compare_self_passes_at_zero_and_scaled_by_1_3_fails() {
    let dir = tmpdir("compare");
    let sim = simulated_csv(&dir, "sim.csv", &["--duration", "16", "--seed", "9"]);
    let main = dir.join("main.csv");
    reshape(&sim, &main, &MAIN, 1.0);
    let scaled = dir.join("scaled.csv");
    reshape(&sim, &scaled, &MAIN, 1.3);

    let rep = dir.join("self");
    let o = bin()
        .args([
            "compare",
            main.to_str().unwrap(),
            main.to_str().unwrap(),
            "--report",
            rep.to_str().unwrap(),
            "--segment-s",
            "5",
        ])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rep.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["pass"], true);
    for s in summary["signals"].as_array().unwrap() {
        assert_eq!(s["deviation_pct"].as_f64().unwrap(), 0.0);
        for p in s["peaks"].as_array().unwrap() {
            assert_eq!(p["error_hz"].as_f64().unwrap(), 0.0);
        }
    }
    for f in ["index.html", "report.md", "seat_accel_m_s2.png", "seat_accel_m_s2.svg", "cab_roll_accel_rad_s2.png"] {
        assert!(rep.join(f).exists(), "{f}");
    }
    let html = std::fs::read_to_string(rep.join("index.html")).unwrap();
    assert!(
        html.contains("<svg") && html.contains("PASS") && !html.contains("http://cdn") && !html.contains("<script src")
    );
    let png = std::fs::read(rep.join("seat_accel_m_s2.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    let rep = dir.join("scaled");
    let o = bin()
        .args([
            "compare",
            main.to_str().unwrap(),
            scaled.to_str().unwrap(),
            "--report",
            rep.to_str().unwrap(),
            "--segment-s",
            "5",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stdout));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rep.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["pass"], false);
    let seat = summary["signals"].as_array().unwrap().iter().find(|s| s["name"] == "seat_accel_m_s2").unwrap();
    assert!((seat["deviation_pct"].as_f64().unwrap() - 30.0).abs() < 1e-6);
    // Scaling does not move resonances.
    assert!(seat["peaks_pass"].as_bool().unwrap());

    // A looser tolerance file turns the verdict.
    let tol = dir.join("tol.toml");
    std::fs::write(&tol, "[tolerances]\nweighted_rms_pct = 35\npeak_frequency_hz = 0.2\n").unwrap();
    let o = bin()
        .args([
            "compare",
            main.to_str().unwrap(),
            scaled.to_str().unwrap(),
            "--report",
            dir.join("loose").to_str().unwrap(),
        ])
        .args(["--segment-s", "5", "--tolerances", tol.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn study_writes_the_paper_comparison() {
    let dir = tmpdir("study");
    let out = dir.join("study");
    let o = bin()
        .args([
            "study",
            "--scenario",
            "travel",
            "--sim-duration",
            "12",
            "--segment-s",
            "2",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("| seat | R |") && table.contains("| 1.230 |") && table.contains("| -32.48 |"), "{table}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    assert_eq!(doc["band_max"].as_array().unwrap().len(), 9);
    for f in ["seat.png", "pitch.svg", "roll.png", "study.md"] {
        assert!(out.join(f).exists(), "{f}");
    }
}

/// `analyze run.csv | head` panicked in `print!` on the closed pipe.
#[test]
fn analyze_into_a_closed_pipe_ends_quietly_without_a_panic() {
    let dir = tmpdir("pipe");
    let csv = simulated_csv(&dir, "run.csv", &["--duration", "12"]);
    let mut child = bin()
        .args(["analyze", "--segment-s", "2", csv.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    use std::os::unix::process::ExitStatusExt;
    assert!(o.status.success() || o.status.signal() == Some(libc::SIGPIPE), "{:?}: {err}", o.status);
}
