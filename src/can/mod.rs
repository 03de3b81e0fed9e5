//! CAN: the DBC codec and E2E protection (pure), the fixed-size frame, the
//! candump log format and the frame tunnel layout (pure), and the SocketCAN
//! transport (feature `socketcan`).

pub mod candump;
pub mod dbc;
pub mod e2e;
pub mod frame;
pub mod inputs;
pub mod outputs;
#[cfg(feature = "socketcan")]
pub mod socketcan_io;
pub mod tunnel;

pub use frame::Frame;
