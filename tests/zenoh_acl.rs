//! A lab network: a zenoh router with mutual TLS (over QUIC) and access
//! control between the bridge and its clients, all in client mode. The router is a
//! router-mode zenoh session in this process, opened from the shipped
//! `launch/lab-router.json5` (only its listen endpoint and certificate
//! paths are replaced), so the file users run under `zenohd` is the one
//! tested. Certificates come from `roller-hil lab-certs`; the bridge and the
//! rig emulator run from the shipped `launch/lab-bridge.toml` and
//! `launch/lab-rig.toml`.
//!
//! The matrix: no certificate cannot connect; a viewer, another rig's
//! bridge and the rig controller cannot command the rig; an operator can;
//! a second bridge cannot publish, declare or answer over the first; every
//! authenticated client may watch.
#![allow(clippy::unwrap_used)] // tests fail loudly by design

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use zenoh::Wait;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn port() -> u16 {
    20_000 + (std::process::id() % 2_000) as u16 * 4
}

fn quoted(p: &Path) -> String {
    serde_json::to_string(&p.display().to_string()).unwrap()
}

fn make_certs(dir: &Path) {
    let st = common::bin()
        .args(["lab-certs", dir.to_str().unwrap(), "--router-host", "127.0.0.1", "--router-host", "localhost"])
        .args(["--rig", "rig1", "--rig", "rig2", "--operator", "alice", "--viewer", "carol"])
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "lab-certs failed");
}

/// The shipped router configuration on a loopback port with these certificates.
fn router(certs: &Path, port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::from_file(root().join("launch/lab-router.json5")).unwrap();
    c.insert_json5("listen/endpoints", &format!("[\"quic/127.0.0.1:{port}\"]")).unwrap();
    for (key, file) in
        [("root_ca_certificate", "ca.pem"), ("listen_certificate", "router.pem"), ("listen_private_key", "router.key")]
    {
        c.insert_json5(&format!("transport/link/tls/{key}"), &quoted(&certs.join(file))).unwrap();
    }
    zenoh::open(c).wait().unwrap()
}

/// A client of the router, presenting `cn`'s certificate (or none).
fn client(certs: &Path, port: u16, cn: Option<&str>) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"")?;
    c.insert_json5("scouting/multicast/enabled", "false")?;
    c.insert_json5("connect/endpoints", &format!("[\"quic/127.0.0.1:{port}\"]"))?;
    c.insert_json5("transport/link/tls/root_ca_certificate", &quoted(&certs.join("ca.pem")))?;
    if let Some(cn) = cn {
        c.insert_json5("transport/link/tls/enable_mtls", "true")?;
        c.insert_json5("transport/link/tls/connect_certificate", &quoted(&certs.join(format!("{cn}.pem"))))?;
        c.insert_json5("transport/link/tls/connect_private_key", &quoted(&certs.join(format!("{cn}.key"))))?;
    }
    zenoh::open(c).wait()
}

/// A shipped lab launch file, pointed at the loopback router, `certs` and
/// `dir`'s outputs; `cn` replaces the certificate it names.
fn launch_copy(name: &str, dir: &Path, certs: &Path, port: u16, replace: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(root().join("launch").join(name)).unwrap();
    text = text.replace("quic/router.lab:7447", &format!("quic/127.0.0.1:{port}"));
    text = text.replace("\"../certs/", &format!("\"{}/", certs.display()));
    for (from, to) in replace {
        assert!(text.contains(from), "{name} has no `{from}`");
        text = text.replace(from, to);
    }
    let launch_dir = dir.join("launch");
    std::fs::create_dir_all(&launch_dir).unwrap();
    let p = launch_dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn spawn(args: &[&str]) -> Child {
    Command::new("timeout")
        .args(["-s", "KILL", "60"])
        .arg(env!("CARGO_BIN_EXE_roller-hil"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(c: Child, what: &str) -> std::process::Output {
    let o = c.wait_with_output().unwrap();
    eprintln!("--- {what} ({}):\n{}", o.status, String::from_utf8_lossy(&o.stderr));
    o
}

/// The replies to a command query: `(accepted answers, errors)`, or none
/// when the router dropped the query.
fn command(s: &zenoh::Session, cmd: &str) -> Vec<Result<serde_json::Value, String>> {
    let replies = s.get(format!("roller/rig1/rig/command?cmd={cmd}")).timeout(Duration::from_secs(2)).wait().unwrap();
    let mut out = Vec::new();
    while let Ok(r) = replies.recv() {
        out.push(match r.result() {
            Ok(sample) => Ok(serde_json::from_slice(&sample.payload().to_bytes()).unwrap()),
            Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
        });
    }
    out
}

/// The latest `rig/state` document the watcher saw, and the seat samples' seq.
#[derive(Default)]
struct Watch {
    state: Option<String>,
    /// The last fault cause seen.
    cause: Option<String>,
    seat_seqs: Vec<u64>,
}

fn watch(s: &zenoh::Session) -> (Arc<Mutex<Watch>>, Vec<zenoh::pubsub::Subscriber<()>>) {
    let w = Arc::new(Mutex::new(Watch::default()));
    let (a, b) = (Arc::clone(&w), Arc::clone(&w));
    let state = s
        .declare_subscriber("roller/rig1/rig/state")
        .callback(move |x| {
            let v: serde_json::Value = serde_json::from_slice(&x.payload().to_bytes()).unwrap();
            let mut g = a.lock().unwrap();
            g.state = v["state"].as_str().map(str::to_string);
            if let Some(c) = v["cause"].as_str() {
                g.cause = Some(c.to_string());
            }
        })
        .wait()
        .unwrap();
    let seat = s
        .declare_subscriber("roller/rig1/seat/accel")
        .callback(move |x| {
            let (seq, _, _) = roller_hil::io::zenoh_io::decode_scalar(&x.payload().to_bytes()).unwrap();
            b.lock().unwrap().seat_seqs.push(seq);
        })
        .wait()
        .unwrap();
    (w, vec![state, seat])
}

fn wait_for(w: &Mutex<Watch>, what: &str, limit: Duration, ok: impl Fn(&Watch) -> bool) {
    let t0 = Instant::now();
    while !ok(&w.lock().unwrap()) {
        let g = w.lock().unwrap();
        assert!(t0.elapsed() < limit, "waited {limit:?} for {what}; rig state {:?}, cause {:?}", g.state, g.cause);
        drop(g);
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn accepted(replies: &[Result<serde_json::Value, String>]) -> bool {
    matches!(replies, [Ok(v)] if v["accepted"] == true)
}

#[test]
fn lab_router_with_mtls_lets_only_operators_command_and_only_the_rigs_bridge_publish() {
    let dir = common::tmpdir("zenoh-acl");
    let certs = dir.join("certs");
    make_certs(&certs);
    let port = port();
    let _router = router(&certs, port);

    // 1. No certificate: the TLS handshake fails, so the session does not open.
    assert!(client(&certs, port, None).is_err(), "a client without a certificate connected");

    // 2. The rig and its bridge, from the shipped launch files.
    let out = |f: &str| dir.join("out").join(f).display().to_string();
    // The rig with the guest's widened watchdogs: this test is about who may
    // command the rig, not about a loaded machine's stalls.
    let vm_rig = format!("[shaker_rig]\nfile = \"{}/tests/data/shaker-vm.toml\"", root().display());
    let bridge_launch = launch_copy(
        "lab-bridge.toml",
        &dir,
        &certs,
        port,
        &[("duration = 55", "duration = 16"), ("mcap = \"../out/lab-rig1.mcap\"", ""), ("[shaker_rig]", &vm_rig)],
    );
    let rig_launch = launch_copy("lab-rig.toml", &dir, &certs, port, &[("[shaker_rig]", &vm_rig)]);
    let emu = spawn(&["rig-emulator", "-q", rig_launch.to_str().unwrap(), "--duration", "20"]);
    let bridge = spawn(&["run", "-q", bridge_launch.to_str().unwrap()]);

    let viewer = client(&certs, port, Some("viewer.carol")).unwrap();
    let (w, _subs) = watch(&viewer);
    wait_for(&w, "the bridge's rig state", Duration::from_secs(15), |w| w.state.is_some());

    // 3. A second bridge (rig2's certificate) configured as rig1.
    let rogue_launch = launch_copy(
        "lab-bridge.toml",
        &dir.join("rogue"),
        &certs,
        port,
        &[
            ("duration = 55", "duration = 8"),
            ("bridge.rig1.", "bridge.rig2."),
            ("mcap = \"../out/lab-rig1.mcap\"", ""),
            ("../out/lab-rig1", "../out/rogue"),
            ("[shaker_rig]", &vm_rig),
        ],
    );
    let rogue = spawn(&["run", "-q", rogue_launch.to_str().unwrap()]);

    // 4. Valid certificates without command permission: no answer, no change.
    let rig2_bridge = client(&certs, port, Some("bridge.rig2")).unwrap();
    let rig1_controller = client(&certs, port, Some("rig.rig1")).unwrap();
    let operator = client(&certs, port, Some("operator.alice")).unwrap();
    // The rig's heartbeat and feedback are fresh, and every client has the
    // router's declarations (a query sent before them finds no queryable).
    std::thread::sleep(Duration::from_secs(3));
    for (who, s) in [("viewer.carol", &viewer), ("bridge.rig2", &rig2_bridge), ("rig.rig1", &rig1_controller)] {
        for cmd in ["arm", "start"] {
            let r = command(s, cmd);
            assert!(r.iter().all(|x| x.is_err()), "{who}'s {cmd} was answered: {r:?}");
        }
    }
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(w.lock().unwrap().state.as_deref(), Some("IDLE"), "the rig moved without an operator");

    // 5. The operator's ARM and START work.
    let r = command(&operator, "arm");
    assert!(accepted(&r), "operator's arm: {r:?}");
    wait_for(&w, "ARMED", Duration::from_secs(3), |w| w.state.as_deref() == Some("ARMED"));
    let r = command(&operator, "start");
    assert!(accepted(&r), "operator's start: {r:?}");
    wait_for(&w, "RUNNING", Duration::from_secs(3), |w| w.state.as_deref() == Some("RUNNING"));

    // 6. One publisher of rig1's signals: the rogue bridge ran and published
    // (its own count), but the watcher saw one stream with no repeated seq.
    let rogue_out = finish(rogue, "second bridge");
    let rogue_status: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("rogue/out/rogue-status.json")).unwrap()).unwrap();
    let rogue_published = rogue_status["zenoh"]["published"].as_u64().unwrap_or(0);
    assert!(rogue_out.status.success() && rogue_published > 5_000, "the second bridge did not run: {rogue_status}");
    assert_eq!(rogue_status["zenoh"]["queries"], 0, "a query reached the second bridge");
    let seqs = w.lock().unwrap().seat_seqs.clone();
    assert!(seqs.len() > 5_000, "the watcher saw {} seat samples", seqs.len());
    let repeats = seqs.windows(2).filter(|p| p[1] <= p[0]).count();
    assert_eq!(repeats, 0, "{repeats} seat samples out of order or repeated: a second publisher got through");

    // Answered (accepted, or refused in FAULT if a stall of this machine
    // tripped a watchdog since): the operator may command.
    let r = command(&operator, "stop");
    let cause = w.lock().unwrap().cause.clone();
    assert!(matches!(r.as_slice(), [Ok(_)]), "operator's stop: {r:?}; last fault cause {cause:?}");
    let b = finish(bridge, "bridge");
    finish(emu, "rig emulator");
    assert!(b.status.success());
    let status: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out("lab-rig1-status.json")).unwrap()).unwrap();
    eprintln!(
        "ACL matrix held: seat samples seen {}, second bridge published {rogue_published} (none delivered), bridge zenoh {}",
        seqs.len(),
        status["zenoh"]
    );
}
