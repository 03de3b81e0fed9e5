//! Fuzz target: A `candump -L` log, line by line and whole.
//! The body is `roller_hil::fuzzing::candump_line`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::candump_line(data));
