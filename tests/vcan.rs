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
use std::time::{Duration, Instant};

use roller_hil::can::candump;
use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::can::e2e;
use roller_hil::record::Record;

const ONE_KHZ: [&str; 5] =
    ["SEAT_ACCEL", "CAB_ANGULAR_ACCEL", "CAB_FLOOR_ACCEL_A", "CAB_FLOOR_ACCEL_B", "ALL_OUTPUTS_FD"];

fn db() -> Database {
    Database::parse("dbc", EMBEDDED_DBC).unwrap()
}

/// How the bridge under test runs.
struct Bridge<'a> {
    iface: &'a str,
    /// Seconds; the functional tests stop it with SIGINT long before.
    duration: f64,
    send: &'a [&'a str],
    /// `catch-up` and SCHED_FIFO 80 with mlockall, as on a rig PC; or
    /// `skip` and ordinary scheduling, for tests of what the bridge does
    /// rather than when: in a guest slowed by its host, a real-time loop
    /// catching up starves every other thread on the one vCPU (CI, stop
    /// 32: RX saw none of the injected frames, TX sent only the 8192
    /// queued frames, at the end).
    realtime: bool,
    csv: bool,
}

impl Bridge<'_> {
    fn write_launch(&self, dir: &Path) -> PathBuf {
        let p = dir.join("launch.toml");
        let send: Vec<String> = self.send.iter().map(|s| format!("\"{s}\"")).collect();
        let rt = if self.realtime {
            "overrun_policy = \"catch-up\"\nsched_fifo_priority = 80\nmlockall = true\n"
        } else {
            "overrun_policy = \"skip\"\n"
        };
        let csv = if self.csv { "csv = \"run.csv\"\n" } else { "" };
        std::fs::write(
            &p,
            format!(
                "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nseed = 3\nduration = {}\n\
                 [loop]\nrate_hz = 1000\n{rt}[can]\ninterface = \"{}\"\nsend = [{}]\n\
                 [outputs]\n{csv}status = \"status.json\"\n",
                self.duration,
                self.iface,
                send.join(", ")
            ),
        )
        .unwrap();
        p
    }

    fn spawn(&self, dir: &Path) -> Child {
        common::bin()
            .args(["run", "-q", self.write_launch(dir).to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }
}

/// How long any one step may take in the guest before the test fails: a
/// liveness bound against a hang, not a speed target. The guest can stall
/// for a second at a time when its host is busy.
const STEP_LIMIT: Duration = Duration::from_secs(60);

/// An identifier no message of the DBC uses: the capture's markers.
const MARK_ID: u32 = 0x7F0;

/// A candump capture into a file, live before it is used and drained before
/// it is stopped: a marker frame sent with cansend must come back through
/// it at each end. In the one-vCPU guest candump can start, and read, seconds
/// behind a busy bridge; a fixed 300 ms start and 200 ms drain lost whole
/// captures (CI, stop 32: 0 frames/s with no drop reported).
struct Capture {
    child: Child,
    path: PathBuf,
    iface: String,
}

impl Capture {
    fn start(iface: &str, path: &Path) -> Self {
        let f = std::fs::File::create(path).unwrap();
        // Real-time below the bridge's loop and TX thread. 32 MiB of socket
        // buffer (the guest allows 64) holds all of a 5 s run even if the
        // capture cannot read until the end; `-d` reports any loss.
        let child = Command::new("chrt")
            .args(["-f", "70", "candump", "-L", "-d", "-r", "33554432", iface])
            .stdout(f)
            .stderr(Stdio::null())
            .spawn()
            .expect("candump (can-utils) runs");
        let c = Capture { child, path: path.to_path_buf(), iface: iface.to_string() };
        c.marker(0x01);
        c
    }

    /// Sends the marker with `tag` (again every 0.5 s: the first may come
    /// before candump has bound) until the capture holds it.
    fn marker(&self, tag: u8) {
        let want = format!(" {MARK_ID:03X}#{tag:02X}\n");
        let t0 = Instant::now();
        let mut sent: Option<Instant> = None;
        loop {
            if sent.is_none_or(|t| t.elapsed() > Duration::from_millis(500)) {
                cansend(&self.iface, &format!("{MARK_ID:03X}#{tag:02X}"));
                sent = Some(Instant::now());
            }
            if self.text().contains(&want) {
                return;
            }
            assert!(t0.elapsed() < STEP_LIMIT, "candump on {} never showed marker {tag:02X}", self.iface);
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn text(&self) -> String {
        std::fs::read_to_string(&self.path).unwrap()
    }

    /// The frames of `id` captured so far.
    fn count(&self, id: u32) -> usize {
        let tag = format!(" {id:03X}#");
        self.text().lines().filter(|l| l.contains(&tag)).count()
    }

    /// Stops once everything sent before now is in the file; the text.
    fn finish(mut self) -> String {
        self.marker(0xFF);
        let _ = Command::new("kill").args(["-INT", &self.child.id().to_string()]).status();
        let _ = self.child.wait();
        self.text()
    }
}

/// BRIDGE_STATUS as an independent peer sees it: candump's lines, decoded,
/// one message's signal values at a time.
struct StatusWatch {
    child: Child,
    rx: std::sync::mpsc::Receiver<Vec<f64>>,
    msg: roller_hil::can::dbc::MessageDef,
}

impl StatusWatch {
    fn start(iface: &str) -> Self {
        let msg = db().message("BRIDGE_STATUS").unwrap().clone();
        let mut child = Command::new("candump")
            .args(["-L", &format!("{iface},{:03X}:7FF", msg.id)])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("candump (can-utils) runs");
        let out = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let m = msg.clone();
        std::thread::spawn(move || {
            for line in std::io::BufRead::lines(std::io::BufReader::new(out)).map_while(Result::ok) {
                let Ok(e) = candump::parse_line(&line) else { continue };
                let mut v = vec![0.0; m.signals.len()];
                m.decode(e.frame.payload(), &mut v);
                if tx.send(v).is_err() {
                    return;
                }
            }
        });
        StatusWatch { child, rx, msg }
    }

    /// The next status frame's values.
    fn next(&self) -> Vec<f64> {
        self.rx.recv_timeout(STEP_LIMIT).expect("a BRIDGE_STATUS frame within the step limit")
    }

    /// Status frames until one has `signal` ≥ `at_least`.
    fn until(&self, signal: &str, at_least: f64) {
        let k = self.msg.signal_index(signal).unwrap();
        while self.next()[k] < at_least {}
    }
}

impl Drop for StatusWatch {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Stops a bridge as Ctrl-C would; its output.
fn interrupt(child: Child) -> std::process::Output {
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    child.wait_with_output().unwrap()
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
    let send: Vec<&str> = ONE_KHZ.iter().copied().chain(["BRIDGE_STATUS"]).collect();
    let bridge = Bridge { iface: "vcan0", duration: 5.0, send: &send, realtime: true, csv: true };
    let launch = bridge.write_launch(&dir);
    let cap = dir.join("cap.log");
    // The capture runs on the VM's single CPU next to the bridge. If the
    // capture itself reports dropped frames, or the whole VM froze for more
    // than 20 ms (the bridge's own lateness record shows it) and the rate is
    // off, the measurement failed, not the bridge, and it is taken again (at
    // most eight times, two seconds apart: a busy host slows the guest in
    // spells); the assertions below hold for the last one.
    let mut text = String::new();
    for attempt in 1..=8 {
        let dump = Capture::start("vcan0", &cap);
        let o = run(&launch);
        text = dump.finish();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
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
        std::thread::sleep(Duration::from_secs(2));
    }
    assert_eq!(capture_drops(&text), 0, "candump kept dropping frames in eight attempts");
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

fn cansend(iface: &str, frame: &str) {
    let s = Command::new("cansend").args([iface, frame]).status().expect("cansend runs");
    assert!(s.success(), "cansend {frame}");
}

fn hex(f: &roller_hil::can::Frame) -> String {
    f.payload().iter().map(|b| format!("{b:02X}")).collect()
}

/// A bridge with only BRIDGE_STATUS on the bus (10 Hz), stopped by the test.
const FUNCTIONAL: f64 = 90.0;

#[test]
fn bad_frames_are_counted_and_never_applied() {
    let dir = common::tmpdir("vcan-reject");
    let bridge = Bridge { iface: "vcan1", duration: FUNCTIONAL, send: &["BRIDGE_STATUS"], realtime: false, csv: false };
    let child = bridge.spawn(&dir);
    let watch = StatusWatch::start("vcan1");
    watch.next();
    let d = db();
    let hb = d.message("RIG_HEARTBEAT").unwrap().clone();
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
    // One more good frame: the stream goes on.
    cansend("vcan1", &format!("140#{}", hex(&beat(4, 1.0))));
    // Unknown ID, last: once the bus reports four rejections, the RX
    // thread has queued every accepted frame before it, and the bridge has
    // reported the rejections on the bus.
    cansend("vcan1", "7AA#0011223344556677");
    watch.until("RxRejected", 4.0);
    // Eleven status frames more (10 Hz): the loop has applied the queued
    // frames, and written a status record (1 Hz) since.
    for _ in 0..11 {
        watch.next();
    }
    let o = interrupt(child);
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
    // And in its status history.
    let history = st["status_history"].as_array().unwrap();
    assert!(history.iter().any(|s| s["rx_rejected"] == 4), "status history: {:?}", history.last());
}

/// Waits until the thread `name` of process `pid` has been switched in
/// `switches` more times: it has run again since the call.
fn wait_until_thread_ran(pid: u32, name: &str, switches: u64) {
    let tasks = PathBuf::from(format!("/proc/{pid}/task"));
    let tid = std::fs::read_dir(&tasks)
        .unwrap()
        .filter_map(Result::ok)
        .find(|t| std::fs::read_to_string(t.path().join("comm")).is_ok_and(|c| c.trim() == name))
        .unwrap_or_else(|| panic!("no thread {name} in process {pid}"))
        .path();
    let count = || {
        let st = std::fs::read_to_string(tid.join("status")).unwrap();
        st.lines()
            .filter(|l| l.contains("ctxt_switches:"))
            .filter_map(|l| l.split_whitespace().last()?.parse::<u64>().ok())
            .sum::<u64>()
    };
    let (from, t0) = (count(), Instant::now());
    while count() < from + switches {
        assert!(t0.elapsed() < STEP_LIMIT, "{name} never ran again");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn interface_down_mid_run_is_survived() {
    let dir = common::tmpdir("vcan-down");
    let send = ["SEAT_ACCEL", "BRIDGE_STATUS"];
    let bridge = Bridge { iface: "vcan2", duration: FUNCTIONAL, send: &send, realtime: false, csv: false };
    let child = bridge.spawn(&dir);
    StatusWatch::start("vcan2").next();
    assert!(Command::new("ip").args(["link", "set", "vcan2", "down"]).status().unwrap().success());
    // The TX thread wakes for every tick's frames: once it has run a few
    // times, it has tried to send on the downed link.
    wait_until_thread_ran(child.id(), "can-tx", 20);
    assert!(Command::new("ip").args(["link", "set", "vcan2", "up"]).status().unwrap().success());
    let cap = Capture::start("vcan2", &dir.join("after.log"));
    let t0 = Instant::now();
    while cap.count(0x110) < 200 {
        assert!(t0.elapsed() < STEP_LIMIT, "sending never resumed after the link came back");
        std::thread::sleep(Duration::from_millis(50));
    }
    let text = cap.finish();
    let o = interrupt(child);
    assert!(o.status.success(), "the run survives: {}", String::from_utf8_lossy(&o.stderr));
    let st = status(&dir);
    assert_eq!(st["state"], "FINISHED");
    assert!(st["bus"]["tx_down"].as_u64().unwrap() > 0, "the outage was seen: {}", st["bus"]);
    let text: String = text.lines().filter(|l| !l.starts_with("DROPCOUNT")).map(|l| format!("{l}\n")).collect();
    let after = candump::parse("after.log", &text).unwrap();
    assert!(after.iter().filter(|e| e.frame.id == 0x110).count() >= 200, "the capture holds the resumed stream");
}
