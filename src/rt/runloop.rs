//! The fixed-rate loop: each tick reads inputs, steps the model, writes
//! outputs and pushes one fixed-size record, on absolute deadlines.
//!
//! The loop sees only a [`TickIo`] and bounded wait-free SPSC rings
//! (`rtrb`). After start-up it allocates nothing, takes no lock and never
//! blocks except in its own `clock_nanosleep` until the next deadline
//! (with `spin_ns`, until shortly before it: it then rehearses the tick and
//! spins to the deadline); a full ring is counted as a drop. An unpaced
//! loop (`fast`) has no deadline to keep: it sleeps instead while a
//! consumer is behind, so that it drops nothing. Rings, not
//! MPMC queues: an MPMC push or pop can spin on a slot another thread is
//! halfway through, and on one CPU a lower-priority thread preempted there
//! never finishes (a priority inversion that wedged the loop once, in the
//! UML guest).

use std::sync::atomic::{AtomicBool, Ordering};

use super::clock;
use super::pacing::{OverrunPolicy, Pace, Pacer};
use super::ring;
use super::stats::Histogram;
use crate::can::outputs::{BridgeState, LoopStatus};
use crate::model::{Fault, Simulator, TickOutputs};
use crate::rig::controller::RigTick;

/// The loop's view of its inputs and outputs. Every method must be
/// real-time safe: no allocation, no lock, no blocking call.
pub trait TickIo {
    /// Takes the inputs that arrived since the last tick. `tick` counts
    /// the ticks run (the model's clock: recorded inputs replay by it);
    /// `slot` is the tick's place on the loop's fixed time grid (ticks run
    /// plus slots skipped by the overrun policy), which advances with wall
    /// time: watchdogs and ramps run on it.
    fn read(&mut self, tick: u64, slot: u64);
    /// Emits this tick's outputs.
    fn write(&mut self, out: &TickOutputs, status: &LoopStatus);
    /// Emits only the status (on the way out, or on a state change).
    fn write_status(&mut self, out: &TickOutputs, status: &LoopStatus);
    /// Runs the work of a `write` of `out` without emitting anything or
    /// changing what the next `write` emits, to warm the caches just before
    /// a deadline (with `spin_ns`; the loop passes the last tick's outputs).
    fn rehearse(&mut self, _out: &TickOutputs, _status: &LoopStatus) {}
    /// Input frames rejected so far.
    fn rx_rejected(&self) -> u64 {
        0
    }
    /// I/O errors seen so far (bus errors, full queues); they degrade the state.
    fn io_errors(&self) -> u64 {
        0
    }
    /// The measured inputs as of this tick (after `read`).
    fn measured(&self) -> Measured {
        Measured::default()
    }
    /// Whether the output queues can take one more tick's writes. Only an
    /// unpaced loop (`LoopConfig::fast`) asks, and waits for it.
    fn has_room(&self) -> bool {
        true
    }
    /// The shaker-rig side as of this tick (after `write`), when there is a rig.
    fn rig(&self) -> Option<RigTick> {
        None
    }
    /// Whether the loop may end now. Once the loop wants to end it keeps
    /// ticking (with `LoopStatus::stopping` set) until this holds: a rig
    /// fades out or ramps to neutral first.
    fn safe_to_stop(&self) -> bool {
        true
    }
}

/// What the loop steps each tick: the model, or a drive file played on
/// the rig (`session::drive`). Real-time safe like [`TickIo`].
pub trait TickSource {
    /// The next tick's outputs; a fault quarantines the source.
    fn step_tick(&mut self) -> Result<TickOutputs, Fault>;
    /// The rig as of this tick (after `write`): a drive waits for full gain.
    fn observe(&mut self, _rig: Option<&RigTick>) {}
    /// The source has nothing more to play: the loop winds down as at its
    /// tick limit.
    fn finished(&self) -> bool {
        false
    }
    /// Runs the next tick without keeping it, to warm the caches just
    /// before the deadline; the next `step_tick` must give the same outputs.
    fn rehearse(&mut self) {}
}

impl TickSource for Simulator {
    fn step_tick(&mut self) -> Result<TickOutputs, Fault> {
        Simulator::step_tick(self)
    }
    fn rehearse(&mut self) {
        self.rehearse_tick();
    }
}

/// Waits until `deadline_ns`: sleeps to it, or, with `spin_ns > 0`, sleeps
/// to `spin_ns` before it, runs `rehearse` (the tick's work, kept nowhere)
/// and spins the rest, so that the tick starts on time with warm caches.
/// A rehearsal longer than the window makes the tick late, and the loop
/// counts it so.
fn wait_for(deadline_ns: u64, spin_ns: u64, rehearse: impl FnOnce()) {
    if spin_ns == 0 {
        clock::sleep_until(deadline_ns);
        return;
    }
    clock::sleep_until(deadline_ns.saturating_sub(spin_ns));
    rehearse();
    clock::spin_until(deadline_ns);
}

/// Longest wind-down after the loop wants to end, s (a rig that never
/// reaches neutral cannot keep the session alive).
pub const MAX_WIND_DOWN_S: f64 = 10.0;

/// Measured cab-floor accelerations and the cab motion derived from them
/// (MODEL.md §9), as of one tick. Sensors run at their own rate; each tick
/// holds the newest sample of each (zero-order hold).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measured {
    pub floor_m_s2: [f64; 4],
    /// A new sample of the sensor arrived at this tick.
    pub arrived: [bool; 4],
    /// Sensor has delivered within the staleness limit.
    pub fresh: [bool; 4],
    /// Pair-formula pitch and roll (with a fallback pair when one sensor is stale).
    pub pitch_pairs_rad_s2: Option<f64>,
    pub roll_pairs_rad_s2: Option<f64>,
    /// Rigid-plane fit through the fresh sensors (at least three).
    pub pitch_lsq_rad_s2: Option<f64>,
    pub roll_lsq_rad_s2: Option<f64>,
    pub fit_residual_m_s2: Option<f64>,
}

/// A `TickIo` that does nothing (offline pacing tests, benchmarks).
pub struct NoIo;

impl TickIo for NoIo {
    fn read(&mut self, _: u64, _: u64) {}
    fn write(&mut self, _: &TickOutputs, _: &LoopStatus) {}
    fn write_status(&mut self, _: &TickOutputs, _: &LoopStatus) {}
}

/// One tick, as recorders see it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickRecord {
    pub outputs: TickOutputs,
    pub measured: Measured,
    /// Monotonic time of the tick's wake-up, ns.
    pub wake_ns: u64,
    /// Wake-up time after the deadline, ns.
    pub lateness_ns: u64,
    /// From wake-up to the tick's outputs queued and the rig observed, ns.
    /// The bookkeeping after it (record and status pushes, wake-ups, the
    /// status's p99 refresh) is not in it.
    pub compute_ns: u64,
    pub state: BridgeState,
    pub rig: Option<RigTick>,
}

/// Published once per status period (1 s by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusRecord {
    pub t_s: f64,
    pub ticks: u64,
    pub state: BridgeState,
    pub overruns: u64,
    pub skipped_ticks: u64,
    pub lateness_p50_us: f64,
    pub lateness_p99_us: f64,
    pub lateness_max_us: f64,
    pub compute_p99_us: f64,
    pub rx_rejected: u64,
    pub io_errors: u64,
    pub dropped_records: u64,
}

/// Loop settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopConfig {
    pub period_ns: u64,
    pub policy: OverrunPolicy,
    /// Stop after this many ticks.
    pub max_ticks: Option<u64>,
    /// Ticks between status records (and BRIDGE_STATUS p99 refreshes).
    pub status_every_ticks: u64,
    /// Delay before the first deadline, so start-up work does not count as lateness.
    pub start_delay_ns: u64,
    /// Faster than real time: no sleeping, ticks back to back (replays and batch checks).
    pub fast: bool,
    /// Wake this long before each deadline, rehearse the tick
    /// ([`TickSource::rehearse`]) and spin to the deadline
    /// ([`clock::spin_until`]); 0 sleeps to the deadline. `[loop] spin_us`.
    pub spin_ns: u64,
}

/// What the loop did.
#[derive(Debug, Clone)]
pub struct LoopReport {
    pub ticks: u64,
    pub overruns: u64,
    pub skipped_ticks: u64,
    pub lateness: Histogram,
    pub compute: Histogram,
    pub state: BridgeState,
    pub fault: Option<Fault>,
    pub dropped_records: u64,
    pub wall_s: f64,
}

/// How long an unpaced loop waits for its consumers per tick before it
/// drops (and counts) what does not fit: a consumer that stalls this long
/// is stuck, and waiting longer would hang the run.
const FAST_ROOM_WAIT_NS: u64 = 1_000_000_000;

/// An unpaced loop's backpressure: it waits (sleeping, not spinning) until
/// every queue it writes can take a tick, so that a fast run loses nothing
/// to a consumer that is slower than the model or was descheduled (a paced
/// loop never waits: its deadline comes first, and a full queue is a drop).
fn wait_for_room(io: &dyn TickIo, records: &[ring::Sender<TickRecord>]) {
    let give_up = clock::now_ns() + FAST_ROOM_WAIT_NS;
    while !(io.has_room() && records.iter().all(|q| q.has_room(1))) && clock::now_ns() < give_up {
        clock::sleep_until(clock::now_ns() + 50_000);
    }
}

/// Runs the loop until `max_ticks`, `stop`, a model fault or the overrun
/// policy ends it.
// Long by design: what runs per tick reads in one body, so that it can be
// checked at a glance to allocate, lock and block nowhere.
pub fn run(
    sim: &mut dyn TickSource,
    cfg: &LoopConfig,
    io: &mut dyn TickIo,
    records: &mut [ring::Sender<TickRecord>],
    mut statuses: Option<&mut rtrb::Producer<StatusRecord>>,
    stop: &AtomicBool,
) -> LoopReport {
    let mut lateness = Histogram::new(5_000);
    let mut compute = Histogram::new(5_000);
    let start_ns = clock::now_ns() + cfg.start_delay_ns;
    let mut pacer = Pacer::new(start_ns, cfg.period_ns, cfg.policy);
    let mut status = LoopStatus { state: BridgeState::Running, ..LoopStatus::default() };
    let mut last = TickOutputs::default();
    let (mut ticks, mut dropped, mut fault) = (0u64, 0u64, None);
    let every = cfg.status_every_ticks.max(1);
    let p99_every = (every / 10).max(1);
    let max_wind_down = (MAX_WIND_DOWN_S * 1e9 / cfg.period_ns.max(1) as f64) as u64;
    let mut wind_down_ticks = 0u64;
    loop {
        if !status.stopping
            && (stop.load(Ordering::Relaxed) || cfg.max_ticks.is_some_and(|m| ticks >= m) || sim.finished())
        {
            status.stopping = true;
        }
        if status.stopping {
            if io.safe_to_stop() || wind_down_ticks >= max_wind_down {
                if status.state != BridgeState::SafeStop {
                    status.state = BridgeState::Finished;
                }
                break;
            }
            wind_down_ticks += 1;
        }
        let deadline = pacer.deadline_ns();
        let (wake, late) = if cfg.fast {
            wait_for_room(io, records);
            (clock::now_ns(), 0)
        } else {
            wait_for(deadline, cfg.spin_ns, || {
                // A quarantined model is not stepped again, not even in rehearsal.
                if !status.model_faulted {
                    sim.rehearse();
                }
                io.rehearse(&last, &status);
            });
            let wake = clock::now_ns();
            (wake, wake.saturating_sub(deadline))
        };
        lateness.record(late);

        // With the skip policy the schedule slot runs ahead of the tick
        // count by the skipped slots: the rig's watchdogs and ramps need
        // wall time, recorded inputs need the model's tick.
        io.read(ticks, ticks + pacer.skipped_ticks);
        // A quarantined model is not stepped again: its last outputs hold
        // while the I/O winds down.
        if !status.model_faulted {
            match sim.step_tick() {
                Ok(o) => last = o,
                Err(f) => {
                    fault = Some(f);
                    status.model_faulted = true;
                    status.state = BridgeState::SafeStop;
                    status.stopping = true;
                    continue;
                }
            }
        }
        status.overruns = pacer.overruns;
        status.consecutive_overruns = pacer.consecutive_overruns();
        status.rx_rejected = io.rx_rejected();
        if status.state == BridgeState::Running && (pacer.overruns > 0 || io.io_errors() > 0) {
            status.state = BridgeState::Degraded;
        }
        io.write(&last, &status);
        let rig = io.rig();
        sim.observe(rig.as_ref());
        let end = clock::now_ns();
        let c = end.saturating_sub(wake);
        compute.record(c);
        let rec = TickRecord {
            outputs: last,
            measured: io.measured(),
            wake_ns: wake,
            lateness_ns: late,
            compute_ns: c,
            state: status.state,
            rig,
        };
        for q in records.iter_mut() {
            if q.push(rec).is_err() {
                dropped += 1;
            }
        }
        ticks += 1;
        if ticks % every == 0
            && let Some(q) = statuses.as_deref_mut()
            && q.push(StatusRecord {
                t_s: (end - start_ns) as f64 * 1e-9,
                ticks,
                state: status.state,
                overruns: pacer.overruns,
                skipped_ticks: pacer.skipped_ticks,
                lateness_p50_us: lateness.quantile_us(0.5),
                lateness_p99_us: lateness.quantile_us(0.99),
                lateness_max_us: lateness.max_us(),
                compute_p99_us: compute.quantile_us(0.99),
                rx_rejected: status.rx_rejected,
                io_errors: io.io_errors(),
                dropped_records: dropped,
            })
            .is_err()
        {
            dropped += 1;
        }
        // After the status push, so that one wake-up carries both.
        for q in records.iter() {
            q.notify();
        }
        // Bookkeeping for the next tick's status, after this tick's
        // outputs: the walk over the bins costs up to a few hundred ns,
        // and on 1 % of the ticks it sat right at the compute's p99.
        if ticks % p99_every == 0 {
            status.lateness_p99_us = lateness.quantile_us(0.99);
        }
        if cfg.fast {
            continue;
        }
        if pacer.after_tick(end) == Pace::Stop {
            // The policy gave up: wind down on the grid from now on.
            status.state = BridgeState::SafeStop;
            status.overrun_stop = true;
            status.stopping = true;
            pacer.resync(clock::now_ns());
        }
    }
    status.overruns = pacer.overruns;
    io.write_status(&last, &status);
    LoopReport {
        ticks,
        overruns: pacer.overruns,
        skipped_ticks: pacer.skipped_ticks,
        lateness,
        compute,
        state: status.state,
        fault,
        dropped_records: dropped,
        wall_s: (clock::now_ns().saturating_sub(start_ns)) as f64 * 1e-9,
    }
}
