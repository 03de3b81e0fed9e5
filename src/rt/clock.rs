//! The monotonic clock and absolute sleeps (`clock_nanosleep` with
//! `TIMER_ABSTIME` on `CLOCK_MONOTONIC`: never a relative sleep, so wake-ups
//! do not accumulate drift).

/// Nanoseconds on `CLOCK_MONOTONIC`.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute monotonic time `deadline_ns` (returns at once
/// if it has passed). Retries on signal interruption.
#[inline]
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec and the remaining-time pointer may be null with TIMER_ABSTIME.
        let r = unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if r != libc::EINTR {
            break;
        }
    }
}

/// Spins on the clock until the absolute time `deadline_ns` (returns at
/// once if it has passed).
///
/// Why: a thread woken from a sleep starts late by the kernel's timer and
/// wake-up path and, on a virtual machine, the vCPU's exit from idle (tens
/// of µs here). The loop sleeps to a little before its deadline and spins
/// the rest, so the tick starts within a clock read of it. Never blocks;
/// no allocation, no lock.
#[inline]
pub fn spin_until(deadline_ns: u64) {
    while now_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeping_then_spinning_never_returns_before_the_deadline() {
        for spin_ns in [0, 1_000, 200_000, u64::MAX] {
            let deadline = now_ns() + 300_000;
            sleep_until(deadline.saturating_sub(spin_ns));
            spin_until(deadline);
            assert!(now_ns() >= deadline, "spin {spin_ns} ns");
        }
    }
}
