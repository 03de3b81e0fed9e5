//! Machine parameters in SI units, as read from `rig/*.toml`.
//!
//! Plain data only: this module neither reads files nor holds defaults.
//! Every value's source (paper table or MODEL.md decision) is stated in the
//! rig file next to it and repeated in the field docs.

/// Rigid-body masses and inertias (paper Table 2, MODEL.md §1).
#[derive(Debug, Clone, PartialEq)]
pub struct Bodies {
    /// Seat mass, kg (Table 2: 85).
    pub m_s_kg: f64,
    /// Cab mass, kg (Table 2: 891).
    pub m_c_kg: f64,
    /// Front frame mass, kg (Table 2: 2822).
    pub m_ff_kg: f64,
    /// Rear frame (with engine) mass, kg (Table 2: 4464).
    pub m_rf_kg: f64,
    /// Drum mass, kg (Table 2: 4378).
    pub m_d_kg: f64,
    /// Cab roll inertia, kg·m² (Table 2: 560).
    pub i_cx_kg_m2: f64,
    /// Cab pitch inertia, kg·m² (Table 2: 523).
    pub i_cy_kg_m2: f64,
    /// Rear frame roll inertia, kg·m² (Table 2: 3.1e3).
    pub i_rfx_kg_m2: f64,
    /// Rear frame pitch inertia, kg·m² (Table 2: 1.2e4).
    pub i_rfy_kg_m2: f64,
    /// Front frame roll inertia, kg·m² (Table 2: 1.9e3).
    pub i_ffx_kg_m2: f64,
    /// Drum roll inertia, kg·m² (Table 2: 3.0e3).
    pub i_dx_kg_m2: f64,
}

/// Lengths of Table 2 plus the MODEL.md §1 decisions, m.
#[derive(Debug, Clone, PartialEq)]
pub struct Lengths {
    /// Seat lateral offset on the cab (Table 2: 0.55).
    pub b1_m: f64,
    /// Cab mount half-track, side 1 (Table 2: 0.70).
    pub b2_m: f64,
    /// Cab mount half-track, side 2 (Table 2: 0.68).
    pub b3_m: f64,
    /// Drum mount half-track, side 1 (Table 2: 0.945).
    pub b4_m: f64,
    /// Drum mount half-track, side 2 (Table 2: 0.945).
    pub b5_m: f64,
    /// Tyre half-track, side 1 (MODEL.md §1 decision: 0.945).
    pub b6_m: f64,
    /// Tyre half-track, side 2 (MODEL.md §1 decision: 0.945).
    pub b7_m: f64,
    /// Seat longitudinal offset on the cab (Table 2: 0.383).
    pub l1_m: f64,
    /// Cab front mounts ahead of the cab CG (Table 2: 0.10).
    pub l2_m: f64,
    /// Cab rear mounts behind the cab CG (Table 2: 0.524).
    pub l3_m: f64,
    /// Rear cab mounts ahead of the rear-frame CG (Table 2: 0.136).
    pub l4_m: f64,
    /// Front cab mounts ahead of the rear-frame CG (Table 2: 0.76).
    pub l5_m: f64,
    /// Rear-frame CG to front-end axis, first part (Table 2: 0.90).
    pub l6_m: f64,
    /// Rear-frame CG to rear axle (Table 2: 0.60).
    pub l7_m: f64,
    /// Rear-frame CG to front-end axis, second part (Table 2: 1.50).
    pub l8_m: f64,
}

/// A linear spring-damper pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpringDamper {
    /// Stiffness, N/m.
    pub k_n_m: f64,
    /// Viscous damping, N·s/m.
    pub c_n_s_m: f64,
}

/// Wheel or drum geometry and slip for the Bekker contact (MODEL.md §1 decisions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Roll {
    /// Radius, m.
    pub radius_m: f64,
    /// Contact width, m.
    pub width_m: f64,
    /// Slip ratio, dimensionless.
    pub slip: f64,
}

/// One cab mount row (paper Table 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CabMount {
    /// Rubber stiffness `k_r`, N/m.
    pub k_r_n_m: f64,
    /// Rubber damping `c_r`, N·s/m.
    pub c_r_n_s_m: f64,
    /// Hydraulic quadratic damping `c_f`, N·s²/m².
    pub c_f_n_s2_m2: f64,
    /// Pneumatic static stiffness `k_e`, N/m.
    pub k_e_n_m: f64,
    /// Pneumatic viscous stiffness `k_v`, N/m.
    pub k_v_n_m: f64,
    /// Pneumatic air mass `M`, kg.
    pub air_mass_kg: f64,
    /// Pneumatic quadratic damper `c_β` (β = 2, MODEL.md §4.3), N·s²/m².
    pub c_beta_n_s2_m2: f64,
}

/// A Bekker–Wong soil (paper Table 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BekkerSoil {
    /// Sinkage exponent `n`.
    pub n: f64,
    /// Cohesive modulus `k_c`, N/m^(n+1).
    pub k_c: f64,
    /// Frictional modulus `k_φ`, N/m^(n+2).
    pub k_phi: f64,
    /// Cohesion `c`, Pa.
    pub cohesion_pa: f64,
    /// Internal friction angle `φ`, rad.
    pub friction_angle_rad: f64,
    /// Shear deformation modulus `K`, m (MODEL.md §1 decision: 0.025).
    pub shear_modulus_m: f64,
}

/// The Adam–Kopf elastoplastic soil (paper Table 6), whole-drum values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElastoplasticSoil {
    /// Plastic stiffness `k_sp`, N/m.
    pub k_sp_n_m: f64,
    /// Elastic stiffness `k_se`, N/m.
    pub k_se_n_m: f64,
    /// Elastic damping `c_se`, N·s/m.
    pub c_se_n_s_m: f64,
    /// Plastic-set renewal length `L_c`, m (MODEL.md §1 decision: 0.12).
    pub renewal_length_m: f64,
}

/// The drum exciter setting (paper Table 2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exciter {
    /// Exciter frequency, Hz.
    pub frequency_hz: f64,
    /// Force amplitude `F0`, N.
    pub amplitude_n: f64,
}

/// Everything a rig file describes.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Gravity, m/s² (MODEL.md §0: 9.81).
    pub g_m_s2: f64,
    pub bodies: Bodies,
    pub lengths: Lengths,
    /// Seat suspension `k_s, c_s` (Table 2).
    pub seat: SpringDamper,
    /// Each drum mount `k_d, c_d` (Table 2).
    pub drum_mount: SpringDamper,
    /// Each tyre `k_t, c_t` (Table 2).
    pub tyre_spring: SpringDamper,
    /// Articulation `k_a, c_a` (MODEL.md §1/§4.4 decision).
    pub articulation: SpringDamper,
    /// Tyre geometry and slip.
    pub tyre: Roll,
    /// Drum geometry and slip.
    pub drum: Roll,
    /// Cab mounts 1 and 2.
    pub cab_mount_front: CabMount,
    /// Cab mounts 3 and 4.
    pub cab_mount_rear: CabMount,
    /// Named Bekker soils.
    pub bekker_soils: Vec<(String, BekkerSoil)>,
    /// Named elastoplastic soils.
    pub elastoplastic_soils: Vec<(String, ElastoplasticSoil)>,
    /// Named exciter settings.
    pub exciters: Vec<(String, Exciter)>,
}

impl Params {
    /// Wheelbase from drum centre to rear axle, `l6 + l8 + l7`, m (MODEL.md §1: 3.0).
    pub fn wheelbase_m(&self) -> f64 {
        self.lengths.l6_m + self.lengths.l8_m + self.lengths.l7_m
    }

    /// Total machine mass, kg.
    pub fn total_mass_kg(&self) -> f64 {
        let b = &self.bodies;
        b.m_s_kg + b.m_c_kg + b.m_ff_kg + b.m_rf_kg + b.m_d_kg
    }
}

/// The cab-mount type under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MountKind {
    /// Linear rubber, eq. (5).
    Rubber,
    /// Rubber plus quadratic fluid damping, eq. (12).
    Hydraulic,
    /// GENSYS air spring with air-mass state, eq. (14)–(18).
    Pneumatic,
}

impl MountKind {
    pub const ALL: [MountKind; 3] = [MountKind::Rubber, MountKind::Hydraulic, MountKind::Pneumatic];

    pub fn name(self) -> &'static str {
        match self {
            MountKind::Rubber => "rubber",
            MountKind::Hydraulic => "hydraulic",
            MountKind::Pneumatic => "pneumatic",
        }
    }
}

/// How the drum meets the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DrumGround {
    /// Bekker soft soil, MODEL.md §4.7 (travel).
    Bekker(BekkerSoil),
    /// Adam–Kopf elastoplastic soil, MODEL.md §4.8 (compaction).
    AdamKopf(ElastoplasticSoil),
}

/// Spectrum of a synthetic two-track terrain (MODEL.md §6).
#[derive(Debug, Clone, PartialEq)]
pub struct TerrainSpec {
    /// Slope `w0` of `S(Ω) = S0·(Ω/Ω0)^(−w0)`.
    pub w0: f64,
    /// `S0 = S(Ω0)`, m³, already multiplied by the roughness scale.
    pub s0_m3: f64,
    /// Reference spatial frequency `Ω0`, rad/m (1/(2π)).
    pub omega0_rad_m: f64,
    /// Profile period `L`, m (84).
    pub length_m: f64,
    /// Number of harmonics `N` (1000).
    pub harmonics: usize,
    /// Tabulation grid, m (0.002).
    pub grid_m: f64,
    /// Cross-track coherence constant in `ρ = exp(−a·Ω/π)` (1.89).
    pub coherence_a: f64,
}

/// One operating case (MODEL.md §11).
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    /// Forward speed `v0`, m/s.
    pub speed_m_s: f64,
    /// Default run length, s.
    pub duration_s: f64,
    /// Start of the analysed window, s (MODEL.md §7: 5).
    pub analysis_skip_s: f64,
    /// RK4 substeps per 1 ms tick (MODEL.md §7: ≥ 4 in compaction).
    pub substeps: u32,
    /// Control tick, s (1e-3).
    pub dt_tick_s: f64,
    /// Drum distance along the terrain at t = 0, m (MODEL.md §6: 10).
    pub s_offset_m: f64,
    /// Length of the cosine start-up ramp, s (MODEL.md §7: 2).
    pub ramp_s: f64,
    pub drum_ground: DrumGround,
    pub tyre_soil: BekkerSoil,
    pub terrain: TerrainSpec,
    pub exciter: Option<Exciter>,
    /// The soil kernel's arithmetic (`numerics = "fused"`, the default, or
    /// `"msun"`, libm's bits, as recordings made before `fused` existed).
    pub numerics: super::fastmath::NumericsKind,
}
