#![allow(dead_code)]
//! Shared helpers for the integration tests.

use roller_hil::config::rig;
use roller_hil::model::{MountKind, Params, Scenario, Simulator, TickOutputs};
use roller_hil::session::{self, TerrainSource};

pub fn preset(name: &str) -> (Params, Scenario) {
    let (p, _, s) = rig::embedded(name).expect("embedded presets parse");
    (p, s)
}

pub fn sim(name: &str, mount: MountKind, seed: u64, duration_s: f64) -> Simulator {
    let (p, s) = preset(name);
    session::build(&p, &s, mount, TerrainSource::Synthetic { seed }, duration_s).expect("session builds")
}

/// Steps `ticks` ticks and collects the outputs; panics on a model fault.
pub fn run(sim: &mut Simulator, ticks: u64) -> Vec<TickOutputs> {
    (0..ticks).map(|_| sim.step_tick().expect("no model fault")).collect()
}

pub fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_roller-hil"))
}

pub fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("roller-hil-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}
