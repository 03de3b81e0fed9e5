//! Configuration: `rig/*.toml` and scenario presets into typed parameters.
//!
//! Errors name the file, line and key. Nothing here holds a default value for
//! a physical parameter: the numbers live in the files under `rig/`.

pub mod calibration;
pub mod crg;
pub mod doc;
pub mod edit;
pub mod error;
pub mod launch;
pub mod paper;
pub mod rig;
pub mod shaker;
pub mod tolerances;

pub use error::ConfigError;
