//! The bridge's side of the shaker rig: state machine, watchdogs, fade and
//! fault ramps and the limiter, turned into four setpoints per tick.
//!
//! Pure and allocation-free: the caller reports what arrived (heartbeat,
//! feedback, commands) and how the loop is doing; [`RigController::step`]
//! returns the setpoints, the state and the acks. Time is the tick count,
//! so every case is tested without a clock or a bus.

use std::collections::VecDeque;
use std::f64::consts::PI;

use super::limiter::{Command, Limiter};
use super::state::{Ack, FaultCause, Machine, RigCommand, RigState};
use crate::rig::description::{SetpointMode, ShakerRig};

/// Where a command came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandSource {
    Can,
    Zenoh,
    /// `auto_start` or the end of the session.
    Bridge,
}

/// How a command was answered (`RIG_COMMAND_ACK.AckResult`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckResult {
    Accepted = 0,
    /// Not valid in the current state.
    RefusedState = 1,
    /// Valid in this state, but the rig is not ready (heartbeat or feedback missing or stale, rig in FAULT).
    RefusedPrecondition = 2,
    /// Not a command code the bridge knows.
    UnknownCommand = 3,
}

impl AckResult {
    pub fn name(self) -> &'static str {
        match self {
            AckResult::Accepted => "accepted",
            AckResult::RefusedState => "refused: not valid in this state",
            AckResult::RefusedPrecondition => {
                "refused: rig not ready (heartbeat or feedback missing, stale, or rig in FAULT)"
            }
            AckResult::UnknownCommand => "refused: unknown command",
        }
    }
}

/// One answered command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AckOut {
    /// Command code as on the wire (1 arm, 2 start, 3 stop, 4 reset).
    pub code: u8,
    pub seq: u8,
    pub result: AckResult,
    /// State after the command.
    pub state: RigState,
    pub source: CommandSource,
}

/// Wire code of a command (`RIG_COMMAND.Command`).
pub fn command_code(c: RigCommand) -> u8 {
    match c {
        RigCommand::Arm => 1,
        RigCommand::Start => 2,
        RigCommand::Stop => 3,
        RigCommand::Reset => 4,
    }
}

/// The command of a wire code.
pub fn command_of(code: u8) -> Option<RigCommand> {
    match code {
        1 => Some(RigCommand::Arm),
        2 => Some(RigCommand::Start),
        3 => Some(RigCommand::Stop),
        4 => Some(RigCommand::Reset),
        _ => None,
    }
}

/// Wire code of a command by name (`arm`, `start`, `stop`, `reset`, any case).
pub fn command_named(name: &str) -> Option<u8> {
    match name.trim().to_ascii_lowercase().as_str() {
        "arm" => Some(1),
        "start" => Some(2),
        "stop" => Some(3),
        "reset" => Some(4),
        _ => None,
    }
}

/// Wire code of a state (`BRIDGE_STATUS.RigCtlState`).
pub fn state_code(s: RigState) -> u8 {
    match s {
        RigState::Idle => 0,
        RigState::Armed => 1,
        RigState::Running => 2,
        RigState::Stopping => 3,
        RigState::Fault => 4,
    }
}

/// Wire code of a cause (`BRIDGE_STATUS.RigFaultCause`; 0 is none).
pub fn cause_code(c: Option<FaultCause>) -> u8 {
    match c {
        None => 0,
        Some(FaultCause::HeartbeatLost) => 1,
        Some(FaultCause::RigFrameErrors) => 2,
        Some(FaultCause::StaleFeedback) => 3,
        Some(FaultCause::FeedbackInvalid) => 4,
        Some(FaultCause::FeedbackOutOfRange) => 5,
        Some(FaultCause::ModelFault) => 6,
        Some(FaultCause::Overruns) => 7,
        Some(FaultCause::InterfaceDown) => 8,
        Some(FaultCause::RigReportedFault) => 9,
    }
}

/// What the loop reports about itself each tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopHealth {
    pub model_faulted: bool,
    pub consecutive_overruns: u32,
    /// The loop's overrun policy itself gave up.
    pub overrun_stop: bool,
    /// The CAN interface reported down or bus-off since the last tick.
    pub interface_down: bool,
    /// Longest run of rejected frames (CRC, counter, length) of one rig message.
    pub rig_error_streak: u32,
    /// The session is ending: fade out and stop.
    pub stop_requested: bool,
}

/// Which rig measurement a frame carried (for per-message value checks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Feedback(usize),
    FloorA,
    FloorB,
    Seat,
}

impl Channel {
    fn index(self) -> usize {
        match self {
            Channel::Feedback(i) => i.min(3),
            Channel::FloorA => 4,
            Channel::FloorB => 5,
            Channel::Seat => 6,
        }
    }
}

/// The rig side as of one tick: what is sent, recorded and published.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigTick {
    /// Loop tick that produced these setpoints (its low byte is `SetpointTick`).
    pub tick: u64,
    pub state: RigState,
    pub cause: Option<FaultCause>,
    /// Fade gain applied to the model motion, 0..1.
    pub fade: f64,
    /// The limited setpoints as sent (velocity and acceleration are 0 in displacement mode).
    pub setpoint: [Command; 4],
    pub at_neutral: bool,
    /// Setpoint steps the limiter had to alter, since the start.
    pub limited_steps: u64,
    /// Newest feedback, as received.
    pub meas_disp_m: [f64; 4],
    pub meas_force_n: [f64; 4],
    pub meas_seat_m_s2: f64,
    /// Feedback age by the echoed setpoint tick, ticks (`None` before any).
    pub feedback_age_ticks: Option<u64>,
    /// Floor frames handed on at this tick, oldest first, each with the
    /// loop tick of the setpoint it echoes, so a drive's response can be
    /// paired sample by sample whatever the bus latency. A burst larger
    /// than [`MAX_FLOOR_SAMPLES`] waits in the controller's FIFO and goes
    /// out over the next ticks: no frame of a burst is lost to this array.
    pub floor_samples: [FloorSample; MAX_FLOOR_SAMPLES],
    pub floor_sample_count: u8,
    /// Floor frames lost because the FIFO was full ([`FLOOR_FIFO`]
    /// frames waiting), since the start.
    pub floor_samples_dropped: u64,
    /// Most floor frames that arrived in one tick, since the start (a
    /// burst after a stall of the bus or of this loop).
    pub floor_burst_max: u32,
    /// Tick at which FAULT was entered.
    pub fault_tick: Option<u64>,
    /// At the fault: oldest feedback by arrival, and the echoed-tick age
    /// of the floor frames, ticks (what a stale-feedback fault saw).
    pub fault_feedback_ages: Option<(u64, u64)>,
    /// Commands answered at this tick.
    pub acks: [Option<AckOut>; 2],
    /// What the loop reported about itself at this tick.
    pub health: LoopHealth,
}

/// One received `RIG_FLOOR_ACCEL_A` (`frame` 0: floors 1, 2) or `_B`
/// (`frame` 1: floors 3, 4).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FloorSample {
    pub frame: u8,
    /// Loop tick of the setpoint the rig was following when it measured
    /// this sample (the frame's `EchoTick` resolved against its arrival).
    pub echo_tick: u64,
    pub accel_m_s2: [f64; 2],
}

/// Floor frames handed on per tick: four ticks' worth of both frames, so a
/// backlog drains three ticks' worth a tick faster than frames arrive.
pub const MAX_FLOOR_SAMPLES: usize = 8;

/// Floor frames that may wait to be handed on: 256 ticks of both frames.
/// The capture resolves echoed ticks over a longer window
/// (`session::drive`), so a frame that waited here still pairs.
pub const FLOOR_FIFO: usize = 512;

#[derive(Debug, Clone, Copy, PartialEq)]
struct FaultRamp {
    start_tick: u64,
    from_m: [f64; 4],
}

/// The controller.
#[derive(Debug, Clone)]
pub struct RigController {
    rig: ShakerRig,
    dt_s: f64,
    machine: Machine,
    limiters: [Limiter; 4],
    fade_progress: f64,
    tick: u64,
    hb_last: Option<u64>,
    hb_rig_state: u8,
    fb_last: [Option<u64>; 4],
    floor_last: [Option<u64>; 2],
    echo_age_at_arrival: [u64; 2],
    /// Floor frames waiting to be handed on, at most [`FLOOR_FIFO`]
    /// (allocated once: pushes never grow it).
    floor_fifo: VecDeque<FloorSample>,
    /// Floor frames that arrived in the current tick.
    floor_this_tick: u32,
    invalid_streak: [u32; 7],
    range_streak: [u32; 7],
    ramp: Option<FaultRamp>,
    auto_start: bool,
    auto_done: bool,
    hb_timeout_ticks: u64,
    fb_timeout_ticks: u64,
    ramp_ticks: u64,
    out: RigTick,
}

impl RigController {
    pub fn new(rig: &ShakerRig, dt_s: f64, auto_start: bool) -> Self {
        let ticks = |s: f64| (s / dt_s).round().max(1.0) as u64;
        Self {
            limiters: rig.actuators.map(|a| Limiter::new(a.limits, dt_s)),
            hb_timeout_ticks: ticks(rig.heartbeat_timeout_s),
            fb_timeout_ticks: ticks(rig.feedback_timeout_s),
            ramp_ticks: ticks(0.8 * rig.fault_ramp_s),
            rig: rig.clone(),
            dt_s,
            machine: Machine::default(),
            fade_progress: 0.0,
            tick: 0,
            hb_last: None,
            hb_rig_state: 0,
            fb_last: [None; 4],
            floor_last: [None; 2],
            echo_age_at_arrival: [0; 2],
            floor_fifo: VecDeque::with_capacity(FLOOR_FIFO),
            floor_this_tick: 0,
            invalid_streak: [0; 7],
            range_streak: [0; 7],
            ramp: None,
            auto_start,
            auto_done: false,
            out: RigTick { at_neutral: true, ..RigTick::default() },
        }
    }

    pub fn rig(&self) -> &ShakerRig {
        &self.rig
    }

    pub fn state(&self) -> RigState {
        self.machine.state
    }

    pub fn cause(&self) -> Option<FaultCause> {
        self.machine.cause
    }

    /// The newest output.
    pub fn last(&self) -> &RigTick {
        &self.out
    }

    /// Starts a tick: events reported until [`RigController::step`] belong to it.
    pub fn begin_tick(&mut self, tick: u64) {
        self.tick = tick;
        self.out.acks = [None; 2];
        self.floor_this_tick = 0;
    }

    /// A valid `RIG_HEARTBEAT` arrived (`rig_state`: the rig's own state code).
    pub fn on_heartbeat(&mut self, rig_state: u8) {
        self.hb_last = Some(self.tick);
        self.hb_rig_state = rig_state;
    }

    /// Tracks non-finite (SNA) and out-of-range values in a row, per message.
    fn check_values(&mut self, ch: Channel, finite: bool, in_range: bool) {
        let k = ch.index();
        self.invalid_streak[k] = if finite { 0 } else { self.invalid_streak[k] + 1 };
        self.range_streak[k] = if in_range || !finite { 0 } else { self.range_streak[k] + 1 };
    }

    /// A valid `RIG_FEEDBACK_<i+1>` arrived.
    pub fn on_feedback(&mut self, i: usize, disp_m: f64, force_n: f64) {
        let Some(a) = self.rig.actuators.get(i) else { return };
        let finite = disp_m.is_finite() && force_n.is_finite();
        // A measured stroke a little past the commanded range is servo
        // overshoot; past 5 % + 1 mm the actuator is not where it should be.
        let in_range = disp_m.abs() <= 1.05 * a.limits.stroke_m + 1e-3 && force_n.abs() <= a.max_force_n;
        self.check_values(Channel::Feedback(i), finite, in_range);
        self.fb_last[i] = Some(self.tick);
        self.out.meas_disp_m[i] = disp_m;
        self.out.meas_force_n[i] = force_n;
    }

    /// A valid `RIG_FLOOR_ACCEL_A` (`k = 0`) or `_B` (`k = 1`) arrived.
    pub fn on_floor(&mut self, k: usize, accel_m_s2: [f64; 2], echo_tick: u8) {
        let k = k.min(1);
        let finite = accel_m_s2.iter().all(|a| a.is_finite());
        self.check_values(if k == 0 { Channel::FloorA } else { Channel::FloorB }, finite, true);
        self.floor_last[k] = Some(self.tick);
        self.echo_age_at_arrival[k] = u64::from((self.tick as u8).wrapping_sub(echo_tick));
        let s = FloorSample {
            frame: k as u8,
            echo_tick: self.tick.saturating_sub(self.echo_age_at_arrival[k]),
            accel_m_s2,
        };
        self.floor_this_tick += 1;
        // Full: the newest frame is the one lost, so what waits stays in order.
        if self.floor_fifo.len() < FLOOR_FIFO {
            self.floor_fifo.push_back(s);
        } else {
            self.out.floor_samples_dropped += 1;
        }
    }

    /// Hands on the oldest waiting floor frames, [`MAX_FLOOR_SAMPLES`] at most.
    fn hand_on_floor_samples(&mut self) {
        let mut n = 0;
        while n < MAX_FLOOR_SAMPLES
            && let Some(s) = self.floor_fifo.pop_front()
        {
            self.out.floor_samples[n] = s;
            n += 1;
        }
        self.out.floor_sample_count = n as u8;
        self.out.floor_burst_max = self.out.floor_burst_max.max(self.floor_this_tick);
    }

    /// A valid `RIG_SEAT_ACCEL` arrived.
    pub fn on_seat(&mut self, accel_m_s2: f64) {
        self.check_values(Channel::Seat, accel_m_s2.is_finite(), true);
        self.out.meas_seat_m_s2 = accel_m_s2;
    }

    fn heartbeat_fresh(&self) -> bool {
        self.hb_last.is_some_and(|t| self.tick.saturating_sub(t) <= self.hb_timeout_ticks)
    }

    /// Feedback age by the worst of arrival and echoed setpoint tick, ticks.
    fn feedback_age(&self) -> Option<u64> {
        let mut worst = 0;
        for t in self.fb_last {
            worst = worst.max(self.tick.saturating_sub(t?));
        }
        for k in 0..2 {
            worst = worst.max(self.tick.saturating_sub(self.floor_last[k]?) + self.echo_age_at_arrival[k]);
        }
        Some(worst)
    }

    fn feedback_fresh(&self) -> bool {
        self.feedback_age().is_some_and(|a| a <= self.fb_timeout_ticks)
    }

    fn rig_ready(&self) -> bool {
        self.heartbeat_fresh() && self.hb_rig_state != 3 && self.feedback_fresh()
    }

    fn at_neutral(&self) -> bool {
        self.limiters.iter().all(|l| l.position_m().abs() < 1e-6 && l.velocity_m_s().abs() < 1e-5)
    }

    fn push_ack(&mut self, a: AckOut) {
        match self.out.acks.iter_mut().find(|s| s.is_none()) {
            Some(slot) => *slot = Some(a),
            // More than two in one tick: keep the newest.
            None => self.out.acks[1] = Some(a),
        }
    }

    /// Applies one command (wire code) and answers it.
    pub fn command(&mut self, code: u8, seq: u8, source: CommandSource) -> AckOut {
        let ack = |result, state| AckOut { code, seq, result, state, source };
        let a = match command_of(code) {
            None => ack(AckResult::UnknownCommand, self.machine.state),
            Some(c) => {
                let needs_rig = matches!(c, RigCommand::Arm | RigCommand::Start);
                let valid_here = matches!(
                    (self.machine.state, c),
                    (RigState::Idle, RigCommand::Arm) | (RigState::Armed, RigCommand::Start)
                );
                if needs_rig && valid_here && !self.rig_ready() {
                    ack(AckResult::RefusedPrecondition, self.machine.state)
                } else {
                    let before = self.machine.state;
                    match self.machine.command(c, self.at_neutral()) {
                        Ack::Accepted(s) => {
                            if s == RigState::Running && before == RigState::Armed {
                                self.fade_progress = 0.0;
                            }
                            if s == RigState::Idle {
                                self.ramp = None;
                                self.invalid_streak = [0; 7];
                                self.range_streak = [0; 7];
                            }
                            ack(AckResult::Accepted, s)
                        }
                        Ack::Refused(s) => ack(AckResult::RefusedState, s),
                    }
                }
            }
        };
        self.push_ack(a);
        a
    }

    fn supervise(&mut self, h: &LoopHealth) {
        let max_err = self.rig.max_consecutive_rig_errors;
        let live = matches!(self.machine.state, RigState::Armed | RigState::Running | RigState::Stopping);
        let cause = if h.model_faulted {
            Some(FaultCause::ModelFault)
        } else if h.overrun_stop || h.consecutive_overruns >= self.rig.max_consecutive_overruns {
            Some(FaultCause::Overruns)
        } else if h.interface_down {
            Some(FaultCause::InterfaceDown)
        } else if h.rig_error_streak >= max_err {
            Some(FaultCause::RigFrameErrors)
        } else if self.invalid_streak.iter().any(|s| *s >= max_err) {
            Some(FaultCause::FeedbackInvalid)
        } else if self.range_streak.iter().any(|s| *s >= max_err) {
            Some(FaultCause::FeedbackOutOfRange)
        } else if live && !self.heartbeat_fresh() {
            Some(FaultCause::HeartbeatLost)
        } else if live && !self.feedback_fresh() {
            Some(FaultCause::StaleFeedback)
        } else if live && self.hb_rig_state == 3 {
            Some(FaultCause::RigReportedFault)
        } else {
            None
        };
        if let Some(c) = cause
            && self.machine.state != RigState::Fault
        {
            self.machine.fault(c);
            let arrival = self
                .fb_last
                .iter()
                .chain(&self.floor_last)
                .map(|t| t.map_or(u64::MAX, |t| self.tick.saturating_sub(t)))
                .max()
                .unwrap_or(0);
            self.out.fault_feedback_ages = Some((arrival, self.echo_age_at_arrival.iter().copied().max().unwrap_or(0)));
        }
    }

    /// One tick: `target_m` is the model's rear-frame motion under each
    /// mount, relative to static equilibrium. Real-time safe.
    pub fn step(&mut self, target_m: &[f64; 4], h: &LoopHealth) -> &RigTick {
        self.out.health = *h;
        self.supervise(h);
        if self.auto_start
            && !self.auto_done
            && !h.stop_requested
            && self.machine.state == RigState::Idle
            && self.rig_ready()
        {
            self.command(command_code(RigCommand::Arm), 0, CommandSource::Bridge);
            let a = self.command(command_code(RigCommand::Start), 0, CommandSource::Bridge);
            self.auto_done = a.result == AckResult::Accepted;
        }
        if h.stop_requested && matches!(self.machine.state, RigState::Running | RigState::Armed) {
            self.command(command_code(RigCommand::Stop), 0, CommandSource::Bridge);
        }
        let step = if self.rig.fade_s > 0.0 { self.dt_s / self.rig.fade_s } else { 1.0 };
        match self.machine.state {
            RigState::Running => self.fade_progress = (self.fade_progress + step).min(1.0),
            RigState::Stopping => self.fade_progress = (self.fade_progress - step).max(0.0),
            _ => self.fade_progress = 0.0,
        }
        if self.machine.state == RigState::Fault && self.ramp.is_none() {
            self.ramp = Some(FaultRamp { start_tick: self.tick, from_m: self.limiters.map(|l| l.position_m()) });
            self.out.fault_tick = Some(self.tick);
        }
        // Raised-cosine shapes: no velocity step at either end of a ramp.
        let gain = 0.5 * (1.0 - (PI * self.fade_progress).cos());
        let ramp_gain = self.ramp.map(|r| {
            let x = (self.tick.saturating_sub(r.start_tick) as f64 / self.ramp_ticks as f64).min(1.0);
            (r.from_m, 0.5 * (1.0 + (PI * x).cos()))
        });
        let ff = self.rig.setpoint_mode == SetpointMode::DisplacementFeedforward;
        for i in 0..4 {
            let target = match (self.machine.state, ramp_gain) {
                (RigState::Fault, Some((from, g))) => from[i] * g,
                (RigState::Running | RigState::Stopping, _) => gain * target_m[i],
                _ => 0.0,
            };
            let mut c = self.limiters[i].step(target);
            if c.limited {
                self.out.limited_steps += 1;
            }
            if !ff {
                c.vel_m_s = 0.0;
                c.accel_m_s2 = 0.0;
            }
            self.out.setpoint[i] = c;
        }
        let neutral = self.at_neutral();
        if self.machine.state == RigState::Stopping && self.fade_progress == 0.0 && neutral {
            self.machine.stopped();
        }
        self.out.tick = self.tick;
        self.out.state = self.machine.state;
        self.out.cause = self.machine.cause;
        self.out.fade = gain;
        self.out.at_neutral = neutral;
        self.out.feedback_age_ticks = self.feedback_age();
        self.hand_on_floor_samples();
        if self.machine.state != RigState::Fault {
            self.out.fault_tick = None;
        }
        &self.out
    }

    /// The loop may end: nothing is moving and nothing will.
    pub fn safe_to_stop(&self) -> bool {
        match self.machine.state {
            RigState::Idle => self.at_neutral(),
            RigState::Fault => self.at_neutral(),
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::shaker::{EMBEDDED_SHAKER, parse_shaker};
    use proptest::prelude::*;

    const DT: f64 = 1e-3;

    fn rig() -> ShakerRig {
        parse_shaker("rig/shaker-4post.toml", EMBEDDED_SHAKER).unwrap()
    }

    /// A well-behaved rig: heartbeat every 20 ticks, feedback every 10,
    /// floor frames every tick echoing the previous tick.
    fn feed(c: &mut RigController, tick: u64) {
        if tick.is_multiple_of(20) {
            c.on_heartbeat(2);
        }
        if tick.is_multiple_of(10) {
            for i in 0..4 {
                c.on_feedback(i, 0.0, 100.0);
            }
        }
        let echo = tick.wrapping_sub(1) as u8;
        c.on_floor(0, [0.1, 0.2], echo);
        c.on_floor(1, [0.1, 0.2], echo);
        c.on_seat(0.3);
    }

    fn target(tick: u64) -> [f64; 4] {
        let t = tick as f64 * DT;
        let s = 0.02 * (2.0 * PI * 2.0 * t).sin();
        [s, -s, 0.5 * s, 0.01]
    }

    fn assert_within_limits(r: &ShakerRig, prev: &[Command; 4], now: &[Command; 4]) {
        for i in 0..4 {
            let l = r.actuators[i].limits;
            let (p, v) = (now[i].pos_m, (now[i].pos_m - prev[i].pos_m) / DT);
            assert!(p.abs() <= l.stroke_m + 1e-12, "stroke {p}");
            assert!(v.abs() <= l.max_velocity_m_s + 1e-9, "velocity {v}");
            let a = (v - (prev[i].vel_m_s)) / DT;
            assert!(a.abs() <= l.max_accel_m_s2 * (1.0 + 1e-6) + 1e-6, "accel {a}");
        }
    }

    #[test]
    fn arm_start_fade_in_track_and_fade_out() {
        let r = rig();
        let mut c = RigController::new(&r, DT, false);
        c.begin_tick(0);
        assert_eq!(c.command(1, 7, CommandSource::Can).result, AckResult::RefusedPrecondition, "no heartbeat yet");
        let h = LoopHealth::default();
        for tick in 0..100 {
            c.begin_tick(tick);
            feed(&mut c, tick);
            c.step(&target(tick), &h);
        }
        assert_eq!(c.command(2, 8, CommandSource::Can).result, AckResult::RefusedState, "start before arm");
        assert_eq!(
            c.command(1, 9, CommandSource::Can),
            AckOut { code: 1, seq: 9, result: AckResult::Accepted, state: RigState::Armed, source: CommandSource::Can }
        );
        assert_eq!(c.command(2, 10, CommandSource::Zenoh).state, RigState::Running);
        let fade_ticks = (r.fade_s / DT) as u64;
        let mut prev = c.last().setpoint;
        let mut worst_err: f64 = 0.0;
        for tick in 100..100 + fade_ticks + 2000 {
            c.begin_tick(tick);
            feed(&mut c, tick);
            let o = *c.step(&target(tick), &h);
            assert_within_limits(&r, &prev, &o.setpoint);
            prev = o.setpoint;
            if tick == 100 + fade_ticks / 2 {
                assert!((o.fade - 0.5).abs() < 0.01, "half-way through the fade: {}", o.fade);
            }
            if tick > 100 + fade_ticks + 10 {
                worst_err = worst_err.max((o.setpoint[0].pos_m - target(tick)[0]).abs());
            }
        }
        assert_eq!(c.state(), RigState::Running);
        assert!(worst_err < 1e-6, "tracks the model after the fade: {worst_err}");
        assert_eq!(c.command(3, 11, CommandSource::Can).state, RigState::Stopping);
        let mut n = 0;
        while c.state() == RigState::Stopping {
            let tick = 100 + fade_ticks + 2000 + n;
            c.begin_tick(tick);
            feed(&mut c, tick);
            let o = *c.step(&target(tick), &h);
            assert_within_limits(&r, &prev, &o.setpoint);
            prev = o.setpoint;
            n += 1;
            assert!(n < fade_ticks + 200, "fade-out ends");
        }
        assert_eq!(c.state(), RigState::Idle);
        assert!(n >= fade_ticks && c.safe_to_stop(), "fade-out took {n} ticks");
    }

    /// Runs to RUNNING at full gain, then applies `fault` from tick 3000 on.
    fn fault_case(fault: impl Fn(&mut RigController, &mut LoopHealth, u64)) -> (RigController, u64, u64) {
        let r = rig();
        let mut c = RigController::new(&r, DT, true);
        let mut prev = c.last().setpoint;
        let mut faulted_at = None;
        let mut neutral_at = None;
        for tick in 0..5000u64 {
            let mut h = LoopHealth::default();
            c.begin_tick(tick);
            if tick < 3000 {
                feed(&mut c, tick);
            } else {
                fault(&mut c, &mut h, tick);
            }
            let o = *c.step(&target(tick), &h);
            assert_within_limits(&r, &prev, &o.setpoint);
            prev = o.setpoint;
            if o.state == RigState::Fault && faulted_at.is_none() {
                faulted_at = Some(tick);
            }
            if faulted_at.is_some() && o.at_neutral && neutral_at.is_none() {
                neutral_at = Some(tick);
            }
        }
        let f = faulted_at.expect("faulted");
        (c, f - 3000, neutral_at.expect("reached neutral") - f)
    }

    #[test]
    fn each_watchdog_faults_with_its_cause_and_ramps_to_neutral_in_time() {
        let ramp_limit = (rig().fault_ramp_s / DT) as u64;
        type Case = (&'static str, FaultCause, u64, Box<dyn Fn(&mut RigController, &mut LoopHealth, u64)>);
        let cases: Vec<Case> = vec![
            (
                "heartbeat stops",
                FaultCause::HeartbeatLost,
                101,
                Box::new(|c, _, t| {
                    if t % 10 == 0 {
                        for i in 0..4 {
                            c.on_feedback(i, 0.0, 0.0);
                        }
                    }
                    c.on_floor(0, [0.0; 2], t.wrapping_sub(1) as u8);
                    c.on_floor(1, [0.0; 2], t.wrapping_sub(1) as u8);
                }),
            ),
            (
                "feedback stops",
                FaultCause::StaleFeedback,
                51,
                Box::new(|c, _, t| {
                    if t % 20 == 0 {
                        c.on_heartbeat(2)
                    }
                }),
            ),
            (
                "feedback delayed 80 ms",
                FaultCause::StaleFeedback,
                51,
                Box::new(|c, _, t| {
                    if t % 20 == 0 {
                        c.on_heartbeat(2)
                    }
                    if t % 10 == 0 {
                        for i in 0..4 {
                            c.on_feedback(i, 0.0, 0.0);
                        }
                    }
                    c.on_floor(0, [0.0; 2], t.wrapping_sub(80) as u8);
                    c.on_floor(1, [0.0; 2], t.wrapping_sub(80) as u8);
                }),
            ),
            ("CRC errors", FaultCause::RigFrameErrors, 5, Box::new(|_, h, t| h.rig_error_streak = (t - 2999) as u32)),
            (
                "NaN floor",
                FaultCause::FeedbackInvalid,
                5,
                Box::new(|c, _, t| {
                    if t % 20 == 0 {
                        c.on_heartbeat(2)
                    }
                    if t % 10 == 0 {
                        for i in 0..4 {
                            c.on_feedback(i, 0.0, 0.0);
                        }
                    }
                    c.on_floor(0, [f64::NAN, 0.0], t.wrapping_sub(1) as u8);
                    c.on_floor(1, [0.0; 2], t.wrapping_sub(1) as u8);
                }),
            ),
            (
                "stroke out of range",
                FaultCause::FeedbackOutOfRange,
                50,
                Box::new(|c, _, t| {
                    if t % 20 == 0 {
                        c.on_heartbeat(2)
                    }
                    if t % 10 == 0 {
                        for i in 0..4 {
                            c.on_feedback(i, if i == 2 { 0.2 } else { 0.0 }, 0.0);
                        }
                    }
                    c.on_floor(0, [0.0; 2], t.wrapping_sub(1) as u8);
                    c.on_floor(1, [0.0; 2], t.wrapping_sub(1) as u8);
                }),
            ),
            (
                "model fault",
                FaultCause::ModelFault,
                1,
                Box::new(|c, h, t| {
                    feed(c, t);
                    h.model_faulted = true
                }),
            ),
            (
                "overruns",
                FaultCause::Overruns,
                10,
                Box::new(|c, h, t| {
                    feed(c, t);
                    h.consecutive_overruns = (t - 2999) as u32
                }),
            ),
            (
                "interface down",
                FaultCause::InterfaceDown,
                1,
                Box::new(|c, h, t| {
                    feed(c, t);
                    h.interface_down = true
                }),
            ),
        ];
        for (name, cause, max_delay, f) in cases {
            let (c, delay, to_neutral) = fault_case(f);
            assert_eq!(c.cause(), Some(cause), "{name}");
            assert!(delay <= max_delay, "{name}: detected after {delay} ticks");
            assert!(to_neutral <= ramp_limit, "{name}: neutral after {to_neutral} ticks");
            assert!(c.safe_to_stop(), "{name}");
        }
    }

    #[test]
    fn reset_only_from_fault_at_neutral_and_no_auto_restart() {
        let (mut c, _, _) = fault_case(|_, h, _| h.model_faulted = false);
        assert_eq!(c.state(), RigState::Fault);
        assert_eq!(c.command(2, 1, CommandSource::Can).result, AckResult::RefusedState);
        assert_eq!(c.command(4, 2, CommandSource::Can).state, RigState::Idle);
        for tick in 5000..5100 {
            c.begin_tick(tick);
            feed(&mut c, tick);
            c.step(&target(tick), &LoopHealth::default());
        }
        assert_eq!(c.state(), RigState::Idle, "auto_start fires once per session");
        assert_eq!(c.command(9, 3, CommandSource::Can).result, AckResult::UnknownCommand);
    }

    /// CI lost 2000 of 12 000 floor samples per drive play: a burst of more
    /// than [`MAX_FLOOR_SAMPLES`] frames in one tick (after a stall) was cut
    /// to the array. Now a burst waits in the FIFO and goes out in order,
    /// each frame with the loop tick it echoes.
    #[test]
    fn a_floor_burst_larger_than_one_ticks_array_loses_no_frame() {
        let mut c = RigController::new(&rig(), DT, false);
        let h = LoopHealth::default();
        // 40 ticks of both frames arrive at tick 100, echoing ticks 60..100.
        c.begin_tick(100);
        for echo in 60..100u64 {
            c.on_floor(0, [echo as f64, 0.0], echo as u8);
            c.on_floor(1, [-(echo as f64), 0.0], echo as u8);
        }
        let mut got = Vec::new();
        for tick in 100..120 {
            if tick > 100 {
                c.begin_tick(tick);
            }
            let g = *c.step(&[0.0; 4], &h);
            got.extend(g.floor_samples[..usize::from(g.floor_sample_count)].iter().copied());
        }
        assert_eq!(got.len(), 80, "every frame handed on");
        for (k, s) in got.iter().enumerate() {
            let echo = 60 + (k / 2) as u64;
            assert_eq!((s.frame as usize, s.echo_tick), (k % 2, echo), "frame {k} in order");
            assert_eq!(s.accel_m_s2[0].abs(), echo as f64);
        }
        let last = c.last();
        assert_eq!((last.floor_burst_max, last.floor_samples_dropped), (80, 0));
        // A FIFO overflow loses the newest frames, counted.
        c.begin_tick(200);
        for k in 0..(FLOOR_FIFO + 5) {
            c.on_floor(k % 2, [0.0, 0.0], 199);
        }
        assert_eq!(c.step(&[0.0; 4], &h).floor_samples_dropped, 5);
    }

    proptest! {        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Whatever arrives, in whatever order, the setpoints respect every
        /// limit, and once in FAULT they reach neutral within fault_ramp_s.
        #[test]
        fn setpoints_stay_inside_limits_and_faults_reach_neutral(
            events in proptest::collection::vec((0u8..12, -0.3f64..0.3), 200..1500)
        ) {
            let r = rig();
            let mut c = RigController::new(&r, DT, true);
            let mut prev = c.last().setpoint;
            let ramp_limit = (r.fault_ramp_s / DT) as u64;
            for (k, (ev, x)) in events.iter().enumerate() {
                let tick = k as u64;
                c.begin_tick(tick);
                let mut h = LoopHealth::default();
                match ev {
                    0..=5 => feed(&mut c, tick),
                    6 => { c.command((x.abs() * 20.0) as u8, 0, CommandSource::Can); }
                    7 => h.interface_down = true,
                    8 => { feed(&mut c, tick); c.on_feedback(0, f64::NAN, 0.0); }
                    _ => {}
                }
                let big = [x * 10.0, f64::NAN, -x, f64::INFINITY];
                let o = *c.step(&big, &h);
                assert_within_limits(&r, &prev, &o.setpoint);
                if let Some(f) = o.fault_tick && tick - f >= ramp_limit {
                    prop_assert!(o.at_neutral, "tick {tick}: FAULT since {f} and not at neutral");
                }
                prev = o.setpoint;
            }
        }
    }
}
