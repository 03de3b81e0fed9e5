//! The recorder part of a session: one thread that drains the loop's rings
//! (tick records, statuses, the input log) and the bus log into the CSV,
//! the MCAP, the candump log, the live rig comparison and a progress sink,
//! until the session stops and every ring is empty.
//!
//! It never blocks the loop: the rings are wait-free and, when full, the
//! loop drops and counts (see `rt::runloop`).

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam::queue::ArrayQueue;

use super::monitor::RigMonitor;
use crate::csvout;
use crate::io::bridge::LoggedInput;
use crate::io::bus::{self, LogItem};
use crate::io::mcap_rec::Recorder;
use crate::rt::runloop::{StatusRecord, TickRecord};

use super::realtime::RunError;

/// Where the per-second loop statistics go while the session runs (a
/// progress bar, status lines, or nothing); the CLI decides.
pub trait Progress: Send {
    fn status(&mut self, s: &StatusRecord);
    /// The session has drained its rings: clear what was drawn.
    fn finish(&mut self) {}
}

/// Recorder files are written in 64 KiB pieces: on a kernel without
/// preemption (the UML test guest) one large write holds the CPU long
/// enough to stall the loop (1 MiB writes stalled it by ~55 ms there).
pub fn create(path: &Path) -> Result<BufWriter<File>, RunError> {
    let io = |source| RunError::File { path: path.to_path_buf(), source };
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(io)?;
    }
    Ok(BufWriter::with_capacity(64 << 10, File::create(path).map_err(io)?))
}

/// Status records `status.json` keeps: the last 10 minutes at the default
/// 1 s period. The recording's `/loop/stats` has all of them; a day-long
/// run kept every one in memory (about 100 B a second, the larger part of
/// the bridge's residual growth in the 60-min soak).
pub const STATUS_HISTORY_MAX: usize = 600;

/// The newest [`STATUS_HISTORY_MAX`] status records, and how many older
/// ones were let go. Allocated once.
#[derive(Debug, Clone)]
pub struct StatusHistory {
    pub records: VecDeque<StatusRecord>,
    pub dropped: u64,
}

impl Default for StatusHistory {
    fn default() -> Self {
        Self { records: VecDeque::with_capacity(STATUS_HISTORY_MAX), dropped: 0 }
    }
}

impl StatusHistory {
    pub fn push(&mut self, s: StatusRecord) {
        if self.records.len() == STATUS_HISTORY_MAX {
            self.records.pop_front();
            self.dropped += 1;
        }
        self.records.push_back(s);
    }
}

/// What the recorder hands back at the end.
pub struct Recorded {
    /// The newest status records, in order.
    pub history: StatusHistory,
    /// candump lines written.
    pub candump_lines: u64,
    /// MCAP messages and part files written, when recording.
    pub mcap: Option<crate::io::mcap_rec::Finished>,
    /// The live rig comparison, when a rig is driven.
    pub monitor: Option<RigMonitor>,
    /// The rig's response to a played drive.
    pub response: Option<super::drive::Response>,
}

/// Everything the recorder thread owns.
pub struct RecorderPart {
    pub records: crate::rt::ring::Receiver<TickRecord>,
    pub statuses: rtrb::Consumer<StatusRecord>,
    pub input_log: Option<rtrb::Consumer<LoggedInput>>,
    pub bus_log: Arc<ArrayQueue<LogItem>>,
    pub csv: Option<(BufWriter<File>, std::path::PathBuf)>,
    pub candump: Option<(BufWriter<File>, std::path::PathBuf, String)>,
    pub mcap: Option<Recorder>,
    pub monitor: Option<RigMonitor>,
    pub response: Option<super::drive::ResponseCapture>,
    /// Live comparison documents and statuses forwarded to zenoh.
    pub zenoh_docs: Option<Arc<ArrayQueue<(&'static str, String)>>>,
    pub zenoh_status: Option<Arc<ArrayQueue<StatusRecord>>>,
    pub progress: Box<dyn Progress>,
    /// DBC message names and signal counts, for the input log's schema.
    pub messages: (Vec<String>, Vec<usize>),
    pub t_decimals: usize,
    pub rate_hz: f64,
    pub stop: Arc<AtomicBool>,
}

impl RecorderPart {
    /// The thread body: drains until stopped and empty, then finishes the files.
    pub fn run(mut self) -> Result<Recorded, RunError> {
        let (mut buf, mut row) = (String::with_capacity(512), Vec::with_capacity(512));
        let mut history = StatusHistory::default();
        let mut lines = 0u64;
        loop {
            let any = self.drain_ticks(&mut row)?
                | self.drain_inputs()?
                | self.drain_bus_log(&mut buf, &mut lines)?
                | self.drain_statuses(&mut history)?;
            if !any {
                if self.stop.load(Ordering::Acquire) && self.all_empty() {
                    return self.finish(history, lines);
                }
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
        }
    }

    fn all_empty(&self) -> bool {
        self.records.is_empty()
            && self.statuses.is_empty()
            && self.bus_log.is_empty()
            && self.input_log.as_ref().is_none_or(|q| q.is_empty())
    }

    fn drain_ticks(&mut self, buf: &mut Vec<u8>) -> Result<bool, RunError> {
        let mut any = false;
        while let Some(r) = self.records.pop() {
            any = true;
            if let Some(c) = self.response.as_mut() {
                c.push(&r);
            }
            if let Some(l) = self.monitor.as_mut()
                && let Some(doc) = l.push(&r)
            {
                if let Some(m) = self.mcap.as_mut() {
                    m.live(&doc, r.outputs.t_s)?;
                }
                if let Some(q) = &self.zenoh_docs {
                    // A full queue drops its oldest document: zenoh gets the newest.
                    let _ = q.force_push(("compare/live", doc));
                }
            }
            if let Some((w, path)) = self.csv.as_mut() {
                buf.clear();
                csvout::push_row(buf, &r.outputs, self.t_decimals);
                w.write_all(buf).map_err(|source| RunError::File { path: path.clone(), source })?;
            }
            if let Some(m) = self.mcap.as_mut() {
                m.tick(&r)?;
            }
        }
        Ok(any)
    }

    fn drain_inputs(&mut self) -> Result<bool, RunError> {
        let mut any = false;
        if let (Some(q), Some(m)) = (self.input_log.as_mut(), self.mcap.as_mut()) {
            while let Ok(li) = q.pop() {
                any = true;
                m.input(&li, &self.messages.0, &self.messages.1, li.tick as f64 / self.rate_hz)?;
            }
        }
        Ok(any)
    }

    fn drain_bus_log(&mut self, buf: &mut String, lines: &mut u64) -> Result<bool, RunError> {
        let mut any = false;
        while let Some(item) = self.bus_log.pop() {
            any = true;
            if let Some((w, path, iface)) = self.candump.as_mut() {
                buf.clear();
                bus::candump_line(buf, iface, &item);
                w.write_all(buf.as_bytes()).map_err(|source| RunError::File { path: path.clone(), source })?;
                *lines += 1;
            }
            if let Some(m) = self.mcap.as_mut() {
                m.can(&item)?;
            }
        }
        Ok(any)
    }

    fn drain_statuses(&mut self, history: &mut StatusHistory) -> Result<bool, RunError> {
        let mut any = false;
        while let Ok(s) = self.statuses.pop() {
            any = true;
            self.progress.status(&s);
            if let Some(m) = self.mcap.as_mut() {
                m.stats(&s)?;
            }
            if let Some(z) = &self.zenoh_status {
                // As above: zenoh gets the newest statuses.
                let _ = z.force_push(s);
            }
            history.push(s);
        }
        Ok(any)
    }

    fn finish(mut self, history: StatusHistory, candump_lines: u64) -> Result<Recorded, RunError> {
        if let Some((w, path)) = self.csv.as_mut() {
            w.flush().map_err(|source| RunError::File { path: path.clone(), source })?;
        }
        if let Some((w, path, _)) = self.candump.as_mut() {
            w.flush().map_err(|source| RunError::File { path: path.clone(), source })?;
        }
        self.progress.finish();
        let mcap = match self.mcap.take() {
            Some(m) => Some(m.finish()?),
            None => None,
        };
        let response = self.response.map(super::drive::ResponseCapture::finish);
        Ok(Recorded { history, candump_lines, mcap, monitor: self.monitor, response })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_history_keeps_the_newest_records_in_its_first_allocation() {
        let record = |ticks: u64| StatusRecord {
            t_s: ticks as f64 * 1e-3,
            ticks,
            state: Default::default(),
            overruns: 0,
            skipped_ticks: 0,
            lateness_p50_us: 0.0,
            lateness_p99_us: 0.0,
            lateness_max_us: 0.0,
            compute_p99_us: 0.0,
            rx_rejected: 0,
            io_errors: 0,
            dropped_records: 0,
        };
        let mut h = StatusHistory::default();
        let capacity = h.records.capacity();
        // An hour of 1 s statuses: every one used to stay in memory.
        for s in 1..=3600 {
            h.push(record(s * 1000));
        }
        assert_eq!((h.records.len(), h.dropped), (STATUS_HISTORY_MAX, 3600 - STATUS_HISTORY_MAX as u64));
        assert_eq!(h.records.front().map(|r| r.ticks), Some((3601 - STATUS_HISTORY_MAX as u64) * 1000));
        assert_eq!(h.records.back().map(|r| r.ticks), Some(3_600_000));
        assert_eq!(h.records.capacity(), capacity, "no allocation after the first");
    }
}
