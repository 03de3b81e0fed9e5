//! Fuzz target: CAN input validation and decode: any frame is accepted (E2E checked) or rejected with a reason; accepted rig commands go through the rig link.
//! The body is `roller_hil::fuzzing::can_inputs`, which tests/fuzz_regressions.rs
//! also runs on every kept input.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| roller_hil::fuzzing::can_inputs(data));
