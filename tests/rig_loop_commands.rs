//! The loop driving a rig through commands, in-process: a feeder plays the
//! rig (heartbeat, feedback, floor frames echoing the setpoint ticks it
//! takes from the TX queue) and sends the vcan test's command sequence. In
//! the UML guest that sequence wedged the bridge's loop thread in some runs
//! (a priority inversion on the input queue, since fixed); here, on plain
//! queues, it must run its ticks and end idle.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use roller_hil::can::dbc::{Database, EMBEDDED_DBC};
use roller_hil::can::inputs::InputDecoder;
use roller_hil::can::outputs::OutputEncoder;
use roller_hil::io::bridge::QueueIo;
use roller_hil::io::bus::{BusCounters, tx_ring};
use roller_hil::rt::pacing::OverrunPolicy;
use roller_hil::rt::runloop::{self, LoopConfig};

#[test]
fn arm_start_stop_by_command_ends_the_run_idle() {
    let db = Database::parse("d", EMBEDDED_DBC).unwrap();
    let names: Vec<String> = ["RIG_SETPOINT_1", "RIG_SETPOINT_2", "RIG_SETPOINT_3", "RIG_SETPOINT_4", "BRIDGE_STATUS"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let enc = OutputEncoder::new(&db, &names, 1.0).unwrap();
    let (tx, mut txq) = tx_ring(4096);
    let (rx, rx_cons) = rtrb::RingBuffer::new(1024);
    let (params, _) = common::preset("travel");
    let geo = roller_hil::model::dynamics::Geometry::new(&params);
    let kin = roller_hil::analysis::kinematics::FloorKinematics::new(roller_hil::analysis::kinematics::sensors_at(
        geo.floor_sensor_xy_m(),
    ))
    .unwrap();
    // The test rig's wider watchdogs (heartbeat 0.3 s, feedback 0.12 s): the
    // feeder is an ordinary thread on a shared machine, and one 50 ms
    // hiccup of it faulted the shipped rig's 0.05 s feedback watchdog in CI.
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/shaker-vm.toml")).unwrap();
    let rig = roller_hil::config::shaker::parse_shaker("tests/data/shaker-vm.toml", &text).unwrap();
    let link = roller_hil::can::rig_link::RigLink::new(
        &db,
        &rig,
        &roller_hil::analysis::kinematics::sensors_at(geo.floor_sensor_xy_m()),
        1e-3,
        false,
    )
    .unwrap();
    let mut io = QueueIo::new(enc, &db, tx, rx_cons, Arc::new(BusCounters::default()), kin, 50).with_rig(link);
    let on = Arc::new(AtomicBool::new(true));
    let (mut rxq, on2, db2) = (rx, Arc::clone(&on), db.clone());
    let feeder = std::thread::spawn(move || {
        let mut dec = InputDecoder::new(db2.clone());
        let sp = db2.message("RIG_SETPOINT_1").unwrap().clone();
        let tick_sig = sp.signal_index("SetpointTick").unwrap();
        let mut echo = 0u8;
        let mut counters = std::collections::HashMap::new();
        let t0 = Instant::now();
        let cmds = [(1.0, 2.0), (1.5, 1.0), (2.0, 4.0), (2.5, 2.0), (3.0, 1.0), (4.5, 3.0)];
        let mut next = 0;
        let mut k = 0u64;
        while on2.load(Ordering::Relaxed) {
            while let Some(f) = txq.pop() {
                if f.id == sp.id {
                    let mut v = vec![0.0; sp.signals.len()];
                    sp.decode(f.payload(), &mut v);
                    echo = v[tick_sig] as u8;
                }
            }
            let mut send = |name: &str, vals: &[(&str, f64)]| {
                let m = db2.message(name).unwrap();
                let mut v = vec![0.0; m.signals.len()];
                for (s, x) in vals {
                    v[m.signal_index(s).unwrap()] = *x;
                }
                let c = counters.entry(name.to_string()).or_insert(0u8);
                let d = dec.accept(&m.encode(&v, *c).0).unwrap();
                *c = (*c + 1) & 0x0F;
                let _ = rxq.push(d);
            };
            if k.is_multiple_of(20) {
                send("RIG_HEARTBEAT", &[("RigState", 2.0)]);
            }
            if k.is_multiple_of(10) {
                for n in 1..=4 {
                    send(&format!("RIG_FEEDBACK_{n}"), &[]);
                }
            }
            send("RIG_FLOOR_ACCEL_A", &[("RigEchoTick", f64::from(echo))]);
            send("RIG_FLOOR_ACCEL_B", &[("RigEchoTick", f64::from(echo))]);
            if next < cmds.len() && t0.elapsed().as_secs_f64() >= cmds[next].0 {
                send("RIG_COMMAND", &[("Command", cmds[next].1), ("CommandSeq", next as f64)]);
                next += 1;
            }
            k += 1;
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let mut sim = common::sim("travel", roller_hil::model::MountKind::Rubber, 1, 20.0);
    let cfg = LoopConfig {
        period_ns: 1_000_000,
        policy: OverrunPolicy::Skip,
        max_ticks: Some(7000),
        status_every_ticks: 1000,
        start_delay_ns: 0,
        fast: false,
        spin_ns: 0,
    };
    let stop = AtomicBool::new(false);
    let r = runloop::run(&mut sim, &cfg, &mut io, &mut [], None, &stop);
    on.store(false, Ordering::Relaxed);
    feeder.join().unwrap();
    let g = roller_hil::rt::runloop::TickIo::rig(&io).unwrap();
    eprintln!("ticks {} in {:.2} s of loop time, rig {:?} {:?}", r.ticks, r.wall_s, g.state, g.cause);
    // start refused, arm, reset refused, start, arm refused, stop: RUNNING
    // from 2.5 s, fade-out from 4.5 s, IDLE before the 7 s end.
    assert_eq!((g.state, g.cause), (roller_hil::rig::state::RigState::Idle, None));
    assert_eq!(r.ticks, 7000, "no wind-down needed: the rig was idle at the end");
}
