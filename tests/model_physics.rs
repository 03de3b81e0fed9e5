//! Physics acceptance tests of issue 2 against MODEL.md.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use common::*;
use roller_hil::analysis::kinematics::FloorKinematics;
use roller_hil::model::dof::{self, slot};
use roller_hil::model::{MountKind, Phase};
use roller_hil::session::{self, TerrainSource};

#[test]
fn static_support_equals_weight_for_every_scenario_and_mount() {
    for sc in ["travel", "compact-28", "compact-35"] {
        for m in MountKind::ALL {
            let s = sim(sc, m, 1, 1.0);
            let eq = s.equilibrium();
            assert!(eq.residual_rel < 1e-6, "{sc}/{m:?}: residual {}", eq.residual_rel);
            let rel = (eq.support_n() - eq.weight_n).abs() / eq.weight_n;
            assert!(rel < 1e-6, "{sc}/{m:?}: support {} vs weight {}", eq.support_n(), eq.weight_n);
            assert!((eq.weight_n - 12640.0 * 9.81).abs() < 1e-6);
        }
    }
}

#[test]
fn equilibrium_is_at_rest_when_stepped_on_flat_ground() {
    // Before the ramp lifts the terrain, nothing should move: 0.2 s at r(t) ≈ 0.
    let mut s = sim("travel", MountKind::Rubber, 1, 1.0);
    let out = run(&mut s, 50);
    let peak = out.iter().map(|o| o.seat_accel_m_s2.abs()).fold(0.0, f64::max);
    assert!(peak < 1e-3, "seat moved by {peak} m/s² at rest");
}

#[test]
fn hydraulic_with_zero_cf_equals_rubber() {
    let (mut p, s) = preset("travel");
    p.cab_mount_front.c_f_n_s2_m2 = 0.0;
    p.cab_mount_rear.c_f_n_s2_m2 = 0.0;
    let build = |m| session::build(&p, &s, m, TerrainSource::Synthetic { seed: 3 }, 4.0).unwrap();
    let (mut h, mut r) = (build(MountKind::Hydraulic), build(MountKind::Rubber));
    let (oh, or) = (run(&mut h, 4000), run(&mut r, 4000));
    assert_eq!(oh, or, "c_f = 0 hydraulic must reproduce rubber exactly");
    // And the real c_f does change the answer (the test can fail).
    let mut h2 = sim("travel", MountKind::Hydraulic, 3, 4.0);
    assert_ne!(run(&mut h2, 4000), or);
}

#[test]
fn pneumatic_statics_have_w_equal_d() {
    let p = sim("travel", MountKind::Pneumatic, 1, 1.0);
    let r = sim("travel", MountKind::Rubber, 1, 1.0);
    let x = p.equilibrium().state;
    for i in 0..4 {
        let d = p.model().mount_deflection(&x, i).0;
        assert!(d > 0.0, "mount {i} carries load");
        assert_eq!(x[slot::W + i], d, "w{} = d{}", i + 1, i + 1);
        assert_eq!(x[slot::WD + i], 0.0);
    }
    // k_e = k_r in Table 3, so the static pose equals the rubber one.
    for k in 0..dof::NQ {
        assert!((x[k] - r.equilibrium().state[k]).abs() < 1e-9, "{}", dof::DOF_NAMES[k]);
    }
}

#[test]
fn eq37_recovers_pitch_and_roll_from_the_model_floor_accelerations() {
    let mut s = sim("travel", MountKind::Hydraulic, 2, 8.0);
    let kin =
        FloorKinematics::new(roller_hil::analysis::kinematics::sensors_at(s.model().geometry.floor_sensor_xy_m()))
            .unwrap();
    let out = run(&mut s, 8000);
    let mut checked = 0;
    for o in out.iter().skip(2500) {
        let (p, r) = kin.pairs(&o.floor_accel_m_s2);
        let fit = kin.fit(&o.floor_accel_m_s2);
        let tol = |v: f64| 1e-9 * (1.0 + v.abs());
        assert!(
            (p - o.cab_pitch_accel_rad_s2).abs() < tol(p),
            "pitch at {}: {p} vs {}",
            o.t_s,
            o.cab_pitch_accel_rad_s2
        );
        assert!((r - o.cab_roll_accel_rad_s2).abs() < tol(r), "roll at {}", o.t_s);
        assert!((fit.pitch_rad_s2 - p).abs() < tol(p) && fit.residual_rms_m_s2 < 1e-9);
        checked += (o.cab_pitch_accel_rad_s2.abs() > 1e-3) as usize;
    }
    assert!(checked > 1000, "the cab really pitched");
}

#[test]
fn modes_of_travel_rubber_match_model_md_within_half_a_percent() {
    let s = sim("travel", MountKind::Rubber, 1, 1.0);
    let m = roller_hil::model::modes::analyze(s.model(), s.equilibrium());
    let want = [1.74, 2.07, 2.12, 2.27, 2.32, 2.85, 7.32, 7.96, 10.25, 12.44, 164.0];
    assert_eq!(m.frequencies_hz.len(), want.len());
    for (got, want) in m.frequencies_hz.iter().zip(want) {
        // MODEL.md quotes 3 significant figures; its rounding is at most 0.3 %.
        assert!((got / want - 1.0).abs() < 0.005, "{got} Hz vs {want} Hz");
    }
    assert_eq!(m.dominant[0][0].0, "z_s");
    assert!(m.asymmetry < 1e-3, "stiffness asymmetry {}", m.asymmetry);
}

#[test]
fn strong_exciter_on_stiff_soil_makes_the_drum_hop() {
    let mut s = sim("compact-28", MountKind::Rubber, 1, 4.0);
    let out = run(&mut s, 4000);
    let after_ramp = &out[2000..];
    let count = |p: Phase| after_ramp.iter().filter(|o| o.drum_phase[0] == p).count();
    let (load, unload, hop) = (count(Phase::Load), count(Phase::Unload), count(Phase::Hop));
    assert!(load > 100 && unload > 100 && hop > 100, "load {load} unload {unload} hop {hop}");
    // While hopping the soil carries nothing.
    assert!(after_ramp.iter().filter(|o| o.drum_phase[0] == Phase::Hop).all(|o| o.forces.drum_soil_n[0] == 0.0));
    // Before the ramp has built up the exciter, contact is never lost.
    assert!(out[..200].iter().all(|o| o.drum_phase == [Phase::Load; 2] || o.drum_phase.contains(&Phase::Unload)));
}

fn compaction_on_flat_ground(exciter: bool) -> Vec<roller_hil::model::TickOutputs> {
    let (p, mut s) = preset("compact-28");
    s.terrain.s0_m3 = 0.0;
    if !exciter {
        s.exciter = None;
    }
    let mut sim = session::build(&p, &s, MountKind::Rubber, TerrainSource::Synthetic { seed: 1 }, 4.0).unwrap();
    run(&mut sim, 4000)
}

#[test]
fn flat_ground_without_exciter_never_hops_and_with_it_does() {
    let calm = compaction_on_flat_ground(false);
    assert!(calm.iter().all(|o| !o.drum_phase.contains(&Phase::Hop)));
    let frame_peak =
        |out: &[roller_hil::model::TickOutputs]| out.iter().map(|o| o.rf_mount_accel_m_s2[0].abs()).fold(0.0, f64::max);
    let peak = frame_peak(&calm);
    // At rest, round-off makes v slightly negative and §4.8 switches LOAD to
    // UNLOAD (no dead band), turning the 0.3 mm compression into plastic set
    // that then relaxes: a small residual motion, far below any excitation.
    let shaken = compaction_on_flat_ground(true);
    let shaken_peak = frame_peak(&shaken);
    assert!(peak < 0.03 * shaken_peak, "rear frame: calm {peak} m/s² vs shaken {shaken_peak} m/s²");
    let hops = shaken[2000..].iter().filter(|o| o.drum_phase[0] == Phase::Hop).count();
    assert!(hops > 200, "the 28 Hz exciter alone lifts the drum ({hops} hop ticks)");
}

fn peak_soil_force(substeps: u32) -> f64 {
    let (p, mut s) = preset("compact-28");
    s.substeps = substeps;
    let mut sim = session::build(&p, &s, MountKind::Rubber, TerrainSource::Synthetic { seed: 1 }, 5.0).unwrap();
    let out = run(&mut sim, 5000);
    out[2000..].iter().map(|o| o.forces.drum_soil_n[0] + o.forces.drum_soil_n[1]).fold(0.0, f64::max)
}

#[test]
fn compaction_peak_soil_force_converges_at_quarter_millisecond_steps() {
    let (f4, f10) = (peak_soil_force(4), peak_soil_force(10));
    assert!((f4 / f10 - 1.0).abs() < 0.01, "dt 0.25 ms: {f4} N, dt 0.1 ms: {f10} N");
    // MODEL.md §7: at ≥ 0.35 ms the peak is far off; the check has teeth.
    let f2 = peak_soil_force(2);
    assert!((f2 / f10 - 1.0).abs() > 0.05, "dt 0.5 ms: {f2} N vs {f10} N");
}

#[test]
fn every_scenario_and_mount_runs_55_s_without_faults() {
    std::thread::scope(|scope| {
        for sc in ["travel", "compact-28", "compact-35"] {
            scope.spawn(move || {
                for m in MountKind::ALL {
                    let mut s = sim(sc, m, 1, 55.0);
                    for _ in 0..55_000 {
                        if let Err(f) = s.step_tick() {
                            panic!("{sc}/{m:?}: {f}");
                        }
                    }
                }
            });
        }
    });
}

#[test]
fn exploding_state_is_reported_and_quarantined() {
    let (mut p, s) = preset("travel");
    // An articulation this stiff puts its mode far past RK4's limit at 1 ms.
    p.articulation.k_n_m = 1e12;
    let mut sim = session::build(&p, &s, MountKind::Rubber, TerrainSource::Synthetic { seed: 1 }, 5.0).unwrap();
    let mut fault = None;
    for _ in 0..5000 {
        match sim.step_tick() {
            Ok(_) => {}
            Err(f) => {
                fault = Some(f);
                break;
            }
        }
    }
    let f = fault.expect("the unstable run must fault");
    assert!(sim.state().iter().all(|v| v.is_finite()), "quarantined state is the last good one");
    assert_eq!(sim.step_tick(), Err(f), "the fault is latched");
    assert!(matches!(sim.health(), roller_hil::model::Health::Faulted(_)));
}

#[test]
fn rigid_plane_fit_flags_a_biased_or_noisy_floor_sensor() {
    let mut s = sim("travel", MountKind::Rubber, 6, 8.0);
    let kin =
        FloorKinematics::new(roller_hil::analysis::kinematics::sensors_at(s.model().geometry.floor_sensor_xy_m()))
            .unwrap();
    let out = run(&mut s, 8000);
    let floor_rms = (out.iter().map(|o| o.floor_accel_m_s2[0].powi(2)).sum::<f64>() / out.len() as f64).sqrt();
    let residual = |corrupt: &dyn Fn(usize, &mut [f64; 4])| {
        let mut acc = 0.0;
        for (k, o) in out.iter().enumerate() {
            let mut a = o.floor_accel_m_s2;
            corrupt(k, &mut a);
            acc += kin.fit(&a).residual_rms_m_s2.powi(2);
        }
        (acc / out.len() as f64).sqrt()
    };
    let clean = residual(&|_, _| {});
    let biased = residual(&|_, a| a[2] += 0.05 * floor_rms);
    // Deterministic pseudo-noise on sensor 4, 5 % of the floor RMS.
    let noisy = residual(&|k, a| a[3] += 0.05 * floor_rms * ((k as f64 * 12.9898).sin() * 43758.5453).fract());
    assert!(clean < 1e-9 * floor_rms, "a rigid cab fits exactly: {clean}");
    let flag = 0.005 * floor_rms;
    assert!(biased > flag && noisy > flag, "bias {biased}, noise {noisy}, flag level {flag}");
}

/// Normalised RMS of `y[k] − (x[k+1+lag] − x[k−1+lag])/(2·dt)` over `k`,
/// relative to the RMS of `y`.
fn central_difference_error(x: &[f64], y: &[f64], dt: f64, lag: isize) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for k in 2..x.len() - 2 {
        let i = k as isize + lag;
        let d = (x[(i + 1) as usize] - x[(i - 1) as usize]) / (2.0 * dt);
        num += (y[k] - d).powi(2);
        den += y[k] * y[k];
    }
    (num / den).sqrt()
}

/// Row k once held the rear-frame displacement and velocity after the step
/// (t + 1 ms) beside the accelerations of t: the rig got setpoints of two
/// instants. Every output of a row is now the tick start's (MODEL.md §8).
#[test]
fn rear_frame_displacement_and_velocity_are_at_the_tick_start_like_the_acceleration() {
    let mut s = sim("travel", MountKind::Hydraulic, 1, 6.0);
    let out = run(&mut s, 6000);
    let dt = s.dt_tick_s();
    for i in 0..4 {
        let d: Vec<f64> = out.iter().map(|o| o.rf_mount_disp_m[i]).collect();
        let v: Vec<f64> = out.iter().map(|o| o.rf_mount_vel_m_s[i]).collect();
        let a: Vec<f64> = out.iter().map(|o| o.rf_mount_accel_m_s2[i]).collect();
        for (what, x, y) in [("disp→vel", &d, &v), ("vel→accel", &v, &a)] {
            let e: Vec<f64> = (-1..=1).map(|lag| central_difference_error(x, y, dt, lag)).collect();
            eprintln!("mount {} {what}: normalised error at lag -1, 0, +1: {e:.4?}", i + 1);
            assert!(e[1] < 1e-3 && e[1] < 0.1 * e[0].min(e[2]), "mount {} {what}: best lag is not 0: {e:?}", i + 1);
        }
    }
}
