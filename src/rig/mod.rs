//! Shaker-rig control (issue 6, in progress): the setpoint limiter and the
//! rig state machine, both pure. The watchdog, the fade ramps, the CAN/zenoh
//! command path and the rig emulator are not built yet.

pub mod limiter;
pub mod state;
