//! Fuzz target: The CAN-over-zenoh batch layout.
//! The body is `roller_hil::fuzzing::tunnel`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::tunnel(data));
