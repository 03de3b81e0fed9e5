//! `roller-hil replay FILE`: a recording (MCAP), a candump log or a CSV of
//! measured accelerations, put back onto CAN and/or zenoh on absolute
//! deadlines, with a speed factor, looping and a time window.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use anyhow::{Context, Result};
use clap::Args;
use zenoh::Wait;

use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::config::launch::ZenohSettings;
use roller_hil::config::rig::read_file;
use roller_hil::io::bus::BusError;
use roller_hil::io::zenoh_bus::Delivery;
use roller_hil::record::Record;
use roller_hil::replay::{self, Event, Payload};
use roller_hil::rt::{clock, stats::Histogram};
use roller_hil::session::transport::open_bus;

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// FILE.mcap (as `run` records), FILE.log (candump -L) or FILE.csv (t_s, floor1..4_accel_m_s2).
    pub file: PathBuf,
    /// Time factor, 0.1 to 100 (2 = twice as fast).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// As fast as possible, in order, deterministic (no pacing).
    #[arg(long)]
    pub fast: bool,
    /// Start over at the end until interrupted.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Start of the replayed window, s from the source's start.
    #[arg(long, default_value_t = 0.0)]
    pub from: f64,
    /// End of the replayed window, s (exclusive).
    #[arg(long)]
    pub to: Option<f64>,
    /// Where events go: CAN events need --can-interface, zenoh events an endpoint; others are skipped.
    #[command(flatten)]
    pub transport: super::TransportArgs,
    /// Rig id of the zenoh keys, `roller/<rig-id>/...`.
    #[arg(long, default_value = "rig1")]
    pub rig_id: String,
    /// Run the replay thread with SCHED_FIFO at this priority (and mlockall), when permitted.
    #[arg(long)]
    pub sched_fifo: Option<i32>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

fn load(a: &ReplayArgs) -> Result<Vec<Event>> {
    let name = a.file.display().to_string();
    let ext = a.file.extension().and_then(|e| e.to_str()).unwrap_or("");
    Ok(match ext {
        "mcap" => {
            // A recording's parts replay as one; damage ends it there.
            let mut ev = Vec::new();
            for part in roller_hil::io::mcap_rec::recording_parts(&a.file) {
                let name = part.display().to_string();
                let bytes = std::fs::read(&part).with_context(|| format!("reading {name}"))?;
                if let Some(d) = replay::mcap_events(&name, &bytes, &mut ev)? {
                    eprintln!("replay: warning: {d}");
                    break;
                }
            }
            replay::in_order(ev)
        }
        "csv" => {
            let rec = Record::from_csv(&name, &read_file(&a.file)?)?;
            let db = Database::parse("dbc/roller_hil.dbc (embedded)", EMBEDDED_DBC)?;
            replay::from_measured_csv(&rec, &db)?
        }
        _ => replay::from_candump(&name, &read_file(&a.file)?)?,
    })
}

/// A zenoh peer on the endpoints given, or none.
fn open_zenoh(a: &ReplayArgs) -> Result<Option<zenoh::Session>> {
    if a.transport.zenoh_listen.is_empty() && a.transport.zenoh_connect.is_empty() {
        return Ok(None);
    }
    let s = ZenohSettings::peer(a.transport.zenoh_listen.clone(), a.transport.zenoh_connect.clone(), &a.rig_id);
    Ok(Some(roller_hil::io::zenoh_io::open(&s)?))
}

/// What a replay delivered.
#[derive(Debug, Default)]
struct Sent {
    can: u64,
    can_errors: u64,
    zenoh: u64,
    zenoh_errors: u64,
    /// Events with no sink (CAN without an interface, zenoh without endpoints).
    skipped: u64,
}

/// The outputs of a replay.
struct Sinks {
    bus: Option<Arc<dyn roller_hil::io::bus::Bus>>,
    zenoh: Option<zenoh::Session>,
    prefix: String,
}

impl Sinks {
    /// Sends one event; full transmit buffers are retried for up to 5 ms.
    fn deliver(&self, e: &Event, sent: &mut Sent) {
        match &e.payload {
            Payload::Can(f) => match &self.bus {
                Some(b) => {
                    for tries in 0.. {
                        match b.send(f) {
                            Ok(()) => sent.can += 1,
                            Err(BusError::NoBuffers) if tries < 50 => {
                                std::thread::sleep(std::time::Duration::from_micros(100));
                                continue;
                            }
                            Err(_) => sent.can_errors += 1,
                        }
                        break;
                    }
                }
                None => sent.skipped += 1,
            },
            Payload::Zenoh { key, bytes } => match &self.zenoh {
                Some(z) => match z.put(format!("{}/{key}", self.prefix), bytes.clone()).wait() {
                    Ok(()) => sent.zenoh += 1,
                    Err(_) => sent.zenoh_errors += 1,
                },
                None => sent.skipped += 1,
            },
        }
    }
}

pub fn run(a: ReplayArgs) -> Result<ExitCode> {
    anyhow::ensure!(a.fast || (0.1..=100.0).contains(&a.speed), "--speed must lie in 0.1..=100");
    let events = replay::window(load(&a)?, a.from, a.to);
    anyhow::ensure!(!events.is_empty(), "{}: nothing to replay in the window", a.file.display());
    let span_s = events.last().map(|e| e.t_s).unwrap_or(0.0);
    let zenoh = open_zenoh(&a)?;
    let prefix = format!("roller/{}", a.rig_id);
    // `--can-interface zenoh:<bus>` puts the CAN events on the zenoh bus;
    // a replay loses no frame to a slow transport (it waits, and shows it).
    let bus = a
        .transport
        .can_interface
        .as_deref()
        .map(|i| open_bus(i, zenoh.as_ref().map(|z| (z, prefix.as_str())), Delivery::Lossless))
        .transpose()?;
    let sinks = Sinks { bus, zenoh, prefix };
    let stop = roller_hil::session::realtime::stop_on_signals()?;
    // Timer slack 1 ns always; SCHED_FIFO and mlockall when asked.
    let rt =
        roller_hil::rt::setup::RtSettings { fifo_priority: a.sched_fifo, mlockall: a.sched_fifo.is_some(), cpu: None };
    for (ok, note) in roller_hil::rt::setup::apply(&rt) {
        if !ok {
            eprintln!("replay: warning: {note}");
        }
    }
    let mut lateness = Histogram::new(10_000);
    let mut sent = Sent::default();
    let start_ns = clock::now_ns() + 50_000_000;
    let period_s = span_s + 1e-3;
    let mut lap = 0u64;
    'outer: loop {
        for e in &events {
            if stop.load(Ordering::Relaxed) {
                break 'outer;
            }
            if !a.fast {
                let due = start_ns + (((lap as f64 * period_s) + e.t_s) / a.speed * 1e9).round() as u64;
                clock::sleep_until(due);
                lateness.record(clock::now_ns().saturating_sub(due));
            }
            sinks.deliver(e, &mut sent);
        }
        lap += 1;
        if !a.repeat {
            break;
        }
    }
    let wall_s = (clock::now_ns().saturating_sub(start_ns)) as f64 * 1e-9;
    let expected_s = lap as f64 * period_s / a.speed - if lap > 0 { 1e-3 / a.speed } else { 0.0 };
    summarize(&a, events.len(), lap, span_s, wall_s, expected_s, &sent, &lateness);
    if let Some(z) = sinks.zenoh {
        z.close().wait().map_err(|e| anyhow::anyhow!("closing zenoh: {e}"))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The replay's summary: JSON on stdout with `--json`, else a line on stderr.
#[allow(clippy::too_many_arguments)] // each is one figure of the summary
fn summarize(
    a: &ReplayArgs,
    events: usize,
    lap: u64,
    span_s: f64,
    wall_s: f64,
    expected_s: f64,
    sent: &Sent,
    lateness: &Histogram,
) {
    if a.json {
        let summary = serde_json::json!({
            "file": a.file.display().to_string(), "events": events, "laps": lap, "speed": a.speed, "fast": a.fast,
            "span_s": span_s, "wall_s": wall_s, "duration_error_s": if a.fast { serde_json::Value::Null } else { serde_json::json!(wall_s - expected_s) },
            "can_sent": sent.can, "can_errors": sent.can_errors, "zenoh_sent": sent.zenoh, "zenoh_errors": sent.zenoh_errors,
            "skipped_no_sink": sent.skipped,
            "lateness_us": {"p50": lateness.quantile_us(0.5), "p99": lateness.quantile_us(0.99), "max": lateness.max_us(), "mean": lateness.mean_us()},
        });
        println!("{summary}");
    } else {
        eprintln!(
            "replayed {events} events ({lap} laps) in {wall_s:.3} s: CAN {} sent / {} errors, zenoh {} ({} errors), {} without a sink; lateness p50 {:.0} µs p99 {:.0} µs max {:.0} µs; duration error {:+.3} ms",
            sent.can,
            sent.can_errors,
            sent.zenoh,
            sent.zenoh_errors,
            sent.skipped,
            lateness.quantile_us(0.5),
            lateness.quantile_us(0.99),
            lateness.max_us(),
            (wall_s - expected_s) * 1e3
        );
    }
}
