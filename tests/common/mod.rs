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

/// Every message payload of an MCAP file, by topic, in file order.
pub fn topic_payloads(path: &std::path::Path) -> std::collections::BTreeMap<String, Vec<Vec<u8>>> {
    let bytes = std::fs::read(path).unwrap();
    let mut out: std::collections::BTreeMap<String, Vec<Vec<u8>>> = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        out.entry(m.channel.topic.clone()).or_default().push(m.data.to_vec());
    }
    out
}

/// A zenoh peer on loopback: multicast scouting off, listening on `listen`
/// and connecting to `connect` (ports on 127.0.0.1), nothing else.
pub fn zenoh_peer(listen: Option<u16>, connect: Option<u16>) -> zenoh::Session {
    use zenoh::Wait;
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let eps = |p: Option<u16>| p.map(|p| format!("[\"tcp/127.0.0.1:{p}\"]")).unwrap_or("[]".into());
    c.insert_json5("listen/endpoints", &eps(listen)).unwrap();
    c.insert_json5("connect/endpoints", &eps(connect)).unwrap();
    zenoh::open(c).wait().unwrap()
}

/// A `simulate` CSV cut down to `t_s` and the four floor columns (a drive
/// target without the model's setpoints, so no open-loop play).
pub fn floors_only(src: &std::path::Path, dst: &std::path::Path) {
    let rec = roller_hil::record::Record::from_csv("sim", &std::fs::read_to_string(src).unwrap()).unwrap();
    let cols: Vec<&[f64]> = (1..=4).map(|n| rec.column(&format!("floor{n}_accel_m_s2")).unwrap()).collect();
    let mut s = String::from("t_s,floor1_accel_m_s2,floor2_accel_m_s2,floor3_accel_m_s2,floor4_accel_m_s2\n");
    for k in 0..rec.len() {
        let f: Vec<String> = cols.iter().map(|c| c[k].to_string()).collect();
        s.push_str(&format!("{},{}\n", rec.t_s[k], f.join(",")));
    }
    std::fs::write(dst, s).unwrap();
}
