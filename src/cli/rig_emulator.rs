//! `roller-hil rig-emulator LAUNCH.toml`: a separate process playing the
//! shaker rig on the launch file's CAN interface (SocketCAN, or CAN over
//! zenoh). Parses the arguments, opens the bus and runs
//! `session::emulator` (the plant and frames are `rig::emulator`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;

use roller_hil::config::launch::{Launch, parse_launch};
use roller_hil::config::rig::read_file;
use roller_hil::config::shaker::load_shaker;
use roller_hil::io::zenoh_bus::Delivery;
use roller_hil::rig::controller::command_named;
use roller_hil::rig::emulator::{FaultAt, parse_fault};
use roller_hil::rt::setup;
use roller_hil::session::emulator::{Emulator, EmulatorPlan};
use roller_hil::session::realtime::{load_dbc, stop_on_signals};
use roller_hil::session::transport::open_bus;

use super::ModelArgs;

#[derive(Args, Debug)]
pub struct EmulatorArgs {
    /// Launch file: its `[can]` interface and DBC, `[session]` model and `[shaker_rig]` file.
    pub launch: PathBuf,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Inject a fault: KIND@T with KIND one of heartbeat-stop, crc-corrupt,
    /// counter-freeze, drop, delay-<ms>, nan, out-of-range, bus-off and T in
    /// seconds from the start (repeatable).
    #[arg(long = "fault")]
    pub faults: Vec<String>,
    /// Send a rig command: arm|start|stop|reset@T (repeatable).
    #[arg(long = "command")]
    pub commands: Vec<String>,
    /// `--can-interface` overrides `[can] interface` (`zenoh` or
    /// `zenoh:<bus>` is CAN over zenoh). Over zenoh the emulator connects,
    /// by default, to where the launch file's `[zenoh]` listens plus its
    /// connect endpoints, and listens nowhere; `--zenoh-connect` and
    /// `--zenoh-listen` replace those.
    #[command(flatten)]
    pub transport: super::TransportArgs,
    /// Write what the emulator saw (bridge states, acks, counters) as JSON here.
    #[arg(long)]
    pub status: Option<PathBuf>,
    /// No per-second lines.
    #[arg(long, short)]
    pub quiet: bool,
}

fn parse_command(s: &str) -> Result<(u8, f64)> {
    let (c, t) = s.split_once('@').with_context(|| format!("--command `{s}`: expected arm|start|stop|reset@T"))?;
    let code =
        command_named(c).with_context(|| format!("--command `{s}`: `{c}` is not one of arm, start, stop, reset"))?;
    let at: f64 = t
        .parse()
        .ok()
        .filter(|x: &f64| x.is_finite() && *x >= 0.0)
        .with_context(|| format!("--command `{s}`: `{t}` is not a time in seconds"))?;
    Ok((code, at))
}

/// Over zenoh the emulator is the bridge's peer: it connects to where the
/// bridge listens (retrying until it is up, so either may start first),
/// unless told otherwise, and listens nowhere.
fn zenoh_peer(launch: &Launch, iface: &str, a: &EmulatorArgs) -> Result<Option<(zenoh::Session, String)>> {
    let (Some(z), Some(_)) = (&launch.zenoh, roller_hil::io::zenoh_bus::bus_name(iface)) else { return Ok(None) };
    let mut z = z.clone();
    z.connect = if a.transport.zenoh_connect.is_empty() {
        z.listen.iter().chain(&z.connect).cloned().collect()
    } else {
        a.transport.zenoh_connect.clone()
    };
    z.listen = a.transport.zenoh_listen.clone();
    Ok(Some((roller_hil::io::zenoh_io::open(&z)?, roller_hil::io::zenoh_io::prefix(&z))))
}

/// The faults, commands and duration the arguments ask for.
fn plan_of(a: &EmulatorArgs) -> Result<EmulatorPlan> {
    let faults: Vec<FaultAt> =
        a.faults.iter().map(|f| parse_fault(f).map_err(anyhow::Error::msg)).collect::<Result<_>>()?;
    let mut commands: Vec<(u8, f64)> = a.commands.iter().map(|c| parse_command(c)).collect::<Result<_>>()?;
    commands.sort_by(|x, y| x.1.total_cmp(&y.1));
    if let Some(d) = a.duration {
        anyhow::ensure!(d > 0.0 && d.is_finite(), "--duration must be positive");
    }
    Ok(EmulatorPlan { faults, fault_names: a.faults.clone(), commands, duration_s: a.duration, quiet: a.quiet })
}

pub fn run(a: EmulatorArgs) -> Result<ExitCode> {
    let launch_text = read_file(&a.launch)?;
    let launch = parse_launch(&a.launch, &launch_text)?;
    let can = launch.can.as_ref().with_context(|| {
        format!("{}: the rig emulator talks CAN; the launch file has no [can] section", a.launch.display())
    })?;
    let iface = a.transport.can_interface.clone().unwrap_or_else(|| can.interface.clone());
    let db = load_dbc(can.dbc.as_deref())?;
    let rig = load_shaker(launch.shaker.as_ref().and_then(|s| s.file.as_deref()))?;
    let plan = plan_of(&a)?;
    let (params, _, _) = ModelArgs::of_launch(&launch).load()?;
    let stop = stop_on_signals()?;
    let zenoh = zenoh_peer(&launch, &iface, &a)?;
    let bus = open_bus(&iface, zenoh.as_ref().map(|(s, p)| (s, p.as_str())), Delivery::Lossy)?;
    let mut emulator = Emulator::new(&db, &rig, &params, launch.mount, launch.rate_hz, bus, plan)?;
    // No mlockall: paging in the whole binary stalls a small machine (the UML
    // guest froze the bridge for ~100 ms), and the emulator is a test peer.
    let rt = setup::RtSettings {
        fifo_priority: launch.rt.fifo_priority.map(|p| (p - 1).max(1)),
        mlockall: false,
        cpu: None,
    };
    let notes = setup::apply(&rt);
    eprintln!(
        "rig-emulator {}: {} on {iface}, {} actuators at {} Hz, delay {} ms, noise {} m/s² RMS, faults {:?}",
        launch.file.display(),
        rig.name,
        rig.actuators.len(),
        rig.actuators[0].bandwidth_hz,
        rig.emulator.transport_delay_s * 1e3,
        rig.emulator.sensor_noise_m_s2,
        a.faults
    );
    emulator.run(&stop);
    for (ok, n) in &notes {
        if !ok {
            eprintln!("rt setup: warning: {n}");
        }
    }
    eprintln!("rig-emulator: {}", emulator.summary());
    if let Some(p) = &a.status {
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        std::fs::write(p, format!("{:#}\n", emulator.report())).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
