//! clap subcommands. Errors are reported once, here, with `anyhow` context.

mod analyze;
mod calibrate;
mod drive;
mod lab_certs;
mod modes;
mod replay;
mod rig_emulator;
mod run;
mod simulate;
mod study;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};

use roller_hil::config::rig::{self, TerrainCatalog};
use roller_hil::model::{MountKind, Params, Scenario};

#[derive(Parser)]
#[command(name = "roller-hil", version, about = "Ride-vibration HIL bridge for a single-drum vibratory roller")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the ride model offline and write a 1 kHz CSV.
    Simulate(simulate::SimulateArgs),
    /// Undamped natural frequencies and dominant DOFs about static equilibrium.
    Modes(modes::ModesArgs),
    /// ISO 2631-1 analysis of a record: weighted RMS, VDV, MTVV, PSD, peaks.
    Analyze(analyze::AnalyzeArgs),
    /// Measured against simulated: a validation report with pass/fail (exit 0/1).
    Compare(analyze::CompareArgs),
    /// The paper's three-mount comparison for one scenario, with figures.
    Study(study::StudyArgs),
    /// The real-time session of a launch file: the 1 kHz loop and its bus.
    Run(run::RunArgs),
    /// Salvage every complete message of a truncated or damaged MCAP into a new file.
    Recover(RecoverArgs),
    /// Put a recording, candump log or measured CSV back onto CAN and/or zenoh, time-accurately.
    Replay(replay::ReplayArgs),
    /// Play the shaker rig: servo actuators carrying the cab, heartbeat and measured floor accelerations, with fault injection.
    ///
    /// Over CAN over zenoh (`--can-interface zenoh:<bus>`) it connects, unless
    /// told otherwise, to where the launch file's `[zenoh]` listens plus its
    /// connect endpoints, and listens nowhere.
    RigEmulator(rig_emulator::EmulatorArgs),
    /// Fit model parameters within bounds to a measured record or published figures (CAL.toml).
    Calibrate(calibrate::CalibrateArgs),
    /// Drive-file iteration on the shaker rig: identify its FRF, iterate drives until it reproduces a target, play a drive.
    Drive(drive::DriveArgs),
    /// Certificates for a lab's zenoh router with mutual TLS: CA, router, bridges, rig controllers, operators, viewers.
    LabCerts(lab_certs::LabCertsArgs),
}

/// Cab mount type.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MountArg {
    Rubber,
    Hydraulic,
    Pneumatic,
}

impl From<MountArg> for MountKind {
    fn from(m: MountArg) -> Self {
        match m {
            MountArg::Rubber => MountKind::Rubber,
            MountArg::Hydraulic => MountKind::Hydraulic,
            MountArg::Pneumatic => MountKind::Pneumatic,
        }
    }
}

/// Transport options shared by `run` and `replay`; each overrides the
/// launch file, so a script can point a session anywhere.
#[derive(Args, Clone, Debug, Default)]
pub struct TransportArgs {
    /// CAN interface (`null` discards frames, `zenoh:<bus>` is CAN over zenoh; for `run` and `rig-emulator` it overrides `[can] interface`).
    #[arg(long)]
    pub can_interface: Option<String>,
    /// Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long)]
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable).
    #[arg(long)]
    pub zenoh_connect: Vec<String>,
}

/// Options shared by every command that builds a model.
#[derive(Args, Clone, Debug)]
pub struct ModelArgs {
    /// Scenario preset (travel, compact-28, compact-35) or a scenario TOML file.
    #[arg(long, default_value = "travel")]
    pub scenario: String,
    /// Cab mount type.
    #[arg(long, value_enum, default_value = "rubber")]
    pub mount: MountArg,
    /// Rig description (default: the embedded rig/xs120.toml).
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// Terrain classes and synthesis settings (default: the embedded rig/terrain.toml).
    #[arg(long)]
    pub terrain_classes: Option<PathBuf>,
}

impl ModelArgs {
    /// The model a launch file's `[session]` names.
    pub fn of_launch(l: &roller_hil::config::launch::Launch) -> Self {
        Self {
            scenario: l.scenario.clone(),
            mount: match l.mount {
                MountKind::Rubber => MountArg::Rubber,
                MountKind::Hydraulic => MountArg::Hydraulic,
                MountKind::Pneumatic => MountArg::Pneumatic,
            },
            rig: l.rig.clone(),
            terrain_classes: None,
        }
    }

    pub fn mount_name(&self) -> &'static str {
        MountKind::from(self.mount).name()
    }

    /// Loads rig, terrain catalogue and scenario, embedded or from files.
    pub fn load(&self) -> Result<(Params, TerrainCatalog, Scenario)> {
        let params = match &self.rig {
            Some(p) => rig::parse_rig(&p.display().to_string(), &rig::read_file(p)?)?,
            None => rig::parse_rig("rig/xs120.toml (embedded)", rig::EMBEDDED_RIG)?,
        };
        let catalog = match &self.terrain_classes {
            Some(p) => rig::parse_terrain(&p.display().to_string(), &rig::read_file(p)?)?,
            None => rig::parse_terrain("rig/terrain.toml (embedded)", rig::EMBEDDED_TERRAIN)?,
        };
        let scenario = match rig::EMBEDDED_SCENARIOS.iter().find(|(n, _)| *n == self.scenario) {
            Some((name, text)) => {
                rig::parse_scenario(&format!("rig/scenarios/{name}.toml (embedded)"), text, &params, &catalog)?
            }
            None => {
                let path = PathBuf::from(&self.scenario);
                if !path.exists() {
                    anyhow::bail!(
                        "scenario `{}` is neither a preset ({}) nor an existing file",
                        self.scenario,
                        rig::EMBEDDED_SCENARIOS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
                    );
                }
                let text = rig::read_file(&path)?;
                rig::parse_scenario(&path.display().to_string(), &text, &params, &catalog)
                    .with_context(|| format!("loading scenario {}", path.display()))?
            }
        };
        Ok((params, catalog, scenario))
    }
}

#[derive(Args, Debug)]
pub struct RecoverArgs {
    /// The damaged recording.
    pub input: PathBuf,
    /// Where to write the recovered, finished recording.
    pub output: PathBuf,
}

fn recover(a: RecoverArgs) -> Result<ExitCode> {
    let r = roller_hil::io::mcap_rec::recover(&a.input, &a.output)?;
    eprintln!("recovered {} messages and {} attachments into {}", r.messages, r.attachments, a.output.display());
    if r.lost_chunks > 0 || r.orphaned_messages > 0 || r.skipped_bytes > 0 {
        eprintln!(
            "damage: {} chunk(s) lost, {} message(s) without their channel, {} byte(s) skipped to resynchronise; first: {}",
            r.lost_chunks,
            r.orphaned_messages,
            r.skipped_bytes,
            r.first_damage.as_deref().unwrap_or("?")
        );
    }
    if let Some(why) = r.stopped_by {
        eprintln!("reading stopped at: {why}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Offline commands behave as Unix filters: a closed pipe on standard
/// output (`roller-hil analyze run.csv | head`) ends the process quietly, as
/// SIGPIPE does for `cat`, instead of a panic in `print!`. The bus and zenoh
/// commands keep Rust's default (SIGPIPE ignored), so a peer closing a
/// socket is an error they handle, never a kill.
fn end_quietly_on_a_closed_pipe() {
    // SAFETY: `signal` with SIG_DFL installs no handler code; it runs before
    // any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

pub fn run() -> ExitCode {
    let cli = Cli::parse();
    if matches!(
        cli.cmd,
        Cmd::Simulate(_) | Cmd::Modes(_) | Cmd::Analyze(_) | Cmd::Compare(_) | Cmd::Study(_) | Cmd::Calibrate(_)
    ) {
        end_quietly_on_a_closed_pipe();
    }
    let result = match cli.cmd {
        Cmd::Simulate(a) => simulate::run(a),
        Cmd::Modes(a) => modes::run(a),
        Cmd::Analyze(a) => analyze::run_analyze(a),
        Cmd::Compare(a) => analyze::run_compare(a),
        Cmd::Study(a) => study::run(a),
        Cmd::Run(a) => run::run(a),
        Cmd::Recover(a) => recover(a),
        Cmd::Replay(a) => replay::run(a),
        Cmd::RigEmulator(a) => rig_emulator::run(a),
        Cmd::Drive(a) => drive::run(a),
        Cmd::LabCerts(a) => lab_certs::run(a),
        Cmd::Calibrate(a) => calibrate::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("roller-hil: error: {}", chain_once(&e));
            ExitCode::from(2)
        }
    }
}

/// An error and its causes, each said once: the library's errors put their
/// source in their own message as well (`{file}: {source}`), which `{:#}`
/// would print twice ("…: No such file or directory: No such file or directory").
fn chain_once(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !out.contains(&c) {
            out.push_str(": ");
            out.push_str(&c);
        }
    }
    out
}
