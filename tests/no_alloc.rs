//! `Simulator::step_tick` allocates nothing after construction.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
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
        let before = ALLOCS.load(Ordering::Relaxed);
        for _ in 0..3000 {
            std::hint::black_box(sim.step_tick().unwrap());
        }
        let after = ALLOCS.load(Ordering::Relaxed);
        assert_eq!(after - before, 0, "{sc}: {} allocations in 3000 ticks", after - before);
    }
}
