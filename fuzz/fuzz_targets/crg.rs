//! Fuzz target: An OpenCRG road (text and binary formats), then its two tracks.
//! The body is `roller_hil::fuzzing::crg`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::crg(data));
