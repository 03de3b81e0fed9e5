//! `Simulator::step_tick` allocates nothing after construction.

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
    for (sc, m) in [
        ("travel", roller_hil::model::MountKind::Pneumatic),
        ("compact-28", roller_hil::model::MountKind::Hydraulic),
    ] {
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

    use crossbeam::queue::ArrayQueue;
    use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
    use roller_hil::can::outputs::OutputEncoder;
    use roller_hil::io::bridge::QueueIo;
    use roller_hil::io::bus::BusCounters;
    use roller_hil::rt::pacing::OverrunPolicy;
    use roller_hil::rt::runloop::{self, LoopConfig};

    thread_local! {
        pub static ON_THIS_THREAD: Cell<u64> = const { Cell::new(0) };
    }

    fn loop_allocations(ticks: u64) -> u64 {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let names: Vec<String> = roller_hil::can::outputs::ALL_OUTPUT_MESSAGES.iter().map(|s| s.to_string()).collect();
        let enc = OutputEncoder::new(&db, &names, 1.0).unwrap();
        let tx = Arc::new(roller_hil::io::bus::TxQueue::new(64));
        let rx = Arc::new(ArrayQueue::new(8));
        let mut io = QueueIo::new(enc, &db, tx, rx, Arc::new(BusCounters::default()), super::kin(), 50);
        let records = ArrayQueue::new(16);
        let statuses = ArrayQueue::new(4);
        let mut sim = super::common::sim("travel", roller_hil::model::MountKind::Rubber, 1, 10.0);
        let cfg = LoopConfig { period_ns: 1_000_000, policy: OverrunPolicy::CatchUp, max_ticks: Some(ticks), status_every_ticks: 100, start_delay_ns: 0, fast: false };
        let stop = AtomicBool::new(false);
        std::thread::spawn(move || {
            let before = ON_THIS_THREAD.with(Cell::get);
            // Queues fill up and overflow: the drop path must not allocate either.
            let r = runloop::run(&mut sim, &cfg, &mut io, &[&records], Some(&statuses), &stop);
            let after = ON_THIS_THREAD.with(Cell::get);
            assert_eq!(r.ticks, ticks);
            after - before
        })
        .join()
        .unwrap()
    }

    #[test]
    fn the_loop_allocates_nothing_per_tick() {
        let (short, long) = (loop_allocations(300), loop_allocations(900));
        assert_eq!(short, long, "600 more ticks made {} more allocations", long as i64 - short as i64);
    }
}

fn kin() -> roller_hil::analysis::kinematics::FloorKinematics {
    let (p, _, _) = roller_hil::config::rig::embedded("travel").unwrap();
    roller_hil::analysis::kinematics::FloorKinematics::new(roller_hil::model::dynamics::Geometry::new(&p).floor_sensors()).unwrap()
}
