//! roller-hil: a real-time hardware-in-the-loop bridge for ride vibration of
//! a single-drum vibratory roller (XS120 class).
//!
//! Module map (see `ARCHITECTURE.md`):
//! - [`model`]: the pure 11-DOF ride model of `MODEL.md`.
//! - [`analysis`]: pure signal analysis (PSD, cab kinematics).
//! - [`config`]: rig and scenario files into typed parameters.
//! - [`session`]: builds a ready-to-step simulator from configuration.
//! - [`csvout`]: the 1 kHz CSV record format of `simulate`.

pub mod analysis;
pub mod rt;
pub mod can;
pub mod config;
pub mod csvout;
pub mod io;
pub mod model;
pub mod report;
pub mod record;
pub mod replay;
pub mod rig;
pub mod session;
