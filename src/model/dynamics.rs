//! The right-hand side of the 11-DOF ride model (MODEL.md §2–§5).
//!
//! [`Model::eval`] maps (t, state, soil phases) to the state derivative and
//! the element forces. It is pure, allocation-free and real-time safe; the
//! only heap data it reads is the terrain table built at construction.

use std::f64::consts::PI;

use super::adam_kopf::{self, HalfSoil, HalfState, Phase};
use super::bekker::{self, Gl12};
use super::dof::*;
use super::fastmath::{Fused, Msun, Numerics, NumericsKind};
use super::params::*;
use super::terrain::Terrain;

/// How the drum meets the ground, with per-half constants resolved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ground {
    Bekker(BekkerSoil),
    AdamKopf(HalfSoil),
}

/// The ramped terrain ahead of a contact at distance `s_m`: one track
/// (`track`, a tyre) or both blended with track 2's weight (a drum half).
struct TerrainSurface<'a> {
    terrain: &'a Terrain,
    s_m: f64,
    ramp: f64,
    track2_weight: Option<f64>,
    track: usize,
    /// Whether the CPU has AVX2, for the vector node lookups.
    avx2: bool,
}

impl TerrainSurface<'_> {
    #[inline(always)]
    fn of(&self, q: [f64; 2]) -> f64 {
        match self.track2_weight {
            Some(w2) => self.ramp * (q[0] + w2 * (q[1] - q[0])),
            None => self.ramp * q[self.track],
        }
    }
}

impl bekker::Surface for TerrainSurface<'_> {
    #[inline(always)]
    fn at(&mut self, x: f64) -> f64 {
        self.of(self.terrain.elevation(self.s_m + x))
    }

    #[inline(always)]
    fn at_nodes(&mut self, x: &[f64; bekker::NODES], out: &mut [f64; bekker::NODES]) {
        let s = x.map(|x| self.s_m + x);
        let mut q = [[0.0; bekker::NODES]; 2];
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            use super::terrain::{BOTH_TRACKS, TRACK_1, TRACK_2};
            // SAFETY: `avx2` is `Gl12`'s CPU test.
            unsafe {
                match (self.track2_weight, self.track) {
                    (Some(_), _) => self.terrain.elevations_avx2::<_, BOTH_TRACKS>(&s, &mut q),
                    (None, 0) => self.terrain.elevations_avx2::<_, TRACK_1>(&s, &mut q),
                    (None, _) => self.terrain.elevations_avx2::<_, TRACK_2>(&s, &mut q),
                }
            };
        } else {
            self.terrain.elevations_out_of_line(&s, &mut q);
        }
        #[cfg(not(target_arch = "x86_64"))]
        self.terrain.elevations(&s, &mut q);
        // `of` per node, its `match` and track index hoisted out of the
        // loop (a per-node branch and indexed load had kept it scalar).
        match self.track2_weight {
            Some(w2) => {
                for k in 0..bekker::NODES {
                    out[k] = self.ramp * (q[0][k] + w2 * (q[1][k] - q[0][k]));
                }
            }
            // One loop per track: a reference picked at run time had become
            // a conditional move of every node's address.
            None if self.track == 0 => {
                for k in 0..bekker::NODES {
                    out[k] = self.ramp * q[0][k];
                }
            }
            None => {
                for k in 0..bekker::NODES {
                    out[k] = self.ramp * q[1][k];
                }
            }
        }
    }
}

/// Attachment geometry in body coordinates (MODEL.md §2), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Seat on the cab `(x, y)`.
    pub seat_xy_m: [f64; 2],
    /// Cab mounts on the cab, `x_c`.
    pub mount_x_cab_m: [f64; 4],
    /// Cab mounts on the rear frame, `x_r`.
    pub mount_x_frame_m: [f64; 4],
    /// Cab mount lateral positions `y` (same on cab and frame).
    pub mount_y_m: [f64; 4],
    /// Articulation on the rear frame, `x_a = −(l6 + l8)`.
    pub articulation_x_m: f64,
    /// Rear tyres on the rear frame, `x_t = +l7`.
    pub tyre_x_m: f64,
    /// Rear tyre lateral positions `(−b6, +b7)`.
    pub tyre_y_m: [f64; 2],
    /// Drum mounts `(−b4, +b5)`.
    pub drum_mount_y_m: [f64; 2],
    /// Drum-half contact centres `(−B_d/4, +B_d/4)`.
    pub drum_half_y_m: [f64; 2],
}

impl Geometry {
    /// The four cab-floor sensors at the mount points (MODEL.md §2, §9), in
    /// cab coordinates: where the floor accelerations are taken and measured.
    /// `[x, y]` per sensor, m; `analysis::kinematics::sensors_at` makes
    /// them a sensor layout (the model does not depend on the analysis).
    pub fn floor_sensor_xy_m(&self) -> [[f64; 2]; 4] {
        std::array::from_fn(|i| [self.mount_x_cab_m[i], self.mount_y_m[i]])
    }

    pub fn new(p: &Params) -> Self {
        let l = &p.lengths;
        let y = [-l.b2_m, l.b3_m, -l.b2_m, l.b3_m];
        let q = 0.25 * p.drum.width_m;
        Self {
            seat_xy_m: [l.l1_m, l.b1_m],
            mount_x_cab_m: [-l.l2_m, -l.l2_m, l.l3_m, l.l3_m],
            mount_x_frame_m: [-l.l5_m, -l.l5_m, -l.l4_m, -l.l4_m],
            mount_y_m: y,
            articulation_x_m: -(l.l6_m + l.l8_m),
            tyre_x_m: l.l7_m,
            tyre_y_m: [-l.b6_m, l.b7_m],
            drum_mount_y_m: [-l.b4_m, l.b5_m],
            drum_half_y_m: [-q, q],
        }
    }
}

/// Element forces at one evaluation, all positive in compression, N.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Forces {
    pub seat_n: f64,
    pub cab_mount_n: [f64; 4],
    pub articulation_n: f64,
    pub drum_mount_n: [f64; 2],
    /// Soil force under each rear tyre (= force on the rear frame).
    pub tyre_n: [f64; 2],
    /// Soil force under each drum half.
    pub drum_soil_n: [f64; 2],
    /// Exciter force on the drum, positive down.
    pub exciter_n: f64,
    /// Start-up ramp value `r(t)`.
    pub ramp: f64,
    /// Drum-half penetration `Z_j + q_j` and its rate (used by the phase switch).
    pub drum_pen_m: [f64; 2],
    pub drum_pen_rate_m_s: [f64; 2],
}

/// The model's inputs at one instant that do not depend on the state: the
/// start-up ramp, the exciter's sine and, on Adam–Kopf ground, the terrain
/// under the drum halves. RK4's two mid stages share an instant, and its
/// last stage shares one with the phase switch and mostly with the next
/// substep's first, so the stepper computes each instant's once
/// ([`Model::at_time`]); the values are those that `eval` computed inline
/// at each stage, bit for bit. The soil kernel still takes `t_s` and
/// computes its own ramp and distances: handed these, it compiled to about
/// 70 instructions a travel tick more.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeInputs {
    pub t_s: f64,
    /// Ramp `r(t)` (MODEL.md §7).
    pub ramp: f64,
    /// `sin(2π f t)` of the exciter; 0 without one.
    pub exciter_sin: f64,
    /// Terrain height (m) and its rate (m/s) under each drum half, ramp
    /// applied; zeros on Bekker ground, where the kernel reads the terrain
    /// at its nodes instead.
    pub drum_terrain: [(f64, f64); 2],
}

/// The assembled model: parameters, geometry, ground, terrain and exciter.
#[derive(Debug, Clone)]
pub struct Model {
    pub params: Params,
    pub mount: MountKind,
    pub geometry: Geometry,
    /// Generalised masses, MODEL.md §0 order.
    pub mass: [f64; NQ],
    pub ground: Ground,
    pub tyre_soil: BekkerSoil,
    pub terrain: Terrain,
    pub exciter: Option<Exciter>,
    pub speed_m_s: f64,
    pub s_offset_m: f64,
    pub ramp_s: f64,
    mounts: [CabMount; 4],
    /// Weight of track 2 when interpolating the terrain at each drum half.
    half_track2_weight: [f64; 2],
    gl: Gl12,
    /// The soil kernel's arithmetic, fixed for the model's life.
    numerics: NumericsKind,
    /// `tan φ` of the tyre's and the drum's Bekker soil, once.
    tan_phi: TanPhi,
}

#[derive(Debug, Clone, Copy)]
struct TanPhi {
    tyre: f64,
    drum: f64,
}

impl Model {
    pub fn new(params: Params, scenario: &Scenario, mount: MountKind, terrain: Terrain) -> Self {
        let geometry = Geometry::new(&params);
        let b = &params.bodies;
        let mass = [
            b.m_s_kg,
            b.m_c_kg,
            b.i_cy_kg_m2,
            b.i_cx_kg_m2,
            b.m_rf_kg,
            b.i_rfy_kg_m2,
            b.i_rfx_kg_m2,
            b.m_ff_kg,
            b.i_ffx_kg_m2,
            b.m_d_kg,
            b.i_dx_kg_m2,
        ];
        let ground = match scenario.drum_ground {
            DrumGround::Bekker(s) => Ground::Bekker(s),
            DrumGround::AdamKopf(s) => Ground::AdamKopf(HalfSoil::new(&s, scenario.speed_m_s)),
        };
        let (y1, y2) = (geometry.tyre_y_m[0], geometry.tyre_y_m[1]);
        let w = |y: f64| (y - y1) / (y2 - y1);
        let f = params.cab_mount_front;
        let r = params.cab_mount_rear;
        Self {
            mount,
            geometry,
            mass,
            ground,
            tyre_soil: scenario.tyre_soil,
            terrain,
            exciter: scenario.exciter,
            speed_m_s: scenario.speed_m_s,
            s_offset_m: scenario.s_offset_m,
            ramp_s: scenario.ramp_s,
            mounts: [f, f, r, r],
            half_track2_weight: [w(geometry.drum_half_y_m[0]), w(geometry.drum_half_y_m[1])],
            gl: Gl12::new(),
            numerics: scenario.numerics,
            tan_phi: TanPhi {
                tyre: libm::tan(scenario.tyre_soil.friction_angle_rad),
                drum: match scenario.drum_ground {
                    DrumGround::Bekker(s) => libm::tan(s.friction_angle_rad),
                    DrumGround::AdamKopf(_) => 0.0,
                },
            },
            params,
        }
    }

    /// Whether the pneumatic air-mass states are live.
    pub fn has_air_masses(&self) -> bool {
        self.mount == MountKind::Pneumatic
    }

    /// Whether the Adam–Kopf states are live.
    pub fn is_compaction(&self) -> bool {
        matches!(self.ground, Ground::AdamKopf(_))
    }

    /// Drum distance along the terrain at time `t_s`, m (MODEL.md §6).
    pub fn drum_distance_m(&self, t_s: f64) -> f64 {
        self.s_offset_m + self.speed_m_s * t_s
    }

    /// Terrain span `[from, to]` that a run of `duration_s` reads, m.
    pub fn terrain_span_m(&self, duration_s: f64) -> (f64, f64) {
        let ahead = self.params.drum.radius_m.max(self.params.tyre.radius_m);
        (self.s_offset_m - self.params.wheelbase_m(), self.drum_distance_m(duration_s) + ahead)
    }

    /// Start-up ramp `r(t)` and its rate (MODEL.md §7).
    #[inline(always)]
    pub fn ramp(&self, t_s: f64) -> (f64, f64) {
        if t_s >= self.ramp_s {
            return (1.0, 0.0);
        }
        if t_s <= 0.0 {
            return (0.0, 0.0);
        }
        let a = PI * t_s / self.ramp_s;
        (0.5 * (1.0 - libm::cos(a)), 0.5 * PI / self.ramp_s * libm::sin(a))
    }

    /// Deflection and rate of cab mount `i`, `d_i` (MODEL.md §3).
    #[inline(always)]
    pub fn mount_deflection(&self, x: &State, i: usize) -> (f64, f64) {
        let g = &self.geometry;
        let rel = |o: usize| {
            (x[o + Z_C] + g.mount_x_cab_m[i] * x[o + PHI_C] + g.mount_y_m[i] * x[o + THETA_C])
                - (x[o + Z_RF] + g.mount_x_frame_m[i] * x[o + PHI_RF] + g.mount_y_m[i] * x[o + THETA_RF])
        };
        (rel(slot::Q), rel(slot::QD))
    }

    /// Rear-tyre hub depth `z_hj` and rate.
    #[inline(always)]
    pub fn hub(&self, x: &State, j: usize) -> (f64, f64) {
        let g = &self.geometry;
        let at = |o: usize| x[o + Z_RF] + g.tyre_x_m * x[o + PHI_RF] + g.tyre_y_m[j] * x[o + THETA_RF];
        (at(slot::Q), at(slot::QD))
    }

    /// The terrain under rear tyre `j` at `t_s` (track `j`, ramp applied).
    #[inline(always)]
    fn tyre_surface(&self, t_s: f64, j: usize) -> TerrainSurface<'_> {
        let (r, _) = self.ramp(t_s);
        let s = self.drum_distance_m(t_s) - self.params.wheelbase_m();
        let avx2 = self.gl.avx2();
        TerrainSurface { terrain: &self.terrain, s_m: s, ramp: r, track2_weight: None, track: j, avx2 }
    }

    /// The terrain under drum half `j` at `t_s` (both tracks blended).
    #[inline(always)]
    fn drum_surface(&self, t_s: f64, j: usize) -> TerrainSurface<'_> {
        let (r, _) = self.ramp(t_s);
        let s = self.drum_distance_m(t_s);
        let w2 = self.half_track2_weight[j];
        let avx2 = self.gl.avx2();
        TerrainSurface { terrain: &self.terrain, s_m: s, ramp: r, track2_weight: Some(w2), track: 0, avx2 }
    }

    /// Tyre soil force for node depth `z_g` and deflection `delta` at time `t_s`.
    pub fn tyre_soil_force(&self, t_s: f64, j: usize, z_g: f64, delta: f64) -> f64 {
        match self.numerics {
            NumericsKind::Msun => self.tyre_soil_force_in::<Msun>(t_s, j, z_g, delta),
            NumericsKind::Fused => self.tyre_soil_force_in::<Fused>(t_s, j, z_g, delta),
        }
    }

    fn tyre_soil_force_in<M: Numerics>(&self, t_s: f64, j: usize, z_g: f64, delta: f64) -> f64 {
        let (soil, tyre) = (&self.tyre_soil, &self.params.tyre);
        bekker::tyre_force::<M>(&self.gl, soil, self.tan_phi.tyre, tyre, z_g, delta, self.tyre_surface(t_s, j))
    }

    /// The soil kernel's arithmetic.
    pub fn numerics(&self) -> NumericsKind {
        self.numerics
    }

    /// Runs the soil kernel in `numerics` from now on; set it before the
    /// first step (equilibrium included) for a run that is all one numerics.
    pub fn set_numerics(&mut self, numerics: NumericsKind) {
        self.numerics = numerics;
    }

    /// The Bekker soil forces of §4.6 and §4.7: the two rear tyres and,
    /// in travel, the two drum halves (zero on Adam–Kopf ground), N.
    ///
    /// One kernel for all of them, per numerics, built for baseline x86-64
    /// and for AVX2 (with FMA for [`Fused`]) and picked by `Gl12`'s CPU test
    /// (asked once, at construction): the same IEEE operations on two or
    /// four lanes, so the same bits.
    /// Terrain lookups, node placement and the integrands all run in the
    /// wider build, and the contact parts' nodes are one batch
    /// ([`bekker::Contacts`]). The kernel is not inlined into `eval`,
    /// where the compiler scattered the node batches into lane shuffles.
    #[inline(never)]
    fn bekker_forces(&self, t_s: f64, x: &State) -> ([f64; 2], [f64; 2]) {
        match self.numerics {
            NumericsKind::Msun => {
                #[cfg(target_arch = "x86_64")]
                if self.gl.avx2() {
                    // SAFETY: `Gl12::new` found AVX2 on this CPU.
                    return unsafe { self.bekker_forces_avx2(t_s, x) };
                }
                self.bekker_forces_body::<Msun>(t_s, x)
            }
            NumericsKind::Fused => {
                #[cfg(target_arch = "x86_64")]
                if self.gl.avx2() && self.gl.fma() {
                    // SAFETY: `Gl12::new` found AVX2 and FMA on this CPU.
                    return unsafe { self.bekker_forces_avx2_fma(t_s, x) };
                }
                self.bekker_forces_body::<Fused>(t_s, x)
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn bekker_forces_avx2(&self, t_s: f64, x: &State) -> ([f64; 2], [f64; 2]) {
        self.bekker_forces_body::<Msun>(t_s, x)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn bekker_forces_avx2_fma(&self, t_s: f64, x: &State) -> ([f64; 2], [f64; 2]) {
        self.bekker_forces_body::<Fused>(t_s, x)
    }

    #[inline(always)]
    fn bekker_forces_body<M: Numerics>(&self, t_s: f64, x: &State) -> ([f64; 2], [f64; 2]) {
        match &self.ground {
            // Two tyres (flat + arc each) and two drum-half arcs.
            Ground::Bekker(soil) => {
                let mut c = bekker::Contacts::<6, 4>::default();
                let depth = |j: usize| x[slot::Q + Z_D] + self.geometry.drum_half_y_m[j] * x[slot::Q + THETA_D];
                let drums = bekker::DrumHalves {
                    soil: (soil, self.tan_phi.drum),
                    roll: &self.params.drum,
                    depth: [depth(0), depth(1)],
                    q: [self.drum_surface(t_s, 0), self.drum_surface(t_s, 1)],
                };
                c.set_rolls::<M, _, _, 2, 2>(&self.gl, self.tyres(t_s, x), drums);
                let f = c.integrate::<M>(&self.gl);
                ([f[0] + f[2], f[1] + f[3]], [f[4], f[5]])
            }
            Ground::AdamKopf(_) => {
                let mut c = bekker::Contacts::<4, 2>::default();
                let none = bekker::DrumHalves::<TerrainSurface<'_>, 0> {
                    soil: (&self.tyre_soil, self.tan_phi.tyre),
                    roll: &self.params.drum,
                    depth: [],
                    q: [],
                };
                c.set_rolls::<M, _, _, 2, 0>(&self.gl, self.tyres(t_s, x), none);
                let f = c.integrate::<M>(&self.gl);
                ([f[0] + f[2], f[1] + f[3]], [0.0; 2])
            }
        }
    }

    /// Both tyres' contact inputs at `t_s`.
    #[inline(always)]
    fn tyres(&self, t_s: f64, x: &State) -> bekker::Tyres<'_, TerrainSurface<'_>, 2> {
        let z_g = [x[slot::ZG], x[slot::ZG + 1]];
        let delta = [self.hub(x, 0).0 - z_g[0], self.hub(x, 1).0 - z_g[1]];
        bekker::Tyres {
            soil: (&self.tyre_soil, self.tan_phi.tyre),
            roll: &self.params.tyre,
            z_g,
            delta,
            q: [self.tyre_surface(t_s, 0), self.tyre_surface(t_s, 1)],
        }
    }

    /// Adam–Kopf inputs of drum half `j`: penetration `Z_j + q_j`, its rate,
    /// and the element states, as the phase switch needs them after a step.
    #[inline(always)]
    pub fn drum_half_state(&self, t_s: f64, x: &State, j: usize) -> HalfState {
        self.half_state(x, j, self.drum_terrain(self.ramp(t_s), self.drum_distance_m(t_s))[j])
    }

    /// [`Model::drum_half_state`] of both halves, from the terrain read
    /// once for the instant `at` (Adam–Kopf ground).
    #[inline(always)]
    pub fn drum_half_states(&self, at: &TimeInputs, x: &State) -> [HalfState; 2] {
        let terrain = at.drum_terrain;
        [self.half_state(x, 0, terrain[0]), self.half_state(x, 1, terrain[1])]
    }

    #[inline(always)]
    fn half_state(&self, x: &State, j: usize, (q, qd): (f64, f64)) -> HalfState {
        let ys = self.geometry.drum_half_y_m[j];
        HalfState {
            pen_m: x[slot::Q + Z_D] + ys * x[slot::Q + THETA_D] + q,
            v_m_s: x[slot::QD + Z_D] + ys * x[slot::QD + THETA_D] + qd,
            z_se_m: x[slot::ZSE + j],
            u_m: x[slot::U + j],
        }
    }

    /// Ramped terrain elevation under each drum half and its time rate:
    /// both halves are at the drum's distance, so one table read serves them.
    #[inline(always)]
    fn drum_terrain(&self, (r, rd): (f64, f64), drum_distance_m: f64) -> [(f64, f64); 2] {
        let p = self.terrain.sample(drum_distance_m);
        self.half_track2_weight.map(|w2| {
            let q = p.q_m[0] + w2 * (p.q_m[1] - p.q_m[0]);
            let dq = p.dq_ds[0] + w2 * (p.dq_ds[1] - p.dq_ds[0]);
            (r * q, r * dq * self.speed_m_s + rd * q)
        })
    }

    /// The inputs at `t_s` that do not depend on the state.
    #[inline(always)]
    pub fn at_time(&self, t_s: f64) -> TimeInputs {
        let ramp = self.ramp(t_s);
        let exciter_sin = self.exciter.as_ref().map_or(0.0, |e| libm::sin(2.0 * PI * e.frequency_hz * t_s));
        let drum_terrain = match self.ground {
            Ground::AdamKopf(_) => self.drum_terrain(ramp, self.drum_distance_m(t_s)),
            Ground::Bekker(_) => [(0.0, 0.0); 2],
        };
        TimeInputs { t_s, ramp: ramp.0, exciter_sin, drum_terrain }
    }

    /// Evaluates the state derivative `dx` and the element forces.
    /// Real-time safe.
    pub fn eval(&self, t_s: f64, x: &State, phase: &[Phase; 2], dx: &mut State) -> Forces {
        self.eval_at(&self.at_time(t_s), x, phase, dx)
    }

    /// [`Model::eval`] at an instant whose inputs are computed already.
    // Long by design: the relative motions, element forces and equations of
    // motion (MODEL.md §3–§5) as one set, in the contract's order.
    pub fn eval_at(&self, at: &TimeInputs, x: &State, phase: &[Phase; 2], dx: &mut State) -> Forces {
        let p = &self.params;
        let g = &self.geometry;
        let (qo, vo) = (slot::Q, slot::QD);
        let mut f = Forces { ramp: at.ramp, ..Forces::default() };
        *dx = [0.0; slot::N];

        // Seat (4.1).
        let seat =
            |o: usize| x[o + Z_S] - (x[o + Z_C] + g.seat_xy_m[0] * x[o + PHI_C] + g.seat_xy_m[1] * x[o + THETA_C]);
        f.seat_n = p.seat.k_n_m * seat(qo) + p.seat.c_n_s_m * seat(vo);

        // Cab mounts (4.1–4.3).
        for i in 0..4 {
            let (d, dd) = self.mount_deflection(x, i);
            let m = &self.mounts[i];
            f.cab_mount_n[i] = match self.mount {
                MountKind::Rubber => m.k_r_n_m * d + m.c_r_n_s_m * dd,
                MountKind::Hydraulic => m.k_r_n_m * d + m.c_r_n_s_m * dd + m.c_f_n_s2_m2 * dd.abs() * dd,
                MountKind::Pneumatic => {
                    let (w, wd) = (x[slot::W + i], x[slot::WD + i]);
                    dx[slot::W + i] = wd;
                    // β = 2: c_β·|ẇ|²·sign(ẇ) = c_β·|ẇ|·ẇ.
                    dx[slot::WD + i] = (m.k_v_n_m * (d - w) - m.c_beta_n_s2_m2 * wd.abs() * wd) / m.air_mass_kg;
                    m.k_e_n_m * d + m.k_v_n_m * (d - w)
                }
            };
        }

        // Articulation (4.4): vertical spring-damper, pitch-rigid, roll-free.
        let art = |o: usize| x[o + Z_RF] + g.articulation_x_m * x[o + PHI_RF] - x[o + Z_FF];
        f.articulation_n = p.articulation.k_n_m * art(qo) + p.articulation.c_n_s_m * art(vo);

        // Drum mounts (4.5).
        for j in 0..2 {
            let dm = |o: usize| x[o + Z_FF] - x[o + Z_D] + g.drum_mount_y_m[j] * (x[o + THETA_FF] - x[o + THETA_D]);
            f.drum_mount_n[j] = p.drum_mount.k_n_m * dm(qo) + p.drum_mount.c_n_s_m * dm(vo);
        }

        // Rear tyres through massless contact nodes on Bekker soil (4.6),
        // and the drum halves on Bekker soil (4.7): one kernel.
        let (tyre_n, drum_bekker_n) = self.bekker_forces(at.t_s, x);
        for j in 0..2 {
            let (zh, zhd) = self.hub(x, j);
            let delta = zh - x[slot::ZG + j];
            f.tyre_n[j] = tyre_n[j];
            dx[slot::ZG + j] = zhd - (tyre_n[j] - p.tyre_spring.k_n_m * delta) / p.tyre_spring.c_n_s_m;
        }

        // Drum halves (4.7 / 4.8).
        match &self.ground {
            Ground::Bekker(_) => f.drum_soil_n = drum_bekker_n,
            Ground::AdamKopf(k) => {
                for (j, hs) in self.drum_half_states(at, x).iter().enumerate() {
                    let r = adam_kopf::rates(k, phase[j], hs);
                    f.drum_soil_n[j] = r.force_n;
                    f.drum_pen_m[j] = hs.pen_m;
                    f.drum_pen_rate_m_s[j] = hs.v_m_s;
                    dx[slot::ZSE + j] = r.z_se_rate;
                    dx[slot::U + j] = r.u_rate;
                }
            }
        }

        // Exciter (4.9).
        if let Some(e) = &self.exciter {
            f.exciter_n = f.ramp * e.amplitude_n * at.exciter_sin;
        }

        // Generalised forces (§5).
        let fc = &f.cab_mount_n;
        let sum_fc: f64 = fc.iter().sum();
        let sum_ft = f.tyre_n[0] + f.tyre_n[1];
        let mut q = [0.0; NQ];
        q[Z_S] = -f.seat_n;
        q[Z_C] = f.seat_n - sum_fc;
        q[PHI_C] = g.seat_xy_m[0] * f.seat_n - (0..4).map(|i| g.mount_x_cab_m[i] * fc[i]).sum::<f64>();
        q[THETA_C] = g.seat_xy_m[1] * f.seat_n - (0..4).map(|i| g.mount_y_m[i] * fc[i]).sum::<f64>();
        q[Z_RF] = sum_fc - f.articulation_n - sum_ft;
        q[PHI_RF] = (0..4).map(|i| g.mount_x_frame_m[i] * fc[i]).sum::<f64>()
            - g.articulation_x_m * f.articulation_n
            - g.tyre_x_m * sum_ft;
        q[THETA_RF] = (0..4).map(|i| g.mount_y_m[i] * fc[i]).sum::<f64>()
            - (g.tyre_y_m[0] * f.tyre_n[0] + g.tyre_y_m[1] * f.tyre_n[1]);
        q[Z_FF] = f.articulation_n - (f.drum_mount_n[0] + f.drum_mount_n[1]);
        q[THETA_FF] = -(g.drum_mount_y_m[0] * f.drum_mount_n[0] + g.drum_mount_y_m[1] * f.drum_mount_n[1]);
        q[Z_D] = f.drum_mount_n[0] + f.drum_mount_n[1] - (f.drum_soil_n[0] + f.drum_soil_n[1]) + f.exciter_n;
        q[THETA_D] = g.drum_mount_y_m[0] * f.drum_mount_n[0] + g.drum_mount_y_m[1] * f.drum_mount_n[1]
            - (g.drum_half_y_m[0] * f.drum_soil_n[0] + g.drum_half_y_m[1] * f.drum_soil_n[1]);

        for k in 0..NQ {
            let grav = if IS_HEAVE[k] { self.mass[k] * p.g_m_s2 } else { 0.0 };
            dx[slot::Q + k] = x[slot::QD + k];
            dx[slot::QD + k] = (q[k] + grav) / self.mass[k];
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::rig;
    use crate::model::Simulator;

    /// States along a run of `scenario` (past the ramp, and during it).
    fn states(scenario: &str) -> (Model, Vec<(f64, State)>) {
        let (p, _, sc) = rig::embedded(scenario).unwrap();
        let terrain = Terrain::synthetic(&sc.terrain, 3).unwrap();
        let model = Model::new(p, &sc, MountKind::Rubber, terrain);
        let mut sim = Simulator::new(model.clone(), sc.dt_tick_s, sc.substeps).unwrap();
        let mut out = Vec::new();
        for n in 0..3000 {
            if n % 7 == 0 {
                out.push((sim.t_s(), *sim.state()));
            }
            sim.step_tick().unwrap();
        }
        (model, out)
    }

    #[test]
    fn the_batched_soil_kernel_gives_the_lone_integrals_bits() {
        for (scenario, numerics) in [("travel", NumericsKind::Msun), ("compact-28", NumericsKind::Fused)] {
            let (mut m, states) = states(scenario);
            m.set_numerics(numerics);
            for (t, x) in &states {
                let (tyre, drum) = m.bekker_forces(*t, x);
                for j in 0..2 {
                    let (zh, _) = m.hub(x, j);
                    let zg = x[slot::ZG + j];
                    assert_eq!(
                        tyre[j].to_bits(),
                        m.tyre_soil_force(*t, j, zg, zh - zg).to_bits(),
                        "{scenario} t = {t}"
                    );
                    if let Ground::Bekker(soil) = &m.ground {
                        let depth = x[slot::Q + Z_D] + m.geometry.drum_half_y_m[j] * x[slot::Q + THETA_D];
                        let q = m.drum_surface(*t, j);
                        let (gl, tan_phi, roll) = (&m.gl, m.tan_phi.drum, &m.params.drum);
                        let lone = match numerics {
                            NumericsKind::Msun => bekker::drum_half_force::<Msun>(gl, soil, tan_phi, roll, depth, q),
                            NumericsKind::Fused => bekker::drum_half_force::<Fused>(gl, soil, tan_phi, roll, depth, q),
                        };
                        assert_eq!(drum[j].to_bits(), lone.to_bits(), "{scenario} t = {t}");
                    }
                }
            }
        }
    }

    /// The AVX2 build and the baseline build of the soil kernel agree bit
    /// for bit, in each numerics (lane-independent operations; a fused
    /// multiply-add rounds once in hardware and in software): what lets a
    /// run reproduce on any x86-64.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_and_baseline_soil_kernels_agree_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") || !std::arch::is_x86_feature_detected!("fma") {
            eprintln!("no AVX2 and FMA on this CPU: only the baseline build runs here");
            return;
        }
        let bits = |f: ([f64; 2], [f64; 2])| [f.0[0], f.0[1], f.1[0], f.1[1]].map(f64::to_bits);
        for scenario in ["travel", "compact-35"] {
            let (m, states) = states(scenario);
            assert!(states.len() > 400);
            for (t, x) in &states {
                let base = m.bekker_forces_body::<Msun>(*t, x);
                // SAFETY: AVX2 and FMA were detected above.
                let avx2 = unsafe { m.bekker_forces_avx2(*t, x) };
                assert_eq!(bits(base), bits(avx2), "msun, {scenario} t = {t}");
                let base = m.bekker_forces_body::<Fused>(*t, x);
                let avx2 = unsafe { m.bekker_forces_avx2_fma(*t, x) };
                assert_eq!(bits(base), bits(avx2), "fused, {scenario} t = {t}");
            }
        }
    }
}
