//! `Simulator::step_tick` allocates nothing after construction.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::alloc::{GlobalAlloc, Layout, System};

struct Counting;

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = loop_thread::ON_THIS_THREAD.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        let _ = loop_thread::ON_THIS_THREAD.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_tick_does_not_allocate() {
    for (sc, m) in
        [("travel", roller_hil::model::MountKind::Pneumatic), ("compact-28", roller_hil::model::MountKind::Hydraulic)]
    {
        let mut sim = common::sim(sc, m, 1, 10.0);
        sim.step_tick().unwrap();
        // Counted per thread: tests run in parallel.
        let before = loop_thread::ON_THIS_THREAD.with(std::cell::Cell::get);
        for _ in 0..3000 {
            std::hint::black_box(sim.step_tick().unwrap());
        }
        let after = loop_thread::ON_THIS_THREAD.with(std::cell::Cell::get);
        assert_eq!(after - before, 0, "{sc}: {} allocations in 3000 ticks", after - before);
    }
}

mod loop_thread {
    //! The loop itself: allocations on the loop's thread do not grow with
    //! the number of ticks (start-up allocates the same in both runs).

    use std::cell::Cell;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
    use roller_hil::can::outputs::OutputEncoder;
    use roller_hil::io::bridge::QueueIo;
    use roller_hil::io::bus::BusCounters;
    use roller_hil::rt::pacing::OverrunPolicy;
    use roller_hil::rt::runloop::{self, LoopConfig};

    thread_local! {
        pub static ON_THIS_THREAD: Cell<u64> = const { Cell::new(0) };
    }

    fn loop_allocations(ticks: u64, with_rig: bool) -> u64 {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let mut names: Vec<String> =
            roller_hil::can::outputs::ALL_OUTPUT_MESSAGES.iter().map(|s| s.to_string()).collect();
        if with_rig {
            names.extend((1..=4).map(|n| format!("RIG_SETPOINT_{n}")));
        }
        let enc = OutputEncoder::new(&db, &names, 1.0).unwrap();
        let (tx, _tx_rx) = roller_hil::io::bus::tx_ring(64);
        let (mut rx, rx_cons) = rtrb::RingBuffer::new(64);
        let mut io = QueueIo::new(enc, &db, tx, rx_cons, Arc::new(BusCounters::default()), super::kin(), 50);
        let feeding = Arc::new(AtomicBool::new(with_rig));
        let mut feeder = None;
        if with_rig {
            let rig =
                roller_hil::config::shaker::parse_shaker("r", roller_hil::config::shaker::EMBEDDED_SHAKER).unwrap();
            let (p, _, _) = roller_hil::config::rig::embedded("travel").unwrap();
            let mounts = roller_hil::analysis::kinematics::sensors_at(
                roller_hil::model::dynamics::Geometry::new(&p).floor_sensor_xy_m(),
            );
            io = io.with_rig(roller_hil::can::rig_link::RigLink::new(&db, &rig, &mounts, 1e-3, false).unwrap());
            // With the input log of a recording session, which fills and overflows too.
            // (Nobody reads it: pushes beyond 256 take the counted-drop path.)
            let (log, _) = rtrb::RingBuffer::new(256);
            io = io.with_input_log(log);
            // The rig's frames, decoded as the RX thread would hand them over,
            // and a command now and then (answered with an ack frame).
            let mut dec = roller_hil::can::inputs::InputDecoder::new(db.clone());
            let mut frames = Vec::new();
            for k in 0..64u8 {
                for name in [
                    "RIG_HEARTBEAT",
                    "RIG_FEEDBACK_1",
                    "RIG_FEEDBACK_2",
                    "RIG_FEEDBACK_3",
                    "RIG_FEEDBACK_4",
                    "RIG_FLOOR_ACCEL_A",
                    "RIG_FLOOR_ACCEL_B",
                    "RIG_SEAT_ACCEL",
                    "RIG_COMMAND",
                ] {
                    let m = db.message(name).unwrap();
                    let mut v = vec![0.0; m.signals.len()];
                    if let Some(i) = m.signal_index("Command") {
                        v[i] = 2.0;
                    }
                    frames.push(dec.accept(&m.encode(&v, k % 16).0).unwrap());
                }
            }
            let on = Arc::clone(&feeding);
            let mut q = std::mem::replace(&mut rx, rtrb::RingBuffer::new(1).0);
            feeder = Some(std::thread::spawn(move || {
                let mut k = 0;
                while on.load(std::sync::atomic::Ordering::Relaxed) {
                    for _ in 0..9 {
                        let _ = q.push(frames[k % frames.len()]);
                        k += 1;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
            }));
        }
        let (records, mut records_rx) = roller_hil::rt::ring::ring(16);
        // A consumer asleep on the records ring, as zenoh's publisher is:
        // each tick's notify is a real wake-up, and it must not allocate.
        let waiting = Arc::new(std::sync::atomic::AtomicBool::new(true));
        let waiting2 = Arc::clone(&waiting);
        let waiter = std::thread::spawn(move || {
            let mut woken = 0u64;
            while waiting2.load(std::sync::atomic::Ordering::Relaxed) {
                while records_rx.pop().is_some() {
                    woken += 1;
                }
                records_rx.wait(std::time::Duration::from_millis(50));
            }
            woken
        });
        let (mut statuses, _statuses_rx) = rtrb::RingBuffer::new(4);
        let mut sim = super::common::sim("travel", roller_hil::model::MountKind::Rubber, 1, 10.0);
        let cfg = LoopConfig {
            period_ns: 1_000_000,
            policy: OverrunPolicy::CatchUp,
            max_ticks: Some(ticks),
            status_every_ticks: 100,
            start_delay_ns: 0,
            fast: false,
            // The spinning wake-up is on the checked path too.
            spin_ns: 50_000,
        };
        let stop = AtomicBool::new(false);
        let feeding2 = Arc::clone(&feeding);
        let n = std::thread::spawn(move || {
            let feeding = feeding2;
            let before = ON_THIS_THREAD.with(Cell::get);
            // Queues fill up and overflow: the drop path must not allocate either.
            let r = runloop::run(&mut sim, &cfg, &mut io, &mut [records], Some(&mut statuses), &stop);
            let after = ON_THIS_THREAD.with(Cell::get);
            assert_eq!(r.ticks, ticks);
            feeding.store(false, std::sync::atomic::Ordering::Relaxed);
            after - before
        })
        .join()
        .unwrap();
        if let Some(f) = feeder {
            f.join().unwrap();
        }
        waiting.store(false, std::sync::atomic::Ordering::Relaxed);
        assert!(waiter.join().unwrap() > 0, "the waiting consumer saw no record");
        n
    }

    #[test]
    fn the_loop_allocates_nothing_per_tick() {
        let (short, long) = (loop_allocations(300, false), loop_allocations(900, false));
        assert_eq!(short, long, "600 more ticks made {} more allocations", long as i64 - short as i64);
    }

    #[test]
    fn the_loop_driving_a_shaker_rig_allocates_nothing_per_tick() {
        let (short, long) = (loop_allocations(300, true), loop_allocations(900, true));
        assert_eq!(short, long, "600 more ticks made {} more allocations", long as i64 - short as i64);
    }
}

fn kin() -> roller_hil::analysis::kinematics::FloorKinematics {
    let (p, _, _) = roller_hil::config::rig::embedded("travel").unwrap();
    roller_hil::analysis::kinematics::FloorKinematics::new(roller_hil::analysis::kinematics::sensors_at(
        roller_hil::model::dynamics::Geometry::new(&p).floor_sensor_xy_m(),
    ))
    .unwrap()
}
