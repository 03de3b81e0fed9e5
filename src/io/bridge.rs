//! The loop's side of the I/O: a [`TickIo`] that encodes the due frames into
//! the TX queue, takes validated CAN inputs and zenoh samples from their
//! queues, and derives cab pitch and roll from the measured floor sensors.
//! Queue operations and arithmetic only, so it is real-time safe.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::bus::{BusCounters, TxSender};
use super::zenoh_wire::MeasuredSample;
use crate::analysis::kinematics::FloorKinematics;
use crate::can::Frame;
use crate::can::dbc::Database;
use crate::can::inputs::Decoded;
use crate::can::outputs::{LoopStatus, OutputEncoder};
use crate::can::rig_link::RigLink;
use crate::model::TickOutputs;
use crate::rig::controller::{AckOut, CommandSource, LoopHealth, RigTick};
use crate::rt::runloop::{Measured, TickIo};

/// A command from zenoh: wire code and sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ZenohCommand {
    pub code: u8,
    pub seq: u8,
}

/// One input the loop consumed, at the tick it consumed it: what a replay
/// needs to reproduce a session exactly (the loop's input log).
/// Not boxed despite the variants' sizes: it travels through a wait-free
/// ring on the real-time path, where a Box would allocate.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    /// An accepted CAN frame, decoded.
    Frame(Decoded),
    /// A measured floor sample from zenoh.
    Sample(MeasuredSample),
    /// A rig command from zenoh.
    Command(ZenohCommand),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoggedInput {
    pub tick: u64,
    pub input: Input,
}

/// A recorded session to reproduce: every input at its tick, and per tick
/// the schedule slot and the loop health the rig controller saw (a replay
/// runs without pacing, so it cannot have the original's slots or overruns).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InputReplay {
    /// Ascending by tick, in consumption order within a tick.
    pub inputs: Vec<LoggedInput>,
    /// Indexed by tick.
    pub ticks: Vec<(u64, LoopHealth)>,
    next: usize,
}

impl InputReplay {
    pub fn new(inputs: Vec<LoggedInput>, ticks: Vec<(u64, LoopHealth)>) -> Self {
        Self { inputs, ticks, next: 0 }
    }
}

/// The loop's own I/O counters (the bus threads count in [`BusCounters`]).
#[derive(Debug, Default)]
pub struct LoopCounters {
    /// Frames the loop could not queue: the TX ring was full.
    pub tx_queue_full: AtomicU64,
    /// Consumed inputs the loop could not log for the recording (its ring
    /// was full): a replay of that recording is then not exact.
    pub input_log_full: AtomicU64,
    /// Measured samples at the signal's full scale, floors 1–4 then the
    /// seat: a saturated accelerometer, so RMS and PSD there read low.
    pub full_scale_samples: [AtomicU64; 5],
}

/// The channels of [`LoopCounters::full_scale_samples`].
pub const FULL_SCALE_CHANNELS: [&str; 5] = ["floor1", "floor2", "floor3", "floor4", "seat"];

impl LoopCounters {
    /// A JSON object of every counter.
    pub fn to_json(&self) -> serde_json::Value {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let full: serde_json::Map<_, _> = FULL_SCALE_CHANNELS
            .iter()
            .zip(&self.full_scale_samples)
            .map(|(n, a)| (n.to_string(), serde_json::json!(l(a))))
            .collect();
        serde_json::json!({"tx_queue_full": l(&self.tx_queue_full), "input_log_full": l(&self.input_log_full),
            "full_scale_samples": full})
    }
}

/// Free TX slots an unpaced loop waits for before a tick: more than one
/// tick writes (its messages, the status, the rig's acks).
const TICK_FRAMES_HEADROOM: usize = 256;

/// Frames a tick gathers before they go to the TX ring in one commit
/// ([`crate::rt::ring::Sender::push_slice`]); more are sent in several.
const TICK_BATCH: usize = 16;

/// A tick's frames, queued together when the tick's messages are encoded.
struct FrameBatch {
    frames: [Frame; TICK_BATCH],
    len: usize,
}

impl FrameBatch {
    fn new() -> Self {
        Self { frames: [Frame::new(0, false, false, &[]); TICK_BATCH], len: 0 }
    }

    fn add(&mut self, f: Frame, tx: &mut TxSender, c: &LoopCounters) {
        if self.len == TICK_BATCH {
            self.flush(tx, c);
        }
        self.frames[self.len] = f;
        self.len += 1;
    }

    /// Queues the gathered frames; those a full ring refuses are counted.
    fn flush(&mut self, tx: &mut TxSender, c: &LoopCounters) {
        let queued = tx.push_slice(&self.frames[..self.len]);
        if queued < self.len {
            c.tx_queue_full.fetch_add((self.len - queued) as u64, Ordering::Relaxed);
        }
        self.len = 0;
    }
}

/// Free input-log slots an unpaced loop waits for: more than the inputs
/// one tick consumes (the RX ring holds 1024).
const TICK_INPUTS_HEADROOM: usize = 1_024;

/// Queues a frame for the TX thread; a full ring is counted, not waited on.
fn push_counted(tx: &mut TxSender, c: &LoopCounters, f: Frame) {
    if tx.push(f).is_err() {
        c.tx_queue_full.fetch_add(1, Ordering::Relaxed);
    }
}

/// Where a measured floor sensor's value sits in a received CAN message.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SensorSlot {
    message: usize,
    signal: usize,
    sensor: usize,
}

/// A measured signal watched for saturation: its channel of
/// [`LoopCounters::full_scale_samples`], and thresholds half an LSB inside
/// the signal's full scale (a decoded value sits exactly on it).
#[derive(Debug, Clone, Copy)]
struct FullScaleWatch {
    message: usize,
    signal: usize,
    channel: usize,
    lo: f64,
    hi: f64,
}

pub struct QueueIo {
    encoder: OutputEncoder,
    tx: TxSender,
    batch: FrameBatch,
    /// Accepted frames from the RX thread. A wait-free SPSC ring, not an
    /// ArrayQueue: on one CPU the loop spun forever in `ArrayQueue::pop`
    /// waiting for a lower-priority RX thread preempted in the middle of
    /// its push (priority inversion, seen in the UML guest).
    rx: rtrb::Consumer<Decoded>,
    zenoh_in: Option<rtrb::Consumer<MeasuredSample>>,
    counters: Arc<BusCounters>,
    loop_counters: Arc<LoopCounters>,
    /// Newest accepted frame of each database message.
    pub latest: Vec<Option<Decoded>>,
    slots: Vec<SensorSlot>,
    full_scale: Vec<FullScaleWatch>,
    kin: FloorKinematics,
    stale_after_ticks: u64,
    last_seen: [Option<u64>; 4],
    value: [f64; 4],
    tick: u64,
    measured: Measured,
    arrived: [bool; 4],
    /// Inputs scheduled by tick `(tick, sensor, value)`, ascending (a replay).
    scheduled: Vec<(u64, usize, f64)>,
    next_scheduled: usize,
    rig: Option<RigLink>,
    zenoh_commands: Option<(rtrb::Consumer<ZenohCommand>, rtrb::Producer<AckOut>)>,
    /// Interface-down and bus-off events seen so far (a rise faults the rig).
    down_events: u64,
    /// Every consumed input, to the recorder (`/loop/inputs`).
    input_log: Option<rtrb::Producer<LoggedInput>>,
    replay: Option<InputReplay>,
}

impl QueueIo {
    pub fn new(
        encoder: OutputEncoder,
        db: &Database,
        tx: TxSender,
        rx: rtrb::Consumer<Decoded>,
        counters: Arc<BusCounters>,
        kin: FloorKinematics,
        stale_after_ticks: u64,
    ) -> Self {
        // Measured floor sensors: MeasFloor<n>Accel (SENSORS) or the rig's
        // RigFloor<n>Accel, wherever the DBC puts them.
        let mut slots = Vec::new();
        for (k, m) in db.messages.iter().enumerate() {
            if m.transmitter == "ROLLER_HIL" {
                continue;
            }
            for (j, s) in m.signals.iter().enumerate() {
                for prefix in ["MeasFloor", "RigFloor"] {
                    if let Some(n) = s
                        .name
                        .strip_prefix(prefix)
                        .and_then(|r| r.strip_suffix("Accel"))
                        .and_then(|d| d.parse::<usize>().ok())
                        && (1..=4).contains(&n)
                    {
                        slots.push(SensorSlot { message: k, signal: j, sensor: n - 1 });
                    }
                }
            }
        }
        let watch = |message: usize, signal: usize, channel: usize| {
            let s = &db.messages[message].signals[signal];
            let (lo, hi) = s.full_scale();
            FullScaleWatch { message, signal, channel, lo: lo + 0.5 * s.lsb(), hi: hi - 0.5 * s.lsb() }
        };
        let mut full_scale: Vec<FullScaleWatch> = slots.iter().map(|s| watch(s.message, s.signal, s.sensor)).collect();
        if let Some(k) = db.index_of("RIG_SEAT_ACCEL")
            && let Some(j) = db.messages[k].signal_index("RigSeatAccel")
        {
            full_scale.push(watch(k, j, 4));
        }
        Self {
            encoder,
            tx,
            batch: FrameBatch::new(),
            rx,
            zenoh_in: None,
            counters,
            loop_counters: Arc::default(),
            latest: vec![None; db.messages.len()],
            slots,
            full_scale,
            kin,
            stale_after_ticks,
            last_seen: [None; 4],
            value: [0.0; 4],
            tick: 0,
            measured: Measured::default(),
            arrived: [false; 4],
            scheduled: Vec::new(),
            next_scheduled: 0,
            rig: None,
            zenoh_commands: None,
            down_events: 0,
            input_log: None,
            replay: None,
        }
    }

    /// Drives a shaker rig: setpoints from the rig controller, its
    /// commands, heartbeat and feedback from the received frames.
    /// The loop's own I/O counters, shared with whoever reports them.
    pub fn loop_counters(&self) -> Arc<LoopCounters> {
        Arc::clone(&self.loop_counters)
    }

    pub fn with_rig(mut self, link: RigLink) -> Self {
        self.rig = Some(link);
        self
    }

    /// Rig commands from zenoh, answered on `acks`.
    pub fn with_zenoh_commands(mut self, commands: rtrb::Consumer<ZenohCommand>, acks: rtrb::Producer<AckOut>) -> Self {
        self.zenoh_commands = Some((commands, acks));
        self
    }

    /// The status the encoder sees: the loop's, with the rig's side added.
    fn with_rig_status(&self, status: &LoopStatus) -> LoopStatus {
        let mut st = *status;
        st.rig = self.rig.as_ref().map(|l| *l.ctl.last());
        st
    }

    /// Feeds recorded measured samples at their ticks instead of (or next
    /// to) live inputs, so a replay reproduces the recorded run exactly.
    pub fn with_scheduled_inputs(mut self, mut inputs: Vec<(u64, usize, f64)>) -> Self {
        inputs.sort_by_key(|e| e.0);
        self.scheduled = inputs;
        self
    }

    /// Logs every consumed input to `log` (for the recording).
    pub fn with_input_log(mut self, log: rtrb::Producer<LoggedInput>) -> Self {
        self.input_log = Some(log);
        self
    }

    /// Reproduces a recorded session: its inputs at their ticks instead of
    /// live ones, and its slots and loop health for the rig controller.
    pub fn with_replay(mut self, r: InputReplay) -> Self {
        self.replay = Some(r);
        self
    }

    /// The recorded slot and loop health of the current tick, in a replay.
    fn replayed_tick(&self) -> Option<(u64, LoopHealth)> {
        self.replay.as_ref().and_then(|r| r.ticks.get(self.tick as usize)).copied()
    }

    fn consume(&mut self, tick: u64, input: Input) {
        match input {
            Input::Frame(d) => {
                for s in &self.slots {
                    if s.message == d.message {
                        self.value[s.sensor] = d.values[s.signal];
                        self.last_seen[s.sensor] = Some(tick);
                        self.arrived[s.sensor] = true;
                    }
                }
                for w in &self.full_scale {
                    if w.message == d.message
                        && let Some(v) = d.values.get(w.signal)
                        && (*v <= w.lo || *v >= w.hi)
                    {
                        self.loop_counters.full_scale_samples[w.channel].fetch_add(1, Ordering::Relaxed);
                    }
                }
                if let Some(slot) = self.latest.get_mut(d.message) {
                    *slot = Some(d);
                }
                if let Some(l) = self.rig.as_mut()
                    && let Some(ack) = l.on_frame(&d)
                {
                    push_counted(&mut self.tx, &self.loop_counters, l.ack_frame(&ack));
                }
            }
            Input::Sample(s) => {
                self.value[s.sensor] = s.value_m_s2;
                self.last_seen[s.sensor] = Some(tick);
                self.arrived[s.sensor] = true;
            }
            Input::Command(c) => {
                if let Some(l) = self.rig.as_mut() {
                    let a = l.ctl.command(c.code, c.seq, CommandSource::Zenoh);
                    // Full only if the queries stopped collecting their
                    // answers; such a query has timed out already.
                    if let Some((_, acks)) = self.zenoh_commands.as_mut() {
                        let _ = acks.push(a);
                    }
                }
            }
        }
        if let Some(log) = self.input_log.as_mut()
            && log.push(LoggedInput { tick, input }).is_err()
        {
            self.loop_counters.input_log_full.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Also takes measured samples from zenoh.
    pub fn with_zenoh_ingest(mut self, q: rtrb::Consumer<MeasuredSample>) -> Self {
        self.zenoh_in = Some(q);
        self
    }

    pub fn encoder(&self) -> &OutputEncoder {
        &self.encoder
    }

    fn derive(&mut self) {
        let mut m = Measured { floor_m_s2: self.value, arrived: self.arrived, ..Measured::default() };
        for i in 0..4 {
            m.fresh[i] = self.last_seen[i].is_some_and(|t| self.tick.saturating_sub(t) <= self.stale_after_ticks);
        }
        let a = self.value;
        let f = m.fresh;
        let (p24, r12) = self.kin.pairs(&a);
        let (p13, r34) = self.kin.fallback_pairs(&a);
        m.pitch_pairs_rad_s2 = if f[1] && f[3] {
            Some(p24)
        } else if f[0] && f[2] {
            p13
        } else {
            None
        };
        m.roll_pairs_rad_s2 = if f[0] && f[1] {
            Some(r12)
        } else if f[2] && f[3] {
            r34
        } else {
            None
        };
        if f.iter().all(|x| *x) {
            let fit = self.kin.fit(&a);
            m.pitch_lsq_rad_s2 = Some(fit.pitch_rad_s2);
            m.roll_lsq_rad_s2 = Some(fit.roll_rad_s2);
            m.fit_residual_m_s2 = Some(fit.residual_rms_m_s2);
        }
        self.measured = m;
    }
}

impl TickIo for QueueIo {
    fn read(&mut self, tick: u64, slot: u64) {
        self.tick = tick;
        self.arrived = [false; 4];
        let slot = self.replayed_tick().map_or(slot, |t| t.0);
        if let Some(l) = self.rig.as_mut() {
            l.ctl.begin_tick(slot);
        }
        while let Some(&(t, sensor, v)) = self.scheduled.get(self.next_scheduled) {
            if t > tick {
                break;
            }
            self.value[sensor] = v;
            self.last_seen[sensor] = Some(tick);
            self.arrived[sensor] = true;
            self.next_scheduled += 1;
        }
        if self.replay.is_some() {
            while let Some(r) = self.replay.as_mut() {
                let Some(&li) = r.inputs.get(r.next) else { break };
                if li.tick > tick {
                    break;
                }
                r.next += 1;
                self.consume(tick, li.input);
            }
        } else {
            while let Ok(d) = self.rx.pop() {
                self.consume(tick, Input::Frame(d));
            }
            while let Some(c) = self.zenoh_commands.as_mut().and_then(|(cmds, _)| cmds.pop().ok()) {
                self.consume(tick, Input::Command(c));
            }
            while let Some(s) = self.zenoh_in.as_mut().and_then(|q| q.pop().ok()) {
                self.consume(tick, Input::Sample(s));
            }
        }
        if self.last_seen.iter().any(Option::is_some) {
            self.derive();
        }
    }

    fn write(&mut self, out: &TickOutputs, status: &LoopStatus) {
        let replayed = self.replayed_tick();
        if let Some(l) = self.rig.as_mut() {
            let c = &self.counters;
            let down = c.tx_down.load(Ordering::Relaxed) + c.bus_off_events.load(Ordering::Relaxed);
            let live = LoopHealth {
                model_faulted: status.model_faulted,
                consecutive_overruns: status.consecutive_overruns,
                overrun_stop: status.overrun_stop,
                interface_down: down > self.down_events,
                rig_error_streak: c.rig_error_streak.load(Ordering::Relaxed).min(u64::from(u32::MAX)) as u32,
                stop_requested: status.stopping,
            };
            self.down_events = down;
            let h = replayed.map_or(live, |t| t.1);
            l.ctl.step(&out.rf_mount_disp_m, &h);
        }
        let status = &self.with_rig_status(status);
        let (tx, c, b) = (&mut self.tx, &self.loop_counters, &mut self.batch);
        self.encoder.encode_tick(out.tick, out, status, |f| b.add(*f, tx, c));
        b.flush(tx, c);
        self.tx.notify();
    }

    fn rehearse(&mut self, out: &TickOutputs, status: &LoopStatus) {
        let status = self.with_rig_status(status);
        self.encoder.rehearse(out, &status);
    }

    fn write_status(&mut self, out: &TickOutputs, status: &LoopStatus) {
        let status = &self.with_rig_status(status);
        let (tx, c, b) = (&mut self.tx, &self.loop_counters, &mut self.batch);
        self.encoder.encode_status(out, status, |f| b.add(*f, tx, c));
        b.flush(tx, c);
        self.tx.notify();
    }

    fn rx_rejected(&self) -> u64 {
        self.counters.rx_rejected.load(Ordering::Relaxed)
    }

    fn has_room(&self) -> bool {
        self.tx.has_room(TICK_FRAMES_HEADROOM)
            && self.input_log.as_ref().is_none_or(|l| l.is_abandoned() || l.slots() >= TICK_INPUTS_HEADROOM)
    }

    fn io_errors(&self) -> u64 {
        self.counters.io_errors() + self.loop_counters.tx_queue_full.load(Ordering::Relaxed)
    }

    fn measured(&self) -> Measured {
        self.measured
    }

    fn rig(&self) -> Option<RigTick> {
        self.rig.as_ref().map(|l| *l.ctl.last())
    }

    fn safe_to_stop(&self) -> bool {
        self.rig.as_ref().is_none_or(|l| l.ctl.safe_to_stop())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::kinematics::SensorXY;
    use crate::can::dbc::EMBEDDED_DBC;
    use crate::can::inputs::InputDecoder;

    fn setup() -> (QueueIo, rtrb::Producer<Decoded>, Database) {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let enc = OutputEncoder::new(&db, &[], 1.0).unwrap();
        let (rx, rx_cons) = rtrb::RingBuffer::new(64);
        let xy = [(-0.1, -0.7), (-0.1, 0.68), (0.524, -0.7), (0.524, 0.68)];
        let kin = FloorKinematics::new(xy.map(|(x, y)| SensorXY { x_m: x, y_m: y })).unwrap();
        let io =
            QueueIo::new(enc, &db, crate::io::bus::tx_ring(64).0, rx_cons, Arc::new(BusCounters::default()), kin, 5);
        (io, rx, db)
    }

    fn floors(
        db: &Database,
        dec: &mut InputDecoder,
        counter: u8,
        a: [f64; 4],
        rx: &mut rtrb::Producer<Decoded>,
        which: &[&str],
    ) {
        for name in which {
            let m = db.message(name).unwrap();
            let vals = if *name == "MEAS_FLOOR_ACCEL_A" { [0.0, 0.0, a[0], a[1]] } else { [0.0, 0.0, a[2], a[3]] };
            let (f, _) = m.encode(&vals, counter);
            rx.push(dec.accept(&f).unwrap()).unwrap();
        }
    }

    #[test]
    fn a_tick_queues_its_frames_in_order_and_counts_those_a_full_ring_refuses() {
        let db = Database::parse("d", EMBEDDED_DBC).unwrap();
        let names: Vec<String> = crate::can::outputs::ALL_OUTPUT_MESSAGES.iter().map(|s| s.to_string()).collect();
        let enc = OutputEncoder::new(&db, &names, 1.0).unwrap();
        let (_rx, rx_cons) = rtrb::RingBuffer::new(4);
        let xy = [(-0.1, -0.7), (-0.1, 0.68), (0.524, -0.7), (0.524, 0.68)];
        let kin = FloorKinematics::new(xy.map(|(x, y)| SensorXY { x_m: x, y_m: y })).unwrap();
        let (tx, mut tx_rx) = crate::io::bus::tx_ring(3);
        let mut io = QueueIo::new(enc, &db, tx, rx_cons, Arc::new(BusCounters::default()), kin, 5);
        let counters = io.loop_counters();
        // Tick 0: every message is due, BRIDGE_STATUS too (its first state).
        io.write(&TickOutputs::default(), &LoopStatus::default());
        let ids: Vec<u32> = std::iter::from_fn(|| tx_rx.pop()).map(|f| f.id).collect();
        let want: Vec<u32> = names.iter().take(3).map(|n| db.message(n).unwrap().id).collect();
        assert_eq!(ids, want);
        assert_eq!(counters.tx_queue_full.load(Ordering::Relaxed), names.len() as u64 - 3);
    }

    #[test]
    fn saturated_floor_sensors_are_counted_per_channel() {
        let (mut io, mut rx, db) = setup();
        let counters = io.loop_counters();
        let mut dec = InputDecoder::new(db.clone());
        floors(&db, &mut dec, 1, [-40.0, 1.0, 32.767, 32.766], &mut rx, &["MEAS_FLOOR_ACCEL_A", "MEAS_FLOOR_ACCEL_B"]);
        io.read(10, 10);
        let got: Vec<u64> = counters.full_scale_samples.iter().map(|a| a.load(Ordering::Relaxed)).collect();
        assert_eq!(got, [1, 0, 1, 0, 0]);
        assert_eq!(counters.to_json()["full_scale_samples"]["floor3"], 1);
    }

    #[test]
    fn measured_floors_from_can_give_pitch_and_roll_and_go_stale() {
        let (mut io, mut rx, db) = setup();
        let mut dec = InputDecoder::new(db.clone());
        let xy = [(-0.1, -0.7), (-0.1, 0.68), (0.524, -0.7), (0.524, 0.68)];
        let a = xy.map(|(x, y)| 1.0 + x * 2.0 + y * -3.0);
        floors(&db, &mut dec, 1, a, &mut rx, &["MEAS_FLOOR_ACCEL_A", "MEAS_FLOOR_ACCEL_B"]);
        io.read(10, 10);
        let m = io.measured();
        assert_eq!(m.fresh, [true; 4]);
        // Within the 1 mm/s² LSB of the CAN signals.
        assert!(
            (m.pitch_pairs_rad_s2.unwrap() - 2.0).abs() < 0.01 && (m.roll_pairs_rad_s2.unwrap() + 3.0).abs() < 0.01
        );
        assert!((m.pitch_lsq_rad_s2.unwrap() - 2.0).abs() < 0.01 && m.fit_residual_m_s2.unwrap() < 0.001);
        // Only sensors 3 and 4 keep coming: 1 and 2 go stale after 5 ticks;
        // pitch then has no aligned pair, roll falls back to (3, 4).
        for t in 11..20 {
            floors(&db, &mut dec, (t % 16) as u8, a, &mut rx, &["MEAS_FLOOR_ACCEL_B"]);
            io.read(t, t);
        }
        let m = io.measured();
        assert_eq!(m.fresh, [false, false, true, true]);
        assert!(m.pitch_pairs_rad_s2.is_none() && m.pitch_lsq_rad_s2.is_none());
        assert!((m.roll_pairs_rad_s2.unwrap() + 3.0).abs() < 0.01);
    }
}
