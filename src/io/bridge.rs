//! The loop's side of the CAN bridge: a [`TickIo`] that encodes the due
//! frames into the TX queue and takes validated inputs from the RX queue.
//! Queue pushes and atomic loads only, so it is real-time safe.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use crossbeam::queue::ArrayQueue;

use super::bus::BusCounters;
use crate::can::Frame;
use crate::can::inputs::Decoded;
use crate::can::outputs::{LoopStatus, OutputEncoder};
use crate::model::TickOutputs;
use crate::rt::runloop::TickIo;

pub struct QueueIo {
    encoder: OutputEncoder,
    tx: Arc<ArrayQueue<Frame>>,
    rx: Arc<ArrayQueue<Decoded>>,
    counters: Arc<BusCounters>,
    /// Newest accepted frame of each database message.
    pub latest: Vec<Option<Decoded>>,
}

impl QueueIo {
    pub fn new(encoder: OutputEncoder, messages: usize, tx: Arc<ArrayQueue<Frame>>, rx: Arc<ArrayQueue<Decoded>>, counters: Arc<BusCounters>) -> Self {
        Self { encoder, tx, rx, counters, latest: vec![None; messages] }
    }

    pub fn encoder(&self) -> &OutputEncoder {
        &self.encoder
    }
}

impl TickIo for QueueIo {
    fn read(&mut self, _tick: u64) {
        while let Some(d) = self.rx.pop() {
            if let Some(slot) = self.latest.get_mut(d.message) {
                *slot = Some(d);
            }
        }
    }

    fn write(&mut self, out: &TickOutputs, status: &LoopStatus) {
        let (tx, c) = (&self.tx, &self.counters);
        self.encoder.encode_tick(out.tick, out, status, |f| {
            if tx.push(*f).is_err() {
                c.tx_queue_full.fetch_add(1, Ordering::Relaxed);
            }
        });
    }

    fn write_status(&mut self, out: &TickOutputs, status: &LoopStatus) {
        let (tx, c) = (&self.tx, &self.counters);
        self.encoder.encode_status(out, status, |f| {
            if tx.push(*f).is_err() {
                c.tx_queue_full.fetch_add(1, Ordering::Relaxed);
            }
        });
    }

    fn rx_rejected(&self) -> u64 {
        self.counters.rx_rejected.load(Ordering::Relaxed)
    }

    fn io_errors(&self) -> u64 {
        self.counters.io_errors()
    }
}
