//! Shaker-rig control: the setpoint limiter, the rig state machine, the
//! controller that turns model motion into safe setpoints (watchdogs, fade
//! and fault ramps), and the rig emulator's plant. All pure: no clock, no
//! socket, no frames (their mapping onto the DBC is `can::rig_link` and
//! `can::rig_tx`).

pub mod controller;
pub mod description;
pub mod drive;
pub mod emulator;
pub mod hydraulic;
pub mod limiter;
pub mod state;
