//! Sessions: where configuration, the model and the adapters meet.
//!
//! - [`build`]: a ready-to-step [`Simulator`] from parsed configuration
//!   (offline runs and the real-time session alike).
//! - [`realtime`]: the real-time session's lifecycle, open → start → run →
//!   stop, over its parts: [`transport`] (the CAN bus and its threads),
//!   [`zenoh_part`], [`recorder`] and the [`status`] document.
//!
//! This is where a scenario, a mount type, a seed and a terrain source meet.
//! It checks, before any step is taken, that a measured profile covers the
//! distance the run will read.

pub mod calibrate;
pub mod drive;
pub mod drive_run;
pub mod emulator;
pub mod monitor;
pub mod realtime;
pub mod recorder;
pub mod status;
pub mod transport;
pub mod zenoh_part;

use crate::model::equilibrium::EquilibriumError;
use crate::model::terrain::TerrainError;
use crate::model::{Model, MountKind, Params, Scenario, Simulator, Terrain};

/// Where the terrain comes from.
#[derive(Debug, Clone)]
pub enum TerrainSource {
    /// The seeded synthetic profile of MODEL.md §6.
    Synthetic { seed: u64 },
    /// A measured profile; `wrap` treats it as periodic.
    Measured { terrain: Terrain, wrap: bool },
}

/// Why a session could not start.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error(transparent)]
    Terrain(#[from] TerrainError),
    #[error(transparent)]
    Equilibrium(#[from] EquilibriumError),
}

/// Builds the terrain, checks its coverage for `duration_s`, assembles the
/// model and settles it at static equilibrium.
pub fn build(
    params: &Params,
    scenario: &Scenario,
    mount: MountKind,
    terrain: TerrainSource,
    duration_s: f64,
) -> Result<Simulator, SessionError> {
    let terrain = match terrain {
        TerrainSource::Synthetic { seed } => Terrain::synthetic(&scenario.terrain, seed)?,
        TerrainSource::Measured { terrain, wrap: true } => terrain.wrap_measured(),
        TerrainSource::Measured { terrain, wrap: false } => terrain,
    };
    let model = Model::new(params.clone(), scenario, mount, terrain);
    let (from, to) = model.terrain_span_m(duration_s);
    model.terrain.check_covers(from, to)?;
    Ok(Simulator::new(model, scenario.dt_tick_s, scenario.substeps)?)
}

/// Number of ticks in `duration_s` (rounded to the nearest tick).
pub fn ticks_for(duration_s: f64, dt_tick_s: f64) -> u64 {
    (duration_s / dt_tick_s).round().max(0.0) as u64
}
