//! Playing a drive on the rig: a [`TickSource`] that sends a drive file's
//! samples as the setpoints, through the rig controller (ARM, START,
//! fades, limits, watchdogs, fault ramps) exactly as the model's motion
//! would go, and the capture of the rig's response paired with the drive
//! sample it answers.
//!
//! The player waits until the rig runs at full gain, settles, plays every
//! sample once, and lets the response ring out. The capture pairs each
//! floor sample with its drive sample by the setpoint tick the rig echoes
//! (`RigEchoTick`), not by arrival, so bus latency and jitter do not
//! smear the response; every frame of a burst counts (`RigTick` carries
//! them all). Drive samples no frame answered (frames lost on the bus or
//! dropped by a full FIFO) are filled by linear interpolation, and counted.
//!
//! A controller that faults before drive sample 0 (during the wait, the
//! fade-in or the settling) ends the play at once with its cause: the
//! controller leaves FAULT only by a reset, so waiting longer is futile.
//!
//! Real-time side: the player allocates nothing per tick (the drive is
//! shared, read-only). The capture runs on the recorder thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::model::{Fault, TickOutputs};
use crate::rig::controller::RigTick;
use crate::rig::drive::Drive;
use crate::rig::state::{FaultCause, RigState};
use crate::rt::runloop::{TickRecord, TickSource};

/// What to play.
#[derive(Debug, Clone)]
pub struct DrivePlan {
    pub drive: Arc<Drive>,
    /// Target floor accelerations on the drive's time base: sent as the
    /// "simulated" floors, so the live comparison reads response vs target.
    pub target_floors: Option<Arc<Vec<Vec<f64>>>>,
    /// Zeros at full gain before the first sample, s.
    pub settle_s: f64,
    /// Zeros after the last sample while the response rings out, s.
    pub tail_s: f64,
    /// Longest wait for the rig to reach full gain, s.
    pub wait_limit_s: f64,
}

impl DrivePlan {
    pub fn new(drive: Drive) -> Self {
        Self { drive: Arc::new(drive), target_floors: None, settle_s: 0.3, tail_s: 0.3, wait_limit_s: 30.0 }
    }

    /// Ticks the loop may need at most: the wait, the fade and the play.
    pub fn max_ticks(&self, fade_s: f64) -> u64 {
        let dt = self.drive.dt_s;
        ((self.wait_limit_s + fade_s + self.settle_s + self.tail_s) / dt).ceil() as u64 + self.drive.len() as u64
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Waiting { ticks: u64 },
    Settling { left: u64 },
    Playing,
    Tail { left: u64 },
    Done,
}

/// The source side.
pub struct DrivePlayer {
    plan: DrivePlan,
    dt_s: f64,
    tick: u64,
    k: usize,
    phase: Phase,
    /// Source tick of drive sample 0, shared with the capture (`u64::MAX`
    /// until the play starts).
    start: Arc<AtomicU64>,
}

const NOT_STARTED: u64 = u64::MAX;

/// Rig ticks over which an echoed setpoint tick still resolves to its
/// drive sample: a frame may arrive late (bus) and then wait in the
/// controller's floor FIFO (`rig::controller::FLOOR_FIFO`), 1 s in all.
const ECHO_WINDOW: usize = 1024;

/// A player and the capture that goes with it.
pub fn player(plan: DrivePlan) -> (DrivePlayer, ResponseCapture) {
    let start = Arc::new(AtomicU64::new(NOT_STARTED));
    let n = plan.drive.len();
    let dt_s = plan.drive.dt_s;
    let capture = ResponseCapture {
        start: Arc::clone(&start),
        n,
        rig_to_source: vec![(u64::MAX, 0); ECHO_WINDOW],
        dropped: 0,
        burst_max: 0,
        floors: vec![vec![f64::NAN; n]; 4],
        seat: vec![f64::NAN; n],
        not_full_gain: 0,
        fault: None,
        start_fault: None,
    };
    let p = DrivePlayer { plan, dt_s, tick: 0, k: 0, phase: Phase::Waiting { ticks: 0 }, start };
    (p, capture)
}

impl TickSource for DrivePlayer {
    fn step_tick(&mut self) -> Result<TickOutputs, Fault> {
        let mut o = TickOutputs { tick: self.tick, t_s: self.tick as f64 * self.dt_s, ..TickOutputs::default() };
        if self.phase == Phase::Playing {
            let (d, k) = (&self.plan.drive, self.k);
            for i in 0..4 {
                o.rf_mount_disp_m[i] = d.disp_m[i][k];
                o.rf_mount_vel_m_s[i] = d.vel_m_s(i, k);
                o.rf_mount_accel_m_s2[i] = d.accel_m_s2(i, k);
            }
            if let Some(t) = &self.plan.target_floors {
                for (i, f) in t.iter().take(4).enumerate() {
                    o.floor_accel_m_s2[i] = f.get(k).copied().unwrap_or(0.0);
                }
            }
            if k == 0 {
                self.start.store(self.tick, Ordering::Release);
            }
            self.k += 1;
            if self.k >= d.len() {
                self.phase = Phase::Tail { left: (self.plan.tail_s / self.dt_s).round() as u64 };
            }
        }
        self.tick += 1;
        Ok(o)
    }

    fn observe(&mut self, rig: Option<&RigTick>) {
        let full = rig.is_some_and(|g| g.state == RigState::Running && g.fade >= 1.0 - 1e-12);
        let faulted = rig.is_some_and(|g| g.state == RigState::Fault);
        self.phase = match self.phase {
            Phase::Waiting { .. } | Phase::Settling { .. } if faulted => Phase::Done,
            Phase::Waiting { .. } if full => Phase::Settling { left: (self.plan.settle_s / self.dt_s).round() as u64 },
            Phase::Waiting { ticks } if (ticks as f64) * self.dt_s > self.plan.wait_limit_s => Phase::Done,
            Phase::Waiting { ticks } => Phase::Waiting { ticks: ticks + 1 },
            Phase::Settling { left: 0 } => Phase::Playing,
            Phase::Settling { left } => Phase::Settling { left: left - 1 },
            Phase::Tail { left: 0 } => Phase::Done,
            Phase::Tail { left } => Phase::Tail { left: left - 1 },
            // A rig that leaves RUNNING mid-play (a fault) ends the play.
            Phase::Playing if rig.is_some_and(|g| g.state != RigState::Running) => Phase::Done,
            p => p,
        };
    }

    fn finished(&self) -> bool {
        self.phase == Phase::Done
    }
}

/// The response, on the drive's time base.
#[derive(Debug, Clone, PartialEq)]
pub struct Response {
    pub floors_m_s2: Vec<Vec<f64>>,
    pub seat_m_s2: Vec<f64>,
    /// Whether drive sample 0 was ever sent.
    pub started: bool,
    /// Drive samples with no echoed floor sample of their own (per frame
    /// A, B), filled by interpolation.
    pub interpolated: [usize; 2],
    /// Drive samples that went out below full gain or outside RUNNING.
    pub not_full_gain: u64,
    /// Floor frames the controller's FIFO could not take, and the most
    /// that arrived in one tick, over the whole session (bus health).
    pub floor_samples_dropped: u64,
    pub floor_burst_max: u32,
    /// The rig's state and cause when it left RUNNING during the play.
    pub fault: Option<String>,
    /// The controller's fault cause when it faulted before drive sample 0
    /// (`None` in the cause: the state machine faulted without one).
    pub start_fault: Option<Option<FaultCause>>,
}

/// The recorder side.
pub struct ResponseCapture {
    start: Arc<AtomicU64>,
    n: usize,
    /// Rig tick (the setpoint tick the rig echoes) → source tick, by the
    /// rig tick modulo [`ECHO_WINDOW`].
    rig_to_source: Vec<(u64, u64)>,
    /// The controller's counts as of the newest record.
    dropped: u64,
    burst_max: u32,
    floors: Vec<Vec<f64>>,
    seat: Vec<f64>,
    not_full_gain: u64,
    fault: Option<String>,
    start_fault: Option<Option<FaultCause>>,
}

impl ResponseCapture {
    /// Takes one tick record.
    pub fn push(&mut self, r: &TickRecord) {
        let Some(g) = r.rig else { return };
        self.rig_to_source[(g.tick % ECHO_WINDOW as u64) as usize] = (g.tick, r.outputs.tick);
        (self.dropped, self.burst_max) = (g.floor_samples_dropped, g.floor_burst_max);
        let start = self.start.load(Ordering::Acquire);
        if start == NOT_STARTED {
            if g.state == RigState::Fault && self.start_fault.is_none() {
                self.start_fault = Some(g.cause);
            }
            return;
        }
        let in_play = |src: u64| src >= start && ((src - start) as usize) < self.n;
        if in_play(r.outputs.tick) && (g.state != RigState::Running || g.fade < 1.0 - 1e-12) {
            self.not_full_gain += 1;
            if g.state != RigState::Running && self.fault.is_none() {
                self.fault = Some(format!("{} ({})", g.state.name(), g.cause.map_or("no cause", FaultCause::name)));
            }
        }
        for f in &g.floor_samples[..usize::from(g.floor_sample_count).min(g.floor_samples.len())] {
            let echoed = f.echo_tick;
            let (rig_tick, src) = self.rig_to_source[(echoed % ECHO_WINDOW as u64) as usize];
            if rig_tick != echoed || !in_play(src) {
                continue;
            }
            let (j, c) = ((src - start) as usize, 2 * usize::from(f.frame.min(1)));
            // The first sample echoing a setpoint is the one measured when
            // it was applied; a rig holding through a gap repeats the echo.
            if self.floors[c][j].is_nan() {
                self.floors[c][j] = f.accel_m_s2[0];
                self.floors[c + 1][j] = f.accel_m_s2[1];
                if c == 0 {
                    self.seat[j] = g.meas_seat_m_s2;
                }
            }
        }
    }

    /// The response, gaps filled.
    pub fn finish(mut self) -> Response {
        let started = self.start.load(Ordering::Acquire) != NOT_STARTED;
        let interpolated = [fill_gaps(&mut self.floors[0]), fill_gaps(&mut self.floors[2])];
        fill_gaps(&mut self.floors[1]);
        fill_gaps(&mut self.floors[3]);
        fill_gaps(&mut self.seat);
        Response {
            floors_m_s2: self.floors,
            seat_m_s2: self.seat,
            started,
            interpolated,
            not_full_gain: self.not_full_gain,
            floor_samples_dropped: self.dropped,
            floor_burst_max: self.burst_max,
            fault: self.fault,
            start_fault: self.start_fault,
        }
    }
}

/// Replaces NaN runs by linear interpolation (held at the ends; zeros if
/// nothing arrived); returns how many were filled.
pub fn fill_gaps(x: &mut [f64]) -> usize {
    let known: Vec<usize> = (0..x.len()).filter(|&k| x[k].is_finite()).collect();
    let filled = x.len() - known.len();
    if known.is_empty() {
        x.fill(0.0);
        return filled;
    }
    let (first, last) = (known[0], known[known.len() - 1]);
    let (a, b) = (x[first], x[last]);
    x[..first].fill(a);
    x[last + 1..].fill(b);
    for w in known.windows(2) {
        let (i, j) = (w[0], w[1]);
        for k in i + 1..j {
            let f = (k - i) as f64 / (j - i) as f64;
            x[k] = x[i] + f * (x[j] - x[i]);
        }
    }
    filled
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::controller::FloorSample;
    use crate::rt::runloop::Measured;

    fn rig(tick: u64, state: RigState, fade: f64) -> RigTick {
        RigTick { tick, state, fade, ..RigTick::default() }
    }

    #[test]
    fn gaps_are_interpolated_and_counted() {
        let mut x = [f64::NAN, 1.0, f64::NAN, f64::NAN, 4.0, f64::NAN];
        assert_eq!(fill_gaps(&mut x), 4);
        assert_eq!(x, [1.0, 1.0, 2.0, 3.0, 4.0, 4.0]);
    }

    /// The player waits for full gain, settles, plays each sample once;
    /// the capture puts every floor sample at the drive sample whose
    /// setpoint the rig echoed, whatever the delay and the skipped slots.
    #[test]
    fn the_response_lands_on_the_drive_sample_the_rig_echoed() {
        let n = 50;
        let drive = Drive { dt_s: 1e-3, disp_m: std::array::from_fn(|_| (0..n).map(|k| k as f64).collect()) };
        let plan = DrivePlan { settle_s: 0.002, tail_s: 0.02, ..DrivePlan::new(drive) };
        let (mut p, mut c) = player(plan);
        // The rig answers with the setpoint it received 7 slots earlier;
        // the loop skips a slot every 10 ticks.
        let mut sent: Vec<(u64, f64)> = Vec::new();
        let mut slot = 0u64;
        for tick in 0..200u64 {
            let o = p.step_tick().unwrap();
            slot += if tick % 10 == 9 { 2 } else { 1 };
            let full = tick >= 20;
            let mut g = rig(slot, RigState::Running, if full { 1.0 } else { 0.5 });
            sent.push((slot, o.rf_mount_disp_m[0]));
            // The floor value is what the setpoint of slot − 7 asked for.
            if let Some(v) = sent.iter().rev().find(|(s, _)| *s == slot - 7).map(|x| x.1) {
                g.floor_samples[0] = FloorSample { frame: 0, echo_tick: slot - 7, accel_m_s2: [v, v] };
                g.floor_samples[1] = FloorSample { frame: 1, echo_tick: slot - 7, accel_m_s2: [-v, -v] };
                g.floor_sample_count = 2;
            }
            let m = Measured::default();
            c.push(&TickRecord {
                outputs: o,
                measured: m,
                wake_ns: 0,
                lateness_ns: 0,
                compute_ns: 0,
                state: Default::default(),
                rig: Some(g),
            });
            p.observe(Some(&g));
            if p.finished() {
                break;
            }
        }
        let r = c.finish();
        assert!(r.started && r.not_full_gain == 0, "{r:?}");
        for k in 0..n {
            assert!(
                (r.floors_m_s2[0][k] - k as f64).abs() < 1e-9,
                "sample {k} at its own index: {:?}",
                r.floors_m_s2[0]
            );
            assert!((r.floors_m_s2[2][k] + k as f64).abs() < 1e-9);
        }
        // Samples answered by a skipped slot's neighbour only were filled.
        assert!(r.interpolated[0] < n / 5, "{:?}", r.interpolated);
    }

    /// A controller fault during the fade-in ends the play at once with
    /// its cause: it used to wait out the whole 30 s limit and report only
    /// that the rig never reached full gain.
    #[test]
    fn a_fault_during_the_fade_in_ends_the_wait_with_its_cause() {
        let drive = Drive { dt_s: 1e-3, disp_m: std::array::from_fn(|_| vec![0.0; 10]) };
        let (mut p, mut c) = player(DrivePlan::new(drive));
        let mut ticks = 0;
        while !p.finished() && ticks < 100_000 {
            let o = p.step_tick().unwrap();
            let mut g = rig(ticks, RigState::Running, 0.3);
            if ticks >= 40 {
                (g.state, g.cause) = (RigState::Fault, Some(FaultCause::StaleFeedback));
            }
            let rec = TickRecord {
                outputs: o,
                measured: Measured::default(),
                wake_ns: 0,
                lateness_ns: 0,
                compute_ns: 0,
                state: Default::default(),
                rig: Some(g),
            };
            c.push(&rec);
            p.observe(Some(&g));
            ticks += 1;
        }
        assert_eq!(ticks, 41, "the wait ends on the fault's tick");
        let r = c.finish();
        assert!(!r.started);
        assert_eq!(r.start_fault, Some(Some(FaultCause::StaleFeedback)));
    }
}
