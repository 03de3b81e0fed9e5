//! The zenoh part of a session: the zenoh session (shared with a CAN-over-
//! zenoh bus), and the thread that publishes tick records, statuses and
//! rig documents and feeds measured samples and rig commands to the loop.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::thread::JoinHandle;

use crossbeam::queue::ArrayQueue;

use crate::config::launch::ZenohSettings;
use crate::io::zenoh_io::{self, ZenohCounters, ZenohError};
use crate::rt::runloop::StatusRecord;

pub use crate::io::zenoh_io::ZenohEnds;

pub struct ZenohPart {
    settings: ZenohSettings,
    session: Option<zenoh::Session>,
    prefix: String,
    ends: Option<ZenohEnds>,
    /// Statuses the recorder forwards (a full queue drops the oldest).
    pub status: Arc<ArrayQueue<StatusRecord>>,
    /// `(key suffix, JSON)` documents: rig state, live comparison.
    pub docs: Arc<ArrayQueue<(&'static str, String)>>,
    pub counters: Arc<ZenohCounters>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), ZenohError>>>,
}

impl ZenohPart {
    /// Opens the zenoh session of `settings`; nothing is declared yet.
    pub fn open(settings: &ZenohSettings, stop: Arc<AtomicBool>) -> Result<Self, ZenohError> {
        Ok(Self {
            session: Some(zenoh_io::open(settings)?),
            prefix: zenoh_io::prefix(settings),
            settings: settings.clone(),
            ends: None,
            status: Arc::new(ArrayQueue::new(256)),
            docs: Arc::new(ArrayQueue::new(64)),
            counters: Arc::new(ZenohCounters::default()),
            stop,
            thread: None,
        })
    }

    /// The session and key prefix a CAN-over-zenoh bus shares (until
    /// `start` moves the session onto the publisher thread).
    pub fn bus_session(&self) -> Option<(&zenoh::Session, &str)> {
        self.session.as_ref().map(|s| (s, self.prefix.as_str()))
    }

    pub fn attach(&mut self, ends: ZenohEnds) {
        self.ends = Some(ends);
    }

    /// Starts the publisher thread (a no-op without attached ends).
    pub fn start(&mut self) -> std::io::Result<()> {
        let (Some(session), Some(ends)) = (self.session.take(), self.ends.take()) else { return Ok(()) };
        let (z, st, c, s) =
            (self.settings.clone(), Arc::clone(&self.status), Arc::clone(&self.counters), Arc::clone(&self.stop));
        self.thread = Some(
            std::thread::Builder::new()
                .name("zenoh".into())
                .spawn(move || zenoh_io::run(session, z, ends, st, c, s))?,
        );
        Ok(())
    }

    /// Waits for the thread (it drains its queues once the stop flag is
    /// set) and returns the counters. A zenoh error at the end of a run is
    /// reported, not returned: the run itself is over.
    pub fn join(self) -> Arc<ZenohCounters> {
        if let Some(h) = self.thread {
            match h.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => eprintln!("roller-hil: {e}"),
                Err(_) => eprintln!("roller-hil: the zenoh thread panicked"),
            }
        }
        self.counters
    }
}
