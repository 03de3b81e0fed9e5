//! Drive-file iteration end to end, two processes on any host: the rig
//! emulator with the servo-hydraulic plant (rig/shaker-4post-hydraulic.toml)
//! connected over CAN over zenoh, then `drive identify`, then `drive
//! iterate` on a compact-28 and a travel target taken from `simulate`.
//! Functional assertions (the error falls, the last meets the tolerance),
//! not speed.
#![allow(clippy::unwrap_used)] // tests fail loudly by design

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

fn exe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roller-hil"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn launch(dir: &Path, port: u16) -> PathBuf {
    let text = std::fs::read_to_string(root().join("launch/rig-twr-zenoh.toml"))
        .unwrap()
        .replace("tcp/127.0.0.1:7449", &format!("tcp/127.0.0.1:{port}"))
        .replace("\"../dbc/", &format!("\"{}/dbc/", root().display()))
        .replace("\"../rig/", &format!("\"{}/rig/", root().display()))
        .replace("\"../out/rig-twr-status.json\"", "\"status.json\"");
    let p = dir.join("twr.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn run(c: &mut Command, what: &str) -> String {
    let o = c.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    eprintln!("--- {what} ({}):\n{err}", o.status);
    assert!(o.status.success(), "{what} failed: {err}");
    err
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report/summary.json")).unwrap()).unwrap()
}

fn errors(s: &serde_json::Value) -> Vec<f64> {
    s["iterations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["rms_error_pct"].as_array().unwrap().iter().map(|e| e.as_f64().unwrap()).fold(0.0, f64::max))
        .collect()
}

/// The emulator process and its log. Dropped, it is stopped with SIGTERM
/// (it then prints its summary: setpoints received, frames sent, sets lost
/// on the bus) and its log is shown with the test's output.
struct Emulator(Child, PathBuf);

impl Drop for Emulator {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child's pid has no memory effects.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        for _ in 0..50 {
            if matches!(self.0.try_wait(), Ok(Some(_))) {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
        eprintln!("--- rig-emulator:\n{}", std::fs::read_to_string(&self.1).unwrap_or_default());
    }
}

#[test]
fn identify_then_iterate_reproduces_compact_28_and_travel_floors_on_the_hydraulic_rig() {
    let dir = common::tmpdir("drive-zenoh");
    let l = launch(&dir, 32_000 + (std::process::id() % 2_000) as u16);
    let emulator = |extra: &[&str]| {
        let log = dir.join("emulator.log");
        Emulator(
            exe()
                .args(["rig-emulator", "-q", l.to_str().unwrap(), "--duration", "600"])
                .args(extra)
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(&log).unwrap())
                .spawn()
                .unwrap(),
            log,
        )
    };
    let emu = emulator(&[]);
    let frf = dir.join("frf.json");
    let said = run(
        exe().args([
            "drive",
            "identify",
            l.to_str().unwrap(),
            "--duration",
            "40",
            "--out",
            frf.to_str().unwrap(),
            "-q",
        ]),
        "identify",
    );
    assert!(said.contains("lines in 0.5-50 Hz"), "{said}");
    for f in ["frf_magnitude.png", "frf_magnitude.svg", "frf_coherence.png", "frf_coherence.svg"] {
        assert!(dir.join(f).exists(), "{f}");
    }

    // compact-28, with the model's own setpoints played open loop first.
    let c28 = dir.join("c28.csv");
    run(
        exe().args(["simulate", "--scenario", "compact-28", "--duration", "6", "--out", c28.to_str().unwrap()]),
        "simulate",
    );
    let it28 = dir.join("it28");
    let args = |target: &Path, out: &Path, tol: &str| -> Vec<String> {
        ["drive", "iterate", l.to_str().unwrap(), "--frf", frf.to_str().unwrap(), "--target", target.to_str().unwrap()]
            .iter()
            .map(|s| s.to_string())
            .chain(
                ["--iterations", "6", "--tolerance", tol, "--out", out.to_str().unwrap()].iter().map(|s| s.to_string()),
            )
            .collect()
    };
    run(exe().args(args(&c28, &it28, "5")), "iterate compact-28");
    let s = summary(&it28);
    let open = s["open_loop_rms_error_pct"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    assert!(open >= 20.0, "the hydraulic plant is not ideal: open loop {open} %");
    let e = errors(&s);
    assert!(s["converged"] == true && *e.last().unwrap() <= 5.0, "{s:#}");
    assert!(e.len() == 1 || e.last() < e.first(), "the error falls: {e:?}");
    for f in ["drive_0.csv", "response_0.csv", "report/index.html", "report/psd_floor1_accel_m_s2.svg"] {
        assert!(it28.join(f).exists(), "{f}");
    }

    // Travel: floors only.
    let tr_sim = dir.join("travel-sim.csv");
    run(
        exe().args(["simulate", "--scenario", "travel", "--duration", "6", "--out", tr_sim.to_str().unwrap()]),
        "simulate",
    );
    let tr = dir.join("travel.csv");
    common::floors_only(&tr_sim, &tr);
    // The cheap FRF above (40 s, 4.096 s lines) smears the cab's 1 %-damped
    // modes: the rear floors converge by about 0.75 per iteration here, so
    // travel is held to 10 % (the default FRF reaches 3 % at k = 3:
    // docs/drive-iteration.md).
    let ittr = dir.join("ittr");
    run(exe().args(args(&tr, &ittr, "10")), "iterate travel");
    let s = summary(&ittr);
    let e = errors(&s);
    assert!(s["open_loop_rms_error_pct"].is_null());
    assert!(s["converged"] == true && *e.last().unwrap() <= 10.0 && e.last() < e.first(), "{s:#}");

    // A rig fault in the second play: the iteration stops there, the rig
    // ramps to neutral, and what was done is kept and reported.
    drop(emu);
    let _emu = emulator(&["--fault", "heartbeat-stop@25"]);
    let itf = dir.join("itfault");
    let o = exe().args(args(&tr, &itf, "0.001")).output().unwrap();
    let said = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(4), "{said}");
    let s = summary(&itf);
    let why = s["stopped"].as_str().unwrap();
    assert!(why.contains("iteration") && why.contains("FAULT (HEARTBEAT_LOST)"), "{why}");
    assert!(!s["iterations"].as_array().unwrap().is_empty() && s["converged"] == false, "{s:#}");
    assert!(itf.join("report/index.html").exists() && itf.join("response_0.csv").exists());
}
