//! Recordings made once by the tool (`tools/make-fixtures.sh`) and checked
//! in: a 0.75 s rig session over CAN over zenoh (MCAP and the bridge's candump
//! log) and a measured-floor CSV. Their digests come from independent
//! readers (the PyPI `mcap` reader, line counts). A change that can no
//! longer read last month's recordings, replay them or reproduce them from
//! their input log fails here; a deliberate format change keeps a reader for
//! the old version.
#![allow(clippy::unwrap_used)] // tests fail loudly by design

mod common;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Stdio;
use std::time::Duration;

use common::{bin, tmpdir, topic_payloads};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

fn golden() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(data("golden/fixtures.json")).unwrap()).unwrap()
}

fn replay_json(args: &[&str]) -> serde_json::Value {
    let o = bin().arg("replay").args(args).arg("--json").output().unwrap();
    assert!(o.status.success(), "replay {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn recorded_mcap_reads_with_the_independent_readers_topic_counts() {
    let ours: BTreeMap<String, usize> =
        topic_payloads(&data("rig-session.mcap")).into_iter().map(|(t, v)| (t, v.len())).collect();
    let theirs: BTreeMap<String, usize> = serde_json::from_value(golden()["rig-session.mcap"].clone()).unwrap();
    assert_eq!(ours, theirs);
    assert!(ours["/seat/accel"] >= 700, "a 0.75 s session has {} ticks", ours["/seat/accel"]);
    assert!(ours["/loop/inputs"] > 1_000, "the rig's frames are in the input log");
}

#[test]
fn recorded_rig_session_replays_from_its_input_log_bit_for_bit() {
    let dir = tmpdir("fixture-inputs");
    let out = dir.join("b.mcap");
    let o = bin()
        .args(["run", "-q", data("rig-session.toml").to_str().unwrap(), "--can-interface", "null", "--fast"])
        .arg("--inputs")
        .arg(data("rig-session.mcap"))
        .arg("--record")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (topic_payloads(&data("rig-session.mcap")), topic_payloads(&out));
    let mut compared = 0;
    for topic in a.keys().filter(|t| {
        // /outputs carries the tick's wake-up lateness, which a replay cannot repeat.
        ["/rig/", "/loop/inputs", "/loop/schedule", "/seat", "/cab", "/measured", "/ingest"]
            .iter()
            .any(|p| t.starts_with(p))
    }) {
        assert_eq!(a[topic].len(), b.get(topic).map_or(0, Vec::len), "{topic}: message count");
        assert!(a[topic] == b[topic], "{topic}: payloads differ from the recording");
        compared += a[topic].len();
    }
    let setpoints = |m: &BTreeMap<String, Vec<Vec<u8>>>| -> Vec<Vec<u8>> {
        m["/can/tx"]
            .iter()
            .filter(|p| {
                let v: serde_json::Value = serde_json::from_slice(p).unwrap();
                v["id"].as_u64().is_some_and(|id| (0x120..=0x123).contains(&id))
            })
            .cloned()
            .collect()
    };
    let (sa, sb) = (setpoints(&a), setpoints(&b));
    assert!(sa.len() > 2_000 && sa == sb, "setpoint frames: {} recorded, {} replayed", sa.len(), sb.len());
    eprintln!("fixture replayed: {compared} messages and {} setpoint frames identical", sa.len());
}

#[test]
fn recorded_mcap_and_candump_log_replay_every_frame() {
    let g = golden();
    let s = replay_json(&[data("rig-session.mcap").to_str().unwrap(), "--can-interface", "null", "--fast"]);
    assert_eq!(s["can_sent"], g["rig-session.mcap"]["/can/tx"], "MCAP: {s}");
    let s = replay_json(&[data("rig-session.log").to_str().unwrap(), "--can-interface", "null", "--fast"]);
    assert_eq!(s["can_sent"], g["rig-session.log"], "candump log: {s}");
}

#[test]
fn recorded_mcap_cut_at_sixty_percent_recovers_a_prefix_of_the_recording() {
    let dir = tmpdir("fixture-recover");
    let bytes = std::fs::read(data("rig-session.mcap")).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let fixed = dir.join("fixed.mcap");
    let o = bin().args(["recover", cut.to_str().unwrap(), fixed.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (all, got) = (topic_payloads(&data("rig-session.mcap")), topic_payloads(&fixed));
    let seat = got.get("/seat/accel").map_or(0, Vec::len);
    assert!(seat > 200 && seat < all["/seat/accel"].len(), "recovered {seat} ticks");
    for (topic, msgs) in &got {
        assert!(all[topic].starts_with(msgs), "{topic}: the recovered messages are not the recording's first ones");
    }
}

#[test]
fn recorded_measured_floor_csv_is_replayed_over_zenoh_and_ingested() {
    let dir = tmpdir("fixture-ingest");
    let port = 20_000 + (std::process::id() % 20_000) as u16 + 11;
    let launch = dir.join("launch.toml");
    std::fs::write(
        &launch,
        format!(
            "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nseed = 2\nduration = 5\n\
             [zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\nrig_id = \"t\"\n\
             [outputs]\nstatus = \"status.json\"\n"
        ),
    )
    .unwrap();
    let run = bin().args(["run", "-q", launch.to_str().unwrap()]).stdout(Stdio::null()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(1_000));
    let rows = golden()["measured-floor.csv"].as_u64().unwrap();
    let s = replay_json(&[
        data("measured-floor.csv").to_str().unwrap(),
        "--zenoh-connect",
        &format!("tcp/127.0.0.1:{port}"),
        "--rig-id",
        "t",
    ]);
    assert_eq!(s["zenoh_sent"].as_u64(), Some(4 * rows), "{s}");
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success());
    let st: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("status.json")).unwrap()).unwrap();
    assert_eq!(st["zenoh"]["ingested"].as_u64(), Some(4 * rows), "every sample arrived: {}", st["zenoh"]);
    assert_eq!(st["zenoh"]["bad_payloads"], 0);
}
