//! Real-time setup of the loop thread: `SCHED_FIFO`, `mlockall` and CPU
//! affinity, each optional. Failures are returned as notes for the caller to
//! report once; the loop carries on without the privilege.

/// What to ask the OS for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RtSettings {
    /// `SCHED_FIFO` priority (1–99), if any.
    pub fifo_priority: Option<i32>,
    pub mlockall: bool,
    /// CPU to pin the loop thread to.
    pub cpu: Option<usize>,
}

/// Applies `s` to the calling thread; returns one note per request that was
/// granted or refused.
pub fn apply(s: &RtSettings) -> Vec<(bool, String)> {
    let mut notes = Vec::new();
    // Normal threads get 50 µs of timer slack, which shows up directly as
    // wake-up lateness; the loop wants its deadlines exact.
    // SAFETY: plain prctl on the calling thread.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) } != 0 {
        notes.push((false, format!("timer slack not reduced ({})", std::io::Error::last_os_error())));
    }
    if let Some(prio) = s.fifo_priority {
        let param = libc::sched_param { sched_priority: prio };
        // SAFETY: plain syscall on the calling thread with a valid param.
        let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        notes.push(if r == 0 {
            (true, format!("SCHED_FIFO priority {prio}"))
        } else {
            (
                false,
                format!(
                    "SCHED_FIFO priority {prio} refused ({}); running with normal scheduling",
                    std::io::Error::from_raw_os_error(r)
                ),
            )
        });
    }
    if s.fifo_priority.is_some() {
        notes.push(hold_cpu_dma_latency_zero());
    }
    if s.mlockall {
        // SAFETY: plain syscall.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        notes.push(if r == 0 {
            (true, "memory locked (mlockall)".to_string())
        } else {
            (false, format!("mlockall refused ({}); pages may fault", std::io::Error::last_os_error()))
        });
    }
    if let Some(cpu) = s.cpu {
        // SAFETY: cpu_set_t is plain data; CPU_SET stays within the set for cpu < CPU_SETSIZE.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if cpu < libc::CPU_SETSIZE as usize {
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
            } else {
                -1
            }
        };
        notes.push(if r == 0 {
            (true, format!("pinned to CPU {cpu}"))
        } else {
            (false, format!("CPU affinity {cpu} refused ({})", std::io::Error::last_os_error()))
        });
    }
    notes
}

/// Asks the kernel's PM QoS for zero CPU wake-up latency (no deep C-states),
/// as cyclictest does, by holding `/dev/cpu_dma_latency` open with 0 written
/// for the life of the process.
fn hold_cpu_dma_latency_zero() -> (bool, String) {
    use std::io::Write;
    static HELD: std::sync::OnceLock<std::fs::File> = std::sync::OnceLock::new();
    if HELD.get().is_some() {
        return (true, "cpu_dma_latency already held at 0 µs".into());
    }
    match std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .and_then(|mut f| f.write_all(&0i32.to_ne_bytes()).map(|_| f))
    {
        Ok(f) => {
            let _ = HELD.set(f);
            (true, "cpu_dma_latency set to 0 µs".into())
        }
        Err(e) => (false, format!("cpu_dma_latency not set ({e}); deep C-states may add wake-up latency")),
    }
}
