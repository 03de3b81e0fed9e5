//! Pure signal analysis: Welch PSD and cab kinematics from floor sensors.
//!
//! Plain slices in, numbers out. No I/O, no clock, no global state.

pub mod calibration;
pub mod channels;
pub mod compare;
pub mod ensemble;
pub mod fit;
pub mod frf;
pub mod kinematics;
pub mod live;
pub mod metrics;
pub mod objective;
pub mod peaks;
pub mod psd;
pub mod record;
pub mod weighting;
