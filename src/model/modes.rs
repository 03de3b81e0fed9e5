//! Modal analysis about the static equilibrium (MODEL.md §12).
//!
//! Internal nodes are condensed quasi-statically (tyre nodes balance
//! `k_t·δ = F_g`, pneumatic `w = d`, Adam–Kopf on its loading branch is
//! `k_sp` in series with `k_se`); the stiffness comes from central
//! differences, is symmetrised, and `K·v = λ·M·v` is solved.

use nalgebra::{DMatrix, SymmetricEigen};

use super::adam_kopf::Phase;
use super::dof::*;
use super::dynamics::{Ground, Model};
use super::equilibrium::{self, Equilibrium};

/// Undamped modes, ascending in frequency.
#[derive(Debug, Clone, PartialEq)]
pub struct Modes {
    pub frequencies_hz: Vec<f64>,
    /// Per mode, DOFs whose modal kinetic-energy share is at least
    /// [`DOMINANT_SHARE`], largest first (always at least one).
    pub dominant: Vec<Vec<(&'static str, f64)>>,
    /// Full kinetic-energy shares per mode, MODEL.md §0 DOF order.
    pub energy_share: Vec<[f64; NQ]>,
    /// Largest asymmetry `|K − Kᵀ|/|K|` before symmetrisation.
    pub asymmetry: f64,
}

/// Threshold for listing a DOF as dominant in a mode.
pub const DOMINANT_SHARE: f64 = 0.05;

/// Generalised forces with internal nodes condensed, at coordinates `q`.
fn condensed_forces(model: &Model, eq: &Equilibrium, q: &[f64; NQ]) -> [f64; NQ] {
    let mut x = eq.state;
    x[..NQ].copy_from_slice(q);
    for v in &mut x[slot::QD..slot::QD + NQ] {
        *v = 0.0;
    }
    for j in 0..2 {
        let zh = model.hub(&x, j).0;
        x[slot::ZG + j] = equilibrium::tyre_node_static(model, j, zh, eq.state[slot::ZG + j]);
    }
    if let Ground::AdamKopf(k) = &model.ground {
        for j in 0..2 {
            // Series springs: k_sp (Z − z_se) = k_se z_se, with u = 0.
            let pen = model.drum_half_state(0.0, &x, j).pen_m;
            x[slot::ZSE + j] = k.k_sp_n_m * pen / (k.k_sp_n_m + k.k_se_n_m);
            x[slot::U + j] = 0.0;
        }
    }
    equilibrium::set_air_masses_static(model, &mut x);
    let mut dx = [0.0; slot::N];
    model.eval(0.0, &x, &[Phase::Load; 2], &mut dx);
    let mut g = [0.0; NQ];
    for k in 0..NQ {
        g[k] = model.mass[k] * dx[slot::QD + k];
    }
    g
}

/// Linearises `model` about `eq` and solves the undamped eigenproblem.
pub fn analyze(model: &Model, eq: &Equilibrium) -> Modes {
    let mut q0 = [0.0; NQ];
    q0.copy_from_slice(&eq.state[..NQ]);
    let h = 1e-6;
    let mut k = DMatrix::<f64>::zeros(NQ, NQ);
    for c in 0..NQ {
        let (mut qp, mut qm) = (q0, q0);
        qp[c] += h;
        qm[c] -= h;
        let gp = condensed_forces(model, eq, &qp);
        let gm = condensed_forces(model, eq, &qm);
        for r in 0..NQ {
            k[(r, c)] = -(gp[r] - gm[r]) / (2.0 * h);
        }
    }
    let asym = (&k - k.transpose()).abs().max() / k.abs().max();
    let ks = (&k + k.transpose()) * 0.5;
    let inv_sqrt_m: Vec<f64> = model.mass.iter().map(|m| 1.0 / m.sqrt()).collect();
    let a = DMatrix::from_fn(NQ, NQ, |r, c| ks[(r, c)] * inv_sqrt_m[r] * inv_sqrt_m[c]);
    let eig = SymmetricEigen::new(a);
    let mut order: Vec<usize> = (0..NQ).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));

    let mut frequencies_hz = Vec::with_capacity(NQ);
    let mut dominant = Vec::with_capacity(NQ);
    let mut energy_share = Vec::with_capacity(NQ);
    for &m in &order {
        let lambda = eig.eigenvalues[m];
        frequencies_hz.push(lambda.max(0.0).sqrt() / (2.0 * std::f64::consts::PI));
        // φ = M^{1/2} v, so the kinetic-energy share of DOF k is φ_k² / |φ|².
        let phi = eig.eigenvectors.column(m);
        let total: f64 = phi.iter().map(|v| v * v).sum();
        let mut share = [0.0; NQ];
        for k in 0..NQ {
            share[k] = phi[k] * phi[k] / total;
        }
        let mut ranked: Vec<(&'static str, f64)> = (0..NQ).map(|k| (DOF_NAMES[k], share[k])).collect();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
        let keep = ranked.iter().filter(|(_, s)| *s >= DOMINANT_SHARE).count().max(1);
        ranked.truncate(keep);
        dominant.push(ranked);
        energy_share.push(share);
    }
    Modes { frequencies_hz, dominant, energy_share, asymmetry: asym }
}
