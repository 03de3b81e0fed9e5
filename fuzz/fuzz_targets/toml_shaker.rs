//! Fuzz target: A shaker rig description (`rig/shaker-4post.toml`).
//! The body is `roller_hil::fuzzing::toml_shaker`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::toml_shaker(data));
