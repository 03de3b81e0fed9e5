//! Adapters and I/O threads: the bus transport trait with its threads (TX,
//! RX, candump logging) and the record writers. Nothing here runs on the
//! real-time thread; the loop reaches it only through lock-free queues.

pub mod bridge;
pub mod bus;
pub mod mcap_rec;
#[cfg(feature = "socketcan")]
pub mod socketcan;
pub mod zenoh_bus;
pub mod zenoh_io;
