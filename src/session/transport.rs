//! The CAN side of a session: opening a bus by interface name (SocketCAN,
//! CAN over zenoh, or the discarding null bus), its TX thread and its RX
//! sink (fed by an RX thread, or by the bus's own thread where it has one:
//! `Bus::deliver_to`) as one part with a start and a stop.
//!
//! It owns no queue the loop writes: the loop's TX ring and RX ring are
//! made by the session and their far ends handed in here.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crossbeam::queue::ArrayQueue;

use crate::can::inputs::{Decoded, InputDecoder};
use crate::io::bus::{self, Bus, BusCounters, BusError, LogItem, NullBus, RxHandler, RxSink, TxReceiver};
use crate::io::zenoh_bus::Delivery;
use crate::rt::setup::{self, RtSettings};

/// Why a CAN interface could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenBusError {
    #[error("{0}")]
    BadZenohName(String),
    #[error("CAN interface {iface}: CAN over zenoh needs the launch file's [zenoh] section (its endpoints)")]
    NeedsZenoh { iface: String },
    #[error("CAN interface {iface}: {source}")]
    Zenoh { iface: String, source: BusError },
    #[error(
        "opening CAN interface {iface} (is it up? `ip link add {iface} type vcan && ip link set {iface} up`): {source}"
    )]
    SocketCan { iface: String, source: std::io::Error },
    #[error("CAN interface {iface}: this build has no SocketCAN support (feature `socketcan`)")]
    NoSocketCan { iface: String },
}

/// Opens a CAN transport by interface name: `null` discards frames,
/// `zenoh` / `zenoh:<bus>` is CAN over zenoh on `zenoh`'s session and key
/// prefix (sending with `delivery`), anything else a SocketCAN interface.
pub fn open_bus(
    iface: &str,
    zenoh: Option<(&zenoh::Session, &str)>,
    delivery: Delivery,
) -> Result<Arc<dyn Bus>, OpenBusError> {
    if iface == "null" {
        return Ok(Arc::new(NullBus));
    }
    if let Some(name) = crate::io::zenoh_bus::bus_name(iface) {
        let name = name.map_err(OpenBusError::BadZenohName)?;
        let (session, prefix) = zenoh.ok_or_else(|| OpenBusError::NeedsZenoh { iface: iface.into() })?;
        let b = crate::io::zenoh_bus::ZenohBus::open(session, prefix, name, delivery)
            .map_err(|source| OpenBusError::Zenoh { iface: iface.into(), source })?;
        return Ok(Arc::new(b));
    }
    #[cfg(feature = "socketcan")]
    {
        let b = crate::io::socketcan::SocketCanBus::open(iface)
            .map_err(|source| OpenBusError::SocketCan { iface: iface.into(), source })?;
        Ok(Arc::new(b))
    }
    #[cfg(not(feature = "socketcan"))]
    Err(OpenBusError::NoSocketCan { iface: iface.into() })
}

/// A bus with its TX thread, and its RX thread or the transport's own
/// thread delivering to the RX sink ([`Bus::deliver_to`]).
pub struct BusPart {
    bus: Arc<dyn Bus>,
    pending: Option<(TxReceiver, rtrb::Producer<Decoded>, InputDecoder)>,
    log: Option<Arc<ArrayQueue<LogItem>>>,
    counters: Arc<BusCounters>,
    stop: Arc<AtomicBool>,
    tx: Option<JoinHandle<()>>,
    rx: Option<Rx>,
}

/// Who feeds the RX sink.
enum Rx {
    Thread(JoinHandle<RxSink>),
    /// The transport's thread, through a handler holding the sink.
    Delivered(Arc<Mutex<Option<RxSink>>>),
}

impl BusPart {
    /// A part for `bus`: the far end of the loop's TX ring and the near
    /// end of its RX ring, `log` (if recording) where
    /// every frame is copied, `stop` the I/O threads' stop flag.
    pub fn new(
        bus: Arc<dyn Bus>,
        (tx, accepted): (TxReceiver, rtrb::Producer<Decoded>),
        decoder: InputDecoder,
        log: Option<Arc<ArrayQueue<LogItem>>>,
        counters: Arc<BusCounters>,
        stop: Arc<AtomicBool>,
    ) -> Self {
        Self { bus, pending: Some((tx, accepted, decoder)), log, counters, stop, tx: None, rx: None }
    }

    pub fn name(&self) -> &str {
        self.bus.name()
    }

    /// Starts the TX thread, and the RX thread unless the bus delivers to
    /// the RX sink itself. With a real-time loop at `loop_fifo` the threads
    /// run real-time too, just below it: the wire period is only as steady
    /// as TX, and the rig's heartbeat and feedback must not starve behind
    /// ordinary threads. (A zenoh bus delivers on zenoh's own thread, which
    /// carries every sample before it anyway.)
    pub fn start(&mut self, loop_fifo: Option<i32>) -> std::io::Result<()> {
        let Some((txq, accepted, decoder)) = self.pending.take() else { return Ok(()) };
        let below =
            |by: i32| RtSettings { fifo_priority: loop_fifo.map(|p| (p - by).max(1)), mlockall: false, cpu: None };
        let (b, l, c, s) =
            (Arc::clone(&self.bus), self.log.clone(), Arc::clone(&self.counters), Arc::clone(&self.stop));
        let tx_rt = below(5);
        self.tx = Some(std::thread::Builder::new().name("can-tx".into()).spawn(move || {
            apply_noting("can-tx", &tx_rt);
            bus::tx_thread(b, txq, l, c, s)
        })?);
        let sink = RxSink::new(decoder, accepted, self.log.clone(), Arc::clone(&self.counters));
        // A transport with a thread of its own (zenoh) runs the sink there:
        // no RX thread to wake per sample.
        let shared = Arc::new(Mutex::new(Some(sink)));
        let held = Arc::clone(&shared);
        let handler: RxHandler = Box::new(move |items| {
            if let Ok(mut guard) = held.lock()
                && let Some(sink) = guard.as_mut()
            {
                sink.take(items);
            }
        });
        if self.bus.deliver_to(handler).is_ok() {
            self.rx = Some(Rx::Delivered(shared));
            return Ok(());
        }
        let sink = take_sink(&shared).ok_or_else(|| std::io::Error::other("the RX sink is gone"))?;
        let (b, s) = (Arc::clone(&self.bus), Arc::clone(&self.stop));
        let rx_rt = below(8);
        self.rx = Some(Rx::Thread(std::thread::Builder::new().name("can-rx".into()).spawn(move || {
            apply_noting("can-rx", &rx_rt);
            bus::rx_thread(b, sink, s)
        })?));
        Ok(())
    }

    /// Joins the threads once the stop flag is set: TX sends every frame
    /// still queued before it ends, so the final status frames go out.
    /// Returns the input decoder (its last values and lost-frame count).
    pub fn join(self) -> Option<InputDecoder> {
        if let Some(t) = self.tx
            && t.join().is_err()
        {
            eprintln!("roller-hil: the CAN TX thread panicked");
        }
        match self.rx? {
            Rx::Thread(h) => h.join().ok().map(RxSink::into_decoder),
            Rx::Delivered(shared) => {
                self.bus.stop_delivery();
                take_sink(&shared).map(RxSink::into_decoder)
            }
        }
    }
}

#[cfg(test)]
impl BusPart {
    /// The same part over another bus (a test's misbehaving one).
    pub(super) fn over(mut self, bus: Arc<dyn Bus>) -> Self {
        self.bus = bus;
        self
    }
}

/// The sink out of its shared slot (`None` if a handler panicked holding it).
fn take_sink(shared: &Mutex<Option<RxSink>>) -> Option<RxSink> {
    shared.lock().ok()?.take()
}

/// Applies real-time settings to the calling thread, saying what was refused.
fn apply_noting(thread: &str, rt: &RtSettings) {
    for (ok, note) in setup::apply(rt) {
        if !ok {
            eprintln!("{thread}: {note}");
        }
    }
}
