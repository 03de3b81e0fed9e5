//! CAN over zenoh as a bus: two nodes on loopback see each other's frames
//! in order and never their own, error reports arrive as bus-off, a
//! malformed sample is counted with the frames before its bad record kept,
//! and `replay --can-interface zenoh:<bus>` puts a candump log on it.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::time::{Duration, Instant};

use roller_hil::can::{Frame, tunnel};
use roller_hil::io::bus::{Bus, RxItem};
use roller_hil::io::zenoh_bus::{Delivery, ZenohBus};
use zenoh::Wait;

/// What `bus` receives until it holds `n` items (or the liveness deadline
/// passes: not a speed target; under load delivery can take seconds), and
/// then for `settle_s` more, so that an extra item would show.
fn drain_n(bus: &ZenohBus, n: usize, settle_s: f64) -> Vec<RxItem> {
    let mut got = Vec::new();
    let mut items = [RxItem::Error { bus_off: false }; 32];
    let t0 = Instant::now();
    while got.len() < n && t0.elapsed() < Duration::from_secs(20) {
        let k = bus.recv_batch(Duration::from_millis(20), &mut items).unwrap();
        got.extend_from_slice(&items[..k]);
    }
    got.extend(drain(bus, settle_s));
    got
}

/// Everything `bus` receives within `for_s`.
fn drain(bus: &ZenohBus, for_s: f64) -> Vec<RxItem> {
    let mut got = Vec::new();
    let mut items = [RxItem::Error { bus_off: false }; 32];
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < for_s {
        let n = bus.recv_batch(Duration::from_millis(20), &mut items).unwrap();
        got.extend_from_slice(&items[..n]);
    }
    got
}

#[test]
fn two_nodes_see_each_others_frames_in_order_and_never_their_own() {
    let port = 40_000 + (std::process::id() % 5_000) as u16 * 2;
    let (sa, sb) = (common::zenoh_peer(Some(port), None), common::zenoh_peer(None, Some(port)));
    // a sends a burst: lossless, so a loaded machine cannot drop a frame
    // (a lossy sender would, by design; the bridge's receivers count it).
    let a = ZenohBus::open(&sa, "roller/bt", "can0", Delivery::Lossless).unwrap();
    let b = ZenohBus::open(&sb, "roller/bt", "can0", Delivery::Lossy).unwrap();
    let other = ZenohBus::open(&sb, "roller/bt", "can1", Delivery::Lossy).unwrap();
    assert_eq!(a.name(), "zenoh:can0");
    std::thread::sleep(Duration::from_millis(500));

    let frames: Vec<Frame> = (0..200u32).map(|k| Frame::new(0x120 + k % 4, false, false, &k.to_le_bytes())).collect();
    for chunk in frames.chunks(5) {
        assert_eq!(a.send_batch(chunk).0, chunk.len());
    }
    a.send(&Frame::new(0x1ABC_DEF0, true, false, &[1, 2, 3])).unwrap();
    a.send_bus_off().unwrap();
    b.send(&Frame::new(0x140, false, false, &[7; 8])).unwrap();

    let at_b = drain_n(&b, 202, 0.2);
    let mut want: Vec<RxItem> = frames.iter().map(|f| RxItem::Frame(*f)).collect();
    want.push(RxItem::Frame(Frame::new(0x1ABC_DEF0, true, false, &[1, 2, 3])));
    want.push(RxItem::Error { bus_off: true });
    assert_eq!(at_b, want, "b receives a's frames, in order, and the bus-off report; not its own");
    assert_eq!(
        drain_n(&a, 1, 0.2),
        [RxItem::Frame(Frame::new(0x140, false, false, &[7; 8]))],
        "a receives only b's frame"
    );
    assert!(drain(&other, 0.1).is_empty(), "another bus name is another bus");

    // A sample with two good frames, then a record with a bad length.
    let mut bytes = Vec::new();
    tunnel::begin(&mut bytes);
    tunnel::push_frame(&mut bytes, &Frame::new(0x130, false, false, &[1; 8]));
    tunnel::push_frame(&mut bytes, &Frame::new(0x131, false, false, &[2; 8]));
    bytes.extend_from_slice(&[0, 0x32, 0x01, 0, 0, 0, 9]);
    sa.put("roller/bt/can/can0", bytes).wait().unwrap();
    sa.put("roller/bt/can/can0", b"garbage".to_vec()).wait().unwrap();
    let got = drain_n(&b, 2, 0.3);
    assert_eq!(
        got,
        [
            RxItem::Frame(Frame::new(0x130, false, false, &[1; 8])),
            RxItem::Frame(Frame::new(0x131, false, false, &[2; 8]))
        ]
    );
    assert_eq!(b.bad_payloads(), 2);
    assert_eq!(b.overflowed(), 0);

    // Nothing pending: a receive returns nothing, after sleeping on the
    // condition variable for its timeout (a lower bound, which noise cannot
    // break: returning at once would make the RX thread spin).
    let mut one = [RxItem::Error { bus_off: false }; 4];
    let t0 = Instant::now();
    assert_eq!(b.recv_batch(Duration::from_millis(50), &mut one).unwrap(), 0);
    let waited = t0.elapsed();
    assert!(waited >= Duration::from_millis(45), "returned after {waited:?}");
    assert_eq!(b.recv_batch(Duration::ZERO, &mut one).unwrap(), 0);
}

/// `deliver_to` hands the items already queued and every later one to its
/// handler, in order, on zenoh's thread (no RX thread); `stop_delivery`
/// queues them for `recv_batch` again. Why: the bridge's RX work runs in
/// zenoh's callback instead of a thread woken per sample.
#[test]
fn a_delivering_bus_hands_queued_and_later_frames_to_its_handler_in_order() {
    // Ports of their own: the tests of this file run at once.
    let port = 50_000 + (std::process::id() % 5_000) as u16 * 2;
    let (sa, sb) = (common::zenoh_peer(Some(port), None), common::zenoh_peer(None, Some(port)));
    let a = ZenohBus::open(&sa, "roller/bd", "can0", Delivery::Lossless).unwrap();
    let b = ZenohBus::open(&sb, "roller/bd", "can0", Delivery::Lossy).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let frame = |k: u32| Frame::new(0x120 + k % 4, false, false, &k.to_le_bytes());
    for chunk in (0..40).map(frame).collect::<Vec<_>>().chunks(4) {
        assert_eq!(a.send_batch(chunk).0, chunk.len());
    }
    // Some or all of the first 40 are queued before the handler is set.
    std::thread::sleep(Duration::from_millis(200));
    let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink = std::sync::Arc::clone(&got);
    let threads = std::sync::Arc::new(std::sync::Mutex::new(std::collections::HashSet::new()));
    let seen = std::sync::Arc::clone(&threads);
    let here = std::thread::current().id();
    let handler: roller_hil::io::bus::RxHandler = Box::new(move |items| {
        sink.lock().unwrap().extend_from_slice(items);
        seen.lock().unwrap().insert(std::thread::current().id());
    });
    assert!(b.deliver_to(handler).is_ok(), "a zenoh bus delivers on its own thread");
    assert_eq!(a.send_batch(&(40..100).map(frame).collect::<Vec<_>>()).0, 60);
    let t0 = Instant::now();
    // A liveness deadline, not a speed target.
    while got.lock().unwrap().len() < 100 && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let want: Vec<RxItem> = (0..100).map(|k| RxItem::Frame(frame(k))).collect();
    assert_eq!(*got.lock().unwrap(), want, "queued frames first, then the later ones, in order");
    assert!(threads.lock().unwrap().iter().any(|t| *t != here), "later frames arrive on zenoh's thread");
    let mut none = [RxItem::Error { bus_off: false }; 4];
    assert_eq!(b.recv_batch(Duration::ZERO, &mut none).unwrap(), 0, "nothing is queued while delivering");

    b.stop_delivery();
    a.send(&frame(100)).unwrap();
    assert_eq!(drain_n(&b, 1, 0.2), [RxItem::Frame(frame(100))], "queued again after stop_delivery");
    assert_eq!(got.lock().unwrap().len(), 100, "the handler sees nothing after stop_delivery");
}

#[test]
fn replay_puts_a_candump_log_on_the_zenoh_bus_in_order_at_its_recorded_pace() {
    let port = 40_001 + (std::process::id() % 5_000) as u16 * 2;
    let s = common::zenoh_peer(Some(port), None);
    let bus = ZenohBus::open(&s, "roller/rp", "can0", Delivery::Lossy).unwrap();
    let dir = std::env::temp_dir().join(format!("roller-hil-test-{}-zreplay", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("two.log");
    let text: String = (0..2000u64)
        .map(|k| format!("({}.{:06}) can0 110#{:016X}\n", 1_700_000_000 + k / 1000, (k % 1000) * 1000, k))
        .collect();
    std::fs::write(&log, text).unwrap();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_roller-hil"))
        .args([
            "replay",
            log.to_str().unwrap(),
            "--can-interface",
            "zenoh:can0",
            "--zenoh-connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--rig-id",
            "rp",
            "--json",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let got = drain(&bus, 3.0);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["can_sent"], 2000);
    let err = summary["duration_error_s"].as_f64().unwrap();
    assert!(err.abs() < 0.05, "2 s of frames took {err:+.3} s too long or short");
    // The session may connect after the first few frames left; from the
    // first one received, every frame arrives, in order, with its payload.
    let seq: Vec<u64> = got
        .iter()
        .map(|i| match i {
            RxItem::Frame(f) if f.id == 0x110 => u64::from_be_bytes(f.data[..8].try_into().unwrap()),
            other => panic!("unexpected {other:?}"),
        })
        .collect();
    assert!(seq.len() >= 1500, "only {} of 2000 frames arrived", seq.len());
    let first = seq[0];
    assert_eq!(seq, (first..2000).collect::<Vec<_>>());
}

/// Two sessions on zenoh's low-latency transport (`[zenoh] low_latency`):
/// frames cross between them in order, with nothing lost, as on the
/// default transport.
#[test]
fn low_latency_sessions_carry_can_frames_in_order() {
    use roller_hil::config::launch::ZenohSettings;
    let port = 40_002 + (std::process::id() % 5_000) as u16 * 2;
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut a = ZenohSettings::peer(vec![ep.clone()], vec![], "ll");
    let mut b = ZenohSettings::peer(vec![], vec![ep], "ll");
    a.low_latency = true;
    b.low_latency = true;
    let (sa, sb) = (roller_hil::io::zenoh_io::open(&a).unwrap(), roller_hil::io::zenoh_io::open(&b).unwrap());
    let tx = ZenohBus::open(&sa, "roller/ll", "can0", Delivery::Lossless).unwrap();
    let rx = ZenohBus::open(&sb, "roller/ll", "can0", Delivery::Lossy).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let frames: Vec<Frame> = (0..300u32).map(|k| Frame::new(0x200, false, false, &k.to_le_bytes())).collect();
    for chunk in frames.chunks(4) {
        assert_eq!(tx.send_batch(chunk).0, chunk.len());
        std::thread::sleep(Duration::from_micros(500));
    }
    let got = drain_n(&rx, frames.len(), 0.2);
    let want: Vec<RxItem> = frames.iter().map(|f| RxItem::Frame(*f)).collect();
    assert_eq!(got, want, "every frame, in order");
}
