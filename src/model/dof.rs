//! Degrees of freedom and the layout of the state vector (MODEL.md §0, §5).

/// Number of generalised coordinates.
pub const NQ: usize = 11;

/// Generalised coordinate indices, MODEL.md §0 order.
pub const Z_S: usize = 0;
pub const Z_C: usize = 1;
pub const PHI_C: usize = 2;
pub const THETA_C: usize = 3;
pub const Z_RF: usize = 4;
pub const PHI_RF: usize = 5;
pub const THETA_RF: usize = 6;
pub const Z_FF: usize = 7;
pub const THETA_FF: usize = 8;
pub const Z_D: usize = 9;
pub const THETA_D: usize = 10;

/// DOF names as MODEL.md §0 writes them (ASCII spelling of the Greek letters).
pub const DOF_NAMES: [&str; NQ] =
    ["z_s", "z_c", "phi_c", "theta_c", "z_rf", "phi_rf", "theta_rf", "z_ff", "theta_ff", "z_d", "theta_d"];

/// Heave coordinates carry gravity; rotations do not (MODEL.md §5).
pub const IS_HEAVE: [bool; NQ] = [true, true, false, false, true, false, false, true, false, true, false];

/// State slots. The layout is fixed so that every scenario and mount type
/// shares one step function without allocation; slots a configuration does
/// not use stay at zero with zero derivative.
pub mod slot {
    /// Positions `q`, 0..11.
    pub const Q: usize = 0;
    /// Velocities `q̇`, 11..22.
    pub const QD: usize = 11;
    /// Pneumatic air-mass displacements `w`, 22..26.
    pub const W: usize = 22;
    /// Pneumatic air-mass velocities `ẇ`, 26..30.
    pub const WD: usize = 26;
    /// Tyre contact-node depths `z_g`, 30..32.
    pub const ZG: usize = 30;
    /// Adam–Kopf surface deflections `z_se`, 32..34.
    pub const ZSE: usize = 32;
    /// Adam–Kopf plastic sets `u`, 34..36.
    pub const U: usize = 34;
    /// Total length.
    pub const N: usize = 36;
}

/// The continuous state `[q, q̇, w, ẇ, z_g, z_se, u]`.
pub type State = [f64; slot::N];

/// Human-readable name of a state slot, for fault reports.
pub fn slot_name(i: usize) -> String {
    use slot::*;
    match i {
        i if i < QD => DOF_NAMES[i].to_string(),
        i if i < W => format!("d/dt {}", DOF_NAMES[i - QD]),
        i if i < WD => format!("w{}", i - W + 1),
        i if i < ZG => format!("d/dt w{}", i - WD + 1),
        i if i < ZSE => format!("z_g{}", i - ZG + 1),
        i if i < U => format!("z_se{}", i - ZSE + 1),
        i if i < N => format!("u{}", i - U + 1),
        _ => format!("slot {i}"),
    }
}
