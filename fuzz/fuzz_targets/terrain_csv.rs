//! Fuzz target: A measured road as CSV (`--terrain-file x.csv`).
//! The body is `roller_hil::fuzzing::terrain_csv`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::terrain_csv(data));
