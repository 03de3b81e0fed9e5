//! The shaker-rig description as the rig's control and emulator use it:
//! actuator positions and limits, the setpoint mode, watchdog timeouts and
//! the emulator's plant settings. Plain data; `config::shaker` parses and
//! validates it from `rig/shaker-4post.toml`.

use super::hydraulic::HydraulicSettings;
use super::limiter::Limits;

/// The emulator's actuator dynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Plant {
    /// A second-order position loop at each actuator's `bandwidth_hz`
    /// with feed-forward: follows almost perfectly (the bridge's own
    /// closed-loop tests).
    Ideal,
    /// Servo valve, oil column and the cab's reaction ([`HydraulicSettings`]):
    /// what drive-file iteration exists for.
    Hydraulic(HydraulicSettings),
}

/// What the setpoint frames carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetpointMode {
    /// Position only; `RigVel`/`RigAccel` are sent as 0.
    Displacement,
    /// Position with velocity and acceleration feed-forward, all three
    /// from the same limited trajectory (so they are consistent).
    DisplacementFeedforward,
}

/// One servo-hydraulic actuator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// Position under the cab, cab coordinates (MODEL.md §2: x rearward, y to side 2), m.
    pub x_m: f64,
    pub y_m: f64,
    pub limits: Limits,
    /// Force the actuator can deliver; feedback beyond it is out of range, N.
    pub max_force_n: f64,
    /// Servo bandwidth (natural frequency of the position loop), Hz.
    pub bandwidth_hz: f64,
}

/// How `roller-hil rig-emulator` plays the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorSettings {
    pub plant: Plant,
    /// Delay between receiving a setpoint and the servo acting on it, s.
    pub transport_delay_s: f64,
    /// Damping ratio of the actuator's second-order position loop.
    pub damping_ratio: f64,
    /// RMS of the white noise added to each measured acceleration, m/s².
    pub sensor_noise_m_s2: f64,
    pub seed: u64,
    pub heartbeat_period_s: f64,
    pub feedback_period_s: f64,
}

/// The validated rig description.
#[derive(Debug, Clone, PartialEq)]
pub struct ShakerRig {
    pub file: String,
    pub name: String,
    pub setpoint_mode: SetpointMode,
    /// Longest gap between rig heartbeats tolerated while ARMED, RUNNING or STOPPING, s.
    pub heartbeat_timeout_s: f64,
    /// Longest time from FAULT to every setpoint at neutral, s.
    pub fault_ramp_s: f64,
    /// Fade-in and fade-out time at start and stop, s.
    pub fade_s: f64,
    /// Rig frames with CRC, counter or length errors, or with invalid
    /// values, tolerated in a row (per message) before FAULT.
    pub max_consecutive_rig_errors: u32,
    /// Feedback older than this (by arrival, or by the echoed setpoint tick) is stale, s.
    pub feedback_timeout_s: f64,
    /// Consecutive loop overruns tolerated before FAULT, whatever the loop's policy.
    pub max_consecutive_overruns: u32,
    pub actuators: [Actuator; 4],
    pub emulator: EmulatorSettings,
}

impl ShakerRig {
    /// Time the slowest actuator needs to travel a full half stroke to
    /// neutral from rest at its limits (accelerate, cruise, brake), s.
    pub fn worst_return_time_s(&self) -> f64 {
        self.actuators
            .iter()
            .map(|a| {
                let l = a.limits;
                let t_acc = l.max_velocity_m_s / l.max_accel_m_s2;
                let d_acc = l.max_velocity_m_s * t_acc;
                if d_acc >= l.stroke_m {
                    2.0 * (l.stroke_m / l.max_accel_m_s2).sqrt()
                } else {
                    2.0 * t_acc + (l.stroke_m - d_acc) / l.max_velocity_m_s
                }
            })
            .fold(0.0, f64::max)
    }
}
