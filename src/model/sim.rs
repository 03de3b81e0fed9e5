//! The stepper: one control tick = an integer number of classical RK4
//! substeps (MODEL.md §7), soil phase switches after each substep, outputs
//! of §8, and health supervision.
//!
//! [`Simulator::step_tick`] is the single API used by offline batch runs and
//! by the real-time loop. It allocates nothing and reads no clock: time is
//! `tick_index × dt_tick`, so a run is reproducible bit for bit.

use super::adam_kopf::{self, Phase};
use super::dof::*;
use super::dynamics::{Forces, Ground, Model, TimeInputs};
use super::equilibrium::{self, Equilibrium, EquilibriumError};

/// Bounds beyond which the state is called exploded. They are far outside
/// anything a roller can do (1 m of travel, 0.5 rad of tilt, 50 m/s), so
/// crossing one means the integration has gone unstable.
const MAX_DISPLACEMENT_M: f64 = 1.0;
const MAX_ANGLE_RAD: f64 = 0.5;
const MAX_RATE: f64 = 50.0;

/// What went wrong when the model stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// A state slot became NaN or infinite.
    NonFinite { slot: usize },
    /// A state slot left its physical bound.
    Exploded { slot: usize, value: f64 },
}

/// A latched model fault: the state is quarantined at the last good tick.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("model fault at t = {t_s:.4} s: {}", describe(self.kind))]
pub struct Fault {
    pub t_s: f64,
    pub kind: FaultKind,
}

fn describe(k: FaultKind) -> String {
    match k {
        FaultKind::NonFinite { slot } => format!("{} is not finite", slot_name(slot)),
        FaultKind::Exploded { slot, value } => format!("{} = {value:.4e} is out of bounds", slot_name(slot)),
    }
}

/// Health of the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Health {
    Ok,
    Faulted(Fault),
}

/// The outputs of one tick (MODEL.md §8), all at the start of the tick.
/// Accelerations are RK4's `k1` of the tick's first substep.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickOutputs {
    pub tick: u64,
    pub t_s: f64,
    /// Seat vertical acceleration `z̈_s`, m/s² (positive down).
    pub seat_accel_m_s2: f64,
    /// Cab pitch angular acceleration `φ̈_c`, rad/s².
    pub cab_pitch_accel_rad_s2: f64,
    /// Cab roll angular acceleration `θ̈_c`, rad/s².
    pub cab_roll_accel_rad_s2: f64,
    /// Cab-floor vertical accelerations at the four mounts, m/s².
    pub floor_accel_m_s2: [f64; 4],
    /// Rear-frame displacement under each cab mount, relative to static
    /// equilibrium, m (the shaker-rig setpoint).
    pub rf_mount_disp_m: [f64; 4],
    /// Rear-frame velocity under each cab mount, m/s.
    pub rf_mount_vel_m_s: [f64; 4],
    /// Rear-frame acceleration under each cab mount, m/s².
    pub rf_mount_accel_m_s2: [f64; 4],
    /// Element forces at the tick start.
    pub forces: Forces,
    /// Drum-half soil phase (Bekker: `Load` while in contact, `Hop` when not).
    pub drum_phase: [Phase; 2],
    /// Rear-tyre contact lost (zero soil force).
    pub tyre_hop: [bool; 2],
}

/// The model, its state, and the preallocated RK4 scratch.
#[derive(Debug, Clone)]
pub struct Simulator {
    model: Model,
    eq: Equilibrium,
    x: State,
    phase: [Phase; 2],
    tick: u64,
    dt_tick_s: f64,
    substeps: u32,
    health: Health,
    k: [State; 4],
    tmp: State,
    /// The inputs of the last instant computed (see [`TimeInputs`]).
    last_inputs: TimeInputs,
}

impl Simulator {
    /// Starts `model` at its static equilibrium (MODEL.md §7).
    pub fn new(model: Model, dt_tick_s: f64, substeps: u32) -> Result<Self, EquilibriumError> {
        let eq = equilibrium::solve(&model)?;
        let x = eq.state;
        let last_inputs = model.at_time(0.0);
        Ok(Self {
            last_inputs,
            model,
            eq,
            x,
            phase: [Phase::Load; 2],
            tick: 0,
            dt_tick_s,
            substeps: substeps.max(1),
            health: Health::Ok,
            k: [[0.0; slot::N]; 4],
            tmp: [0.0; slot::N],
        })
    }

    pub fn model(&self) -> &Model {
        &self.model
    }
    pub fn equilibrium(&self) -> &Equilibrium {
        &self.eq
    }
    pub fn state(&self) -> &State {
        &self.x
    }
    pub fn phase(&self) -> [Phase; 2] {
        self.phase
    }
    pub fn health(&self) -> Health {
        self.health
    }
    pub fn tick(&self) -> u64 {
        self.tick
    }
    pub fn dt_tick_s(&self) -> f64 {
        self.dt_tick_s
    }
    pub fn substeps(&self) -> u32 {
        self.substeps
    }
    /// Time of the next tick's start, s.
    pub fn t_s(&self) -> f64 {
        self.tick as f64 * self.dt_tick_s
    }

    /// Advances one control tick; returns the outputs at its start.
    /// Real-time safe. After a fault the state stays at the last good tick
    /// and every later call returns the same fault.
    pub fn step_tick(&mut self) -> Result<TickOutputs, Fault> {
        if let Health::Faulted(f) = self.health {
            return Err(f);
        }
        let t0 = self.t_s();
        let saved = (self.x, self.phase);
        let h = self.dt_tick_s / self.substeps as f64;
        let mut out = TickOutputs::default();
        for sub in 0..self.substeps {
            let t = (self.tick as f64 + sub as f64 / self.substeps as f64) * self.dt_tick_s;
            let forces = self.rk4(t, h);
            if sub == 0 {
                // `saved.0` is the state at the tick start: displacement and
                // velocity of the same instant as k1's accelerations (§8).
                out = self.outputs(t0, &saved.0, forces);
            }
            self.switch_phases(t + h);
            if let Some(kind) = check(&self.x) {
                let fault = Fault { t_s: t + h, kind };
                (self.x, self.phase) = saved;
                self.health = Health::Faulted(fault);
                return Err(fault);
            }
        }
        self.tick += 1;
        Ok(out)
    }

    /// Runs the next tick and forgets it: the state, phases, tick count,
    /// health and input cache are restored, so the next
    /// [`Simulator::step_tick`] gives the same bits as without it. Why: a
    /// tick right after the loop's 1 ms sleep took about twice its
    /// back-to-back time here (caches and branch predictors gone cold), and
    /// the loop rehearses it just before the deadline (`[loop] spin_us`).
    /// Real-time safe, as `step_tick`.
    pub fn rehearse_tick(&mut self) {
        let kept = (self.x, self.phase, self.tick, self.health, self.last_inputs);
        // The result is thrown away with the state: a fault comes again
        // from the real tick, which repeats this one exactly.
        let _ = std::hint::black_box(self.step_tick());
        (self.x, self.phase, self.tick, self.health, self.last_inputs) = kept;
    }

    /// One classical RK4 step of length `h` from `t`; returns the forces of `k1`.
    fn rk4(&mut self, t: f64, h: f64) -> Forces {
        let n = slot::N;
        let ph = self.phase;
        let start = self.inputs_at(t);
        let forces = self.model.eval_at(&start, &self.x, &ph, &mut self.k[0]);
        for i in 0..n {
            self.tmp[i] = self.x[i] + 0.5 * h * self.k[0][i];
        }
        let mid = self.model.at_time(t + 0.5 * h);
        self.model.eval_at(&mid, &self.tmp, &ph, &mut self.k[1]);
        for i in 0..n {
            self.tmp[i] = self.x[i] + 0.5 * h * self.k[1][i];
        }
        self.model.eval_at(&mid, &self.tmp, &ph, &mut self.k[2]);
        for i in 0..n {
            self.tmp[i] = self.x[i] + h * self.k[2][i];
        }
        let end = self.inputs_at(t + h);
        self.model.eval_at(&end, &self.tmp, &ph, &mut self.k[3]);
        for i in 0..n {
            self.x[i] += h / 6.0 * (self.k[0][i] + 2.0 * self.k[1][i] + 2.0 * self.k[2][i] + self.k[3][i]);
        }
        forces
    }

    /// The inputs at `t`: the last instant's when `t` is the same number
    /// (the last stage's instant is the phase switch's, and the next
    /// substep's first whenever the tick arithmetic lands on it).
    #[inline(always)]
    fn inputs_at(&mut self, t: f64) -> TimeInputs {
        if self.last_inputs.t_s.to_bits() != t.to_bits() {
            self.last_inputs = self.model.at_time(t);
        }
        self.last_inputs
    }

    fn switch_phases(&mut self, t: f64) {
        match self.model.ground {
            Ground::AdamKopf(k) => {
                let at = self.inputs_at(t);
                let states = self.model.drum_half_states(&at, &self.x);
                for (j, s) in states.iter().enumerate() {
                    // A half's transition changes only its own `u`, which the
                    // other half's state does not read: both states up front.
                    let mut u = self.x[slot::U + j];
                    self.phase[j] = adam_kopf::transition(&k, self.phase[j], s, &mut u);
                    self.x[slot::U + j] = u;
                }
            }
            Ground::Bekker(_) => {}
        }
    }

    /// The §8 outputs at `t_s`, from the state `x0` at that instant and the
    /// first substep's `k1` (evaluated at `x0`).
    fn outputs(&self, t_s: f64, x0: &State, forces: Forces) -> TickOutputs {
        let k1 = &self.k[0];
        let acc = |k: usize| k1[slot::QD + k];
        let g = &self.model.geometry;
        let mut o = TickOutputs {
            tick: self.tick,
            t_s,
            seat_accel_m_s2: acc(Z_S),
            cab_pitch_accel_rad_s2: acc(PHI_C),
            cab_roll_accel_rad_s2: acc(THETA_C),
            forces,
            ..TickOutputs::default()
        };
        let at = |x: &[f64], i: usize| x[Z_RF] + g.mount_x_frame_m[i] * x[PHI_RF] + g.mount_y_m[i] * x[THETA_RF];
        for i in 0..4 {
            o.floor_accel_m_s2[i] = acc(Z_C) + g.mount_x_cab_m[i] * acc(PHI_C) + g.mount_y_m[i] * acc(THETA_C);
            o.rf_mount_disp_m[i] = at(&x0[slot::Q..], i) - at(&self.eq.state[slot::Q..], i);
            o.rf_mount_vel_m_s[i] = at(&x0[slot::QD..], i);
            o.rf_mount_accel_m_s2[i] = at(&k1[slot::QD..], i);
        }
        for j in 0..2 {
            o.drum_phase[j] = match self.model.ground {
                Ground::AdamKopf(_) => self.phase[j],
                Ground::Bekker(_) if forces.drum_soil_n[j] > 0.0 => Phase::Load,
                Ground::Bekker(_) => Phase::Hop,
            };
            o.tyre_hop[j] = forces.tyre_n[j] <= 0.0;
        }
        o
    }
}

/// The first non-finite or out-of-bounds state slot.
fn check(x: &State) -> Option<FaultKind> {
    // One branch-free pass first (NaN fails `<=`), the slot search only
    // after a failure: the search's per-slot branches ran after every
    // substep and cost about 4 % of a compaction tick's instructions.
    let mut fine = true;
    for i in 0..slot::N {
        fine &= x[i].abs() <= BOUNDS[i];
    }
    if fine {
        return None;
    }
    for (i, &v) in x.iter().enumerate() {
        if !v.is_finite() {
            return Some(FaultKind::NonFinite { slot: i });
        }
        if v.abs() > BOUNDS[i] {
            return Some(FaultKind::Exploded { slot: i, value: v });
        }
    }
    None
}

/// The bound on `|x|` of every state slot: rates, angles, displacements.
const BOUNDS: [f64; slot::N] = {
    let mut b = [MAX_DISPLACEMENT_M; slot::N];
    let mut i = 0;
    while i < slot::N {
        b[i] = if (slot::QD <= i && i < slot::W) || (slot::WD <= i && i < slot::ZG) {
            MAX_RATE
        } else if i < slot::QD && !IS_HEAVE[i] {
            MAX_ANGLE_RAD
        } else {
            MAX_DISPLACEMENT_M
        };
        i += 1;
    }
    b
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::rig;
    use crate::model::{MountKind, Terrain};

    /// compact-28 on rubber mounts, terrain seed 1, at its equilibrium.
    fn compaction_rubber() -> Simulator {
        let (p, _, sc) = rig::embedded("compact-28").unwrap();
        let terrain = Terrain::synthetic(&sc.terrain, 1).unwrap();
        let model = Model::new(p, &sc, MountKind::Rubber, terrain);
        Simulator::new(model, sc.dt_tick_s, sc.substeps).unwrap()
    }

    /// The stepper computes each instant's [`TimeInputs`] once and reuses
    /// them across stages and substeps; a stale reuse (another instant's
    /// ramp, exciter sine or drum terrain) would change the bits. Checked
    /// against RK4 written with a plain `eval` per stage, on compaction
    /// (exciter, Adam–Kopf drum, 4 substeps) through the end of the ramp.
    #[test]
    fn cached_instant_inputs_step_bit_for_bit_as_a_plain_eval_per_stage() {
        let mut sim = compaction_rubber();
        let mut reference = sim.clone();
        let (m, n, s) = (reference.model.clone(), slot::N, sim.substeps);
        let h = sim.dt_tick_s / s as f64;
        let ticks = ((sim.model.ramp_s + 0.05) / sim.dt_tick_s) as u64;
        for tick in 0..ticks {
            sim.step_tick().unwrap();
            for sub in 0..s {
                let t = (tick as f64 + sub as f64 / s as f64) * sim.dt_tick_s;
                let (x, ph, mut k) = (reference.x, reference.phase, [[0.0; slot::N]; 4]);
                m.eval(t, &x, &ph, &mut k[0]);
                let at = |c: f64, k: &State| std::array::from_fn::<f64, { slot::N }, _>(|i| x[i] + c * h * k[i]);
                m.eval(t + 0.5 * h, &at(0.5, &k[0]), &ph, &mut k[1]);
                m.eval(t + 0.5 * h, &at(0.5, &k[1]), &ph, &mut k[2]);
                m.eval(t + h, &at(1.0, &k[2]), &ph, &mut k[3]);
                for i in 0..n {
                    reference.x[i] += h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
                }
                let Ground::AdamKopf(ak) = m.ground else { panic!("compaction uses Adam–Kopf") };
                for j in 0..2 {
                    let hs = m.drum_half_state(t + h, &reference.x, j);
                    let mut u = reference.x[slot::U + j];
                    reference.phase[j] = adam_kopf::transition(&ak, reference.phase[j], &hs, &mut u);
                    reference.x[slot::U + j] = u;
                }
            }
            let same = sim.x.iter().zip(&reference.x).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same && sim.phase == reference.phase, "tick {tick}: the stepper departs from plain RK4");
        }
    }

    /// A rehearsed tick leaves no trace: with a rehearsal before every
    /// tick, compaction (4 substeps, Adam–Kopf phase switches) and travel
    /// (Bekker) give the same bits as without, through the ramp.
    #[test]
    fn a_rehearsed_tick_changes_no_bit_of_the_run() {
        let travel = {
            let (p, _, sc) = rig::embedded("travel").unwrap();
            let model = Model::new(p, &sc, MountKind::Hydraulic, Terrain::synthetic(&sc.terrain, 2).unwrap());
            Simulator::new(model, sc.dt_tick_s, sc.substeps).unwrap()
        };
        for mut plain in [compaction_rubber(), travel] {
            let mut rehearsed = plain.clone();
            for _ in 0..1500 {
                rehearsed.rehearse_tick();
                let (a, b) = (plain.step_tick().unwrap(), rehearsed.step_tick().unwrap());
                assert_eq!(format!("{a:?}"), format!("{b:?}"), "tick {}", plain.tick());
            }
            assert_eq!(plain.state().map(f64::to_bits), rehearsed.state().map(f64::to_bits));
        }
    }

    #[test]
    fn state_check_finds_the_first_bad_slot_of_each_kind() {
        let fine = [0.0; slot::N];
        assert_eq!(check(&fine), None);
        for i in 0..slot::N {
            // The bound as written per slot kind, independently of `BOUNDS`.
            let bound = if (slot::QD..slot::W).contains(&i) || (slot::WD..slot::ZG).contains(&i) {
                MAX_RATE
            } else if i < slot::QD && !IS_HEAVE[i] {
                MAX_ANGLE_RAD
            } else {
                MAX_DISPLACEMENT_M
            };
            let mut x = fine;
            x[i] = -bound;
            assert_eq!(check(&x), None, "slot {i} at its bound");
            x[i] = -bound * (1.0 + f64::EPSILON);
            assert_eq!(check(&x), Some(FaultKind::Exploded { slot: i, value: x[i] }), "slot {i}");
            for v in [f64::NAN, f64::INFINITY] {
                x[i] = v;
                // A later slot out of bounds too: the first one is reported.
                let mut y = x;
                if i + 1 < slot::N {
                    y[i + 1] = 1e9;
                }
                assert_eq!(check(&y), Some(FaultKind::NonFinite { slot: i }), "slot {i} = {v}");
            }
        }
    }

    /// Steps a compaction run substep by substep and evaluates the soil
    /// force of each half just before and just after every phase switch, at
    /// the same state and time.
    #[test]
    fn adam_kopf_switches_keep_the_soil_force_continuous() {
        let mut sim = compaction_rubber();
        let h = sim.dt_tick_s / sim.substeps as f64;
        let mut dx = [0.0; slot::N];
        let Ground::AdamKopf(k) = sim.model.ground else { panic!("compaction uses Adam–Kopf") };
        let mut seen = std::collections::BTreeMap::<(Phase, Phase), (usize, f64)>::new();
        let mut peak = 0.0f64;
        for n in 0..(4.0 / h) as usize {
            let t = n as f64 * h;
            sim.rk4(t, h);
            let before = sim.model.eval(t + h, &sim.x, &sim.phase, &mut dx).drum_soil_n;
            let old = sim.phase;
            sim.switch_phases(t + h);
            let after = sim.model.eval(t + h, &sim.x, &sim.phase, &mut dx).drum_soil_n;
            for j in 0..2 {
                peak = peak.max(before[j]);
                if old[j] != sim.phase[j] {
                    let mut jump = (after[j] - before[j]).abs();
                    if old[j] == Phase::Hop {
                        // Switches are checked after a step (MODEL.md §7), so
                        // contact is found up to one step late: the drum has
                        // closed by at most (|v| + |ż_se| + |u̇|)·h (20 % margin
                        // for the rates changing within the step), and the force
                        // starts at k_sp times that. Only the excess is a
                        // discontinuity.
                        let s = sim.model.drum_half_state(t + h, &sim.x, j);
                        let rate =
                            s.v_m_s.abs() + (k.k_se_n_m * s.z_se_m / k.c_se_n_s_m).abs() + (s.u_m / k.tau_p_s).abs();
                        jump = (jump - 1.2 * k.k_sp_n_m * rate * h).max(0.0);
                    }
                    let e = seen.entry((old[j], sim.phase[j])).or_insert((0, 0.0));
                    e.0 += 1;
                    e.1 = e.1.max(jump);
                }
            }
        }
        eprintln!("switch counts and largest force steps: {seen:?} (peak {peak:.0} N)");
        for (&(from, to), &(count, jump)) in &seen {
            let limit = match (from, to) {
                // MODEL.md makes UNLOAD→LOAD continuous by resetting u; the
                // switches into and out of HOP happen at zero force.
                (Phase::Unload, Phase::Load) | (_, Phase::Hop) | (Phase::Hop, _) => 1e-6 * peak,
                // LOAD→UNLOAD turns the compression into set; the force steps
                // from k_sp·comp to the Kelvin–Voigt force (MODEL.md does not
                // claim continuity here). It must still be small.
                _ => 0.002 * peak,
            };
            assert!(jump <= limit, "{from:?}→{to:?}: {count} switches, max jump {jump:.3} N (peak {peak:.0} N)");
        }
        for pair in [(Phase::Load, Phase::Unload), (Phase::Unload, Phase::Load), (Phase::Hop, Phase::Load)] {
            assert!(seen.get(&pair).is_some_and(|e| e.0 > 50), "{pair:?} occurs: {seen:?}");
        }
        assert!(seen.keys().any(|(_, to)| *to == Phase::Hop), "hop is entered: {seen:?}");
    }
}
