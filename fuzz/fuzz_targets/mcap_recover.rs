//! Fuzz target: `recover`: whatever it salvages must be a complete, readable MCAP.
//! The body is `roller_hil::fuzzing::mcap_recover`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::mcap_recover(data));
