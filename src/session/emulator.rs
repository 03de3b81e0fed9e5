//! The rig emulator's session: the plant and frames of `rig::emulator` on a
//! bus, paced at the launch file's rate, with scheduled faults and commands.
//! One thread and non-blocking I/O: a receive and a send system call per
//! tick and no thread hand-offs (in the UML test guest a context switch
//! costs more than the whole plant step).
//!
//! It is a test peer, not the bridge: it records what it saw (bridge
//! states, acks, stalls) for the tests to judge, and says how late it ran.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde_json::{Value, json};

use crate::can::Frame;
use crate::can::dbc::Database;
use crate::can::inputs::{Decoded, InputDecoder};
use crate::can::rig_tx::{EmulatorDbError, Outgoing, RigTx};
use crate::io::bus::{Bus, BusError, RxItem};
use crate::model::{MountKind, Params};
use crate::rig::controller::command_of;
use crate::rig::description::ShakerRig;
use crate::rig::emulator::{
    Active, FaultAt, MAX_STEPS_PER_TICK, Measurement, RigPlant, ServoClock, Setpoint, SetpointAssembler,
};
use crate::rt::clock;
use crate::rt::pacing::{OverrunPolicy, Pacer};
use crate::rt::stats::Histogram;

/// Why the emulator cannot run on this database.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EmulatorError {
    #[error(transparent)]
    Db(#[from] EmulatorDbError),
    #[error("{file}: {message} has no signal {signal}")]
    MissingSignal { file: String, message: String, signal: String },
}

/// What to do besides playing the rig.
#[derive(Debug, Clone, Default)]
pub struct EmulatorPlan {
    /// Faults to inject, and their command-line spelling for the report.
    pub faults: Vec<FaultAt>,
    pub fault_names: Vec<String>,
    /// Rig commands (wire code, time in s), in time order.
    pub commands: Vec<(u8, f64)>,
    /// Stop after this long; `None`: until the stop flag.
    pub duration_s: Option<f64>,
    /// No progress lines every 5 s.
    pub quiet: bool,
}

/// Indices of one setpoint message's signals.
struct SetpointSlots {
    msg: usize,
    disp: usize,
    vel: usize,
    accel: usize,
    tick: usize,
}

/// Indices of the bridge frames the emulator watches (for its report).
struct Watched {
    status_msg: Option<usize>,
    status: Option<(usize, usize)>,
    ack_msg: Option<usize>,
    ack: Option<(usize, usize, usize, usize)>,
}

/// Counters of the emulator's own I/O.
#[derive(Debug, Default, Clone, Copy)]
struct Io {
    rx_frames: u64,
    rx_errors: u64,
    tx_frames: u64,
    tx_dropped: u64,
    frames_out: u64,
    bus_off_errors: u64,
    queue_full: u64,
}

/// What the emulator saw, for its report.
#[derive(Default)]
struct Seen {
    bridge_states: Vec<Value>,
    acks: Vec<Value>,
    sent_commands: Vec<Value>,
    injected: Vec<Value>,
    stalls: Vec<Value>,
}

pub struct Emulator {
    bus: Arc<dyn Bus>,
    plant: RigPlant,
    rtx: RigTx,
    decoder: InputDecoder,
    setpoints: Vec<SetpointSlots>,
    watched: Watched,
    plan: EmulatorPlan,
    dt_s: f64,
    rate_hz: f64,
    rx_items: [RxItem; 32],
    received: Vec<Decoded>,
    outbox: Vec<Frame>,
    delayed: VecDeque<Outgoing>,
    io: Io,
    seen: Seen,
    lateness: Histogram,
    compute: Histogram,
    servo: ServoClock,
    assembler: SetpointAssembler,
    last_m: Measurement,
    last_bridge: Option<(u8, u8)>,
    last_active: Active,
    last_setpoint_ns: Option<u64>,
    next_command: usize,
    tick: u64,
    steps: u64,
    overruns: u64,
    skipped_ticks: u64,
}

impl Emulator {
    /// An emulator of `rig` carrying the model's cab (`params`, `mount`) on
    /// `bus`, at `rate_hz`.
    pub fn new(
        db: &Database,
        rig: &ShakerRig,
        params: &Params,
        mount: MountKind,
        rate_hz: f64,
        bus: Arc<dyn Bus>,
        plan: EmulatorPlan,
    ) -> Result<Self, EmulatorError> {
        let dt_s = 1.0 / rate_hz;
        let setpoints = (1..=4).map(|n| setpoint_slots(db, n)).collect::<Result<_, _>>()?;
        let sig = |k: Option<usize>, name: &str| k.and_then(|k| db.messages[k].signal_index(name));
        let (status_msg, ack_msg) = (db.index_of("BRIDGE_STATUS"), db.index_of("RIG_COMMAND_ACK"));
        let watched = Watched {
            status_msg,
            status: sig(status_msg, "RigCtlState").zip(sig(status_msg, "RigFaultCause")),
            ack_msg,
            ack: match (
                sig(ack_msg, "AckResult"),
                sig(ack_msg, "AckCommand"),
                sig(ack_msg, "AckState"),
                sig(ack_msg, "AckSeq"),
            ) {
                (Some(r), Some(c), Some(s), Some(q)) => Some((r, c, s, q)),
                _ => None,
            },
        };
        Ok(Self {
            plant: RigPlant::new(rig, params, mount, dt_s),
            rtx: RigTx::new(db, rig, dt_s)?,
            decoder: InputDecoder::for_node(db.clone(), "RIG"),
            bus,
            setpoints,
            watched,
            plan,
            dt_s,
            rate_hz,
            rx_items: [RxItem::Error { bus_off: false }; 32],
            received: Vec::with_capacity(256),
            outbox: Vec::with_capacity(1024),
            delayed: VecDeque::with_capacity(8192),
            io: Io::default(),
            seen: Seen::default(),
            lateness: Histogram::new(5_000),
            compute: Histogram::new(5_000),
            servo: ServoClock::default(),
            assembler: SetpointAssembler::default(),
            last_m: Measurement::default(),
            last_bridge: None,
            last_active: Active::default(),
            last_setpoint_ns: None,
            next_command: 0,
            tick: 0,
            steps: 0,
            overruns: 0,
            skipped_ticks: 0,
        })
    }

    /// Plays the rig until `stop` or the plan's duration.
    pub fn run(&mut self, stop: &AtomicBool) {
        let start_ns = clock::now_ns() + 10_000_000;
        let mut pacer = Pacer::new(start_ns, (self.dt_s * 1e9).round() as u64, OverrunPolicy::Skip);
        let max_ticks = self.plan.duration_s.map(|d| (d / self.dt_s).round() as u64);
        while !stop.load(Ordering::Relaxed) && max_ticks.is_none_or(|m| self.tick < m) {
            let deadline = pacer.deadline_ns();
            clock::sleep_until(deadline);
            let wake = clock::now_ns();
            self.lateness.record(wake.saturating_sub(deadline));
            // Fault and command times are wall time: skipped ticks must not delay them.
            let t_s = clock::now_ns().saturating_sub(start_ns) as f64 * 1e-9;
            self.one_tick(t_s);
            let end = clock::now_ns();
            self.compute.record(end.saturating_sub(wake));
            self.note_stall(t_s, "compute_ms", end.saturating_sub(wake));
            self.note_stall(t_s, "late_ms", wake.saturating_sub(deadline));
            pacer.after_tick(end);
        }
        (self.overruns, self.skipped_ticks) = (pacer.overruns, pacer.skipped_ticks);
    }

    fn note_stall(&mut self, t_s: f64, what: &str, ns: u64) {
        if ns > 10_000_000 && self.seen.stalls.len() < 20 {
            self.seen.stalls.push(json!({"t_s": t_s, what: ns as f64 * 1e-6}));
        }
    }

    fn one_tick(&mut self, t_s: f64) {
        self.receive();
        let received = std::mem::take(&mut self.received);
        for d in &received {
            self.handle(d, t_s);
        }
        self.received = received;
        self.received.clear();
        self.send_due_commands(t_s);
        let active = Active::at(&self.plan.faults, t_s);
        if active != self.last_active {
            self.seen.injected.push(json!({"t_s": t_s, "active": format!("{active:?}")}));
            self.last_active = active;
        }
        self.step(&active);
        if !self.plan.quiet && self.tick.is_multiple_of(self.rate_hz as u64 * 5) && self.tick > 0 {
            eprintln!(
                "[{t_s:7.1} s] setpoints received {}  frames sent {}  floor 3 {:+.3} m/s²  actuator 1 {:+.5} m",
                self.plant.setpoints_received,
                self.io.frames_out,
                self.last_m.floor_accel_m_s2[2],
                self.last_m.disp_m[0]
            );
        }
        self.flush();
        self.tick += 1;
    }

    /// Everything the bus has now, decoded; rejected frames are counted by the decoder.
    fn receive(&mut self) {
        loop {
            match self.bus.recv_batch(Duration::ZERO, &mut self.rx_items) {
                Ok(n) => {
                    for item in &self.rx_items[..n] {
                        if let RxItem::Frame(f) = item {
                            self.io.rx_frames += 1;
                            if let Ok(d) = self.decoder.accept(f) {
                                self.received.push(d);
                            }
                        }
                    }
                    if n < self.rx_items.len() {
                        break;
                    }
                }
                Err(_) => {
                    self.io.rx_errors += 1;
                    break;
                }
            }
        }
    }

    fn handle(&mut self, d: &Decoded, t_s: f64) {
        let v = &d.values;
        if let Some((i, s)) = self.setpoints.iter().enumerate().find(|(_, s)| s.msg == d.message) {
            if i == 0 {
                let now = clock::now_ns();
                if let Some(prev) = self.last_setpoint_ns
                    && now - prev > 20_000_000
                    && self.seen.stalls.len() < 40
                {
                    self.seen.stalls.push(
                        json!({"t_s": t_s, "setpoint_gap_ms": (now - prev) as f64 * 1e-6, "tick8": v[s.tick] as u8}),
                    );
                }
                self.last_setpoint_ns = Some(now);
            }
            let sp = Setpoint { disp_m: v[s.disp], vel_m_s: v[s.vel], accel_m_s2: v[s.accel], tick8: v[s.tick] as u8 };
            self.assembler.push(i, sp);
        } else if Some(d.message) == self.watched.status_msg
            && let Some((si, ci)) = self.watched.status
        {
            let now = (v[si] as u8, v[ci] as u8);
            if self.last_bridge != Some(now) {
                self.last_bridge = Some(now);
                self.seen.bridge_states.push(json!({"t_s": t_s, "rig_state": now.0, "cause": now.1}));
            }
        } else if Some(d.message) == self.watched.ack_msg
            && let Some((r, c, st, sq)) = self.watched.ack
        {
            self.seen
                .acks
                .push(json!({"t_s": t_s, "command": command_of(v[c] as u8).map(|x| format!("{x:?}").to_lowercase()),
                "seq": v[sq] as u8, "result": v[r] as u8, "state": v[st] as u8}));
        }
    }

    fn send_due_commands(&mut self, t_s: f64) {
        while let Some(&(code, at)) = self.plan.commands.get(self.next_command) {
            if at > t_s {
                break;
            }
            let (f, seq) = self.rtx.command(code);
            self.outbox.push(f);
            self.seen.sent_commands.push(json!({"t_s": t_s, "code": code, "seq": seq}));
            self.next_command += 1;
        }
    }

    /// Steps the plant as the servo clock says and queues its frames
    /// (delayed ones until their release tick): the measurement of every
    /// step, each echoing its own set, as a rig sends one per servo cycle.
    /// Sending only the newest after a catch-up (up to
    /// [`MAX_STEPS_PER_TICK`] sets in one tick, after a stall or a zenoh
    /// batch) lost the others' echoes: the drive capture then interpolated
    /// 1000-3000 of a play's 12 000 floor samples.
    fn step(&mut self, active: &Active) {
        let (plant, last_m, steps) = (&mut self.plant, &mut self.last_m, &mut self.steps);
        let mut measured = [Measurement::default(); MAX_STEPS_PER_TICK];
        let mut n = 0;
        self.servo.tick(self.tick, &mut self.assembler, |set| {
            if let Some(set) = set {
                for (i, s) in set.into_iter().enumerate() {
                    plant.on_setpoint(i, s);
                }
            }
            *last_m = plant.step();
            *steps += 1;
            if let Some(slot) = measured.get_mut(n) {
                *slot = *last_m;
                n += 1;
            }
        });
        let tick = self.tick;
        for m in &measured[..n] {
            let (bus, io, outbox, delayed) = (&self.bus, &mut self.io, &mut self.outbox, &mut self.delayed);
            self.rtx.frames(tick, m, active, self.dt_s, |o| {
                if o.bus_off {
                    if bus.send_bus_off().is_err() {
                        io.bus_off_errors += 1;
                    }
                } else if o.release_tick <= tick {
                    io.frames_out += 1;
                    outbox.push(o.frame);
                } else if delayed.len() < delayed.capacity() {
                    delayed.push_back(o);
                } else {
                    io.queue_full += 1;
                }
            });
        }
        while self.delayed.front().is_some_and(|o| o.release_tick <= tick) {
            if let Some(o) = self.delayed.pop_front() {
                self.io.frames_out += 1;
                self.outbox.push(o.frame);
            }
        }
    }

    /// Sends what the kernel takes now; the rest goes next tick, and a
    /// backlog beyond 1024 frames is stale and dropped (counted).
    fn flush(&mut self) {
        let mut sent = 0;
        while sent < self.outbox.len() {
            let (n, r) = self.bus.send_batch(&self.outbox[sent..]);
            sent += n;
            self.io.tx_frames += n as u64;
            match r {
                Ok(()) => {}
                Err(BusError::NoBuffers) => break,
                Err(_) => {
                    self.io.tx_dropped += 1;
                    sent += 1;
                }
            }
        }
        self.outbox.drain(..sent.min(self.outbox.len()));
        if self.outbox.len() > 1024 {
            self.io.tx_dropped += self.outbox.len() as u64;
            self.outbox.clear();
        }
    }

    /// One line: ticks, steps, setpoints, frames, timing.
    pub fn summary(&self) -> String {
        format!(
            "{} ticks ({} plant steps), {} setpoints received ({} sets incomplete), {} frames sent, overruns {} (skipped {}), lateness p50 {:.0} p99 {:.0} max {:.0} µs, compute p99 {:.0} max {:.0} µs, rx rejected {}, rx lost {}",
            self.tick,
            self.steps,
            self.plant.setpoints_received,
            self.assembler.incomplete_sets,
            self.io.frames_out,
            self.overruns,
            self.skipped_ticks,
            self.lateness.quantile_us(0.5),
            self.lateness.quantile_us(0.99),
            self.lateness.max_us(),
            self.compute.quantile_us(0.99),
            self.compute.max_us(),
            self.decoder.rejected.total(),
            self.decoder.lost_frames()
        )
    }

    /// What the emulator saw, as the `--status` document.
    pub fn report(&self) -> Value {
        let io = &self.io;
        json!({
            "ticks": self.tick,
            "plant_steps": self.steps,
            "setpoint_sets_skipped": self.servo.sets_skipped,
            "setpoint_sets_incomplete": self.assembler.incomplete_sets,
            "held_steps": self.servo.held_steps,
            "longest_hold_steps": self.servo.longest_hold_steps,
            "setpoints_received": self.plant.setpoints_received,
            "frames_sent": io.frames_out,
            "tx_backlog_full": io.queue_full,
            "tx_frames": io.tx_frames,
            "tx_dropped": io.tx_dropped,
            "rx_frames": io.rx_frames,
            "rx_errors": io.rx_errors,
            "bus_off_send_errors": io.bus_off_errors,
            "overruns": self.overruns,
            "skipped_ticks": self.skipped_ticks,
            "lateness_us": {"p50": self.lateness.quantile_us(0.5), "p99": self.lateness.quantile_us(0.99), "max": self.lateness.max_us()},
            "stalls_over_10ms": self.seen.stalls,
            "faults": self.plan.fault_names,
            "fault_changes": self.seen.injected,
            "commands_sent": self.seen.sent_commands,
            "bridge_states": self.seen.bridge_states,
            "acks": self.seen.acks,
            "rx_rejected": self.decoder.rejected.total(),
            "rx_lost_frames": self.decoder.lost_frames(),
        })
    }
}

fn setpoint_slots(db: &Database, n: usize) -> Result<SetpointSlots, EmulatorError> {
    let name = format!("RIG_SETPOINT_{n}");
    let k = db.index_of(&name).ok_or_else(|| EmulatorDbError { file: db.origin.clone(), message: name.clone() })?;
    let m = &db.messages[k];
    let s = |sig: &str| {
        m.signal_index(sig).ok_or_else(|| EmulatorError::MissingSignal {
            file: db.origin.clone(),
            message: name.clone(),
            signal: sig.into(),
        })
    };
    Ok(SetpointSlots {
        msg: k,
        disp: s(&format!("RigDisp{n}"))?,
        vel: s(&format!("RigVel{n}"))?,
        accel: s(&format!("RigAccel{n}"))?,
        tick: s("SetpointTick")?,
    })
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use super::*;
    use crate::can::dbc::EMBEDDED_DBC;
    use crate::config::rig::{EMBEDDED_RIG, parse_rig};
    use crate::config::shaker::{EMBEDDED_SHAKER, parse_shaker};

    /// A bus in memory: what the test queued comes in, what is sent stays.
    #[derive(Default)]
    struct MemoryBus {
        rx: Mutex<VecDeque<Frame>>,
        tx: Mutex<Vec<Frame>>,
    }

    impl Bus for MemoryBus {
        fn send(&self, f: &Frame) -> Result<(), BusError> {
            self.tx.lock().unwrap().push(*f);
            Ok(())
        }
        fn recv(&self, _: Duration) -> Result<Option<RxItem>, BusError> {
            Ok(self.rx.lock().unwrap().pop_front().map(RxItem::Frame))
        }
        /// Everything queued, as the real transports' batches.
        fn recv_batch(&self, _: Duration, out: &mut [RxItem]) -> Result<usize, BusError> {
            let mut rx = self.rx.lock().unwrap();
            let n = out.len().min(rx.len());
            for (slot, f) in out.iter_mut().zip(rx.drain(..n)) {
                *slot = RxItem::Frame(f);
            }
            Ok(n)
        }
        fn name(&self) -> &str {
            "memory"
        }
    }

    #[test]
    fn a_catch_up_of_several_sets_in_one_tick_sends_a_measurement_per_set() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let rig = parse_shaker("s", EMBEDDED_SHAKER).unwrap();
        let params = parse_rig("p", EMBEDDED_RIG).unwrap();
        let bus = Arc::new(MemoryBus::default());
        let plan = EmulatorPlan { quiet: true, ..EmulatorPlan::default() };
        let mut emu = Emulator::new(&db, &rig, &params, MountKind::Rubber, 1000.0, bus.clone(), plan).unwrap();
        let queue_set = |tick8: u8| {
            for n in 1..=4 {
                let m = db.message(&format!("RIG_SETPOINT_{n}")).unwrap();
                let mut values = vec![0.0; m.signals.len()];
                values[m.signal_index("SetpointTick").unwrap()] = f64::from(tick8);
                bus.rx.lock().unwrap().push_back(m.encode(&values, tick8 & 0x0F).0);
            }
        };
        // Five sets a tick apart, then five at once, as after a 5 ms stall
        // or in one zenoh batch.
        for tick8 in 0..5 {
            queue_set(tick8);
            emu.one_tick(f64::from(tick8) * 1e-3);
        }
        bus.tx.lock().unwrap().clear();
        (5..10).for_each(queue_set);
        emu.one_tick(5e-3);
        let floor_a = db.message("RIG_FLOOR_ACCEL_A").unwrap();
        let echo = floor_a.signal_index("RigEchoTick").unwrap();
        let echoes: Vec<u8> = bus
            .tx
            .lock()
            .unwrap()
            .iter()
            .filter(|f| f.id == floor_a.id)
            .map(|f| {
                let mut v = vec![0.0; floor_a.signals.len()];
                floor_a.decode(f.payload(), &mut v);
                v[echo] as u8
            })
            .collect();
        // One measurement per set, each echoing its own (the plant's
        // transport delay shifts them all alike); sending only the newest
        // lost four of the five.
        assert_eq!(echoes.len(), 5, "{echoes:?}");
        assert!(echoes.windows(2).all(|w| w[1] == w[0] + 1), "{echoes:?}");
    }
}
