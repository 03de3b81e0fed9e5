//! Real SocketCAN tests on vcan. They need a kernel with CAN, so they are
//! behind the `vcan-tests` feature and run inside the user-mode-linux
//! harness:
//!
//! ```sh
//! ROLLER_VM_IFACES=vcan0,vcan1,vcan2 CARGO_TARGET_X86_64_UNKNOWN_LINUX_GNU_RUNNER=tools/vcan-vm.sh \
//!   cargo test --release --features vcan-tests --test vcan
//! ```
//!
//! Each test owns one interface, so they can run in parallel without seeing
//! each other's frames. candump and cansend (can-utils) are the independent
//! peers.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design
#![cfg(feature = "vcan-tests")]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use roller_hil::can::candump;
use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::can::e2e;
use roller_hil::record::Record;

const ONE_KHZ: [&str; 5] =
    ["SEAT_ACCEL", "CAB_ANGULAR_ACCEL", "CAB_FLOOR_ACCEL_A", "CAB_FLOOR_ACCEL_B", "ALL_OUTPUTS_FD"];

fn db() -> Database {
    Database::parse("dbc", EMBEDDED_DBC).unwrap()
}

fn write_launch(dir: &Path, iface: &str, duration: f64) -> PathBuf {
    let p = dir.join("launch.toml");
    let send: Vec<String> = ONE_KHZ.iter().chain(["BRIDGE_STATUS"].iter()).map(|s| format!("\"{s}\"")).collect();
    std::fs::write(
        &p,
        format!(
            "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nseed = 3\nduration = {duration}\n\
             [loop]\nrate_hz = 1000\noverrun_policy = \"catch-up\"\nsched_fifo_priority = 80\nmlockall = true\n\
             [can]\ninterface = \"{iface}\"\nsend = [{}]\n\
             [outputs]\ncsv = \"run.csv\"\nstatus = \"status.json\"\n",
            send.join(", ")
        ),
    )
    .unwrap();
    p
}

fn candump(iface: &str, out: &Path) -> Child {
    let f = std::fs::File::create(out).unwrap();
    // Real-time too (below the bridge's loop and TX thread), or on the VM's
    // single CPU the capture, not the bridge, falls behind and drops frames.
    let c = Command::new("chrt")
        .args(["-f", "70", "candump", "-L", "-d", "-r", "8388608", iface])
        .stdout(f)
        .stderr(Stdio::null())
        .spawn()
        .expect("candump (can-utils) runs");
    // Let it bind before the first frame.
    std::thread::sleep(Duration::from_millis(300));
    c
}

fn stop(mut c: Child) {
    std::thread::sleep(Duration::from_millis(200));
    let _ = Command::new("kill").args(["-INT", &c.id().to_string()]).status();
    let _ = c.wait();
}

fn run(launch: &Path) -> std::process::Output {
    common::bin().args(["run", "-q", launch.to_str().unwrap()]).output().unwrap()
}

fn status(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("status.json")).unwrap()).unwrap()
}

/// Frames/s of one ID over the capture less 0.2 s at each end.
fn steady_rate(text: &str, id: u32) -> f64 {
    let t: Vec<f64> = text
        .lines()
        .filter(|l| !l.starts_with("DROPCOUNT"))
        .filter_map(|l| candump::parse_line(l).ok())
        .filter(|e| e.frame.id == id)
        .map(|e| e.t_s())
        .collect();
    let (Some(a), Some(b)) = (t.first(), t.last()) else { return 0.0 };
    let (w0, w1) = (a + 0.2, b - 0.2);
    t.iter().filter(|x| **x >= w0 && **x < w1).count() as f64 / (w1 - w0).max(1e-9)
}

/// The capture's own losses: `candump -d` reports frames its socket dropped.
fn capture_drops(text: &str) -> usize {
    text.lines().filter(|l| l.starts_with("DROPCOUNT")).count()
}

#[test]
fn one_khz_messages_hold_rate_counters_crcs_and_values() {
    let dir = common::tmpdir("vcan-rate");
    let launch = write_launch(&dir, "vcan0", 5.0);
    let cap = dir.join("cap.log");
    // The capture runs on the VM's single CPU next to the bridge. If the
    // capture itself reports dropped frames, or the whole VM froze for more
    // than 20 ms (the bridge's own lateness record shows it) and the rate is
    // off, the measurement failed, not the bridge, and it is taken again (at
    // most five times); the assertions below hold for the last one.
    let mut text = String::new();
    for attempt in 1..=5 {
        let dump = candump("vcan0", &cap);
        let o = run(&launch);
        stop(dump);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        text = std::fs::read_to_string(&cap).unwrap();
        let stall_us = status(&dir)["lateness_us"]["max"].as_f64().unwrap_or(0.0);
        let seat_rate = steady_rate(&text, 0x110);
        let spoiled = capture_drops(&text) > 0 || (stall_us > 20_000.0 && (seat_rate - 1000.0).abs() > 10.0);
        if !spoiled {
            break;
        }
        eprintln!(
            "attempt {attempt}: capture drops {}, longest VM stall {stall_us:.0} µs, rate {seat_rate:.1}/s; measuring again",
            capture_drops(&text)
        );
    }
    assert_eq!(capture_drops(&text), 0, "candump kept dropping frames in three attempts");
    let entries = candump::parse(&cap.display().to_string(), &text).unwrap();
    let rec = Record::from_csv("run.csv", &std::fs::read_to_string(dir.join("run.csv")).unwrap()).unwrap();
    let col = |n: &str| rec.column(n).unwrap().to_vec();
    let (seat, pitch, floor3, rf2) =
        (col("seat_accel_m_s2"), col("cab_pitch_accel_rad_s2"), col("floor3_accel_m_s2"), col("rf_mount2_disp_m"));
    let d = db();
    let st = status(&dir);
    for name in ONE_KHZ {
        let m = d.message(name).unwrap();
        let frames: Vec<_> = entries.iter().filter(|e| e.frame.id == m.id).collect();
        assert!(frames.len() > 4900, "{name}: {} frames captured; run: {}", frames.len(), st);
        // The rate over the run, less 0.2 s at each end: start-up and
        // shut-down of the bridge and the capture in the VM are not the
        // steady 1 kHz stream being measured (4.6 s of it).
        let (t_first, t_last) = (frames[0].t_s(), frames.last().unwrap().t_s());
        let (w0, w1) = (t_first + 0.2, t_last - 0.2);
        let inside = frames.iter().filter(|e| e.t_s() >= w0 && e.t_s() < w1).count();
        let rate = inside as f64 / (w1 - w0);
        assert!(w1 - w0 > 4.4, "{name}: only {:.2} s captured", t_last - t_first);
        assert!((rate - 1000.0).abs() <= 10.0, "{name}: {rate:.1} frames/s over {:.2} s", w1 - w0);
        let mut rx = e2e::CounterCheck::default();
        let mut vals = vec![0.0; m.signals.len()];
        for e in &frames {
            assert_eq!(e.frame.fd, m.fd, "{name}: frame format");
            rx.check(m.id, false, e.frame.payload()).unwrap_or_else(|r| panic!("{name}: {r:?} in {:?}", e.frame));
            m.decode(e.frame.payload(), &mut vals);
            let tick_sig = m.signal_index("SimTick").or_else(|| m.signal_index("SimTickLow")).unwrap();
            let tick = vals[tick_sig] as usize;
            let check = |sig: &str, want: f64| {
                if let Some(k) = m.signal_index(sig) {
                    let lsb = m.signals[k].lsb();
                    assert!(
                        (vals[k] - want).abs() <= lsb * 1.0000001,
                        "{name}.{sig} at tick {tick}: {} vs {want}",
                        vals[k]
                    );
                }
            };
            check("SeatAccel", seat[tick]);
            check("CabPitchAccel", pitch[tick]);
            check("Floor3Accel", floor3[tick]);
            check("RfDisp2", rf2[tick]);
        }
        assert_eq!((rx.gaps, rx.lost), (0, 0), "{name}: alive counter gaps; bridge: {}", st["bus"]);
    }
    assert_eq!(st["state"], "FINISHED");
    assert_eq!(st["bus"]["tx_dropped"], 0);
    // BRIDGE_STATUS at 10 Hz (plus one per state change), E2E-protected,
    // reporting a running bridge. (The final FINISHED frame is sent as the
    // process exits; whether the capture still sees it in the VM is timing,
    // so the unit test of the encoder covers "at once on every change".)
    let bs = d.message("BRIDGE_STATUS").unwrap();
    let status_frames: Vec<_> = entries.iter().filter(|e| e.frame.id == bs.id).collect();
    assert!(status_frames.len() >= 48, "{} BRIDGE_STATUS frames in 5 s", status_frames.len());
    let mut rx = e2e::CounterCheck::default();
    let mut v = vec![0.0; bs.signals.len()];
    for e in &status_frames {
        rx.check(bs.id, false, e.frame.payload()).unwrap();
        bs.decode(e.frame.payload(), &mut v);
        let state = v[bs.signal_index("BridgeState").unwrap()];
        assert!((1.0..=4.0).contains(&state), "state {state}");
    }
}

/// Waits until the bridge's first BRIDGE_STATUS frame is on `iface`: the
/// run is up and its socket is open (start-up time varies in the VM).
fn wait_for_bridge(iface: &str) {
    let s = Command::new("timeout")
        .args(["20", "candump", "-n", "1", &format!("{iface},100:7FF")])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(s.success(), "the bridge never came up on {iface}");
}

fn cansend(iface: &str, frame: &str) {
    let s = Command::new("cansend").args([iface, frame]).status().expect("cansend runs");
    assert!(s.success(), "cansend {frame}");
}

fn hex(f: &roller_hil::can::Frame) -> String {
    f.payload().iter().map(|b| format!("{b:02X}")).collect()
}

#[test]
fn bad_frames_are_counted_and_never_applied() {
    let dir = common::tmpdir("vcan-reject");
    let launch = write_launch(&dir, "vcan1", 4.0);
    let d = db();
    let hb = d.message("RIG_HEARTBEAT").unwrap().clone();
    let child = common::bin()
        .args(["run", "-q", launch.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_bridge("vcan1");
    let beat = |counter: u8, state: f64| hb.encode(&[0.0, 0.0, state, 60.0], counter).0;
    let good1 = beat(1, 1.0);
    cansend("vcan1", &format!("140#{}", hex(&good1)));
    // Stale: the same counter again, carrying a different state.
    cansend("vcan1", &format!("140#{}", hex(&beat(1, 2.0))));
    // Bad CRC: a valid frame with the state flipped after protection.
    let mut bad = beat(2, 1.0);
    bad.data[1] = (bad.data[1] & 0x0F) | 0x30;
    cansend("vcan1", &format!("140#{}", hex(&bad)));
    // Wrong DLC: three bytes of a four-byte message.
    cansend("vcan1", &format!("140#{}", &hex(&beat(3, 3.0))[..6]));
    // Unknown ID.
    cansend("vcan1", "7AA#0011223344556677");
    // And one more good frame: the stream goes on.
    cansend("vcan1", &format!("140#{}", hex(&beat(4, 1.0))));
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let st = status(&dir);
    let b = &st["bus"];
    assert_eq!((b["rx_accepted"].as_u64(), b["rx_rejected"].as_u64()), (Some(2), Some(4)), "{b}");
    for k in ["rx_bad_crc", "rx_stale_counter", "rx_wrong_length", "rx_unknown_id"] {
        assert_eq!(b[k], 1, "{k}: {b}");
    }
    let applied = &st["inputs"]["RIG_HEARTBEAT"];
    assert_eq!(applied["counter"], 4);
    assert_eq!(applied["values"]["RigState"], 1.0, "no rejected frame was applied");
    // The bridge reported the rejections on the bus too.
    assert!(st["status_history"].as_array().unwrap().iter().any(|s| s["rx_rejected"] == 4));
}

#[test]
fn interface_down_mid_run_is_survived() {
    let dir = common::tmpdir("vcan-down");
    let launch = write_launch(&dir, "vcan2", 4.0);
    let child = common::bin()
        .args(["run", "-q", launch.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_bridge("vcan2");
    std::thread::sleep(Duration::from_millis(300));
    assert!(Command::new("ip").args(["link", "set", "vcan2", "down"]).status().unwrap().success());
    std::thread::sleep(Duration::from_millis(500));
    assert!(Command::new("ip").args(["link", "set", "vcan2", "up"]).status().unwrap().success());
    let cap = dir.join("after.log");
    let dump = candump("vcan2", &cap);
    std::thread::sleep(Duration::from_millis(800));
    stop(dump);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "the run survives: {}", String::from_utf8_lossy(&o.stderr));
    let st = status(&dir);
    assert_eq!(st["state"], "FINISHED");
    assert!(st["bus"]["tx_down"].as_u64().unwrap() > 0, "the outage was seen: {}", st["bus"]);
    let text: String = std::fs::read_to_string(&cap)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("DROPCOUNT"))
        .map(|l| format!("{l}\n"))
        .collect();
    let after = candump::parse("after.log", &text).unwrap();
    let seat = after.iter().filter(|e| e.frame.id == 0x110).count();
    // The capture window is about 0.8 s; any steady stream shows the recovery.
    assert!(seat > 200, "sending resumed after the link came back: {seat} frames in 0.8 s");
}
