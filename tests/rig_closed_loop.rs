//! The closed loop without a bus: model → rig controller → emulated rig →
//! measured floor and seat back into the live comparison, all as plain
//! data. What the vcan test checks through real sockets, here exactly.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use roller_hil::analysis::live::LiveCompare;
use roller_hil::config::shaker::{EMBEDDED_SHAKER, parse_shaker};
use roller_hil::model::MountKind;
use roller_hil::rig::controller::{LoopHealth, RigController};
use roller_hil::rig::emulator::{RigPlant, Setpoint};
use roller_hil::rig::state::RigState;

/// Runs `seconds` of closed loop with a feedback path delayed by
/// `delay_ticks`; returns (deviation % per live signal, final controller).
fn closed_loop(mount: MountKind, seconds: f64) -> (Vec<(&'static str, f64)>, RigController) {
    closed_loop_with_stall(mount, seconds, None)
}

/// As `closed_loop`, with the bridge stalled for `stall.1` ticks from tick
/// `stall.0`: the model and the controller stand still, the rig free-runs
/// on the last setpoints (as the emulator does when setpoints stop).
fn closed_loop_with_stall(
    mount: MountKind,
    seconds: f64,
    stall: Option<(u64, u64)>,
) -> (Vec<(&'static str, f64)>, RigController) {
    let rig = parse_shaker("rig/shaker-4post.toml", EMBEDDED_SHAKER).unwrap();
    let (params, _) = common::preset("travel");
    let mut sim = common::sim("travel", mount, 1, seconds + 1.0);
    let dt = 1e-3;
    let mut ctl = RigController::new(&rig, dt, true);
    let mut plant = RigPlant::new(&rig, &params, mount, dt);
    let kin = roller_hil::analysis::kinematics::FloorKinematics::new(roller_hil::analysis::kinematics::sensors_at(
        roller_hil::model::dynamics::Geometry::new(&params).floor_sensor_xy_m(),
    ))
    .unwrap();
    let mut live = LiveCompare::new(1000.0);
    let mut last = plant.step();
    let ticks = (seconds / dt) as u64;
    for tick in 0..ticks {
        if let Some((from, n)) = stall
            && tick == from
        {
            for _ in 0..n {
                last = plant.step();
            }
        }
        ctl.begin_tick(tick);
        // The rig's previous measurement arrives (one tick of bus latency).
        if tick % 20 == 0 {
            ctl.on_heartbeat(2);
        }
        if tick % 10 == 0 {
            for i in 0..4 {
                ctl.on_feedback(i, last.disp_m[i], last.force_n[i]);
            }
        }
        ctl.on_floor(0, [last.floor_accel_m_s2[0], last.floor_accel_m_s2[1]], last.echo_tick);
        ctl.on_floor(1, [last.floor_accel_m_s2[2], last.floor_accel_m_s2[3]], last.echo_tick);
        ctl.on_seat(last.seat_accel_m_s2);
        let o = sim.step_tick().unwrap();
        let g = *ctl.step(&o.rf_mount_disp_m, &LoopHealth::default());
        for (i, c) in g.setpoint.iter().enumerate() {
            plant.on_setpoint(
                i,
                Setpoint { disp_m: c.pos_m, vel_m_s: c.vel_m_s, accel_m_s2: c.accel_m_s2, tick8: tick as u8 },
            );
        }
        let m = last;
        last = plant.step();
        if g.state == RigState::Running && g.fade >= 1.0 {
            let (p, r) = kin.pairs(&m.floor_accel_m_s2);
            live.push(
                &[
                    m.seat_accel_m_s2,
                    p,
                    r,
                    m.floor_accel_m_s2[0],
                    m.floor_accel_m_s2[1],
                    m.floor_accel_m_s2[2],
                    m.floor_accel_m_s2[3],
                ],
                &[
                    o.seat_accel_m_s2,
                    o.cab_pitch_accel_rad_s2,
                    o.cab_roll_accel_rad_s2,
                    o.floor_accel_m_s2[0],
                    o.floor_accel_m_s2[1],
                    o.floor_accel_m_s2[2],
                    o.floor_accel_m_s2[3],
                ],
            );
        }
    }
    (live.summary().signals.iter().map(|s| (s.name, s.deviation_pct)).collect(), ctl)
}

#[test]
fn the_emulated_rig_reproduces_the_simulated_cab_within_ten_percent() {
    for mount in [MountKind::Rubber, MountKind::Hydraulic] {
        let (dev, ctl) = closed_loop(mount, 10.0);
        assert_eq!(ctl.state(), RigState::Running, "{mount:?}: no fault in a healthy loop");
        for (name, d) in &dev {
            eprintln!("{mount:?} {name}: {d:+.2} %");
        }
        for (name, d) in dev {
            assert!(d.abs() < 10.0, "{mount:?} {name}: weighted RMS off by {d:+.2} %");
        }
    }
}

/// Why the two-process closed-loop tests retake a run with a stall: one
/// 67 ms gap in the setpoints (the bridge stalled on a shared host) holds
/// the rig, and the cab, on mounts damped at about 1 % of critical (paper
/// Table 3), rings for seconds. The floors then measure far over the model
/// although nothing is wrong with either; the seat, behind its own
/// suspension, barely notices.
#[test]
fn a_setpoint_gap_makes_the_lightly_damped_cab_ring_for_seconds() {
    let (dev, _) = closed_loop_with_stall(MountKind::Rubber, 10.0, Some((5000, 67)));
    let of = |n: &str| dev.iter().find(|d| d.0 == n).unwrap().1;
    eprintln!("{dev:?}");
    assert!(of("floor1_accel_m_s2") > 30.0, "floors ring: {dev:?}");
    assert!(of("seat_accel_m_s2").abs() < 5.0, "the seat hardly: {dev:?}");
}
