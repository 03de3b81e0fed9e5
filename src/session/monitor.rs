//! Watches a rig session from the recorder's side of the queue: the live
//! measured-vs-simulated comparison (published once per second), the
//! records for the compare report at stop, and the state history with the
//! fault-to-neutral time.
//!
//! Pure: tick records in, documents and records out. It runs on the
//! recorder thread, never on the loop thread, and allocates only at
//! creation: its report buffers are sized and touched up front (see
//! [`RigMonitor::new`]).

use crate::analysis::live::{LIVE_SIGNALS, LiveCompare, LiveSummary};
use crate::record::Record;
use crate::rig::controller::RigTick;
use crate::rig::state::{FaultCause, RigState};
use crate::rt::runloop::TickRecord;

/// One state change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateChange {
    pub tick: u64,
    pub state: RigState,
    pub cause: Option<FaultCause>,
}

/// The monitor.
pub struct RigMonitor {
    fs_hz: f64,
    live: LiveCompare,
    measured: Vec<[f64; 7]>,
    simulated: Vec<[f64; 7]>,
    /// Full-gain samples beyond the report buffers' capacity (compared
    /// live, not kept for the report).
    pub not_kept: u64,
    since_publish: u64,
    pub changes: Vec<StateChange>,
    /// Tick FAULT was entered and the first tick after it at neutral.
    pub fault_tick: Option<u64>,
    pub neutral_after_fault_tick: Option<u64>,
    pub last: Option<RigTick>,
    /// Gaps in the loop's schedule while the rig ran (see [`Gaps`]).
    pub gaps: Gaps,
    prev_wake_ns: Option<u64>,
}

/// Gaps in the setpoint stream while the rig ran: ticks that woke more than
/// [`GAP_NS`] after the tick before. The rig holds its last setpoint
/// through a gap and the cab rings afterwards for seconds (the paper's
/// rubber mounts are damped at about 1 % of critical), so a comparison
/// window with a gap measures that disturbance too, truthfully.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gaps {
    pub count: u64,
    pub longest_ms: f64,
    /// Rig tick at the end of the longest gap.
    pub longest_at_tick: u64,
}

/// Full-gain samples kept for the compare report at most: 10 min at
/// 1 kHz, 67 MB for both sides. A longer run is compared live throughout;
/// its report covers the first 10 min.
pub const MAX_REPORT_SAMPLES: usize = 600_000;

/// A tick this late after the one before is a gap (10 periods at 1 kHz).
pub const GAP_NS: u64 = 10_000_000;

impl RigMonitor {
    /// A monitor for a run of `ticks` ticks at `fs_hz`. The report buffers
    /// (at most [`MAX_REPORT_SAMPLES`]) are allocated and written now:
    /// growing them during the run reallocated and page-faulted 0.5 MB at
    /// once, and in the single-vCPU UML guest that stalled the whole guest,
    /// loop included, for 10-12 ms at the same instant of every such run
    /// (the setpoint stream's gap put the floors 9-17 % off in the
    /// closed-loop test).
    pub fn new(fs_hz: f64, ticks: u64) -> Self {
        let capacity = usize::try_from(ticks).unwrap_or(usize::MAX).min(MAX_REPORT_SAMPLES);
        // Written, not zeroed: a zeroed allocation maps pages lazily and
        // would fault them in during the run all the same. NaN, so that the
        // writes cannot be folded into a calloc.
        let touched = || {
            let mut v = Vec::with_capacity(capacity);
            v.resize(capacity, [f64::NAN; 7]);
            v.clear();
            v
        };
        Self {
            fs_hz,
            live: LiveCompare::new(fs_hz),
            measured: touched(),
            simulated: touched(),
            not_kept: 0,
            since_publish: 0,
            changes: Vec::new(),
            fault_tick: None,
            neutral_after_fault_tick: None,
            last: None,
            gaps: Gaps::default(),
            prev_wake_ns: None,
        }
    }

    /// Takes one tick; returns the live comparison document when one is due (1 Hz).
    pub fn push(&mut self, r: &TickRecord) -> Option<String> {
        let g = r.rig?;
        if self.last.is_none_or(|l| l.state != g.state || l.cause != g.cause) {
            self.changes.push(StateChange { tick: g.tick, state: g.state, cause: g.cause });
        }
        if g.state == RigState::Fault && self.fault_tick.is_none() {
            self.fault_tick = g.fault_tick.or(Some(g.tick));
        }
        if self.fault_tick.is_some() && self.neutral_after_fault_tick.is_none() && g.at_neutral {
            self.neutral_after_fault_tick = Some(g.tick);
        }
        self.last = Some(g);
        let prev = self.prev_wake_ns.replace(r.wake_ns);
        if let Some(p) = prev
            && g.state == RigState::Running
            && r.wake_ns.saturating_sub(p) > GAP_NS
        {
            let ms = r.wake_ns.saturating_sub(p) as f64 * 1e-6;
            self.gaps.count += 1;
            if ms > self.gaps.longest_ms {
                (self.gaps.longest_ms, self.gaps.longest_at_tick) = (ms, g.tick);
            }
        }
        // Compare only at full gain: during the fades the rig is driven by a
        // scaled copy of the model, on purpose.
        let m = &r.measured;
        let (Some(pitch), Some(roll)) = (m.pitch_pairs_rad_s2, m.roll_pairs_rad_s2) else { return None };
        if g.state != RigState::Running || g.fade < 1.0 - 1e-12 || !m.fresh.iter().all(|f| *f) {
            return None;
        }
        let o = &r.outputs;
        let f = m.floor_m_s2;
        let meas = [g.meas_seat_m_s2, pitch, roll, f[0], f[1], f[2], f[3]];
        let sim = [
            o.seat_accel_m_s2,
            o.cab_pitch_accel_rad_s2,
            o.cab_roll_accel_rad_s2,
            o.floor_accel_m_s2[0],
            o.floor_accel_m_s2[1],
            o.floor_accel_m_s2[2],
            o.floor_accel_m_s2[3],
        ];
        if meas.iter().chain(&sim).any(|v| !v.is_finite()) {
            return None;
        }
        self.live.push(&meas, &sim);
        if self.measured.len() < self.measured.capacity() {
            self.measured.push(meas);
            self.simulated.push(sim);
        } else {
            self.not_kept += 1;
        }
        self.since_publish += 1;
        if self.since_publish as f64 >= self.fs_hz {
            self.since_publish = 0;
            return Some(self.to_json(o.t_s).to_string());
        }
        None
    }

    pub fn summary(&self) -> LiveSummary {
        self.live.summary()
    }

    /// The live comparison document, with the gaps seen while running.
    pub fn to_json(&self, t_s: f64) -> serde_json::Value {
        let mut doc = self.summary().to_json(t_s);
        doc["setpoint_gaps"] = serde_json::json!({
            "count": self.gaps.count,
            "longest_ms": self.gaps.longest_ms,
            "longest_at_s": self.gaps.longest_at_tick as f64 / self.fs_hz,
        });
        doc
    }

    /// The compared window as two records (measured, simulated) on one
    /// time base, for the compare report. `None` before any full-gain tick.
    pub fn records(&self) -> Option<(Record, Record)> {
        if self.measured.is_empty() {
            return None;
        }
        let t_s: Vec<f64> = (0..self.measured.len()).map(|k| k as f64 / self.fs_hz).collect();
        let rec = |origin: &str, rows: &[[f64; 7]]| Record {
            origin: origin.into(),
            fs_hz: self.fs_hz,
            t_s: t_s.clone(),
            columns: LIVE_SIGNALS
                .iter()
                .enumerate()
                .map(|(k, n)| (n.to_string(), rows.iter().map(|r| r[k]).collect()))
                .collect(),
        };
        Some((rec("rig (measured)", &self.measured), rec("model (simulated)", &self.simulated)))
    }

    /// FAULT to every setpoint at neutral, s.
    pub fn fault_to_neutral_s(&self) -> Option<f64> {
        Some((self.neutral_after_fault_tick? - self.fault_tick?) as f64 / self.fs_hz)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(tick: u64, wake_ns: u64, state: RigState) -> TickRecord {
        TickRecord {
            outputs: Default::default(),
            measured: Default::default(),
            wake_ns,
            lateness_ns: 0,
            compute_ns: 0,
            state: Default::default(),
            rig: Some(RigTick { tick, state, ..RigTick::default() }),
        }
    }

    #[test]
    fn gaps_in_the_schedule_while_running_are_counted_with_the_longest() {
        let mut m = RigMonitor::new(1000.0, 400);
        let mut wake = 0u64;
        for tick in 0..400 {
            // A 67 ms stall while idle does not count; one of 67 ms and
            // one of 12 ms while running do; 9 ms is no gap.
            wake += match tick {
                50 => 67_000_000,
                200 => 67_000_000,
                300 => 12_000_000,
                350 => 9_000_000,
                _ => 1_000_000,
            };
            m.push(&record(tick, wake, if tick < 100 { RigState::Idle } else { RigState::Running }));
        }
        assert_eq!(m.gaps.count, 2);
        assert!((m.gaps.longest_ms - 67.0).abs() < 1e-9);
        assert_eq!(m.gaps.longest_at_tick, 200, "the first of the two longest");
        assert_eq!(m.to_json(0.4)["setpoint_gaps"]["count"], 2);
    }
}
