//! The shaker rig with two real processes, shared by the SocketCAN
//! (`vcan_rig.rs`, in the UML guest) and the CAN-over-zenoh
//! (`zenoh_rig.rs`, on any host) tests: the bridge (`run`) and the rig
//! emulator (`rig-emulator`) on one link, judged by an independent capture
//! of the wire (candump on vcan; on zenoh, a subscriber in this process
//! that writes the tunnelled frames as candump lines). Included with
//! `#[path]` next to `mod common`.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

use roller_hil::can::candump;
use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::can::{Frame, tunnel};
use roller_hil::config::shaker::parse_shaker;
use roller_hil::rig::state::FaultCause;
use zenoh::Wait;

use super::common;

/// The link between the bridge and the emulator.
#[derive(Clone, Copy)]
pub enum Link {
    /// A SocketCAN interface.
    Vcan(&'static str),
    /// CAN over zenoh (`zenoh:can0`, rig id `t`): the bridge listens on
    /// this loopback port, the emulator and the capture connect to it.
    Zenoh(u16),
}

const ZENOH_KEY: &str = "roller/t/can/can0";

impl Link {
    fn launch_sections(&self) -> String {
        match self {
            Link::Vcan(i) => format!("[can]\ninterface = \"{i}\"\n"),
            Link::Zenoh(p) => format!(
                "[zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{p}\"]\nrig_id = \"t\"\n[can]\ninterface = \"zenoh:can0\"\n"
            ),
        }
    }

    /// The peers' real-time settings. In the single-CPU UML guest they run
    /// as ordinary processes: there SCHED_FIFO peers starve the kernel's
    /// softirq thread, which then delivers frames in late bursts (setpoints
    /// ~100 ms old, hundreds of late sets per run); on a real host they run
    /// as a rig session would.
    fn realtime(&self) -> &'static str {
        match self {
            Link::Vcan(_) => "",
            Link::Zenoh(_) => "sched_fifo_priority = 80\nmlockall = true\n",
        }
    }

    /// Starts the independent capture of the bridge's status, acks and
    /// setpoints (candump -L lines in `out`).
    pub fn capture(&self, out: &Path) -> Capturer {
        match *self {
            Link::Vcan(iface) => {
                // Not real-time: on the guest's one CPU a real-time capture
                // of 4 kHz starved the two 1 kHz peers (55 ms stalls); an
                // ordinary one reads from its 8 MiB buffer in the idle time,
                // and `-d` reports any loss.
                let f = std::fs::File::create(out).unwrap();
                let c = Command::new("candump")
                    .args(["-L", "-d", "-r", "8388608", &format!("{iface},100:7FE,120:7FC")])
                    .stdout(f)
                    .stderr(Stdio::null())
                    .spawn()
                    .expect("candump (can-utils) runs");
                std::thread::sleep(Duration::from_millis(300));
                Capturer::Candump(c)
            }
            Link::Zenoh(port) => {
                let (on, on2, out) =
                    (Arc::new(AtomicBool::new(true)), Arc::new(AtomicBool::new(false)), out.to_path_buf());
                let (run, seen) = (Arc::clone(&on), Arc::clone(&on2));
                let h = std::thread::spawn(move || {
                    let s = common::zenoh_peer(None, Some(port));
                    let sub = s
                        .declare_subscriber(ZENOH_KEY)
                        .with(zenoh::handlers::FifoChannel::new(1 << 16))
                        .wait()
                        .unwrap();
                    let mut text = String::new();
                    while run.load(Ordering::Relaxed) {
                        while let Ok(Some(sample)) = sub.try_recv() {
                            let d = SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).unwrap();
                            let _ = tunnel::decode(&sample.payload().to_bytes(), |r| {
                                if let tunnel::Record::Frame(f) = r
                                    && ((0x100..=0x101).contains(&f.id) || (0x120..=0x123).contains(&f.id))
                                {
                                    seen.store(true, Ordering::Relaxed);
                                    candump::format_line(
                                        &mut text,
                                        d.as_secs(),
                                        d.subsec_micros(),
                                        "zenoh:can0",
                                        &f,
                                        0,
                                    );
                                }
                            });
                        }
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    std::fs::write(&out, text).unwrap();
                    let _ = s.close().wait();
                });
                Capturer::Zenoh { on, seen: on2, handle: h }
            }
        }
    }

    /// A foreign node that can put raw frames on the link.
    pub fn injector(&self) -> Injector {
        match *self {
            Link::Vcan(iface) => Injector::Cansend(iface),
            Link::Zenoh(port) => Injector::Zenoh(common::zenoh_peer(None, Some(port))),
        }
    }
}

pub enum Injector {
    Cansend(&'static str),
    Zenoh(zenoh::Session),
}

impl Injector {
    pub fn send(&self, frames: &[Frame]) {
        match self {
            Injector::Cansend(iface) => {
                for f in frames {
                    let hex: String = f.payload().iter().map(|b| format!("{b:02X}")).collect();
                    let line = if f.extended { format!("{:08X}#{hex}", f.id) } else { format!("{:03X}#{hex}", f.id) };
                    assert!(
                        Command::new("cansend").args([*iface, line.as_str()]).status().unwrap().success(),
                        "cansend {line}"
                    );
                }
            }
            Injector::Zenoh(s) => {
                for f in frames {
                    let mut b = Vec::new();
                    tunnel::begin(&mut b);
                    tunnel::push_frame(&mut b, f);
                    s.put(ZENOH_KEY, b).wait().unwrap();
                }
            }
        }
    }
}

pub enum Capturer {
    Candump(Child),
    Zenoh { on: Arc<AtomicBool>, seen: Arc<AtomicBool>, handle: std::thread::JoinHandle<()> },
}

impl Capturer {
    /// Waits for the bridge's first BRIDGE_STATUS on the link.
    fn wait_for_bridge(&self, link: &Link) {
        match (self, link) {
            (Capturer::Candump(_), Link::Vcan(iface)) => {
                let s = Command::new("timeout")
                    .args(["20", "candump", "-n", "1", &format!("{iface},100:7FF")])
                    .stdout(Stdio::null())
                    .status()
                    .unwrap();
                assert!(s.success(), "the bridge never came up on {iface}");
            }
            (Capturer::Zenoh { seen, .. }, _) => {
                // A liveness bound, not a speed target (as `timeout 20 candump` above).
                let deadline = Instant::now() + Duration::from_secs(20);
                while !seen.load(Ordering::Relaxed) {
                    if Instant::now() > deadline {
                        panic!("the bridge never came up on zenoh within 20 s");
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
            _ => unreachable!(),
        }
    }

    /// Ends the capture once it has read everything: candump, an ordinary
    /// process in the guest, can be seconds behind the peers, and an
    /// interrupt would lose what still sits in its socket buffer.
    fn stop(self, out: &Path) {
        std::thread::sleep(Duration::from_millis(200));
        match self {
            Capturer::Candump(mut c) => {
                let (mut size, mut quiet, t0) = (0, 0, Instant::now());
                while quiet < 5 && t0.elapsed() < Duration::from_secs(20) {
                    std::thread::sleep(Duration::from_millis(100));
                    let now = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
                    quiet = if now == size { quiet + 1 } else { 0 };
                    size = now;
                }
                let _ = Command::new("kill").args(["-INT", &c.id().to_string()]).status();
                let _ = c.wait();
            }
            Capturer::Zenoh { on, handle, .. } => {
                on.store(false, Ordering::Relaxed);
                handle.join().unwrap();
            }
        }
    }
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A rig launch file on `link`: setpoints and status only, no recorders
/// (the guest's single CPU is the budget), the status JSON kept.
fn write_launch(link: &Link, dir: &Path, duration: f64, auto_start: bool) -> PathBuf {
    write_launch_with(link, dir, duration, auto_start, "", &root().join("tests/data/shaker-vm.toml"))
}

/// As `write_launch`, with more `[outputs]` lines and another rig file.
fn write_launch_with(link: &Link, dir: &Path, duration: f64, auto_start: bool, outputs: &str, rig: &Path) -> PathBuf {
    let p = dir.join("rig.toml");
    std::fs::write(
        &p,
        format!(
            "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nseed = 1\nduration = {duration}\n\
             [loop]\nrate_hz = 1000\noverrun_policy = \"skip\"\n{}\
             {}dbc = \"{}\"\nsend = [\"RIG_SETPOINT_1\", \"RIG_SETPOINT_2\", \"RIG_SETPOINT_3\", \"RIG_SETPOINT_4\", \"BRIDGE_STATUS\"]\n\
             [shaker_rig]\nfile = \"{}\"\nauto_start = {auto_start}\nreport = \"report\"\n\
             [outputs]\nstatus = \"status.json\"\n{outputs}",
            link.realtime(),
            link.launch_sections(),
            root().join("dbc/roller_hil.dbc").display(),
            rig.display()
        ),
    )
    .unwrap();
    p
}

/// A peer process under `timeout -s KILL`: a peer that wedges (the guest
/// has hung under this load) is killed, so the attempt ends, is reported,
/// and is retaken instead of hanging the suite.
fn bounded(limit_s: f64) -> Command {
    let mut c = Command::new("timeout");
    c.args(["-s", "KILL", &format!("{limit_s}")]).arg(env!("CARGO_BIN_EXE_roller-hil"));
    c
}

fn bridge(launch: &Path) -> Child {
    bounded(40.0)
        .args(["run", "-q", launch.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn emulator(launch: &Path, dir: &Path, duration: f64, extra: &[&str]) -> Child {
    let mut args = vec![
        "rig-emulator".to_string(),
        "-q".into(),
        launch.display().to_string(),
        "--duration".into(),
        duration.to_string(),
    ];
    args.push("--status".into());
    args.push(dir.join("emulator.json").display().to_string());
    args.extend(extra.iter().map(|s| s.to_string()));
    bounded(duration + 10.0).args(&args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap()
}

/// Whether the emulator's report shows the rig disturbed by a stall: held
/// through setpoint gaps, or dropped late sets (a jump), for more than 10
/// ticks in all; the held and dropped counts. In total, not the longest:
/// many short holds ring the cab as much as one long one (5 ms stalls
/// every 100 ms held for 180 steps, none longer than 6, floors +42 %).
fn rig_held_or_jumped(emu: &serde_json::Value) -> (bool, u64, u64) {
    let (hold, dropped) = (emu["held_steps"].as_u64().unwrap_or(0), emu["setpoint_sets_skipped"].as_u64().unwrap_or(0));
    (hold > 10 || dropped > 10, hold, dropped)
}

/// A peer's report, or null when it wrote none (killed at its bound).
fn report_if_any(p: &Path) -> serde_json::Value {
    std::fs::read_to_string(p).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or(serde_json::Value::Null)
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

fn finish(c: Child, what: &str) -> std::process::Output {
    let o = c.wait_with_output().unwrap();
    eprintln!("--- {what} ({}):\n{}", o.status, String::from_utf8_lossy(&o.stderr));
    o
}

fn stop_peer(c: Child, what: &str) {
    let _ = Command::new("kill").args(["-TERM", &c.id().to_string()]).status();
    finish(c, what);
}

/// What the capture shows, decoded with the DBC.
struct Capture {
    /// `(t_s, RigCtlState, RigFaultCause)` of each BRIDGE_STATUS.
    status: Vec<(f64, u8, u8)>,
    /// `(t_s, SetpointTick, actuator, disp, vel, accel)`.
    setpoints: Vec<(f64, u8, usize, f64, f64, f64)>,
    acks: Vec<(f64, u8, u8, u8)>,
    /// Frames candump reports it lost (`-d`): the capture is then incomplete.
    dropped: u64,
}

fn read_capture(path: &Path) -> Capture {
    let db = Database::parse("dbc", EMBEDDED_DBC).unwrap();
    // Acks count only with a valid CRC (the rogue frame the commands test
    // puts on the ack ID has none).
    let all = std::fs::read_to_string(path).unwrap();
    // `DROPCOUNT: dropped N CAN frames on 'vcan3' socket (total drops M)`
    let dropped = all
        .lines()
        .filter(|l| l.starts_with("DROPCOUNT"))
        .filter_map(|l| l.split_whitespace().nth(2)?.parse::<u64>().ok())
        .sum();
    let text: String = all.lines().filter(|l| !l.starts_with("DROPCOUNT")).map(|l| format!("{l}\n")).collect();
    let entries = candump::parse("capture", &text).unwrap();
    let mut c = Capture { status: Vec::new(), setpoints: Vec::new(), acks: Vec::new(), dropped };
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
                c.setpoints.push((
                    e.t_s(),
                    s("SetpointTick") as u8,
                    n - 1,
                    s(&format!("RigDisp{n}")),
                    s(&format!("RigVel{n}")),
                    s(&format!("RigAccel{n}")),
                ));
            }
            _ => {}
        }
    }
    c
}

/// The UML guest's single CPU stalls now and then for 100 ms and more (the
/// harness's timing test sees the same), and a shared host can too; the
/// rig watchdog rightly calls a rig that silent lost. A run spoiled that
/// way (a heartbeat or feedback fault before anything was injected) is
/// retaken, at most three times, and says so.
const ATTEMPTS: usize = 4;

fn spoiled_by_a_stall(cause: Option<&str>) -> bool {
    matches!(cause, Some("STALE_FEEDBACK" | "HEARTBEAT_LOST"))
}

fn killed(o: &std::process::Output) -> bool {
    o.status.code().is_none_or(|c| c == 124 || c == 137)
}

/// More skipped loop ticks than this in a closed-loop run make it inconclusive.
const BRIDGE_SKIPPED_TICKS_SPOIL: u64 = 200;

/// Bridge + emulator for 10 s, the emulator started first: the emulator's
/// floors, seat and the derived pitch and roll match the simulated ones
/// (weighted RMS within 10 %), and the compare report is written.
pub fn closed_loop(link: Link, name: &str) {
    // Ten seconds of a lightly damped cab that any hold or jump of the
    // setpoint makes ring: more attempts than a fault test needs.
    const ATTEMPTS: usize = 6;
    for attempt in 1..=ATTEMPTS {
        let dir = common::tmpdir(&format!("{name}-{attempt}"));
        let launch = write_launch(&link, &dir, 10.0, true);
        // The emulator first: the bridge must pick it up whenever it starts.
        let emu = emulator(&launch, &dir, 30.0, &[]);
        std::thread::sleep(Duration::from_millis(500));
        let o = finish(bridge(&launch), "bridge");
        stop_peer(emu, "emulator");
        if killed(&o) && attempt < ATTEMPTS {
            continue;
        }
        let st = json(&dir.join("status.json"));
        let rig = &st["rig"];
        if rig["state"] == "FAULT" && spoiled_by_a_stall(rig["cause"].as_str()) && attempt < ATTEMPTS {
            eprintln!("attempt {attempt}: spoiled by a stall ({}), retaken", rig["cause"]);
            continue;
        }
        // A gap in the setpoint stream holds the rig, and the lightly
        // damped cab (ζ ≈ 1 %) rings for seconds: the comparison then
        // measures the gap (tests/rig_closed_loop.rs shows it). Seen on a
        // shared host: one 67 ms stall of the bridge put the floors 40–70 %
        // over the model. A stall of the whole guest holds nobody.
        // Dropping late sets to catch up is a jump in the setpoint, as bad.
        let emu = json(&dir.join("emulator.json"));
        eprintln!(
            "attempt {attempt}: bridge skipped {} lateness p99 {} us; emulator skipped {} lateness p99 {} us, held {} steps (longest {}), dropped {} sets",
            st["skipped_ticks"],
            st["lateness_us"]["p99"],
            emu["skipped_ticks"],
            emu["lateness_us"]["p99"],
            emu["held_steps"],
            emu["longest_hold_steps"],
            emu["setpoint_sets_skipped"]
        );
        let (disturbed, hold, dropped) = rig_held_or_jumped(&emu);
        if disturbed && attempt < ATTEMPTS {
            eprintln!(
                "attempt {attempt}: spoiled by a stall (the rig held for {hold} ticks and dropped {dropped} late sets; bridge gaps {}), retaken",
                rig["live"]["setpoint_gaps"]
            );
            continue;
        }
        // The bridge's own loop skipping ticks (Skip policy) puts the model
        // behind the rig's clock; the comparison then pairs samples of
        // different instants. Seen in the UML guest: 430 skipped ticks in
        // 12 s (compute p99 0.95 ms) put the floors +6..+13 % off while
        // seat, pitch and roll stayed within 1.2 %; clean runs skip 45-91.
        let skipped = st["skipped_ticks"].as_u64().unwrap_or(0);
        if skipped > BRIDGE_SKIPPED_TICKS_SPOIL && attempt < ATTEMPTS {
            eprintln!("attempt {attempt}: spoiled by a stall (the bridge loop skipped {skipped} ticks), retaken");
            continue;
        }
        assert!(o.status.success(), "the bridge ends cleanly after its fade-out");
        assert_eq!(rig["state"], "IDLE", "faded out and back to IDLE: {rig}");
        let mut states: Vec<&str> =
            rig["history"].as_array().unwrap().iter().map(|h| h["state"].as_str().unwrap()).collect();
        // IDLE first when the first heartbeat came after the first tick
        // (a zenoh peer connects within a retry period).
        if states.first() == Some(&"IDLE") {
            states.remove(0);
        }
        assert_eq!(states, ["RUNNING", "STOPPING", "IDLE"], "auto start, fade-out, idle");
        let live = &rig["live"];
        assert!(live["window_s"].as_f64().unwrap() > 6.0, "compared at full gain for most of the run: {live}");
        for s in live["signals"].as_array().unwrap() {
            let d = s["deviation_pct"].as_f64().unwrap();
            eprintln!(
                "CLOSED-LOOP {:<24} measured {:.4} simulated {:.4} ({d:+.2} %)",
                s["name"], s["measured_weighted_rms"], s["simulated_weighted_rms"]
            );
            assert!(d.abs() < 10.0, "{}: weighted RMS off by {d:+.2} %", s["name"]);
        }
        assert!(dir.join("report/index.html").exists(), "the compare report is written at stop");
        return;
    }
}

/// Bridge first, emulator second with `flag` at 3.5 s of its time (the
/// rig is then at full gain); the capture must show FAULT with `cause`
/// and every setpoint at neutral within fault_ramp_s, inside every limit.
pub fn fault_case(link: Link, name: &str, flag: &str, cause: u8) {
    for attempt in 1..=ATTEMPTS {
        if fault_attempt(link, name, flag, cause, attempt == ATTEMPTS) {
            return;
        }
        eprintln!("{name}: attempt {attempt} spoiled by a stall (a fault before the injection), retaken");
    }
}

/// One attempt; `false` when a stall faulted the rig before the injection.
fn fault_attempt(link: Link, name: &str, flag: &str, cause: u8, last: bool) -> bool {
    let rig = parse_shaker("r", &std::fs::read_to_string(root().join("tests/data/shaker-vm.toml")).unwrap()).unwrap();
    let dir = common::tmpdir(&format!("rig-fault-{name}"));
    let launch = write_launch(&link, &dir, 7.0, true);
    let cap = dir.join("capture.log");
    let dump = link.capture(&cap);
    let run = bridge(&launch);
    dump.wait_for_bridge(&link);
    let emu = emulator(&launch, &dir, 12.0, &["--fault", &format!("{flag}@3.5")]);
    let o = finish(run, "bridge");
    stop_peer(emu, "emulator");
    dump.stop(&cap);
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
    // A wrong cause is evidence only from a clean run. CI once had an
    // emulator 185 ticks late (compute up to 20 ms) whose jerked cab
    // saturated a floor sensor before the injection; that run says
    // nothing about the flag.
    // (No report: the emulator was killed, which is no evidence either.)
    let emu = report_if_any(&dir.join("emulator.json"));
    let stalled = emu.is_null()
        || emu["stalls_over_10ms"].as_array().is_some_and(|s| !s.is_empty())
        || rig_held_or_jumped(&emu).0;
    let wrong_cause_in_a_stall = fault.is_some_and(|f| f.2 != cause) && stalled;
    if (early || wrong_cause_in_a_stall || killed(&o)) && !last {
        if wrong_cause_in_a_stall {
            eprintln!(
                "{name}: cause {} in a stalled run ({}), inconclusive",
                fault.map_or(0, |f| f.2),
                emu["stalls_over_10ms"]
            );
        }
        return false;
    }
    if c.dropped > 0 {
        eprintln!("{name}: the capture lost {} frames", c.dropped);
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
    let last_moving =
        c.setpoints.iter().filter(|s| s.0 >= fault.0 && s.3.abs() > 0.0).map(|s| s.0).fold(fault.0, f64::max);
    let to_neutral = last_moving - fault.0;
    eprintln!("FAULT-TO-NEUTRAL {name}: {to_neutral:.3} s (cause {cause})");
    let st = json(&dir.join("status.json"));
    // The ramp is paced in loop ticks (a late loop never steps a setpoint
    // further than the limits allow in one tick), so a loop that overran
    // during the ramp stretched it on the wire: seen under a loaded host,
    // 0.578 s. Such a run is retaken; the last attempt still asserts.
    let ramp_overruns = overruns_between(&st, st["rig"]["fault_tick"].as_u64().unwrap_or(0), rig.fault_ramp_s);
    if to_neutral > rig.fault_ramp_s && ramp_overruns > 0 && !last {
        eprintln!("{name}: the loop overran {ramp_overruns} times during the ramp, which stretched it: inconclusive");
        return false;
    }
    assert!(
        to_neutral <= rig.fault_ramp_s,
        "{name}: neutral after {to_neutral:.3} s > fault_ramp_s {}",
        rig.fault_ramp_s
    );
    let moving_before =
        c.setpoints.iter().filter(|s| s.0 < fault.0 && s.0 > fault.0 - 0.5).map(|s| s.3.abs()).fold(0.0, f64::max);
    assert!(moving_before > 1e-3, "{name}: the rig was moving before the fault ({moving_before} m)");
    assert!(st["rig"]["fault_to_neutral_s"].as_f64().unwrap() <= rig.fault_ramp_s);
    true
}

/// Loop overruns from the last status at or before `from_tick` to the
/// first one `span_s` (plus a second's status period) later.
fn overruns_between(st: &serde_json::Value, from_tick: u64, span_s: f64) -> u64 {
    let rate = st["rate_hz"].as_f64().unwrap_or(1000.0);
    let to_tick = from_tick + (span_s * rate) as u64;
    let h: Vec<(u64, u64)> = st["status_history"].as_array().map_or(Vec::new(), |a| {
        a.iter().map(|s| (s["ticks"].as_u64().unwrap_or(0), s["overruns"].as_u64().unwrap_or(0))).collect()
    });
    let before = h.iter().rev().find(|s| s.0 <= from_tick).map_or(0, |s| s.1);
    let after = h.iter().find(|s| s.0 >= to_tick).or(h.last()).map_or(before, |s| s.1);
    after.saturating_sub(before)
}

/// The emulator sends start (refused in IDLE), arm, reset (refused in
/// ARMED), start, arm (refused in RUNNING) and stop; before the genuine
/// ARM, five rogue ARMs (a foreign ID, a bad CRC, too short, an extended
/// copy, one on the bridge's own ack ID) must not move the state.
pub fn commands(link: Link) {
    // More exposure to guest stalls than a fault test (ARMED at 1.5 s to
    // IDLE at 2.8 s), so more attempts for the same odds.
    const COMMAND_ATTEMPTS: usize = 2 * ATTEMPTS;
    for attempt in 1..=COMMAND_ATTEMPTS {
        if commands_attempt(link, attempt == COMMAND_ATTEMPTS) {
            return;
        }
        eprintln!(
            "commands: attempt {attempt} inconclusive (a stall faulted the rig, or the capture lost frames), retaken"
        );
    }
}

fn commands_attempt(link: Link, last: bool) -> bool {
    let dir = common::tmpdir("rig-commands");
    // The test rig with 0.5 s fades: the guest stalls often enough that a
    // shorter exposure (ARMED at 1.5 s to IDLE at 2.8 s) matters.
    let rig = dir.join("shaker.toml");
    let text = std::fs::read_to_string(root().join("tests/data/shaker-vm.toml")).unwrap();
    assert!(text.contains("fade_s = 2.0"));
    std::fs::write(&rig, text.replace("fade_s = 2.0", "fade_s = 0.5")).unwrap();
    // Long enough for an emulator that takes seconds to start in a busy
    // guest (one took 4 s, and the 6 s run ended mid-sequence).
    let launch = write_launch_with(&link, &dir, 12.0, false, "", &rig);
    let cap = dir.join("capture.log");
    let dump = link.capture(&cap);
    let run = bridge(&launch);
    dump.wait_for_bridge(&link);
    let injector = link.injector();
    let cmds = ["start@1.0", "arm@1.5", "reset@1.7", "start@1.9", "arm@2.1", "stop@2.3"];
    let mut args = Vec::new();
    for c in cmds {
        args.push("--command");
        args.push(c);
    }
    let emu = emulator(&launch, &dir, 9.0, &args);
    // Rogue frames while IDLE with a valid heartbeat (a real ARM would be
    // accepted now).
    std::thread::sleep(Duration::from_millis(700));
    let db = Database::parse("dbc", EMBEDDED_DBC).unwrap();
    let m = db.message("RIG_COMMAND").unwrap();
    let arm = |counter: u8| {
        let mut v = vec![0.0; m.signals.len()];
        v[m.signal_index("Command").unwrap()] = 1.0;
        v[m.signal_index("CommandSeq").unwrap()] = 99.0;
        m.encode(&v, counter).0
    };
    let foreign = Frame { id: 0x142, ..arm(9) };
    let mut bad_crc = arm(10);
    bad_crc.data[0] ^= 0x5A;
    let mut short = arm(11);
    short.len = 3;
    let extended = Frame { extended: true, ..arm(12) };
    let on_ack_id = Frame { id: 0x101, ..arm(13) };
    injector.send(&[foreign, bad_crc, short, extended, on_ack_id]);
    drop(injector);
    let o = finish(run, "bridge");
    stop_peer(emu, "emulator");
    dump.stop(&cap);
    let c = read_capture(&cap);
    if (killed(&o) || c.dropped > 0) && !last {
        eprintln!("commands: peers killed ({}) or capture lost {} frames: inconclusive", killed(&o), c.dropped);
        return false;
    }
    let st = json(&dir.join("status.json"));
    if (c.status.iter().any(|s| s.1 == 4) || st["rig"]["state"] == "FAULT") && !last {
        return false;
    }
    // A stall long enough to make the heartbeat or feedback stale refuses
    // the ARM as "rig not ready" (result 2), and the sequence no longer
    // meets the states it was written for.
    if c.acks.iter().any(|a| a.2 == 2) && !last {
        eprintln!("commands: a command was refused as rig not ready (a stall): inconclusive");
        return false;
    }
    // The guest's kernel drops a frame now and then under this load (the
    // capture loses hundreds): a rogue frame the bridge never received
    // says nothing. Over zenoh nothing is lost, and the count must hold.
    let rejected = st["bus"]["rx_rejected"].as_u64().unwrap_or(0);
    if rejected < 5 && matches!(link, Link::Vcan(_)) && !last {
        eprintln!("commands: the bridge received only {rejected} of the 5 rogue frames: inconclusive");
        return false;
    }
    // An emulator that overran its bound under load was killed before
    // writing its report.
    let emu_st = report_if_any(&dir.join("emulator.json"));
    if emu_st.is_null() && !last {
        eprintln!("commands: the emulator wrote no report (killed at its bound): inconclusive");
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
    assert_eq!(emu_st["acks"].as_array().unwrap().len(), 6, "the emulator saw the same six acks");
    assert!(st["bus"]["rx_rejected"].as_u64().unwrap() >= 5, "the five rogue frames were counted: {}", st["bus"]);
    true
}

/// A recorded rig session (the emulator faults it with `flag` at 2.5 s),
/// replayed without a bus or pacing from its MCAP: the rig's state, every
/// setpoint sent, the measured and derived channels and the input log are
/// byte-identical. The replay takes the recording's slots and loop health,
/// which only a paced run has.
pub fn replay_reproduces_the_session(link: Link, flag: &str) {
    for attempt in 1..=ATTEMPTS {
        let dir = common::tmpdir(&format!("rig-replay-{attempt}"));
        let launch =
            write_launch_with(&link, &dir, 4.0, true, "mcap = \"a.mcap\"\n", &root().join("tests/data/shaker-vm.toml"));
        let run = bridge(&launch);
        let emu = emulator(&launch, &dir, 8.0, &["--fault", &format!("{flag}@2.5")]);
        let o = finish(run, "bridge");
        stop_peer(emu, "emulator");
        let st = json(&dir.join("status.json"));
        if (killed(&o) || spoiled_by_a_stall(st["rig"]["cause"].as_str())) && attempt < ATTEMPTS {
            eprintln!("replay: attempt {attempt} spoiled by a stall, retaken");
            continue;
        }
        assert_eq!(o.status.code(), Some(4), "the recorded session ends in FAULT");
        let b = common::bin()
            .args(["run", "-q", launch.to_str().unwrap(), "--can-interface", "null", "--fast"])
            .arg("--inputs")
            .arg(dir.join("a.mcap"))
            .arg("--record")
            .arg(dir.join("b.mcap"))
            .output()
            .unwrap();
        assert_eq!(b.status.code(), Some(4), "the replay ends in FAULT too: {}", String::from_utf8_lossy(&b.stderr));
        let (a, b) = (common::topic_payloads(&dir.join("a.mcap")), common::topic_payloads(&dir.join("b.mcap")));
        let mut compared = 0;
        for topic in a.keys().filter(|t| {
            ["/rig/", "/loop/inputs", "/loop/schedule", "/seat", "/cab", "/measured", "/ingest", "/compare"]
                .iter()
                .any(|p| t.starts_with(p))
        }) {
            assert_eq!(a[topic].len(), b.get(topic).map_or(0, Vec::len), "{topic}: message count");
            assert!(a[topic] == b[topic], "{topic}: payloads differ");
            compared += a[topic].len();
        }
        // The setpoint frames as sent (BRIDGE_STATUS carries lateness, so it differs).
        let setpoints = |m: &std::collections::BTreeMap<String, Vec<Vec<u8>>>| -> Vec<Vec<u8>> {
            m["/can/tx"]
                .iter()
                .filter(|p| {
                    serde_json::from_slice::<serde_json::Value>(p).unwrap()["id"]
                        .as_u64()
                        .is_some_and(|id| (0x120..=0x123).contains(&id))
                })
                .cloned()
                .collect()
        };
        let (sa, sb) = (setpoints(&a), setpoints(&b));
        assert!(
            sa.len() > 10_000 && sa == sb,
            "setpoint frames: {} recorded, {} replayed, equal {}",
            sa.len(),
            sb.len(),
            sa == sb
        );
        assert!(a["/loop/inputs"].len() > 5_000, "the rig's frames were logged: {}", a["/loop/inputs"].len());
        eprintln!("REPLAY {flag}: {compared} messages and {} setpoint frames identical", sa.len());
        return;
    }
}

/// The watchdog keys `tests/data/shaker-vm.toml` widens for the guest,
/// with its values; every other line of a shipped rig file stays.
pub const VM_WATCHDOGS: [(&str, &str); 3] =
    [("heartbeat_timeout_s", "0.3"), ("feedback_timeout_s", "0.12"), ("max_consecutive_overruns", "200")];

/// The shipped rig file `shipped` with the guest's watchdogs
/// ([`VM_WATCHDOGS`]), as `tests/data/shaker-vm.toml` is of
/// `rig/shaker-4post.toml`: text, so that nothing else can change.
pub fn vm_rig_text(shipped: &Path) -> String {
    let text = std::fs::read_to_string(shipped).unwrap();
    let mut out = String::with_capacity(text.len());
    let mut found = [0; VM_WATCHDOGS.len()];
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        match VM_WATCHDOGS.iter().position(|(k, _)| *k == key) {
            Some(i) => {
                found[i] += 1;
                out.push_str(&format!("{key} = {}\n", VM_WATCHDOGS[i].1));
            }
            None => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    assert_eq!(found, [1; VM_WATCHDOGS.len()], "{}: each watchdog key once", shipped.display());
    out
}

/// Drive-file iteration on the servo-hydraulic rig: the emulator first,
/// then `drive identify` (20 s of noise, 2.048 s segments) and three
/// updates of `drive iterate` on a 4 s travel target (floors only). Light
/// enough for the one-vCPU guest, where the emulator misses a third of its
/// frames and the coarse FRF smears the cab's modes: the workflow must
/// finish without a fault and the worst channel's error fall to at most
/// `fall` × its first value (measured here: 91 % -> 47 %).
///
/// The rig is the shipped hydraulic file with the guest's watchdogs
/// ([`vm_rig_text`]): with the shipped 10 overruns in a row, one 10 ms
/// stall of the guest beside a busy core faulted `identify` in CI. A step
/// that a stall still spoils (killed at its limit, or a transient fault:
/// the link's or the host's timing) is retaken once, and says so.
pub fn drive_iteration(link: Link, name: &str, fall: f64) {
    let dir = common::tmpdir(name);
    let rig = dir.join("shaker-hydraulic-vm.toml");
    std::fs::write(&rig, vm_rig_text(&root().join("rig/shaker-4post-hydraulic.toml"))).unwrap();
    let launch = write_launch_with(&link, &dir, 10.0, true, "", &rig);
    let emu = emulator(&launch, &dir, 200.0, &[]);
    let (l, frf) = (launch.display().to_string(), dir.join("frf.json").display().to_string());
    let identify = ["drive", "identify", &l, "--duration", "20", "--segment", "2.048", "--out", &frf, "-q"];
    let o = play_retaken(&identify, "identify", 60.0, |_| None);
    assert!(o.status.success(), "identify");
    let sim = dir.join("sim.csv").display().to_string();
    let simulate = ["simulate", "--scenario", "travel", "--duration", "4", "--out", &sim];
    assert!(play_retaken(&simulate, "simulate", 30.0, |_| None).status.success());
    let target = dir.join("target.csv");
    common::floors_only(std::path::Path::new(&sim), &target);
    let (out, t) = (dir.join("iter").display().to_string(), target.display().to_string());
    // No replays of lossy plays: here every play loses that many (the
    // replays took the iteration past its time limit beside a busy core).
    let iterate = [
        "drive",
        "iterate",
        &l,
        "--frf",
        &frf,
        "--target",
        &t,
        "--iterations",
        "3",
        "--tolerance",
        "3",
        "--replays",
        "0",
        "--out",
        &out,
    ];
    let summary = dir.join("iter/report/summary.json");
    let stopped_by_a_stall = |_: &std::process::Output| {
        let s = std::fs::read_to_string(&summary).ok()?;
        transient_fault_in(serde_json::from_str::<serde_json::Value>(&s).ok()?["stopped"].as_str()?)
    };
    let o = play_retaken(&iterate, "iterate", 90.0, stopped_by_a_stall);
    stop_peer(emu, "emulator");
    let s = json(&summary);
    let worst: Vec<f64> = s["iterations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["rms_error_pct"].as_array().unwrap().iter().map(|e| e.as_f64().unwrap()).fold(0.0, f64::max))
        .collect();
    eprintln!("DRIVE-ITERATION worst channel per iteration {worst:?} %");
    // 0: converged, 1: not converged; 4 (stopped) is a failure here.
    assert!(matches!(o.status.code(), Some(0 | 1)) && s["stopped"].is_null(), "{s:#}");
    assert!(worst.len() == 1 || worst[worst.len() - 1] <= fall * worst[0], "the error falls: {worst:?}");
}

/// The transient rig fault (the link's or the host's timing,
/// `FaultCause::is_transient`) that `text` names.
fn transient_fault_in(text: &str) -> Option<String> {
    FaultCause::ALL
        .iter()
        .filter(|c| c.is_transient())
        .map(|c| c.name())
        .find(|n| text.contains(&format!("({n})")))
        .map(str::to_string)
}

/// `roller-hil args` within `limit_s`, retaken once if a stall spoiled it:
/// killed at its limit, a transient fault on its stderr, or what
/// `spoiled` finds in its outputs.
fn play_retaken(
    args: &[&str],
    what: &str,
    limit_s: f64,
    spoiled: impl Fn(&std::process::Output) -> Option<String>,
) -> std::process::Output {
    let mut take = 1;
    loop {
        let o = bounded(limit_s).args(args).stdout(Stdio::null()).stderr(Stdio::piped()).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        eprintln!("--- {what} ({}):\n{err}", o.status);
        let stall = if killed(&o) { Some("killed at its time limit".to_string()) } else { transient_fault_in(&err) };
        match stall.or_else(|| spoiled(&o)) {
            Some(why) if take == 1 => eprintln!("{what}: spoiled by a stall ({why}), retaken"),
            _ => return o,
        }
        take += 1;
    }
}
