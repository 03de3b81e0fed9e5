//! CAN over zenoh: a [`Bus`] whose frames travel as zenoh samples on
//! `roller/<rig-id>/can/<bus>` (`can::tunnel` layout), for a rig on
//! Ethernet, the rig emulator on another host, or any machine without
//! CAN. Like a CAN socket, a node receives every other node's frames but
//! not its own. The frames are the DBC frames, E2E included, so the RX
//! sink validates them exactly as frames from SocketCAN; the bus hands
//! them to it in zenoh's subscriber callback (`Bus::deliver_to`), or
//! queues them for `recv_batch`. It must not be used from the loop
//! thread: sends and receives take locks.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Locality;

use super::bus::{Bus, BusError, RxHandler, RxItem};
use crate::can::Frame;
use crate::can::tunnel::{self, Record};

/// Received items queued for `recv_batch` at most; beyond that the oldest
/// go (a receiver that far behind reads stale frames anyway; the E2E
/// counters then report them as lost).
const INBOX: usize = 8_192;

/// How an interface name selects the zenoh bus: `zenoh` or `zenoh:<bus>`.
/// Returns the bus name (`can0` for plain `zenoh`), or `None` for a CAN
/// interface name.
pub fn bus_name(iface: &str) -> Option<Result<&str, String>> {
    let rest = iface.strip_prefix("zenoh")?;
    let name = match rest.strip_prefix(':') {
        None if rest.is_empty() => "can0",
        Some(n) if !n.is_empty() && n.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-') => n,
        _ => {
            return Some(Err(format!(
                "interface `{iface}`: expected `zenoh` or `zenoh:<bus>` with a bus name of letters, digits, `_` or `-`"
            )));
        }
    };
    Some(Ok(name))
}

/// What a sender does when the zenoh transport cannot keep up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Drop the frame, as a CAN controller loses arbitration or a full
    /// queue: the bridge's outputs, whose receivers count the loss by the
    /// E2E alive counters. The sender never blocks.
    Lossy,
    /// Wait until the transport takes the frame: a replay or a recording
    /// played back, where every frame matters and the sender is not the
    /// real-time loop (its lateness shows in its pacing statistics).
    Lossless,
}

#[derive(Default)]
struct Inbox {
    items: Mutex<VecDeque<RxItem>>,
    ready: Condvar,
    /// Set by [`Bus::deliver_to`]: received items go here instead of `items`.
    handler: Mutex<Option<RxHandler>>,
    overflowed: AtomicU64,
    bad_payloads: AtomicU64,
}

/// Items handed to a delivery handler per call at most.
const DELIVER_BATCH: usize = 32;

impl Inbox {
    /// Files one sample's records: to the handler if one is set, else to
    /// the queue for `recv_batch`. The handler's lock is held while the
    /// records are decoded, so `deliver_to` and `stop_delivery` switch
    /// between the two at a sample boundary.
    fn file(&self, bytes: &[u8]) -> Result<usize, tunnel::TunnelError> {
        let Ok(mut handler) = self.handler.lock() else { return Ok(0) };
        let item = |rec| match rec {
            Record::Frame(f) => RxItem::Frame(f),
            Record::Error { bus_off } => RxItem::Error { bus_off },
        };
        if let Some(deliver) = handler.as_mut() {
            let mut batch = [RxItem::Error { bus_off: false }; DELIVER_BATCH];
            let mut n = 0;
            let r = tunnel::decode(bytes, |rec| {
                batch[n] = item(rec);
                n += 1;
                if n == DELIVER_BATCH {
                    deliver(&batch);
                    n = 0;
                }
            });
            if n > 0 {
                deliver(&batch[..n]);
            }
            return r;
        }
        drop(handler);
        let Ok(mut q) = self.items.lock() else { return Ok(0) };
        let r = tunnel::decode(bytes, |rec| {
            if q.len() >= INBOX {
                q.pop_front();
                self.overflowed.fetch_add(1, Ordering::Relaxed);
            }
            q.push_back(item(rec));
        });
        drop(q);
        self.ready.notify_one();
        r
    }
}

pub struct ZenohBus {
    name: String,
    publisher: Publisher<'static>,
    _subscriber: Subscriber<()>,
    inbox: Arc<Inbox>,
}

impl ZenohBus {
    /// The bus `bus` under `prefix` (`roller/<rig-id>`) on an open session,
    /// sending with `delivery`.
    pub fn open(session: &zenoh::Session, prefix: &str, bus: &str, delivery: Delivery) -> Result<Self, BusError> {
        let e = |x: zenoh::Error| BusError::Io(std::io::Error::other(format!("zenoh bus {bus}: {x}")));
        let key = format!("{prefix}/can/{bus}");
        let publisher = session
            .declare_publisher(key.clone())
            .encoding(Encoding::APPLICATION_OCTET_STREAM)
            .congestion_control(match delivery {
                Delivery::Lossy => CongestionControl::Drop,
                Delivery::Lossless => CongestionControl::Block,
            })
            .priority(Priority::RealTime)
            // Not express: zenoh gives every express message a batch of its
            // own from a priority queue of two, and drops a droppable one at
            // once when both are in flight. Behind a busy core zenoh's TX
            // task is late by more than two ticks' sends often enough that
            // a drive play lost 1000-2000 of its 12 000 setpoints (no floor
            // frame echoed them). Batched, a late TX task finds the ticks'
            // frames waiting in one batch; an idle one still sends each put
            // as soon as it is written (zenoh's adaptive batching backs off
            // only while bytes keep arriving).
            .express(false)
            .wait()
            .map_err(e)?;
        let inbox = Arc::new(Inbox::default());
        let ib = Arc::clone(&inbox);
        let key2 = key.clone();
        let subscriber = session
            .declare_subscriber(key)
            // Not our own frames, as on a CAN socket.
            .allowed_origin(Locality::Remote)
            .callback(move |sample| {
                if let Err(why) = ib.file(&sample.payload().to_bytes()) {
                    // Counted; the first few are named so a broken sender is easy to find.
                    if ib.bad_payloads.fetch_add(1, Ordering::Relaxed) < 5 {
                        eprintln!("zenoh bus {key2}: bad sample ({why}); the records before it were kept");
                    }
                }
            })
            .wait()
            .map_err(e)?;
        Ok(Self { name: format!("zenoh:{bus}"), publisher, _subscriber: subscriber, inbox })
    }

    /// Received items dropped because the reader fell `INBOX` items behind.
    pub fn overflowed(&self) -> u64 {
        self.inbox.overflowed.load(Ordering::Relaxed)
    }

    /// Samples that were not valid batches.
    pub fn bad_payloads(&self) -> u64 {
        self.inbox.bad_payloads.load(Ordering::Relaxed)
    }

    fn put(&self, bytes: Vec<u8>) -> Result<(), BusError> {
        self.publisher.put(bytes).wait().map_err(|e| BusError::Io(std::io::Error::other(format!("{}: {e}", self.name))))
    }
}

impl Bus for ZenohBus {
    fn send(&self, f: &Frame) -> Result<(), BusError> {
        self.send_batch(std::slice::from_ref(f)).1
    }

    /// One sample per batch.
    fn send_batch(&self, frames: &[Frame]) -> (usize, Result<(), BusError>) {
        if frames.is_empty() {
            return (0, Ok(()));
        }
        let mut out = Vec::with_capacity(1 + frames.len() * 16);
        tunnel::begin(&mut out);
        for f in frames {
            tunnel::push_frame(&mut out, f);
        }
        match self.put(out) {
            Ok(()) => (frames.len(), Ok(())),
            Err(e) => (0, Err(e)),
        }
    }

    fn recv(&self, timeout: Duration) -> Result<Option<RxItem>, BusError> {
        let mut one = [RxItem::Error { bus_off: false }];
        Ok((self.recv_batch(timeout, &mut one)? == 1).then_some(one[0]))
    }

    fn recv_batch(&self, timeout: Duration, out: &mut [RxItem]) -> Result<usize, BusError> {
        let poisoned = || BusError::Io(std::io::Error::other("zenoh bus inbox poisoned"));
        let mut q = self.inbox.items.lock().map_err(|_| poisoned())?;
        if q.is_empty() && !timeout.is_zero() {
            q = self.inbox.ready.wait_timeout_while(q, timeout, |q| q.is_empty()).map_err(|_| poisoned())?.0;
        }
        let n = q.len().min(out.len());
        for (slot, item) in out.iter_mut().zip(q.drain(..n)) {
            *slot = item;
        }
        Ok(n)
    }

    /// Runs `deliver` in zenoh's callback, after the items queued so far.
    fn deliver_to(&self, mut deliver: RxHandler) -> Result<(), RxHandler> {
        let (Ok(mut handler), Ok(mut q)) = (self.inbox.handler.lock(), self.inbox.items.lock()) else {
            return Err(deliver);
        };
        let queued: Vec<RxItem> = q.drain(..).collect();
        drop(q);
        for chunk in queued.chunks(DELIVER_BATCH) {
            deliver(chunk);
        }
        *handler = Some(deliver);
        Ok(())
    }

    fn stop_delivery(&self) {
        // A poisoned lock means a handler panicked: nothing is delivered
        // any more either way.
        let stopped = self.inbox.handler.lock().map(|mut h| h.take());
        drop(stopped);
    }

    /// An error report with the bus-off flag, as a CAN controller sends.
    fn send_bus_off(&self) -> Result<(), BusError> {
        let mut out = Vec::with_capacity(3);
        tunnel::begin(&mut out);
        tunnel::push_error(&mut out, true);
        self.put(out)
    }

    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interface_names_select_the_zenoh_bus() {
        assert_eq!(bus_name("zenoh"), Some(Ok("can0")));
        assert_eq!(bus_name("zenoh:rig_1"), Some(Ok("rig_1")));
        assert_eq!(bus_name("vcan0"), None);
        assert!(bus_name("zenoh:").unwrap().is_err());
        assert!(bus_name("zenoh:a/b").unwrap().is_err());
        assert!(bus_name("zenohx").unwrap().is_err());
    }
}
