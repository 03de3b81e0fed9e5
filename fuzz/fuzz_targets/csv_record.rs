//! Fuzz target: The named-column CSV record (`analyze`, `compare`, `replay FILE.csv`, drive targets).
//! The body is `roller_hil::fuzzing::csv_record`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::csv_record(data));
