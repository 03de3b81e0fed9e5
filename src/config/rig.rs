//! Rig, terrain-class and scenario files → model parameter types.
//!
//! Parsing is pure (text in, typed values out); only [`read_file`] touches
//! the file system. The embedded presets are the files under `rig/`, compiled
//! in so that the binary runs anywhere without a checkout.

use super::doc::{Check, Section, TomlDoc};
use super::error::ConfigError;
use crate::model::fastmath::NumericsKind;
use crate::model::params::*;

/// `rig/xs120.toml`, compiled in.
pub const EMBEDDED_RIG: &str = include_str!("../../rig/xs120.toml");
/// `rig/terrain.toml`, compiled in.
pub const EMBEDDED_TERRAIN: &str = include_str!("../../rig/terrain.toml");
/// The scenario presets of MODEL.md §11, compiled in.
pub const EMBEDDED_SCENARIOS: [(&str, &str); 3] = [
    ("travel", include_str!("../../rig/scenarios/travel.toml")),
    ("compact-28", include_str!("../../rig/scenarios/compact-28.toml")),
    ("compact-35", include_str!("../../rig/scenarios/compact-35.toml")),
];

/// Reads a file to a string, naming it on failure.
pub fn read_file(path: &std::path::Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Io { file: path.display().to_string(), source })
}

const KG: &str = "kg";
const KGM2: &str = "kg*m^2";
const M: &str = "m";
const N_M: &str = "N/m";
const NS_M: &str = "N*s/m";
const NS2_M2: &str = "N*s^2/m^2";
const ONE: &str = "1";

fn spring(s: &Section, k: &str, c: &str) -> Result<SpringDamper, ConfigError> {
    Ok(SpringDamper { k_n_m: s.quantity(k, N_M, Check::Positive)?, c_n_s_m: s.quantity(c, NS_M, Check::NonNegative)? })
}

fn roll(s: &Section) -> Result<Roll, ConfigError> {
    Ok(Roll {
        radius_m: s.quantity("radius", M, Check::Positive)?,
        width_m: s.quantity("width", M, Check::Positive)?,
        slip: s.quantity("slip", ONE, Check::Within(0.0, 1.0))?,
    })
}

fn cab_mount(s: &Section) -> Result<CabMount, ConfigError> {
    let m = CabMount {
        k_r_n_m: s.quantity("k_r", N_M, Check::Positive)?,
        c_r_n_s_m: s.quantity("c_r", NS_M, Check::NonNegative)?,
        c_f_n_s2_m2: s.quantity("c_f", NS2_M2, Check::NonNegative)?,
        k_e_n_m: s.quantity("k_e", N_M, Check::Positive)?,
        k_v_n_m: s.quantity("k_v", N_M, Check::Positive)?,
        air_mass_kg: s.quantity("m_air", KG, Check::Positive)?,
        c_beta_n_s2_m2: s.quantity("c_beta", NS2_M2, Check::NonNegative)?,
    };
    s.finish()?;
    Ok(m)
}

/// Collects every sub-table of `s` through `f`, in sorted key order.
fn named<T>(s: &Section, f: impl Fn(&Section) -> Result<T, ConfigError>) -> Result<Vec<(String, T)>, ConfigError> {
    let mut out = Vec::new();
    for key in s.keys() {
        let t = s.table(&key)?;
        let v = f(&t)?;
        t.finish()?;
        out.push((key, v));
    }
    Ok(out)
}

/// Parses a rig description (the format of `rig/xs120.toml`).
// Long by design: the file's keys in file order, each read, checked and
// named in its error once; split up, the schema would scatter.
pub fn parse_rig(file: &str, text: &str) -> Result<Params, ConfigError> {
    let doc = TomlDoc::parse(file, text)?;
    let root = doc.root();

    let meta = root.table("meta")?;
    meta.string("name")?;
    meta.opt_string("description")?;
    meta.finish()?;

    let grav = root.table("gravity")?;
    let g_m_s2 = grav.quantity("g", "m/s^2", Check::Positive)?;
    grav.finish()?;

    let m = root.table("masses")?;
    let i = root.table("inertias")?;
    let bodies = Bodies {
        m_s_kg: m.quantity("m_s", KG, Check::Positive)?,
        m_c_kg: m.quantity("m_c", KG, Check::Positive)?,
        m_ff_kg: m.quantity("m_ff", KG, Check::Positive)?,
        m_rf_kg: m.quantity("m_rf", KG, Check::Positive)?,
        m_d_kg: m.quantity("m_d", KG, Check::Positive)?,
        i_cx_kg_m2: i.quantity("i_cx", KGM2, Check::Positive)?,
        i_cy_kg_m2: i.quantity("i_cy", KGM2, Check::Positive)?,
        i_rfx_kg_m2: i.quantity("i_rfx", KGM2, Check::Positive)?,
        i_rfy_kg_m2: i.quantity("i_rfy", KGM2, Check::Positive)?,
        i_ffx_kg_m2: i.quantity("i_ffx", KGM2, Check::Positive)?,
        i_dx_kg_m2: i.quantity("i_dx", KGM2, Check::Positive)?,
    };
    m.finish()?;
    i.finish()?;

    let l = root.table("lengths")?;
    let len = |k: &str| l.quantity(k, M, Check::Positive);
    let lengths = Lengths {
        b1_m: len("b1")?,
        b2_m: len("b2")?,
        b3_m: len("b3")?,
        b4_m: len("b4")?,
        b5_m: len("b5")?,
        b6_m: len("b6")?,
        b7_m: len("b7")?,
        l1_m: len("l1")?,
        l2_m: len("l2")?,
        l3_m: len("l3")?,
        l4_m: len("l4")?,
        l5_m: len("l5")?,
        l6_m: len("l6")?,
        l7_m: len("l7")?,
        l8_m: len("l8")?,
    };
    l.finish()?;

    let seat_t = root.table("seat")?;
    let seat = spring(&seat_t, "k_s", "c_s")?;
    seat_t.finish()?;
    let dm = root.table("drum_mounts")?;
    let drum_mount = spring(&dm, "k_d", "c_d")?;
    dm.finish()?;
    let ty = root.table("tyres")?;
    let tyre_spring = spring(&ty, "k_t", "c_t")?;
    let tyre = roll(&ty)?;
    ty.finish()?;
    let dr = root.table("drum")?;
    let drum = roll(&dr)?;
    dr.finish()?;
    let ar = root.table("articulation")?;
    let articulation = spring(&ar, "k_a", "c_a")?;
    ar.finish()?;

    let cm = root.table("cab_mounts")?;
    let cab_mount_front = cab_mount(&cm.table("front")?)?;
    let cab_mount_rear = cab_mount(&cm.table("rear")?)?;
    cm.finish()?;

    let bk = root.table("bekker")?;
    let shear_modulus_m = bk.quantity("shear_modulus", M, Check::Positive)?;
    bk.finish()?;

    let bekker_soils = named(&root.table("bekker_soils")?, |s| {
        Ok(BekkerSoil {
            n: s.quantity("n", ONE, Check::Within(0.1, 3.0))?,
            k_c: s.quantity("k_c", "N/m^(n+1)", Check::NonNegative)?,
            k_phi: s.quantity("k_phi", "N/m^(n+2)", Check::Positive)?,
            cohesion_pa: s.quantity("c", "Pa", Check::NonNegative)?,
            friction_angle_rad: s.quantity("phi", "deg", Check::Within(0.0, 89.0))?.to_radians(),
            shear_modulus_m,
        })
    })?;
    let elastoplastic_soils = named(&root.table("elastoplastic_soils")?, |s| {
        Ok(ElastoplasticSoil {
            k_sp_n_m: s.quantity("k_sp", N_M, Check::Positive)?,
            k_se_n_m: s.quantity("k_se", N_M, Check::Positive)?,
            c_se_n_s_m: s.quantity("c_se", NS_M, Check::Positive)?,
            renewal_length_m: s.quantity("renewal_length", M, Check::Positive)?,
        })
    })?;
    let exciters = named(&root.table("exciters")?, |s| {
        Ok(Exciter {
            frequency_hz: s.quantity("frequency", "Hz", Check::Positive)?,
            amplitude_n: s.quantity("amplitude", "N", Check::NonNegative)?,
        })
    })?;
    root.finish()?;

    Ok(Params {
        g_m_s2,
        bodies,
        lengths,
        seat,
        drum_mount,
        tyre_spring,
        articulation,
        tyre,
        drum,
        cab_mount_front,
        cab_mount_rear,
        bekker_soils,
        elastoplastic_soils,
        exciters,
    })
}

/// Terrain classes and synthesis settings (the format of `rig/terrain.toml`).
#[derive(Debug, Clone, PartialEq)]
pub struct TerrainCatalog {
    pub omega0_rad_m: f64,
    pub length_m: f64,
    pub harmonics: usize,
    pub grid_m: f64,
    pub coherence_a: f64,
    /// `(name, w0, S0 in m³)`.
    pub classes: Vec<(String, f64, f64)>,
}

/// Parses a terrain catalogue.
pub fn parse_terrain(file: &str, text: &str) -> Result<TerrainCatalog, ConfigError> {
    let doc = TomlDoc::parse(file, text)?;
    let root = doc.root();
    let syn = root.table("synthesis")?;
    let omega0_rad_m = syn.quantity("omega0", "rad/m", Check::Positive)?;
    let length_m = syn.quantity("length", M, Check::Positive)?;
    let harmonics = syn.count("harmonics", 1 << 20)? as usize;
    let grid_m = syn.quantity("grid", M, Check::Positive)?;
    let coherence_a = syn.quantity("coherence", ONE, Check::NonNegative)?;
    syn.finish()?;
    let classes = named(&root.table("classes")?, |s| {
        Ok((s.quantity("w0", ONE, Check::Within(0.5, 5.0))?, s.quantity("s0", "m^3", Check::Positive)?))
    })?
    .into_iter()
    .map(|(n, (w0, s0))| (n, w0, s0))
    .collect();
    root.finish()?;
    Ok(TerrainCatalog { omega0_rad_m, length_m, harmonics, grid_m, coherence_a, classes })
}

fn pick<T: Clone>(s: &Section, key: &str, list: &[(String, T)], extra: &[&str]) -> Result<Option<T>, ConfigError> {
    let mut names: Vec<&str> = list.iter().map(|(n, _)| n.as_str()).collect();
    names.extend_from_slice(extra);
    let chosen = s.choice(key, &names)?;
    Ok(list.iter().find(|(n, _)| *n == chosen).map(|(_, v)| v.clone()))
}

/// Parses a scenario preset against a rig and a terrain catalogue, so that
/// soil, terrain-class and exciter names are checked where they are written.
pub fn parse_scenario(file: &str, text: &str, rig: &Params, terrain: &TerrainCatalog) -> Result<Scenario, ConfigError> {
    let doc = TomlDoc::parse(file, text)?;
    let root = doc.root();
    let sc = root.table("scenario")?;
    let name = sc.string("name")?;
    let speed_m_s = sc.quantity("speed", "m/s", Check::Within(0.05, 10.0))?;
    let duration_s = sc.quantity("duration", "s", Check::Positive)?;
    let analysis_skip_s = sc.quantity("skip", "s", Check::NonNegative)?;
    let dt_tick_s = sc.quantity("tick", "s", Check::Within(1e-5, 0.1))?;
    let substeps = sc.count("substeps", 1000)? as u32;
    let s_offset_m = sc.quantity("s_offset", M, Check::NonNegative)?;
    let ramp_s = sc.quantity("ramp", "s", Check::Positive)?;
    let numerics = match sc.has("numerics") {
        true => NumericsKind::from_name(&sc.choice("numerics", &NumericsKind::NAMES)?).unwrap_or_default(),
        false => NumericsKind::default(),
    };
    sc.finish()?;

    let gr = root.table("ground")?;
    let drum_kind = gr.choice("drum", &["bekker", "adam_kopf"])?;
    let drum_ground = if drum_kind == "bekker" {
        DrumGround::Bekker(pick(&gr, "drum_soil", &rig.bekker_soils, &[])?.ok_or_else(|| unreachable_name(file))?)
    } else {
        DrumGround::AdamKopf(
            pick(&gr, "drum_soil", &rig.elastoplastic_soils, &[])?.ok_or_else(|| unreachable_name(file))?,
        )
    };
    let tyre_soil = pick(&gr, "tyre_soil", &rig.bekker_soils, &[])?.ok_or_else(|| unreachable_name(file))?;
    gr.finish()?;

    let te = root.table("terrain")?;
    let classes: Vec<(String, (f64, f64))> = terrain.classes.iter().map(|(n, w, s)| (n.clone(), (*w, *s))).collect();
    let (w0, s0) = pick(&te, "class", &classes, &[])?.ok_or_else(|| unreachable_name(file))?;
    let scale = te.quantity("roughness_scale", ONE, Check::NonNegative)?;
    te.finish()?;

    let ex = root.table("exciter")?;
    let exciter = pick(&ex, "preset", &rig.exciters, &["off"])?;
    ex.finish()?;
    root.finish()?;

    Ok(Scenario {
        name,
        speed_m_s,
        duration_s,
        analysis_skip_s,
        substeps,
        dt_tick_s,
        s_offset_m,
        ramp_s,
        drum_ground,
        tyre_soil,
        terrain: TerrainSpec {
            w0,
            s0_m3: s0 * scale,
            omega0_rad_m: terrain.omega0_rad_m,
            length_m: terrain.length_m,
            harmonics: terrain.harmonics,
            grid_m: terrain.grid_m,
            coherence_a: terrain.coherence_a,
        },
        exciter,
        numerics,
    })
}

// `choice` has already refused names outside the list, so this cannot happen;
// it is an error rather than a panic to keep the library free of unwraps.
fn unreachable_name(file: &str) -> ConfigError {
    ConfigError::Missing { file: file.to_string(), line: 0, key: "internal: name lookup".into() }
}

/// The embedded rig, terrain catalogue and a named embedded scenario.
pub fn embedded(scenario: &str) -> Result<(Params, TerrainCatalog, Scenario), ConfigError> {
    let rig = parse_rig("rig/xs120.toml (embedded)", EMBEDDED_RIG)?;
    let terrain = parse_terrain("rig/terrain.toml (embedded)", EMBEDDED_TERRAIN)?;
    let text = EMBEDDED_SCENARIOS.iter().find(|(n, _)| *n == scenario).map(|(_, t)| *t).ok_or_else(|| {
        ConfigError::UnknownName {
            file: "<command line>".into(),
            line: 0,
            key: "scenario".into(),
            name: scenario.into(),
            choices: EMBEDDED_SCENARIOS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", "),
        }
    })?;
    let sc = parse_scenario(&format!("rig/scenarios/{scenario}.toml (embedded)"), text, &rig, &terrain)?;
    Ok((rig, terrain, sc))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_presets_parse() {
        for (name, _) in EMBEDDED_SCENARIOS {
            let (rig, _, sc) = embedded(name).unwrap();
            assert_eq!(sc.name, name);
            assert!((rig.wheelbase_m() - 3.0).abs() < 1e-12);
        }
        let (_, _, c) = embedded("compact-28").unwrap();
        assert_eq!(c.exciter.unwrap().frequency_hz, 28.0);
        assert!(matches!(c.drum_ground, DrumGround::AdamKopf(_)));
        assert_eq!(c.substeps, 4);
    }

    fn edited(from: &str, to: &str) -> String {
        assert!(EMBEDDED_RIG.contains(from), "{from}");
        EMBEDDED_RIG.replacen(from, to, 1)
    }

    #[test]
    fn rig_errors_name_the_key() {
        let cases = [
            ("m_s  = { value = 85,", "m_s  = { value = -85,", "masses.m_s", "positive"),
            ("k_s = { value = 1.2e4,", "k_s = { value = 0,", "seat.k_s", "positive"),
            (
                "unit = \"kg\", source = \"paper Table 2\" }\nm_c",
                "unit = \"g\", source = \"paper Table 2\" }\nm_c",
                "masses.m_s",
                "unit",
            ),
            ("m_d  = { value = 4378, unit = \"kg\", source = \"paper Table 2\" }\n", "", "masses.m_d", "missing"),
            ("[seat]\n", "[seat]\nk_z = 3\n", "seat.k_z", "unknown"),
            ("l1 = { value = 0.383,", "l1 = { value = \"x\",", "lengths.l1.value", "a number"),
        ];
        for (from, to, key, what) in cases {
            let e = parse_rig("rig.toml", &edited(from, to)).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains(what), "{key}/{what}: {e}");
            assert!(e.starts_with("rig.toml:"), "{e}");
        }
    }

    #[test]
    fn scenario_names_are_checked() {
        let rig = parse_rig("r", EMBEDDED_RIG).unwrap();
        let terr = parse_terrain("t", EMBEDDED_TERRAIN).unwrap();
        let text = EMBEDDED_SCENARIOS[0].1.replace("class           = \"poor\"", "class = \"awful\"");
        let e = parse_scenario("s.toml", &text, &rig, &terr).unwrap_err().to_string();
        assert!(e.contains("terrain.class") && e.contains("awful") && e.contains("very_poor"), "{e}");
    }

    #[test]
    fn a_scenario_may_pin_its_numerics_and_defaults_to_fused() {
        let rig = parse_rig("r", EMBEDDED_RIG).unwrap();
        let terr = parse_terrain("t", EMBEDDED_TERRAIN).unwrap();
        let base = EMBEDDED_SCENARIOS[0].1;
        assert_eq!(parse_scenario("s.toml", base, &rig, &terr).unwrap().numerics, NumericsKind::Fused);
        let pin = |v: &str| base.replacen("[scenario]\n", &format!("[scenario]\nnumerics = \"{v}\"\n"), 1);
        assert_eq!(parse_scenario("s.toml", &pin("msun"), &rig, &terr).unwrap().numerics, NumericsKind::Msun);
        assert_eq!(parse_scenario("s.toml", &pin("fused"), &rig, &terr).unwrap().numerics, NumericsKind::Fused);
        let e = parse_scenario("s.toml", &pin("fast"), &rig, &terr).unwrap_err().to_string();
        assert!(e.starts_with("s.toml:") && e.contains("numerics") && e.contains("msun"), "{e}");
    }
}
