//! Fuzz target: A scenario file on the embedded rig and terrain classes.
//! The body is `roller_hil::fuzzing::toml_scenario`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::toml_scenario(data));
