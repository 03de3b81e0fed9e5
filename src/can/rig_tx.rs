//! The frames a rig controller sends back (heartbeat, actuator feedback,
//! measured floor and seat accelerations, commands), encoded from the rig
//! emulator's measurement with the active faults applied.
//!
//! Pure: a measurement in, frames out, one call per tick.

use super::Frame;
use super::dbc::{Database, MessageDef};
use crate::rig::description::ShakerRig;
use crate::rig::emulator::{Active, Measurement};

/// Why the emulator cannot talk to this database.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{file}: the rig emulator needs message {message}")]
pub struct EmulatorDbError {
    pub file: String,
    pub message: String,
}

/// One message the rig sends, with the places of its signals looked up
/// once (the emulator's tick sets them by index, not by name).
struct Out {
    msg: MessageDef,
    values: Vec<f64>,
    counter: u8,
    slots: Vec<Option<usize>>,
}

impl Out {
    /// Sets the `k`-th of the signals named at construction; a signal the
    /// database lacks is skipped.
    fn set(&mut self, k: usize, v: f64) {
        if let Some(i) = self.slots[k] {
            self.values[i] = v;
        }
    }
}

/// A frame to send and the emulator tick it may leave at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outgoing {
    pub frame: Frame,
    pub release_tick: u64,
    /// Not a data frame: report bus-off (an error frame) instead of `frame`.
    pub bus_off: bool,
}

/// Encodes what the rig sends, with the active faults applied.
pub struct RigTx {
    heartbeat: Out,
    feedback: Vec<Out>,
    floor: [Out; 2],
    seat: Out,
    command: Out,
    command_seq: u8,
    hb_every: u64,
    fb_every: u64,
    next_hb: u64,
    next_fb: u64,
    stroke_m: [f64; 4],
    max_force_n: [f64; 4],
    bus_off_sent: bool,
}

impl RigTx {
    pub fn new(db: &Database, rig: &ShakerRig, dt_s: f64) -> Result<Self, EmulatorDbError> {
        let out = |name: &str, signals: &[String]| -> Result<Out, EmulatorDbError> {
            let msg = db
                .message(name)
                .ok_or_else(|| EmulatorDbError { file: db.origin.clone(), message: name.into() })?
                .clone();
            let slots = signals.iter().map(|s| msg.signal_index(s)).collect();
            Ok(Out { values: vec![0.0; msg.signals.len()], msg, counter: 0, slots })
        };
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        Ok(Self {
            heartbeat: out("RIG_HEARTBEAT", &names(&["RigState", "RigUptime"]))?,
            feedback: (1..=4)
                .map(|i| {
                    out(
                        &format!("RIG_FEEDBACK_{i}"),
                        &[format!("RigMeasDisp{i}"), format!("RigForce{i}"), format!("RigStatus{i}")],
                    )
                })
                .collect::<Result<_, _>>()?,
            floor: [
                out("RIG_FLOOR_ACCEL_A", &names(&["RigFloor1Accel", "RigFloor2Accel", "RigEchoTick"]))?,
                out("RIG_FLOOR_ACCEL_B", &names(&["RigFloor3Accel", "RigFloor4Accel", "RigEchoTick"]))?,
            ],
            seat: out("RIG_SEAT_ACCEL", &names(&["RigSeatAccel", "RigEchoTick"]))?,
            command: out("RIG_COMMAND", &names(&["Command", "CommandSeq"]))?,
            command_seq: 0,
            hb_every: ((rig.emulator.heartbeat_period_s / dt_s).round() as u64).max(1),
            fb_every: ((rig.emulator.feedback_period_s / dt_s).round() as u64).max(1),
            next_hb: 0,
            next_fb: 0,
            stroke_m: rig.actuators.map(|a| a.limits.stroke_m),
            max_force_n: rig.actuators.map(|a| a.max_force_n),
            bus_off_sent: false,
        })
    }

    fn emit(o: &mut Out, a: &Active, release_tick: u64, sink: &mut impl FnMut(Outgoing)) {
        let (mut f, _) = o.msg.encode(&o.values, o.counter);
        if !a.counter_freeze {
            o.counter = (o.counter + 1) & 0x0F;
        }
        if a.crc_corrupt {
            f.data[0] ^= 0xFF;
        }
        sink(Outgoing { frame: f, release_tick, bus_off: false });
    }

    /// The frames due at wall tick `tick` (ticks since the emulator's
    /// start) for the newest measurement `m`.
    pub fn frames(&mut self, tick: u64, m: &Measurement, a: &Active, dt_s: f64, mut sink: impl FnMut(Outgoing)) {
        let now_tick = tick;
        if a.bus_off {
            if !self.bus_off_sent {
                self.bus_off_sent = true;
                sink(Outgoing { frame: Frame::new(0, false, false, &[]), release_tick: now_tick, bus_off: true });
            }
            return;
        }
        // Cadences by "due", not by multiples: a late wake-up still sends.
        if tick >= self.next_hb && !a.heartbeat_stop {
            self.next_hb = tick + self.hb_every;
            let h = &mut self.heartbeat;
            h.set(0, if m.driven { 2.0 } else { 0.0 });
            h.set(1, ((tick as f64 * dt_s) as u64 % 65_536) as f64);
            Self::emit(h, a, now_tick, &mut sink);
        }
        if a.drop {
            return;
        }
        let release = now_tick + (f64::from(a.delay_ms) * 1e-3 / dt_s).round() as u64;
        let meas = |v: f64| if a.nan { f64::NAN } else { v };
        if tick >= self.next_fb {
            self.next_fb = tick + self.fb_every;
            for (i, o) in self.feedback.iter_mut().enumerate() {
                let (d, f) = if a.out_of_range {
                    (2.0 * self.stroke_m[i], 1.5 * self.max_force_n[i])
                } else {
                    (m.disp_m[i], m.force_n[i])
                };
                o.set(0, meas(d));
                o.set(1, f);
                o.set(2, 0.0);
                Self::emit(o, a, release, &mut sink);
            }
        }
        for (j, o) in self.floor.iter_mut().enumerate() {
            o.set(0, meas(m.floor_accel_m_s2[2 * j]));
            o.set(1, meas(m.floor_accel_m_s2[2 * j + 1]));
            o.set(2, f64::from(m.echo_tick));
            Self::emit(o, a, release, &mut sink);
        }
        self.seat.set(0, meas(m.seat_accel_m_s2));
        self.seat.set(1, f64::from(m.echo_tick));
        Self::emit(&mut self.seat, a, release, &mut sink);
    }

    /// A `RIG_COMMAND` frame (1 arm, 2 start, 3 stop, 4 reset); returns it and its sequence number.
    pub fn command(&mut self, code: u8) -> (Frame, u8) {
        self.command_seq = self.command_seq.wrapping_add(1);
        let seq = self.command_seq;
        self.command.set(0, f64::from(code));
        self.command.set(1, f64::from(seq));
        let (f, _) = self.command.msg.encode(&self.command.values, self.command.counter);
        self.command.counter = (self.command.counter + 1) & 0x0F;
        (f, seq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::dbc::EMBEDDED_DBC;
    use crate::can::e2e::Reject;
    use crate::can::inputs::InputDecoder;
    use crate::config::shaker::{EMBEDDED_SHAKER, parse_shaker};
    use crate::rig::emulator::parse_fault;

    #[test]
    fn injected_faults_show_up_as_the_bridge_would_see_them() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let rig = parse_shaker("r", EMBEDDED_SHAKER).unwrap();
        let mut tx = RigTx::new(&db, &rig, 1e-3).unwrap();
        let mut dec = InputDecoder::new(db.clone());
        let m = Measurement::default();
        let collect = |tx: &mut RigTx, tick: u64, a: &Active| {
            let mut v = Vec::new();
            tx.frames(tick, &m, a, 1e-3, |o| v.push(o));
            v
        };
        let ok = collect(&mut tx, 0, &Active::default());
        assert_eq!(ok.len(), 1 + 4 + 3, "heartbeat, four feedbacks, two floors, seat at tick 0");
        assert!(ok.iter().all(|o| dec.accept(&o.frame).is_ok()));
        let bad = collect(&mut tx, 1, &Active { crc_corrupt: true, ..Active::default() });
        assert!(bad.iter().all(|o| dec.accept(&o.frame) == Err(Reject::BadCrc)));
        let frozen = Active { counter_freeze: true, ..Active::default() };
        let _ = collect(&mut tx, 2, &frozen).iter().map(|o| dec.accept(&o.frame)).count();
        assert!(collect(&mut tx, 3, &frozen).iter().all(|o| dec.accept(&o.frame) == Err(Reject::StaleCounter)));
        let nan = collect(&mut tx, 4, &Active { nan: true, ..Active::default() });
        let d = InputDecoder::new(db.clone()).accept(&nan[0].frame).unwrap();
        assert!(d.values[2].is_nan(), "SNA decodes to NaN");
        let delayed = collect(&mut tx, 5, &Active { delay_ms: 80, ..Active::default() });
        assert!(delayed.iter().all(|o| o.release_tick == 85));
        assert!(collect(&mut tx, 6, &Active { drop: true, ..Active::default() }).is_empty());
        let off = collect(&mut tx, 7, &Active { bus_off: true, ..Active::default() });
        assert!(off.len() == 1 && off[0].bus_off);
        assert!(collect(&mut tx, 8, &Active { bus_off: true, ..Active::default() }).is_empty());
        let plan = [parse_fault("nan@1").unwrap(), parse_fault("delay-20@2").unwrap()];
        assert_eq!(Active::at(&plan, 1.5), Active { nan: true, ..Active::default() });
        assert_eq!(Active::at(&plan, 2.0).delay_ms, 20);
    }
}
