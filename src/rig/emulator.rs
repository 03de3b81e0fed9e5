//! The rig emulator's pure core: four servo-hydraulic actuators (second
//! order at the rig file's bandwidth, velocity and acceleration
//! feed-forward, transport delay) carrying the cab + seat subsystem of the
//! model, and fault injection; the frames it sends back are
//! `can::rig_tx`.
//!
//! No clock and no socket: setpoints in, measurements out, one call per tick.
//! `roller-hil rig-emulator` wires it to a bus and a pacer.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::cab_rig::{BaseMotion, CabOnRig, CabOutputs};
use crate::model::{MountKind, Params};
use crate::rig::description::{Plant, ShakerRig};
use crate::rig::hydraulic::HydraulicActuators;

/// A fault the emulator can inject (`--fault KIND@T`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InjectedFault {
    /// No more heartbeats.
    HeartbeatStop,
    /// Every frame's CRC byte inverted.
    CrcCorrupt,
    /// Every message keeps the alive counter it had.
    CounterFreeze,
    /// Feedback, floor and seat frames dropped (the heartbeat goes on).
    Drop,
    /// Feedback, floor and seat frames delayed by this many ms.
    Delay(u32),
    /// Measured values sent as "signal not available".
    Nan,
    /// Measured stroke twice the stroke limit, force 1.5 × the force limit.
    OutOfRange,
    /// One bus-off error frame, then silence.
    BusOff,
}

/// A fault and when it starts, s from the emulator's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultAt {
    pub kind: InjectedFault,
    pub at_s: f64,
}

/// Parses `KIND@T` (`heartbeat-stop@3`, `delay-80@2.5`, …).
pub fn parse_fault(s: &str) -> Result<FaultAt, String> {
    let (kind, at) = s.split_once('@').ok_or_else(|| format!("--fault `{s}`: expected KIND@T (T in seconds)"))?;
    let at_s: f64 = at
        .parse()
        .ok()
        .filter(|t: &f64| t.is_finite() && *t >= 0.0)
        .ok_or_else(|| format!("--fault `{s}`: `{at}` is not a time in seconds"))?;
    let kind = match kind {
        "heartbeat-stop" => InjectedFault::HeartbeatStop,
        "crc-corrupt" => InjectedFault::CrcCorrupt,
        "counter-freeze" => InjectedFault::CounterFreeze,
        "drop" => InjectedFault::Drop,
        "nan" => InjectedFault::Nan,
        "out-of-range" => InjectedFault::OutOfRange,
        "bus-off" => InjectedFault::BusOff,
        k => match k.strip_prefix("delay-").and_then(|ms| ms.parse::<u32>().ok()) {
            Some(ms) if (1..=10_000).contains(&ms) => InjectedFault::Delay(ms),
            _ => {
                return Err(format!(
                    "--fault `{s}`: `{k}` is not one of heartbeat-stop, crc-corrupt, counter-freeze, drop, delay-<ms> (1..10000), nan, out-of-range, bus-off"
                ));
            }
        },
    };
    Ok(FaultAt { kind, at_s })
}

/// One received setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    pub disp_m: f64,
    pub vel_m_s: f64,
    pub accel_m_s2: f64,
    /// `SetpointTick`, echoed back as `RigEchoTick`.
    pub tick8: u8,
}

/// Assembles the four actuators' setpoints of each bridge tick (by
/// `SetpointTick`) into complete sets, in arrival order. The emulated servo
/// clock is disciplined by the setpoint stream: it steps once per complete
/// set, so bus jitter does not drop or repeat setpoint samples (a rig
/// controller synchronised to its master, as EtherCAT drives are).
#[derive(Debug, Clone)]
pub struct SetpointAssembler {
    slots: [Slot; 256],
    ready: std::collections::VecDeque<[Setpoint; 4]>,
    /// Setpoint frames pushed so far: the clock that ages a partial set.
    frames: u64,
    /// Sets abandoned with a frame missing (lost on the way): the rig
    /// holds through each, one tick.
    pub incomplete_sets: u64,
    /// Complete sets dropped, oldest first, to keep [`MAX_BACKLOG`]; the
    /// servo clock takes and counts them.
    overflowed: u64,
}

/// One `SetpointTick`'s frames, and when the first of them came.
#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    first_frame: u64,
    set: [Option<Setpoint>; 4],
}

/// Setpoint frames after which a partial set is lost, not late: a set's
/// four frames go out back to back, so 16 sets later the missing one is
/// not coming. Without this, a partial set waited 256 ticks for the next
/// use of its 8-bit tick and completed with those frames: after one lost
/// frame, every 256 ms a set mixing 256 ms old setpoints jolted the cab.
const STALE_AFTER_FRAMES: u64 = 64;

impl Default for SetpointAssembler {
    fn default() -> Self {
        Self {
            slots: [Slot::default(); 256],
            ready: std::collections::VecDeque::with_capacity(MAX_BACKLOG),
            frames: 0,
            incomplete_sets: 0,
            overflowed: 0,
        }
    }
}

impl SetpointAssembler {
    /// Setpoint of actuator `i` (0..3).
    pub fn push(&mut self, i: usize, s: Setpoint) {
        if i >= 4 {
            return;
        }
        self.frames += 1;
        let slot = &mut self.slots[s.tick8 as usize];
        let partial = slot.set.iter().any(Option::is_some);
        // A partial set of an older use of this tick, or one that already
        // has this actuator: that set lost a frame.
        if partial && (self.frames - slot.first_frame > STALE_AFTER_FRAMES || slot.set[i].is_some()) {
            slot.set = [None; 4];
            self.incomplete_sets += 1;
        }
        if slot.set.iter().all(Option::is_none) {
            slot.first_frame = self.frames;
        }
        slot.set[i] = Some(s);
        if let [Some(a), Some(b), Some(c), Some(d)] = slot.set {
            slot.set = [None; 4];
            if self.ready.len() == MAX_BACKLOG {
                self.ready.pop_front();
                self.overflowed += 1;
            }
            self.ready.push_back([a, b, c, d]);
        }
    }

    /// The oldest complete set.
    pub fn pop(&mut self) -> Option<[Setpoint; 4]> {
        self.ready.pop_front()
    }

    /// Complete sets waiting.
    pub fn len(&self) -> usize {
        self.ready.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ready.is_empty()
    }

    /// Sets dropped for the backlog bound since the last call.
    fn take_overflowed(&mut self) -> u64 {
        std::mem::take(&mut self.overflowed)
    }
}

/// Complete sets kept at most: a backlog older than this (a stall of the
/// emulator or the bus of over 64 ms) is stale and dropped, counted.
pub const MAX_BACKLOG: usize = 64;

/// Plant steps at most per tick while catching up with a backlog. The
/// emulated plant follows every set in stream time, as the real rig would
/// have (a rig does not stall with its computer); only its measurements go
/// out late. Dropping all but the newest 3 sets after a stall of the
/// emulator itself, as before, jumped the cab's reference: under load,
/// 30 to 70 sets a run, and the closed-loop tests retook those runs.
pub const MAX_STEPS_PER_TICK: usize = 8;

/// Ticks without a set after which the servo free-runs on its own clock:
/// the emulated rig controller's setpoint buffer, 10 ms at 1 kHz. Shorter
/// silences are host stalls of the bridge (or of this process), and the
/// plant waits for the stream through them. With 3 ticks, 5 ms stalls of
/// both CPUs every 100 ms held the rig for 180 steps in 12 s (none longer
/// than 6) and put the closed-loop floors 42 % over the model; CI failed
/// the zenoh closed loop at +10 % with stalls up to 9 ms. A longer silence
/// (a bridge that stopped, or a real stall) still holds and is counted.
pub const FREE_RUN_AFTER_TICKS: u64 = 10;

/// When the emulated servo steps: once per complete setpoint set (its
/// clock follows the stream), and once per tick holding the last setpoint
/// when the stream has been silent for [`FREE_RUN_AFTER_TICKS`] (no bridge,
/// the bridge stalled, or the bridge ended). Counts the holds between two
/// sets: a rig that held through a gap disturbs the cab.
///
/// Why stream-disciplined: an own-clock servo following the newest set,
/// extrapolated with its velocity and acceleration, was tried. Under the
/// bursty delivery of zenoh on a busy host it put the floors 10 % over the
/// model, where this clock stays within 1.5 % (the cab's mounts are damped
/// at about 1 % of critical, so every small reference error rings).
#[derive(Debug, Clone, Default)]
pub struct ServoClock {
    last_set_tick: Option<u64>,
    pending: u64,
    /// Sets dropped to keep only the newest [`MAX_BACKLOG`].
    pub sets_skipped: u64,
    /// Steps held between two sets, in total and the longest run.
    pub held_steps: u64,
    pub longest_hold_steps: u64,
}

impl ServoClock {
    /// The plant steps of tick `tick`: `step(Some(set))` per waiting set,
    /// or `step(None)` once when free-running. Returns whether it stepped.
    pub fn tick(
        &mut self,
        tick: u64,
        sets: &mut SetpointAssembler,
        mut step: impl FnMut(Option<[Setpoint; 4]>),
    ) -> bool {
        // A backlog found at the start (the bridge was already sending) is
        // no stall.
        let dropped = sets.take_overflowed();
        if self.last_set_tick.is_some() {
            self.sets_skipped += dropped;
        }
        let mut stepped = false;
        for _ in 0..MAX_STEPS_PER_TICK {
            let Some(set) = sets.pop() else { break };
            self.last_set_tick = Some(tick);
            self.held_steps += self.pending;
            self.longest_hold_steps = self.longest_hold_steps.max(self.pending);
            self.pending = 0;
            step(Some(set));
            stepped = true;
        }
        let silent = self.last_set_tick.is_none_or(|t| tick.saturating_sub(t) >= FREE_RUN_AFTER_TICKS);
        if !stepped && silent {
            if self.last_set_tick.is_some() {
                self.pending += 1;
            }
            step(None);
            stepped = true;
        }
        stepped
    }
}

/// What the rig measures at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    pub floor_accel_m_s2: [f64; 4],
    pub seat_accel_m_s2: f64,
    pub disp_m: [f64; 4],
    pub force_n: [f64; 4],
    /// SetpointTick of the setpoint the actuators were following.
    pub echo_tick: u8,
    /// Setpoints have arrived within the last 100 ms.
    pub driven: bool,
}

const DELAY_RING: usize = 1024;

/// The plant: actuators and cab.
pub struct RigPlant {
    rig: ShakerRig,
    dt_s: f64,
    substeps: u32,
    cab: CabOnRig,
    /// Actuator position and velocity (ideal plant).
    act: [(f64, f64); 4],
    /// The hydraulic plant's actuators, when the rig file asks for them.
    hydraulic: Option<HydraulicActuators>,
    newest: [Setpoint; 4],
    last_setpoint_tick: Option<u64>,
    ring: Vec<[Setpoint; 4]>,
    delay_ticks: usize,
    rng: ChaCha8Rng,
    tick: u64,
    pub setpoints_received: u64,
}

impl RigPlant {
    pub fn new(rig: &ShakerRig, params: &Params, mount: MountKind, dt_s: f64) -> Self {
        let delay_ticks = ((rig.emulator.transport_delay_s / dt_s).round() as usize).min(DELAY_RING - 1);
        Self {
            rig: rig.clone(),
            dt_s,
            // 0.25 ms RK4 steps, as the model's own integrator.
            substeps: (dt_s / 0.25e-3).ceil().max(1.0) as u32,
            cab: CabOnRig::new(params, mount),
            act: [(0.0, 0.0); 4],
            hydraulic: match rig.emulator.plant {
                Plant::Ideal => None,
                Plant::Hydraulic(h) => Some(HydraulicActuators::new(&h)),
            },
            newest: [Setpoint::default(); 4],
            last_setpoint_tick: None,
            ring: vec![[Setpoint::default(); 4]; DELAY_RING],
            delay_ticks,
            rng: ChaCha8Rng::seed_from_u64(rig.emulator.seed),
            tick: 0,
            setpoints_received: 0,
        }
    }

    /// A setpoint for actuator `i` arrived (non-finite values are ignored:
    /// a servo holds its last command).
    pub fn on_setpoint(&mut self, i: usize, s: Setpoint) {
        if i < 4 && s.disp_m.is_finite() && s.vel_m_s.is_finite() && s.accel_m_s2.is_finite() {
            self.newest[i] = s;
            self.last_setpoint_tick = Some(self.tick);
            self.setpoints_received += 1;
        }
    }

    fn gauss(&mut self) -> f64 {
        // Box–Muller; 1 − u keeps the logarithm finite.
        let u1: f64 = 1.0 - self.rng.random::<f64>();
        let u2: f64 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// One tick of the plant.
    pub fn step(&mut self) -> Measurement {
        let slot = (self.tick as usize) % DELAY_RING;
        self.ring[slot] = self.newest;
        let applied = self.ring[(self.tick as usize + DELAY_RING - self.delay_ticks) % DELAY_RING];
        let h = self.dt_s / f64::from(self.substeps);
        let out = match self.hydraulic.as_mut() {
            Some(act) => {
                // Velocity feed-forward, when sent, leads the valve by its lag.
                let w_v = 2.0 * std::f64::consts::PI * act.valve_hz();
                let cmd = applied.map(|s| s.disp_m + s.vel_m_s / w_v);
                let mut out = CabOutputs::default();
                for _ in 0..self.substeps {
                    out = act.step_with(&mut self.cab, &cmd, h);
                }
                self.act = act.motion().disp_m.map(|y| (y, 0.0));
                out
            }
            None => self.step_ideal(&applied, h),
        };
        let m = self.measure(&out, applied[0].tick8);
        self.tick += 1;
        m
    }

    /// The ideal servo: feed-forward plus a second-order position loop, the
    /// cab stepped on the actuators' motion.
    fn step_ideal(&mut self, applied: &[Setpoint; 4], h: f64) -> CabOutputs {
        let zeta = self.rig.emulator.damping_ratio;
        let mut out = CabOutputs::default();
        for _ in 0..self.substeps {
            let b0 = BaseMotion { disp_m: self.act.map(|a| a.0), vel_m_s: self.act.map(|a| a.1) };
            for (i, a) in self.act.iter_mut().enumerate() {
                let w = 2.0 * std::f64::consts::PI * self.rig.actuators[i].bandwidth_hz;
                let s = applied[i];
                // Servo: feed-forward plus a second-order position loop.
                let f = |y: f64, v: f64| s.accel_m_s2 + 2.0 * zeta * w * (s.vel_m_s - v) + w * w * (s.disp_m - y);
                let (y, v) = *a;
                let (k1y, k1v) = (v, f(y, v));
                let (k2y, k2v) = (v + 0.5 * h * k1v, f(y + 0.5 * h * k1y, v + 0.5 * h * k1v));
                let (k3y, k3v) = (v + 0.5 * h * k2v, f(y + 0.5 * h * k2y, v + 0.5 * h * k2v));
                let (k4y, k4v) = (v + h * k3v, f(y + h * k3y, v + h * k3v));
                *a = (
                    y + h / 6.0 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y),
                    v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v),
                );
            }
            let b1 = BaseMotion { disp_m: self.act.map(|a| a.0), vel_m_s: self.act.map(|a| a.1) };
            out = self.cab.step(&b0, &b1, h);
        }
        out
    }

    /// The sensors' view of `out`, with their noise.
    fn measure(&mut self, out: &CabOutputs, echo_tick: u8) -> Measurement {
        let sigma = self.rig.emulator.sensor_noise_m_s2;
        let mut m = Measurement {
            seat_accel_m_s2: out.seat_accel_m_s2 + sigma * self.gauss(),
            disp_m: self.act.map(|a| a.0),
            force_n: out.mount_force_n,
            echo_tick,
            driven: self.last_setpoint_tick.is_some_and(|t| self.tick - t <= (0.1 / self.dt_s) as u64),
            ..Measurement::default()
        };
        for i in 0..4 {
            m.floor_accel_m_s2[i] = out.floor_accel_m_s2[i] + sigma * self.gauss();
        }
        m
    }
}

/// Which faults are on.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Active {
    pub heartbeat_stop: bool,
    pub crc_corrupt: bool,
    pub counter_freeze: bool,
    pub drop: bool,
    pub delay_ms: u32,
    pub nan: bool,
    pub out_of_range: bool,
    pub bus_off: bool,
}

impl Active {
    /// The faults of `plan` started by `t_s`.
    pub fn at(plan: &[FaultAt], t_s: f64) -> Self {
        let mut a = Active::default();
        for f in plan.iter().filter(|f| t_s >= f.at_s) {
            match f.kind {
                InjectedFault::HeartbeatStop => a.heartbeat_stop = true,
                InjectedFault::CrcCorrupt => a.crc_corrupt = true,
                InjectedFault::CounterFreeze => a.counter_freeze = true,
                InjectedFault::Drop => a.drop = true,
                InjectedFault::Delay(ms) => a.delay_ms = a.delay_ms.max(ms),
                InjectedFault::Nan => a.nan = true,
                InjectedFault::OutOfRange => a.out_of_range = true,
                InjectedFault::BusOff => a.bus_off = true,
            }
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(assembler: &mut SetpointAssembler, tick8: u8) {
        for i in 0..4 {
            assembler.push(i, Setpoint { disp_m: 0.0, vel_m_s: 0.0, accel_m_s2: 0.0, tick8 });
        }
    }

    #[test]
    fn the_servo_free_runs_every_tick_through_a_gap_and_counts_the_hold() {
        // Regression: free-running stepped every third tick only, so a
        // 67 ms gap held for 22 steps instead of 65.
        let (mut clock, mut a) = (ServoClock::default(), SetpointAssembler::default());
        let mut steps = Vec::new();
        for tick in 0..200u64 {
            if !(50..117).contains(&tick) {
                set(&mut a, tick as u8);
            }
            clock.tick(tick, &mut a, |s| steps.push((tick, s.is_some())));
        }
        // Ticks 50 to 58 wait for the stream; from the tenth silent tick on
        // it steps every tick.
        let wait = FREE_RUN_AFTER_TICKS - 1;
        assert_eq!(steps.len() as u64, 200 - wait);
        let held: Vec<u64> = steps.iter().filter(|s| !s.1).map(|s| s.0).collect();
        assert_eq!(held, (50 + wait..117).collect::<Vec<_>>(), "free-running from the tenth silent tick, every tick");
        assert_eq!((clock.held_steps, clock.longest_hold_steps), (67 - wait, 67 - wait));
        // After the last set the holds are not a gap in the stream.
        for tick in 200..300 {
            clock.tick(tick, &mut a, |_| {});
        }
        assert_eq!(clock.held_steps, 67 - wait);
        // A backlog is followed set by set, a few per tick, and cut to the
        // newest MAX_BACKLOG.
        for k in 0..(MAX_BACKLOG + 10) {
            set(&mut a, k as u8);
        }
        let mut n = 0;
        clock.tick(300, &mut a, |_| n += 1);
        assert_eq!((n, clock.sets_skipped), (MAX_STEPS_PER_TICK, 10));
        let mut tick = 301;
        while !a.is_empty() {
            clock.tick(tick, &mut a, |_| n += 1);
            tick += 1;
        }
        assert_eq!(n, MAX_BACKLOG, "every kept set stepped once");
    }

    /// Every zenoh closed-loop run used to report 8 or so late sets: the
    /// backlog the bridge had sent before the emulator's first tick. That
    /// is no stall, and it made the tests retake clean runs.
    #[test]
    fn a_backlog_found_at_the_start_is_not_counted_as_late_sets() {
        let (mut clock, mut a) = (ServoClock::default(), SetpointAssembler::default());
        for k in 0..(MAX_BACKLOG + 10) {
            set(&mut a, k as u8);
        }
        let mut n = 0;
        clock.tick(0, &mut a, |_| n += 1);
        assert_eq!((n, clock.sets_skipped), (MAX_STEPS_PER_TICK, 0));
    }
    use crate::config::rig::{EMBEDDED_RIG, parse_rig};
    use crate::config::shaker::{EMBEDDED_SHAKER, parse_shaker};

    #[test]
    fn setpoint_sets_complete_in_order_whatever_the_interleaving() {
        let mut a = SetpointAssembler::default();
        let s = |t: u8, d: f64| Setpoint { disp_m: d, tick8: t, ..Setpoint::default() };
        // Tick 7's frames straddle tick 8's (a burst after a stall).
        for i in 0..3 {
            a.push(i, s(7, 0.7));
        }
        for i in 0..4 {
            a.push(i, s(8, 0.8));
        }
        a.push(3, s(7, 0.7));
        assert_eq!(a.pop().map(|x| x[0].tick8), Some(8));
        assert_eq!(a.pop().map(|x| x[3].tick8), Some(7));
        assert_eq!(a.pop(), None);
    }

    /// One lost frame used to leave its set partial until its 8-bit tick
    /// came round again, 256 sets later, and complete it with those frames:
    /// from then on every 256 ms a set mixed 256 ms old setpoints into the
    /// cab's reference (a jolt at ~4 Hz; the zenoh closed loop once read
    /// the floors 5–11 % over the model).
    #[test]
    fn a_lost_setpoint_frame_never_mixes_stale_setpoints_into_a_later_set() {
        let mut a = SetpointAssembler::default();
        let s = |t: u64| Setpoint { disp_m: t as f64, tick8: t as u8, ..Setpoint::default() };
        let mut sets = Vec::new();
        for t in 0..1000u64 {
            for i in 0..4 {
                if !(t == 10 && i == 1) {
                    a.push(i, s(t));
                }
            }
            while let Some(set) = a.pop() {
                sets.push(set);
            }
        }
        for set in &sets {
            assert!(set.iter().all(|x| x.disp_m == set[0].disp_m), "a mixed set: {set:?}");
        }
        assert_eq!(sets.len(), 999, "only the set with the lost frame is missing");
        assert_eq!(a.incomplete_sets, 1);
    }

    #[test]
    fn fault_flags_parse_and_bad_ones_are_named() {
        assert_eq!(parse_fault("delay-80@2.5"), Ok(FaultAt { kind: InjectedFault::Delay(80), at_s: 2.5 }));
        assert_eq!(parse_fault("bus-off@0").map(|f| f.kind), Ok(InjectedFault::BusOff));
        assert!(parse_fault("melt@1").unwrap_err().contains("`melt` is not one of"));
        assert!(parse_fault("drop").unwrap_err().contains("KIND@T"));
        assert!(parse_fault("drop@-1").is_err());
    }

    #[test]
    fn actuators_follow_a_step_at_their_bandwidth_after_the_delay() {
        let rig = parse_shaker("r", EMBEDDED_SHAKER).unwrap();
        let params = parse_rig("p", EMBEDDED_RIG).unwrap();
        let mut p = RigPlant::new(&rig, &params, MountKind::Rubber, 1e-3);
        for i in 0..4 {
            p.on_setpoint(i, Setpoint { disp_m: 0.01, tick8: 9, ..Setpoint::default() });
        }
        let m1 = p.step();
        assert!(m1.disp_m[0].abs() < 1e-12, "nothing moves during the 2 ms transport delay");
        let mut m = m1;
        for _ in 0..80 {
            m = p.step();
        }
        assert!((m.disp_m[0] - 0.01).abs() < 1e-4 && m.echo_tick == 9 && m.driven, "{m:?}");
    }
}
