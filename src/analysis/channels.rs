//! The ride channels, defined once: the seven signals the model sends and a
//! rig measures, with their CSV column, their topic (an MCAP topic, and a
//! zenoh key under `roller/<rig-id>`), unit and ISO 2631-1 weighting, and
//! the topics of their measured counterparts. zenoh, the MCAP recorder, the
//! live comparison and offline ensembles all read this table.
//!
//! Pure data; the order is the order of every per-channel array.

use super::weighting::Weighting;
use crate::model::TickOutputs;

/// One ride channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Channel {
    /// CSV column (`simulate`, `analyze`), with its unit in the name.
    pub column: &'static str,
    /// MCAP topic; the zenoh key is `roller/<rig-id>` followed by it.
    pub topic: &'static str,
    pub unit: &'static str,
    /// ISO 2631-1 weighting of the comfort figures.
    pub weighting: Weighting,
    /// Topic of the rig's measurement of it (floors: the sensors; pitch and
    /// roll: derived from them); `None` for the seat, which the rig sends
    /// on CAN only.
    pub measured_topic: Option<&'static str>,
}

const fn ch(
    column: &'static str,
    topic: &'static str,
    unit: &'static str,
    weighting: Weighting,
    measured_topic: Option<&'static str>,
) -> Channel {
    Channel { column, topic, unit, weighting, measured_topic }
}

/// Seat, cab pitch and roll, floors 1–4 (1, 2 front; 1, 3 side 1).
pub const RIDE: [Channel; 7] = [
    ch("seat_accel_m_s2", "/seat/accel", "m/s²", Weighting::Wk, None),
    ch("cab_pitch_accel_rad_s2", "/cab/pitch_accel", "rad/s²", Weighting::We, Some("/measured/cab/pitch_accel")),
    ch("cab_roll_accel_rad_s2", "/cab/roll_accel", "rad/s²", Weighting::We, Some("/measured/cab/roll_accel")),
    ch("floor1_accel_m_s2", "/cab/floor/1/accel", "m/s²", Weighting::Wk, Some("/measured/floor/1/accel")),
    ch("floor2_accel_m_s2", "/cab/floor/2/accel", "m/s²", Weighting::Wk, Some("/measured/floor/2/accel")),
    ch("floor3_accel_m_s2", "/cab/floor/3/accel", "m/s²", Weighting::Wk, Some("/measured/floor/3/accel")),
    ch("floor4_accel_m_s2", "/cab/floor/4/accel", "m/s²", Weighting::Wk, Some("/measured/floor/4/accel")),
];

/// The CSV columns of [`RIDE`], in order.
pub const COLUMNS: [&str; 7] = {
    let mut out = [""; 7];
    let mut i = 0;
    while i < 7 {
        out[i] = RIDE[i].column;
        i += 1;
    }
    out
};

/// The topics of [`RIDE`], in order.
pub const TOPICS: [&str; 7] = {
    let mut out = [""; 7];
    let mut i = 0;
    while i < 7 {
        out[i] = RIDE[i].topic;
        i += 1;
    }
    out
};

/// Topics of the measured inputs: floor sensors 1..4, then the pitch and
/// roll derived from them (the order the loop's measured record keeps).
pub const MEASURED_TOPICS: [&str; 6] = {
    let order = [3, 4, 5, 6, 1, 2];
    let mut out = [""; 6];
    let mut i = 0;
    while i < 6 {
        out[i] = match RIDE[order[i]].measured_topic {
            Some(t) => t,
            None => "",
        };
        i += 1;
    }
    out
};

/// The values of [`RIDE`] in one tick's outputs, in order.
pub fn values(o: &TickOutputs) -> [f64; 7] {
    let f = o.floor_accel_m_s2;
    [o.seat_accel_m_s2, o.cab_pitch_accel_rad_s2, o.cab_roll_accel_rad_s2, f[0], f[1], f[2], f[3]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::record::{FLOORS, PITCH, ROLL, default_weighting};

    #[test]
    fn the_table_agrees_with_the_analysis_names_and_weightings() {
        assert_eq!(COLUMNS[1..3], [PITCH, ROLL]);
        assert_eq!(COLUMNS[3..], FLOORS);
        for c in RIDE {
            assert_eq!(c.weighting, default_weighting(c.column), "{}", c.column);
            assert!(c.topic.starts_with('/') && c.measured_topic.is_none_or(|t| t.starts_with("/measured/")));
        }
        assert_eq!(MEASURED_TOPICS[0], "/measured/floor/1/accel");
        assert_eq!(MEASURED_TOPICS[5], "/measured/cab/roll_accel");
    }

    #[test]
    fn values_follow_the_table_order() {
        let o = TickOutputs {
            seat_accel_m_s2: 1.0,
            cab_pitch_accel_rad_s2: 2.0,
            cab_roll_accel_rad_s2: 3.0,
            floor_accel_m_s2: [4.0, 5.0, 6.0, 7.0],
            ..Default::default()
        };
        assert_eq!(values(&o), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    }
}
