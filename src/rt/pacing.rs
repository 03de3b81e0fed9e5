//! Pacing arithmetic for the fixed-rate loop: absolute deadlines on a fixed
//! grid and the overrun policy. Pure: times are plain nanoseconds, so every
//! case is tested without sleeping.

/// What the loop does when a tick ends after the next tick's deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverrunPolicy {
    /// Drop the missed ticks and resume on the original grid (phase kept).
    Skip,
    /// Run the missed ticks back to back until the loop is on time again.
    CatchUp,
    /// As `Skip`, but stop after `after` consecutive overruns.
    SafeStop { after: u32 },
}

/// The decision after a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Sleep until the returned absolute deadline (it may already be past).
    Next { deadline_ns: u64 },
    /// The policy says stop.
    Stop,
}

/// Deadline bookkeeping.
#[derive(Debug, Clone, PartialEq)]
pub struct Pacer {
    pub period_ns: u64,
    deadline_ns: u64,
    policy: OverrunPolicy,
    consecutive: u32,
    /// Ticks that ended after the next deadline.
    pub overruns: u64,
    /// Ticks dropped by `Skip` / `SafeStop`.
    pub skipped_ticks: u64,
}

impl Pacer {
    /// The first tick is due at `start_ns`.
    pub fn new(start_ns: u64, period_ns: u64, policy: OverrunPolicy) -> Self {
        Self {
            period_ns: period_ns.max(1),
            deadline_ns: start_ns,
            policy,
            consecutive: 0,
            overruns: 0,
            skipped_ticks: 0,
        }
    }

    /// Deadline of the tick about to run.
    pub fn deadline_ns(&self) -> u64 {
        self.deadline_ns
    }

    /// Consecutive overruns so far.
    pub fn consecutive_overruns(&self) -> u32 {
        self.consecutive
    }

    /// Puts the next deadline on the first grid point after `now_ns`
    /// without counting an overrun (after the policy stopped the loop, the
    /// wind-down still needs a steady tick).
    pub fn resync(&mut self, now_ns: u64) {
        let next = self.deadline_ns + self.period_ns;
        if now_ns >= next {
            let passed = (now_ns - next) / self.period_ns + 1;
            self.deadline_ns = next + passed * self.period_ns;
        } else {
            self.deadline_ns = next;
        }
        self.consecutive = 0;
    }

    /// Called when the tick that was due at [`Pacer::deadline_ns`] has
    /// finished at `now_ns`; moves the deadline on by the policy.
    pub fn after_tick(&mut self, now_ns: u64) -> Pace {
        let next = self.deadline_ns + self.period_ns;
        if now_ns <= next {
            self.consecutive = 0;
            self.deadline_ns = next;
            return Pace::Next { deadline_ns: next };
        }
        self.overruns += 1;
        self.consecutive += 1;
        // Grid points already passed, `next` included.
        let passed = (now_ns - next) / self.period_ns + 1;
        match self.policy {
            OverrunPolicy::CatchUp => {
                self.deadline_ns = next;
            }
            OverrunPolicy::Skip => {
                self.skipped_ticks += passed;
                self.deadline_ns = next + passed * self.period_ns;
            }
            OverrunPolicy::SafeStop { after } => {
                if self.consecutive >= after {
                    return Pace::Stop;
                }
                self.skipped_ticks += passed;
                self.deadline_ns = next + passed * self.period_ns;
            }
        }
        Pace::Next { deadline_ns: self.deadline_ns }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 1_000_000;

    #[test]
    fn on_time_ticks_follow_the_grid_without_drift() {
        let mut p = Pacer::new(5 * P, P, OverrunPolicy::Skip);
        for k in 1..=1000u64 {
            // Finishing anywhere inside the period never moves the grid.
            let now = p.deadline_ns() + (k * 7919) % P;
            assert_eq!(p.after_tick(now), Pace::Next { deadline_ns: 5 * P + k * P });
        }
        assert_eq!(p.overruns, 0);
    }

    #[test]
    fn skip_drops_missed_ticks_and_keeps_phase() {
        let mut p = Pacer::new(0, P, OverrunPolicy::Skip);
        // Tick 0 ends at 3.5 periods: deadlines 1, 2, 3 are gone; resume at 4.
        assert_eq!(p.after_tick(3 * P + P / 2), Pace::Next { deadline_ns: 4 * P });
        assert_eq!((p.overruns, p.skipped_ticks), (1, 3));
        assert_eq!(p.after_tick(4 * P + 10), Pace::Next { deadline_ns: 5 * P });
        assert_eq!(p.consecutive_overruns(), 0);
    }

    #[test]
    fn catch_up_runs_missed_ticks_back_to_back() {
        let mut p = Pacer::new(0, P, OverrunPolicy::CatchUp);
        assert_eq!(p.after_tick(3 * P + P / 2), Pace::Next { deadline_ns: P });
        // The next ticks are already due; they run at once and overrun until caught up.
        assert_eq!(p.after_tick(3 * P + P / 2 + 100), Pace::Next { deadline_ns: 2 * P });
        assert_eq!(p.after_tick(3 * P + P / 2 + 200), Pace::Next { deadline_ns: 3 * P });
        assert_eq!(p.after_tick(3 * P + P / 2 + 300), Pace::Next { deadline_ns: 4 * P });
        assert_eq!(p.after_tick(3 * P + P / 2 + 400), Pace::Next { deadline_ns: 5 * P });
        assert_eq!((p.overruns, p.skipped_ticks), (3, 0));
    }

    #[test]
    fn safe_stop_after_n_consecutive_overruns() {
        let mut p = Pacer::new(0, P, OverrunPolicy::SafeStop { after: 3 });
        let mut now = 0;
        for _ in 0..2 {
            now = p.deadline_ns() + 2 * P;
            assert!(matches!(p.after_tick(now), Pace::Next { .. }));
        }
        // An on-time tick resets the count.
        assert!(matches!(p.after_tick(p.deadline_ns() + 1), Pace::Next { .. }));
        let _ = now;
        for _ in 0..2 {
            assert!(matches!(p.after_tick(p.deadline_ns() + 2 * P), Pace::Next { .. }));
        }
        assert_eq!(p.after_tick(p.deadline_ns() + 2 * P), Pace::Stop);
    }
}
