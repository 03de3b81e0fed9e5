//! Fuzz target: The calibration file, published figures and comparison tolerances.
//! The body is `roller_hil::fuzzing::toml_other`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::toml_other(data));
