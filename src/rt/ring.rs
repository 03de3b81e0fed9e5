//! A bounded, wait-free single-producer single-consumer ring (`rtrb`) whose
//! consumer thread can sleep until the producer has pushed, instead of
//! polling on a timer.
//!
//! Why: the loop hands every tick to I/O threads (CAN TX, zenoh). Polled
//! every few hundred µs, a tick waited on average half a poll period
//! before it left; polled faster, the thread burnt a core's wake-ups for
//! nothing. Here the producer calls [`Sender::notify`] after a tick's
//! pushes: an atomic swap when the consumer is awake, one futex wake when
//! it sleeps. Neither allocates nor blocks, so the loop may call it.
//!
//! The consumer registers itself on its first [`Receiver::wait`] (or
//! [`Receiver::register`]); until then `notify` does nothing, so a ring
//! nobody waits on (the recorder's, drained on its own schedule) costs one
//! atomic load per notify. `wait` takes a timeout: a wake-up that could
//! not be delivered (the consumer not yet registered) is bounded by it.

use std::sync::{Arc, OnceLock};
use std::thread::Thread;
use std::time::Duration;

/// The producer's end.
pub struct Sender<T> {
    ring: rtrb::Producer<T>,
    consumer: Arc<OnceLock<Thread>>,
}

/// The consumer's end.
pub struct Receiver<T> {
    ring: rtrb::Consumer<T>,
    consumer: Arc<OnceLock<Thread>>,
}

/// A ring of `capacity` items (allocated here, once).
pub fn ring<T>(capacity: usize) -> (Sender<T>, Receiver<T>) {
    let (p, c) = rtrb::RingBuffer::new(capacity);
    let consumer = Arc::new(OnceLock::new());
    (Sender { ring: p, consumer: Arc::clone(&consumer) }, Receiver { ring: c, consumer })
}

impl<T> Sender<T> {
    /// Queues `v`; a full ring hands it back. Wait-free.
    pub fn push(&mut self, v: T) -> Result<(), T> {
        self.ring.push(v).map_err(|rtrb::PushError::Full(v)| v)
    }

    /// Wakes the consumer if it sleeps in [`Receiver::wait`]. Real-time
    /// safe: no allocation, no lock; a system call only if it is asleep.
    pub fn notify(&self) {
        if let Some(t) = self.consumer.get() {
            t.unpark();
        }
    }

    /// Free slots.
    pub fn slots(&self) -> usize {
        self.ring.slots()
    }
}

impl<T> Receiver<T> {
    /// The oldest queued item.
    pub fn pop(&mut self) -> Option<T> {
        self.ring.pop().ok()
    }

    /// Whether nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// Makes the calling thread the one [`Sender::notify`] wakes. Only the
    /// first call counts: the consumer is one thread for the ring's life.
    pub fn register(&self) {
        // A second registration (the same thread) is a no-op by design.
        let _ = self.consumer.set(std::thread::current());
    }

    /// Sleeps until the producer notifies or `timeout` passes, whichever is
    /// first; returns at once if a notify came since the last wait. Call it
    /// only after finding the ring empty.
    pub fn wait(&self, timeout: Duration) {
        self.register();
        if self.ring.is_empty() {
            std::thread::park_timeout(timeout);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_hands_the_item_back_and_keeps_order() {
        let (mut tx, mut rx) = ring::<u32>(2);
        assert_eq!(tx.push(1), Ok(()));
        assert_eq!(tx.push(2), Ok(()));
        assert_eq!(tx.push(3), Err(3));
        assert_eq!(tx.slots(), 0);
        assert_eq!((rx.pop(), rx.pop(), rx.pop()), (Some(1), Some(2), None));
        assert!(rx.is_empty());
    }

    /// The consumer sleeps with a one-minute timeout; only the notify can
    /// end its wait early. A few waits allow for spurious wake-ups.
    #[test]
    fn notify_wakes_a_waiting_consumer() {
        let (mut tx, mut rx) = ring::<u32>(4);
        let consumer = std::thread::spawn(move || {
            rx.register();
            for _ in 0..3 {
                if let Some(v) = rx.pop() {
                    return v;
                }
                rx.wait(Duration::from_secs(60));
            }
            rx.pop().expect("never woken")
        });
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(tx.push(7), Ok(()));
        tx.notify();
        assert_eq!(consumer.join().unwrap(), 7);
    }
}
