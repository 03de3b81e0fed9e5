//! Every input the fuzzers found a crash, hang or runaway allocation with,
//! kept under `fuzz/regressions/<target>/` once fixed, run through the same
//! target body (`roller_hil::fuzzing`) on the stable toolchain: a parser
//! that breaks on one of them again fails here, nightly or not.
//!
//! A runaway allocation does not fail by itself here (Linux hands out
//! gigabytes of virtual memory, and the parse then fails on the short
//! input), so this binary's allocator records the largest single request,
//! and an input whose largest exceeds the fuzzers' `-malloc_limit_mb`
//! fails.
#![allow(clippy::unwrap_used)] // tests fail loudly by design

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use roller_hil::fuzzing;

/// fuzz/run.sh's `-malloc_limit_mb=256`.
const MALLOC_LIMIT_BYTES: usize = 256 << 20;

/// The largest single allocation request since the last reset.
static LARGEST: AtomicUsize = AtomicUsize::new(0);

struct Recording;

// SAFETY: every call goes straight to `System`; the wrapper only records sizes.
unsafe impl GlobalAlloc for Recording {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: the caller's contract is `System`'s.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Recording = Recording;

fn target(name: &str) -> fn(&[u8]) {
    match name {
        "can_inputs" => fuzzing::can_inputs,
        "candump_line" => fuzzing::candump_line,
        "crg" => fuzzing::crg,
        "csv_record" => fuzzing::csv_record,
        "dbc" => fuzzing::dbc,
        "mcap_inputs" => fuzzing::mcap_inputs,
        "mcap_recover" => fuzzing::mcap_recover,
        "mcap_replay" => fuzzing::mcap_replay,
        "terrain_csv" => fuzzing::terrain_csv,
        "toml_launch" => fuzzing::toml_launch,
        "toml_other" => fuzzing::toml_other,
        "toml_rig" => fuzzing::toml_rig,
        "toml_scenario" => fuzzing::toml_scenario,
        "toml_shaker" => fuzzing::toml_shaker,
        "toml_terrain" => fuzzing::toml_terrain,
        "tunnel" => fuzzing::tunnel,
        "zenoh_payload" => fuzzing::zenoh_payload,
        other => panic!("fuzz/regressions/{other}: no such fuzz target"),
    }
}

#[test]
fn every_kept_fuzz_input_is_handled_without_a_panic() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions");
    let mut n = 0;
    for dir in std::fs::read_dir(&root).unwrap() {
        let dir = dir.unwrap().path();
        let run = target(dir.file_name().unwrap().to_str().unwrap());
        for input in std::fs::read_dir(&dir).unwrap() {
            let input = input.unwrap().path();
            eprintln!("{}", input.display());
            let bytes = std::fs::read(&input).unwrap();
            LARGEST.store(0, Ordering::Relaxed);
            run(&bytes);
            let largest = LARGEST.load(Ordering::Relaxed);
            assert!(
                largest <= MALLOC_LIMIT_BYTES,
                "{}: one allocation of {largest} bytes (the fuzzers' limit is {MALLOC_LIMIT_BYTES})",
                input.display()
            );
            n += 1;
        }
    }
    assert!(n > 0, "no kept inputs under {}", root.display());
}
