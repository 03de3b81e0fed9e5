//! Transport benchmark: zenoh publish-to-receive latency on loopback at
//! 1 kHz (p50/p99), the same for CAN over zenoh (a tick's four setpoint
//! frames as one batch, sent through `ZenohBus` as the TX thread does and
//! received as the bus delivers to the session's RX sink, in zenoh's
//! callback), the bridge's own path (a tick's wake-up, the ring to the
//! publisher thread, `zenoh_io::run`, to a subscriber), MCAP recorder
//! throughput, and replay timing error over a long log; last, the bridge
//! path and the floors again with the loop real-time as the shipped launch
//! files run it (`SCHED_FIFO` 80, which holds `/dev/cpu_dma_latency` at 0:
//! on this VM that alone takes a wake-up of an idle vCPU from ~25 µs to
//! ~4 µs). Writes `benches/results/transport.json`.
//!
//! `cargo bench --bench transport` (`ROLLER_BENCH_SECONDS`, default 60, sets
//! the zenoh and replay durations).
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use roller_hil::io::mcap_rec::Recorder;
use roller_hil::rt::runloop::TickRecord;
use roller_hil::rt::stats::Histogram;
use roller_hil::rt::{clock, setup};
use zenoh::Wait;

/// `LOW_LATENCY` picks zenoh's low-latency transport with QoS off for the
/// sessions opened next, as `[zenoh] low_latency = true` does.
static LOW_LATENCY: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Added to every listening port, so that a measurement taken again later
/// in the run (the real-time section) never binds a port just closed.
static PORT_SHIFT: std::sync::atomic::AtomicU16 = std::sync::atomic::AtomicU16::new(0);

/// `base`, moved by the transport and the section of the run.
fn port(base: u16) -> u16 {
    use std::sync::atomic::Ordering::Relaxed;
    base + 10 * u16::from(LOW_LATENCY.load(Relaxed)) + PORT_SHIFT.load(Relaxed)
}

fn session(listen: Option<u16>, connect: Option<u16>) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    if LOW_LATENCY.load(std::sync::atomic::Ordering::Relaxed) {
        c.insert_json5("transport/unicast/lowlatency", "true").unwrap();
        c.insert_json5("transport/unicast/qos/enabled", "false").unwrap();
    }
    if let Some(p) = listen {
        c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{p}\"]")).unwrap();
    }
    if let Some(p) = connect {
        c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{p}\"]")).unwrap();
    }
    zenoh::open(c).wait().unwrap()
}

fn zenoh_latency(seconds: u64) -> serde_json::Value {
    let port = port(27_447);
    let a = session(Some(port), None);
    let b = session(None, Some(port));
    std::thread::sleep(Duration::from_millis(500));
    let hist = Arc::new(Mutex::new(Histogram::new(20_000)));
    let h2 = Arc::clone(&hist);
    let _sub = b
        .declare_subscriber("bench/lat")
        .callback(move |s| {
            let bytes = s.payload().to_bytes();
            if bytes.len() >= 8 {
                let sent = u64::from_le_bytes(bytes[..8].try_into().unwrap());
                if let Ok(mut h) = h2.lock() {
                    h.record(clock::now_ns().saturating_sub(sent));
                }
            }
        })
        .wait()
        .unwrap();
    let p = a.declare_publisher("bench/lat").express(true).priority(zenoh::qos::Priority::RealTime).wait().unwrap();
    let start = clock::now_ns() + 10_000_000;
    for k in 0..seconds * 1000 {
        clock::sleep_until(start + k * 1_000_000);
        let mut payload = clock::now_ns().to_le_bytes().to_vec();
        payload.extend_from_slice(br#"{"seq":0,"t_s":0.0,"value":0.0}"#);
        p.put(payload).wait().unwrap();
    }
    std::thread::sleep(Duration::from_millis(200));
    let h = hist.lock().unwrap();
    let r = serde_json::json!({"samples": h.count(), "sent": seconds * 1000, "p50_us": h.quantile_us(0.5), "p99_us": h.quantile_us(0.99), "max_us": h.max_us()});
    println!("zenoh loopback latency at 1 kHz: {r}");
    r
}

fn can_over_zenoh_latency(seconds: u64) -> serde_json::Value {
    use roller_hil::can::Frame;
    use roller_hil::io::bus::{Bus, RxItem};
    use roller_hil::io::zenoh_bus::{Delivery, ZenohBus};
    let port = port(27_449);
    let (sa, sb) = (session(Some(port), None), session(None, Some(port)));
    let a = ZenohBus::open(&sa, "roller/bench", "can0", Delivery::Lossy).unwrap();
    let b = ZenohBus::open(&sb, "roller/bench", "can0", Delivery::Lossy).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let n = seconds * 1000;
    // As the session wires a zenoh bus: the RX work runs in zenoh's
    // callback (`Bus::deliver_to`), not in an RX thread woken per sample.
    // The batch's last frame carries the send time: latency of a whole set.
    let got = Arc::new(Mutex::new((Histogram::new(20_000), 0u64)));
    let sink = Arc::clone(&got);
    let handler: roller_hil::io::bus::RxHandler = Box::new(move |items: &[RxItem]| {
        let now = clock::now_ns();
        let mut g = sink.lock().unwrap();
        for it in items {
            if let RxItem::Frame(f) = it {
                g.1 += 1;
                if f.id == 0x123 {
                    g.0.record(now.saturating_sub(u64::from_le_bytes(f.data[..8].try_into().unwrap())));
                }
            }
        }
    });
    assert!(b.deliver_to(handler).is_ok());
    let start = clock::now_ns() + 10_000_000;
    for k in 0..n {
        clock::sleep_until(start + k * 1_000_000);
        let t = clock::now_ns().to_le_bytes();
        let set: [Frame; 4] = std::array::from_fn(|i| Frame::new(0x120 + i as u32, false, false, &t));
        a.send_batch(&set).1.unwrap();
    }
    let until = Instant::now() + Duration::from_secs(2);
    while got.lock().unwrap().1 < 4 * n && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(10));
    }
    b.stop_delivery();
    let (h, frames) = std::mem::replace(&mut *got.lock().unwrap(), (Histogram::new(1), 0));
    let r = serde_json::json!({"sets": h.count(), "sent_sets": n, "frames_received": frames, "p50_us": h.quantile_us(0.5), "p99_us": h.quantile_us(0.99), "max_us": h.max_us()});
    println!("CAN over zenoh, 4-frame sets at 1 kHz: {r}");
    r
}

/// The bridge's own path: a 1 kHz producer standing in for the loop pushes
/// tick records into the zenoh ring and notifies, as `runloop::run` does;
/// `zenoh_io::run` (the bridge's publisher thread) publishes them; a
/// subscriber in a second session times each tick's seat sample against
/// the tick's wake-up. Also reports the publisher's own publish lag
/// (wake-up to the last put of a tick, without the network).
///
/// With `rt` the stand-in loop runs as `run` with `[realtime] sched_fifo`
/// runs the loop: `SCHED_FIFO` 80 and `/dev/cpu_dma_latency` held at 0
/// (which the process then keeps: run these last).
fn bridge_path_latency(seconds: u64, window_ns: u64, rt: bool) -> serde_json::Value {
    use roller_hil::config::launch::ZenohSettings;
    use roller_hil::io::zenoh_io;
    use std::sync::atomic::{AtomicBool, Ordering};
    let port = port(27_451) + u16::from(window_ns > 0);
    let mut s = ZenohSettings::peer(vec![format!("tcp/127.0.0.1:{port}")], vec![], "bench");
    s.low_latency = LOW_LATENCY.load(Ordering::Relaxed);
    let session = zenoh_io::open(&s).unwrap();
    let n = (seconds * 1000) as usize;
    let received = Arc::new(Mutex::new(vec![0u64; n]));
    let r2 = Arc::clone(&received);
    let sub_session = self::session(None, Some(port));
    let _sub = sub_session
        .declare_subscriber("roller/bench/seat/accel")
        .callback(move |sample| {
            let at = clock::now_ns();
            if let Ok((seq, _, _)) = zenoh_io::decode_scalar(&sample.payload().to_bytes())
                && let Ok(mut r) = r2.lock()
                && let Some(slot) = r.get_mut(seq as usize)
            {
                *slot = at;
            }
        })
        .wait()
        .unwrap();
    let (mut ticks, mut ticks_rx) = roller_hil::rt::ring::ring(16_384);
    // `[loop] spin_us`: the publisher anticipates each tick's push.
    ticks_rx.anticipate(1_000_000, window_ns);
    let (ingest, _ingest_rx) = rtrb::RingBuffer::new(8);
    let (stop, counters) = (Arc::new(AtomicBool::new(false)), Arc::new(zenoh_io::ZenohCounters::default()));
    let ends = zenoh_io::ZenohEnds { ticks: ticks_rx, ingest, rig: None };
    let (st, c, sp) = (Arc::new(crossbeam::queue::ArrayQueue::new(8)), Arc::clone(&counters), Arc::clone(&stop));
    let publisher = std::thread::spawn(move || zenoh_io::run(session, s, ends, st, c, sp));
    std::thread::sleep(Duration::from_millis(500));
    let stand_in = std::thread::spawn(move || {
        if rt {
            let _ = setup::apply(&setup::RtSettings { fifo_priority: Some(80), mlockall: false, cpu: None });
        }
        let mut woke = vec![0u64; n];
        let start = clock::now_ns() + 10_000_000;
        for (k, w) in woke.iter_mut().enumerate() {
            clock::sleep_until(start + k as u64 * 1_000_000);
            *w = clock::now_ns();
            let mut r = TickRecord { wake_ns: *w, ..Default::default() };
            (r.outputs.tick, r.outputs.t_s) = (k as u64, k as f64 * 1e-3);
            ticks.push(r).unwrap();
            ticks.notify();
        }
        (woke, ticks)
    });
    let (woke, ticks) = stand_in.join().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    ticks.notify();
    publisher.join().unwrap().unwrap();
    let mut h = Histogram::new(20_000);
    for (w, r) in woke.iter().zip(received.lock().unwrap().iter()) {
        if *r > 0 {
            h.record(r.saturating_sub(*w));
        }
    }
    let lag = counters.to_json()["publish_lag_us"].clone();
    let r = serde_json::json!({"samples": h.count(), "sent": n, "p50_us": h.quantile_us(0.5), "p99_us": h.quantile_us(0.99),
        "max_us": h.max_us(), "publish_lag_us": lag});
    println!("bridge path, tick wake-up to subscriber at 1 kHz (JSON seat sample): {r}");
    r
}

/// What any socket transport costs on this host at 1 kHz, zenoh left out:
/// a thread sleeps to absolute 1 ms deadlines and writes its clock stamp
/// (with the zenoh sample's 40 bytes) to a `TCP_NODELAY` loopback socket;
/// a second thread, blocked in `read`, times its arrival. One kernel
/// wake-up and the loopback TCP path: the floor under `zenoh_latency`,
/// measured in the same run.
fn tcp_loopback_floor(seconds: u64) -> serde_json::Value {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let n = (seconds * 1000) as usize;
    let receiver = std::thread::spawn(move || {
        let (mut c, _) = listener.accept().unwrap();
        let mut h = Histogram::new(20_000);
        let mut buf = [0u8; 40];
        while c.read_exact(&mut buf).is_ok() {
            let sent = u64::from_le_bytes(buf[..8].try_into().unwrap());
            h.record(clock::now_ns().saturating_sub(sent));
        }
        h
    });
    let mut tx = std::net::TcpStream::connect(addr).unwrap();
    tx.set_nodelay(true).unwrap();
    let start = clock::now_ns() + 10_000_000;
    for k in 0..n as u64 {
        clock::sleep_until(start + k * 1_000_000);
        let mut payload = [0u8; 40];
        payload[..8].copy_from_slice(&clock::now_ns().to_le_bytes());
        tx.write_all(&payload).unwrap();
    }
    drop(tx);
    let h = receiver.join().unwrap();
    let r = serde_json::json!({"samples": h.count(), "sent": n, "p50_us": h.quantile_us(0.5), "p99_us": h.quantile_us(0.99), "max_us": h.max_us()});
    println!("TCP loopback floor at 1 kHz (no zenoh): {r}");
    r
}

/// The cost of waking a parked thread at 1 kHz, as the loop wakes the
/// bridge's publisher (`rt::ring`'s `notify`, an `unpark`): a thread sleeps
/// to absolute 1 ms deadlines, stamps and pushes the stamp, and notifies;
/// the consumer, parked on the ring, times it when it wakes.
fn handoff_floor(seconds: u64, window_ns: u64) -> serde_json::Value {
    let n = (seconds * 1000) as usize;
    let (mut tx, mut rx) = roller_hil::rt::ring::ring::<u64>(1024);
    rx.anticipate(1_000_000, window_ns);
    let consumer = std::thread::spawn(move || {
        let mut h = Histogram::new(20_000);
        rx.register();
        while h.count() < n as u64 {
            match rx.pop() {
                Some(sent) => h.record(clock::now_ns().saturating_sub(sent)),
                None => rx.wait(Duration::from_millis(100)),
            }
        }
        h
    });
    std::thread::sleep(Duration::from_millis(100));
    let start = clock::now_ns() + 10_000_000;
    for k in 0..n as u64 {
        clock::sleep_until(start + k * 1_000_000);
        tx.push(clock::now_ns()).unwrap();
        tx.notify();
    }
    let h = consumer.join().unwrap();
    let r = serde_json::json!({"samples": h.count(), "sent": n, "p50_us": h.quantile_us(0.5), "p99_us": h.quantile_us(0.99), "max_us": h.max_us()});
    println!("thread hand-off floor at 1 kHz (ring + unpark): {r}");
    r
}

fn recorder_throughput() -> serde_json::Value {
    let path = std::env::temp_dir().join("roller-hil-bench.mcap");
    let mut rec = Recorder::create(&path, &[("launch.toml", b"x", "text/plain")]).unwrap();
    let n = 100_000u64;
    let t0 = Instant::now();
    for tick in 0..n {
        let mut r =
            TickRecord { wake_ns: clock::now_ns(), lateness_ns: 20_000, compute_ns: 15_000, ..Default::default() };
        r.outputs.tick = tick;
        r.outputs.t_s = tick as f64 * 1e-3;
        r.outputs.seat_accel_m_s2 = (tick as f64 * 0.01).sin();
        rec.tick(&r).unwrap();
    }
    let messages = rec.finish().unwrap().messages;
    let s = t0.elapsed().as_secs_f64();
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let _ = std::fs::remove_file(&path);
    let r = serde_json::json!({"ticks": n, "messages": messages, "seconds": s, "messages_per_s": messages as f64 / s,
        "ticks_per_s": n as f64 / s, "headroom_vs_1khz": n as f64 / s / 1000.0, "bytes_per_tick": size as f64 / n as f64});
    println!("MCAP recorder: {r}");
    r
}

fn replay_timing(seconds: u64) -> serde_json::Value {
    let bin = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/release/roller-hil");
    if !bin.exists() {
        return serde_json::json!({"error": "build the binary first: cargo build --release"});
    }
    let log = std::env::temp_dir().join("roller-hil-bench.log");
    let mut text = String::new();
    for k in 0..seconds * 1000 {
        text += &format!("({}.{:06}) vcan0 110#{:016X}\n", 1_700_000_000 + k / 1000, (k % 1000) * 1000, k);
    }
    std::fs::write(&log, text).unwrap();
    let o = std::process::Command::new(bin)
        .args(["replay", log.to_str().unwrap(), "--can-interface", "null", "--json", "--sched-fifo", "80"])
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&log);
    let r: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or(serde_json::json!({"error": String::from_utf8_lossy(&o.stderr)}));
    println!("replay {seconds} s at 1x: {r}");
    r
}

fn main() {
    // zenoh's runtimes as the binary sets them (`zenoh_io::RUNTIME`) unless
    // `ZENOH_RUNTIME` is given; read once, so set before any session.
    // SAFETY: no other thread exists yet.
    unsafe { roller_hil::io::zenoh_io::use_default_runtime() };
    let runtime = std::env::var("ZENOH_RUNTIME").unwrap_or_default();
    let seconds: u64 = std::env::var("ROLLER_BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    let rec = recorder_throughput();
    let tcp = tcp_loopback_floor(seconds.min(20));
    let handoff = handoff_floor(seconds.min(20), 0);
    let handoff_spin = handoff_floor(seconds.min(20), 50_000);
    let z = zenoh_latency(seconds.min(20));
    let cz = can_over_zenoh_latency(seconds.min(20));
    let ratio = cz["p50_us"].as_f64().unwrap_or(f64::NAN) / z["p50_us"].as_f64().unwrap_or(f64::NAN);
    println!("CAN over zenoh p50 / raw zenoh p50, same run: {ratio:.2}");
    let bp = bridge_path_latency(seconds.min(20), 0, false);
    println!("the same, the publisher anticipating each tick in a 50 µs window ([loop] spin_us = 50):");
    let bp_spin = bridge_path_latency(seconds.min(20), 50_000, false);
    // The same two on zenoh's low-latency transport: the difference is the
    // hand-off from the sending thread to zenoh's TX task.
    LOW_LATENCY.store(true, std::sync::atomic::Ordering::Relaxed);
    println!("low-latency transport (QoS off):");
    let zl = zenoh_latency(seconds.min(20));
    let czl = can_over_zenoh_latency(seconds.min(20));
    let ratio_l = czl["p50_us"].as_f64().unwrap_or(f64::NAN) / zl["p50_us"].as_f64().unwrap_or(f64::NAN);
    println!("CAN over zenoh p50 / raw zenoh p50, low-latency transport, same run: {ratio_l:.2}");
    let bpl = bridge_path_latency(seconds.min(20), 0, false);
    let rp = replay_timing(seconds);
    // Last: the loop real-time as a rig bridge runs it, which holds
    // cpu_dma_latency at 0 for the rest of the process.
    LOW_LATENCY.store(false, std::sync::atomic::Ordering::Relaxed);
    PORT_SHIFT.store(100, std::sync::atomic::Ordering::Relaxed);
    println!(
        "the loop SCHED_FIFO 80 with cpu_dma_latency 0 ([realtime] sched_fifo_priority = 80), sleeping and anticipating:"
    );
    let bp_rt = bridge_path_latency(seconds.min(20), 0, true);
    let bp_rt_spin = bridge_path_latency(seconds.min(20), 50_000, true);
    println!("with cpu_dma_latency 0 held, the raw paths and floors:");
    let z_rt = zenoh_latency(seconds.min(20));
    let cz_rt = can_over_zenoh_latency(seconds.min(20));
    let ratio_rt = cz_rt["p50_us"].as_f64().unwrap_or(f64::NAN) / z_rt["p50_us"].as_f64().unwrap_or(f64::NAN);
    println!("CAN over zenoh p50 / raw zenoh p50, cpu_dma_latency 0, same run: {ratio_rt:.2}");
    let tcp_rt = tcp_loopback_floor(seconds.min(20));
    let handoff_rt = handoff_floor(seconds.min(20), 0);
    let doc = serde_json::json!({"bench": "transport", "zenoh_runtime": runtime,
        "zenoh_latency": z, "can_over_zenoh_latency": cz,
        "can_over_zenoh_vs_raw_p50_ratio": ratio, "bridge_path": bp, "bridge_path_anticipating": bp_spin,
        "low_latency_transport": {"zenoh_latency": zl, "can_over_zenoh_latency": czl,
            "can_over_zenoh_vs_raw_p50_ratio": ratio_l, "bridge_path": bpl},
        "floors": {"tcp_loopback": tcp, "thread_handoff": handoff, "thread_handoff_anticipating": handoff_spin},
        "realtime_loop": {"bridge_path": bp_rt, "bridge_path_anticipating": bp_rt_spin,
            "zenoh_latency": z_rt, "can_over_zenoh_latency": cz_rt, "can_over_zenoh_vs_raw_p50_ratio": ratio_rt,
            "floors": {"tcp_loopback": tcp_rt, "thread_handoff": handoff_rt}},
        "recorder": rec, "replay": rp});
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/results");
    let _ = std::fs::create_dir_all(&dir);
    std::fs::write(dir.join("transport.json"), format!("{doc:#}\n")).unwrap();
}
