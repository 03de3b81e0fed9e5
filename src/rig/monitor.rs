//! Watches a rig session from the recorder's side of the queue: the live
//! measured-vs-simulated comparison (published once per second), the
//! records for the compare report at stop, and the state history with the
//! fault-to-neutral time.
//!
//! Pure: tick records in, documents and records out. It allocates, so it
//! runs on the recorder thread, never on the loop thread.

use super::controller::RigTick;
use super::state::{FaultCause, RigState};
use crate::analysis::live::{LIVE_SIGNALS, LiveCompare, LiveSummary};
use crate::record::Record;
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
    since_publish: u64,
    pub changes: Vec<StateChange>,
    /// Tick FAULT was entered and the first tick after it at neutral.
    pub fault_tick: Option<u64>,
    pub neutral_after_fault_tick: Option<u64>,
    pub last: Option<RigTick>,
}

impl RigMonitor {
    pub fn new(fs_hz: f64) -> Self {
        Self {
            fs_hz,
            live: LiveCompare::new(fs_hz),
            measured: Vec::new(),
            simulated: Vec::new(),
            since_publish: 0,
            changes: Vec::new(),
            fault_tick: None,
            neutral_after_fault_tick: None,
            last: None,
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
        let sim = [o.seat_accel_m_s2, o.cab_pitch_accel_rad_s2, o.cab_roll_accel_rad_s2, o.floor_accel_m_s2[0], o.floor_accel_m_s2[1], o.floor_accel_m_s2[2], o.floor_accel_m_s2[3]];
        if meas.iter().chain(&sim).any(|v| !v.is_finite()) {
            return None;
        }
        self.live.push(&meas, &sim);
        self.measured.push(meas);
        self.simulated.push(sim);
        self.since_publish += 1;
        if self.since_publish as f64 >= self.fs_hz {
            self.since_publish = 0;
            return Some(self.summary().to_json(o.t_s).to_string());
        }
        None
    }

    pub fn summary(&self) -> LiveSummary {
        self.live.summary()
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
            columns: LIVE_SIGNALS.iter().enumerate().map(|(k, n)| (n.to_string(), rows.iter().map(|r| r[k]).collect())).collect(),
        };
        Some((rec("rig (measured)", &self.measured), rec("model (simulated)", &self.simulated)))
    }

    /// FAULT to every setpoint at neutral, s.
    pub fn fault_to_neutral_s(&self) -> Option<f64> {
        Some((self.neutral_after_fault_tick? - self.fault_tick?) as f64 / self.fs_hz)
    }
}
