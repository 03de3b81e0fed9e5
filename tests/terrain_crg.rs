//! OpenCRG roads against an independent implementation: files written by
//! PyOpenCRG (PyPI `pyopencrg`, installed by `.ci/run`) in all four data
//! formats must give the tracks PyOpenCRG itself reads from them; a road
//! runs in `simulate` and `run`; an export reads back bit for bit.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::path::Path;

use common::{bin, tmpdir};
use roller_hil::config::crg;
use roller_hil::config::rig;

fn peer_files(dir: &Path) -> [f64; 2] {
    let p = rig::parse_rig("r", rig::EMBEDDED_RIG).unwrap();
    let y = crg::track_y_m(&p);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/crg_write.py");
    let o = std::process::Command::new("python3")
        .arg(script)
        .arg(dir)
        .args([y[0].to_string(), y[1].to_string()])
        .output()
        .expect("python3 runs");
    assert!(
        o.status.success(),
        "the PyOpenCRG peer failed (pip install pyopencrg numpy):\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    y
}

#[test]
fn roads_written_by_pyopencrg_give_the_tracks_it_reads() {
    let dir = tmpdir("crg-peer");
    let y = peer_files(&dir);
    for (fmt, tol) in [("KDBI", 1e-15), ("LDFI", 1e-15), ("KRBI", 1e-9), ("LRFI", 1e-9)] {
        let path = dir.join(format!("road-{fmt}.crg"));
        let road = crg::parse(&path.display().to_string(), &std::fs::read(&path).unwrap()).unwrap();
        assert!(road.warnings.is_empty(), "{fmt}: {:?}", road.warnings);
        let want: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(format!("road-{fmt}.json"))).unwrap()).unwrap();
        assert_eq!((road.u0_m, road.du_m), (want["u0"].as_f64().unwrap(), want["du"].as_f64().unwrap()), "{fmt}");
        let (right, left) = road.terrain(fmt, y[0], y[1]).unwrap().tracks();
        for (got, key) in [(right, "right"), (left, "left")] {
            let w: Vec<f64> = want[key].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert_eq!(got.len(), w.len(), "{fmt} {key}");
            let worst = got.iter().zip(&w).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(worst <= tol, "{fmt} {key}: worst difference {worst:e} m");
        }
    }
}

#[test]
fn a_curved_road_warns_and_a_gap_on_a_track_is_refused_with_its_position() {
    let dir = tmpdir("crg-peer-bad");
    let y = peer_files(&dir);
    let curved = dir.join("curved.crg");
    let o = bin()
        .args(["simulate", "--quiet", "--duration", "2", "--terrain-wrap", "--terrain-file"])
        .arg(&curved)
        .arg("--out")
        .arg(dir.join("c.csv"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("warning: channel `reference line phi`") && err.contains("ignored"), "{err}");
    let gap = dir.join("gap.crg");
    let road = crg::parse("gap.crg", &std::fs::read(&gap).unwrap()).unwrap();
    let e = road.terrain("gap.crg", y[0], y[1]).unwrap_err().to_string();
    assert!(e.contains("missing elevation on the right track at u = 4 m"), "{e}");
}

/// `--export-terrain x.crg` (KDBI) holds the same doubles as the CSV export:
/// runs on either give the same bits.
#[test]
fn a_crg_export_replays_the_same_run_as_the_csv_export() {
    let dir = tmpdir("crg-export");
    let run = |extra: &[&str], out: &str| {
        let o = bin()
            .args(["simulate", "--quiet", "--mount", "hydraulic", "--duration", "6", "--seed", "4"])
            .args(extra)
            .arg("--out")
            .arg(dir.join(out))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(dir.join(out)).unwrap()
    };
    let (csv, crg_file) = (dir.join("t.csv"), dir.join("t.crg"));
    run(&["--export-terrain", csv.to_str().unwrap()], "a.csv");
    run(&["--export-terrain", crg_file.to_str().unwrap()], "b.csv");
    let from_csv = run(&["--terrain-file", csv.to_str().unwrap()], "c.csv");
    let from_crg = run(&["--terrain-file", crg_file.to_str().unwrap()], "d.csv");
    assert!(from_csv == from_crg, "the CRG and CSV exports drive different runs");
}
