//! Property tests: invariants that must hold for any input.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use proptest::prelude::*;
use roller_hil::analysis::kinematics::{FloorKinematics, SensorXY};
use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::config::rig;
use roller_hil::model::Terrain;
use roller_hil::model::bekker::{Gl12, drum_half_force, tyre_force};
use roller_hil::model::fastmath::{Fused, Msun, Numerics};
use roller_hil::model::params::{BekkerSoil, Roll};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// A finite value on any signal of the shipped DBC decodes finite: a
    /// saturated sensor is not "signal not available" (CI fault: a clamp
    /// onto the SNA code read as NaN).
    #[test]
    fn finite_values_never_decode_as_sna(pick in 0usize..10_000, v in prop_oneof![-1e9f64..1e9, -100.0f64..100.0]) {
        let db = Database::parse("dbc", EMBEDDED_DBC).unwrap();
        let m = &db.messages[pick % db.messages.len()];
        prop_assume!(!m.signals.is_empty());
        let k = (pick / db.messages.len()) % m.signals.len();
        let mut vals = vec![0.0; m.signals.len()];
        vals[k] = v;
        let (f, _) = m.encode(&vals, 0);
        let mut out = vec![0.0; m.signals.len()];
        m.decode(f.payload(), &mut out);
        prop_assert!(out[k].is_finite(), "{}.{} = {v} decoded as {}", m.name, m.signals[k].name, out[k]);
    }

    /// Any text given as a terrain file yields a profile or an error, never a panic.
    #[test]
    fn terrain_csv_never_panics(text in "[-0-9a-z.,\\n ]{0,200}") {
        let _ = Terrain::from_csv("p.csv", &format!("s_m,left_m,right_m\n{text}"));
        let _ = Terrain::from_csv("p.csv", &text);
    }

    /// Damaging the rig file anywhere gives an error naming the file, or parses.
    #[test]
    fn rig_file_damage_is_reported(pos in 0usize..rig::EMBEDDED_RIG.len(), junk in "[-=\\[\\]{}\"a-z0-9. ]{1,4}") {
        let mut text = rig::EMBEDDED_RIG.to_string();
        let pos = (0..=pos).rev().find(|&p| text.is_char_boundary(p)).unwrap_or(0);
        text.insert_str(pos, &junk);
        if let Err(e) = rig::parse_rig("r.toml", &text) {
            prop_assert!(e.to_string().starts_with("r.toml:"), "{}", e);
        }
    }

    /// Soil force never decreases as the drum or tyre sinks deeper.
    #[test]
    fn bekker_force_is_monotone_in_sinkage(
        n in 0.5f64..1.5, k_phi in 1e5f64..1e7, c in 0.0f64..1e4, phi in 0.0f64..0.7,
        z in 0.0f64..0.15, dz in 1e-5f64..0.01, delta in 0.0f64..0.1,
    ) {
        let gl = Gl12::new();
        let soil = BekkerSoil { n, k_c: 60.0, k_phi, cohesion_pa: c, friction_angle_rad: phi, shear_modulus_m: 0.025 };
        let drum = Roll { radius_m: 0.76, width_m: 2.13, slip: 0.1 };
        let tyre = Roll { radius_m: 0.8, width_m: 0.59, slip: 0.1 };
        let t = phi.tan();
        for (numerics, [drum_a, drum_b, tyre_a, tyre_b]) in [
            ("msun", forces::<Msun>(&gl, &soil, t, (&drum, &tyre), z, dz, delta)),
            ("fused", forces::<Fused>(&gl, &soil, t, (&drum, &tyre), z, dz, delta)),
        ] {
            prop_assert!(drum_a >= 0.0 && drum_b >= drum_a * (1.0 - 1e-12), "{}: drum {} -> {}", numerics, drum_a, drum_b);
            prop_assert!(tyre_a >= 0.0 && tyre_b >= tyre_a * (1.0 - 1e-12), "{}: tyre {} -> {}", numerics, tyre_a, tyre_b);
        }
    }

    /// Pair formulas and plane fit recover any rigid cab motion.
    #[test]
    fn kinematics_recover_rigid_motion(h in -20.0f64..20.0, p in -20.0f64..20.0, r in -20.0f64..20.0) {
        let xy = [(-0.1, -0.7), (-0.1, 0.68), (0.524, -0.7), (0.524, 0.68)];
        let k = FloorKinematics::new(xy.map(|(x, y)| SensorXY { x_m: x, y_m: y })).unwrap();
        let a = xy.map(|(x, y)| h + x * p + y * r);
        let (pp, rr) = k.pairs(&a);
        prop_assert!((pp - p).abs() < 1e-9 && (rr - r).abs() < 1e-9);
        let f = k.fit(&a);
        prop_assert!((f.pitch_rad_s2 - p).abs() < 1e-9 && (f.roll_rad_s2 - r).abs() < 1e-9 && f.residual_rms_m_s2 < 1e-9);
    }
}

/// Drum and tyre forces at sinkage `z` and `z + dz`, in numerics `M`.
fn forces<M: Numerics>(
    gl: &Gl12,
    soil: &BekkerSoil,
    tan_phi: f64,
    (drum, tyre): (&Roll, &Roll),
    z: f64,
    dz: f64,
    delta: f64,
) -> [f64; 4] {
    [
        drum_half_force::<M>(gl, soil, tan_phi, drum, z, |_| 0.0),
        drum_half_force::<M>(gl, soil, tan_phi, drum, z + dz, |_| 0.0),
        tyre_force::<M>(gl, soil, tan_phi, tyre, z, delta, |_| 0.0),
        tyre_force::<M>(gl, soil, tan_phi, tyre, z + dz, delta, |_| 0.0),
    ]
}
