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

use super::bus::LogItem;
use crate::model::TickOutputs;
use crate::rt::runloop::{StatusRecord, TickRecord};

/// Recorder failure, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct RecordError {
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
    let cmd = crate::rig::controller::command_of(a.code).map(|c| format!("{c:?}").to_lowercase()).unwrap_or_else(|| format!("code {}", a.code));
    serde_json::json!({"tick": tick, "event": "ack", "command": cmd, "seq": a.seq, "source": format!("{:?}", a.source).to_lowercase(),
        "result": a.result.name(), "accepted": a.result == crate::rig::controller::AckResult::Accepted, "state": a.state.name()})
    .to_string()
}

/// Topics of the scalar output channels, in the order of [`scalars`].
pub const SCALAR_TOPICS: [&str; 7] = [
    "/seat/accel",
    "/cab/pitch_accel",
    "/cab/roll_accel",
    "/cab/floor/1/accel",
    "/cab/floor/2/accel",
    "/cab/floor/3/accel",
    "/cab/floor/4/accel",
];

/// Topics of the measured inputs: floor sensors 1..4, then the pitch and
/// roll derived from them (MODEL.md §9).
pub const MEASURED_TOPICS: [&str; 6] = [
    "/measured/floor/1/accel",
    "/measured/floor/2/accel",
    "/measured/floor/3/accel",
    "/measured/floor/4/accel",
    "/measured/cab/pitch_accel",
    "/measured/cab/roll_accel",
];

/// Topics of the raw ingested samples, at the tick each arrived: what a
/// replay feeds back to reproduce a run.
pub const INGEST_TOPICS: [&str; 4] = ["/ingest/floor/1/accel", "/ingest/floor/2/accel", "/ingest/floor/3/accel", "/ingest/floor/4/accel"];

/// Recorded ingest samples `(tick, sensor, value)` of a recording.
pub fn read_ingest(path: &Path) -> Result<Vec<(u64, usize, f64)>, RecordError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| RecordError { path: name.clone(), message: e.to_string() })?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| RecordError { path: name.clone(), message: e.to_string() })?;
    let mut out = Vec::new();
    for (k, m) in stream.enumerate() {
        let m = m.map_err(|e| RecordError { path: name.clone(), message: format!("message {k}: {e}") })?;
        if let Some(sensor) = INGEST_TOPICS.iter().position(|t| *t == m.channel.topic) {
            let v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| RecordError { path: name.clone(), message: format!("message {k} on {}: {e}", m.channel.topic) })?;
            match (v["seq"].as_u64(), v["value"].as_f64()) {
                (Some(seq), Some(value)) => out.push((seq, sensor, value)),
                _ => return Err(RecordError { path: name.clone(), message: format!("message {k} on {}: needs seq and value", m.channel.topic) }),
            }
        }
    }
    Ok(out)
}

/// The scalar outputs, in [`SCALAR_TOPICS`] order.
pub fn scalars(o: &TickOutputs) -> [f64; 7] {
    let f = o.floor_accel_m_s2;
    [o.seat_accel_m_s2, o.cab_pitch_accel_rad_s2, o.cab_roll_accel_rad_s2, f[0], f[1], f[2], f[3]]
}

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

/// An open recording.
pub struct Recorder {
    path: String,
    w: Writer<BufWriter<File>>,
    scalar_ch: [u16; 7],
    outputs_ch: u16,
    stats_ch: u16,
    can_tx_ch: u16,
    can_rx_ch: u16,
    /// Measured floor sensors 1..4, then derived pitch and roll.
    measured_ch: [u16; 6],
    /// Raw ingested samples, at the tick they arrived.
    ingest_ch: [u16; 4],
    rig_ch: u16,
    rig_events_ch: u16,
    live_ch: u16,
    last_rig: Option<(crate::rig::state::RigState, Option<crate::rig::state::FaultCause>)>,
    seq: u32,
    clock: WallClock,
    buf: String,
    /// Messages written.
    pub messages: u64,
}

impl Recorder {
    /// Creates `path` and writes the attachments (name, bytes, media type).
    pub fn create(path: &Path, attachments: &[(&str, &[u8], &str)]) -> Result<Self, RecordError> {
        let name = path.display().to_string();
        let err = |e: &dyn std::fmt::Display| RecordError { path: name.clone(), message: e.to_string() };
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| err(&e))?;
        }
        let file = File::create(path).map_err(|e| err(&e))?;
        let mut w = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .profile("")
            .library(concat!("roller-hil ", env!("CARGO_PKG_VERSION")))
            // Small chunks bound what a SIGKILL can lose (recover keeps every complete chunk).
            .chunk_size(Some(256 * 1024))
            .create(BufWriter::with_capacity(64 << 10, file))
            .map_err(|e| err(&e))?;
        let meta = BTreeMap::new();
        let scalar = w.add_schema("roller_hil.Scalar", "jsonschema", SCALAR_SCHEMA.as_bytes()).map_err(|e| err(&e))?;
        let outputs = w.add_schema("roller_hil.TickOutputs", "jsonschema", OUTPUTS_SCHEMA.as_bytes()).map_err(|e| err(&e))?;
        let stats = w.add_schema("roller_hil.LoopStats", "jsonschema", STATS_SCHEMA.as_bytes()).map_err(|e| err(&e))?;
        let can = w.add_schema("roller_hil.CanFrame", "jsonschema", CAN_SCHEMA.as_bytes()).map_err(|e| err(&e))?;
        let mut scalar_ch = [0u16; 7];
        for (k, t) in SCALAR_TOPICS.iter().enumerate() {
            scalar_ch[k] = w.add_channel(scalar, t, "json", &meta).map_err(|e| err(&e))?;
        }
        let outputs_ch = w.add_channel(outputs, "/outputs", "json", &meta).map_err(|e| err(&e))?;
        let stats_ch = w.add_channel(stats, "/loop/stats", "json", &meta).map_err(|e| err(&e))?;
        let can_tx_ch = w.add_channel(can, "/can/tx", "json", &meta).map_err(|e| err(&e))?;
        let can_rx_ch = w.add_channel(can, "/can/rx", "json", &meta).map_err(|e| err(&e))?;
        let mut measured_ch = [0u16; 6];
        for (k, t) in MEASURED_TOPICS.iter().enumerate() {
            measured_ch[k] = w.add_channel(scalar, t, "json", &meta).map_err(|e| err(&e))?;
        }
        let mut ingest_ch = [0u16; 4];
        for (k, t) in INGEST_TOPICS.iter().enumerate() {
            ingest_ch[k] = w.add_channel(scalar, t, "json", &meta).map_err(|e| err(&e))?;
        }
        let rig = w.add_schema("roller_hil.RigTick", "jsonschema", RIG_SCHEMA.as_bytes()).map_err(|e| err(&e))?;
        let doc = w.add_schema("roller_hil.Json", "jsonschema", JSON_SCHEMA.as_bytes()).map_err(|e| err(&e))?;
        let rig_ch = w.add_channel(rig, "/rig/state", "json", &meta).map_err(|e| err(&e))?;
        let rig_events_ch = w.add_channel(doc, "/rig/events", "json", &meta).map_err(|e| err(&e))?;
        let live_ch = w.add_channel(doc, "/compare/live", "json", &meta).map_err(|e| err(&e))?;
        let t = now_ns();
        for (n, bytes, media) in attachments {
            w.attach(&Attachment { log_time: t, create_time: t, name: n.to_string(), media_type: media.to_string(), data: std::borrow::Cow::Borrowed(bytes) })
                .map_err(|e| err(&e))?;
        }
        Ok(Self { path: name, w, scalar_ch, outputs_ch, stats_ch, can_tx_ch, can_rx_ch, measured_ch, ingest_ch, rig_ch, rig_events_ch, live_ch, last_rig: None, seq: 0, clock: WallClock::now(), buf: String::with_capacity(1024), messages: 0 })
    }

    fn put(&mut self, ch: u16, log_time: u64, publish_time: u64) -> Result<(), RecordError> {
        self.seq = self.seq.wrapping_add(1);
        let h = MessageHeader { channel_id: ch, sequence: self.seq, log_time, publish_time };
        self.w.write_to_known_channel(&h, self.buf.as_bytes()).map_err(|e| RecordError { path: self.path.clone(), message: e.to_string() })?;
        self.messages += 1;
        Ok(())
    }

    /// Records one tick on every output channel.
    pub fn tick(&mut self, r: &TickRecord) -> Result<(), RecordError> {
        let (now, pt) = (self.clock.at(r.wake_ns), (r.outputs.t_s * 1e9).round() as u64);
        let vals = scalars(&r.outputs);
        for k in 0..vals.len() {
            scalar_json(&mut self.buf, r.outputs.tick, r.outputs.t_s, vals[k]);
            self.put(self.scalar_ch[k], now, pt)?;
        }
        outputs_json(&mut self.buf, r);
        self.put(self.outputs_ch, now, pt)?;
        // Measured inputs next to the simulated values, when there are any.
        let m = &r.measured;
        for k in 0..4 {
            if m.arrived[k] {
                scalar_json(&mut self.buf, r.outputs.tick, r.outputs.t_s, m.floor_m_s2[k]);
                self.put(self.ingest_ch[k], now, pt)?;
            }
        }
        for k in 0..4 {
            if m.fresh[k] {
                scalar_json(&mut self.buf, r.outputs.tick, r.outputs.t_s, m.floor_m_s2[k]);
                self.put(self.measured_ch[k], now, pt)?;
            }
        }
        for (k, v) in [m.pitch_pairs_rad_s2, m.roll_pairs_rad_s2].into_iter().enumerate() {
            if let Some(v) = v {
                scalar_json(&mut self.buf, r.outputs.tick, r.outputs.t_s, v);
                self.put(self.measured_ch[4 + k], now, pt)?;
            }
        }
        if let Some(g) = &r.rig {
            rig_json(&mut self.buf, g);
            self.put(self.rig_ch, now, pt)?;
            // State changes and answered commands, as discrete events.
            if self.last_rig != Some((g.state, g.cause)) {
                self.last_rig = Some((g.state, g.cause));
                self.buf = serde_json::json!({"tick": g.tick, "event": "state", "state": g.state.name(), "cause": g.cause.map(|c| c.name())}).to_string();
                self.put(self.rig_events_ch, now, pt)?;
            }
            for a in g.acks.iter().flatten() {
                self.buf = ack_json(a, g.tick);
                self.put(self.rig_events_ch, now, pt)?;
            }
        }
        Ok(())
    }

    /// Records the live comparison document.
    pub fn live(&mut self, doc: &str, t_s: f64) -> Result<(), RecordError> {
        self.buf.clear();
        self.buf.push_str(doc);
        self.put(self.live_ch, now_ns(), (t_s * 1e9) as u64)
    }

    /// Records a loop statistics record.
    pub fn stats(&mut self, s: &StatusRecord) -> Result<(), RecordError> {
        self.buf.clear();
        let _ = write!(
            self.buf,
            "{{\"t_s\":{:?},\"ticks\":{},\"state\":\"{}\",\"overruns\":{},\"skipped_ticks\":{},\"lateness_p50_us\":{},\"lateness_p99_us\":{},\"lateness_max_us\":{},\"compute_p99_us\":{},\"rx_rejected\":{},\"io_errors\":{},\"dropped_records\":{}}}",
            s.t_s, s.ticks, s.state.name(), s.overruns, s.skipped_ticks, s.lateness_p50_us, s.lateness_p99_us, s.lateness_max_us, s.compute_p99_us, s.rx_rejected, s.io_errors, s.dropped_records
        );
        let t = now_ns();
        self.put(self.stats_ch, t, (s.t_s * 1e9) as u64)
    }

    /// Records a raw CAN frame.
    pub fn can(&mut self, item: &LogItem) -> Result<(), RecordError> {
        let f = &item.frame;
        self.buf.clear();
        let _ = write!(self.buf, "{{\"id\":{},\"extended\":{},\"fd\":{},\"len\":{},\"data\":\"", f.id, f.extended, f.fd, f.len);
        for b in f.payload() {
            let _ = write!(self.buf, "{b:02X}");
        }
        self.buf.push_str("\"}");
        let t = item.at.duration_since(SystemTime::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0);
        let ch = if item.tx { self.can_tx_ch } else { self.can_rx_ch };
        self.put(ch, t, t)
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<u64, RecordError> {
        self.w.finish().map_err(|e| RecordError { path: self.path.clone(), message: e.to_string() })?;
        Ok(self.messages)
    }
}

/// What `recover` salvaged.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    pub messages: u64,
    pub attachments: u64,
    /// Why reading stopped early, if it did.
    pub stopped_by: Option<String>,
}

/// Copies every readable message (and attachment) of a possibly truncated
/// or damaged MCAP into a new, finished file.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, RecordError> {
    let iname = input.display().to_string();
    let oname = output.display().to_string();
    let bytes = std::fs::read(input).map_err(|e| RecordError { path: iname.clone(), message: e.to_string() })?;
    let oerr = |e: &dyn std::fmt::Display| RecordError { path: oname.clone(), message: e.to_string() };
    let file = File::create(output).map_err(|e| oerr(&e))?;
    let mut w = WriteOptions::new().compression(Some(Compression::Zstd)).profile("").create(BufWriter::new(file)).map_err(|e| oerr(&e))?;
    let mut stopped_by = None;
    let mut messages = 0;
    let mut attachments = 0;
    // Attachments are top-level records: walk them with the linear reader.
    if let Ok(reader) = mcap::read::LinearReader::new_with_options(&bytes, enumset::enum_set!(mcap::read::Options::IgnoreEndMagic)) {
        for rec in reader {
            match rec {
                Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                    let a = Attachment { log_time: header.log_time, create_time: header.create_time, name: header.name, media_type: header.media_type, data };
                    w.attach(&a).map_err(|e| oerr(&e))?;
                    attachments += 1;
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
    }
    match mcap::MessageStream::new_with_options(&bytes, enumset::enum_set!(mcap::read::Options::IgnoreEndMagic)) {
        Ok(stream) => {
            for m in stream {
                match m {
                    Ok(m) => {
                        w.write(&m).map_err(|e| oerr(&e))?;
                        messages += 1;
                    }
                    Err(e) => {
                        stopped_by = Some(format!("{iname}: after message {messages}: {e}"));
                        break;
                    }
                }
            }
        }
        Err(e) => stopped_by = Some(format!("{iname}: {e}")),
    }
    w.finish().map_err(|e| oerr(&e))?;
    Ok(Recovered { messages, attachments, stopped_by })
}
