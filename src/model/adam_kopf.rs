//! Adam–Kopf elastoplastic drum–soil contact, one element per drum half
//! (MODEL.md §4.8): plastic spring `k_sp` in series with `k_se ∥ c_se`,
//! with LOAD / UNLOAD / HOP phases and a relaxing plastic set `u`.
//!
//! Pure and real-time safe. The phase is held fixed during an RK4 step and
//! switched by [`transition`] after it, as MODEL.md §7 prescribes.

use super::params::ElastoplasticSoil;

/// Contact phase of one drum half.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub enum Phase {
    /// Loading: plastic and elastic deformation, drum moving down.
    #[default]
    Load,
    /// Unloading: `k_sp` rigid, the surface follows the drum up.
    Unload,
    /// Drum hop: contact lost, the surface recovers elastically.
    Hop,
}

impl Phase {
    /// Numeric code used in CSV output: 0 LOAD, 1 UNLOAD, 2 HOP.
    pub fn code(self) -> u8 {
        match self {
            Phase::Load => 0,
            Phase::Unload => 1,
            Phase::Hop => 2,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Phase::Load => "LOAD",
            Phase::Unload => "UNLOAD",
            Phase::Hop => "HOP",
        }
    }
}

/// Per-half element constants: half of Table 6 each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfSoil {
    pub k_sp_n_m: f64,
    pub k_se_n_m: f64,
    pub c_se_n_s_m: f64,
    /// Plastic-set relaxation time `τ_p = L_c / v0`, s.
    pub tau_p_s: f64,
}

impl HalfSoil {
    pub fn new(soil: &ElastoplasticSoil, speed_m_s: f64) -> Self {
        Self {
            k_sp_n_m: 0.5 * soil.k_sp_n_m,
            k_se_n_m: 0.5 * soil.k_se_n_m,
            c_se_n_s_m: 0.5 * soil.c_se_n_s_m,
            tau_p_s: soil.renewal_length_m / speed_m_s,
        }
    }
}

/// Inputs of one half at one instant.
#[derive(Debug, Clone, Copy)]
pub struct HalfState {
    /// Drum-half penetration `Z_j + q_j` (positive down into the soil), m.
    pub pen_m: f64,
    /// Its rate `v = Ż_j + q̇_j`, m/s.
    pub v_m_s: f64,
    /// Surface deflection `z_se`, m.
    pub z_se_m: f64,
    /// Plastic set `u`, m.
    pub u_m: f64,
}

/// Force and state rates of one half.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfRates {
    /// Soil force on the drum half, N (positive supporting).
    pub force_n: f64,
    /// `ż_se`, m/s.
    pub z_se_rate: f64,
    /// `u̇`, m/s.
    pub u_rate: f64,
}

/// Force and rates in `phase` (the table of MODEL.md §4.8).
#[inline]
pub fn rates(k: &HalfSoil, phase: Phase, s: &HalfState) -> HalfRates {
    let u_rate = -s.u_m / k.tau_p_s;
    let comp = s.pen_m - s.u_m - s.z_se_m;
    let (force_n, z_se_rate) = match phase {
        Phase::Load => {
            let f = k.k_sp_n_m * comp.max(0.0);
            (f, (f - k.k_se_n_m * s.z_se_m) / k.c_se_n_s_m)
        }
        Phase::Unload => {
            let zr = s.v_m_s - u_rate;
            ((k.k_se_n_m * s.z_se_m + k.c_se_n_s_m * zr).max(0.0), zr)
        }
        Phase::Hop => (0.0, -k.k_se_n_m * s.z_se_m / k.c_se_n_s_m),
    };
    HalfRates { force_n, z_se_rate, u_rate }
}

/// The phase switch after a step; may reset the plastic set `u` so that the
/// force stays continuous. Returns the new phase.
#[inline]
pub fn transition(k: &HalfSoil, phase: Phase, s: &HalfState, u_m: &mut f64) -> Phase {
    let comp = s.pen_m - s.u_m - s.z_se_m;
    match phase {
        Phase::Load if comp <= 0.0 => Phase::Hop,
        Phase::Load if s.v_m_s < 0.0 => {
            *u_m = s.pen_m - s.z_se_m;
            Phase::Unload
        }
        Phase::Unload => {
            let f_kv = k.k_se_n_m * s.z_se_m + k.c_se_n_s_m * (s.v_m_s + s.u_m / k.tau_p_s);
            if f_kv <= 0.0 {
                Phase::Hop
            } else if s.v_m_s > 0.0 {
                *u_m = s.pen_m - s.z_se_m - f_kv / k.k_sp_n_m;
                Phase::Load
            } else {
                Phase::Unload
            }
        }
        Phase::Hop if comp >= 0.0 => Phase::Load,
        p => p,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn soil() -> HalfSoil {
        HalfSoil::new(
            &ElastoplasticSoil { k_sp_n_m: 283e6, k_se_n_m: 42.3e6, c_se_n_s_m: 37.1e3, renewal_length_m: 0.12 },
            0.83,
        )
    }

    #[test]
    fn load_to_unload_keeps_force_and_makes_set_permanent() {
        let k = soil();
        let s = HalfState { pen_m: 0.004, v_m_s: -0.01, z_se_m: 0.0015, u_m: 0.0 };
        let mut u = s.u_m;
        assert_eq!(transition(&k, Phase::Load, &s, &mut u), Phase::Unload);
        assert!((u - 0.0025).abs() < 1e-15);
        // In UNLOAD the compression of k_sp is zero and stays so.
        let after = HalfState { u_m: u, ..s };
        assert!((after.pen_m - after.u_m - after.z_se_m).abs() < 1e-15);
    }

    #[test]
    fn unload_to_load_is_force_continuous() {
        let k = soil();
        let s = HalfState { pen_m: 0.003, v_m_s: 0.02, z_se_m: 0.001, u_m: 0.0018 };
        let before = rates(&k, Phase::Unload, &s).force_n;
        let mut u = s.u_m;
        assert_eq!(transition(&k, Phase::Unload, &s, &mut u), Phase::Load);
        let after = rates(&k, Phase::Load, &HalfState { u_m: u, ..s }).force_n;
        assert!(before > 0.0);
        assert!((before - after).abs() < 1e-9 * before, "{before} vs {after}");
    }

    #[test]
    fn loss_and_regain_of_contact() {
        let k = soil();
        let mut u = 0.0;
        let off = HalfState { pen_m: 0.0, v_m_s: -0.1, z_se_m: 0.001, u_m: 0.0 };
        assert_eq!(transition(&k, Phase::Load, &off, &mut u), Phase::Hop);
        assert_eq!(rates(&k, Phase::Hop, &off).force_n, 0.0);
        assert!(rates(&k, Phase::Hop, &off).z_se_rate < 0.0, "surface recovers elastically");
        let back = HalfState { pen_m: 0.0011, v_m_s: 0.1, z_se_m: 0.001, u_m: 0.0 };
        assert_eq!(transition(&k, Phase::Hop, &back, &mut u), Phase::Load);
        let f = rates(&k, Phase::Load, &back).force_n;
        assert!((f - k.k_sp_n_m * 0.0001).abs() < 1e-6 * f, "contact restarts from the compression only: {f}");
        // Unloading fast enough that the Kelvin–Voigt force would pull: hop.
        let pull = HalfState { pen_m: 0.002, v_m_s: -2.0, z_se_m: 0.001, u_m: 0.001 };
        assert_eq!(transition(&k, Phase::Unload, &pull, &mut u), Phase::Hop);
    }
}
