//! The real-time session of a launch file, as one lifecycle:
//!
//! 1. [`Session::open`]: parse the rig and DBC, settle the model, open the
//!    transports and files, build the loop's I/O; nothing runs yet.
//! 2. [`Session::start`]: start the I/O threads (CAN TX/RX, zenoh, recorder).
//! 3. [`Session::run`]: the 1 kHz loop on its own thread until its ticks are
//!    done, a signal, a model fault or the overrun policy ends it.
//! 4. [`Session::stop`]: stop the I/O threads in the order the data flows
//!    (bus, recorder, zenoh), wait for each to drain and end (no sleeps),
//!    write the status document, and return what happened.
//!
//! The parts (bus, zenoh, recorder) are small types of their own; this
//! module only orders them. It prints nothing but warnings the parts
//! raise; the summary is the caller's to show.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use crossbeam::queue::ArrayQueue;

use super::monitor::RigMonitor;
use crate::analysis::kinematics::{self, FloorKinematics};
use crate::can::dbc::{Database, EMBEDDED_DBC};
use crate::can::inputs::{Decoded, InputDecoder};
use crate::can::outputs::{BridgeState, OutputEncoder};
use crate::can::rig_link::RigLink;
use crate::config::launch::Launch;
use crate::config::rig::read_file;
use crate::config::shaker::{ShakerRig, load_shaker};
use crate::io::bridge::{LoggedInput, LoopCounters, QueueIo, ZenohCommand};
use crate::io::bus::{self, BusCounters, LogItem};
use crate::io::mcap_rec::Recorder;
use crate::io::zenoh_io::{MeasuredSample, RigZenoh, ZenohCounters, ZenohError};
use crate::model::dynamics::Geometry;
use crate::model::{Params, Scenario};
use crate::rig::controller::{AckOut, RigTick};
use crate::rt::runloop::{self, LoopConfig, LoopReport, NoIo, StatusRecord, TickIo, TickRecord, TickSource};
use crate::rt::setup;

use super::recorder::{self, Progress, Recorded, RecorderPart};
use super::transport::{BusPart, OpenBusError, open_bus};
use super::zenoh_part::ZenohPart;
use super::{SessionError, TerrainSource};
use crate::io::zenoh_bus::Delivery;

/// Why a session could not open, run or stop.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Config(#[from] crate::config::error::ConfigError),
    #[error(transparent)]
    Dbc(#[from] crate::can::dbc::DbcError),
    #[error(transparent)]
    Outputs(#[from] crate::can::outputs::OutputMapError),
    #[error(transparent)]
    RigLink(#[from] crate::can::rig_link::RigLinkError),
    #[error("floor sensor layout of the rig: {0}")]
    Sensors(#[from] crate::analysis::kinematics::KinematicsError),
    #[error(transparent)]
    Build(#[from] SessionError),
    #[error(transparent)]
    Bus(#[from] OpenBusError),
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error("recording: {0}")]
    Record(#[from] crate::io::mcap_rec::McapError),
    #[error(transparent)]
    Foxglove(#[from] crate::io::foxglove::FoxgloveError),
    #[error(transparent)]
    Terrain(#[from] crate::config::crg::TerrainFileError),
    #[error("{}: {source}", path.display())]
    File { path: PathBuf, source: std::io::Error },
    #[error("starting the {thread} thread: {source}")]
    Spawn { thread: &'static str, source: std::io::Error },
    #[error("installing the {signal} handler: {source}")]
    Signal { signal: &'static str, source: std::io::Error },
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
    #[error("{0}")]
    Invalid(String),
}

/// How to run, beyond the launch file.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Simulated time; `None`: the launch file's, else the scenario's.
    pub duration_s: Option<f64>,
    /// Feed the inputs recorded in this MCAP at their ticks (a replay).
    pub inputs: Option<PathBuf>,
    /// Ticks back to back, no pacing.
    pub fast: bool,
    /// Arm and start the shaker rig on its first valid heartbeat.
    pub auto_start: bool,
    /// Play this drive on the rig instead of the model's motion
    /// (`session::drive`); the session ends when it has been played.
    pub drive: Option<super::drive::DrivePlan>,
}

/// The live view's counters at stop.
#[derive(Debug, Clone, PartialEq)]
pub struct FoxgloveReport {
    pub listen: String,
    pub port: u16,
    pub sent: u64,
    pub dropped: u64,
}

/// What a finished session did; the caller reports it.
pub struct Outcome {
    pub report: LoopReport,
    /// The live view: where it listened and what it sent and dropped.
    pub foxglove: Option<FoxgloveReport>,
    /// Real-time setup: (granted, note).
    pub rt_notes: Vec<(bool, String)>,
    pub bus_name: String,
    pub counters: Arc<BusCounters>,
    /// The loop's own I/O counters (TX ring full, input log full, saturated sensors).
    pub loop_counters: Arc<LoopCounters>,
    pub zenoh: Option<Arc<ZenohCounters>>,
    pub decoder: Option<InputDecoder>,
    pub recorded: Recorded,
    /// The rig's last tick and description, when one was driven.
    pub rig: Option<(RigTick, ShakerRig)>,
    pub dt_tick_s: f64,
}

impl Outcome {
    /// 3: the loop ended in SAFE_STOP; 4: the rig ended in FAULT; else 0.
    pub fn exit_code(&self) -> u8 {
        let rig_faulted = self.rig.as_ref().is_some_and(|(g, _)| g.state == crate::rig::state::RigState::Fault);
        match self.report.state {
            BridgeState::SafeStop => 3,
            _ if rig_faulted => 4,
            _ => 0,
        }
    }
}

/// The default progress sink: says nothing.
struct Silent;

impl Progress for Silent {
    fn status(&mut self, _: &StatusRecord) {}
}

/// The loop's side, moved onto its thread by [`Session::run`].
struct LoopSide {
    sim: Box<dyn TickSource + Send>,
    io: Box<dyn TickIo + Send>,
    rings: Vec<crate::rt::ring::Sender<TickRecord>>,
    statuses: rtrb::Producer<StatusRecord>,
    cfg: LoopConfig,
}

/// What the loop thread hands back: its report, the real-time setup notes
/// and the rig's last tick.
type Finished = (LoopReport, Vec<(bool, String)>, Option<RigTick>);

/// An open session; see the module doc for its lifecycle.
pub struct Session {
    ticks: u64,
    duration_s: f64,
    launch: Launch,
    bus_name: String,
    shaker: Option<ShakerRig>,
    dt_tick_s: f64,
    stop_loop: Arc<AtomicBool>,
    stops: IoStops,
    counters: Arc<BusCounters>,
    loop_counters: Arc<LoopCounters>,
    bus: Option<BusPart>,
    zenoh: Option<ZenohPart>,
    recorder: Option<RecorderPart>,
    recorder_thread: Option<JoinHandle<Result<Recorded, RunError>>>,
    looped: Option<LoopSide>,
    finished: Option<Finished>,
    /// What loading the launch file's terrain file ignored (a CRG's heading, say).
    pub terrain_warnings: Vec<String>,
    foxglove: Option<crate::io::foxglove::FoxgloveServer>,
}

/// The scenario at the launch file's loop rate: the rate sets the control
/// tick, and the RK4 step never grows (more substeps instead).
pub fn at_rate(mut scenario: Scenario, rate_hz: f64) -> Scenario {
    let h_s = scenario.dt_tick_s / f64::from(scenario.substeps);
    scenario.dt_tick_s = 1.0 / rate_hz;
    scenario.substeps = (scenario.dt_tick_s / h_s - 1e-9).ceil().max(1.0) as u32;
    scenario
}

impl Session {
    /// Opens everything `launch` names; `scenario` must already be at the
    /// launch file's rate ([`at_rate`]). `launch_text` and the rig file are
    /// attached to the recording.
    // Long by design: the lifecycle's first step in its order (model, rig,
    // rings, zenoh, bus, replay, recorder, loop), so the order reads in one place.
    pub fn open(
        launch: Launch,
        launch_text: &str,
        params: &Params,
        scenario: &Scenario,
        opts: &RunOptions,
    ) -> Result<Self, RunError> {
        let replayed;
        let scenario = match opts.inputs.as_deref() {
            Some(p) => {
                replayed = in_recorded_numerics(scenario, p)?;
                &replayed
            }
            None => scenario,
        };
        let duration_s = opts.duration_s.or(launch.duration_s).unwrap_or(scenario.duration_s);
        if !(duration_s > 0.0 && duration_s.is_finite()) {
            return Err(RunError::Invalid("--duration must be positive".into()));
        }
        let mut terrain_warnings = Vec::new();
        let terrain = match &launch.terrain_file {
            Some(path) => {
                let (terrain, warnings) =
                    crate::config::crg::load_terrain(path, crate::config::crg::track_y_m(params))?;
                terrain_warnings = warnings;
                TerrainSource::Measured { terrain, wrap: launch.terrain_wrap }
            }
            None => TerrainSource::Synthetic { seed: launch.seed },
        };
        let sim = super::build(params, scenario, launch.mount, terrain, duration_s)?;
        let mut ticks = super::ticks_for(duration_s, scenario.dt_tick_s);
        let stop_loop = stop_on_signals()?;
        let stops = IoStops::default();
        let counters = Arc::new(BusCounters::default());
        let db = load_dbc(launch.can.as_ref().and_then(|c| c.dbc.as_deref()))?;
        let shaker = shaker_of(&launch)?;
        let (source, capture): (Box<dyn TickSource + Send>, _) = match &opts.drive {
            Some(plan) => {
                if (plan.drive.dt_s - scenario.dt_tick_s).abs() > 1e-9 * scenario.dt_tick_s {
                    return Err(RunError::Invalid(format!(
                        "the drive is sampled every {} s, the loop ticks every {} s",
                        plan.drive.dt_s, scenario.dt_tick_s
                    )));
                }
                ticks = plan.max_ticks(shaker.as_ref().map_or(0.0, |r| r.fade_s));
                let (player, capture) = super::drive::player(plan.clone());
                (Box::new(player), Some(capture))
            }
            None => (Box::new(sim), None),
        };
        let bus_log: Arc<ArrayQueue<LogItem>> = Arc::new(ArrayQueue::new(1 << 16));
        let (mut w, ends) = Wiring::new(&launch, &db, params, scenario, &counters, shaker.as_ref(), opts)?;
        // One zenoh session serves the publisher thread and a CAN-over-zenoh bus.
        let mut zenoh = match &launch.zenoh {
            Some(z) => Some(ZenohPart::open(z, Arc::clone(&stops.zenoh))?),
            None => None,
        };
        // The loop's record and status rings, to the recorder (and zenoh).
        let (records_tx, records) = crate::rt::ring::ring::<TickRecord>(16_384);
        let (statuses, statuses_rx) = rtrb::RingBuffer::<StatusRecord>::new(256);
        let bus = match &launch.can {
            Some(can) => {
                let b = open_bus(&can.interface, zenoh.as_ref().and_then(|z| z.bus_session()), Delivery::Lossy)?;
                let log = (launch.mcap.is_some() || can.candump_log.is_some()).then(|| Arc::clone(&bus_log));
                let decoder = InputDecoder::new(db.clone());
                Some(BusPart::new(b, ends, decoder, log, Arc::clone(&counters), Arc::clone(&stops.bus)))
            }
            None => None,
        };
        let bus_name = bus.as_ref().map_or("none", |b| b.name()).to_string();
        let mut rings = vec![records_tx];
        if let Some(z) = zenoh.as_mut() {
            rings.push(w.attach_zenoh(z, shaker.is_some(), anticipation(&launch)));
        }
        w.attach_replay(opts.inputs.as_deref(), &db)?;
        let input_log = w.attach_input_log(launch.mcap.is_some());
        // The live view starts now, so that a port in use fails before anything runs.
        let (foxglove, foxglove_tap) = match &launch.foxglove {
            Some(listen) => {
                let (server, tap) = crate::io::foxglove::start(listen, &crate::io::mcap_rec::channel_defs())?;
                (Some(server), Some(tap))
            }
            None => (None, None),
        };
        let recorder = recorder_part(
            &launch,
            launch_text,
            &db,
            &bus_name,
            scenario,
            records,
            statuses_rx,
            input_log,
            bus_log,
            zenoh.as_ref(),
            shaker.is_some().then_some(ticks),
            capture,
            Box::new(Silent),
            Arc::clone(&stops.recorder),
            foxglove_tap,
        )?;
        let qio = w.qio.take().ok_or(RunError::Invalid("the loop's I/O was taken twice".into()))?;
        let loop_counters = qio.loop_counters();
        let io: Box<dyn TickIo + Send> = if launch.can.is_some() || launch.zenoh.is_some() || opts.inputs.is_some() {
            Box::new(qio)
        } else {
            Box::new(NoIo)
        };
        let cfg = LoopConfig {
            period_ns: (1e9 / launch.rate_hz).round() as u64,
            policy: launch.policy,
            max_ticks: Some(ticks),
            status_every_ticks: launch.rate_hz.round() as u64,
            // Start-up work does not count as lateness.
            start_delay_ns: 20_000_000,
            fast: opts.fast,
            spin_ns: launch.spin_ns,
        };
        Ok(Self {
            terrain_warnings,
            foxglove,
            ticks,
            duration_s,
            dt_tick_s: scenario.dt_tick_s,
            bus_name,
            launch,
            shaker,
            stop_loop,
            stops,
            counters,
            loop_counters,
            bus,
            zenoh,
            recorder: Some(recorder),
            recorder_thread: None,
            looped: Some(LoopSide { sim: source, io, rings, statuses, cfg }),
            finished: None,
        })
    }

    /// The bus the session sends on (`none` without a `[can]` section).
    pub fn bus_name(&self) -> &str {
        &self.bus_name
    }

    pub fn shaker(&self) -> Option<&ShakerRig> {
        self.shaker.as_ref()
    }

    /// Ticks the loop will run (fewer if stopped early).
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Simulated time the loop will run, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Where the per-second statistics go (default: nowhere); before `start`.
    pub fn set_progress(&mut self, p: Box<dyn Progress>) {
        if let Some(r) = self.recorder.as_mut() {
            r.progress = p;
        }
    }

    /// Starts the I/O threads: bus, zenoh, recorder.
    pub fn start(&mut self) -> Result<(), RunError> {
        if let Some(b) = self.bus.as_mut() {
            b.start(self.launch.rt.fifo_priority).map_err(|source| RunError::Spawn { thread: "CAN", source })?;
        }
        if let Some(z) = self.zenoh.as_mut() {
            z.start().map_err(|source| RunError::Spawn { thread: "zenoh", source })?;
        }
        if let Some(r) = self.recorder.take() {
            let h = std::thread::Builder::new()
                .name("recorder".into())
                .spawn(move || r.run())
                .map_err(|source| RunError::Spawn { thread: "recorder", source })?;
            self.recorder_thread = Some(h);
        }
        Ok(())
    }

    /// Runs the loop on its own (real-time) thread until it ends.
    pub fn run(&mut self) -> Result<(), RunError> {
        let Some(mut side) = self.looped.take() else { return Ok(()) };
        let (rt, stop) = (self.launch.rt, Arc::clone(&self.stop_loop));
        let looper = std::thread::Builder::new()
            .name("rt-loop".into())
            .spawn(move || {
                let notes = setup::apply(&rt);
                let report = runloop::run(
                    side.sim.as_mut(),
                    &side.cfg,
                    side.io.as_mut(),
                    &mut side.rings,
                    Some(&mut side.statuses),
                    &stop,
                );
                (report, notes, side.io.rig())
            })
            .map_err(|source| RunError::Spawn { thread: "rt-loop", source })?;
        self.finished = Some(looper.join().map_err(|_| RunError::Panicked("loop"))?);
        Ok(())
    }

    /// Stops the I/O threads, waits for each, writes the status document.
    /// Each part stops only once every part feeding it has ended
    /// ([`IoStops`]): the bus threads, then the recorder (it logs what they
    /// sent and received), then zenoh (it publishes what the recorder
    /// forwards).
    pub fn stop(mut self) -> Result<Outcome, RunError> {
        // Without run(), stop the loop's side unstarted.
        self.looped = None;
        self.stops.bus.store(true, Ordering::Release);
        let decoder = self.bus.take().and_then(BusPart::join);
        self.stops.recorder.store(true, Ordering::Release);
        let recorded = match self.recorder_thread.take() {
            Some(h) => h.join().map_err(|_| RunError::Panicked("recorder")).and_then(|r| r),
            None => Ok(Recorded {
                history: Default::default(),
                candump_lines: 0,
                mcap: None,
                monitor: None,
                response: None,
            }),
        };
        // zenoh ends whatever the recorder's result: no thread outlives stop.
        self.stops.zenoh.store(true, Ordering::Release);
        let zenoh = self.zenoh.take().map(ZenohPart::join);
        let recorded = recorded?;
        let (report, rt_notes, rig_last) =
            self.finished.take().ok_or(RunError::Invalid("stop() before run()".into()))?;
        let foxglove = self.foxglove.take().map(|f| {
            let r = FoxgloveReport {
                listen: self.launch.foxglove.clone().unwrap_or_default(),
                port: f.port,
                sent: f.sent.load(Ordering::Relaxed),
                dropped: f.dropped.load(Ordering::Relaxed),
            };
            f.stop();
            r
        });
        let outcome = Outcome {
            foxglove,
            report,
            rt_notes,
            bus_name: self.bus_name().to_string(),
            counters: Arc::clone(&self.counters),
            loop_counters: Arc::clone(&self.loop_counters),
            zenoh,
            decoder,
            recorded,
            rig: rig_last.zip(self.shaker.clone()),
            dt_tick_s: self.dt_tick_s,
        };
        if let Some(p) = &self.launch.status {
            let doc = super::status::document(&self.launch, &outcome);
            let mut w = recorder::create(p)?;
            std::io::Write::write_all(&mut w, format!("{doc:#}\n").as_bytes())
                .and_then(|()| std::io::Write::flush(&mut w))
                .map_err(|source| RunError::File { path: p.clone(), source })?;
        }
        Ok(outcome)
    }
}

/// The I/O parts' stop flags, one per part, raised in [`Session::stop`] in
/// the order the data flows. One shared flag lost frames: the recorder saw
/// it with the bus log empty and finished while the TX thread was still
/// sending its last batch, whose log lines then had no reader.
#[derive(Default)]
struct IoStops {
    bus: Arc<AtomicBool>,
    recorder: Arc<AtomicBool>,
    zenoh: Arc<AtomicBool>,
}

/// A stop flag that SIGINT and SIGTERM raise: the loop winds down and the
/// session stops in order.
pub fn stop_on_signals() -> Result<Arc<AtomicBool>, RunError> {
    let stop = Arc::new(AtomicBool::new(false));
    for (signal, n) in [("SIGINT", signal_hook::consts::SIGINT), ("SIGTERM", signal_hook::consts::SIGTERM)] {
        signal_hook::flag::register(n, Arc::clone(&stop)).map_err(|source| RunError::Signal { signal, source })?;
    }
    Ok(stop)
}

/// The DBC in `file` (a launch file's `[can] dbc`), or the shipped one.
pub fn load_dbc(file: Option<&std::path::Path>) -> Result<Database, RunError> {
    Ok(match file {
        Some(p) => Database::parse(&p.display().to_string(), &read_file(p)?)?,
        None => Database::parse("dbc/roller_hil.dbc (embedded)", EMBEDDED_DBC)?,
    })
}

/// The shaker rig a launch file's `[shaker_rig]` names, if it has one.
/// The loop's period and `[loop] spin_us` window, ns: the CAN TX and zenoh
/// threads anticipate each tick's push in the same window the loop spins
/// in (`rt::ring::Receiver::anticipate`); no window, no anticipation.
fn anticipation(launch: &Launch) -> (u64, u64) {
    ((1e9 / launch.rate_hz).round() as u64, launch.spin_ns)
}

fn shaker_of(launch: &Launch) -> Result<Option<ShakerRig>, RunError> {
    Ok(match &launch.shaker {
        Some(s) => Some(load_shaker(s.file.as_deref())?),
        None => None,
    })
}

/// The loop's I/O and the rings around it, assembled before any thread
/// runs; every ring is wait-free SPSC with the loop at one end.
struct Wiring {
    /// `None` only for the moment a builder method holds it.
    qio: Option<QueueIo>,
}

/// The bus threads' ends of the loop's TX and RX rings.
type BusEnds = (bus::TxReceiver, rtrb::Producer<Decoded>);

impl Wiring {
    fn new(
        launch: &Launch,
        db: &Database,
        params: &Params,
        scenario: &Scenario,
        counters: &Arc<BusCounters>,
        shaker: Option<&ShakerRig>,
        opts: &RunOptions,
    ) -> Result<(Self, BusEnds), RunError> {
        let send: Vec<String> = launch.can.as_ref().map(|c| c.send.clone()).unwrap_or_default();
        let encoder = OutputEncoder::new(db, &send, 1000.0 / launch.rate_hz)?;
        if encoder.sends_setpoints() && shaker.is_none() {
            return Err(RunError::Invalid(format!(
                "{}: [can] send lists RIG_SETPOINT messages but there is no [shaker_rig] section: setpoints only come from the rig controller (limits, fades, watchdogs)",
                launch.file.display()
            )));
        }
        let (tx, mut tx_rx) = bus::tx_ring(8_192);
        let (period_ns, window_ns) = anticipation(launch);
        tx_rx.anticipate(period_ns, window_ns);
        let (rx_producer, rx_consumer) = rtrb::RingBuffer::<Decoded>::new(1_024);
        let sensors = kinematics::sensors_at(Geometry::new(params).floor_sensor_xy_m());
        let kin = FloorKinematics::new(sensors)?;
        let mut qio = QueueIo::new(encoder, db, tx, rx_consumer, Arc::clone(counters), kin, 50);
        if let Some(rig) = shaker {
            let auto = opts.auto_start || launch.shaker.as_ref().is_some_and(|s| s.auto_start);
            qio = qio.with_rig(RigLink::new(db, rig, &sensors, scenario.dt_tick_s, auto)?);
        }
        Ok((Self { qio: Some(qio) }, (tx_rx, rx_producer)))
    }

    /// Gives zenoh its ends (ticks, ingest, rig commands); returns the
    /// loop's producer of zenoh's tick ring.
    fn attach_zenoh(
        &mut self,
        z: &mut ZenohPart,
        rig: bool,
        (period_ns, window_ns): (u64, u64),
    ) -> crate::rt::ring::Sender<TickRecord> {
        let (ingest, ingest_rx) = rtrb::RingBuffer::<MeasuredSample>::new(1_024);
        self.with(|q| q.with_zenoh_ingest(ingest_rx));
        let rig = rig.then(|| {
            let (commands, commands_rx) = rtrb::RingBuffer::<ZenohCommand>::new(64);
            let (acks_tx, acks) = rtrb::RingBuffer::<AckOut>::new(64);
            self.with(|q| q.with_zenoh_commands(commands_rx, acks_tx));
            RigZenoh { commands, acks, docs: Arc::clone(&z.docs) }
        });
        let (zt, mut ticks) = crate::rt::ring::ring::<TickRecord>(16_384);
        ticks.anticipate(period_ns, window_ns);
        z.attach(super::zenoh_part::ZenohEnds { ticks, ingest, rig });
        zt
    }
}

impl Wiring {
    /// Applies one of `QueueIo`'s by-value builder methods in place.
    fn with(&mut self, f: impl FnOnce(QueueIo) -> QueueIo) {
        self.qio = self.qio.take().map(f);
    }

    /// Feeds a recording's inputs at their ticks: its input log when it has
    /// one (the session is reproduced exactly, rig included), else the
    /// measured samples of an older recording.
    fn attach_replay(&mut self, inputs: Option<&std::path::Path>, db: &Database) -> Result<(), RunError> {
        let Some(p) = inputs else { return Ok(()) };
        match crate::io::mcap_rec::read_replay(p, db)? {
            Some(r) => {
                eprintln!(
                    "replaying {} recorded inputs over {} rig ticks from {}",
                    r.inputs.len(),
                    r.ticks.len(),
                    p.display()
                );
                self.with(|q| q.with_replay(r));
            }
            None => {
                let inputs = crate::io::mcap_rec::read_ingest(p)?;
                eprintln!("replaying {} recorded input samples from {}", inputs.len(), p.display());
                self.with(|q| q.with_scheduled_inputs(inputs));
            }
        }
        Ok(())
    }

    /// The loop's input log (for an exact replay of the recording), when recording.
    fn attach_input_log(&mut self, recording: bool) -> Option<rtrb::Consumer<LoggedInput>> {
        recording.then(|| {
            let (tx, rx) = rtrb::RingBuffer::<LoggedInput>::new(16_384);
            self.with(|q| q.with_input_log(tx));
            rx
        })
    }
}

/// `scenario` in the numerics the recording at `path` ran in: a re-run from
/// its inputs reproduces its bits only in them.
fn in_recorded_numerics(scenario: &Scenario, path: &std::path::Path) -> Result<Scenario, RunError> {
    let numerics = crate::io::mcap_rec::read_numerics(path)?;
    if numerics != scenario.numerics {
        eprintln!("re-running in the recording's numerics, {}, as {} did", numerics.name(), path.display());
    }
    Ok(Scenario { numerics, ..scenario.clone() })
}

/// The recorder's files and queues, opened (and created) now so that a bad
/// path fails before anything runs.
#[allow(clippy::too_many_arguments)] // each is one distinct input of the recorder; grouping them would only rename them
fn recorder_part(
    launch: &Launch,
    launch_text: &str,
    db: &Database,
    bus_name: &str,
    scenario: &Scenario,
    records: crate::rt::ring::Receiver<TickRecord>,
    statuses: rtrb::Consumer<StatusRecord>,
    input_log: Option<rtrb::Consumer<LoggedInput>>,
    bus_log: Arc<ArrayQueue<LogItem>>,
    zenoh: Option<&ZenohPart>,
    rig_ticks: Option<u64>,
    response: Option<super::drive::ResponseCapture>,
    progress: Box<dyn Progress>,
    stop: Arc<AtomicBool>,
    foxglove_tap: Option<crate::io::foxglove::FoxgloveTap>,
) -> Result<RecorderPart, RunError> {
    let csv = match &launch.csv {
        Some(p) => {
            let mut w = recorder::create(p)?;
            std::io::Write::write_all(&mut w, format!("{}\n", crate::csvout::header()).as_bytes())
                .map_err(|source| RunError::File { path: p.clone(), source })?;
            Some((w, p.clone()))
        }
        None => None,
    };
    let candump = match launch.can.as_ref().and_then(|c| c.candump_log.as_ref()) {
        Some(p) => Some((recorder::create(p)?, p.clone(), bus_name.to_string())),
        None => None,
    };
    let mcap = match (&launch.mcap, foxglove_tap) {
        (None, None) => None,
        (p, tap) => {
            let rig_text = match &launch.rig {
                Some(r) => read_file(r)?,
                None => crate::config::rig::EMBEDDED_RIG.to_string(),
            };
            let model = crate::io::mcap_rec::model_attachment(scenario.numerics);
            let attachments: [(&str, &[u8], &str); 4] = [
                ("launch.toml", launch_text.as_bytes(), "application/toml"),
                ("rig.toml", rig_text.as_bytes(), "application/toml"),
                ("roller_hil.dbc", EMBEDDED_DBC.as_bytes(), "text/plain"),
                (crate::io::mcap_rec::MODEL_ATTACHMENT, model.as_bytes(), "application/json"),
            ];
            Some(
                Recorder::open(
                    p.as_deref(),
                    &attachments,
                    tap.map(|t| Box::new(t) as Box<dyn crate::io::mcap_rec::Tap>),
                )?
                .with_parts(launch.mcap_part_ns),
            )
        }
    };
    Ok(RecorderPart {
        records,
        statuses,
        input_log,
        bus_log,
        csv,
        candump,
        mcap,
        monitor: rig_ticks.map(|ticks| RigMonitor::new(launch.rate_hz, ticks)),
        response,
        zenoh_docs: zenoh.map(|z| Arc::clone(&z.docs)),
        zenoh_status: zenoh.map(|z| Arc::clone(&z.status)),
        progress,
        messages: (
            db.messages.iter().map(|m| m.name.clone()).collect(),
            db.messages.iter().map(|m| m.signals.len()).collect(),
        ),
        t_decimals: crate::csvout::time_decimals(scenario.dt_tick_s),
        rate_hz: launch.rate_hz,
        stop,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // tests fail loudly by design
    use super::*;
    use crate::can::Frame;
    use crate::io::bus::{Bus, BusError, RxItem};
    use std::time::Duration;

    /// A bus that takes this long per frame: the TX thread falls behind
    /// the loop.
    struct LaggingBus(Duration);

    impl Bus for LaggingBus {
        fn send(&self, _: &Frame) -> Result<(), BusError> {
            std::thread::sleep(self.0);
            Ok(())
        }
        fn recv(&self, timeout: Duration) -> Result<Option<RxItem>, BusError> {
            std::thread::sleep(timeout);
            Ok(None)
        }
        fn name(&self) -> &str {
            "lagging"
        }
    }

    /// Runs `duration_s` of travel sending four 1 kHz messages over a bus
    /// that takes `per_frame` per frame; returns the frames sent, the
    /// candump lines the recorder counted and the lines in the file.
    fn lagging_run(name: &str, duration_s: f64, per_frame: Duration, fast: bool) -> (u64, u64, u64) {
        let dir = std::env::temp_dir().join(format!("roller-hil-unit-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("launch.toml");
        let text = format!(
            "[session]\nscenario = \"travel\"\nmount = \"rubber\"\nduration = {duration_s}\n\
             [can]\ninterface = \"null\"\ncandump_log = \"frames.log\"\n\
             send = [\"SEAT_ACCEL\", \"CAB_ANGULAR_ACCEL\", \"CAB_FLOOR_ACCEL_A\", \"CAB_FLOOR_ACCEL_B\"]\n"
        );
        let launch = crate::config::launch::parse_launch(&file, &text).unwrap();
        let (params, _, scenario) = crate::config::rig::embedded("travel").unwrap();
        let scenario = at_rate(scenario, launch.rate_hz);
        let opts = RunOptions { fast, ..RunOptions::default() };
        let mut s = Session::open(launch, &text, &params, &scenario, &opts).unwrap();
        s.bus = s.bus.take().map(|b| b.over(Arc::new(LaggingBus(per_frame))));
        s.start().unwrap();
        s.run().unwrap();
        let o = s.stop().unwrap();
        let logged = std::fs::read_to_string(dir.join("frames.log")).unwrap().lines().count() as u64;
        (o.counters.tx_frames.load(Ordering::Relaxed), o.recorded.candump_lines, logged)
    }

    /// The regression: the recorder shared the bus threads' stop flag, saw
    /// it with the bus log empty and finished while the TX thread was still
    /// sending; the frames it sent after that never reached the candump log
    /// (CI, one core busy: a spinning and a sleeping run logged different
    /// frames).
    #[test]
    fn frames_sent_after_the_loop_ended_still_reach_the_candump_log() {
        // 1 ms a frame, four frames a tick: TX is still sending at stop.
        assert_eq!(lagging_run("lagging-bus", 0.1, Duration::from_millis(1), false), (400, 400, 400));
    }

    /// The regression: an unpaced replay filled the 8192-frame TX ring
    /// before a descheduled TX thread ran (four tests in parallel) and
    /// dropped the rest: 8170 of 16 000 setpoint frames went out.
    #[test]
    fn a_fast_run_waits_for_a_slow_bus_instead_of_dropping_frames() {
        // 2500 ticks of four frames: more than the ring, sent slower than the model.
        assert_eq!(lagging_run("lagging-fast", 2.5, Duration::from_micros(20), true), (10_000, 10_000, 10_000));
    }
}
