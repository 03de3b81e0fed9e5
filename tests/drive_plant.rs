//! Drive-file iteration against the hydraulic rig plant itself, in process
//! (no bus, no clock): identification, then iteration on a compact-28
//! target taken from `simulate`'s own model. What the bus adds (latency,
//! bursts) is `tests/drive_zenoh.rs`'s.
#![allow(clippy::unwrap_used)]

use roller_hil::analysis::frf::estimate_h1;
use roller_hil::config::rig::{EMBEDDED_RIG, embedded, parse_rig};
use roller_hil::config::shaker::parse_shaker;
use roller_hil::model::MountKind;
use roller_hil::rig::drive::{self, Drive, InverseOptions};
use roller_hil::rig::emulator::{RigPlant, Setpoint};
use roller_hil::session::{self, TerrainSource};

const HYDRAULIC: &str = include_str!("../rig/shaker-4post-hydraulic.toml");

/// Plays `d` on a fresh plant; the floors measured under each setpoint.
fn play(d: &Drive) -> Vec<Vec<f64>> {
    let rig = parse_shaker("h", HYDRAULIC).unwrap();
    let params = parse_rig("p", EMBEDDED_RIG).unwrap();
    let mut p = RigPlant::new(&rig, &params, MountKind::Rubber, d.dt_s);
    let delay = (rig.emulator.transport_delay_s / d.dt_s).round() as usize;
    let mut y = vec![vec![0.0; d.len()]; 4];
    for k in 0..d.len() + delay {
        for i in 0..4 {
            let disp = d.disp_m[i].get(k).copied().unwrap_or(0.0);
            p.on_setpoint(i, Setpoint { disp_m: disp, tick8: k as u8, ..Setpoint::default() });
        }
        let m = p.step();
        if k >= delay {
            for i in 0..4 {
                y[i][k - delay] = m.floor_accel_m_s2[i];
            }
        }
    }
    y
}

fn target(name: &str, seconds: f64) -> Vec<Vec<f64>> {
    let params = parse_rig("p", EMBEDDED_RIG).unwrap();
    let (_, _, scenario) = embedded(name).unwrap();
    let mut sim =
        session::build(&params, &scenario, MountKind::Rubber, TerrainSource::Synthetic { seed: 1 }, seconds).unwrap();
    let n = (seconds / scenario.dt_tick_s) as usize;
    let mut r: Vec<Vec<f64>> = (0..4).map(|_| Vec::with_capacity(n)).collect();
    for _ in 0..n {
        let o = sim.step_tick().unwrap();
        for i in 0..4 {
            r[i].push(o.floor_accel_m_s2[i]);
        }
    }
    r
}

/// Identifies on the plant, then iterates `iterations` times on `target`;
/// the worst channel's error after each play.
fn iterate_on_plant(target: &[Vec<f64>], iterations: usize) -> Vec<f64> {
    let rig = parse_shaker("h", HYDRAULIC).unwrap();
    let dt = 1e-3;
    let limits = rig.actuators.map(|a| a.limits);
    let nseg: usize = std::env::var("NSEG").map(|v| v.parse().unwrap()).unwrap_or(8192);
    let noise = drive::noise_drive(&limits, 0.3, 15 * nseg, dt, (0.5, 50.0), 1);
    let y = play(&noise);
    let xs: Vec<&[f64]> = noise.disp_m.iter().map(Vec::as_slice).collect();
    let ys: Vec<&[f64]> = y.iter().map(Vec::as_slice).collect();
    let frf = estimate_h1(&xs, &ys, 1000.0, nseg).unwrap();
    let o = InverseOptions::default();
    let r = drive::reference(target, dt, o.band_hz);
    let mut d = drive::first_drive(&frf, &r, dt, &o);
    let mut errors = Vec::new();
    for _ in 0..iterations {
        let y = drive::target_span(&play(&d), r[0].len(), dt);
        let err = drive::rms_error_pct(&r, &y, dt, o.band_hz);
        eprintln!("error {err:?} clipped {:?}", d.clipped_samples(&limits));
        errors.push(err.iter().copied().fold(0.0, f64::max));
        if let Ok(p) = std::env::var("DUMP") {
            roller_hil::io::drive_files::write_response(std::path::Path::new(&format!("{p}_y.csv")), 0.0, dt, &y, &[])
                .unwrap();
            roller_hil::io::drive_files::write_response(std::path::Path::new(&format!("{p}_r.csv")), 0.0, dt, &r, &[])
                .unwrap();
        }
        let e: Vec<Vec<f64>> = r.iter().zip(&y).map(|(a, b)| a.iter().zip(b).map(|(x, y)| x - y).collect()).collect();
        d = drive::next_drive(&frf, &d, &e, 0.5, &o);
    }
    errors
}

#[test]
fn iteration_on_the_hydraulic_plant_reaches_five_percent_on_compact_28() {
    let errors = iterate_on_plant(&target("compact-28", 12.0), 6);
    assert!(errors[0] > 5.0 && *errors.last().unwrap() <= 5.0, "{errors:?}");
}

#[test]
fn iteration_on_the_hydraulic_plant_reaches_three_percent_on_travel() {
    let errors = iterate_on_plant(&target("travel", 12.0), 6);
    assert!(*errors.last().unwrap() <= 3.0, "{errors:?}");
}
