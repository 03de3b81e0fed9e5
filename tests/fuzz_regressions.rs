//! Every input the fuzzers found a crash, hang or runaway allocation with,
//! kept under `fuzz/regressions/<target>/` once fixed, run through the same
//! target body (`roller_hil::fuzzing`) on the stable toolchain: a parser
//! that breaks on one of them again fails here, nightly or not.
#![allow(clippy::unwrap_used)] // tests fail loudly by design

use roller_hil::fuzzing;

fn target(name: &str) -> fn(&[u8]) {
    match name {
        "can_inputs" => fuzzing::can_inputs,
        "candump_line" => fuzzing::candump_line,
        "crg" => fuzzing::crg,
        "csv_record" => fuzzing::csv_record,
        "dbc" => fuzzing::dbc,
        "mcap_inputs" => fuzzing::mcap_inputs,
        "mcap_recover" => fuzzing::mcap_recover,
        "mcap_replay" => fuzzing::mcap_replay,
        "terrain_csv" => fuzzing::terrain_csv,
        "toml_launch" => fuzzing::toml_launch,
        "toml_other" => fuzzing::toml_other,
        "toml_rig" => fuzzing::toml_rig,
        "toml_scenario" => fuzzing::toml_scenario,
        "toml_shaker" => fuzzing::toml_shaker,
        "toml_terrain" => fuzzing::toml_terrain,
        "tunnel" => fuzzing::tunnel,
        "zenoh_payload" => fuzzing::zenoh_payload,
        other => panic!("fuzz/regressions/{other}: no such fuzz target"),
    }
}

#[test]
fn every_kept_fuzz_input_is_handled_without_a_panic() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions");
    let mut n = 0;
    for dir in std::fs::read_dir(&root).unwrap() {
        let dir = dir.unwrap().path();
        let run = target(dir.file_name().unwrap().to_str().unwrap());
        for input in std::fs::read_dir(&dir).unwrap() {
            let input = input.unwrap().path();
            eprintln!("{}", input.display());
            run(&std::fs::read(&input).unwrap());
            n += 1;
        }
    }
    assert!(n > 0, "no kept inputs under {}", root.display());
}
