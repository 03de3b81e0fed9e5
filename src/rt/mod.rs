//! The fixed-rate loop: pacing arithmetic (pure), statistics, the clock and
//! real-time setup, and the loop itself, which sees only a [`TickIo`] and
//! fixed-size records.

pub mod clock;
pub mod pacing;
pub mod ring;
pub mod runloop;
pub mod setup;
pub mod stats;
