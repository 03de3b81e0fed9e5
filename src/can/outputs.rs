//! Maps the model's per-tick outputs and the loop status onto DBC messages,
//! by signal name, and encodes the frames due at each tick.
//!
//! The mapping is resolved once at start-up (an unknown signal name is an
//! error naming it); encoding a tick is allocation-free.

use super::dbc::{Database, MessageDef};
use super::frame::Frame;
use crate::model::TickOutputs;
use crate::rig::controller::{RigTick, cause_code, state_code};

/// The four 1 kHz output messages, the CAN FD frame with every output, and
/// the status: what a full bridge sends.
pub const ALL_OUTPUT_MESSAGES: [&str; 6] =
    ["SEAT_ACCEL", "CAB_ANGULAR_ACCEL", "CAB_FLOOR_ACCEL_A", "CAB_FLOOR_ACCEL_B", "ALL_OUTPUTS_FD", "BRIDGE_STATUS"];

/// Bridge states, as `BRIDGE_STATUS.BridgeState` encodes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BridgeState {
    #[default]
    Init = 0,
    Running = 1,
    Degraded = 2,
    SafeStop = 3,
    Finished = 4,
}

impl BridgeState {
    pub fn name(self) -> &'static str {
        match self {
            BridgeState::Init => "INIT",
            BridgeState::Running => "RUNNING",
            BridgeState::Degraded => "DEGRADED",
            BridgeState::SafeStop => "SAFE_STOP",
            BridgeState::Finished => "FINISHED",
        }
    }
}

/// The loop's state as the status message reports it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopStatus {
    pub state: BridgeState,
    pub overruns: u64,
    pub lateness_p99_us: f64,
    pub model_faulted: bool,
    pub rx_rejected: u64,
    /// Overruns in a row at the last tick.
    pub consecutive_overruns: u32,
    /// The overrun policy stopped the loop.
    pub overrun_stop: bool,
    /// The loop is ending (duration reached, stop requested, fault): I/O winds down.
    pub stopping: bool,
    /// The shaker-rig side, when a rig is configured (filled in by the I/O).
    pub rig: Option<RigTick>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    E2e,
    Seat,
    Pitch,
    Roll,
    Floor(usize),
    RfDisp(usize),
    RfVel(usize),
    RfAccel(usize),
    DrumForce(usize),
    DrumPhase(usize),
    SimTick,
    SimTickLow,
    State,
    Overruns,
    LatenessP99,
    ModelHealth,
    RxRejected,
    RigCtlState,
    RigFaultCause,
    SetpointDisp(usize),
    SetpointVel(usize),
    SetpointAccel(usize),
    SetpointTick,
}

fn indexed(name: &str, prefix: &str) -> Option<usize> {
    let n: usize = name.strip_prefix(prefix)?.parse().ok()?;
    (1..=4).contains(&n).then(|| n - 1)
}

fn source_of(msg: &MessageDef, name: &str) -> Option<Source> {
    if name == format!("{}_CRC", msg.name) || name == format!("{}_Counter", msg.name) {
        return Some(Source::E2e);
    }
    let fixed = match name {
        "SeatAccel" => Some(Source::Seat),
        "CabPitchAccel" => Some(Source::Pitch),
        "CabRollAccel" => Some(Source::Roll),
        "SimTick" => Some(Source::SimTick),
        "SimTickLow" => Some(Source::SimTickLow),
        "BridgeState" => Some(Source::State),
        "OverrunCount" => Some(Source::Overruns),
        "LatenessP99" => Some(Source::LatenessP99),
        "ModelHealth" => Some(Source::ModelHealth),
        "RxRejected" => Some(Source::RxRejected),
        "RigCtlState" => Some(Source::RigCtlState),
        "RigFaultCause" => Some(Source::RigFaultCause),
        "SetpointTick" => Some(Source::SetpointTick),
        _ => None,
    };
    fixed.or_else(|| {
        let strip =
            |s: &str| name.strip_prefix(s).and_then(|r| r.strip_suffix("Accel")).and_then(|d| d.parse::<usize>().ok());
        if let Some(i) = strip("Floor").filter(|i| (1..=4).contains(i)) {
            return Some(Source::Floor(i - 1));
        }
        if let Some(i) = indexed(name, "RfDisp") {
            return Some(Source::RfDisp(i));
        }
        if let Some(i) = indexed(name, "RfVel") {
            return Some(Source::RfVel(i));
        }
        if let Some(i) = indexed(name, "RfAccel") {
            return Some(Source::RfAccel(i));
        }
        // Rig setpoints come from the rig controller (limited, faded), never
        // straight from the model.
        if let Some(i) = indexed(name, "RigDisp") {
            return Some(Source::SetpointDisp(i));
        }
        if let Some(i) = indexed(name, "RigVel") {
            return Some(Source::SetpointVel(i));
        }
        if let Some(i) = indexed(name, "RigAccel") {
            return Some(Source::SetpointAccel(i));
        }
        if let Some(j) = indexed(name, "DrumSoilForce").filter(|j| *j < 2) {
            return Some(Source::DrumForce(j));
        }
        indexed(name, "DrumPhase").filter(|j| *j < 2).map(Source::DrumPhase)
    })
}

/// Why a send list cannot be encoded.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum OutputMapError {
    #[error("{file}: no message named {message}")]
    UnknownMessage { file: String, message: String },
    #[error("{file}: message {message}, signal {signal}: no model output or status field of that name")]
    UnknownSignal { file: String, message: String, signal: String },
    #[error("{file}: message {message} is not transmitted by ROLLER_HIL (transmitter {transmitter})")]
    NotOurs { file: String, message: String, transmitter: String },
}

struct Entry {
    msg: MessageDef,
    sources: Vec<Source>,
    values: Vec<f64>,
    every_ticks: u64,
    counter: u8,
    is_status: bool,
}

/// Counters of the encoder.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EncodeStats {
    pub frames: u64,
    /// Signals clamped to their DBC range.
    pub clamped_signals: u64,
}

/// Encodes the configured messages at their DBC cycle times.
pub struct OutputEncoder {
    entries: Vec<Entry>,
    last_state: Option<(BridgeState, Option<u8>, u8)>,
    pub stats: EncodeStats,
}

impl OutputEncoder {
    /// `names`: messages to send; `tick_ms`: loop period in ms.
    pub fn new(db: &Database, names: &[String], tick_ms: f64) -> Result<Self, OutputMapError> {
        let mut entries = Vec::new();
        for n in names {
            let msg = db
                .message(n)
                .ok_or_else(|| OutputMapError::UnknownMessage { file: db.origin.clone(), message: n.clone() })?;
            if msg.transmitter != "ROLLER_HIL" {
                return Err(OutputMapError::NotOurs {
                    file: db.origin.clone(),
                    message: n.clone(),
                    transmitter: msg.transmitter.clone(),
                });
            }
            let sources = msg
                .signals
                .iter()
                .map(|s| {
                    source_of(msg, &s.name).ok_or_else(|| OutputMapError::UnknownSignal {
                        file: db.origin.clone(),
                        message: msg.name.clone(),
                        signal: s.name.clone(),
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            let every_ticks = msg.cycle_ms.map(|c| ((c as f64 / tick_ms).round() as u64).max(1)).unwrap_or(1);
            let is_status = sources.contains(&Source::State);
            entries.push(Entry {
                values: vec![0.0; msg.signals.len()],
                msg: msg.clone(),
                sources,
                every_ticks,
                counter: 0,
                is_status,
            });
        }
        Ok(Self { entries, last_state: None, stats: EncodeStats::default() })
    }

    /// Whether any configured message carries rig setpoints (which need a rig controller).
    pub fn sends_setpoints(&self) -> bool {
        self.entries.iter().any(|e| {
            e.sources
                .iter()
                .any(|s| matches!(s, Source::SetpointDisp(_) | Source::SetpointVel(_) | Source::SetpointAccel(_)))
        })
    }

    /// Encodes every message due at `tick` and hands each frame to `sink`.
    /// Status messages are also sent at once when the state changes.
    /// Real-time safe.
    pub fn encode_tick(&mut self, tick: u64, o: &TickOutputs, st: &LoopStatus, sink: impl FnMut(&Frame)) {
        self.encode(tick, o, st, false, sink);
    }

    /// Encodes only the status messages, now. Real-time safe.
    pub fn encode_status(&mut self, o: &TickOutputs, st: &LoopStatus, sink: impl FnMut(&Frame)) {
        self.encode(o.tick, o, st, true, sink);
    }

    /// Encodes every 1 kHz message (the ones due every tick) from `o` and
    /// `st` and drops the frames: nothing is sent, and no counter, state
    /// or statistic changes, so the next [`Self::encode_tick`] gives the
    /// same frames as without it. What it is for: run just before a
    /// deadline, it brings the encoder's tables and code back into the
    /// caches that the idle period emptied. Real-time safe.
    pub fn rehearse(&mut self, o: &TickOutputs, st: &LoopStatus) {
        let rig = st.rig.unwrap_or_default();
        for e in self.entries.iter_mut().filter(|e| e.every_ticks == 1) {
            std::hint::black_box(e.fill_and_encode(o, st, &rig));
        }
    }

    fn encode(&mut self, tick: u64, o: &TickOutputs, st: &LoopStatus, status_only: bool, mut sink: impl FnMut(&Frame)) {
        let key = (st.state, st.rig.map(|r| state_code(r.state)), st.rig.map(|r| cause_code(r.cause)).unwrap_or(0));
        let state_changed = self.last_state != Some(key);
        self.last_state = Some(key);
        let rig = st.rig.unwrap_or_default();
        for e in &mut self.entries {
            let due = if status_only {
                e.is_status
            } else {
                // Most messages are due every tick: no 64-bit division for them.
                e.every_ticks == 1 || tick.is_multiple_of(e.every_ticks) || (e.is_status && state_changed)
            };
            if !due {
                continue;
            }
            let (frame, clamped) = e.fill_and_encode(o, st, &rig);
            e.counter = (e.counter + 1) & 0x0F;
            self.stats.frames += 1;
            self.stats.clamped_signals += u64::from(clamped.count_ones());
            sink(&frame);
        }
    }
}

impl Entry {
    /// Fills the signal values from the tick and encodes them with the
    /// current counter (which the caller advances, if it sends the frame).
    fn fill_and_encode(&mut self, o: &TickOutputs, st: &LoopStatus, rig: &RigTick) -> (Frame, u64) {
        for (v, s) in self.values.iter_mut().zip(&self.sources) {
            *v = source_value(*s, o, st, rig);
        }
        self.msg.encode(&self.values, self.counter)
    }
}

/// The physical value a signal's source has at this tick.
fn source_value(s: Source, o: &TickOutputs, st: &LoopStatus, rig: &RigTick) -> f64 {
    match s {
        Source::E2e => 0.0,
        Source::Seat => o.seat_accel_m_s2,
        Source::Pitch => o.cab_pitch_accel_rad_s2,
        Source::Roll => o.cab_roll_accel_rad_s2,
        Source::Floor(i) => o.floor_accel_m_s2[i],
        Source::RfDisp(i) => o.rf_mount_disp_m[i],
        Source::RfVel(i) => o.rf_mount_vel_m_s[i],
        Source::RfAccel(i) => o.rf_mount_accel_m_s2[i],
        Source::DrumForce(j) => o.forces.drum_soil_n[j],
        Source::DrumPhase(j) => f64::from(o.drum_phase[j].code()),
        Source::SimTick => (o.tick % (1u64 << 32)) as f64,
        Source::SimTickLow => (o.tick % (1u64 << 16)) as f64,
        Source::State => st.state as u8 as f64,
        Source::Overruns => st.overruns.min(65_535) as f64,
        Source::LatenessP99 => st.lateness_p99_us.min(4_095.0),
        Source::ModelHealth => f64::from(u8::from(st.model_faulted)),
        Source::RxRejected => st.rx_rejected.min(255) as f64,
        Source::RigCtlState => f64::from(state_code(rig.state)),
        Source::RigFaultCause => f64::from(cause_code(rig.cause)),
        Source::SetpointDisp(i) => rig.setpoint[i].pos_m,
        Source::SetpointVel(i) => rig.setpoint[i].vel_m_s,
        Source::SetpointAccel(i) => rig.setpoint[i].accel_m_s2,
        Source::SetpointTick => (rig.tick % 256) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::dbc::EMBEDDED_DBC;

    #[test]
    fn encodes_at_cycle_times_and_status_on_change() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let names: Vec<String> = ["SEAT_ACCEL", "BRIDGE_STATUS"].iter().map(|s| s.to_string()).collect();
        let mut enc = OutputEncoder::new(&db, &names, 1.0).unwrap();
        let mut st = LoopStatus { state: BridgeState::Running, ..Default::default() };
        let o = TickOutputs { seat_accel_m_s2: 1.234, ..Default::default() };
        let mut ids = Vec::new();
        for tick in 0..250 {
            if tick == 150 {
                st.state = BridgeState::Degraded;
            }
            enc.encode_tick(tick, &TickOutputs { tick, ..o }, &st, |f| ids.push((tick, f.id)));
        }
        let status: Vec<u64> = ids.iter().filter(|(_, id)| *id == 256).map(|(t, _)| *t).collect();
        assert_eq!(status, [0, 100, 150, 200]);
        assert_eq!(ids.iter().filter(|(_, id)| *id == 272).count(), 250);
    }

    #[test]
    fn a_rehearsal_changes_no_frame_the_encoder_sends_after_it() {
        // Two encoders over the same ticks and state changes; one rehearses
        // other outputs and another state before every tick. Same frames,
        // counters and statistics.
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let names: Vec<String> = ALL_OUTPUT_MESSAGES.iter().map(|s| s.to_string()).collect();
        let (mut plain, mut rehearsed) =
            (OutputEncoder::new(&db, &names, 1.0).unwrap(), OutputEncoder::new(&db, &names, 1.0).unwrap());
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let mut st = LoopStatus { state: BridgeState::Running, ..Default::default() };
        for tick in 0..300u64 {
            if tick == 170 {
                st.state = BridgeState::Degraded;
            }
            let x = (tick as f64 * 0.37).sin();
            let o =
                TickOutputs { tick, seat_accel_m_s2: x, floor_accel_m_s2: [x, -x, 0.5, 2.0 * x], ..Default::default() };
            let other = TickOutputs { tick: tick + 7, seat_accel_m_s2: -3.0 * x, ..o };
            rehearsed.rehearse(&other, &LoopStatus { state: BridgeState::SafeStop, overruns: 9, ..st });
            plain.encode_tick(tick, &o, &st, |f| a.push(*f));
            rehearsed.encode_tick(tick, &o, &st, |f| b.push(*f));
        }
        assert_eq!(a.len(), 300 * 5 + 4);
        assert_eq!(a, b);
        assert_eq!(plain.stats, rehearsed.stats);
    }

    #[test]
    fn unknown_signals_and_foreign_messages_are_refused() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let e = OutputEncoder::new(&db, &["RIG_FEEDBACK_1".to_string()], 1.0).err().unwrap();
        assert!(e.to_string().contains("not transmitted by ROLLER_HIL"), "{e}");
        let e = OutputEncoder::new(&db, &["NOPE".to_string()], 1.0).err().unwrap();
        assert!(e.to_string().contains("no message named NOPE"), "{e}");
        let text = EMBEDDED_DBC.replace("SG_ SeatAccel :", "SG_ SeatJerk :");
        let db2 = Database::parse("d2", &text).unwrap();
        let e = OutputEncoder::new(&db2, &["SEAT_ACCEL".to_string()], 1.0).err().unwrap();
        assert!(e.to_string().contains("signal SeatJerk"), "{e}");
    }
}
