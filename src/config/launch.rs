//! Launch files (`launch/*.toml`): what `roller-hil run` starts.
//!
//! ```toml
//! [session]
//! scenario = "travel"            # preset name or a scenario file
//! mount = "rubber"               # rubber | hydraulic | pneumatic
//! seed = 1
//! terrain_file = "road.crg"      # optional: a measured road (OpenCRG or CSV) instead of the seeded one
//! terrain_wrap = false           # optional: treat it as periodic
//! duration = 55                  # s, optional (default: the scenario's)
//! rig = "../rig/xs120.toml"      # optional (default: embedded)
//!
//! [loop]
//! rate_hz = 1000
//! overrun_policy = "skip"        # skip | catch-up | safe-stop
//! safe_stop_after = 10           # consecutive overruns, safe-stop only
//! sched_fifo_priority = 80       # optional
//! mlockall = true                # optional
//! cpu = 1                        # optional
//! spin_us = 0                    # optional: wake this long before each deadline, rehearse, spin
//!
//! [can]                          # optional: no section, no bus
//! interface = "vcan0"            # or "null"
//! dbc = "../dbc/roller_hil.dbc"  # optional (default: embedded)
//! send = ["SEAT_ACCEL", "CAB_ANGULAR_ACCEL", "CAB_FLOOR_ACCEL_A", "CAB_FLOOR_ACCEL_B", "BRIDGE_STATUS"]
//! candump_log = "out/run.log"    # optional
//!
//! [zenoh]                        # optional: no section, no zenoh
//! mode = "peer"                  # peer | client | router
//! listen = ["tcp/127.0.0.1:7447"]
//! connect = []
//! rig_id = "rig1"                # keys are roller/<rig_id>/...
//! encoding = "json"              # json | binary
//! tls_root_ca = "ca.pem"         # optional, with tls/ endpoints
//! tls_listen_certificate = "server.pem"   # optional, for a tls/ listener
//! tls_listen_private_key = "server.key"
//! tls_connect_certificate = "bridge.rig1.pem"  # optional: this node's identity (turns mTLS on)
//! tls_connect_private_key = "bridge.rig1.key"
//! tls_mtls = false               # a tls/ listener demands client certificates
//! low_latency = false            # zenoh's low-latency transport, QoS off (both ends)
//!
//! [shaker_rig]                   # optional: drive a shaker rig (RIG_SETPOINT_n)
//! file = "../rig/shaker-4post.toml"   # optional (default: embedded)
//! auto_start = true              # arm and start on the first valid heartbeat
//! report = "out/rig-report"      # optional: compare report written at stop
//!
//! [foxglove]                     # optional: a live view in Foxglove / Lichtblick
//! listen = "127.0.0.1:8765"      # WebSocket server (foxglove.sdk.v1), channels as the MCAP's
//!
//! [outputs]                      # optional
//! csv = "out/run.csv"            # the per-tick record, as `simulate` writes it
//! status = "out/status.json"     # loop and bus statistics at the end
//! mcap = "out/run.mcap"          # everything, for Foxglove and friends
//! mcap_part_s = 300              # s of log time per file (default 300; 0: one file):
//!                                # then out/run.001.mcap, out/run.002.mcap, ...
//! ```
//!
//! Relative paths are relative to the launch file's directory.

use std::path::{Path, PathBuf};

use super::doc::{Check, TomlDoc};
use super::error::ConfigError;
use crate::model::MountKind;
use crate::rt::pacing::OverrunPolicy;
use crate::rt::setup::RtSettings;

#[derive(Debug, Clone, PartialEq)]
pub struct CanSettings {
    pub interface: String,
    pub dbc: Option<PathBuf>,
    pub send: Vec<String>,
    pub candump_log: Option<PathBuf>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ZenohSettings {
    pub mode: String,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub rig_id: String,
    /// `true` for the compact binary encoding, else JSON.
    pub binary: bool,
    pub tls_root_ca: Option<PathBuf>,
    /// Certificate and key a `tls/` listener presents.
    pub tls_listen_certificate: Option<PathBuf>,
    pub tls_listen_private_key: Option<PathBuf>,
    /// Certificate and key this node presents when it connects over `tls/`
    /// (mutual TLS: a lab router's access control keys on its common name).
    /// Setting them turns zenoh's `enable_mtls` on: zenoh sends no client
    /// certificate without it.
    pub tls_connect_certificate: Option<PathBuf>,
    pub tls_connect_private_key: Option<PathBuf>,
    /// A `tls/` listener of this node refuses clients without a certificate
    /// signed by `tls_root_ca`.
    pub tls_mtls: bool,
    /// zenoh's low-latency unicast transport with QoS off: a sample is
    /// written to the link by the sending thread, not handed to zenoh's TX
    /// task (about 20 µs less at p50 on loopback, see docs/benchmarks.md).
    /// Takes effect only where the other end enables it too; priorities
    /// are then ignored.
    pub low_latency: bool,
}

impl ZenohSettings {
    /// A plain peer (no TLS, JSON encoding) on these endpoints, as the
    /// command line makes one.
    pub fn peer(listen: Vec<String>, connect: Vec<String>, rig_id: &str) -> Self {
        Self {
            mode: "peer".into(),
            listen,
            connect,
            rig_id: rig_id.into(),
            binary: false,
            tls_root_ca: None,
            tls_listen_certificate: None,
            tls_listen_private_key: None,
            tls_connect_certificate: None,
            tls_connect_private_key: None,
            tls_mtls: false,
            low_latency: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct ShakerSettings {
    /// The rig description (`None`: the embedded `rig/shaker-4post.toml`).
    pub file: Option<PathBuf>,
    pub auto_start: bool,
    /// Directory for the measured-vs-simulated report written at stop.
    pub report: Option<PathBuf>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Launch {
    pub file: PathBuf,
    pub scenario: String,
    pub mount: MountKind,
    pub seed: u64,
    /// A measured road instead of the seeded synthetic one, and whether it wraps.
    pub terrain_file: Option<PathBuf>,
    pub terrain_wrap: bool,
    pub duration_s: Option<f64>,
    pub rig: Option<PathBuf>,
    pub rate_hz: f64,
    pub policy: OverrunPolicy,
    pub rt: RtSettings,
    /// How long before each deadline the loop wakes, rehearses the tick
    /// and spins, ns (`[loop] spin_us`, at most half a period; 0: it
    /// sleeps to the deadline).
    pub spin_ns: u64,
    pub can: Option<CanSettings>,
    pub zenoh: Option<ZenohSettings>,
    pub shaker: Option<ShakerSettings>,
    /// Where the Foxglove WebSocket server listens (`HOST:PORT`), if at all.
    pub foxglove: Option<String>,
    pub csv: Option<PathBuf>,
    pub status: Option<PathBuf>,
    pub mcap: Option<PathBuf>,
    /// Log time per MCAP file, ns; `None` records one file however long the
    /// run (see [`DEFAULT_MCAP_PART_S`]).
    pub mcap_part_ns: Option<u64>,
}

/// Log time per MCAP file of a run, s, unless `[outputs] mcap_part_s` says
/// otherwise. An indexed MCAP file keeps its chunk index (about 1 KB per
/// 0.5 s chunk) in memory until it is closed, so one file for a day-long run
/// would grow the bridge by about 170 MB; 5-minute parts hold it under
/// 1 MiB, as `ros2 bag` splits by duration.
pub const DEFAULT_MCAP_PART_S: f64 = 300.0;

/// Parses a launch file; `file` resolves relative paths.
// Long by design: the file's keys in file order, each read, checked and
// named in its error once; split up, the schema would scatter.
pub fn parse_launch(file: &Path, text: &str) -> Result<Launch, ConfigError> {
    let name = file.display().to_string();
    let doc = TomlDoc::parse(&name, text)?;
    let root = doc.root();
    let base = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let path = |p: String| -> PathBuf {
        let p = PathBuf::from(p);
        if p.is_absolute() { p } else { base.join(p) }
    };
    let scenario_path = |s: String| -> String { if s.ends_with(".toml") { path(s).display().to_string() } else { s } };

    let s = root.table("session")?;
    let scenario = scenario_path(s.string("scenario")?);
    let mount = match s.choice("mount", &["rubber", "hydraulic", "pneumatic"])?.as_str() {
        "hydraulic" => MountKind::Hydraulic,
        "pneumatic" => MountKind::Pneumatic,
        _ => MountKind::Rubber,
    };
    let seed = if s.has("seed") { s.number("seed")? as u64 } else { 1 };
    let terrain_file = s.opt_string("terrain_file")?.map(path);
    let terrain_wrap = if s.has("terrain_wrap") { s.boolean("terrain_wrap")? } else { false };
    let duration_s = if s.has("duration") { Some(s.number("duration")?).filter(|d| *d > 0.0) } else { None };
    let rig = s.opt_string("rig")?.map(path);
    s.finish()?;

    let (mut rate_hz, mut policy, mut rt, mut spin_ns) = (1000.0, OverrunPolicy::Skip, RtSettings::default(), 0);
    if root.has("loop") {
        let l = root.table("loop")?;
        if l.has("rate_hz") {
            rate_hz = l.number("rate_hz")?;
            if !(10.0..=20_000.0).contains(&rate_hz) {
                return Err(ConfigError::NonPhysical {
                    file: name.clone(),
                    line: 0,
                    key: "loop.rate_hz".into(),
                    value: rate_hz.to_string(),
                    why: "must lie in [10, 20000] Hz".into(),
                });
            }
        }
        if l.has("overrun_policy") {
            policy = match l.choice("overrun_policy", &["skip", "catch-up", "safe-stop"])?.as_str() {
                "catch-up" => OverrunPolicy::CatchUp,
                "safe-stop" => OverrunPolicy::SafeStop {
                    after: if l.has("safe_stop_after") { l.count("safe_stop_after", 1_000_000)? as u32 } else { 10 },
                },
                _ => OverrunPolicy::Skip,
            };
        }
        if l.has("safe_stop_after") && !matches!(policy, OverrunPolicy::SafeStop { .. }) {
            l.count("safe_stop_after", 1_000_000)?;
        }
        if l.has("sched_fifo_priority") {
            rt.fifo_priority = Some(l.count("sched_fifo_priority", 99)? as i32);
        }
        if l.has("mlockall") {
            rt.mlockall = l.boolean("mlockall")?;
        }
        if l.has("cpu") {
            rt.cpu = Some(l.number("cpu")? as usize);
        }
        if l.has("spin_us") {
            let half_period_us = 0.5e6 / rate_hz;
            spin_ns = (l.checked("spin_us", "µs", Check::Within(0.0, half_period_us))? * 1e3).round() as u64;
        }
        l.finish()?;
    }

    let can = if root.has("can") {
        let c = root.table("can")?;
        let interface = c.string("interface")?;
        let dbc = c.opt_string("dbc")?.map(path);
        let send = c.strings("send")?;
        let candump_log = c.opt_string("candump_log")?.map(path);
        c.finish()?;
        Some(CanSettings { interface, dbc, send, candump_log })
    } else {
        None
    };

    let zenoh = if root.has("zenoh") {
        let z = root.table("zenoh")?;
        let mode = if z.has("mode") { z.choice("mode", &["peer", "client", "router"])? } else { "peer".into() };
        let listen = if z.has("listen") { z.strings("listen")? } else { Vec::new() };
        let connect = if z.has("connect") { z.strings("connect")? } else { Vec::new() };
        let rig_id = if z.has("rig_id") { z.string("rig_id")? } else { "rig1".into() };
        let binary = if z.has("encoding") { z.choice("encoding", &["json", "binary"])? == "binary" } else { false };
        let tls_root_ca = z.opt_string("tls_root_ca")?.map(path);
        let tls_listen_certificate = z.opt_string("tls_listen_certificate")?.map(path);
        let tls_listen_private_key = z.opt_string("tls_listen_private_key")?.map(path);
        let tls_connect_certificate = z.opt_string("tls_connect_certificate")?.map(path);
        let tls_connect_private_key = z.opt_string("tls_connect_private_key")?.map(path);
        let tls_mtls = if z.has("tls_mtls") { z.boolean("tls_mtls")? } else { false };
        let low_latency = if z.has("low_latency") { z.boolean("low_latency")? } else { false };
        z.finish()?;
        Some(ZenohSettings {
            mode,
            listen,
            connect,
            rig_id,
            binary,
            tls_root_ca,
            tls_listen_certificate,
            tls_listen_private_key,
            tls_connect_certificate,
            tls_connect_private_key,
            tls_mtls,
            low_latency,
        })
    } else {
        None
    };

    let shaker = if root.has("shaker_rig") {
        let r = root.table("shaker_rig")?;
        let file = r.opt_string("file")?.map(path);
        let auto_start = if r.has("auto_start") { r.boolean("auto_start")? } else { false };
        let report = r.opt_string("report")?.map(path);
        r.finish()?;
        Some(ShakerSettings { file, auto_start, report })
    } else {
        None
    };

    let foxglove = if root.has("foxglove") {
        let f = root.table("foxglove")?;
        let listen = f.string("listen")?;
        f.finish()?;
        Some(listen)
    } else {
        None
    };

    let (mut csv, mut status, mut mcap) = (None, None, None);
    let mut part_s = DEFAULT_MCAP_PART_S;
    if root.has("outputs") {
        let o = root.table("outputs")?;
        csv = o.opt_string("csv")?.map(path);
        status = o.opt_string("status")?.map(path);
        mcap = o.opt_string("mcap")?.map(path);
        if o.has("mcap_part_s") {
            part_s = o.checked("mcap_part_s", "s", Check::Within(0.0, 86_400.0))?;
        }
        o.finish()?;
    }
    root.finish()?;
    Ok(Launch {
        file: file.to_path_buf(),
        scenario,
        mount,
        seed,
        terrain_file,
        terrain_wrap,
        duration_s,
        rig,
        rate_hz,
        policy,
        rt,
        spin_ns,
        can,
        zenoh,
        shaker,
        foxglove,
        csv,
        status,
        mcap,
        mcap_part_ns: (part_s > 0.0).then_some((part_s * 1e9) as u64),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_launch_files_parse() {
        for f in ["launch/demo.toml", "launch/vcan-demo.toml", "launch/rig-vcan.toml"] {
            let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(f);
            let text = std::fs::read_to_string(&p).unwrap();
            let l = parse_launch(&p, &text).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(l.rate_hz, 1000.0);
        }
    }

    #[test]
    fn spin_us_is_read_in_ns_and_held_to_half_a_period() {
        let p = Path::new("/x/l.toml");
        let head = "[session]\nscenario = \"travel\"\nmount = \"rubber\"\n[loop]\n";
        assert_eq!(parse_launch(p, head).unwrap().spin_ns, 0);
        assert_eq!(parse_launch(p, &format!("{head}spin_us = 50\n")).unwrap().spin_ns, 50_000);
        let e = parse_launch(p, &format!("{head}spin_us = 600\n")).unwrap_err().to_string();
        assert!(e.contains("loop.spin_us") && e.contains("600"), "{e}");
        let e = parse_launch(p, &format!("{head}rate_hz = 5000\nspin_us = 150\n")).unwrap_err().to_string();
        assert!(e.contains("loop.spin_us"), "{e}");
        assert!(parse_launch(p, &format!("{head}spin_us = -1\n")).is_err());
    }

    #[test]
    fn errors_name_the_key() {
        let p = Path::new("/x/l.toml");
        let e = parse_launch(p, "[session]\nscenario = \"travel\"\nmount = \"steel\"\n").unwrap_err().to_string();
        assert!(e.contains("session.mount") && e.contains("steel"), "{e}");
        let e = parse_launch(
            p,
            "[session]\nscenario = \"travel\"\nmount = \"rubber\"\n[loop]\noverrun_policy = \"pray\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("loop.overrun_policy"), "{e}");
        let e = parse_launch(p, "[session]\nscenario = \"travel\"\nmount = \"rubber\"\n[can]\ninterface = \"vcan0\"\nsend = [\"A\"]\nbitrate = 5\n").unwrap_err().to_string();
        assert!(e.contains("unknown key `can.bitrate`"), "{e}");
        let l = parse_launch(p, "[session]\nscenario = \"s.toml\"\nmount = \"rubber\"\n[outputs]\ncsv = \"o/r.csv\"\n")
            .unwrap();
        assert_eq!(l.scenario, "/x/s.toml");
        assert_eq!(l.csv, Some(PathBuf::from("/x/o/r.csv")));
    }

    #[test]
    fn zenoh_low_latency_is_off_unless_asked_and_must_be_a_boolean() {
        let p = Path::new("/x/l.toml");
        let with =
            |z: &str| parse_launch(p, &format!("[session]\nscenario = \"travel\"\nmount = \"rubber\"\n[zenoh]\n{z}"));
        let zenoh = |l: Launch| l.zenoh.unwrap();
        assert!(!zenoh(with("rig_id = \"a\"\n").unwrap()).low_latency);
        assert!(zenoh(with("low_latency = true\n").unwrap()).low_latency);
        let e = with("low_latency = \"yes\"\n").unwrap_err().to_string();
        assert!(e.contains("zenoh.low_latency"), "{e}");
    }
}
