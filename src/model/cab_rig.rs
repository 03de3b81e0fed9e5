//! The cab + seat subsystem of the ride model (MODEL.md §2–§5: seat, cab
//! heave, pitch and roll, and the four cab mounts of the chosen kind),
//! driven by prescribed motion of the mount bases: what a four-poster rig
//! under the cab reproduces. The rig emulator's plant.
//!
//! States are deviations from static equilibrium. Every element is linear
//! in its deflection (the hydraulic and pneumatic terms depend on velocity
//! only and vanish at rest), so static deflections and gravity cancel
//! exactly and the deviation equations are the model's own. Pure and
//! allocation-free.

use super::dynamics::Geometry;
use super::params::{CabMount, MountKind, Params};

/// `[z_s, z_c, φ_c, θ_c]`, their rates, then the pneumatic air-mass
/// displacements `w_1..4` and rates.
pub const N: usize = 16;

/// Base motion of each mount (the actuator top), deviation from equilibrium, positive down.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseMotion {
    pub disp_m: [f64; 4],
    pub vel_m_s: [f64; 4],
}

/// What the rig's sensors would see, and the mount forces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CabOutputs {
    pub seat_accel_m_s2: f64,
    pub cab_pitch_accel_rad_s2: f64,
    pub cab_roll_accel_rad_s2: f64,
    /// Cab floor vertical acceleration over each mount (as the model's `floor_accel_m_s2`).
    pub floor_accel_m_s2: [f64; 4],
    /// Dynamic mount force (deviation from the static load), positive in compression, N.
    pub mount_force_n: [f64; 4],
}

/// The subsystem.
#[derive(Debug, Clone)]
pub struct CabOnRig {
    g: Geometry,
    kind: MountKind,
    mounts: [CabMount; 4],
    seat_k_n_m: f64,
    seat_c_n_s_m: f64,
    mass: [f64; 4],
    pub x: [f64; N],
}

impl CabOnRig {
    pub fn new(p: &Params, kind: MountKind) -> Self {
        let b = &p.bodies;
        let (f, r) = (p.cab_mount_front, p.cab_mount_rear);
        Self {
            g: Geometry::new(p),
            kind,
            mounts: [f, f, r, r],
            seat_k_n_m: p.seat.k_n_m,
            seat_c_n_s_m: p.seat.c_n_s_m,
            mass: [b.m_s_kg, b.m_c_kg, b.i_cy_kg_m2, b.i_cx_kg_m2],
            x: [0.0; N],
        }
    }

    /// Derivative of `x` under base motion `b`, and the outputs.
    pub fn eval(&self, x: &[f64; N], b: &BaseMotion, dx: &mut [f64; N]) -> CabOutputs {
        let g = &self.g;
        let (q, v) = (&x[0..4], &x[4..8]);
        *dx = [0.0; N];
        let seat = |s: &[f64]| s[0] - (s[1] + g.seat_xy_m[0] * s[2] + g.seat_xy_m[1] * s[3]);
        let f_seat = self.seat_k_n_m * seat(q) + self.seat_c_n_s_m * seat(v);
        let mut fc = [0.0; 4];
        for i in 0..4 {
            let at = |s: &[f64]| s[1] + g.mount_x_cab_m[i] * s[2] + g.mount_y_m[i] * s[3];
            let (d, dd) = (at(q) - b.disp_m[i], at(v) - b.vel_m_s[i]);
            let m = &self.mounts[i];
            fc[i] = match self.kind {
                MountKind::Rubber => m.k_r_n_m * d + m.c_r_n_s_m * dd,
                MountKind::Hydraulic => m.k_r_n_m * d + m.c_r_n_s_m * dd + m.c_f_n_s2_m2 * dd.abs() * dd,
                MountKind::Pneumatic => {
                    let (w, wd) = (x[8 + i], x[12 + i]);
                    dx[8 + i] = wd;
                    dx[12 + i] = (m.k_v_n_m * (d - w) - m.c_beta_n_s2_m2 * wd.abs() * wd) / m.air_mass_kg;
                    m.k_e_n_m * d + m.k_v_n_m * (d - w)
                }
            };
        }
        let q_gen = [
            -f_seat,
            f_seat - fc.iter().sum::<f64>(),
            g.seat_xy_m[0] * f_seat - (0..4).map(|i| g.mount_x_cab_m[i] * fc[i]).sum::<f64>(),
            g.seat_xy_m[1] * f_seat - (0..4).map(|i| g.mount_y_m[i] * fc[i]).sum::<f64>(),
        ];
        for k in 0..4 {
            dx[k] = v[k];
            dx[4 + k] = q_gen[k] / self.mass[k];
        }
        let a = &dx[4..8];
        let mut o = CabOutputs {
            seat_accel_m_s2: a[0],
            cab_pitch_accel_rad_s2: a[2],
            cab_roll_accel_rad_s2: a[3],
            mount_force_n: fc,
            ..CabOutputs::default()
        };
        for i in 0..4 {
            o.floor_accel_m_s2[i] = a[1] + g.mount_x_cab_m[i] * a[2] + g.mount_y_m[i] * a[3];
        }
        o
    }

    /// One classical RK4 step of `h_s` with the base moving linearly from
    /// `b0` to `b1` over it; returns the outputs at the end.
    pub fn step(&mut self, b0: &BaseMotion, b1: &BaseMotion, h_s: f64) -> CabOutputs {
        let mid = BaseMotion {
            disp_m: std::array::from_fn(|i| 0.5 * (b0.disp_m[i] + b1.disp_m[i])),
            vel_m_s: std::array::from_fn(|i| 0.5 * (b0.vel_m_s[i] + b1.vel_m_s[i])),
        };
        let x0 = self.x;
        let (mut k1, mut k2, mut k3, mut k4) = ([0.0; N], [0.0; N], [0.0; N], [0.0; N]);
        let add = |k: &[f64; N], s: f64| -> [f64; N] { std::array::from_fn(|j| x0[j] + s * k[j]) };
        self.eval(&x0, b0, &mut k1);
        self.eval(&add(&k1, 0.5 * h_s), &mid, &mut k2);
        self.eval(&add(&k2, 0.5 * h_s), &mid, &mut k3);
        self.eval(&add(&k3, h_s), b1, &mut k4);
        for j in 0..N {
            self.x[j] = x0[j] + h_s / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        let mut dx = [0.0; N];
        self.eval(&self.x.clone(), b1, &mut dx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::rig::{EMBEDDED_RIG, parse_rig};
    use crate::model::MountKind;
    use crate::session::{self, TerrainSource};

    /// Driving the subsystem with the full model's rear-frame motion under
    /// the mounts reproduces the full model's cab and seat accelerations:
    /// the rig sees exactly what the model says the cab sees.
    #[test]
    fn driven_by_the_full_models_frame_motion_it_reproduces_the_cab() {
        let params = parse_rig("xs120", EMBEDDED_RIG).unwrap();
        for kind in [MountKind::Rubber, MountKind::Hydraulic, MountKind::Pneumatic] {
            let (_, _, scenario) = crate::config::rig::embedded("travel").unwrap();
            let mut sim = session::build(&params, &scenario, kind, TerrainSource::Synthetic { seed: 1 }, 6.0).unwrap();
            let mut cab = CabOnRig::new(&params, kind);
            let h = scenario.dt_tick_s / f64::from(scenario.substeps);
            let mut prev = BaseMotion::default();
            let (mut err2, mut ref2) = (0.0, 0.0);
            for k in 0..6000 {
                let o = sim.step_tick().unwrap();
                let b = BaseMotion { disp_m: o.rf_mount_disp_m, vel_m_s: o.rf_mount_vel_m_s };
                let mut out = CabOutputs::default();
                for s in 0..scenario.substeps {
                    let f0 = f64::from(s) / f64::from(scenario.substeps);
                    let f1 = f64::from(s + 1) / f64::from(scenario.substeps);
                    let lerp = |a: &BaseMotion, f: f64| BaseMotion {
                        disp_m: std::array::from_fn(|i| prev.disp_m[i] + f * (a.disp_m[i] - prev.disp_m[i])),
                        vel_m_s: std::array::from_fn(|i| prev.vel_m_s[i] + f * (a.vel_m_s[i] - prev.vel_m_s[i])),
                    };
                    out = cab.step(&lerp(&b, f0), &lerp(&b, f1), h);
                }
                prev = b;
                if k > 1000 {
                    err2 += (out.floor_accel_m_s2[2] - o.floor_accel_m_s2[2]).powi(2)
                        + (out.seat_accel_m_s2 - o.seat_accel_m_s2).powi(2);
                    ref2 += o.floor_accel_m_s2[2].powi(2) + o.seat_accel_m_s2.powi(2);
                }
            }
            let rel = (err2 / ref2).sqrt();
            assert!(rel < 0.02, "{kind:?}: relative RMS error {rel}");
        }
    }
}
