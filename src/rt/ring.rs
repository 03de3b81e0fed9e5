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
//!
//! A consumer of a periodic producer may also anticipate it
//! ([`Receiver::anticipate`], the loop's `[loop] spin_us`): it sleeps to a
//! window before the next expected push and spins through the window, so
//! it is awake when the push comes. The push is then seen within a clock
//! read, and the producer's notify finds it awake: an atomic swap, not a
//! futex wake (about 5 µs of the loop's tick, 11 µs of hand-off, here).

use std::sync::{Arc, OnceLock};
use std::thread::Thread;
use std::time::Duration;

use super::clock;

/// The producer's end.
pub struct Sender<T> {
    ring: rtrb::Producer<T>,
    consumer: Arc<OnceLock<Thread>>,
}

/// The consumer's end.
pub struct Receiver<T> {
    ring: rtrb::Consumer<T>,
    consumer: Arc<OnceLock<Thread>>,
    anticipation: Option<Anticipation>,
}

/// A periodic producer's rhythm, as its consumer learns it: the period,
/// the window spun through either side of the expected push, when the
/// next push is expected and how late this thread's sleeps end (ns on the
/// monotonic clock).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Anticipation {
    period_ns: u64,
    window_ns: u64,
    expected_ns: Option<u64>,
    overshoot_ns: u64,
}

/// How a wait for a push ended, for [`Anticipation::learn`].
#[derive(Debug, Clone, Copy, PartialEq)]
enum Seen {
    /// The push came while spinning: it arrived then.
    Spinning,
    /// It was already there when the sleep ended: it came earlier.
    AfterSleep,
    /// It woke the parked thread, or nothing came.
    Parked { pushed: bool },
}

impl Anticipation {
    /// Sleep until, and spin until, for the next push; `None` to park
    /// instead: nothing seen yet, or the push is more than a window overdue
    /// (the producer paused or skipped).
    fn plan(&self, now_ns: u64) -> Option<(u64, u64)> {
        let expected = self.expected_ns?;
        let give_up = expected + self.window_ns;
        (now_ns < give_up).then(|| (expected.saturating_sub(self.window_ns + self.overshoot_ns), give_up))
    }

    /// A sleep meant to end at `target_ns` ended at `woke_ns`: the
    /// overshoot is a slowly decaying maximum of these (timer slack and
    /// wake-up), which later sleeps end that much earlier to allow for.
    /// A plan whose sleep would have ended before it began counts as a
    /// sleep on time (`woke_ns = target_ns`), so the overshoot decays then
    /// too. A sample counts for at most a quarter period: a host stall of
    /// several periods would otherwise move every later sleep's end before
    /// the time it starts, and the thread would spin through whole periods
    /// until the overshoot had decayed. Not one window: an ordinary thread's
    /// sleeps end up to 80 µs late here, often more than a window, and a
    /// cap at one window woke it after the push every period.
    fn slept(&mut self, target_ns: u64, woke_ns: u64) {
        let late = woke_ns.saturating_sub(target_ns).min(self.period_ns / 4);
        self.overshoot_ns = late.max(self.overshoot_ns - self.overshoot_ns / 8);
    }

    /// Moves the expectation on after a wait that ended at `now_ns`. A push
    /// seen while spinning fixes the phase; one found after the sleep
    /// arrived at some unknown earlier time, so the next is expected half a
    /// window earlier than this one was, until a push is caught spinning.
    fn learn(&mut self, seen: Seen, now_ns: u64) {
        self.expected_ns = match (seen, self.expected_ns) {
            (Seen::Spinning, _) | (Seen::Parked { pushed: true }, _) => Some(now_ns + self.period_ns),
            (Seen::AfterSleep, Some(e)) => Some(e + self.period_ns - self.window_ns / 2),
            (Seen::AfterSleep, None) => Some(now_ns + self.period_ns),
            (Seen::Parked { pushed: false }, e) => e,
        };
    }
}

/// A ring of `capacity` items (allocated here, once).
pub fn ring<T>(capacity: usize) -> (Sender<T>, Receiver<T>) {
    let (p, c) = rtrb::RingBuffer::new(capacity);
    let consumer = Arc::new(OnceLock::new());
    (Sender { ring: p, consumer: Arc::clone(&consumer) }, Receiver { ring: c, consumer, anticipation: None })
}

impl<T> Sender<T> {
    /// Queues `v`; a full ring hands it back. Wait-free.
    pub fn push(&mut self, v: T) -> Result<(), T> {
        self.ring.push(v).map_err(|rtrb::PushError::Full(v)| v)
    }

    /// Queues as many of `items` as fit, in order, and returns how many:
    /// one commit, so the consumer sees them all at once. Wait-free.
    ///
    /// Why not a push each: a consumer spinning on the ring (see
    /// [`Receiver::anticipate`]) pops the first item while the producer
    /// writes the next, and every push then waits for the index's cache
    /// line to come back from the consumer's core.
    pub fn push_slice(&mut self, items: &[T]) -> usize
    where
        T: Copy,
    {
        self.ring.push_partial_slice(items).0.len()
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

    /// Whether `n` more items fit, or nobody will ever pop them (the
    /// consumer is gone): what an unpaced producer waits for.
    pub fn has_room(&self, n: usize) -> bool {
        self.ring.is_abandoned() || self.ring.slots() >= n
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
    pub fn wait(&mut self, timeout: Duration) {
        self.register();
        let plan = self.anticipation.and_then(|a| a.plan(clock::now_ns()));
        let mut seen = None;
        if let (Some((sleep_to, give_up)), Some(a)) = (plan, self.anticipation.as_mut()) {
            if sleep_to > clock::now_ns() {
                clock::sleep_until(sleep_to);
                a.slept(sleep_to, clock::now_ns());
            } else {
                a.slept(sleep_to, sleep_to);
            }
            seen = (!self.ring.is_empty()).then_some(Seen::AfterSleep);
            while seen.is_none() && clock::now_ns() < give_up {
                std::hint::spin_loop();
                seen = (!self.ring.is_empty()).then_some(Seen::Spinning);
            }
        }
        if self.ring.is_empty() {
            std::thread::park_timeout(timeout);
        }
        if let Some(a) = self.anticipation.as_mut() {
            a.learn(seen.unwrap_or(Seen::Parked { pushed: !self.ring.is_empty() }), clock::now_ns());
        }
    }

    /// From now on, [`Receiver::wait`] expects a push every `period_ns`
    /// and spins `window_ns` either side of it (see the module notes);
    /// a window of 0 turns it off. It costs up to two windows of CPU per
    /// period (the window either side) and the sleeps' learnt overshoot
    /// (at most a quarter period, decaying after a stall), spent in this
    /// thread.
    pub fn anticipate(&mut self, period_ns: u64, window_ns: u64) {
        self.anticipation =
            (window_ns > 0).then_some(Anticipation { period_ns, window_ns, expected_ns: None, overshoot_ns: 0 });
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

    #[test]
    fn a_slice_queues_the_prefix_that_fits_in_order() {
        let (mut tx, mut rx) = ring::<u32>(4);
        assert_eq!(tx.push(1), Ok(()));
        assert_eq!(tx.push_slice(&[2, 3, 4, 5, 6]), 3);
        assert_eq!(tx.push_slice(&[7]), 0);
        assert_eq!(std::iter::from_fn(|| rx.pop()).collect::<Vec<_>>(), [1, 2, 3, 4]);
        assert_eq!(tx.push_slice(&[]), 0);
        assert_eq!(tx.push_slice(&[8, 9]), 2);
        assert_eq!((rx.pop(), rx.pop(), rx.pop()), (Some(8), Some(9), None));
    }

    #[test]
    fn the_plan_sleeps_to_a_window_and_the_overshoot_before_the_push_and_spins_a_window_past_it() {
        let a =
            Anticipation { period_ns: 1_000_000, window_ns: 50_000, expected_ns: Some(11_000_000), overshoot_ns: 0 };
        assert_eq!(a.plan(10_100_000), Some((10_950_000, 11_050_000)));
        let late = Anticipation { overshoot_ns: 80_000, ..a };
        assert_eq!(late.plan(10_100_000), Some((10_870_000, 11_050_000)));
        // More than a window overdue, or nothing seen yet: park.
        assert_eq!(a.plan(11_050_000), None);
        assert_eq!(Anticipation { expected_ns: None, ..a }.plan(0), None);
    }

    /// The regression: one sleep that a host stall ended 9 ms late set the
    /// overshoot to 9 ms, every later plan then ended its sleep before it
    /// began, and the consumer spun through whole periods for good (the
    /// overshoot decays only after a sleep).
    #[test]
    fn one_stalled_sleep_does_not_leave_the_consumer_spinning_for_good() {
        let mut a =
            Anticipation { period_ns: 1_000_000, window_ns: 50_000, expected_ns: Some(11_000_000), overshoot_ns: 0 };
        a.slept(10_950_000, 19_950_000);
        let (sleep_to, give_up) = a.plan(10_100_000).expect("a plan");
        assert!(sleep_to >= 11_000_000 - 50_000 - 250_000, "sleeps until {sleep_to}");
        assert_eq!(give_up, 11_050_000);
        // Plans that cannot sleep decay it as sleeps on time do.
        for _ in 0..20 {
            a.slept(sleep_to, sleep_to);
        }
        assert!(a.overshoot_ns < a.window_ns, "overshoot {} ns after 20 periods", a.overshoot_ns);
    }

    /// Pushes every 1 ms at 73 µs past the ms, each sleep ending `late_ns`
    /// after its target: the expectation must lock onto the pushes, with
    /// every push caught while spinning from some period on.
    fn assert_pushes_are_caught_spinning_with_sleeps_late_by(late_ns: u64) {
        let mut a = Anticipation { period_ns: 1_000_000, window_ns: 50_000, expected_ns: None, overshoot_ns: 0 };
        let push = |k: u64| k * 1_000_000 + 73_000;
        a.learn(Seen::Parked { pushed: true }, push(0) + 11_000);
        let mut caught = Vec::new();
        for k in 1..40 {
            let (sleep_to, give_up) = a.plan(push(k - 1) + 60_000).expect("a plan");
            let woke = sleep_to + late_ns;
            a.slept(sleep_to, woke);
            let seen = if woke >= push(k) { Seen::AfterSleep } else { Seen::Spinning };
            assert!(push(k) < give_up, "push {k} after the window");
            a.learn(seen, woke.max(push(k)));
            caught.push(seen == Seen::Spinning);
        }
        assert!(caught[5..].iter().all(|&c| c), "{caught:?}");
    }

    /// The regression: sleeps of an ordinary thread end up to 80 µs late
    /// here, more than a 50 µs window; with the learnt overshoot capped at
    /// one window, every sleep ended after the push and no push was caught
    /// while spinning (the hand-off was as slow as a parked wake-up).
    /// Simulated: pushes every 1 ms, sleeps ending 120 µs late.
    #[test]
    fn sleeps_later_than_a_window_still_end_before_the_push() {
        assert_pushes_are_caught_spinning_with_sleeps_late_by(120_000);
    }

    /// The regression: sleeps that end later than the window made a push
    /// found after the sleep set the phase, and the expectation drifted a
    /// sleep's lateness later every period (the consumer saw pushes up to a
    /// period late). Simulated: sleeps ending 80 µs late.
    #[test]
    fn late_sleeps_do_not_drag_the_expected_push_later_every_period() {
        assert_pushes_are_caught_spinning_with_sleeps_late_by(80_000);
    }

    /// An anticipating consumer sees a periodic push within its window,
    /// and one that stops coming does not keep it spinning.
    #[test]
    fn an_anticipating_consumer_sees_each_periodic_push() {
        let (mut tx, mut rx) = ring::<u64>(16);
        rx.anticipate(2_000_000, 200_000);
        let consumer = std::thread::spawn(move || {
            let mut got = 0;
            while got < 20 {
                match rx.pop() {
                    Some(_) => got += 1,
                    None => rx.wait(Duration::from_secs(60)),
                }
            }
            rx.anticipation.and_then(|a| a.expected_ns).is_some()
        });
        let start = clock::now_ns() + 5_000_000;
        for k in 0..20 {
            clock::sleep_until(start + k * 2_000_000);
            assert_eq!(tx.push(k), Ok(()));
            tx.notify();
        }
        assert!(consumer.join().unwrap());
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
