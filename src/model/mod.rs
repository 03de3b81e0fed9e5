//! The pure ride model of MODEL.md: parameters, geometry, cab mounts, soil
//! contact, terrain, the integrator, static equilibrium and modal analysis.
//!
//! Nothing in here performs I/O, reads a clock or allocates per step. Files
//! are parsed elsewhere (`config`) and handed in as plain data.

pub mod adam_kopf;
pub mod bekker;
pub mod cab_rig;
pub mod dof;
pub mod dynamics;
pub mod equilibrium;
pub mod fastmath;
pub mod modes;
pub mod params;
pub mod quadrature;
pub mod sim;
pub mod terrain;

pub use adam_kopf::Phase;
pub use dynamics::Model;
pub use params::{MountKind, Params, Scenario};
pub use sim::{Fault, Health, Simulator, TickOutputs};
pub use terrain::Terrain;
