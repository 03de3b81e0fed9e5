//! zenoh publishing and ingest, MCAP recording, SIGTERM and recovery.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use common::{bin, tmpdir, topic_payloads};
use zenoh::Wait;

fn port(offset: u16) -> u16 {
    20_000 + (std::process::id() % 20_000) as u16 + offset
}

fn launch(dir: &Path, port: u16, duration: f64) -> PathBuf {
    let p = dir.join("launch.toml");
    std::fs::write(
        &p,
        format!(
            "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nseed = 2\nduration = {duration}\n\
             [zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\nrig_id = \"t\"\n\
             [outputs]\ncsv = \"run.csv\"\nstatus = \"status.json\"\nmcap = \"run.mcap\"\n"
        ),
    )
    .unwrap();
    p
}

fn client(port: u16) -> zenoh::Session {
    common::zenoh_peer(None, Some(port))
}

fn spawn(l: &Path) -> Child {
    bin().args(["run", "-q", l.to_str().unwrap()]).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap()
}

fn mcap_topics(path: &Path) -> (BTreeMap<String, usize>, Vec<String>) {
    let bytes = std::fs::read(path).unwrap();
    let mut counts = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_insert(0) += 1;
    }
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a finished file has a summary");
    let names = summary.attachment_indexes.iter().map(|a| a.name.clone()).collect();
    (counts, names)
}

#[test]
fn zenoh_publishes_ticks_answers_status_and_ingests_measured_floors_across_processes() {
    let dir = tmpdir("zenoh");
    let p = port(1);
    let run = spawn(&launch(&dir, p, 4.0));
    let s = client(p);
    // Drained at the end, so the channels must hold the whole run.
    let sub =
        s.declare_subscriber("roller/t/seat/accel").with(zenoh::handlers::FifoChannel::new(100_000)).wait().unwrap();
    let derived = s
        .declare_subscriber("roller/t/measured/cab/pitch_accel")
        .with(zenoh::handlers::FifoChannel::new(100_000))
        .wait()
        .unwrap();
    let pubs: Vec<_> =
        (1..=4).map(|n| s.declare_publisher(format!("roller/t/measured/floor/{n}/accel")).wait().unwrap()).collect();
    // Feed a rigid cab motion at 500 Hz for 2 s: pitch 0.5 rad/s² exactly.
    let xy = [(-0.1, -0.7), (-0.1, 0.68), (0.524, -0.7), (0.524, 0.68)];
    let t0 = Instant::now();
    let mut k = 0u64;
    let mut status_reply: Option<String> = None;
    while t0.elapsed() < Duration::from_millis(3000) {
        if t0.elapsed() > Duration::from_millis(800) && t0.elapsed() < Duration::from_millis(2800) {
            for (n, (x, y)) in xy.iter().enumerate() {
                let a = 0.2 + x * 0.5 + y * -0.25;
                pubs[n].put(format!("{{\"seq\":{k},\"t_s\":{},\"value\":{a}}}", k as f64 * 0.002)).wait().unwrap();
            }
            k += 1;
        }
        if status_reply.is_none()
            && t0.elapsed() > Duration::from_millis(2000)
            && let Ok(replies) = s.get("roller/t/status").wait()
            && let Ok(Some(r)) = replies.recv_timeout(Duration::from_millis(500))
        {
            status_reply = r.result().ok().map(|s| String::from_utf8_lossy(&s.payload().to_bytes()).into_owned());
        }
        // A malformed payload is counted and ignored.
        if k == 10 {
            pubs[0].put("not json").wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let out = run.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    // Every received sample equals the simulated value of its tick, bit for bit.
    let rec = roller_hil::record::Record::from_csv("run.csv", &std::fs::read_to_string(dir.join("run.csv")).unwrap())
        .unwrap();
    let seat = rec.column("seat_accel_m_s2").unwrap();
    let samples: Vec<_> = sub.drain().collect();
    assert!(samples.len() > 2000, "{} samples", samples.len());
    let mut last = None;
    for smp in &samples {
        let (seq, t_s, v) = roller_hil::io::zenoh_io::decode_scalar(&smp.payload().to_bytes()).unwrap();
        assert_eq!(v.to_bits(), seat[seq as usize].to_bits(), "seq {seq}");
        assert!((t_s - seq as f64 * 0.001).abs() < 1e-9);
        if let Some(l) = last {
            assert_eq!(seq, l + 1, "no gaps on loopback");
        }
        last = Some(seq);
    }
    let status: serde_json::Value =
        serde_json::from_str(&status_reply.expect("the status queryable answered")).unwrap();
    // Without SCHED_FIFO on a shared machine an overrun may already have degraded it.
    assert!(status["state"] == "RUNNING" || status["state"] == "DEGRADED", "{status}");
    assert!(status["ticks"].as_u64().unwrap() >= 1000, "{status}");
    // Derived pitch from the measured floors, published and recorded.
    let pitch: Vec<f64> =
        derived.drain().map(|s| roller_hil::io::zenoh_io::decode_scalar(&s.payload().to_bytes()).unwrap().2).collect();
    assert!(pitch.len() > 500, "{} derived samples", pitch.len());
    assert!(pitch.iter().all(|p| (p - 0.5).abs() < 1e-9), "pitch derived exactly");
    let st: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("status.json")).unwrap()).unwrap();
    assert!(st["zenoh"]["ingested"].as_u64().unwrap() > 2000);
    assert_eq!(st["zenoh"]["bad_payloads"], 1);
    let (topics, attachments) = mcap_topics(&dir.join("run.mcap"));
    assert_eq!(topics["/seat/accel"], 4000);
    assert_eq!(topics["/outputs"], 4000);
    assert!(topics["/measured/cab/pitch_accel"] > 500);
    assert!(topics["/loop/stats"] >= 3);
    assert!(attachments.contains(&"launch.toml".to_string()) && attachments.contains(&"rig.toml".to_string()));
}

#[test]
fn sigterm_mid_run_leaves_a_valid_recording_and_truncation_is_recovered() {
    let dir = tmpdir("mcap-term");
    let run = spawn(&launch(&dir, port(2), 30.0));
    std::thread::sleep(Duration::from_millis(2500));
    assert!(std::process::Command::new("kill").args(["-TERM", &run.id().to_string()]).status().unwrap().success());
    let out = run.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let path = dir.join("run.mcap");
    let (topics, _) = mcap_topics(&path);
    let n = topics["/seat/accel"];
    assert!(n > 1000 && n < 30_000, "{n} ticks recorded before SIGTERM");

    // Cut the finished file in the middle, as a SIGKILL would, and recover it.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    assert!(
        mcap::Summary::read(&std::fs::read(&cut).unwrap()).is_err()
            || mcap::MessageStream::new(&std::fs::read(&cut).unwrap()).unwrap().any(|m| m.is_err())
    );
    let fixed = dir.join("fixed.mcap");
    let o = bin().args(["recover", cut.to_str().unwrap(), fixed.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (rt, attachments) = mcap_topics(&fixed);
    let got = rt.get("/seat/accel").copied().unwrap_or(0);
    assert!(got > n / 3 && got < n, "recovered {got} of {n}");
    assert!(attachments.contains(&"launch.toml".to_string()));
}

#[test]
fn an_independent_reader_opens_the_recording() {
    // The PyPI `mcap` package (installed by .ci/run) reads what we write.
    let dir = tmpdir("mcap-py");
    let o = bin().args(["run", "-q", launch(&dir, port(3), 1.0).to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let script = "import sys, json\nfrom mcap.reader import make_reader\nr = make_reader(open(sys.argv[1], 'rb'))\nn = {}\nfor schema, channel, message in r.iter_messages():\n    json.loads(message.data)\n    n[channel.topic] = n.get(channel.topic, 0) + 1\nprint(json.dumps(n))\n";
    let out = std::process::Command::new("python3")
        .args(["-c", script, dir.join("run.mcap").to_str().unwrap()])
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "python mcap reader (pip install mcap): {}", String::from_utf8_lossy(&out.stderr));
    let counts: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(counts["/seat/accel"], 1000);
    assert_eq!(counts["/cab/floor/4/accel"], 1000);
}

#[test]
fn replaying_a_recorded_session_faster_than_real_time_is_bit_identical() {
    let dir = tmpdir("replay-det");
    let p = port(4);
    // Session A: live, with measured floors arriving over zenoh at irregular times.
    let run = spawn(&launch(&dir, p, 3.0));
    let s = client(p);
    let pubs: Vec<_> =
        (1..=4).map(|n| s.declare_publisher(format!("roller/t/measured/floor/{n}/accel")).wait().unwrap()).collect();
    let t0 = Instant::now();
    let mut k = 0u64;
    while t0.elapsed() < Duration::from_millis(2500) {
        // Sensor 4 stops half-way: staleness and the fallback pairs are part of the record.
        for (n, pb) in pubs.iter().enumerate() {
            if n == 3 && t0.elapsed() > Duration::from_millis(1500) {
                continue;
            }
            pb.put(format!("{{\"seq\":{k},\"t_s\":0,\"value\":{}}}", ((k * 7 + n as u64) % 13) as f64 * 0.37 - 2.0))
                .wait()
                .unwrap();
        }
        k += 1;
        std::thread::sleep(Duration::from_micros(1700 + (k % 5) * 300));
    }
    let out = run.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::rename(dir.join("run.mcap"), dir.join("a.mcap")).unwrap();

    // Session B: the same launch without zenoh, inputs replayed by tick, no pacing.
    let lb = dir.join("b.toml");
    std::fs::write(&lb, "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nseed = 2\nduration = 3\n").unwrap();
    let o = bin()
        .args([
            "run",
            "-q",
            lb.to_str().unwrap(),
            "--fast",
            "--inputs",
            dir.join("a.mcap").to_str().unwrap(),
            "--record",
            dir.join("b.mcap").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (topic_payloads(&dir.join("a.mcap")), topic_payloads(&dir.join("b.mcap")));
    let mut compared = 0;
    for topic in a.keys().filter(|t| {
        t.starts_with("/seat") || t.starts_with("/cab") || t.starts_with("/measured") || t.starts_with("/ingest")
    }) {
        assert_eq!(a[topic].len(), b.get(topic).map_or(0, Vec::len), "{topic}: message count");
        assert!(a[topic] == b[topic], "{topic}: payloads differ");
        compared += a[topic].len();
    }
    assert!(a["/ingest/floor/1/accel"].len() > 500, "inputs were really ingested");
    assert!(a["/measured/cab/roll_accel"].len() > a["/measured/cab/pitch_accel"].len() / 2);
    assert!(compared > 30_000, "{compared} messages compared");
}

#[test]
fn replay_holds_recorded_timing_over_10_s_at_1x() {
    // A 10 s candump log at 1 kHz, replayed onto the null bus.
    let dir = tmpdir("replay-timing");
    let log = dir.join("ten.log");
    let mut text = String::new();
    for k in 0..10_000u64 {
        text += &format!("({}.{:06}) vcan0 110#{:016X}\n", 1_700_000_000 + k / 1000, (k % 1000) * 1000, k);
    }
    std::fs::write(&log, text).unwrap();
    let o = bin().args(["replay", log.to_str().unwrap(), "--can-interface", "null", "--json"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (p50, err) = (s["lateness_us"]["p50"].as_f64().unwrap(), s["duration_error_s"].as_f64().unwrap());
    eprintln!(
        "replay 10 s at 1x: lateness p50 {p50} µs, p99 {} µs, duration error {:.3} ms",
        s["lateness_us"]["p99"],
        err * 1e3
    );
    assert_eq!(s["can_sent"], 10_000);
    assert!(p50 < 1000.0, "median lateness {p50} µs");
    assert!(err.abs() < 0.05, "total duration error {err} s");
    // Twice as fast takes half the time.
    let o = bin()
        .args(["replay", log.to_str().unwrap(), "--can-interface", "null", "--json", "--speed", "2", "--to", "4"])
        .output()
        .unwrap();
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!((s["wall_s"].as_f64().unwrap() - 2.0).abs() < 0.05, "{s}");
    // A bad line is refused with its line number.
    std::fs::write(&log, "(1.000000) vcan0 110#00\n(1.001000) vcan0 110#0Q\n").unwrap();
    let o = bin().args(["replay", log.to_str().unwrap(), "--can-interface", "null"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("ten.log: line 2: bad data byte"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn zenoh_publisher_to_subscriber_in_process_json_and_binary() {
    use crossbeam::queue::ArrayQueue;
    use roller_hil::config::launch::ZenohSettings;
    use roller_hil::io::zenoh_io;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;
    for (offset, binary) in [(5u16, false), (6, true)] {
        let p = port(offset);
        let s = ZenohSettings { binary, ..ZenohSettings::peer(vec![format!("tcp/127.0.0.1:{p}")], vec![], "ip") };
        let session = zenoh_io::open(&s).unwrap();
        let (mut ticks, ticks_rx) = roller_hil::rt::ring::ring(2048);
        let statuses = Arc::new(ArrayQueue::new(8));
        let (ingest, _ingest_rx) = rtrb::RingBuffer::new(8);
        let stop = Arc::new(AtomicBool::new(false));
        let sub_session = client(p);
        let sub = sub_session
            .declare_subscriber("roller/ip/cab/floor/3/accel")
            .with(zenoh::handlers::FifoChannel::new(10_000))
            .wait()
            .unwrap();
        std::thread::sleep(Duration::from_millis(300));
        let (t, st, ig, c, sp) =
            (ticks_rx, Arc::clone(&statuses), ingest, Arc::new(zenoh_io::ZenohCounters::default()), Arc::clone(&stop));
        let ends = zenoh_io::ZenohEnds { ticks: t, ingest: ig, rig: None };
        let h = std::thread::spawn(move || zenoh_io::run(session, s, ends, st, c, sp));
        for tick in 0..1000u64 {
            let mut r = roller_hil::rt::runloop::TickRecord::default();
            r.outputs.tick = tick;
            r.outputs.t_s = tick as f64 * 1e-3;
            r.outputs.floor_accel_m_s2[2] = tick as f64 * 0.25 - 3.0;
            ticks.push(r).unwrap();
            ticks.notify();
            if tick % 100 == 0 {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        std::thread::sleep(Duration::from_millis(300));
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        h.join().unwrap().unwrap();
        let got: Vec<(u64, f64, f64)> =
            sub.drain().map(|s| zenoh_io::decode_scalar(&s.payload().to_bytes()).unwrap()).collect();
        assert_eq!(got.len(), 1000, "binary {binary}");
        for (k, (seq, t, v)) in got.iter().enumerate() {
            assert_eq!((*seq, *t, *v), (k as u64, k as f64 * 1e-3, k as f64 * 0.25 - 3.0));
        }
    }
}

/// The rig command queryable answers every command with the state machine's
/// verdict, and the rig's state is published. No rig is connected (the null
/// bus), so ARM is refused for want of a heartbeat and START for the state.
#[test]
fn zenoh_rig_commands_are_answered_and_refused_in_invalid_states() {
    let dir = tmpdir("zenoh-rig");
    let p = port(7);
    let l = dir.join("launch.toml");
    std::fs::write(
        &l,
        format!(
            "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nseed = 2\nduration = 3\n\
             [can]\ninterface = \"null\"\nsend = [\"RIG_SETPOINT_1\", \"RIG_SETPOINT_2\", \"RIG_SETPOINT_3\", \"RIG_SETPOINT_4\", \"BRIDGE_STATUS\"]\n\
             [shaker_rig]\nauto_start = false\n\
             [zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{p}\"]\nrig_id = \"t\"\n\
             [outputs]\nstatus = \"status.json\"\nmcap = \"run.mcap\"\n"
        ),
    )
    .unwrap();
    let run = spawn(&l);
    let s = client(p);
    let state =
        s.declare_subscriber("roller/t/rig/state").with(zenoh::handlers::FifoChannel::new(10_000)).wait().unwrap();
    let ask = |q: &str| -> Option<serde_json::Value> {
        let replies = s.get(format!("roller/t/rig/command?{q}")).wait().ok()?;
        let r = replies.recv_timeout(Duration::from_millis(1500)).ok()??;
        let body = match r.result() {
            Ok(ok) => ok.payload().to_bytes().to_vec(),
            Err(e) => e.payload().to_bytes().to_vec(),
        };
        serde_json::from_slice(&body).ok()
    };
    let t0 = Instant::now();
    let mut start = None;
    while start.is_none() && t0.elapsed() < Duration::from_secs(2) {
        start = ask("cmd=start");
        std::thread::sleep(Duration::from_millis(50));
    }
    let start = start.expect("the queryable answers");
    assert_eq!((start["accepted"].as_bool(), start["state"].as_str()), (Some(false), Some("IDLE")), "{start}");
    assert!(start["result"].as_str().unwrap().contains("not valid in this state"), "{start}");
    let arm = ask("cmd=arm").unwrap();
    assert!(arm["result"].as_str().unwrap().contains("rig not ready"), "no heartbeat, no arming: {arm}");
    let bad = ask("cmd=launch").unwrap();
    assert!(bad["error"].as_str().unwrap().contains("unknown command `launch`"), "{bad}");
    let out = run.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let states: Vec<_> = state.drain().collect();
    assert!(!states.is_empty(), "rig/state is published");
    let (topics, _) = mcap_topics(&dir.join("run.mcap"));
    assert!(topics.get("/rig/state").copied().unwrap_or(0) > 2000, "{topics:?}");
    assert!(
        topics.get("/rig/events").copied().unwrap_or(0) >= 3,
        "the two answered commands and the state: {topics:?}"
    );
}

/// `(topic, seq, log_time)` of every message of `path`, by the PyPI reader
/// too when `python` is set: both must read the same file the same way.
fn seat_log(path: &Path) -> (Vec<(u64, u64)>, BTreeMap<String, usize>) {
    let bytes = std::fs::read(path).unwrap();
    let (mut seat, mut counts) = (Vec::new(), BTreeMap::new());
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
        if m.channel.topic == "/seat/accel" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            seat.push((v["seq"].as_u64().unwrap(), m.log_time));
        }
    }
    (seat, counts)
}

#[test]
fn sigkill_at_a_random_moment_loses_at_most_the_last_chunk_interval() {
    use rand::RngExt;
    let dir = tmpdir("mcap-kill");
    let run = spawn(&launch(&dir, port(7), 30.0));
    let path = dir.join("run.mcap");
    let t0 = Instant::now();
    while !path.exists() {
        assert!(t0.elapsed() < Duration::from_secs(10), "no recording started");
        std::thread::sleep(Duration::from_millis(10));
    }
    let after_ms = rand::rng().random_range(1_500..6_000u64);
    std::thread::sleep(Duration::from_millis(after_ms));
    let kill_ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64;
    assert!(std::process::Command::new("kill").args(["-KILL", &run.id().to_string()]).status().unwrap().success());
    let out = run.wait_with_output().unwrap();
    assert!(!out.status.success(), "the run was not killed");

    let fixed = dir.join("fixed.mcap");
    let o = bin().args(["recover", path.to_str().unwrap(), fixed.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "recover: {}", String::from_utf8_lossy(&o.stderr));
    let (seat, counts) = seat_log(&fixed);
    // Every tick from the first, in order, none missing...
    assert!(seat.iter().enumerate().all(|(k, (seq, _))| *seq == k as u64), "recovered ticks have gaps");
    // ...up to one chunk interval before the kill.
    let last_ns = seat.last().map_or(0, |s| s.1);
    let lost_ms = (kill_ns.saturating_sub(last_ns)) as f64 * 1e-6;
    eprintln!(
        "SIGKILL after {after_ms} ms of recording: {} ticks recovered, the last {lost_ms:.0} ms before the kill lost ({} bytes written, {} recovered)",
        seat.len(),
        std::fs::metadata(&path).unwrap().len(),
        std::fs::metadata(&fixed).unwrap().len()
    );
    let interval_ms = roller_hil::io::mcap_rec::CHUNK_INTERVAL_NS as f64 * 1e-6;
    assert!(lost_ms <= interval_ms, "lost the last {lost_ms:.0} ms, more than one chunk interval ({interval_ms} ms)");
    for topic in ["/outputs", "/cab/floor/1/accel", "/cab/floor/4/accel"] {
        assert!(
            counts[topic].abs_diff(seat.len()) <= 1,
            "{topic}: {} messages for {} ticks",
            counts[topic],
            seat.len()
        );
    }

    // The PyPI reader (installed by .ci/run) opens the recovered file and counts the same.
    let script = "import sys, json\nfrom mcap.reader import make_reader\nr = make_reader(open(sys.argv[1], 'rb'))\nn = {}\nfor schema, channel, message in r.iter_messages():\n    n[channel.topic] = n.get(channel.topic, 0) + 1\nprint(json.dumps(n))\n";
    let py = std::process::Command::new("python3").args(["-c", script, fixed.to_str().unwrap()]).output().unwrap();
    assert!(py.status.success(), "python mcap reader: {}", String::from_utf8_lossy(&py.stderr));
    let theirs: BTreeMap<String, usize> = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(theirs, counts, "the PyPI reader counts differently");
}
