//! roller-hil: a real-time hardware-in-the-loop bridge for ride vibration of
//! a single-drum vibratory roller (XS120 class).
//!
//! `MODEL.md §N` in comments cites the physics contract, kept in the
//! repository as `docs/MODEL.md`; `docs/model.md` explains what the code
//! implements of it.
//!
//! Module map (see `ARCHITECTURE.md`). Pure cores, which touch no OS, clock
//! or socket:
//! - [`model`]: the 11-DOF ride model of `MODEL.md`.
//! - [`analysis`]: signal analysis (PSD, ISO 2631-1, kinematics, ensembles).
//! - [`rig`]: shaker-rig control (limiter, state machine, watchdogs, emulator plant).
//! - [`can`]: the DBC codec, E2E, candump and tunnel formats (plus the SocketCAN adapter).
//! - [`record`], [`csvout`]: the named-column CSV record in and out.
//! - [`batch`]: offline runs and parallel ensembles over terrain seeds.
//!
//! Configuration and wiring:
//! - [`config`]: rig, scenario, launch and shaker files into typed parameters.
//! - [`session`]: builds simulators, and the real-time session's lifecycle
//!   (open → start → run → stop) over its parts.
//!
//! Edges:
//! - [`rt`]: the fixed-rate loop, its pacing and real-time setup.
//! - [`io`]: bus transports, zenoh, MCAP recording and recovery.
//! - [`replay`]: recordings, candump logs and CSVs as time-ordered events.
//! - [`report`]: JSON, plots and the validation report.
//!
//! [`fuzzing`] holds the fuzz targets' bodies (`fuzz/`); it is not an API.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod analysis;
pub mod batch;
pub mod can;
pub mod config;
pub mod csvout;
#[doc(hidden)]
pub mod fuzzing;
pub mod io;
pub mod model;
pub mod record;
pub mod replay;
pub mod report;
pub mod rig;
pub mod rt;
#[cfg(feature = "net")]
pub mod session;
