//! Fuzz target: `replay FILE.mcap`: a recording as events.
//! The body is `roller_hil::fuzzing::mcap_replay`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::mcap_replay(data));
