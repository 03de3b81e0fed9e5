//! Fuzz target: The DBC loader: any text is a database or an error naming the line.
//! The body is `roller_hil::fuzzing::dbc`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::dbc(data));
