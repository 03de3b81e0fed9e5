//! The status document a session writes at stop (`[outputs] status`): loop
//! timing, bus and zenoh counters, the last decoded inputs, the rig's
//! history and live comparison, real-time setup and the status history.

use serde_json::{Value, json};

use crate::config::launch::Launch;
use crate::rt::runloop::StatusRecord;

use super::realtime::Outcome;

/// The document (pretty-printed by the caller).
pub fn document(launch: &Launch, o: &Outcome) -> Value {
    let (report, lat, comp) = (&o.report, &o.report.lateness, &o.report.compute);
    json!({
        "state": report.state.name(),
        "ticks": report.ticks,
        "wall_s": report.wall_s,
        "rate_hz": launch.rate_hz,
        "overruns": report.overruns,
        "skipped_ticks": report.skipped_ticks,
        "dropped_records": report.dropped_records,
        "model_fault": report.fault.map(|f| f.to_string()),
        "lateness_us": {"p50": lat.quantile_us(0.5), "p99": lat.quantile_us(0.99), "max": lat.max_us(), "mean": lat.mean_us(),
                        "histogram": lat.bins().map(|(edge, n)| json!([edge, n])).collect::<Vec<_>>()},
        "compute_us": {"p50": comp.quantile_us(0.5), "p99": comp.quantile_us(0.99), "max": comp.max_us(), "mean": comp.mean_us()},
        "bus": o.counters.to_json(),
        "loop_io": o.loop_counters.to_json(),
        "zenoh": o.zenoh.as_ref().map(|z| z.to_json()),
        "mcap_messages": o.recorded.mcap.as_ref().map(|m| m.messages),
        "mcap_parts": o.recorded.mcap.as_ref().map(|m| m.parts.iter().map(|p| p.display().to_string()).collect::<Vec<_>>()),
        "foxglove": o.foxglove.as_ref().map(|f| json!({"listen": f.listen, "port": f.port, "sent": f.sent, "dropped": f.dropped})),
        "rx_lost_frames": o.decoder.as_ref().map(|d| d.lost_frames()),
        "inputs": inputs(o),
        "candump_lines": launch.can.as_ref().and_then(|c| c.candump_log.as_ref()).map(|_| o.recorded.candump_lines),
        "rig": rig(o),
        "rt_setup": o.rt_notes.iter().map(|(ok, n)| json!({"granted": ok, "note": n})).collect::<Vec<_>>(),
        "status_history": o.recorded.history.records.iter().map(status).collect::<Vec<_>>(),
        "status_history_dropped": o.recorded.history.dropped,
    })
}

/// The last decoded value of every received message.
fn inputs(o: &Outcome) -> Option<serde_json::Map<String, Value>> {
    o.decoder.as_ref().map(|d| {
        let db = d.database();
        let mut m = serde_json::Map::new();
        for (k, last) in d.last.iter().enumerate() {
            if let Some(dec) = last {
                let msg = &db.messages[k];
                let vals: serde_json::Map<String, Value> =
                    msg.signals.iter().zip(dec.values.iter()).map(|(s, v)| (s.name.clone(), json!(v))).collect();
                m.insert(msg.name.clone(), json!({"counter": dec.counter, "values": vals}));
            }
        }
        m
    })
}

fn rig(o: &Outcome) -> Option<Value> {
    let (g, _) = o.rig.as_ref()?;
    let m = o.recorded.monitor.as_ref();
    Some(json!({
        "state": g.state.name(),
        "cause": g.cause.map(|c| c.name()),
        "limited_steps": g.limited_steps,
        "fault_tick": m.and_then(|m| m.fault_tick),
        "fault_to_neutral_s": m.and_then(|m| m.fault_to_neutral_s()),
        "history": m.map(|m| m.changes.iter().map(|c| json!({"tick": c.tick, "state": c.state.name(), "cause": c.cause.map(|x| x.name())})).collect::<Vec<_>>()),
        "live": m.map(|m| m.to_json(o.report.ticks as f64 * o.dt_tick_s)),
    }))
}

fn status(s: &StatusRecord) -> Value {
    json!({"t_s": s.t_s, "state": s.state.name(), "ticks": s.ticks, "overruns": s.overruns,
        "lateness_p99_us": s.lateness_p99_us, "compute_p99_us": s.compute_p99_us, "rx_rejected": s.rx_rejected, "io_errors": s.io_errors})
}
