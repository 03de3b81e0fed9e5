//! The zenoh transport, on the I/O side only: a publisher thread fed by the
//! loop's bounded queue, a subscriber for measured floor accelerations that
//! feeds the ingest queue, and a queryable that answers with the status.
//! The loop never waits for the network.
//!
//! Keys, under `roller/<rig-id>`: `seat/accel`, `cab/pitch_accel`,
//! `cab/roll_accel`, `cab/floor/<1..4>/accel`, `status`; ingest on
//! `measured/floor/<1..4>/accel`.
//!
//! Encodings (`io::zenoh_wire`): JSON (`application/json`, the default) or
//! binary (`application/octet-stream`, 24 bytes per scalar); named fields
//! for the status record.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crossbeam::queue::ArrayQueue;
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};

use super::bridge::ZenohCommand;
use super::mcap_rec::{ack_json, rig_json, scalar_json};
use crate::analysis::channels::{MEASURED_TOPICS, TOPICS, values as scalars};
use crate::config::launch::ZenohSettings;
use crate::rig::controller::AckOut;
use crate::rt::clock;
use crate::rt::runloop::{StatusRecord, TickRecord};
use crate::rt::stats::Histogram;

pub use super::zenoh_wire::{MeasuredSample, decode_scalar, encode_scalar_binary, parse_command};

/// Zenoh failure.
#[derive(Debug, thiserror::Error)]
#[error("zenoh: {0}")]
pub struct ZenohError(pub String);

/// `roller/<rig-id>`.
pub fn prefix(s: &ZenohSettings) -> String {
    format!("roller/{}", s.rig_id)
}

/// Opens a session: explicit endpoints, multicast scouting off.
pub fn open(s: &ZenohSettings) -> Result<zenoh::Session, ZenohError> {
    let e = |x: zenoh::Error| ZenohError(x.to_string());
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", &format!("\"{}\"", s.mode)).map_err(e)?;
    c.insert_json5("scouting/multicast/enabled", "false").map_err(e)?;
    c.insert_json5("listen/endpoints", &serde_json::to_string(&s.listen).unwrap_or_default()).map_err(e)?;
    c.insert_json5("connect/endpoints", &serde_json::to_string(&s.connect).unwrap_or_default()).map_err(e)?;
    // Sixteen batches (zenoh's most) for the real-time priority, not two:
    // the CAN tunnel and the signals share it, and a TX task late by a few
    // ticks behind a busy core must find room rather than drop the
    // tunnel's droppable samples. Batches are allocated only when used.
    c.insert_json5("transport/link/tx/queue/size/real_time", "16").map_err(e)?;
    if s.low_latency {
        // zenoh refuses the low-latency transport with QoS on.
        c.insert_json5("transport/unicast/lowlatency", "true").map_err(e)?;
        c.insert_json5("transport/unicast/qos/enabled", "false").map_err(e)?;
    }
    for (key, file) in [
        ("transport/link/tls/root_ca_certificate", &s.tls_root_ca),
        ("transport/link/tls/listen_certificate", &s.tls_listen_certificate),
        ("transport/link/tls/listen_private_key", &s.tls_listen_private_key),
        ("transport/link/tls/connect_certificate", &s.tls_connect_certificate),
        ("transport/link/tls/connect_private_key", &s.tls_connect_private_key),
    ] {
        if let Some(f) = file {
            c.insert_json5(key, &serde_json::to_string(&f.display().to_string()).unwrap_or_default()).map_err(e)?;
        }
    }
    // zenoh presents a client certificate only with `enable_mtls` on, so a
    // configured certificate turns it on rather than being ignored.
    if s.tls_mtls || s.tls_connect_certificate.is_some() {
        c.insert_json5("transport/link/tls/enable_mtls", "true").map_err(e)?;
    }
    zenoh::open(c).wait().map_err(e)
}

/// Counters of the zenoh side.
#[derive(Debug, Default)]
pub struct ZenohCounters {
    pub published: AtomicU64,
    pub publish_errors: AtomicU64,
    pub ingested: AtomicU64,
    /// Samples dropped because the loop's ingest ring was full.
    pub ingest_full: AtomicU64,
    pub bad_payloads: AtomicU64,
    pub queries: AtomicU64,
    /// Query replies that could not be sent (the querier gone, say).
    pub reply_errors: AtomicU64,
    /// Publish lag: from the loop's wake-up for a tick to the last of
    /// that tick's samples handed to zenoh (the loop's compute, the wake-up
    /// of this thread, encoding and the puts), p50 / p99 / max in ns over
    /// the run so far, refreshed every [`LAG_REFRESH_TICKS`] and at the end.
    pub publish_lag_p50_ns: AtomicU64,
    pub publish_lag_p99_ns: AtomicU64,
    pub publish_lag_max_ns: AtomicU64,
}

/// Ticks between refreshes of the publish-lag figures.
pub const LAG_REFRESH_TICKS: u64 = 1_000;

impl ZenohCounters {
    pub fn to_json(&self) -> serde_json::Value {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let us = |a: &AtomicU64| l(a) as f64 * 1e-3;
        serde_json::json!({"published": l(&self.published), "publish_errors": l(&self.publish_errors), "ingested": l(&self.ingested),
            "ingest_full": l(&self.ingest_full), "bad_payloads": l(&self.bad_payloads), "queries": l(&self.queries),
            "reply_errors": l(&self.reply_errors),
            "publish_lag_us": {"p50": us(&self.publish_lag_p50_ns), "p99": us(&self.publish_lag_p99_ns), "max": us(&self.publish_lag_max_ns)}})
    }

    fn store_lag(&self, h: &Histogram) {
        let ns = |us: f64| (us * 1e3) as u64;
        self.publish_lag_p50_ns.store(ns(h.quantile_us(0.5)), Ordering::Relaxed);
        self.publish_lag_p99_ns.store(ns(h.quantile_us(0.99)), Ordering::Relaxed);
        self.publish_lag_max_ns.store(ns(h.max_us()), Ordering::Relaxed);
    }
}

/// The JSON status document (also the queryable's reply).
pub fn status_json(s: &StatusRecord) -> String {
    serde_json::json!({"t_s": s.t_s, "ticks": s.ticks, "state": s.state.name(), "overruns": s.overruns, "skipped_ticks": s.skipped_ticks,
        "lateness_p50_us": s.lateness_p50_us, "lateness_p99_us": s.lateness_p99_us, "lateness_max_us": s.lateness_max_us,
        "compute_p99_us": s.compute_p99_us, "rx_rejected": s.rx_rejected, "io_errors": s.io_errors, "dropped_records": s.dropped_records})
    .to_string()
}

/// The rig's zenoh side: commands to the loop and their answers back, and
/// documents other threads publish (the live comparison). The loop's ends
/// are wait-free rings; zenoh's callbacks may run on several threads, so
/// its ends sit behind mutexes (on the I/O side, where waiting is fine).
pub struct RigZenoh {
    pub commands: rtrb::Producer<ZenohCommand>,
    pub acks: rtrb::Consumer<AckOut>,
    /// `(key suffix, JSON)` to publish under `roller/<rig-id>/`.
    pub docs: Arc<ArrayQueue<(&'static str, String)>>,
}

/// zenoh's runtimes (`ZENOH_RUNTIME`, read once per process) as the
/// binary sets them unless the user did: every runtime handed over to one
/// application runtime with one worker thread. On two cores each hand-off
/// between zenoh's own runtimes (tx, rx, net, acceptor, app) is a thread
/// wake-up; with one thread, loopback publish→receive p50 fell from 53 to
/// 31 µs (low-latency transport) and from 78 to 43 µs (default transport).
/// A callback that blocks would stall the session: none here does.
pub const RUNTIME: &str =
    "(rx: (handover: app), tx: (handover: app), net: (handover: app), acc: (handover: app), app: (worker_threads: 1))";

/// Sets `ZENOH_RUNTIME` to [`RUNTIME`] unless the user set it.
///
/// # Safety
/// The process must still be single-threaded (`std::env::set_var`), and
/// no zenoh session opened yet (zenoh reads the variable once).
pub unsafe fn use_default_runtime() {
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        // SAFETY: single-threaded, as the caller promises.
        unsafe { std::env::set_var("ZENOH_RUNTIME", RUNTIME) };
    }
}

/// How long a command query waits for the loop's answer.
const COMMAND_TIMEOUT: Duration = Duration::from_secs(1);

/// The loop-side ends the zenoh thread serves: the tick records to
/// publish, the ring measured samples go into, and the rig's command path.
pub struct ZenohEnds {
    pub ticks: crate::rt::ring::Receiver<TickRecord>,
    pub ingest: rtrb::Producer<MeasuredSample>,
    pub rig: Option<RigZenoh>,
}

type Pub = zenoh::pubsub::Publisher<'static>;

/// Every publisher of a run.
struct Publishers {
    /// One per ride channel, in the channel table's order.
    scalars: Vec<Pub>,
    /// Measured cab pitch and roll (derived from the floor sensors).
    derived: Vec<Pub>,
    status: Pub,
    /// `rig/state`, `rig/ack`, `compare/live` when a rig is driven.
    rig: Option<(Pub, Pub, Pub)>,
}

fn zerr(x: zenoh::Error) -> ZenohError {
    ZenohError(x.to_string())
}

/// A real-time data publisher. It blocks this I/O thread, never the loop:
/// if the network cannot keep up, the loop's bounded queue to this thread
/// fills and the loop counts the drops, instead of zenoh dropping samples
/// silently.
fn data_publisher(session: &zenoh::Session, key: String, encoding: &Encoding) -> Result<Pub, ZenohError> {
    session
        .declare_publisher(key)
        .encoding(encoding.clone())
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(zerr)
}

fn json_publisher(session: &zenoh::Session, key: String) -> Result<Pub, ZenohError> {
    session.declare_publisher(key).encoding(Encoding::APPLICATION_JSON).wait().map_err(zerr)
}

fn declare_publishers(session: &zenoh::Session, p: &str, binary: bool, rig: bool) -> Result<Publishers, ZenohError> {
    let encoding = if binary { Encoding::APPLICATION_OCTET_STREAM } else { Encoding::APPLICATION_JSON };
    // Keys are the channel table's topics under the prefix.
    let scalars =
        TOPICS.iter().map(|t| data_publisher(session, format!("{p}{t}"), &encoding)).collect::<Result<_, _>>()?;
    // The pitch and roll derived from the measured floors.
    let derived = MEASURED_TOPICS[4..]
        .iter()
        .map(|t| data_publisher(session, format!("{p}{t}"), &encoding))
        .collect::<Result<_, _>>()?;
    let rig = if rig {
        let j = |k: &str| json_publisher(session, format!("{p}/{k}"));
        Some((j("rig/state")?, j("rig/ack")?, j("compare/live")?))
    } else {
        None
    };
    Ok(Publishers { scalars, derived, status: json_publisher(session, format!("{p}/status"))?, rig })
}

/// Counts a failed reply to a query: nobody else could hear of it.
fn count_reply(res: zenoh::Result<()>, c: &ZenohCounters) {
    if res.is_err() {
        c.reply_errors.fetch_add(1, Ordering::Relaxed);
    }
}

/// `status` answers with the latest status document.
fn declare_status_queryable(
    session: &zenoh::Session,
    p: &str,
    latest: Arc<Mutex<String>>,
    c: Arc<ZenohCounters>,
) -> Result<zenoh::query::Queryable<()>, ZenohError> {
    session
        .declare_queryable(format!("{p}/status"))
        .callback(move |q| {
            c.queries.fetch_add(1, Ordering::Relaxed);
            let body = latest.lock().map(|g| g.clone()).unwrap_or_default();
            count_reply(q.reply(q.key_expr().clone(), body).encoding(Encoding::APPLICATION_JSON).wait(), &c);
        })
        .wait()
        .map_err(zerr)
}

/// Measured floor accelerations into the loop's ingest ring; bad payloads
/// are counted and the first few named, so a broken sender is easy to find.
fn declare_ingest(
    session: &zenoh::Session,
    p: &str,
    ingest: rtrb::Producer<MeasuredSample>,
    c: Arc<ZenohCounters>,
) -> Result<zenoh::pubsub::Subscriber<()>, ZenohError> {
    let iq = Mutex::new(ingest);
    session
        .declare_subscriber(format!("{p}/measured/floor/*/accel"))
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let sensor = key.rsplit('/').nth(1).and_then(|n| n.parse::<usize>().ok()).filter(|n| (1..=4).contains(n));
            let bytes = sample.payload().to_bytes();
            match (sensor, decode_scalar(&bytes)) {
                (Some(n), Ok((seq, t_s, value_m_s2))) => {
                    c.ingested.fetch_add(1, Ordering::Relaxed);
                    let full = iq
                        .lock()
                        .map(|mut q| q.push(MeasuredSample { sensor: n - 1, seq, t_s, value_m_s2 }).is_err())
                        .unwrap_or(true);
                    if full {
                        c.ingest_full.fetch_add(1, Ordering::Relaxed);
                    }
                }
                (_, res) => {
                    if c.bad_payloads.fetch_add(1, Ordering::Relaxed) < 5 {
                        let why = res.err().unwrap_or_else(|| "sensor number must be 1..4".into());
                        eprintln!("zenoh: {key}: bad payload ({why}), ignored");
                    }
                }
            }
        })
        .wait()
        .map_err(zerr)
}

/// A queued rig command's query, answered once the loop acks `seq`.
struct PendingCommand {
    query: zenoh::query::Query,
    seq: u8,
}

/// Commands that may wait for their acks at once; beyond, a query is refused.
const PENDING_COMMANDS: usize = 64;

/// `rig/command?cmd=…`: queues the command for the loop; the
/// `rig-command-acks` thread answers with its ack (or an error after
/// [`COMMAND_TIMEOUT`]). The wait is not in zenoh's callback: with zenoh's
/// runtimes on one thread ([`RUNTIME`]) it would stall all of the
/// session's traffic until the loop answered. The thread ends when the
/// queryable is dropped.
fn declare_rig_commands(
    session: &zenoh::Session,
    p: &str,
    commands: rtrb::Producer<ZenohCommand>,
    acks: rtrb::Consumer<AckOut>,
    c: Arc<ZenohCounters>,
) -> Result<(zenoh::query::Queryable<()>, std::thread::JoinHandle<()>), ZenohError> {
    let (pending_tx, pending_rx) = crossbeam::channel::bounded::<PendingCommand>(PENDING_COMMANDS);
    let c2 = Arc::clone(&c);
    let waiter = std::thread::Builder::new()
        .name("rig-command-acks".into())
        .spawn(move || answer_commands(pending_rx, acks, &c2))
        .map_err(|e| ZenohError(format!("rig command thread: {e}")))?;
    let cmds = Mutex::new(commands);
    let next_seq = std::sync::atomic::AtomicU8::new(1);
    let queryable = session
        .declare_queryable(format!("{p}/rig/command"))
        .callback(move |q| {
            c.queries.fetch_add(1, Ordering::Relaxed);
            let payload = q.payload().map(|z| z.to_bytes().to_vec());
            let code = match parse_command(q.parameters().get("cmd"), payload.as_deref()) {
                Ok(code) => code,
                Err(why) => return count_reply(q.reply_err(serde_json::json!({"error": why}).to_string()).wait(), &c),
            };
            let seq = next_seq.fetch_add(1, Ordering::Relaxed);
            let queued = cmds.lock().map(|mut q| q.push(ZenohCommand { code, seq }).is_ok()).unwrap_or(false);
            if !queued {
                return count_reply(q.reply_err(r#"{"error":"command queue full"}"#).wait(), &c);
            }
            if let Err(full) = pending_tx.try_send(PendingCommand { query: q, seq }) {
                let q = full.into_inner().query;
                count_reply(q.reply_err(r#"{"error":"too many commands awaiting their acks"}"#).wait(), &c);
            }
        })
        .wait()
        .map_err(zerr)?;
    Ok((queryable, waiter))
}

/// The `rig-command-acks` thread: answers each pending query with its ack.
fn answer_commands(
    pending: crossbeam::channel::Receiver<PendingCommand>,
    acks: rtrb::Consumer<AckOut>,
    c: &ZenohCounters,
) {
    let mut acks = acks;
    // Acks taken while waiting for another's, kept for their own queries.
    let mut early = Vec::new();
    for PendingCommand { query: q, seq } in pending {
        let res = match await_ack(&mut acks, &mut early, seq) {
            Some(a) => q.reply(q.key_expr().clone(), ack_json(&a, 0)).encoding(Encoding::APPLICATION_JSON).wait(),
            None => q.reply_err(r#"{"error":"the loop did not answer within 1 s"}"#).wait(),
        };
        count_reply(res, c);
    }
}

/// Waits up to [`COMMAND_TIMEOUT`] for the ack of `seq` (on the
/// `rig-command-acks` thread, never the loop's or zenoh's).
fn await_ack(acks: &mut rtrb::Consumer<AckOut>, early: &mut Vec<AckOut>, seq: u8) -> Option<AckOut> {
    let deadline = std::time::Instant::now() + COMMAND_TIMEOUT;
    loop {
        while let Ok(a) = acks.pop() {
            early.push(a);
        }
        if let Some(k) = early.iter().position(|a| a.seq == seq) {
            return Some(early.swap_remove(k));
        }
        if std::time::Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Publishes `v` as a scalar sample, counting the outcome.
fn put_scalar(p: &Pub, binary: bool, buf: &mut String, seq: u64, t_s: f64, v: f64, c: &ZenohCounters) {
    let res = if binary {
        p.put(encode_scalar_binary(seq, t_s, v).to_vec()).wait()
    } else {
        scalar_json(buf, seq, t_s, v);
        p.put(buf.as_str()).wait()
    };
    match res {
        Ok(()) => c.published.fetch_add(1, Ordering::Relaxed),
        Err(_) => c.publish_errors.fetch_add(1, Ordering::Relaxed),
    };
}

/// Publishes a JSON document, counting a failure.
fn put_doc(p: &Pub, doc: &str, c: &ZenohCounters) {
    if p.put(doc).wait().is_err() {
        c.publish_errors.fetch_add(1, Ordering::Relaxed);
    }
}

/// How long the publisher sleeps without a tick before it looks at the
/// other queues (rig documents from other threads).
const IDLE_WAIT: Duration = Duration::from_millis(2);

/// The zenoh side of a run: declares everything, then publishes from the
/// queues until `stop` and the queues are drained.
pub fn run(
    session: zenoh::Session,
    s: ZenohSettings,
    ends: ZenohEnds,
    statuses: Arc<ArrayQueue<StatusRecord>>,
    c: Arc<ZenohCounters>,
    stop: Arc<AtomicBool>,
) -> Result<(), ZenohError> {
    let p = prefix(&s);
    let ZenohEnds { mut ticks, ingest, rig } = ends;
    let pubs = declare_publishers(&session, &p, s.binary, rig.is_some())?;
    let latest = Arc::new(Mutex::new(String::from("{\"state\":\"INIT\"}")));
    let _status = declare_status_queryable(&session, &p, Arc::clone(&latest), Arc::clone(&c))?;
    let _ingest = declare_ingest(&session, &p, ingest, Arc::clone(&c))?;
    let (docs, commands) = match rig {
        Some(rz) => (Some(rz.docs), Some(declare_rig_commands(&session, &p, rz.commands, rz.acks, Arc::clone(&c))?)),
        None => (None, None),
    };
    let mut last_rig_state = None;
    let mut buf = String::with_capacity(128);
    let mut lag = Histogram::new(5_000);
    ticks.register();
    loop {
        let mut any = false;
        if let (Some(docs), Some((_, _, live_pub))) = (&docs, &pubs.rig) {
            while let Some((key, doc)) = docs.pop() {
                any = true;
                if key == "compare/live" {
                    put_doc(live_pub, &doc, &c);
                }
            }
        }
        while let Some(r) = ticks.pop() {
            any = true;
            if let (Some(g), Some((state_pub, ack_pub, _))) = (&r.rig, &pubs.rig) {
                let key = (g.state, g.cause);
                if g.tick % 100 == 0 || last_rig_state != Some(key) {
                    last_rig_state = Some(key);
                    rig_json(&mut buf, g);
                    put_doc(state_pub, &buf, &c);
                }
                for a in g.acks.iter().flatten() {
                    put_doc(ack_pub, &ack_json(a, g.tick), &c);
                }
            }
            let (seq, t_s) = (r.outputs.tick, r.outputs.t_s);
            for (k, v) in scalars(&r.outputs).iter().enumerate() {
                put_scalar(&pubs.scalars[k], s.binary, &mut buf, seq, t_s, *v, &c);
            }
            for (k, v) in [r.measured.pitch_pairs_rad_s2, r.measured.roll_pairs_rad_s2].into_iter().enumerate() {
                if let Some(v) = v {
                    put_scalar(&pubs.derived[k], s.binary, &mut buf, seq, t_s, v, &c);
                }
            }
            lag.record(clock::now_ns().saturating_sub(r.wake_ns));
            if lag.count().is_multiple_of(LAG_REFRESH_TICKS) {
                c.store_lag(&lag);
            }
        }
        while let Some(st) = statuses.pop() {
            any = true;
            let doc = status_json(&st);
            if let Ok(mut g) = latest.lock() {
                g.clone_from(&doc);
            }
            put_doc(&pubs.status, &doc, &c);
        }
        if !any {
            // The flag first: whatever was queued before it was raised is
            // then seen by the emptiness checks.
            if stop.load(Ordering::Acquire)
                && ticks.is_empty()
                && statuses.is_empty()
                && docs.as_ref().is_none_or(|d| d.is_empty())
            {
                break;
            }
            // The loop notifies after each tick's pushes; the timeout
            // bounds the documents and statuses other threads push.
            ticks.wait(IDLE_WAIT);
        }
    }
    c.store_lag(&lag);
    // The queryable first: its callback holds the waiter's channel.
    let waiter = commands.map(|(queryable, waiter)| {
        drop(queryable);
        waiter
    });
    let closed = session.close().wait().map_err(zerr);
    if let Some(w) = waiter {
        w.join().map_err(|_| ZenohError("the rig command thread panicked".into()))?;
    }
    closed
}
