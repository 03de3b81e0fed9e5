//! The shaker rig on real SocketCAN: the bridge (`run`) and the rig
//! emulator (`rig-emulator`) as two processes on one vcan interface, with
//! an independent candump capture as the judge. Behind `vcan-tests`; run
//! inside the user-mode-linux harness (see tests/vcan.rs), one test at a
//! time (`--test-threads=1`): the guest has one CPU.
#![cfg(feature = "vcan-tests")]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use roller_hil::can::candump;
use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::config::shaker::parse_shaker;

const IFACE: &str = "vcan3";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A rig launch file on `IFACE`: setpoints and status only, no recorders
/// (the guest's single CPU is the budget), the status JSON kept.
fn write_launch(dir: &Path, duration: f64, auto_start: bool) -> PathBuf {
    let p = dir.join("rig.toml");
    std::fs::write(
        &p,
        format!(
            "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nseed = 1\nduration = {duration}\n\
             [loop]\nrate_hz = 1000\noverrun_policy = \"skip\"\nsched_fifo_priority = 80\nmlockall = true\n\
             [can]\ninterface = \"{IFACE}\"\ndbc = \"{}\"\nsend = [\"RIG_SETPOINT_1\", \"RIG_SETPOINT_2\", \"RIG_SETPOINT_3\", \"RIG_SETPOINT_4\", \"BRIDGE_STATUS\"]\n\
             [shaker_rig]\nfile = \"{}\"\nauto_start = {auto_start}\nreport = \"report\"\n\
             [outputs]\nstatus = \"status.json\"\n",
            root().join("dbc/roller_hil.dbc").display(),
            root().join("tests/data/shaker-vm.toml").display()
        ),
    )
    .unwrap();
    p
}

/// A peer process under `timeout -s KILL`: a peer that wedges (the guest
/// has hung under this load, cause not found) is killed, so the attempt
/// ends, is reported, and is retaken instead of hanging the suite.
fn bounded(limit_s: f64) -> Command {
    let mut c = Command::new("timeout");
    c.args(["-s", "KILL", &format!("{limit_s}")]).arg(env!("CARGO_BIN_EXE_roller-hil"));
    c
}

fn bridge(launch: &Path) -> Child {
    bounded(40.0).args(["run", "-q", launch.to_str().unwrap()]).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap()
}

fn emulator(launch: &Path, dir: &Path, duration: f64, extra: &[&str]) -> Child {
    let mut args = vec!["rig-emulator".to_string(), "-q".into(), launch.display().to_string(), "--duration".into(), duration.to_string()];
    args.push("--status".into());
    args.push(dir.join("emulator.json").display().to_string());
    args.extend(extra.iter().map(|s| s.to_string()));
    bounded(duration + 10.0).args(&args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap()
}

/// candump of the bridge's status, acks and setpoints only (a kernel
/// filter). Not real-time: on the guest's one CPU a real-time capture of
/// 4 kHz starved the two 1 kHz peers (55 ms stalls); an ordinary one reads
/// from its 8 MiB buffer in the idle time, and `-d` reports any loss.
fn capture(out: &Path) -> Child {
    let f = std::fs::File::create(out).unwrap();
    let c = Command::new("candump")
        .args(["-L", "-d", "-r", "8388608", &format!("{IFACE},100:7FE,120:7FC")])
        .stdout(f)
        .stderr(Stdio::null())
        .spawn()
        .expect("candump (can-utils) runs");
    std::thread::sleep(Duration::from_millis(300));
    c
}

fn stop_capture(mut c: Child) {
    std::thread::sleep(Duration::from_millis(200));
    let _ = Command::new("kill").args(["-INT", &c.id().to_string()]).status();
    let _ = c.wait();
}

fn wait_for_bridge() {
    let s = Command::new("timeout").args(["20", "candump", "-n", "1", &format!("{IFACE},100:7FF")]).stdout(Stdio::null()).status().unwrap();
    assert!(s.success(), "the bridge never came up on {IFACE}");
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

fn finish(c: Child, what: &str) -> std::process::Output {
    let o = c.wait_with_output().unwrap();
    eprintln!("--- {what} ({}):\n{}", o.status, String::from_utf8_lossy(&o.stderr));
    o
}

/// What the capture shows, decoded with the DBC.
struct Capture {
    /// `(t_s, RigCtlState, RigFaultCause)` of each BRIDGE_STATUS.
    status: Vec<(f64, u8, u8)>,
    /// `(t_s, SetpointTick, actuator, disp, vel, accel)`.
    setpoints: Vec<(f64, u8, usize, f64, f64, f64)>,
    acks: Vec<(f64, u8, u8, u8)>,
}

fn read_capture(path: &Path) -> Capture {
    let db = Database::parse("dbc", EMBEDDED_DBC).unwrap();
    // Acks count only with a valid CRC (the rogue frame the commands test
    // puts on the ack ID has none).
    let text: String = std::fs::read_to_string(path).unwrap().lines().filter(|l| !l.starts_with("DROPCOUNT")).map(|l| format!("{l}\n")).collect();
    let entries = candump::parse("capture", &text).unwrap();
    let mut c = Capture { status: Vec::new(), setpoints: Vec::new(), acks: Vec::new() };
    let mut v = vec![0.0; 32];
    for e in &entries {
        let Some((_, m)) = db.by_id(e.frame.id, e.frame.extended) else { continue };
        m.decode(e.frame.payload(), &mut v);
        let s = |n: &str| v[m.signal_index(n).unwrap()];
        match m.name.as_str() {
            "BRIDGE_STATUS" => c.status.push((e.t_s(), s("RigCtlState") as u8, s("RigFaultCause") as u8)),
            "RIG_COMMAND_ACK" => {
                let p = e.frame.payload();
                if roller_hil::can::e2e::frame_crc(e.frame.id, e.frame.extended, p) == p[0] {
                    c.acks.push((e.t_s(), s("AckCommand") as u8, s("AckResult") as u8, s("AckState") as u8));
                }
            }
            name if name.starts_with("RIG_SETPOINT_") => {
                let n: usize = name["RIG_SETPOINT_".len()..].parse().unwrap();
                c.setpoints.push((e.t_s(), s("SetpointTick") as u8, n - 1, s(&format!("RigDisp{n}")), s(&format!("RigVel{n}")), s(&format!("RigAccel{n}"))));
            }
            _ => {}
        }
    }
    c
}

/// The guest's single CPU stalls now and then for 100 ms and more (the
/// harness's timing test sees the same); the rig watchdog rightly calls a
/// rig that silent lost. A run spoiled that way (a heartbeat or feedback
/// fault before anything was injected) is retaken, at most three times.
const ATTEMPTS: usize = 4;

fn spoiled_by_a_stall(cause: Option<&str>) -> bool {
    matches!(cause, Some("STALE_FEEDBACK" | "HEARTBEAT_LOST"))
}

#[test]
fn closed_loop_reproduces_the_simulated_cab_within_ten_percent() {
    for attempt in 1..=ATTEMPTS {
        let dir = common::tmpdir(&format!("rig-closed-loop-{attempt}"));
        let launch = write_launch(&dir, 10.0, true);
        // The emulator first: the bridge must pick it up whenever it starts.
        let emu = emulator(&launch, &dir, 30.0, &[]);
        std::thread::sleep(Duration::from_millis(500));
        let o = finish(bridge(&launch), "bridge");
        let _ = Command::new("kill").args(["-TERM", &emu.id().to_string()]).status();
        finish(emu, "emulator");
        if o.status.code().is_none_or(|c| c == 124 || c == 137) && attempt < ATTEMPTS {
            continue;
        }
        let st = json(&dir.join("status.json"));
        let rig = &st["rig"];
        if rig["state"] == "FAULT" && spoiled_by_a_stall(rig["cause"].as_str()) && attempt < ATTEMPTS {
            eprintln!("attempt {attempt}: spoiled by a guest stall ({}), retaken", rig["cause"]);
            continue;
        }
        assert!(o.status.success(), "the bridge ends cleanly after its fade-out");
        assert_eq!(rig["state"], "IDLE", "faded out and back to IDLE: {rig}");
        let states: Vec<&str> = rig["history"].as_array().unwrap().iter().map(|h| h["state"].as_str().unwrap()).collect();
        assert_eq!(states, ["RUNNING", "STOPPING", "IDLE"], "auto start, fade-out, idle");
        let live = &rig["live"];
        assert!(live["window_s"].as_f64().unwrap() > 6.0, "compared at full gain for most of the run: {live}");
        for s in live["signals"].as_array().unwrap() {
            let d = s["deviation_pct"].as_f64().unwrap();
            eprintln!("{:<24} measured {:.4} simulated {:.4} ({d:+.2} %)", s["name"], s["measured_weighted_rms"], s["simulated_weighted_rms"]);
            assert!(d.abs() < 10.0, "{}: weighted RMS off by {d:+.2} %", s["name"]);
        }
        assert!(dir.join("report/index.html").exists(), "the compare report is written at stop");
        return;
    }
}

/// Bridge first, emulator second with `flag` at 3.5 s of its time (the
/// rig is then at full gain); the capture must show FAULT with `cause`
/// and every setpoint at neutral within fault_ramp_s, inside every limit.
fn fault_case(name: &str, flag: &str, cause: u8) {
    for attempt in 1..=ATTEMPTS {
        if fault_attempt(name, flag, cause, attempt == ATTEMPTS) {
            return;
        }
        eprintln!("{name}: attempt {attempt} spoiled by a guest stall (a fault before the injection), retaken");
    }
}

/// One attempt; `false` when a guest stall faulted the rig before the injection.
fn fault_attempt(name: &str, flag: &str, cause: u8, last: bool) -> bool {
    let rig = parse_shaker("r", &std::fs::read_to_string(root().join("tests/data/shaker-vm.toml")).unwrap()).unwrap();
    let dir = common::tmpdir(&format!("rig-fault-{name}"));
    let launch = write_launch(&dir, 7.0, true);
    let cap = dir.join("capture.log");
    let dump = capture(&cap);
    let run = bridge(&launch);
    wait_for_bridge();
    let emu = emulator(&launch, &dir, 12.0, &["--fault", &format!("{flag}@3.5")]);
    let o = finish(run, "bridge");
    let _ = Command::new("kill").args(["-TERM", &emu.id().to_string()]).status();
    finish(emu, "emulator");
    stop_capture(dump);
    let c = read_capture(&cap);
    let running = c.status.iter().find(|s| s.1 == 2);
    let fault = c.status.iter().find(|s| s.1 == 4);
    // Injected at 3.5 s of the emulator's time; the bridge runs from its
    // first heartbeat (emulator time ≈ 0), so anything before +3 s is not it.
    // A stall shows as a lost heartbeat or stale feedback; when that is
    // not what was injected, the run says nothing about the flag.
    let stall_cause = |c: u8| (c == 1 || c == 3) && c != cause;
    let early = match (running, fault) {
        (Some(r), Some(f)) => f.0 < r.0 + 3.0 || stall_cause(f.2),
        _ => true,
    };
    let killed = o.status.code().is_none_or(|c| c == 124 || c == 137);
    if (early || killed) && !last {
        return false;
    }
    assert_eq!(o.status.code(), Some(4), "{name}: a run that ends in FAULT exits with 4");
    let running = running.unwrap_or_else(|| panic!("{name}: never RUNNING"));
    let fault = fault.unwrap_or_else(|| panic!("{name}: no FAULT on the bus"));
    assert!(fault.0 > running.0 + 2.0, "{name}: the fault came after the fade-in");
    assert_eq!(fault.2, cause, "{name}: BRIDGE_STATUS.RigFaultCause");
    // Limits, from what went on the wire.
    for &(t, _, i, d, v, a) in &c.setpoints {
        let l = rig.actuators[i].limits;
        assert!(d.abs() <= l.stroke_m + 1e-5, "{name}: stroke {d} at {t}");
        assert!(v.abs() <= l.max_velocity_m_s + 1e-3, "{name}: velocity {v} at {t}");
        assert!(a.abs() <= l.max_accel_m_s2 + 0.02, "{name}: acceleration {a} at {t}");
    }
    // The displacement steps agree with the sent velocities (1 ms apart, by
    // SetpointTick): the limited trajectory is consistent, not just clipped.
    for i in 0..4 {
        let sp: Vec<_> = c.setpoints.iter().filter(|s| s.2 == i).collect();
        for w in sp.windows(2) {
            if w[1].1 == w[0].1.wrapping_add(1) {
                let dv = (w[1].3 - w[0].3) / 1e-3 - w[1].4;
                assert!(dv.abs() < 0.012, "{name}: actuator {}: Δd/dt − v = {dv} at {}", i + 1, w[1].0);
            }
        }
    }
    // Neutral: every actuator's last nonzero setpoint after the fault.
    let last_moving = c.setpoints.iter().filter(|s| s.0 >= fault.0 && s.3.abs() > 0.0).map(|s| s.0).fold(fault.0, f64::max);
    let to_neutral = last_moving - fault.0;
    eprintln!("FAULT-TO-NEUTRAL {name}: {to_neutral:.3} s (cause {cause})");
    assert!(to_neutral <= rig.fault_ramp_s, "{name}: neutral after {to_neutral:.3} s > fault_ramp_s {}", rig.fault_ramp_s);
    let moving_before = c.setpoints.iter().filter(|s| s.0 < fault.0 && s.0 > fault.0 - 0.5).map(|s| s.3.abs()).fold(0.0, f64::max);
    assert!(moving_before > 1e-3, "{name}: the rig was moving before the fault ({moving_before} m)");
    let st = json(&dir.join("status.json"));
    assert!(st["rig"]["fault_to_neutral_s"].as_f64().unwrap() <= rig.fault_ramp_s);
    true
}

#[test]
fn fault_heartbeat_stop() {
    fault_case("heartbeat-stop", "heartbeat-stop", 1);
}

#[test]
fn fault_crc_corrupt() {
    fault_case("crc-corrupt", "crc-corrupt", 2);
}

#[test]
fn fault_counter_freeze() {
    fault_case("counter-freeze", "counter-freeze", 2);
}

#[test]
fn fault_drop() {
    fault_case("drop", "drop", 3);
}

#[test]
fn fault_delay() {
    // Longer than the (widened) feedback timeout of the test rig.
    fault_case("delay-200", "delay-200", 3);
}

#[test]
fn fault_nan() {
    fault_case("nan", "nan", 4);
}

#[test]
fn fault_out_of_range() {
    fault_case("out-of-range", "out-of-range", 5);
}

#[test]
fn fault_bus_off() {
    fault_case("bus-off", "bus-off", 8);
}

#[test]
#[ignore = "in the UML guest its 4 s of state changes are cut by a stale-feedback stall in most attempts (the fault tests need 1 s). The same behaviour is covered without a VM by rig::link and rig::controller unit tests, tests/rig_loop_commands.rs and tests/zenoh_mcap.rs. Run it with --ignored."]
fn commands_in_invalid_states_are_refused_and_rogue_frames_never_move_the_state() {
    for attempt in 1..=ATTEMPTS {
        if commands_attempt(attempt == ATTEMPTS) {
            return;
        }
        eprintln!("commands: attempt {attempt} spoiled by a guest stall (rig FAULT), retaken");
    }
}

fn commands_attempt(last: bool) -> bool {
    let dir = common::tmpdir("rig-commands");
    let launch = write_launch(&dir, 8.0, false);
    let cap = dir.join("capture.log");
    let dump = capture(&cap);
    let run = bridge(&launch);
    wait_for_bridge();
    let cmds = ["start@1.0", "arm@1.5", "reset@2.0", "start@2.5", "arm@3.0", "stop@4.5"];
    let mut args = Vec::new();
    for c in cmds {
        args.push("--command");
        args.push(c);
    }
    let emu = emulator(&launch, &dir, 12.0, &args);
    // Rogue frames while IDLE with a valid heartbeat (a real ARM would be
    // accepted now): ARM on a foreign ID, with a bad CRC, too short, as an
    // extended frame, and on the bridge's own ack ID.
    std::thread::sleep(Duration::from_millis(700));
    let db = Database::parse("dbc", EMBEDDED_DBC).unwrap();
    let m = db.message("RIG_COMMAND").unwrap();
    let arm = |counter: u8| {
        let mut v = vec![0.0; m.signals.len()];
        v[m.signal_index("Command").unwrap()] = 1.0;
        v[m.signal_index("CommandSeq").unwrap()] = 99.0;
        m.encode(&v, counter).0
    };
    let hex = |f: &roller_hil::can::Frame| f.payload().iter().map(|b| format!("{b:02X}")).collect::<String>();
    let good = arm(9);
    let mut bad_crc = arm(10);
    bad_crc.data[0] ^= 0x5A;
    for frame in [
        format!("142#{}", hex(&good)),
        format!("141#{}", hex(&bad_crc)),
        format!("141#{}", &hex(&arm(11))[..6]),
        format!("00000141#{}", hex(&arm(12))),
        format!("101#{}", hex(&arm(13))),
    ] {
        assert!(Command::new("cansend").args([IFACE, &frame]).status().unwrap().success(), "cansend {frame}");
    }
    let o = finish(run, "bridge");
    let _ = Command::new("kill").args(["-TERM", &emu.id().to_string()]).status();
    finish(emu, "emulator");
    stop_capture(dump);
    let c = read_capture(&cap);
    let killed = o.status.code().is_none_or(|c| c == 124 || c == 137);
    if killed && !last {
        return false;
    }
    let st = json(&dir.join("status.json"));
    if (c.status.iter().any(|s| s.1 == 4) || st["rig"]["state"] == "FAULT") && !last {
        return false;
    }
    assert!(o.status.success());
    // Only the emulator's six real commands were answered, in order.
    let got: Vec<(u8, u8, u8)> = c.acks.iter().map(|a| (a.1, a.2, a.3)).collect();
    assert_eq!(
        got,
        [(2, 1, 0), (1, 0, 1), (4, 1, 1), (2, 0, 2), (1, 1, 2), (3, 0, 3)],
        "(command, result, state): start refused in IDLE, arm ok, reset refused in ARMED, start ok, arm refused in RUNNING, stop ok"
    );
    let first_move = c.status.iter().find(|s| s.1 != 0).map(|s| s.0).unwrap();
    let arm_ack = c.acks[1].0;
    assert!(first_move >= arm_ack - 0.005, "nothing moved the state before the genuine ARM");
    let emu_st = json(&dir.join("emulator.json"));
    assert_eq!(emu_st["acks"].as_array().unwrap().len(), 6, "the emulator saw the same six acks");
    assert!(st["bus"]["rx_rejected"].as_u64().unwrap() >= 5, "the five rogue frames were counted: {}", st["bus"]);
    true
}
