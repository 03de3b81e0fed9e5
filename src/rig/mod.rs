//! Shaker-rig control: the setpoint limiter, the rig state machine, the
//! controller that turns model motion into safe setpoints (watchdogs, fade
//! and fault ramps), the mapping of all of it onto DBC frames, and the rig
//! emulator's plant. All pure: no clock, no socket.

pub mod controller;
pub mod description;
pub mod emulator;
pub mod limiter;
pub mod link;
pub mod state;
