//! The rig controller on the CAN database: which received messages are the
//! rig's heartbeat, feedback, measured floor and seat, and commands; how an
//! ack is encoded. Resolved once by name (a missing message or signal is an
//! error naming it); per frame it is table lookups only.
//!
//! Pure: decoded frames in, controller events and ack frames out.

use super::Frame;
use super::dbc::{Database, MessageDef};
use super::inputs::Decoded;
use crate::analysis::kinematics::SensorXY;
use crate::rig::controller::{AckOut, CommandSource, RigController};
use crate::rig::description::{SetpointMode, ShakerRig};

/// Why the rig cannot be driven with this database or layout.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RigLinkError {
    #[error("{file}: the rig link needs message {message}")]
    MissingMessage { file: String, message: String },
    #[error("{file}: message {message} has no signal {signal}")]
    MissingSignal { file: String, message: String, signal: String },
    #[error(
        "{rig}: actuator {n} sits at ({x:.3}, {y:.3}) m but cab mount {n} of the model is at ({mx:.3}, {my:.3}) m; actuators must stand under the mounts (within 1 mm)"
    )]
    Misplaced { rig: String, n: usize, x: f64, y: f64, mx: f64, my: f64 },
    #[error(
        "{file}: {message}.{signal} covers ±{range} but {rig} allows {limit} for actuator {n}; the limit would be clipped on the wire"
    )]
    RangeTooSmall { file: String, message: String, signal: String, range: f64, rig: String, limit: f64, n: usize },
}

#[derive(Debug, Clone, Copy)]
struct Feedback {
    msg: usize,
    disp: usize,
    force: usize,
}

#[derive(Debug, Clone, Copy)]
struct Floor {
    msg: usize,
    accel: [usize; 2],
    echo: usize,
}

/// The controller and its DBC mapping.
pub struct RigLink {
    pub ctl: RigController,
    heartbeat: (usize, usize),
    feedback: [Feedback; 4],
    floor: [Floor; 2],
    seat: Option<(usize, usize)>,
    command: (usize, usize, usize),
    ack: MessageDef,
    ack_counter: u8,
    ack_values: Vec<f64>,
}

impl RigLink {
    /// `mounts`: the model's cab mount points (the floor sensors), which the actuators must stand under.
    // Long by design: every message and signal the link uses is looked up
    // here once, each with its own error, so the tick indexes and never searches.
    pub fn new(
        db: &Database,
        rig: &ShakerRig,
        mounts: &[SensorXY; 4],
        dt_s: f64,
        auto_start: bool,
    ) -> Result<Self, RigLinkError> {
        let file = db.origin.clone();
        let msg = |name: &str| -> Result<(usize, &MessageDef), RigLinkError> {
            let k = db
                .index_of(name)
                .ok_or_else(|| RigLinkError::MissingMessage { file: file.clone(), message: name.into() })?;
            Ok((k, &db.messages[k]))
        };
        let sig = |m: &MessageDef, name: &str| {
            m.signal_index(name).ok_or_else(|| RigLinkError::MissingSignal {
                file: file.clone(),
                message: m.name.clone(),
                signal: name.into(),
            })
        };
        for (n, (a, m)) in rig.actuators.iter().zip(mounts).enumerate() {
            if (a.x_m - m.x_m).abs() > 1e-3 || (a.y_m - m.y_m).abs() > 1e-3 {
                return Err(RigLinkError::Misplaced {
                    rig: rig.file.clone(),
                    n: n + 1,
                    x: a.x_m,
                    y: a.y_m,
                    mx: m.x_m,
                    my: m.y_m,
                });
            }
            let (_, sp) = msg(&format!("RIG_SETPOINT_{}", n + 1))?;
            // Displacement mode sends velocity and acceleration as 0: only
            // the stroke must fit the wire then.
            let feedforward = rig.setpoint_mode == SetpointMode::DisplacementFeedforward;
            for (signal, limit) in [
                (format!("RigDisp{}", n + 1), a.limits.stroke_m),
                (format!("RigVel{}", n + 1), if feedforward { a.limits.max_velocity_m_s } else { 0.0 }),
                (format!("RigAccel{}", n + 1), if feedforward { a.limits.max_accel_m_s2 } else { 0.0 }),
            ] {
                let s = &sp.signals[sig(sp, &signal)?];
                let range = s.max.min(-s.min);
                if range < limit {
                    return Err(RigLinkError::RangeTooSmall {
                        file: file.clone(),
                        message: sp.name.clone(),
                        signal,
                        range,
                        rig: rig.file.clone(),
                        limit,
                        n: n + 1,
                    });
                }
            }
        }
        let (hk, hm) = msg("RIG_HEARTBEAT")?;
        let heartbeat = (hk, sig(hm, "RigState")?);
        let mut feedback = [Feedback { msg: 0, disp: 0, force: 0 }; 4];
        for (i, f) in feedback.iter_mut().enumerate() {
            let (k, m) = msg(&format!("RIG_FEEDBACK_{}", i + 1))?;
            *f = Feedback {
                msg: k,
                disp: sig(m, &format!("RigMeasDisp{}", i + 1))?,
                force: sig(m, &format!("RigForce{}", i + 1))?,
            };
        }
        let floor_of = |name: &str, a: usize| -> Result<Floor, RigLinkError> {
            let (k, m) = msg(name)?;
            Ok(Floor {
                msg: k,
                accel: [sig(m, &format!("RigFloor{a}Accel"))?, sig(m, &format!("RigFloor{}Accel", a + 1))?],
                echo: sig(m, "RigEchoTick")?,
            })
        };
        let floor = [floor_of("RIG_FLOOR_ACCEL_A", 1)?, floor_of("RIG_FLOOR_ACCEL_B", 3)?];
        let seat = match db.index_of("RIG_SEAT_ACCEL") {
            Some(k) => Some((k, sig(&db.messages[k], "RigSeatAccel")?)),
            None => None,
        };
        let (ck, cm) = msg("RIG_COMMAND")?;
        let command = (ck, sig(cm, "Command")?, sig(cm, "CommandSeq")?);
        let (_, am) = msg("RIG_COMMAND_ACK")?;
        for s in ["AckResult", "AckCommand", "AckState", "AckSeq"] {
            sig(am, s)?;
        }
        Ok(Self {
            ctl: RigController::new(rig, dt_s, auto_start),
            heartbeat,
            feedback,
            floor,
            seat,
            command,
            ack_values: vec![0.0; am.signals.len()],
            ack: am.clone(),
            ack_counter: 0,
        })
    }

    /// Hands one accepted frame to the controller. Returns the answer when
    /// the frame was a command. Frames of other messages are ignored here:
    /// only `RIG_COMMAND` can move the state machine.
    pub fn on_frame(&mut self, d: &Decoded) -> Option<AckOut> {
        let k = d.message;
        let v = &d.values;
        if k == self.heartbeat.0 {
            self.ctl.on_heartbeat(v[self.heartbeat.1] as u8);
        } else if k == self.command.0 {
            let code = v[self.command.1];
            let seq = v[self.command.2] as u8;
            return Some(self.ctl.command(if code.is_finite() { code as u8 } else { 0 }, seq, CommandSource::Can));
        } else if let Some(i) = self.feedback.iter().position(|f| f.msg == k) {
            let f = self.feedback[i];
            self.ctl.on_feedback(i, v[f.disp], v[f.force]);
        } else if let Some(j) = self.floor.iter().position(|f| f.msg == k) {
            let f = self.floor[j];
            self.ctl.on_floor(j, [v[f.accel[0]], v[f.accel[1]]], v[f.echo] as u8);
        } else if let Some((sk, s)) = self.seat
            && sk == k
        {
            self.ctl.on_seat(v[s]);
        }
        None
    }

    /// The `RIG_COMMAND_ACK` frame for an answer. Real-time safe.
    pub fn ack_frame(&mut self, a: &AckOut) -> Frame {
        let m = &self.ack;
        for (s, v) in m.signals.iter().zip(self.ack_values.iter_mut()) {
            *v = match s.name.as_str() {
                "AckResult" => a.result as u8 as f64,
                "AckCommand" => f64::from(a.code.min(15)),
                "AckState" => f64::from(crate::rig::controller::state_code(a.state)),
                "AckSeq" => f64::from(a.seq),
                _ => 0.0,
            };
        }
        let (f, _) = m.encode(&self.ack_values, self.ack_counter);
        self.ack_counter = (self.ack_counter + 1) & 0x0F;
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::dbc::EMBEDDED_DBC;
    use crate::can::inputs::InputDecoder;
    use crate::config::shaker::{EMBEDDED_SHAKER, parse_shaker};
    use crate::rig::controller::AckResult;
    use crate::rig::state::RigState;

    fn mounts() -> [SensorXY; 4] {
        [(-0.1, -0.7), (-0.1, 0.68), (0.524, -0.7), (0.524, 0.68)].map(|(x, y)| SensorXY { x_m: x, y_m: y })
    }

    #[test]
    fn commands_are_decoded_and_acked_and_rogue_frames_never_move_the_state() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let rig = parse_shaker("r", EMBEDDED_SHAKER).unwrap();
        let mut link = RigLink::new(&db, &rig, &mounts(), 1e-3, false).unwrap();
        let mut dec = InputDecoder::new(db.clone());
        let frame = |name: &str, vals: &[(&str, f64)], counter: u8| {
            let m = db.message(name).unwrap();
            let mut v = vec![0.0; m.signals.len()];
            for (s, x) in vals {
                v[m.signal_index(s).unwrap()] = *x;
            }
            m.encode(&v, counter).0
        };
        // Heartbeat and feedback so that ARM's preconditions hold.
        link.ctl.begin_tick(0);
        for f in [
            frame("RIG_HEARTBEAT", &[("RigState", 0.0)], 1),
            frame("RIG_FEEDBACK_1", &[], 1),
            frame("RIG_FEEDBACK_2", &[], 1),
            frame("RIG_FEEDBACK_3", &[], 1),
            frame("RIG_FEEDBACK_4", &[], 1),
            frame("RIG_FLOOR_ACCEL_A", &[("RigEchoTick", 255.0)], 1),
            frame("RIG_FLOOR_ACCEL_B", &[("RigEchoTick", 255.0)], 1),
        ] {
            assert!(link.on_frame(&dec.accept(&f).unwrap()).is_none());
        }
        // Rogue: a good ARM under another ID, a corrupted ARM, a short ARM,
        // our own ack ID, an extended-ID copy. None reaches the controller.
        let arm = frame("RIG_COMMAND", &[("Command", 1.0), ("CommandSeq", 5.0)], 2);
        let mut other = arm;
        other.id = 0x142;
        let mut bad = arm;
        bad.data[2] ^= 1;
        let mut short = arm;
        short.len = 3;
        let mut ext = arm;
        ext.extended = true;
        let mut ours = arm;
        ours.id = 0x101;
        for f in [other, bad, short, ext, ours] {
            if let Ok(d) = dec.accept(&f) {
                link.on_frame(&d);
            }
        }
        assert_eq!(link.ctl.state(), RigState::Idle);
        // The real command is accepted and answered.
        let a = link.on_frame(&dec.accept(&arm).unwrap()).unwrap();
        assert_eq!((a.result, a.state, a.seq), (AckResult::Accepted, RigState::Armed, 5));
        let f = link.ack_frame(&a);
        let ack_db = InputDecoder::for_node(db.clone(), "RIG").accept(&f).unwrap();
        let m = db.message("RIG_COMMAND_ACK").unwrap();
        assert_eq!(ack_db.values[m.signal_index("AckState").unwrap()], 1.0);
        assert_eq!(ack_db.values[m.signal_index("AckSeq").unwrap()], 5.0);
        // A replayed (stale-counter) ARM is rejected by E2E before the state machine.
        assert!(dec.accept(&arm).is_err());
    }

    #[test]
    fn misplaced_actuators_and_narrow_signals_are_refused() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let mut rig = parse_shaker("r", EMBEDDED_SHAKER).unwrap();
        rig.actuators[2].x_m += 0.01;
        let e = RigLink::new(&db, &rig, &mounts(), 1e-3, false).err().unwrap().to_string();
        assert!(e.contains("actuator 3"), "{e}");
        let mut rig = parse_shaker("r", EMBEDDED_SHAKER).unwrap();
        rig.actuators[0].limits.max_accel_m_s2 = 60.0;
        let e = RigLink::new(&db, &rig, &mounts(), 1e-3, false).err().unwrap().to_string();
        assert!(e.contains("RigAccel1"), "{e}");
    }
}
