//! Fuzz target: Scalar samples (JSON and binary) and rig commands as zenoh carries them.
//! The body is `roller_hil::fuzzing::zenoh_payload`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::zenoh_payload(data));
