//! Fuzz target: A rig description (`rig/xs120.toml`), and a scenario on it.
//! The body is `roller_hil::fuzzing::toml_rig`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::toml_rig(data));
