//! Static equilibrium (MODEL.md §7): all accelerations, tyre-node rates and
//! soil rates zero, found by Newton's method with a finite-difference
//! Jacobian and a backtracking line search.
//!
//! Unknowns: the 11 coordinates, the 2 tyre-node depths and the 2 Adam–Kopf
//! surface deflections. Pneumatic air masses are set to `w = d` and the
//! plastic sets to `u = 0`, as §7 prescribes, so they are not unknowns.

use nalgebra::{DMatrix, DVector};

use super::adam_kopf::Phase;
use super::dof::*;
use super::dynamics::{Forces, Model};

const NY: usize = NQ + 4;

/// Why no equilibrium was found.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EquilibriumError {
    #[error("static equilibrium did not converge: relative residual {residual_rel:.3e} after {iterations} iterations")]
    NoConvergence { residual_rel: f64, iterations: usize },
    #[error("static equilibrium: singular Jacobian at iteration {0}")]
    Singular(usize),
}

/// A converged static state and how well it balances.
#[derive(Debug, Clone, PartialEq)]
pub struct Equilibrium {
    /// The full state vector at rest.
    pub state: State,
    /// Largest residual force (or moment per metre) over the total weight.
    pub residual_rel: f64,
    pub iterations: usize,
    /// Total weight `Σ m·g`, N.
    pub weight_n: f64,
    /// Element forces at rest (soil support under tyres and drum halves).
    pub forces: Forces,
}

impl Equilibrium {
    /// Total vertical support from the ground, N.
    pub fn support_n(&self) -> f64 {
        self.forces.tyre_n.iter().sum::<f64>() + self.forces.drum_soil_n.iter().sum::<f64>()
    }
}

/// Sets the pneumatic air masses to `w = d` (MODEL.md §4.3, §7).
pub fn set_air_masses_static(model: &Model, x: &mut State) {
    if model.has_air_masses() {
        for i in 0..4 {
            x[slot::W + i] = model.mount_deflection(x, i).0;
            x[slot::WD + i] = 0.0;
        }
    }
}

fn state_of(model: &Model, y: &[f64]) -> State {
    let mut x = [0.0; slot::N];
    x[..NQ].copy_from_slice(&y[..NQ]);
    x[slot::ZG] = y[NQ];
    x[slot::ZG + 1] = y[NQ + 1];
    if model.is_compaction() {
        x[slot::ZSE] = y[NQ + 2];
        x[slot::ZSE + 1] = y[NQ + 3];
    }
    set_air_masses_static(model, &mut x);
    x
}

/// Residual in force units: generalised force sums, then tyre-node and soil
/// imbalances.
fn residual(model: &Model, y: &[f64], out: &mut [f64; NY]) -> Forces {
    let x = state_of(model, y);
    let mut dx = [0.0; slot::N];
    let f = model.eval(0.0, &x, &[Phase::Load; 2], &mut dx);
    for k in 0..NQ {
        out[k] = model.mass[k] * dx[slot::QD + k];
    }
    let c_t = model.params.tyre_spring.c_n_s_m;
    for j in 0..2 {
        // ż_g = ż_h − (F_g − k_t δ)/c_t with ż_h = 0.
        out[NQ + j] = -c_t * dx[slot::ZG + j];
    }
    for j in 0..2 {
        out[NQ + 2 + j] = match &model.ground {
            super::dynamics::Ground::AdamKopf(k) => k.c_se_n_s_m * dx[slot::ZSE + j],
            // Unused in travel: pin z_se at zero.
            super::dynamics::Ground::Bekker(_) => 1e6 * y[NQ + 2 + j],
        };
    }
    f
}

/// A physically ordered first guess: drum and tyres a few centimetres into
/// the soil, each body above sagging by its own spring's share of the load.
fn initial_guess(model: &Model) -> [f64; NY] {
    let p = &model.params;
    let g = p.g_m_s2;
    let b = &p.bodies;
    let mut y = [0.0; NY];
    y[Z_D] = 0.035;
    y[Z_FF] = y[Z_D] + (b.m_ff_kg + 0.5 * b.m_rf_kg) * g / (2.0 * p.drum_mount.k_n_m);
    let tyre_load = 0.25 * (b.m_rf_kg + b.m_c_kg + b.m_s_kg) * g;
    y[NQ] = 0.012;
    y[NQ + 1] = 0.012;
    y[Z_RF] = 0.012 + tyre_load / p.tyre_spring.k_n_m;
    y[Z_C] = y[Z_RF] + (b.m_c_kg + b.m_s_kg) * g / (2.0 * (p.cab_mount_front.k_r_n_m + p.cab_mount_rear.k_r_n_m));
    y[Z_S] = y[Z_C] + b.m_s_kg * g / p.seat.k_n_m;
    if model.is_compaction() {
        y[Z_D] = 0.004;
        y[NQ + 2] = 0.002;
        y[NQ + 3] = 0.002;
    }
    y
}

fn norm(r: &[f64; NY], weight: f64) -> f64 {
    r.iter().fold(0.0f64, |m, v| m.max(v.abs())) / weight
}

/// Solves for the static equilibrium of `model`.
pub fn solve(model: &Model) -> Result<Equilibrium, EquilibriumError> {
    let weight_n = model.params.total_mass_kg() * model.params.g_m_s2;
    let mut y = initial_guess(model);
    let mut r = [0.0; NY];
    residual(model, &y, &mut r);
    let mut res = norm(&r, weight_n);
    let max_iter = 100;
    for it in 0..max_iter {
        if res < 1e-9 {
            return finish(model, &y, it, weight_n);
        }
        let mut jac = DMatrix::<f64>::zeros(NY, NY);
        let (mut rp, mut rm) = ([0.0; NY], [0.0; NY]);
        for c in 0..NY {
            let h = 1e-7;
            let mut yp = y;
            let mut ym = y;
            yp[c] += h;
            ym[c] -= h;
            residual(model, &yp, &mut rp);
            residual(model, &ym, &mut rm);
            for k in 0..NY {
                jac[(k, c)] = (rp[k] - rm[k]) / (2.0 * h);
            }
        }
        let rhs = -DVector::from_row_slice(&r);
        let step = jac.lu().solve(&rhs).ok_or(EquilibriumError::Singular(it))?;
        // Backtracking: never accept a step that raises the residual.
        let mut alpha = 1.0;
        let mut accepted = false;
        for _ in 0..30 {
            let mut yt = y;
            for k in 0..NY {
                yt[k] += alpha * step[k];
            }
            let mut rt = [0.0; NY];
            residual(model, &yt, &mut rt);
            let nt = norm(&rt, weight_n);
            if nt < res {
                y = yt;
                r = rt;
                res = nt;
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    if res < 1e-6 {
        return finish(model, &y, max_iter, weight_n);
    }
    Err(EquilibriumError::NoConvergence { residual_rel: res, iterations: max_iter })
}

fn finish(model: &Model, y: &[f64; NY], iterations: usize, weight_n: f64) -> Result<Equilibrium, EquilibriumError> {
    let mut r = [0.0; NY];
    let forces = residual(model, y, &mut r);
    Ok(Equilibrium { state: state_of(model, y), residual_rel: norm(&r, weight_n), iterations, weight_n, forces })
}

/// Depth of tyre node `j` that balances the tyre spring against the soil for
/// hub depth `z_h`, at rest on unramped (t = 0) terrain. Used by the modal
/// condensation.
pub fn tyre_node_static(model: &Model, j: usize, z_h: f64, guess: f64) -> f64 {
    let k_t = model.params.tyre_spring.k_n_m;
    let rho = |zg: f64| model.tyre_soil_force(0.0, j, zg, z_h - zg) - k_t * (z_h - zg);
    let mut zg = guess;
    for _ in 0..60 {
        let h = 1e-8;
        let r = rho(zg);
        let d = (rho(zg + h) - rho(zg - h)) / (2.0 * h);
        if d == 0.0 {
            break;
        }
        let step = r / d;
        zg -= step;
        if step.abs() < 1e-14 {
            break;
        }
    }
    zg
}
