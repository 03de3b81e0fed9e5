//! The `simulate` and `modes` commands end to end: output format, golden
//! digests (determinism), terrain files, and error reporting.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use common::{bin, tmpdir};
use sha2::{Digest, Sha256};

fn simulate(args: &[&str]) -> std::process::Output {
    bin().arg("simulate").arg("--quiet").args(args).output().expect("binary runs")
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Compares a run's digest with `tests/data/golden/NAME.sha256`.
/// `ROLLER_HIL_BLESS=1` rewrites the file (only after a deliberate change).
fn golden(name: &str, args: &[&str]) {
    let dir = tmpdir(name);
    let out = dir.join("run.csv");
    let o = simulate(&[args, &["--out", out.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&out).unwrap();
    let digest = sha256_hex(&bytes);
    // Same inputs, same bits: a second run in a second process.
    let o2 = simulate(&[args, &["--out", dir.join("again.csv").to_str().unwrap()]].concat());
    assert!(o2.status.success());
    assert_eq!(digest, sha256_hex(&std::fs::read(dir.join("again.csv")).unwrap()), "{name}: not deterministic");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/data/golden/{name}.sha256"));
    if std::env::var_os("ROLLER_HIL_BLESS").is_some() {
        std::fs::write(&path, format!("{digest}\n")).unwrap();
    }
    let want = std::fs::read_to_string(&path).unwrap_or_else(|_| panic!("missing {}", path.display()));
    assert_eq!(digest, want.trim(), "{name}: output changed (ROLLER_HIL_BLESS=1 to accept a deliberate change)");
}

#[test]
fn golden_travel_rubber_seed7() {
    golden("travel_rubber_seed7_3s", &["--scenario", "travel", "--mount", "rubber", "--seed", "7", "--duration", "3"]);
}

#[test]
fn golden_compact28_pneumatic_seed7() {
    golden(
        "compact28_pneumatic_seed7_3s",
        &["--scenario", "compact-28", "--mount", "pneumatic", "--seed", "7", "--duration", "3"],
    );
}

#[test]
fn golden_compact35_hydraulic_seed3() {
    golden(
        "compact35_hydraulic_seed3_3s",
        &["--scenario", "compact-35", "--mount", "hydraulic", "--seed", "3", "--duration", "3"],
    );
}

/// The digest of a preset run with `numerics = "msun"` pinned in its
/// scenario: the bits of every release before `fused`, kept for the
/// recordings made with them.
fn golden_msun(name: &str, preset: &str, args: &[&str]) {
    let dir = tmpdir(&format!("{name}-scenario"));
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("rig/scenarios/{preset}.toml")),
    )
    .unwrap();
    let pinned = text.replacen("[scenario]\n", "[scenario]\nnumerics = \"msun\"\n", 1);
    assert_ne!(pinned, text);
    let scenario = dir.join(format!("{preset}.toml"));
    std::fs::write(&scenario, pinned).unwrap();
    golden(name, &[&["--scenario", scenario.to_str().unwrap()], args].concat());
}

#[test]
fn golden_travel_rubber_seed7_in_msun_numerics_is_the_old_digest() {
    golden_msun("travel_rubber_seed7_3s_msun", "travel", &["--mount", "rubber", "--seed", "7", "--duration", "3"]);
}

#[test]
fn golden_compact28_pneumatic_seed7_in_msun_numerics_is_the_old_digest() {
    golden_msun(
        "compact28_pneumatic_seed7_3s_msun",
        "compact-28",
        &["--mount", "pneumatic", "--seed", "7", "--duration", "3"],
    );
}

#[test]
fn csv_has_the_required_header_and_1khz_rows_from_zero() {
    let dir = tmpdir("header");
    let out = dir.join("r.csv");
    let o = simulate(&[
        "--scenario",
        "travel",
        "--mount",
        "hydraulic",
        "--duration",
        "0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t_s,seat_accel_m_s2,cab_pitch_accel_rad_s2,cab_roll_accel_rad_s2,floor1_accel_m_s2,floor2_accel_m_s2,floor3_accel_m_s2,floor4_accel_m_s2"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 500);
    assert!(rows[0].starts_with("0.000,"));
    assert!(rows[499].starts_with("0.499,"));
    let ncol = header.split(',').count();
    assert!(rows.iter().all(|r| r.split(',').count() == ncol));
}

#[test]
fn seeds_change_the_run() {
    let dir = tmpdir("seeds");
    let run = |seed: &str| {
        let out = dir.join(format!("s{seed}.csv"));
        assert!(simulate(&["--seed", seed, "--duration", "3", "--out", out.to_str().unwrap()]).status.success());
        std::fs::read(out).unwrap()
    };
    assert_ne!(run("1"), run("2"));
}

#[test]
fn exported_terrain_replays_the_same_run() {
    let dir = tmpdir("export");
    let (a, terr, b) = (dir.join("a.csv"), dir.join("terrain.csv"), dir.join("b.csv"));
    let base = ["--scenario", "travel", "--duration", "4", "--seed", "5"];
    let o =
        simulate(&[&base[..], &["--out", a.to_str().unwrap(), "--export-terrain", terr.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = simulate(&[&base[..], &["--out", b.to_str().unwrap(), "--terrain-file", terr.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Travel reads elevations only (Bekker is static), which the export holds
    // exactly, so the replay agrees to round-off of the re-derived grid.
    let parse = |p: &std::path::Path| -> Vec<Vec<f64>> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    let (ra, rb) = (parse(&a), parse(&b));
    assert_eq!(ra.len(), rb.len());
    let scale = ra.iter().map(|r| r[1].abs()).fold(0.0, f64::max);
    assert!(scale > 0.1);
    for (x, y) in ra.iter().zip(&rb) {
        assert!((x[1] - y[1]).abs() < 1e-6 * scale, "seat at t = {}: {} vs {}", x[0], x[1], y[1]);
    }
}

#[test]
fn a_short_terrain_file_is_refused_up_front_unless_wrapped() {
    let dir = tmpdir("short");
    let terr = dir.join("short.csv");
    let mut csv = String::from("s_m,left_m,right_m\n");
    for k in 0..=10_000 {
        let s = k as f64 * 0.002;
        csv.push_str(&format!("{s:.3},{},{}\n", 0.01 * (s * 3.0).sin(), 0.01 * (s * 2.0).cos()));
    }
    std::fs::write(&terr, csv).unwrap();
    let out = dir.join("o.csv");
    let o = simulate(&["--duration", "10", "--terrain-file", terr.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    // The file covers 0..20 m; the run needs s = 7 m (tyres) .. 10 + 16.7 + 0.8 = 27.5 m.
    assert!(err.contains("short.csv") && err.contains("27.500") && err.contains("--terrain-wrap"), "{err}");
    assert!(!out.exists(), "nothing is written before the refusal");
    let o = simulate(&[
        "--duration",
        "10",
        "--terrain-file",
        terr.to_str().unwrap(),
        "--terrain-wrap",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_bad_rig_file_names_file_line_and_key() {
    let dir = tmpdir("badrig");
    let rig = dir.join("rig.toml");
    let text = roller_hil::config::rig::EMBEDDED_RIG.replace("k_d = { value = 3.9e6", "k_d = { value = -3.9e6");
    std::fs::write(&rig, text).unwrap();
    let o = simulate(&["--rig", rig.to_str().unwrap(), "--out", dir.join("x.csv").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("rig.toml:") && err.contains("drum_mounts.k_d") && err.contains("positive"), "{err}");
}

/// The model steps on its own thread while the CSV is written: a fault
/// must still end the file after exactly the rows before it.
#[test]
fn a_model_fault_keeps_the_rows_before_it() {
    let dir = tmpdir("fault");
    let rig = dir.join("stiff.toml");
    // A drum mount 10^4 times stiffer than the XS120's: RK4 at 1 kHz diverges.
    let text = roller_hil::config::rig::EMBEDDED_RIG.replace("k_d = { value = 3.9e6", "k_d = { value = 3.9e10");
    std::fs::write(&rig, text).unwrap();
    let out = dir.join("x.csv");
    let o = simulate(&["--rig", rig.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    let rows: usize = err.split(" rows before it").next().and_then(|s| s.rsplit(' ').next()).unwrap().parse().unwrap();
    assert!(err.contains("model fault") && rows > 0, "{err}");
    assert_eq!(std::fs::read_to_string(&out).unwrap().lines().count(), rows + 1, "{err}");
}

#[test]
fn a_full_disk_is_an_error_naming_the_output() {
    let o = simulate(&["--out", "/dev/full"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("/dev/full") && err.contains("No space left"), "{err}");
}

#[test]
fn modes_json_has_the_documented_shape() {
    let o = bin().args(["modes", "--scenario", "travel", "--mount", "rubber", "--json"]).output().unwrap();
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.starts_with("{\"frequencies_hz\":["), "{text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let f: Vec<f64> = v["frequencies_hz"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!(f.len(), 11);
    assert!(f.windows(2).all(|w| w[0] <= w[1]));
    let first = &v["dominant"][0][0];
    assert_eq!(first[0], "z_s");
    assert!((first[1].as_f64().unwrap() - 0.64).abs() < 0.01);
}
