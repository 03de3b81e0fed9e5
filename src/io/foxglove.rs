//! The live view: a Foxglove WebSocket server (the official `foxglove`
//! crate, protocol `foxglove.sdk.v1`) whose channels mirror the MCAP
//! recording's topics, JSON encoding and schemas.
//!
//! The recorder thread hands every message to a [`FoxgloveTap`]: a push
//! into a bounded wait-free queue, counted as dropped when full. The
//! server's own thread drains the queue into the channels; the SDK keeps a
//! per-client backlog and drops a slow client's oldest messages. Neither
//! the loop nor the recorder ever waits on a client.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use crossbeam::queue::ArrayQueue;
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};

use super::mcap_rec::{ChannelDef, Tap};

/// Messages the server's queue holds (about 4 s of the 8 channels a tick writes, at 1 kHz).
pub const QUEUE_MESSAGES: usize = 32_768;
/// Per-client backlog of the server (the SDK's default is 1024): about
/// 8 s of the 8 channels a tick writes, at 1 kHz.
pub const CLIENT_BACKLOG: usize = 65_536;

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum FoxgloveError {
    #[error("foxglove listen address `{0}`: expected HOST:PORT")]
    Address(String),
    #[error("foxglove server on {addr}: {message}")]
    Start { addr: String, message: String },
    #[error("foxglove channel {topic}: {message}")]
    Channel { topic: String, message: String },
    #[error("starting the foxglove thread: {0}")]
    Thread(std::io::Error),
}

/// One queued message: channel index, log time (ns), JSON payload.
type Queued = (usize, u64, Vec<u8>);

/// The recorder's end: pushes, never waits.
pub struct FoxgloveTap {
    queue: Arc<ArrayQueue<Queued>>,
    dropped: Arc<AtomicU64>,
}

impl Tap for FoxgloveTap {
    fn message(&mut self, channel: usize, log_time_ns: u64, payload: &[u8]) {
        if self.queue.push((channel, log_time_ns, payload.to_vec())).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The running server and its drain thread.
pub struct FoxgloveServer {
    /// The channels' context: the server and channels refer to it weakly.
    _ctx: Arc<Context>,
    handle: Option<WebSocketServerHandle>,
    thread: Option<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    /// Messages the queue refused because it was full.
    pub dropped: Arc<AtomicU64>,
    /// Messages handed to the server.
    pub sent: Arc<AtomicU64>,
    /// The bound port (the one asked for, or the one the OS chose for 0).
    pub port: u16,
}

/// Starts a server on `listen` (`HOST:PORT`) with one channel per
/// definition, and the tap that feeds it.
pub fn start(listen: &str, defs: &[ChannelDef]) -> Result<(FoxgloveServer, FoxgloveTap), FoxgloveError> {
    let (host, port) = listen.rsplit_once(':').ok_or_else(|| FoxgloveError::Address(listen.into()))?;
    let port: u16 = port.parse().map_err(|_| FoxgloveError::Address(listen.into()))?;
    let ctx = Context::new();
    let channels = defs
        .iter()
        .map(|d| {
            ChannelBuilder::new(d.topic)
                .message_encoding("json")
                .schema(Schema::new(d.schema_name, "jsonschema", d.schema.as_bytes()))
                .context(&ctx)
                .build_raw()
                .map_err(|e| FoxgloveError::Channel { topic: d.topic.into(), message: e.to_string() })
        })
        .collect::<Result<Vec<Arc<RawChannel>>, _>>()?;
    let handle = WebSocketServer::new()
        .name(concat!("roller-hil ", env!("CARGO_PKG_VERSION")))
        .bind(host, port)
        .context(&ctx)
        .message_backlog_size(CLIENT_BACKLOG)
        .start_blocking()
        .map_err(|e| FoxgloveError::Start { addr: listen.into(), message: e.to_string() })?;
    let bound = handle.port();
    let queue = Arc::new(ArrayQueue::new(QUEUE_MESSAGES));
    let (stop, dropped, sent) =
        (Arc::new(AtomicBool::new(false)), Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let thread = {
        let (queue, stop, sent) = (Arc::clone(&queue), Arc::clone(&stop), Arc::clone(&sent));
        std::thread::Builder::new()
            .name("foxglove".into())
            .spawn(move || drain(&queue, &channels, &stop, &sent))
            .map_err(FoxgloveError::Thread)?
    };
    let tap = FoxgloveTap { queue, dropped: Arc::clone(&dropped) };
    Ok((
        FoxgloveServer { _ctx: ctx, handle: Some(handle), thread: Some(thread), stop, dropped, sent, port: bound },
        tap,
    ))
}

fn drain(queue: &ArrayQueue<Queued>, channels: &[Arc<RawChannel>], stop: &AtomicBool, sent: &AtomicU64) {
    loop {
        let mut any = false;
        while let Some((ch, t, payload)) = queue.pop() {
            any = true;
            if let Some(c) = channels.get(ch) {
                c.log_with_meta(&payload, PartialMetadata { log_time: Some(t) });
                sent.fetch_add(1, Ordering::Relaxed);
            }
        }
        if !any {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }
}

impl FoxgloveServer {
    /// Drains what is queued, then stops the server.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            // The drain thread only logs; a panic there has nothing to hand back.
            let _ = t.join();
        }
        if let Some(h) = self.handle.take() {
            // The shutdown handle is for waiting on the close; dropping it is fine.
            drop(h.stop());
        }
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.handle.as_ref().map_or(0, WebSocketServerHandle::client_count)
    }
}
