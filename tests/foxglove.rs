//! The live view end to end: a headless Foxglove client (PyPI `websockets`,
//! installed by `.ci/run`) receives the seat channel of `run` at the loop's
//! rate, with the values zenoh publishes for the same ticks; a port in use
//! is a clear error at start-up.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;

use common::{bin, tmpdir};
use zenoh::Wait;

fn port(offset: u16) -> u16 {
    21_000 + (std::process::id() % 19_000) as u16 + offset
}

fn launch(dir: &Path, zport: u16, fport: u16) -> PathBuf {
    let p = dir.join("launch.toml");
    std::fs::write(
        &p,
        format!(
            "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nseed = 3\nduration = 5\n\
             [loop]\nsched_fifo_priority = 80\nmlockall = true\n\
             [zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{zport}\"]\nrig_id = \"fx\"\n\
             [foxglove]\nlisten = \"127.0.0.1:{fport}\"\n\
             [outputs]\nstatus = \"status.json\"\n"
        ),
    )
    .unwrap();
    p
}

/// One run with a client: (client document, zenoh values by seq, status).
fn attempt(dir: &Path, offset: u16) -> (serde_json::Value, std::collections::HashMap<u64, f64>, serde_json::Value) {
    let (zport, fport) = (port(offset), port(offset + 1));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/foxglove_client.py");
    let client = std::process::Command::new("python3")
        .arg(script)
        .args([fport.to_string(), "/seat/accel".into(), "12".into()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run = bin().args(["run", "-q"]).arg(launch(dir, zport, fport)).stderr(Stdio::piped()).spawn().unwrap();
    let z = common::zenoh_peer(None, Some(zport));
    let sub =
        z.declare_subscriber("roller/fx/seat/accel").with(zenoh::handlers::FifoChannel::new(100_000)).wait().unwrap();
    let out = run.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c = client.wait_with_output().unwrap();
    assert!(
        c.status.success(),
        "the websockets client failed (pip install websockets):\n{}",
        String::from_utf8_lossy(&c.stderr)
    );
    let zenoh = sub
        .drain()
        .map(|s| {
            let (seq, _, v) = roller_hil::io::zenoh_io::decode_scalar(&s.payload().to_bytes()).unwrap();
            (seq, v)
        })
        .collect();
    let status = serde_json::from_str(&std::fs::read_to_string(dir.join("status.json")).unwrap()).unwrap();
    (serde_json::from_slice(&c.stdout).unwrap(), zenoh, status)
}

/// Delivery is judged on every attempt (no gaps, zenoh's values, nothing
/// dropped); the rate only on an attempt whose loop skipped at most 0.5 %
/// of its ticks (a loaded machine spoils it: retaken, and failed if every
/// attempt is).
#[test]
fn a_headless_client_receives_the_seat_channel_at_the_loop_rate_with_zenohs_values() {
    let dir = tmpdir("foxglove");
    let mut spoiled = Vec::new();
    for k in 0..3u16 {
        let (got, zenoh, status) = attempt(&dir, 10 * k + 1);
        assert!(got["server"].as_str().unwrap().starts_with("roller-hil"), "{}", got["server"]);
        let topics: Vec<&str> = got["topics"].as_array().unwrap().iter().map(|t| t.as_str().unwrap()).collect();
        for t in ["/seat/accel", "/outputs", "/loop/stats", "/rig/state", "/compare/live", "/rig/events"] {
            assert!(topics.contains(&t), "{t} not advertised: {topics:?}");
        }
        let values = got["values"].as_object().unwrap();
        let seqs: Vec<u64> = values.keys().map(|s| s.parse().unwrap()).collect();
        let (lo, hi) = (*seqs.iter().min().unwrap(), *seqs.iter().max().unwrap());
        assert_eq!(seqs.len() as u64, hi - lo + 1, "gaps in the seat channel between seq {lo} and {hi}");
        assert!(seqs.len() >= 3000, "{} messages", seqs.len());
        let mut both = 0;
        for (seq, v) in values {
            if let Some(zv) = zenoh.get(&seq.parse::<u64>().unwrap()) {
                assert_eq!(v.as_f64().unwrap().to_bits(), zv.to_bits(), "seq {seq}");
                both += 1;
            }
        }
        assert!(both > 2000, "{both} ticks seen by both");
        assert_eq!(status["foxglove"]["dropped"], 0, "{:#}", status["foxglove"]);
        let rate = got["rate_hz"].as_f64().unwrap();
        let skipped = status["skipped_ticks"].as_u64().unwrap();
        // 0.5 % of the run's ticks skipped costs the rate at most 5 /s.
        if skipped <= 25 {
            assert!(rate >= 990.0, "{rate:.1} messages/s with {skipped} ticks skipped");
            eprintln!("foxglove: {} messages at {rate:.1}/s (attempt {})", seqs.len(), k + 1);
            return;
        }
        spoiled.push(format!("attempt {}: {skipped} ticks skipped, {rate:.1} messages/s", k + 1));
    }
    panic!("every attempt was spoiled by a loaded machine (the loop skipped ticks): {spoiled:?}");
}

#[test]
fn a_foxglove_port_in_use_is_a_clear_error_at_start_up() {
    let dir = tmpdir("foxglove-busy");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let fport = taken.local_addr().unwrap().port();
    let o = bin().args(["run", "-q"]).arg(launch(&dir, port(3), fport)).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("foxglove server on 127.0.0.1:{fport}")), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// Every topic the shipped layout plots is a channel the server
/// advertises, and every field it reads is in that channel's schema.
#[test]
fn the_shipped_layout_reads_only_advertised_channels_and_fields() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch/foxglove-layout.json");
    let layout: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let defs = roller_hil::io::mcap_rec::channel_defs();
    let mut checked = 0;
    for (id, cfg) in layout["configById"].as_object().unwrap() {
        let mut refs: Vec<String> = cfg["paths"]
            .as_array()
            .map_or(vec![], |ps| ps.iter().map(|p| p["value"].as_str().unwrap().to_string()).collect());
        refs.extend(cfg["topicPath"].as_str().map(str::to_string));
        for r in refs {
            let (topic, field) = r.split_once('.').unwrap_or((&r, ""));
            let d = defs.iter().find(|d| d.topic == topic).unwrap_or_else(|| panic!("{id}: no channel {topic}"));
            if !field.is_empty() && d.schema_name != "roller_hil.Json" {
                let schema: serde_json::Value = serde_json::from_str(d.schema).unwrap();
                assert!(schema["properties"].get(field).is_some(), "{id}: {topic} has no field {field}");
            }
            checked += 1;
        }
    }
    assert!(checked >= 15, "{checked} references");
    let panels = layout["layout"].to_string();
    for id in layout["configById"].as_object().unwrap().keys() {
        assert!(panels.contains(&format!("\"{id}\"")), "{id} is configured but not placed");
    }
}
