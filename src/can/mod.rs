//! CAN, pure: the DBC codec and E2E protection, the fixed-size frame, the
//! candump log format, the frame tunnel layout, input validation and the
//! bridge's frame schedule. The transports (SocketCAN, CAN over zenoh) are
//! adapters in `io`.

pub mod candump;
pub mod dbc;
pub mod e2e;
pub mod frame;
pub mod inputs;
pub mod outputs;
pub mod rig_link;
pub mod rig_tx;
pub mod tunnel;

pub use frame::Frame;
