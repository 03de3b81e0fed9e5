//! A CAN bus behind a small trait, and the threads that move frames between
//! it and the loop's lock-free queues.
//!
//! The loop pushes encoded frames into a bounded TX queue; the TX thread
//! writes them, counting and surviving full buffers and a downed interface.
//! The RX sink validates every received frame (E2E, length, ID) and hands
//! only accepted ones to the loop; the RX thread feeds it, or the bus's
//! own thread where it has one ([`Bus::deliver_to`]). Both directions can
//! log frames in `candump -L` format through a third queue.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, SystemTime};

use crossbeam::queue::ArrayQueue;
use crossbeam::utils::CachePadded;

use crate::can::Frame;
use crate::can::inputs::{Decoded, InputDecoder, RejectCounts};

/// A transport failure.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// Transmit buffers are full (ENOBUFS / EAGAIN); try again later.
    #[error("transmit buffers full")]
    NoBuffers,
    /// The interface is down or gone.
    #[error("interface down")]
    Down,
    /// The frame cannot be represented on this bus.
    #[error("invalid frame {0:?}")]
    Invalid(Frame),
    #[error(transparent)]
    Io(std::io::Error),
}

/// Something received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RxItem {
    Frame(Frame),
    /// A controller error frame; `bus_off` when it reports bus-off.
    Error {
        bus_off: bool,
    },
}

/// A CAN transport. Implementations are shared by the TX and RX threads.
pub trait Bus: Send + Sync {
    /// Non-blocking send.
    fn send(&self, f: &Frame) -> Result<(), BusError>;
    /// Sends frames in order; returns how many went out before an error
    /// (`Ok` if all did). Transports override it to use one system call.
    fn send_batch(&self, frames: &[Frame]) -> (usize, Result<(), BusError>) {
        for (k, f) in frames.iter().enumerate() {
            if let Err(e) = self.send(f) {
                return (k, Err(e));
            }
        }
        (frames.len(), Ok(()))
    }
    /// Waits up to `timeout` for one item.
    fn recv(&self, timeout: Duration) -> Result<Option<RxItem>, BusError>;
    /// Waits up to `timeout` for at least one item, then takes every item
    /// already queued, up to `out.len()`; returns how many. Transports
    /// override it to use one system call for the whole batch.
    fn recv_batch(&self, timeout: Duration, out: &mut [RxItem]) -> Result<usize, BusError> {
        match (out.first_mut(), self.recv(timeout)?) {
            (Some(slot), Some(item)) => {
                *slot = item;
                Ok(1)
            }
            _ => Ok(0),
        }
    }
    /// Reports bus-off to every receiver with an error frame, as a CAN
    /// controller does (the rig emulator's `bus-off` fault).
    fn send_bus_off(&self) -> Result<(), BusError> {
        Err(BusError::Io(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "this transport cannot send error frames",
        )))
    }
    /// Hands every item received from now on to `deliver`, on the
    /// transport's own thread, instead of queueing it for `recv_batch`;
    /// items already queued go to `deliver` first. Returns `deliver` back
    /// if this bus has no thread of its own to run it on (then an RX
    /// thread reads it). Why: an RX thread that a transport's thread
    /// wakes per sample adds a thread hand-off to every received frame.
    fn deliver_to(&self, deliver: RxHandler) -> Result<(), RxHandler> {
        Err(deliver)
    }
    /// Stops a [`Bus::deliver_to`] delivery and drops its handler, once
    /// any call running now has returned; later items are queued again.
    fn stop_delivery(&self) {}
    /// A name for messages and logs (the interface).
    fn name(&self) -> &str;
}

/// What [`Bus::deliver_to`] calls with each batch of received items.
pub type RxHandler = Box<dyn FnMut(&[RxItem]) + Send>;

/// A bus that accepts everything and delivers nothing: for hosts without
/// CAN, and for timing the loop without a transport.
pub struct NullBus;

impl Bus for NullBus {
    fn send(&self, _: &Frame) -> Result<(), BusError> {
        Ok(())
    }
    fn recv(&self, timeout: Duration) -> Result<Option<RxItem>, BusError> {
        std::thread::sleep(timeout);
        Ok(None)
    }
    fn name(&self) -> &str {
        "null"
    }
}

/// Counters shared between the I/O threads and the loop (atomics only).
///
/// The loop reads a few of them every tick (the errors that degrade its
/// state, the rejects). The three that change with every frame or batch
/// sit on cache lines of their own, so that their writer does not take the
/// line the loop reads from under it each tick (false sharing: a miss per
/// tick on the real-time path); the rest change only when something goes
/// wrong, and are stored only when they do.
#[derive(Debug, Default)]
pub struct BusCounters {
    pub tx_frames: CachePadded<AtomicU64>,
    /// Frames dropped after the TX retry budget (full buffers or interface down).
    pub tx_dropped: AtomicU64,
    pub tx_no_buffers: AtomicU64,
    pub tx_down: AtomicU64,
    pub tx_other_errors: AtomicU64,
    pub rx_frames: CachePadded<AtomicU64>,
    pub rx_accepted: CachePadded<AtomicU64>,
    pub rx_rejected: AtomicU64,
    pub rx_bad_crc: AtomicU64,
    pub rx_stale_counter: AtomicU64,
    pub rx_wrong_length: AtomicU64,
    pub rx_unknown_id: AtomicU64,
    pub rx_lost_frames: AtomicU64,
    pub error_frames: AtomicU64,
    pub bus_off_events: AtomicU64,
    pub rx_errors: AtomicU64,
    pub log_dropped: AtomicU64,
    /// Accepted frames dropped because the loop's input queue was full.
    pub rx_queue_full: AtomicU64,
    /// Longest current run of rejected frames of one rig message (the rig watchdog reads it).
    pub rig_error_streak: AtomicU64,
}

impl BusCounters {
    /// Bus errors that degrade the bridge state.
    pub fn io_errors(&self) -> u64 {
        self.tx_dropped.load(Ordering::Relaxed)
            + self.tx_other_errors.load(Ordering::Relaxed)
            + self.bus_off_events.load(Ordering::Relaxed)
    }

    fn set_rejects(&self, r: &RejectCounts, lost: u64) {
        store_changed(&self.rx_bad_crc, r.bad_crc);
        store_changed(&self.rx_stale_counter, r.stale_counter);
        store_changed(&self.rx_wrong_length, r.wrong_length);
        store_changed(&self.rx_unknown_id, r.unknown_id);
        store_changed(&self.rx_rejected, r.total());
        store_changed(&self.rx_lost_frames, lost);
    }

    /// A JSON object of every counter.
    pub fn to_json(&self) -> serde_json::Value {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        serde_json::json!({
            "tx_frames": l(&self.tx_frames), "tx_dropped": l(&self.tx_dropped), "tx_no_buffers": l(&self.tx_no_buffers),
            "tx_down": l(&self.tx_down), "tx_other_errors": l(&self.tx_other_errors),
            "rx_frames": l(&self.rx_frames), "rx_accepted": l(&self.rx_accepted), "rx_rejected": l(&self.rx_rejected),
            "rx_bad_crc": l(&self.rx_bad_crc), "rx_stale_counter": l(&self.rx_stale_counter),
            "rx_wrong_length": l(&self.rx_wrong_length), "rx_unknown_id": l(&self.rx_unknown_id),
            "rx_lost_frames": l(&self.rx_lost_frames), "error_frames": l(&self.error_frames),
            "bus_off_events": l(&self.bus_off_events), "rx_errors": l(&self.rx_errors), "log_dropped": l(&self.log_dropped),
            "rx_queue_full": l(&self.rx_queue_full),
        })
    }
}

/// The producer end of the bounded TX ring between one producer (the loop,
/// a replay, the rig emulator) and the TX thread: a wait-free SPSC ring, so
/// the loop never spins on the TX thread. Producers `notify` after pushing
/// a tick's frames: the TX thread sleeps until then instead of polling,
/// which costs a system call per tick instead of five (it matters in the
/// UML guest, where every system call is trapped).
pub type TxSender = crate::rt::ring::Sender<Frame>;

/// The TX thread's end of the ring.
pub type TxReceiver = crate::rt::ring::Receiver<Frame>;

/// Stores `v` unless `a` holds it already. A store takes the cache line
/// from every core that reads it, even when the value is the same; these
/// counters are read by the loop every tick and written by an I/O thread
/// every batch, and they rarely change. One writer only (the RX sink), so
/// the load and the store cannot interleave with another store.
fn store_changed(a: &AtomicU64, v: u64) {
    if a.load(Ordering::Relaxed) != v {
        a.store(v, Ordering::Relaxed);
    }
}

/// A TX ring of `capacity` frames.
pub fn tx_ring(capacity: usize) -> (TxSender, TxReceiver) {
    crate::rt::ring::ring(capacity)
}

/// A frame to log, with its wall-clock time and direction.
#[derive(Debug, Clone, Copy)]
pub struct LogItem {
    pub at: SystemTime,
    pub frame: Frame,
    /// Sent by the bridge (else received).
    pub tx: bool,
}

/// How long a frame may wait for transmit buffers before it is dropped.
/// Beyond a couple of periods the value is stale anyway.
const TX_RETRY_BUDGET: Duration = Duration::from_millis(5);

/// Frames sent per system call at most.
const TX_BATCH: usize = 32;

/// TX thread body: drains `queue` onto `bus` until `stop` and the queue is empty.
pub fn tx_thread(
    bus: Arc<dyn Bus>,
    mut queue: TxReceiver,
    log: Option<Arc<ArrayQueue<LogItem>>>,
    c: Arc<BusCounters>,
    stop: Arc<AtomicBool>,
) {
    let mut batch = [Frame::new(0, false, false, &[]); TX_BATCH];
    let mut n = 0;
    let mut started = std::time::Instant::now();
    queue.register();
    loop {
        while n < TX_BATCH {
            match queue.pop() {
                Some(f) => {
                    if n == 0 {
                        started = std::time::Instant::now();
                    }
                    batch[n] = f;
                    n += 1;
                }
                None => break,
            }
        }
        if n == 0 {
            // The flag, then the queue again: a frame queued before the
            // flag was raised is seen, not left behind (the pop above may
            // have run before the loop's last push).
            if stop.load(Ordering::Acquire) && queue.is_empty() {
                return;
            }
            // Producers notify; the timeout only bounds a missed wake-up.
            queue.wait(Duration::from_millis(5));
            continue;
        }
        let (sent, result) = bus.send_batch(&batch[..n]);
        c.tx_frames.fetch_add(sent as u64, Ordering::Relaxed);
        if let Some(l) = &log {
            let at = SystemTime::now();
            for f in &batch[..sent] {
                if l.push(LogItem { at, frame: *f, tx: true }).is_err() {
                    c.log_dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        // Keep the unsent tail in order.
        batch.copy_within(sent..n, 0);
        n -= sent;
        match result {
            Ok(()) => {}
            Err(BusError::NoBuffers) => {
                c.tx_no_buffers.fetch_add(1, Ordering::Relaxed);
                if started.elapsed() > TX_RETRY_BUDGET {
                    // Stale by now: drop the oldest and carry on.
                    c.tx_dropped.fetch_add(1, Ordering::Relaxed);
                    batch.copy_within(1..n, 0);
                    n -= 1;
                    started = std::time::Instant::now();
                } else {
                    std::thread::sleep(Duration::from_micros(100));
                }
            }
            Err(BusError::Down) => {
                // Drop what is pending so the loop's queue never fills while
                // the link is down; the next frames retry the link.
                c.tx_down.fetch_add(1, Ordering::Relaxed);
                c.tx_dropped.fetch_add(n as u64, Ordering::Relaxed);
                n = 0;
                std::thread::sleep(Duration::from_micros(500));
            }
            Err(_) => {
                c.tx_other_errors.fetch_add(1, Ordering::Relaxed);
                c.tx_dropped.fetch_add(1, Ordering::Relaxed);
                batch.copy_within(1..n, 0);
                n -= 1;
            }
        }
    }
}

/// Where received items go: validated (E2E, length, ID), logged, counted,
/// and the accepted ones pushed to the loop's RX ring. The RX thread
/// feeds it, or the transport's own thread ([`Bus::deliver_to`]).
pub struct RxSink {
    decoder: InputDecoder,
    accepted: rtrb::Producer<Decoded>,
    log: Option<Arc<ArrayQueue<LogItem>>>,
    c: Arc<BusCounters>,
}

impl RxSink {
    pub fn new(
        decoder: InputDecoder,
        accepted: rtrb::Producer<Decoded>,
        log: Option<Arc<ArrayQueue<LogItem>>>,
        c: Arc<BusCounters>,
    ) -> Self {
        Self { decoder, accepted, log, c }
    }

    /// Takes one batch of received items.
    pub fn take(&mut self, items: &[RxItem]) {
        let c = &self.c;
        for item in items {
            match *item {
                RxItem::Frame(f) => {
                    c.rx_frames.fetch_add(1, Ordering::Relaxed);
                    if let Some(l) = &self.log
                        && l.push(LogItem { at: SystemTime::now(), frame: f, tx: false }).is_err()
                    {
                        c.log_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    if let Ok(d) = self.decoder.accept(&f) {
                        c.rx_accepted.fetch_add(1, Ordering::Relaxed);
                        // Full means the loop is not draining: the frame is
                        // dropped and counted.
                        if self.accepted.push(d).is_err() {
                            c.rx_queue_full.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
                RxItem::Error { bus_off } => {
                    c.error_frames.fetch_add(1, Ordering::Relaxed);
                    if bus_off {
                        c.bus_off_events.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
        if !items.is_empty() {
            c.set_rejects(&self.decoder.rejected, self.decoder.lost_frames());
            store_changed(&c.rig_error_streak, u64::from(self.decoder.rig_error_streak()));
        }
    }

    /// The input decoder (its last values and lost-frame count).
    pub fn into_decoder(self) -> InputDecoder {
        self.decoder
    }
}

/// Frames taken per receive system call at most.
const RX_BATCH: usize = 32;

/// RX thread body: reads `bus` into `sink` until `stop`; returns the sink.
pub fn rx_thread(bus: Arc<dyn Bus>, mut sink: RxSink, stop: Arc<AtomicBool>) -> RxSink {
    let mut items = [RxItem::Error { bus_off: false }; RX_BATCH];
    while !stop.load(Ordering::Relaxed) {
        match bus.recv_batch(Duration::from_millis(50), &mut items) {
            Ok(n) => sink.take(&items[..n]),
            Err(_) => {
                sink.c.rx_errors.fetch_add(1, Ordering::Relaxed);
                // Interface down: do not spin.
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
    sink
}

/// Appends one `candump -L` line for `item` to `line`.
pub fn candump_line(line: &mut String, iface: &str, item: &LogItem) {
    let d = item.at.duration_since(SystemTime::UNIX_EPOCH).unwrap_or_default();
    crate::can::candump::format_line(line, d.as_secs(), d.subsec_micros(), iface, &item.frame, u8::from(item.frame.fd));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cache line (64 bytes) of a field of `c`.
    fn line(c: &BusCounters, field: &AtomicU64) -> usize {
        (field as *const AtomicU64 as usize - c as *const BusCounters as usize) / 64
    }

    #[test]
    fn per_frame_counters_do_not_share_a_cache_line_with_what_the_loop_reads_each_tick() {
        let c = BusCounters::default();
        let read_by_loop = [&c.tx_dropped, &c.tx_other_errors, &c.bus_off_events, &c.rx_rejected, &c.rig_error_streak];
        for hot in [&*c.tx_frames, &*c.rx_frames, &*c.rx_accepted] {
            for r in read_by_loop {
                assert_ne!(line(&c, hot), line(&c, r));
            }
        }
    }

    #[test]
    fn store_changed_keeps_an_equal_value_and_stores_a_new_one() {
        let a = AtomicU64::new(3);
        store_changed(&a, 3);
        assert_eq!(a.load(Ordering::Relaxed), 3);
        store_changed(&a, 5);
        assert_eq!(a.load(Ordering::Relaxed), 5);
    }
}
