//! Adapters: the bus transport trait and its threads (TX, RX, candump
//! logging), the transports (SocketCAN, CAN over zenoh), zenoh, the MCAP
//! recorder and recovery, and the lab's TLS certificates. One part runs on the real-time thread:
//! `bridge::QueueIo`, the loop's `TickIo`, which touches only wait-free
//! rings and atomics; everything else runs on I/O threads the loop reaches
//! through those rings.

pub mod bridge;
pub mod bus;
pub mod drive_files;
#[cfg(feature = "net")]
pub mod foxglove;
#[cfg(feature = "net")]
pub mod lab_certs;
pub mod mcap_read;
pub mod mcap_rec;
pub mod mcap_recover;
#[cfg(feature = "socketcan")]
pub mod socketcan;
#[cfg(feature = "net")]
pub mod zenoh_bus;
#[cfg(feature = "net")]
pub mod zenoh_io;
pub mod zenoh_wire;
