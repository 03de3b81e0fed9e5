//! The per-tick CSV record written by `simulate`.
//!
//! Floats are written in Rust's shortest round-trip form, so the file holds
//! the exact bits the model produced and a golden digest of it is meaningful.
//! Formatting appends to a caller-owned buffer; nothing here does I/O.

use std::fmt::Write;

use crate::model::TickOutputs;

/// The required leading columns, exactly as the issue specifies them.
pub const REQUIRED_HEADER: &str = "t_s,seat_accel_m_s2,cab_pitch_accel_rad_s2,cab_roll_accel_rad_s2,floor1_accel_m_s2,floor2_accel_m_s2,floor3_accel_m_s2,floor4_accel_m_s2";

/// The full header: required columns, then rear-frame motion under each
/// mount (rig setpoints), soil forces and phases, tyre forces, exciter.
pub fn header() -> String {
    let mut h = String::from(REQUIRED_HEADER);
    for q in ["disp_m", "vel_m_s", "accel_m_s2"] {
        for i in 1..=4 {
            let _ = write!(h, ",rf_mount{i}_{q}");
        }
    }
    h.push_str(",drum_soil1_force_n,drum_soil2_force_n,drum_phase1,drum_phase2");
    h.push_str(",tyre1_force_n,tyre2_force_n,tyre1_hop,tyre2_hop,exciter_force_n");
    h
}

/// Decimal places needed to print `t = k·dt` exactly enough to be unique.
pub fn time_decimals(dt_s: f64) -> usize {
    let mut d = 0;
    while d < 9 && ((dt_s * 10f64.powi(d as i32)).round() - dt_s * 10f64.powi(d as i32)).abs() > 1e-9 {
        d += 1;
    }
    d
}

/// Appends one record (with newline) to `buf`.
pub fn push_row(buf: &mut String, o: &TickOutputs, t_decimals: usize) {
    let _ = write!(buf, "{:.*}", t_decimals, o.t_s);
    let mut f = |v: f64| {
        let _ = write!(buf, ",{v:e}");
    };
    f(o.seat_accel_m_s2);
    f(o.cab_pitch_accel_rad_s2);
    f(o.cab_roll_accel_rad_s2);
    o.floor_accel_m_s2.iter().for_each(|&v| f(v));
    o.rf_mount_disp_m.iter().for_each(|&v| f(v));
    o.rf_mount_vel_m_s.iter().for_each(|&v| f(v));
    o.rf_mount_accel_m_s2.iter().for_each(|&v| f(v));
    o.forces.drum_soil_n.iter().for_each(|&v| f(v));
    let _ = write!(buf, ",{},{}", o.drum_phase[0].code(), o.drum_phase[1].code());
    let _ = write!(buf, ",{:e},{:e}", o.forces.tyre_n[0], o.forces.tyre_n[1]);
    let _ = write!(buf, ",{},{}", o.tyre_hop[0] as u8, o.tyre_hop[1] as u8);
    let _ = writeln!(buf, ",{:e}", o.forces.exciter_n);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_starts_with_the_required_columns_and_rows_match_it() {
        let h = header();
        assert!(h.starts_with(REQUIRED_HEADER));
        let mut row = String::new();
        push_row(&mut row, &TickOutputs { t_s: 1.234, ..Default::default() }, 3);
        assert_eq!(row.trim_end().split(',').count(), h.split(',').count());
        assert!(row.starts_with("1.234,"));
        assert_eq!(time_decimals(1e-3), 3);
        assert_eq!(time_decimals(2.5e-4), 5);
    }
}
