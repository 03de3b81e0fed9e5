//! The shaker-rig description (`rig/shaker-4post.toml`): actuator
//! positions and limits, the setpoint mode, the watchdog timeouts and the
//! emulator's plant settings. Errors name the file, line and key.
//!
//! Pure: text in, a validated description out.

use super::doc::{Check, TomlDoc};
use super::error::ConfigError;
use crate::rig::limiter::Limits;

/// The shipped four-poster rig, used when a launch file names none.
pub const EMBEDDED_SHAKER: &str = include_str!("../../rig/shaker-4post.toml");

pub use crate::rig::description::{Actuator, EmulatorSettings, Plant, SetpointMode, ShakerRig};
use crate::rig::hydraulic::HydraulicSettings;

/// The rig description in `file`, or the shipped four-poster without one.
pub fn load_shaker(file: Option<&std::path::Path>) -> Result<ShakerRig, ConfigError> {
    match file {
        Some(p) => parse_shaker(&p.display().to_string(), &super::rig::read_file(p)?),
        None => parse_shaker("rig/shaker-4post.toml (embedded)", EMBEDDED_SHAKER),
    }
}

/// Parses and validates a rig description.
// Long by design: the file's keys in file order, each read, checked and
// named in its error once; split up, the schema would scatter.
/// `plant` and, for a hydraulic one, its keys (each with its default; with
/// an ideal plant they are unread, so `finish` names them as unknown).
fn plant(e: &super::doc::Section) -> Result<Plant, ConfigError> {
    let hydraulic = e.has("plant") && e.choice("plant", &["ideal", "hydraulic"])? == "hydraulic";
    if !hydraulic {
        return Ok(Plant::Ideal);
    }
    let mut h = HydraulicSettings::default();
    if e.has("valve_hz") {
        h.valve_hz = e.checked("valve_hz", "Hz", Check::Within(1.0, 1000.0))?;
    }
    if e.has("oil_column_hz") {
        h.oil_column_hz = e.checked("oil_column_hz", "Hz", Check::Within(1.0, 500.0))?;
    }
    if e.has("oil_column_damping") {
        h.oil_column_damping = e.checked("oil_column_damping", "", Check::Within(0.01, 2.0))?;
    }
    if e.has("moving_mass_kg") {
        h.moving_mass_kg = e.checked("moving_mass_kg", "kg", Check::Within(1.0, 10_000.0))?;
    }
    Ok(Plant::Hydraulic(h))
}

pub fn parse_shaker(file: &str, text: &str) -> Result<ShakerRig, ConfigError> {
    let doc = TomlDoc::parse(file, text)?;
    let root = doc.root();
    let r = root.table("rig")?;
    let name = r.string("name")?;
    let setpoint_mode = match r.choice("setpoint_mode", &["displacement", "displacement+feedforward"])?.as_str() {
        "displacement" => SetpointMode::Displacement,
        _ => SetpointMode::DisplacementFeedforward,
    };
    let heartbeat_timeout_s = r.checked("heartbeat_timeout_s", "s", Check::Within(0.002, 10.0))?;
    let fault_ramp_s =
        if r.has("fault_ramp_s") { r.checked("fault_ramp_s", "s", Check::Within(0.01, 10.0))? } else { 0.5 };
    let fade_s = if r.has("fade_s") { r.checked("fade_s", "s", Check::Within(0.0, 60.0))? } else { 2.0 };
    let max_consecutive_rig_errors =
        if r.has("max_consecutive_rig_errors") { r.count("max_consecutive_rig_errors", 1000)? as u32 } else { 5 };
    let feedback_timeout_s = if r.has("feedback_timeout_s") {
        r.checked("feedback_timeout_s", "s", Check::Within(0.002, 10.0))?
    } else {
        0.05
    };
    let max_consecutive_overruns =
        if r.has("max_consecutive_overruns") { r.count("max_consecutive_overruns", 1_000_000)? as u32 } else { 10 };
    r.finish()?;

    let sections = root.tables("actuator")?;
    if sections.len() != 4 {
        return Err(ConfigError::NonPhysical {
            file: file.into(),
            line: sections.last().map(|s| s.line()).unwrap_or(1),
            key: "actuator".into(),
            value: sections.len().to_string(),
            why: "a four-poster rig has exactly four [[actuator]] tables, one under each cab mount, in mount order"
                .into(),
        });
    }
    let mut actuators = Vec::with_capacity(4);
    for a in &sections {
        let x_m = a.checked("x_m", "m", Check::Within(-5.0, 5.0))?;
        let y_m = a.checked("y_m", "m", Check::Within(-5.0, 5.0))?;
        let stroke_m = a.checked("stroke_m", "m", Check::Within(1e-4, 1.0))?;
        let max_velocity_m_s = a.checked("max_velocity_m_s", "m/s", Check::Within(1e-3, 20.0))?;
        let max_accel_m_s2 = a.checked("max_accel_m_s2", "m/s²", Check::Within(1e-2, 2000.0))?;
        let max_force_n = a.checked("max_force_n", "N", Check::Positive)?;
        let bandwidth_hz = a.checked("bandwidth_hz", "Hz", Check::Within(0.1, 500.0))?;
        a.finish()?;
        actuators.push(Actuator {
            x_m,
            y_m,
            limits: Limits { stroke_m, max_velocity_m_s, max_accel_m_s2 },
            max_force_n,
            bandwidth_hz,
        });
    }

    let mut emulator = EmulatorSettings {
        plant: Plant::Ideal,
        transport_delay_s: 0.002,
        damping_ratio: 0.7,
        sensor_noise_m_s2: 0.02,
        seed: 7,
        heartbeat_period_s: 0.02,
        feedback_period_s: 0.01,
    };
    if root.has("emulator") {
        let e = root.table("emulator")?;
        emulator.plant = plant(&e)?;
        if e.has("transport_delay_s") {
            emulator.transport_delay_s = e.checked("transport_delay_s", "s", Check::Within(0.0, 0.2))?;
        }
        if e.has("damping_ratio") {
            emulator.damping_ratio = e.checked("damping_ratio", "", Check::Within(0.05, 5.0))?;
        }
        if e.has("sensor_noise_m_s2") {
            emulator.sensor_noise_m_s2 = e.checked("sensor_noise_m_s2", "m/s²", Check::Within(0.0, 10.0))?;
        }
        if e.has("seed") {
            emulator.seed = e.count("seed", u64::MAX)?;
        }
        if e.has("heartbeat_period_s") {
            emulator.heartbeat_period_s = e.checked("heartbeat_period_s", "s", Check::Within(0.001, 10.0))?;
        }
        if e.has("feedback_period_s") {
            emulator.feedback_period_s = e.checked("feedback_period_s", "s", Check::Within(0.001, 1.0))?;
        }
        e.finish()?;
    }
    root.finish()?;

    let rig = ShakerRig {
        file: file.into(),
        name,
        setpoint_mode,
        heartbeat_timeout_s,
        fault_ramp_s,
        fade_s,
        max_consecutive_rig_errors,
        feedback_timeout_s,
        max_consecutive_overruns,
        actuators: [actuators[0], actuators[1], actuators[2], actuators[3]],
        emulator,
    };
    // The ramp to neutral must be possible inside the limits: the bridge
    // plans it over 80 % of fault_ramp_s and leaves the rest as margin.
    let need = rig.worst_return_time_s();
    if need > 0.8 * fault_ramp_s {
        return Err(ConfigError::NonPhysical {
            file: file.into(),
            line: 1,
            key: "rig.fault_ramp_s".into(),
            value: format!("{fault_ramp_s} s"),
            why: format!(
                "a full half stroke needs {need:.3} s to return to neutral at the actuator limits; fault_ramp_s must be at least {:.3} s",
                need / 0.8
            ),
        });
    }
    // The feedback age is also read from the echoed 8-bit SetpointTick,
    // which is unambiguous only below half its 256-tick wrap (at 1 kHz).
    if feedback_timeout_s > 0.127 {
        return Err(ConfigError::NonPhysical {
            file: file.into(),
            line: 1,
            key: "rig.feedback_timeout_s".into(),
            value: format!("{feedback_timeout_s} s"),
            why: "must be at most 0.127 s: the echoed 8-bit SetpointTick tells feedback age only up to 127 ticks at 1 kHz".into(),
        });
    }
    if rig.emulator.heartbeat_period_s >= heartbeat_timeout_s {
        return Err(ConfigError::NonPhysical {
            file: file.into(),
            line: 1,
            key: "emulator.heartbeat_period_s".into(),
            value: format!("{} s", rig.emulator.heartbeat_period_s),
            why: format!("must be shorter than rig.heartbeat_timeout_s = {heartbeat_timeout_s} s"),
        });
    }
    Ok(rig)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_rig_parses() {
        let r = parse_shaker("rig/shaker-4post.toml", EMBEDDED_SHAKER).unwrap();
        assert_eq!(r.actuators.len(), 4);
        assert_eq!(r.setpoint_mode, SetpointMode::DisplacementFeedforward);
        assert!(r.worst_return_time_s() < 0.8 * r.fault_ramp_s);
        assert_eq!(r.emulator.plant, Plant::Ideal);
    }

    #[test]
    fn the_shipped_hydraulic_rig_parses_and_its_keys_need_the_hydraulic_plant() {
        let text = include_str!("../../rig/shaker-4post-hydraulic.toml");
        let r = parse_shaker("h.toml", text).unwrap();
        let Plant::Hydraulic(h) = r.emulator.plant else { panic!("{:?}", r.emulator.plant) };
        assert_eq!((h.valve_hz, h.oil_column_hz, h.oil_column_damping), (60.0, 18.0, 0.15));
        assert_eq!(r.setpoint_mode, SetpointMode::Displacement);
        let e = parse_shaker("h.toml", &text.replace("plant = \"hydraulic\"", "plant = \"ideal\"")).unwrap_err();
        let e = e.to_string();
        assert!(e.starts_with("h.toml:") && e.contains("unknown key `emulator."), "{e}");
    }

    #[test]
    fn errors_name_file_line_and_key() {
        let bad = EMBEDDED_SHAKER.replacen("stroke_m = 0.10", "stroke_m = -0.10", 1);
        let e = parse_shaker("s.toml", &bad).unwrap_err().to_string();
        assert!(e.starts_with("s.toml:") && e.contains("actuator[1].stroke_m"), "{e}");
        let bad = EMBEDDED_SHAKER.replacen("bandwidth_hz = 40.0", "bandwidth_hz = 40.0\nbandwith = 3", 1);
        let e = parse_shaker("s.toml", &bad).unwrap_err().to_string();
        assert!(e.contains("unknown key `actuator[1].bandwith`"), "{e}");
        let bad = EMBEDDED_SHAKER.replacen("fault_ramp_s = 0.5", "fault_ramp_s = 0.05", 1);
        let e = parse_shaker("s.toml", &bad).unwrap_err().to_string();
        assert!(e.contains("rig.fault_ramp_s") && e.contains("at least"), "{e}");
        let cut = EMBEDDED_SHAKER.rsplit_once("[[actuator]]").unwrap().0;
        let e = parse_shaker("s.toml", cut).unwrap_err().to_string();
        assert!(e.contains("exactly four"), "{e}");
    }
}
