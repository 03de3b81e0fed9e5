//! A servo-hydraulic actuator plant for the rig emulator (`plant =
//! "hydraulic"`): per actuator a first-order servo valve, an oil column
//! (the moving mass on the oil's finite stiffness) and the cab's mount force
//! acting back on the piston, integrated together with the cab so that the
//! cab's modes and the other three actuators couple in.
//!
//! Pure: commands in, motion out. The bridge never sees these parameters;
//! it meets the rig only through its frames, as it would a real one.
//!
//! Per actuator i, positive down as the model (MODEL.md §2):
//! - valve: `u̇ = ω_v (c − u)`, with `c = r + ṙ_ff / ω_v` (the velocity
//!   feed-forward cancels the valve lag at low frequency when the setpoint
//!   mode sends it; `ṙ_ff = 0` in displacement mode);
//! - oil column: `m ÿ = k_h (u − y) + c_h (u̇ − ẏ) + F_i`, with
//!   `k_h = m ω_o²`, `c_h = 2 ζ_o m ω_o`;
//! - `F_i` the cab's dynamic mount force at actuator i (positive in
//!   compression pushes the piston down).
//!
//! So the unloaded actuator follows `u` like a second-order system at
//! `oil_column_hz` (a resonance peak of about `1 / (2 ζ_o)`), the valve adds
//! a lag, and the cab's mounts detune and couple the four.

use crate::model::cab_rig::{BaseMotion, CabOnRig, CabOutputs, N};

/// The hydraulic plant's parameters (rig file `[emulator]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HydraulicSettings {
    /// Servo-valve corner frequency, first order, Hz (default 60: a
    /// two-stage valve of a 25 kN actuator).
    pub valve_hz: f64,
    /// Oil-column resonance of the actuator with its moving mass, cab
    /// removed, Hz (default 18).
    pub oil_column_hz: f64,
    /// Damping ratio of the oil column (default 0.15).
    pub oil_column_damping: f64,
    /// Piston, rod and platen moving mass, kg (default 150; an assumption
    /// for a 25 kN, 100 mm actuator with its cab fixture, not a datasheet).
    pub moving_mass_kg: f64,
}

impl Default for HydraulicSettings {
    fn default() -> Self {
        Self { valve_hz: 60.0, oil_column_hz: 18.0, oil_column_damping: 0.15, moving_mass_kg: 150.0 }
    }
}

/// Actuator state: valve output `u`, piston position `y`, velocity `ẏ`.
type ActState = [[f64; 3]; 4];

/// Four hydraulic actuators.
#[derive(Debug, Clone)]
pub struct HydraulicActuators {
    omega_v: f64,
    k_h: f64,
    c_h: f64,
    mass_kg: f64,
    x: ActState,
}

impl HydraulicActuators {
    pub fn new(s: &HydraulicSettings) -> Self {
        let omega_o = 2.0 * std::f64::consts::PI * s.oil_column_hz;
        Self {
            omega_v: 2.0 * std::f64::consts::PI * s.valve_hz,
            k_h: s.moving_mass_kg * omega_o * omega_o,
            c_h: 2.0 * s.oil_column_damping * s.moving_mass_kg * omega_o,
            mass_kg: s.moving_mass_kg,
            x: [[0.0; 3]; 4],
        }
    }

    /// The valve's corner frequency, Hz.
    pub fn valve_hz(&self) -> f64 {
        self.omega_v / (2.0 * std::f64::consts::PI)
    }

    /// Piston positions, m, and velocities, m/s.
    pub fn motion(&self) -> BaseMotion {
        BaseMotion { disp_m: self.x.map(|a| a[1]), vel_m_s: self.x.map(|a| a[2]) }
    }

    fn deriv(&self, x: &ActState, cmd_m: &[f64; 4], force_n: &[f64; 4]) -> ActState {
        std::array::from_fn(|i| {
            let [u, y, v] = x[i];
            let du = self.omega_v * (cmd_m[i] - u);
            let f = self.k_h * (u - y) + self.c_h * (du - v) + force_n[i];
            [du, v, f / self.mass_kg]
        })
    }

    /// One RK4 step of `h_s` of actuators and cab together, the valve
    /// commands `cmd_m` held over it; returns the cab's outputs at the end.
    pub fn step_with(&mut self, cab: &mut CabOnRig, cmd_m: &[f64; 4], h_s: f64) -> CabOutputs {
        let (xa0, xc0) = (self.x, cab.x);
        let stage = |xa: &ActState, xc: &[f64; N]| {
            let b = BaseMotion { disp_m: xa.map(|a| a[1]), vel_m_s: xa.map(|a| a[2]) };
            let mut dc = [0.0; N];
            let o = cab.eval(xc, &b, &mut dc);
            (self.deriv(xa, cmd_m, &o.mount_force_n), dc)
        };
        let add_a = |k: &ActState, s: f64| -> ActState {
            std::array::from_fn(|i| std::array::from_fn(|j| xa0[i][j] + s * k[i][j]))
        };
        let add_c = |k: &[f64; N], s: f64| -> [f64; N] { std::array::from_fn(|j| xc0[j] + s * k[j]) };
        let (a1, c1) = stage(&xa0, &xc0);
        let (a2, c2) = stage(&add_a(&a1, 0.5 * h_s), &add_c(&c1, 0.5 * h_s));
        let (a3, c3) = stage(&add_a(&a2, 0.5 * h_s), &add_c(&c2, 0.5 * h_s));
        let (a4, c4) = stage(&add_a(&a3, h_s), &add_c(&c3, h_s));
        for i in 0..4 {
            for j in 0..3 {
                self.x[i][j] = xa0[i][j] + h_s / 6.0 * (a1[i][j] + 2.0 * a2[i][j] + 2.0 * a3[i][j] + a4[i][j]);
            }
        }
        for j in 0..N {
            cab.x[j] = xc0[j] + h_s / 6.0 * (c1[j] + 2.0 * c2[j] + 2.0 * c3[j] + c4[j]);
        }
        let mut dc = [0.0; N];
        cab.eval(&cab.x.clone(), &self.motion(), &mut dc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::rig::{EMBEDDED_RIG, parse_rig};
    use crate::model::MountKind;

    /// One RK4 step with no load on the pistons.
    fn step_free(act: &mut HydraulicActuators, cmd: &[f64; 4], h: f64) {
        let x0 = act.x;
        let add = |k: &ActState, s: f64| -> ActState {
            std::array::from_fn(|i| std::array::from_fn(|j| x0[i][j] + s * k[i][j]))
        };
        let k1 = act.deriv(&x0, cmd, &[0.0; 4]);
        let k2 = act.deriv(&add(&k1, 0.5 * h), cmd, &[0.0; 4]);
        let k3 = act.deriv(&add(&k2, 0.5 * h), cmd, &[0.0; 4]);
        let k4 = act.deriv(&add(&k3, h), cmd, &[0.0; 4]);
        for i in 0..4 {
            for j in 0..3 {
                act.x[i][j] = x0[i][j] + h / 6.0 * (k1[i][j] + 2.0 * k2[i][j] + 2.0 * k3[i][j] + k4[i][j]);
            }
        }
    }

    /// Steady-state amplitude of piston 1 per unit command, a sine on all
    /// four actuators, with the cab on the rig or without.
    fn gain_at(f_hz: f64, cab_on: bool) -> f64 {
        let params = parse_rig("p", EMBEDDED_RIG).unwrap();
        let mut cab = CabOnRig::new(&params, MountKind::Rubber);
        let mut act = HydraulicActuators::new(&HydraulicSettings::default());
        let h = 0.25e-3;
        let n = (12.0 / h) as usize;
        let mut peak: f64 = 0.0;
        for k in 0..n {
            let c = [1e-3 * (2.0 * std::f64::consts::PI * f_hz * k as f64 * h).sin(); 4];
            if cab_on {
                act.step_with(&mut cab, &c, h);
            } else {
                step_free(&mut act, &c, h);
            }
            if k > n / 2 {
                peak = peak.max(act.x[0][1].abs());
            }
        }
        peak / 1e-3
    }

    #[test]
    fn the_unloaded_actuator_follows_slowly_resonates_at_the_oil_column_and_rolls_off() {
        let low = gain_at(1.0, false);
        let res = gain_at(18.0, false);
        let high = gain_at(45.0, false);
        assert!((low - 1.0).abs() < 0.02, "1 Hz: {low}");
        // 1 / (2 ζ) = 3.3 at the resonance, less the valve's lag there.
        assert!(res > 2.5 && res < 3.6, "18 Hz: {res}");
        assert!(high < 0.35, "45 Hz: {high}");
    }

    #[test]
    fn the_cab_loads_the_actuators_where_the_ideal_servo_would_not_notice() {
        // The same command with and without the cab: the mounts' reaction
        // detunes the oil column (a real rig's FRF is not its actuator's).
        let (loaded, free) = (gain_at(18.0, true), gain_at(18.0, false));
        assert!((loaded - free).abs() > 0.1 * free, "loaded {loaded} free {free}");
    }
}
