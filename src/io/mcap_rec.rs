//! The MCAP recorder: one file per run, written by the recorder thread, with
//! every tick's outputs, ingested inputs, raw CAN frames, the loop
//! statistics, and the launch file and rig as attachments. Zstd chunks;
//! JSON messages with a JSON Schema per channel.
//!
//! Scalar channels carry `{"seq":N,"t_s":T,"value":V}`, the same document
//! zenoh publishes. `log_time` is the wall clock at recording (ns since the
//! Unix epoch), `publish_time` the simulation time of the tick (ns).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::SystemTime;

use mcap::records::MessageHeader;
use mcap::{Attachment, Compression, WriteOptions, Writer};

use super::bridge::{Input, InputReplay, LoggedInput, ZenohCommand};
use super::bus::LogItem;
use super::zenoh_wire::MeasuredSample;
use crate::model::fastmath::NumericsKind;
use crate::rig::controller::LoopHealth;
use crate::rt::runloop::{StatusRecord, TickRecord};

/// Recorder failure, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct McapError {
    pub path: String,
    pub message: String,
}

const SCALAR_SCHEMA: &str = r#"{"type":"object","title":"roller-hil scalar","properties":{"seq":{"type":"integer","description":"tick number"},"t_s":{"type":"number","description":"simulation time, s"},"value":{"type":"number"}},"required":["seq","t_s","value"]}"#;
const OUTPUTS_SCHEMA: &str = r#"{"type":"object","title":"roller-hil tick outputs (MODEL.md section 8)","properties":{"seq":{"type":"integer"},"t_s":{"type":"number"},"seat_accel_m_s2":{"type":"number"},"cab_pitch_accel_rad_s2":{"type":"number"},"cab_roll_accel_rad_s2":{"type":"number"},"floor_accel_m_s2":{"type":"array","items":{"type":"number"}},"rf_mount_disp_m":{"type":"array","items":{"type":"number"}},"rf_mount_vel_m_s":{"type":"array","items":{"type":"number"}},"rf_mount_accel_m_s2":{"type":"array","items":{"type":"number"}},"drum_soil_force_n":{"type":"array","items":{"type":"number"}},"drum_phase":{"type":"array","items":{"type":"integer"}},"lateness_us":{"type":"number"},"compute_us":{"type":"number"},"state":{"type":"string"}}}"#;
const STATS_SCHEMA: &str = r#"{"type":"object","title":"roller-hil loop statistics","properties":{"t_s":{"type":"number"},"ticks":{"type":"integer"},"state":{"type":"string"},"overruns":{"type":"integer"},"skipped_ticks":{"type":"integer"},"lateness_p50_us":{"type":"number"},"lateness_p99_us":{"type":"number"},"lateness_max_us":{"type":"number"},"compute_p99_us":{"type":"number"},"rx_rejected":{"type":"integer"},"io_errors":{"type":"integer"},"dropped_records":{"type":"integer"}}}"#;
const CAN_SCHEMA: &str = r#"{"type":"object","title":"raw CAN frame","properties":{"id":{"type":"integer"},"extended":{"type":"boolean"},"fd":{"type":"boolean"},"len":{"type":"integer"},"data":{"type":"string","contentEncoding":"base16"}},"required":["id","data"]}"#;

const RIG_SCHEMA: &str = r#"{"type":"object","title":"roller-hil shaker-rig tick","properties":{"tick":{"type":"integer"},"state":{"type":"string"},"cause":{"type":["string","null"]},"fade":{"type":"number"},"setpoint_m":{"type":"array","items":{"type":"number"}},"setpoint_vel_m_s":{"type":"array","items":{"type":"number"}},"setpoint_accel_m_s2":{"type":"array","items":{"type":"number"}},"at_neutral":{"type":"boolean"},"feedback_age_ticks":{"type":["integer","null"]},"meas_disp_m":{"type":"array","items":{"type":"number"}},"meas_force_n":{"type":"array","items":{"type":"number"}},"meas_seat_accel_m_s2":{"type":["number","null"]},"limited_steps":{"type":"integer"}}}"#;
const JSON_SCHEMA: &str = r#"{"type":"object","title":"roller-hil JSON document"}"#;

/// The rig side of one tick as JSON (MCAP `/rig/state`, zenoh `rig/state`).
pub fn rig_json(out: &mut String, r: &crate::rig::controller::RigTick) {
    out.clear();
    let _ = write!(
        out,
        "{{\"tick\":{},\"state\":\"{}\",\"cause\":{},\"fade\":{}",
        r.tick,
        r.state.name(),
        r.cause.map(|c| format!("\"{}\"", c.name())).unwrap_or_else(|| "null".into()),
        json_num(r.fade)
    );
    arr(out, "setpoint_m", &r.setpoint.map(|c| c.pos_m));
    arr(out, "setpoint_vel_m_s", &r.setpoint.map(|c| c.vel_m_s));
    arr(out, "setpoint_accel_m_s2", &r.setpoint.map(|c| c.accel_m_s2));
    arr(out, "meas_disp_m", &r.meas_disp_m);
    arr(out, "meas_force_n", &r.meas_force_n);
    let _ = write!(
        out,
        ",\"meas_seat_accel_m_s2\":{},\"at_neutral\":{},\"feedback_age_ticks\":{},\"limited_steps\":{}}}",
        json_num(r.meas_seat_m_s2),
        r.at_neutral,
        r.feedback_age_ticks.map(|a| a.to_string()).unwrap_or_else(|| "null".into()),
        r.limited_steps
    );
}

/// One answered command as JSON (MCAP `/rig/events`, zenoh `rig/ack`).
pub fn ack_json(a: &crate::rig::controller::AckOut, tick: u64) -> String {
    let cmd = crate::rig::controller::command_of(a.code)
        .map(|c| format!("{c:?}").to_lowercase())
        .unwrap_or_else(|| format!("code {}", a.code));
    serde_json::json!({"tick": tick, "event": "ack", "command": cmd, "seq": a.seq, "source": format!("{:?}", a.source).to_lowercase(),
        "result": a.result.name(), "accepted": a.result == crate::rig::controller::AckResult::Accepted, "state": a.state.name()})
    .to_string()
}

/// Topics of the scalar outputs and of the measured inputs: the channel table's.
pub use crate::analysis::channels::{MEASURED_TOPICS, TOPICS as SCALAR_TOPICS};

/// Topics of the raw ingested samples, at the tick each arrived: what a
/// replay feeds back to reproduce a run.
pub const INGEST_TOPICS: [&str; 4] =
    ["/ingest/floor/1/accel", "/ingest/floor/2/accel", "/ingest/floor/3/accel", "/ingest/floor/4/accel"];

/// Calls `each(topic, json)` for every message on `topics` of the MCAP
/// `bytes` (named `name`), in file order; an error names the file, the
/// message and its topic.
fn each_json(
    name: &str,
    bytes: &[u8],
    topics: &[&str],
    mut each: impl FnMut(&str, &serde_json::Value) -> Result<(), String>,
) -> Result<(), McapError> {
    use super::mcap_read::{Stop, each_message};
    let err = |message: String| McapError { path: name.to_string(), message };
    let res = each_message(bytes, |k, m| {
        if !topics.contains(&m.topic) {
            return Ok(());
        }
        let v: serde_json::Value =
            serde_json::from_slice(m.data).map_err(|e| format!("message {k} on {}: {e}", m.topic))?;
        each(m.topic, &v).map_err(|why| format!("message {k} on {}: {why}", m.topic))
    });
    match res {
        Ok(_) => Ok(()),
        Err(Stop::Callback(why) | Stop::Damage(why)) => Err(err(why)),
    }
}

fn read_all(path: &Path) -> Result<(String, Vec<u8>), McapError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| McapError { path: name.clone(), message: e.to_string() })?;
    Ok((name, bytes))
}

/// Recorded ingest samples `(tick, sensor, value)` of a recording (all its
/// parts).
pub fn read_ingest(path: &Path) -> Result<Vec<(u64, usize, f64)>, McapError> {
    let mut out = Vec::new();
    for p in recording_parts(path) {
        let (name, bytes) = read_all(&p)?;
        out.extend(read_ingest_bytes(&name, &bytes)?);
    }
    Ok(out)
}

/// [`read_ingest`] of a recording in memory.
pub fn read_ingest_bytes(name: &str, bytes: &[u8]) -> Result<Vec<(u64, usize, f64)>, McapError> {
    let mut out = Vec::new();
    each_json(name, bytes, &INGEST_TOPICS, |topic, v| {
        let sensor = INGEST_TOPICS.iter().position(|t| *t == topic).unwrap_or(0);
        match (v["seq"].as_u64(), v["value"].as_f64()) {
            (Some(seq), Some(value)) => {
                out.push((seq, sensor, value));
                Ok(())
            }
            _ => Err("needs seq and value".into()),
        }
    })?;
    Ok(out)
}

/// Every input the loop consumed, at its tick (a replay's source).
pub const INPUTS_TOPIC: &str = "/loop/inputs";
/// Per rig tick: the schedule slot and the loop health.
pub const SCHEDULE_TOPIC: &str = "/loop/schedule";

fn field_u64(v: &serde_json::Value, key: &str) -> Result<u64, String> {
    v[key].as_u64().ok_or_else(|| format!("no {key}"))
}

/// A number, or NaN for null ("signal not available" is recorded as null).
fn field_f64(v: &serde_json::Value, key: &str) -> Result<f64, String> {
    if v[key].is_null() { Ok(f64::NAN) } else { v[key].as_f64().ok_or_else(|| format!("no {key}")) }
}

/// The most ticks a schedule may skip (records the recorder dropped at a
/// stall): 1 s at 1 kHz.
const MAX_SCHEDULE_GAP_TICKS: u64 = 1000;

/// One `/loop/schedule` message: `(tick, slot, health)`.
fn parse_schedule(v: &serde_json::Value) -> Result<(u64, u64, LoopHealth), String> {
    let b = |key: &str| v[key].as_bool().ok_or_else(|| format!("no {key}"));
    let h = LoopHealth {
        model_faulted: b("model_faulted")?,
        consecutive_overruns: field_u64(v, "consecutive_overruns")? as u32,
        overrun_stop: b("overrun_stop")?,
        interface_down: b("interface_down")?,
        rig_error_streak: field_u64(v, "rig_error_streak")? as u32,
        stop_requested: b("stop_requested")?,
    };
    Ok((field_u64(v, "tick")?, field_u64(v, "slot")?, h))
}

/// One `/loop/inputs` message.
fn parse_input(v: &serde_json::Value, db: &crate::can::dbc::Database) -> Result<LoggedInput, String> {
    let input = if let Some(frame) = v["frame"].as_str() {
        let message = db.index_of(frame).ok_or_else(|| format!("message {frame} is not in {}", db.origin))?;
        let mut values = [0.0; crate::can::inputs::MAX_SIGNALS];
        let list = v["values"].as_array().ok_or("no values")?;
        if list.len() > values.len() {
            return Err("too many values".into());
        }
        for (slot, x) in values.iter_mut().zip(list) {
            *slot = if x.is_null() { f64::NAN } else { x.as_f64().ok_or("a value is not a number")? };
        }
        Input::Frame(crate::can::inputs::Decoded { message, values, counter: field_u64(v, "counter")? as u8 })
    } else if v.get("sensor").is_some() {
        let sensor = field_u64(v, "sensor")? as usize;
        if !(1..=4).contains(&sensor) {
            return Err(format!("sensor {sensor} is not 1..4"));
        }
        Input::Sample(MeasuredSample {
            sensor: sensor - 1,
            seq: field_u64(v, "seq")?,
            t_s: field_f64(v, "t_s")?,
            value_m_s2: field_f64(v, "value")?,
        })
    } else {
        Input::Command(ZenohCommand { code: field_u64(v, "command")? as u8, seq: field_u64(v, "seq")? as u8 })
    };
    Ok(LoggedInput { tick: field_u64(v, "tick")?, input })
}

/// The loop's input log and schedule of a recording, for an exact replay;
/// `None` for a recording made before the log existed (replay its
/// `/ingest` samples instead).
/// Its parts are read one after the other, as one recording.
pub fn read_replay(path: &Path, db: &crate::can::dbc::Database) -> Result<Option<InputReplay>, McapError> {
    let (mut inputs, mut ticks) = (Vec::new(), Vec::new());
    for p in recording_parts(path) {
        let (name, bytes) = read_all(&p)?;
        replay_records(&name, &bytes, db, &mut inputs, &mut ticks)?;
    }
    Ok(input_replay(inputs, ticks))
}

/// The attachment that names the model's numerics, `{"numerics":"…"}`.
pub const MODEL_ATTACHMENT: &str = "model.json";

/// [`MODEL_ATTACHMENT`]'s content for a model that runs `numerics`.
pub fn model_attachment(numerics: NumericsKind) -> String {
    format!("{{\"numerics\":\"{}\"}}", numerics.name())
}

/// The numerics the recording at `path` (its first part) ran in: its
/// [`MODEL_ATTACHMENT`], or `msun` for a recording made before the
/// attachment existed, when msun was the only numerics.
pub fn read_numerics(path: &Path) -> Result<NumericsKind, McapError> {
    let (name, bytes) = read_all(path)?;
    read_numerics_bytes(&name, &bytes)
}

/// [`read_numerics`] of a recording in memory.
pub fn read_numerics_bytes(name: &str, bytes: &[u8]) -> Result<NumericsKind, McapError> {
    let err = |message: String| McapError { path: name.to_string(), message };
    let Some(data) = super::mcap_read::attachment(bytes, MODEL_ATTACHMENT) else {
        return Ok(NumericsKind::Msun);
    };
    let v: serde_json::Value =
        serde_json::from_slice(&data).map_err(|e| err(format!("attachment {MODEL_ATTACHMENT}: {e}")))?;
    let numerics = v["numerics"].as_str().unwrap_or("");
    NumericsKind::from_name(numerics).ok_or_else(|| {
        err(format!(
            "attachment {MODEL_ATTACHMENT} names numerics `{numerics}`; this build runs {}",
            NumericsKind::NAMES.join(", ")
        ))
    })
}

/// [`read_replay`] of a recording in memory.
pub fn read_replay_bytes(
    name: &str,
    bytes: &[u8],
    db: &crate::can::dbc::Database,
) -> Result<Option<InputReplay>, McapError> {
    let (mut inputs, mut ticks) = (Vec::new(), Vec::new());
    replay_records(name, bytes, db, &mut inputs, &mut ticks)?;
    Ok(input_replay(inputs, ticks))
}

fn input_replay(mut inputs: Vec<LoggedInput>, ticks: Vec<(u64, LoopHealth)>) -> Option<InputReplay> {
    if inputs.is_empty() && ticks.is_empty() {
        return None;
    }
    // Stable: consumption order within a tick stays.
    inputs.sort_by_key(|i| i.tick);
    Some(InputReplay::new(inputs, ticks))
}

/// Adds one file's input log and schedule to those of the parts before it.
fn replay_records(
    name: &str,
    bytes: &[u8],
    db: &crate::can::dbc::Database,
    inputs: &mut Vec<LoggedInput>,
    ticks: &mut Vec<(u64, LoopHealth)>,
) -> Result<(), McapError> {
    each_json(name, bytes, &[INPUTS_TOPIC, SCHEDULE_TOPIC], |topic, v| {
        if topic == INPUTS_TOPIC {
            inputs.push(parse_input(v, db)?);
            return Ok(());
        }
        let (tick, slot, h) = parse_schedule(v)?;
        // A tick is a number in the file, not a length to allocate: the
        // schedule is written every rig tick from tick 0, so a jump beyond
        // this is damage or a later part read alone.
        if tick > (ticks.len() as u64).saturating_add(MAX_SCHEDULE_GAP_TICKS) {
            return Err(format!(
                "schedule tick {tick} jumps past tick {} (an exact replay reads a recording from its first part)",
                ticks.len()
            ));
        }
        let k = tick as usize;
        if ticks.len() <= k {
            // A tick without a schedule record keeps its own number as its slot.
            ticks.extend((ticks.len()..=k).map(|j| (j as u64, LoopHealth::default())));
        }
        ticks[k] = (slot, h);
        Ok(())
    })
}

/// The scalar outputs, in [`SCALAR_TOPICS`] order.
pub use crate::analysis::channels::values as scalars;

/// Writes `{"seq":N,"t_s":T,"value":V}` (shortest round-trip floats).
pub fn scalar_json(out: &mut String, seq: u64, t_s: f64, v: f64) {
    out.clear();
    let _ = write!(out, "{{\"seq\":{seq},\"t_s\":{t_s:?},\"value\":{}}}", json_num(v));
}

fn json_num(v: f64) -> String {
    if v.is_finite() { format!("{v:?}") } else { "null".into() }
}

fn arr(out: &mut String, name: &str, v: &[f64]) {
    let _ = write!(out, ",\"{name}\":[");
    for (k, x) in v.iter().enumerate() {
        if k > 0 {
            out.push(',');
        }
        out.push_str(&json_num(*x));
    }
    out.push(']');
}

/// The whole tick as one JSON record.
pub fn outputs_json(out: &mut String, r: &TickRecord) {
    let o = &r.outputs;
    out.clear();
    let _ = write!(
        out,
        "{{\"seq\":{},\"t_s\":{:?},\"seat_accel_m_s2\":{},\"cab_pitch_accel_rad_s2\":{},\"cab_roll_accel_rad_s2\":{}",
        o.tick,
        o.t_s,
        json_num(o.seat_accel_m_s2),
        json_num(o.cab_pitch_accel_rad_s2),
        json_num(o.cab_roll_accel_rad_s2)
    );
    arr(out, "floor_accel_m_s2", &o.floor_accel_m_s2);
    arr(out, "rf_mount_disp_m", &o.rf_mount_disp_m);
    arr(out, "rf_mount_vel_m_s", &o.rf_mount_vel_m_s);
    arr(out, "rf_mount_accel_m_s2", &o.rf_mount_accel_m_s2);
    arr(out, "drum_soil_force_n", &o.forces.drum_soil_n);
    let _ = write!(
        out,
        ",\"drum_phase\":[{},{}],\"lateness_us\":{},\"compute_us\":{},\"state\":\"{}\"}}",
        o.drum_phase[0].code(),
        o.drum_phase[1].code(),
        r.lateness_ns as f64 / 1e3,
        r.compute_ns as f64 / 1e3,
        r.state.name()
    );
}

fn now_ns() -> u64 {
    SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

/// Maps monotonic tick times onto the wall clock, fixed once per recording,
/// so `log_time` is when the tick ran, not when the writer got to it.
#[derive(Debug, Clone, Copy)]
struct WallClock {
    epoch_ns: u64,
    mono_ns: u64,
}

impl WallClock {
    fn now() -> Self {
        Self { epoch_ns: now_ns(), mono_ns: crate::rt::clock::now_ns() }
    }
    fn at(&self, mono_ns: u64) -> u64 {
        (self.epoch_ns as i128 + mono_ns as i128 - self.mono_ns as i128).max(0) as u64
    }
}

/// One recorded channel: its topic and JSON Schema (MCAP and Foxglove
/// alike).
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelDef {
    pub topic: &'static str,
    pub schema_name: &'static str,
    pub schema: &'static str,
}

const fn def(topic: &'static str, schema_name: &'static str, schema: &'static str) -> ChannelDef {
    ChannelDef { topic, schema_name, schema }
}

// Channel indices into [`channel_defs`], in registration order.
const SCALAR0: usize = 0;
const OUTPUTS: usize = 7;
const STATS: usize = 8;
const CAN_TX: usize = 9;
const CAN_RX: usize = 10;
const MEASURED0: usize = 11;
const INGEST0: usize = 17;
const RIG: usize = 21;
const RIG_EVENTS: usize = 22;
const LIVE: usize = 23;
const INPUTS: usize = 24;
const SCHEDULE: usize = 25;

/// Every channel a recording has, in the order of the indices above.
pub fn channel_defs() -> Vec<ChannelDef> {
    let mut v: Vec<ChannelDef> = SCALAR_TOPICS.iter().map(|t| def(t, "roller_hil.Scalar", SCALAR_SCHEMA)).collect();
    v.push(def("/outputs", "roller_hil.TickOutputs", OUTPUTS_SCHEMA));
    v.push(def("/loop/stats", "roller_hil.LoopStats", STATS_SCHEMA));
    v.push(def("/can/tx", "roller_hil.CanFrame", CAN_SCHEMA));
    v.push(def("/can/rx", "roller_hil.CanFrame", CAN_SCHEMA));
    v.extend(MEASURED_TOPICS.iter().map(|t| def(t, "roller_hil.Scalar", SCALAR_SCHEMA)));
    v.extend(INGEST_TOPICS.iter().map(|t| def(t, "roller_hil.Scalar", SCALAR_SCHEMA)));
    v.push(def("/rig/state", "roller_hil.RigTick", RIG_SCHEMA));
    v.push(def("/rig/events", "roller_hil.Json", JSON_SCHEMA));
    v.push(def("/compare/live", "roller_hil.Json", JSON_SCHEMA));
    v.push(def(INPUTS_TOPIC, "roller_hil.Json", JSON_SCHEMA));
    v.push(def(SCHEDULE_TOPIC, "roller_hil.Json", JSON_SCHEMA));
    v
}

/// Where every recorded message also goes (a live viewer): the channel's
/// index in [`channel_defs`], the log time (ns since the Unix epoch) and
/// the JSON payload. Called on the recorder thread; must not block.
pub trait Tap: Send {
    fn message(&mut self, channel: usize, log_time_ns: u64, payload: &[u8]);
}

/// An open recording: an MCAP file (or a run of part files), a [`Tap`], or
/// both.
pub struct Recorder {
    /// The open part's path, for errors.
    path: String,
    w: Option<Writer<BufWriter<File>>>,
    /// MCAP channel id of each channel index (the same in every part).
    mcap_ids: Vec<u16>,
    tap: Option<Box<dyn Tap>>,
    last_rig: Option<(crate::rig::state::RigState, Option<crate::rig::state::FaultCause>)>,
    seq: u32,
    clock: WallClock,
    buf: String,
    /// Log time at which the open chunk's interval began.
    chunk_since_ns: Option<u64>,
    /// The parts written so far (the first is the path asked for), their
    /// log time each, and when the open one began.
    parts: Vec<std::path::PathBuf>,
    part_ns: Option<u64>,
    part_since_ns: Option<u64>,
    /// Written again at the start of every part, so each opens alone.
    attachments: Vec<(String, Vec<u8>, String)>,
    /// Messages written to the file.
    pub messages: u64,
}

/// What a finished recording wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Finished {
    pub messages: u64,
    /// The part files in order; one unless the run outlasted a part.
    pub parts: Vec<std::path::PathBuf>,
}

/// Part `k` of the recording that starts at `first`: `first` itself for 0,
/// else `run.001.mcap`, `run.002.mcap`, ... beside `run.mcap`.
pub fn part_path(first: &Path, k: usize) -> std::path::PathBuf {
    if k == 0 {
        return first.to_path_buf();
    }
    let stem = first.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match first.extension() {
        Some(ext) => format!("{stem}.{k:03}.{}", ext.to_string_lossy()),
        None => format!("{stem}.{k:03}"),
    };
    first.with_file_name(name)
}

/// The files of the recording that starts at `first`, in order: `first`
/// and the parts after it that exist. Every reader of recordings
/// (`run --inputs`, `replay`) reads them as one.
pub fn recording_parts(first: &Path) -> Vec<std::path::PathBuf> {
    let mut v = vec![first.to_path_buf()];
    v.extend((1..).map(|k| part_path(first, k)).take_while(|p| p.exists()));
    v
}

/// What a SIGKILL or power cut of the process may lose at most: the last
/// interval of log time before it. The recorder closes its chunk and
/// writes it out to the file (not only to its buffer) every half interval
/// ([`CHUNK_CLOSE_NS`]), which leaves the other half for the recorder's lag
/// behind the loop and the chunk's compression; `recover` keeps every
/// complete chunk.
pub const CHUNK_INTERVAL_NS: u64 = 1_000_000_000;

/// Log time after which the open chunk is closed. Chunks are closed by
/// time, not size, because the MCAP writer holds an index entry (about
/// 1 KB with 35 channels) per chunk until it writes the summary: 256 KiB
/// chunks (about 17 a second in a rig session) grew the bridge by
/// 0.8 MB a minute in the 20-minute soak.
pub const CHUNK_CLOSE_NS: u64 = CHUNK_INTERVAL_NS / 2;

/// Chunks close at this many bytes of messages before [`CHUNK_CLOSE_NS`]
/// only at rates far above a rig session's (about 3 MB/s uncompressed).
const CHUNK_MAX_BYTES: u64 = 32 << 20;

/// The options every MCAP this tool writes shares: zstd chunks, and
/// compression on the writing thread. mcap 0.26 defaults to zstd worker
/// threads, one per physical core, which on a rig host would compete with
/// the real-time loop's core (the recorder compresses about 3 MB/s, far
/// below one thread's zstd rate) and, in `recover`, were spawned anew for
/// every file (the fuzz target spent most of its time creating them).
pub fn write_options() -> WriteOptions {
    WriteOptions::new().compression(Some(Compression::Zstd)).compression_threads(0).profile("")
}

fn mcap_file(
    path: &Path,
    attachments: &[(&str, &[u8], &str)],
) -> Result<(Writer<BufWriter<File>>, Vec<u16>), McapError> {
    let name = path.display().to_string();
    let err = |e: &dyn std::fmt::Display| McapError { path: name.clone(), message: e.to_string() };
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(|e| err(&e))?;
    }
    let file = File::create(path).map_err(|e| err(&e))?;
    let mut w = write_options()
        .library(concat!("roller-hil ", env!("CARGO_PKG_VERSION")))
        .chunk_size(Some(CHUNK_MAX_BYTES))
        .create(BufWriter::with_capacity(64 << 10, file))
        .map_err(|e| err(&e))?;
    let meta = BTreeMap::new();
    let mut schemas: Vec<(&str, u16)> = Vec::new();
    let mut ids = Vec::new();
    for d in channel_defs() {
        let schema = match schemas.iter().find(|(n, _)| *n == d.schema_name) {
            Some((_, id)) => *id,
            None => {
                let id = w.add_schema(d.schema_name, "jsonschema", d.schema.as_bytes()).map_err(|e| err(&e))?;
                schemas.push((d.schema_name, id));
                id
            }
        };
        ids.push(w.add_channel(schema, d.topic, "json", &meta).map_err(|e| err(&e))?);
    }
    let t = now_ns();
    for (n, bytes, media) in attachments {
        w.attach(&Attachment {
            log_time: t,
            create_time: t,
            name: n.to_string(),
            media_type: media.to_string(),
            data: std::borrow::Cow::Borrowed(bytes),
        })
        .map_err(|e| err(&e))?;
    }
    Ok((w, ids))
}

/// Hands the pages malloc holds free back to the OS. The next part's index
/// grows into freed memory only in part: in the 60-min soak each part
/// without this left the bridge 30-190 KB larger (the index's Vec doubles
/// into fresh pages when the freed ones are fragmented).
fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim walks glibc's own free lists under its arena
    // locks; it takes no pointer from us.
    let _released = unsafe { libc::malloc_trim(0) };
}

/// Removes the parts a previous, longer recording to the same `first` left
/// behind: the readers would take them for this recording's.
fn remove_stale_parts(first: &Path) -> Result<(), McapError> {
    for p in recording_parts(first).into_iter().skip(1) {
        std::fs::remove_file(&p)
            .map_err(|e| McapError { path: p.display().to_string(), message: format!("removing a stale part: {e}") })?;
    }
    Ok(())
}

impl Recorder {
    /// Creates `path` and writes the attachments (name, bytes, media type).
    pub fn create(path: &Path, attachments: &[(&str, &[u8], &str)]) -> Result<Self, McapError> {
        Self::open(Some(path), attachments, None)
    }

    /// A recording to `path` (if any) and to `tap` (if any).
    pub fn open(
        path: Option<&Path>,
        attachments: &[(&str, &[u8], &str)],
        tap: Option<Box<dyn Tap>>,
    ) -> Result<Self, McapError> {
        let (w, mcap_ids) = match path {
            Some(p) => {
                remove_stale_parts(p)?;
                let (w, ids) = mcap_file(p, attachments)?;
                (Some(w), ids)
            }
            None => (None, Vec::new()),
        };
        Ok(Self {
            path: path.map_or_else(|| "(live view)".to_string(), |p| p.display().to_string()),
            w,
            mcap_ids,
            tap,
            last_rig: None,
            seq: 0,
            clock: WallClock::now(),
            buf: String::with_capacity(1024),
            chunk_since_ns: None,
            parts: path.map(|p| vec![p.to_path_buf()]).unwrap_or_default(),
            part_ns: None,
            part_since_ns: None,
            attachments: attachments.iter().map(|(n, b, m)| (n.to_string(), b.to_vec(), m.to_string())).collect(),
            messages: 0,
        })
    }

    /// Starts a new part file after every `part_ns` of log time (`None`:
    /// one file however long the run).
    pub fn with_parts(mut self, part_ns: Option<u64>) -> Self {
        self.part_ns = part_ns.filter(|&n| n > 0);
        self
    }

    fn put(&mut self, ch: usize, log_time: u64, publish_time: u64) -> Result<(), McapError> {
        if let Some(t) = self.tap.as_mut() {
            t.message(ch, log_time, self.buf.as_bytes());
        }
        let Some(w) = self.w.as_mut() else { return Ok(()) };
        self.seq = self.seq.wrapping_add(1);
        let channel_id = self.mcap_ids.get(ch).copied().unwrap_or(0);
        let h = MessageHeader { channel_id, sequence: self.seq, log_time, publish_time };
        w.write_to_known_channel(&h, self.buf.as_bytes())
            .map_err(|e| McapError { path: self.path.clone(), message: e.to_string() })?;
        self.messages += 1;
        Ok(())
    }

    /// Records one tick on every output channel.
    pub fn tick(&mut self, r: &TickRecord) -> Result<(), McapError> {
        let (now, pt) = (self.clock.at(r.wake_ns), (r.outputs.t_s * 1e9).round() as u64);
        let vals = scalars(&r.outputs);
        for k in 0..vals.len() {
            scalar_json(&mut self.buf, r.outputs.tick, r.outputs.t_s, vals[k]);
            self.put(SCALAR0 + k, now, pt)?;
        }
        outputs_json(&mut self.buf, r);
        self.put(OUTPUTS, now, pt)?;
        // Measured inputs next to the simulated values, when there are any.
        let m = &r.measured;
        for k in 0..4 {
            if m.arrived[k] {
                scalar_json(&mut self.buf, r.outputs.tick, r.outputs.t_s, m.floor_m_s2[k]);
                self.put(INGEST0 + k, now, pt)?;
            }
        }
        for k in 0..4 {
            if m.fresh[k] {
                scalar_json(&mut self.buf, r.outputs.tick, r.outputs.t_s, m.floor_m_s2[k]);
                self.put(MEASURED0 + k, now, pt)?;
            }
        }
        for (k, v) in [m.pitch_pairs_rad_s2, m.roll_pairs_rad_s2].into_iter().enumerate() {
            if let Some(v) = v {
                scalar_json(&mut self.buf, r.outputs.tick, r.outputs.t_s, v);
                self.put(MEASURED0 + 4 + k, now, pt)?;
            }
        }
        if let Some(g) = &r.rig {
            rig_json(&mut self.buf, g);
            self.put(RIG, now, pt)?;
            // What a replay cannot recreate without pacing: the slot and the
            // loop health the rig controller saw.
            let h = &g.health;
            self.buf.clear();
            let _ = write!(
                self.buf,
                "{{\"tick\":{},\"slot\":{},\"model_faulted\":{},\"consecutive_overruns\":{},\"overrun_stop\":{},\"interface_down\":{},\"rig_error_streak\":{},\"stop_requested\":{}}}",
                r.outputs.tick,
                g.tick,
                h.model_faulted,
                h.consecutive_overruns,
                h.overrun_stop,
                h.interface_down,
                h.rig_error_streak,
                h.stop_requested
            );
            self.put(SCHEDULE, now, pt)?;
            // State changes and answered commands, as discrete events.
            if self.last_rig != Some((g.state, g.cause)) {
                self.last_rig = Some((g.state, g.cause));
                self.buf = serde_json::json!({"tick": g.tick, "event": "state", "state": g.state.name(), "cause": g.cause.map(|c| c.name())}).to_string();
                self.put(RIG_EVENTS, now, pt)?;
            }
            for a in g.acks.iter().flatten() {
                self.buf = ack_json(a, g.tick);
                self.put(RIG_EVENTS, now, pt)?;
            }
        }
        self.close_chunk_if_due(now)
    }

    /// Writes the open chunk out once it spans [`CHUNK_CLOSE_NS`], and
    /// moves on to the next part once the open one spans its log time.
    fn close_chunk_if_due(&mut self, now_ns: u64) -> Result<(), McapError> {
        let Some(w) = self.w.as_mut() else { return Ok(()) };
        let since = *self.chunk_since_ns.get_or_insert(now_ns);
        if now_ns.saturating_sub(since) >= CHUNK_CLOSE_NS {
            w.flush().map_err(|e| McapError { path: self.path.clone(), message: e.to_string() })?;
            self.chunk_since_ns = Some(now_ns);
        }
        let Some(part_ns) = self.part_ns else { return Ok(()) };
        let since = *self.part_since_ns.get_or_insert(now_ns);
        if now_ns.saturating_sub(since) >= part_ns {
            self.next_part()?;
            self.part_since_ns = Some(now_ns);
        }
        Ok(())
    }

    /// Finishes the open part (its summary frees the writer's chunk index)
    /// and opens the next, with the same channels and attachments.
    fn next_part(&mut self) -> Result<(), McapError> {
        let Some(mut w) = self.w.take() else { return Ok(()) };
        w.finish().map_err(|e| McapError { path: self.path.clone(), message: e.to_string() })?;
        drop(w);
        release_freed_memory();
        let next = part_path(&self.parts[0], self.parts.len());
        let att: Vec<(&str, &[u8], &str)> =
            self.attachments.iter().map(|(n, b, m)| (n.as_str(), b.as_slice(), m.as_str())).collect();
        let (w, ids) = mcap_file(&next, &att)?;
        debug_assert_eq!(ids, self.mcap_ids, "every part registers the channels in one order");
        self.path = next.display().to_string();
        self.parts.push(next);
        self.w = Some(w);
        self.chunk_since_ns = None;
        Ok(())
    }

    /// Records one input the loop consumed (`names`: the database's
    /// message names, `t_s`: the tick's model time).
    pub fn input(&mut self, li: &LoggedInput, names: &[String], signals: &[usize], t_s: f64) -> Result<(), McapError> {
        self.buf = match li.input {
            Input::Frame(d) => {
                let n = signals.get(d.message).copied().unwrap_or(0).min(d.values.len());
                let name = names.get(d.message).map_or("?", String::as_str);
                serde_json::json!({"tick": li.tick, "frame": name, "counter": d.counter, "values": &d.values[..n]}).to_string()
            }
            Input::Sample(m) => serde_json::json!({"tick": li.tick, "sensor": m.sensor + 1, "seq": m.seq, "t_s": m.t_s, "value": m.value_m_s2}).to_string(),
            Input::Command(c) => serde_json::json!({"tick": li.tick, "command": c.code, "seq": c.seq}).to_string(),
        };
        self.put(INPUTS, now_ns(), (t_s * 1e9).round() as u64)
    }

    /// Records the live comparison document.
    pub fn live(&mut self, doc: &str, t_s: f64) -> Result<(), McapError> {
        self.buf.clear();
        self.buf.push_str(doc);
        self.put(LIVE, now_ns(), (t_s * 1e9) as u64)
    }

    /// Records a loop statistics record.
    pub fn stats(&mut self, s: &StatusRecord) -> Result<(), McapError> {
        self.buf.clear();
        let _ = write!(
            self.buf,
            "{{\"t_s\":{:?},\"ticks\":{},\"state\":\"{}\",\"overruns\":{},\"skipped_ticks\":{},\"lateness_p50_us\":{},\"lateness_p99_us\":{},\"lateness_max_us\":{},\"compute_p99_us\":{},\"rx_rejected\":{},\"io_errors\":{},\"dropped_records\":{}}}",
            s.t_s,
            s.ticks,
            s.state.name(),
            s.overruns,
            s.skipped_ticks,
            s.lateness_p50_us,
            s.lateness_p99_us,
            s.lateness_max_us,
            s.compute_p99_us,
            s.rx_rejected,
            s.io_errors,
            s.dropped_records
        );
        let t = now_ns();
        self.put(STATS, t, (s.t_s * 1e9) as u64)
    }

    /// Records a raw CAN frame.
    pub fn can(&mut self, item: &LogItem) -> Result<(), McapError> {
        let f = &item.frame;
        self.buf.clear();
        let _ = write!(
            self.buf,
            "{{\"id\":{},\"extended\":{},\"fd\":{},\"len\":{},\"data\":\"",
            f.id, f.extended, f.fd, f.len
        );
        for b in f.payload() {
            let _ = write!(self.buf, "{b:02X}");
        }
        self.buf.push_str("\"}");
        let t = item.at.duration_since(SystemTime::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0);
        let ch = if item.tx { CAN_TX } else { CAN_RX };
        self.put(ch, t, t)
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<Finished, McapError> {
        if let Some(w) = self.w.as_mut() {
            w.finish().map_err(|e| McapError { path: self.path.clone(), message: e.to_string() })?;
        }
        Ok(Finished { messages: self.messages, parts: std::mem::take(&mut self.parts) })
    }

    /// Whether messages go to a file (not only to a tap).
    pub fn has_file(&self) -> bool {
        self.w.is_some()
    }
}

pub use super::mcap_recover::{Recovered, recover};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::dbc::{Database, EMBEDDED_DBC};
    use crate::can::inputs::{Decoded, MAX_SIGNALS};

    #[test]
    fn the_input_log_round_trips_exactly_nan_included() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let names: Vec<String> = db.messages.iter().map(|m| m.name.clone()).collect();
        let signals: Vec<usize> = db.messages.iter().map(|m| m.signals.len()).collect();
        let k = db.index_of("RIG_FLOOR_ACCEL_A").unwrap();
        let mut values = [0.0; MAX_SIGNALS];
        values[..3].copy_from_slice(&[0.1 + 0.2, f64::NAN, -1e-300]);
        let logged = [
            LoggedInput { tick: 3, input: Input::Frame(Decoded { message: k, values, counter: 7 }) },
            LoggedInput {
                tick: 3,
                input: Input::Sample(MeasuredSample {
                    sensor: 2,
                    seq: 9,
                    t_s: 0.003,
                    value_m_s2: std::f64::consts::PI,
                }),
            },
            LoggedInput { tick: 5, input: Input::Command(ZenohCommand { code: 2, seq: 4 }) },
        ];
        let path = std::env::temp_dir().join(format!("roller-hil-inputs-{}.mcap", std::process::id()));
        let mut rec = Recorder::create(&path, &[]).unwrap();
        for li in &logged {
            rec.input(li, &names, &signals, li.tick as f64 * 1e-3).unwrap();
        }
        rec.finish().unwrap();
        let r = read_replay(&path, &db).unwrap().expect("an input log");
        let _ = std::fs::remove_file(&path);
        assert_eq!(r.inputs.len(), 3);
        let Input::Frame(d) = r.inputs[0].input else { panic!("{:?}", r.inputs[0]) };
        assert_eq!(
            (d.message, d.counter, d.values[0].to_bits(), d.values[2].to_bits()),
            (k, 7, (0.1f64 + 0.2).to_bits(), (-1e-300f64).to_bits())
        );
        assert!(d.values[1].is_nan(), "SNA stays NaN");
        assert_eq!(&r.inputs[1..], &logged[1..]);
        // A recording without a log replays its samples the old way.
        let path = std::env::temp_dir().join(format!("roller-hil-noinputs-{}.mcap", std::process::id()));
        Recorder::create(&path, &[]).unwrap().finish().unwrap();
        assert_eq!(read_replay(&path, &db).unwrap(), None);
        let _ = std::fs::remove_file(&path);
    }

    fn tick_at(tick: u64, wake_ns: u64) -> TickRecord {
        let mut outputs = crate::model::TickOutputs::default();
        (outputs.tick, outputs.t_s) = (tick, tick as f64 * 1e-3);
        let rig = crate::rig::controller::RigTick { tick, ..Default::default() };
        TickRecord {
            outputs,
            measured: Default::default(),
            wake_ns,
            lateness_ns: 0,
            compute_ns: 0,
            state: Default::default(),
            rig: Some(rig),
        }
    }

    #[test]
    fn a_recording_names_its_numerics_and_one_without_the_attachment_ran_msun() {
        let dir = std::env::temp_dir().join(format!("roller-hil-numerics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let record = |name: &str, model: Option<&str>| {
            let p = dir.join(name);
            let mut att: Vec<(&str, &[u8], &str)> = vec![("launch.toml", b"x = 1", "application/toml")];
            if let Some(m) = model {
                att.push((MODEL_ATTACHMENT, m.as_bytes(), "application/json"));
            }
            let mut rec = Recorder::open(Some(&p), &att, None).unwrap();
            rec.tick(&tick_at(0, 0)).unwrap();
            rec.finish().unwrap();
            p
        };
        for k in [NumericsKind::Msun, NumericsKind::Fused] {
            let p = record(&format!("{}.mcap", k.name()), Some(&model_attachment(k)));
            assert_eq!(read_numerics(&p).unwrap(), k);
        }
        assert_eq!(read_numerics(&record("old.mcap", None)).unwrap(), NumericsKind::Msun);
        let bad = record("bad.mcap", Some(r#"{"numerics":"fast-math"}"#));
        let e = read_numerics(&bad).unwrap_err();
        assert!(e.to_string().contains("bad.mcap") && e.message.contains("`fast-math`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_long_recording_splits_into_parts_that_open_alone_and_read_as_one() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let dir = std::env::temp_dir().join(format!("roller-hil-parts-{}", std::process::id()));
        let first = dir.join("run.mcap");
        // A stale part of an earlier, longer recording to the same name.
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(part_path(&first, 9), b"stale").unwrap();
        std::fs::write(part_path(&first, 1), b"stale").unwrap();
        let mut rec = Recorder::open(Some(&first), &[("launch.toml", b"x = 1", "application/toml")], None)
            .unwrap()
            .with_parts(Some(1_000_000_000));
        // 3.5 s of 1 ms ticks: parts of 1 s each, the last one half full.
        for tick in 0..3500 {
            rec.tick(&tick_at(tick, 1_000_000 * tick)).unwrap();
        }
        let done = rec.finish().unwrap();
        assert_eq!(done.parts, (0..4).map(|k| part_path(&first, k)).collect::<Vec<_>>());
        assert_eq!(recording_parts(&first), done.parts, "the stale part 9 is no longer reachable");
        let mut seen = 0;
        for p in &done.parts {
            let bytes = std::fs::read(p).unwrap();
            let summary = mcap::Summary::read(&bytes).unwrap().expect("each part has a summary");
            assert!(summary.attachment_indexes.iter().any(|a| a.name == "launch.toml"), "{p:?}");
            seen += mcap::MessageStream::new(&bytes).unwrap().count();
        }
        assert_eq!(seen as u64, done.messages);
        // The parts' schedules join into one, tick by tick.
        let r = read_replay(&first, &db).unwrap().expect("a schedule");
        assert_eq!(r.ticks.len(), 3500);
        assert!(r.ticks.iter().enumerate().all(|(k, (slot, _))| *slot == k as u64));
        // A later part alone is not a replay: its schedule starts at tick 1000.
        let alone = read_replay(&done.parts[1], &db).unwrap_err();
        assert!(alone.message.contains("from its first part"), "{alone}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_schedule_tick_far_ahead_is_refused_not_allocated() {
        // A tick read from the file used to size the schedule: tick 1e15
        // asked for 24 PB.
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let path = std::env::temp_dir().join(format!("roller-hil-far-{}.mcap", std::process::id()));
        let mut rec = Recorder::create(&path, &[]).unwrap();
        rec.tick(&tick_at(0, 0)).unwrap();
        let mut far = tick_at(1, 1_000_000);
        far.outputs.tick = 1_000_000_000_000_000;
        rec.tick(&far).unwrap();
        rec.finish().unwrap();
        let e = read_replay(&path, &db).unwrap_err();
        let _ = std::fs::remove_file(&path);
        assert!(e.message.contains("jumps past tick 1"), "{e}");
    }
}
