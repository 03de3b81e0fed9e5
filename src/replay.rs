//! Replay sources: a recorded MCAP, a `candump -L` log or a CSV of measured
//! accelerations, turned into a time-ordered list of events for the CAN bus
//! and zenoh. Pure: bytes and text in, events out; pacing is the caller's.

use crate::can::Frame;
use crate::can::candump;
use crate::can::dbc::Database;
use crate::record::Record;

/// What an event puts on the wire.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    Can(Frame),
    /// A zenoh sample: the key below `roller/<rig-id>/`, and its payload.
    Zenoh {
        key: String,
        bytes: Vec<u8>,
    },
}

/// One replayed event at `t_s` seconds from the source's start.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub t_s: f64,
    pub payload: Payload,
}

/// Why a source cannot be replayed; names the file and the record.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{file}: {message}")]
pub struct ReplayError {
    pub file: String,
    pub message: String,
}

/// Events in time order, from 0 at the first.
pub fn in_order(mut ev: Vec<Event>) -> Vec<Event> {
    ev.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    if let Some(t0) = ev.first().map(|e| e.t_s) {
        for e in &mut ev {
            e.t_s -= t0;
        }
    }
    ev
}

/// Frames sent by the recorded run (`/can/tx`) and every scalar channel
/// (onto zenoh, under the topic's name), at their recorded times. A damaged
/// file replays up to the damage, which is reported.
pub fn from_mcap(file: &str, bytes: &[u8]) -> Result<(Vec<Event>, Option<String>), ReplayError> {
    let mut ev = Vec::new();
    let damage = mcap_events(file, bytes, &mut ev)?;
    Ok((in_order(ev), damage))
}

/// The events of one MCAP file (one part of a recording), added to `ev`
/// at their absolute log times; the damage, if the file has any.
pub fn mcap_events(file: &str, bytes: &[u8], ev: &mut Vec<Event>) -> Result<Option<String>, ReplayError> {
    use crate::io::mcap_read::{Stop, each_message};
    let before = ev.len();
    let res = each_message(bytes, |k, m| {
        let t_s = m.log_time as f64 * 1e-9;
        if m.topic == "/can/tx" {
            ev.push(Event {
                t_s,
                payload: Payload::Can(can_tx_frame(m.data).map_err(|e| format!("message {k} on /can/tx: {e}"))?),
            });
        } else if (m.topic.starts_with("/seat/") || m.topic.starts_with("/cab/") || m.topic.starts_with("/measured/"))
            && m.message_encoding == "json"
        {
            ev.push(Event {
                t_s,
                payload: Payload::Zenoh { key: m.topic.trim_start_matches('/').to_string(), bytes: m.data.to_vec() },
            });
        }
        Ok(())
    });
    match res {
        Ok(_) => Ok(None),
        // A damaged file replays up to the damage, which is reported.
        Err(Stop::Damage(why)) => {
            Ok(Some(format!("{file}: {why}; replaying the {} events before it", ev.len() - before)))
        }
        Err(Stop::Callback(why)) => Err(ReplayError { file: file.into(), message: why }),
    }
}

/// A `/can/tx` message (`{"id":…,"data":"0A1B…","extended":…,"fd":…}`) as a frame.
fn can_tx_frame(json: &[u8]) -> Result<Frame, String> {
    let v: serde_json::Value = serde_json::from_slice(json).map_err(|e| e.to_string())?;
    let hex = v["data"].as_str().unwrap_or("");
    // Byte pairs, not char slices: a non-ASCII character must be an error, not a panic.
    let data: Option<Vec<u8>> = hex
        .len()
        .is_multiple_of(2)
        .then(|| {
            hex.as_bytes()
                .chunks(2)
                .map(|p| std::str::from_utf8(p).ok().and_then(|s| u8::from_str_radix(s, 16).ok()))
                .collect()
        })
        .flatten();
    match (v["id"].as_u64().and_then(|id| u32::try_from(id).ok()), data) {
        (Some(id), Some(data)) if data.len() <= crate::can::frame::MAX_DATA => {
            Ok(Frame::new(id, v["extended"].as_bool().unwrap_or(false), v["fd"].as_bool().unwrap_or(false), &data))
        }
        _ => Err("needs an integer id and hex data of at most 64 bytes".into()),
    }
}

/// Every frame of a `candump -L` log, at its logged time.
pub fn from_candump(file: &str, text: &str) -> Result<Vec<Event>, ReplayError> {
    let entries = candump::parse(file, text)
        .map_err(|e| ReplayError { file: file.into(), message: format!("line {}: {}", e.line, e.message) })?;
    Ok(in_order(entries.into_iter().map(|e| Event { t_s: e.t_s(), payload: Payload::Can(e.frame) }).collect()))
}

/// Measured floor accelerations of a CSV (`t_s`, `floor1..4_accel_m_s2`):
/// as zenoh ingest samples and as `MEAS_FLOOR_ACCEL_A/B` frames, E2E-protected.
pub fn from_measured_csv(rec: &Record, db: &Database) -> Result<Vec<Event>, ReplayError> {
    let err = |message: String| ReplayError { file: rec.origin.clone(), message };
    let cols: Vec<&[f64]> = (1..=4)
        .map(|n| {
            rec.column(&format!("floor{n}_accel_m_s2"))
                .ok_or_else(|| err(format!("missing column `floor{n}_accel_m_s2`")))
        })
        .collect::<Result<_, _>>()?;
    let ma = db.message("MEAS_FLOOR_ACCEL_A").ok_or_else(|| err("the DBC has no MEAS_FLOOR_ACCEL_A".into()))?;
    let mb = db.message("MEAS_FLOOR_ACCEL_B").ok_or_else(|| err("the DBC has no MEAS_FLOOR_ACCEL_B".into()))?;
    let mut ev = Vec::with_capacity(rec.len() * 6);
    for k in 0..rec.len() {
        let t = rec.t_s[k];
        for n in 0..4 {
            let body = format!("{{\"seq\":{k},\"t_s\":{t:?},\"value\":{:?}}}", cols[n][k]);
            ev.push(Event {
                t_s: t,
                payload: Payload::Zenoh { key: format!("measured/floor/{}/accel", n + 1), bytes: body.into_bytes() },
            });
        }
        let c = (k % 16) as u8;
        ev.push(Event { t_s: t, payload: Payload::Can(ma.encode(&[0.0, 0.0, cols[0][k], cols[1][k]], c).0) });
        ev.push(Event { t_s: t, payload: Payload::Can(mb.encode(&[0.0, 0.0, cols[2][k], cols[3][k]], c).0) });
    }
    Ok(in_order(ev))
}

/// Keeps the events with `from ≤ t < to`, re-based to start at zero.
pub fn window(ev: Vec<Event>, from_s: f64, to_s: Option<f64>) -> Vec<Event> {
    in_order(ev.into_iter().filter(|e| e.t_s >= from_s && to_s.is_none_or(|t| e.t_s < t)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::dbc::EMBEDDED_DBC;

    #[test]
    fn candump_events_are_relative_and_bad_hex_names_the_line() {
        let ev = from_candump("l.log", "(100.500000) vcan0 110#00\n(100.000000) vcan0 111#01\n").unwrap();
        assert_eq!(ev.len(), 2);
        assert_eq!(ev[0].t_s, 0.0);
        assert!((ev[1].t_s - 0.5).abs() < 1e-9);
        let e = from_candump("l.log", "(1.000000) vcan0 110#00\n(1.001000) vcan0 110#0Z\n").unwrap_err().to_string();
        assert!(e.starts_with("l.log:") && e.contains("2") && e.contains("bad data byte"), "{e}");
    }

    #[test]
    fn measured_csv_becomes_zenoh_samples_and_protected_frames() {
        let rec = Record::from_csv(
            "m.csv",
            "t_s,floor1_accel_m_s2,floor2_accel_m_s2,floor3_accel_m_s2,floor4_accel_m_s2\n0,1,2,3,4\n0.002,1,2,3,4\n",
        )
        .unwrap();
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let ev = from_measured_csv(&rec, &db).unwrap();
        assert_eq!(ev.len(), 12);
        let frames: Vec<&Frame> =
            ev.iter().filter_map(|e| if let Payload::Can(f) = &e.payload { Some(f) } else { None }).collect();
        let mut dec = crate::can::inputs::InputDecoder::new(db);
        for f in frames {
            assert!(dec.accept(f).is_ok());
        }
        let w = window(ev, 0.001, None);
        assert_eq!(w.len(), 6);
        assert_eq!(w[0].t_s, 0.0);
    }
}
