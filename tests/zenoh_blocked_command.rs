//! A rig command waits up to a second for the loop's ack. The binary hands
//! all of zenoh's runtimes to one worker thread (`zenoh_io::RUNTIME`), so a
//! wait inside zenoh's query callback would stall the whole session: no
//! samples out, no status replies. The wait runs on its own thread; this
//! holds the session to that with a command nobody ever acknowledges.
//! Its own test binary: `ZENOH_RUNTIME` is read once per process.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crossbeam::queue::ArrayQueue;
use roller_hil::config::launch::ZenohSettings;
use roller_hil::io::zenoh_io::{self, RigZenoh, ZenohCounters, ZenohEnds};
use roller_hil::rt::runloop::TickRecord;
use zenoh::Wait;

fn record(tick: u64) -> TickRecord {
    let mut r = TickRecord { wake_ns: roller_hil::rt::clock::now_ns(), ..Default::default() };
    (r.outputs.tick, r.outputs.t_s) = (tick, tick as f64 * 1e-3);
    r
}

#[test]
fn an_unacknowledged_rig_command_leaves_samples_and_status_flowing() {
    // SAFETY: the harness runs this binary's one test; no other thread
    // reads the environment while it is set, before any zenoh session.
    unsafe { zenoh_io::use_default_runtime() };
    let port = 20_000 + (std::process::id() % 20_000) as u16 + 17;
    let s = ZenohSettings::peer(vec![format!("tcp/127.0.0.1:{port}")], vec![], "blk");
    let session = zenoh_io::open(&s).unwrap();
    let (mut ticks, ticks_rx) = roller_hil::rt::ring::ring(4096);
    let (ingest, _ingest_rx) = rtrb::RingBuffer::new(8);
    // The loop's ends of the command rings: kept, never served.
    let (commands, _commands_rx) = rtrb::RingBuffer::new(8);
    let (_acks_tx, acks) = rtrb::RingBuffer::new(8);
    let rig = RigZenoh { commands, acks, docs: Arc::new(ArrayQueue::new(8)) };
    let ends = ZenohEnds { ticks: ticks_rx, ingest, rig: Some(rig) };
    let (stop, counters) = (Arc::new(AtomicBool::new(false)), Arc::new(ZenohCounters::default()));
    let statuses = Arc::new(ArrayQueue::new(8));
    let (st, c, sp) = (Arc::clone(&statuses), Arc::clone(&counters), Arc::clone(&stop));
    let publisher = std::thread::spawn(move || zenoh_io::run(session, s, ends, st, c, sp));

    let client = common::zenoh_peer(None, Some(port));
    let samples = client
        .declare_subscriber("roller/blk/seat/accel")
        .with(zenoh::handlers::FifoChannel::new(10_000))
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let command = client.get("roller/blk/rig/command?cmd=start").timeout(Duration::from_secs(10)).wait().unwrap();
    let command_answered = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&command_answered);
    let answered = std::thread::spawn(move || {
        let reply = command.recv().unwrap();
        flag.store(true, Ordering::SeqCst);
        reply.result().is_err()
    });
    // While the command waits for its ack: 300 ticks of samples and a status query.
    std::thread::sleep(Duration::from_millis(50));
    for tick in 0..300 {
        ticks.push(record(tick)).unwrap();
        ticks.notify();
        std::thread::sleep(Duration::from_millis(1));
    }
    let status = client.get("roller/blk/status").timeout(Duration::from_secs(10)).wait().unwrap();
    let status_ok = status.recv().map(|r| r.result().is_ok()).unwrap_or(false);
    let status_before_command = !command_answered.load(Ordering::SeqCst);
    let received_while_pending = samples.drain().count();
    let refused = answered.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    ticks.notify();
    publisher.join().unwrap().unwrap();

    // Unacknowledged, the command is refused once its ack window (1 s) is
    // over; the status query went out about 350 ms after it. A session
    // stalled by the wait answers the status only after the command.
    assert!(refused, "a command nobody acknowledges must be answered with an error");
    assert!(status_ok, "the status query got no reply");
    assert!(status_before_command, "the status was answered only after the waiting command");
    // The samples reached the subscriber while the command waited (the
    // last few may still be in flight).
    assert!(received_while_pending >= 290, "{received_while_pending} of 300 samples received while the command waited");
}
