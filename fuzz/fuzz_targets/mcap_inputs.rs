//! Fuzz target: `run --inputs FILE.mcap`: the loop's input log, or the raw ingest samples of older recordings.
//! The body is `roller_hil::fuzzing::mcap_inputs`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::mcap_inputs(data));
