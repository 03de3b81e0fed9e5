//! `roller-hil modes`: natural frequencies and dominant DOFs.

use std::process::ExitCode;

use anyhow::Result;
use clap::Args;

use roller_hil::model::modes;
use roller_hil::session::{self, TerrainSource};

use super::ModelArgs;

#[derive(Args, Debug)]
pub struct ModesArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Print `{"frequencies_hz":[…],"dominant":[[["z_s",0.64],…],…]}`.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: ModesArgs) -> Result<ExitCode> {
    let (params, _, scenario) = a.model.load()?;
    // Modes linearise at rest on the unramped terrain, so the profile is irrelevant.
    let sim = session::build(&params, &scenario, a.model.mount.into(), TerrainSource::Synthetic { seed: 1 }, 0.0)?;
    let m = modes::analyze(sim.model(), sim.equilibrium());
    if a.json {
        let round = |v: f64| (v * 1e4).round() / 1e4;
        let out = serde_json::json!({
            "frequencies_hz": m.frequencies_hz.iter().map(|f| (f * 1e6).round() / 1e6).collect::<Vec<_>>(),
            "dominant": m.dominant.iter().map(|d| d.iter().map(|(n, s)| serde_json::json!([n, round(*s)])).collect::<Vec<_>>()).collect::<Vec<_>>(),
        });
        println!("{out}");
    } else {
        println!("{} / {}: undamped modes about static equilibrium", scenario.name, a.model.mount_name());
        println!("{:>4} {:>10}  dominant DOFs (kinetic-energy share)", "mode", "f [Hz]");
        for (i, (f, d)) in m.frequencies_hz.iter().zip(&m.dominant).enumerate() {
            let doms: Vec<String> = d.iter().map(|(n, s)| format!("{n} {:.0}%", s * 100.0)).collect();
            println!("{:>4} {:>10.4}  {}", i + 1, f, doms.join(", "));
        }
    }
    Ok(ExitCode::SUCCESS)
}
