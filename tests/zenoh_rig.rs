//! The shaker rig over CAN over zenoh, on any host: the same two-process
//! tests as on vcan (tests/common/rig_peers.rs), the bridge listening on a
//! loopback port and the rig emulator connecting to it, the frames (DBC
//! layout, counters, CRCs) tunnelled on `roller/t/can/can0`; a zenoh
//! subscriber in this process is the independent capture. One test at a
//! time: two 1 kHz processes each.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design

mod common;
#[path = "common/rig_peers.rs"]
mod rig_peers;

use std::sync::Mutex;

use rig_peers::Link;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// A loopback port per test (and per test process).
fn link(offset: u16) -> Link {
    Link::Zenoh(30_000 + (std::process::id() % 1_500) as u16 * 20 + offset)
}

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn closed_loop_over_zenoh_reproduces_the_simulated_cab_within_ten_percent() {
    let _g = serial();
    rig_peers::closed_loop(link(0), "zenoh-closed-loop");
}

#[test]
fn commands_over_zenoh_in_invalid_states_are_refused_and_rogue_frames_never_move_the_state() {
    let _g = serial();
    rig_peers::commands(link(1));
}

#[test]
fn faults_over_zenoh_lead_to_fault_and_neutral_within_the_ramp() {
    let _g = serial();
    for (k, (flag, cause)) in [
        ("heartbeat-stop", 1),
        ("crc-corrupt", 2),
        ("counter-freeze", 2),
        ("drop", 3),
        ("delay-200", 3),
        ("nan", 4),
        ("out-of-range", 5),
        ("bus-off", 8),
    ]
    .into_iter()
    .enumerate()
    {
        rig_peers::fault_case(link(2 + k as u16), &format!("zenoh-{flag}"), flag, cause);
    }
}

#[test]
fn replaying_a_recorded_rig_session_reproduces_every_setpoint_and_state() {
    let _g = serial();
    rig_peers::replay_reproduces_the_session(link(10), "crc-corrupt");
}

/// `tests/data/shaker-vm.toml` is the shipped rig with the guest's
/// watchdogs and nothing else changed (comments aside): the helper that
/// makes the hydraulic rig's guest copy makes the same file.
#[test]
fn the_guest_rig_file_is_the_shipped_one_with_wider_watchdogs_only() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let settings = |t: &str| -> Vec<String> {
        t.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).map(String::from).collect()
    };
    let made = rig_peers::vm_rig_text(&root.join("rig/shaker-4post.toml"));
    let fixture = std::fs::read_to_string(root.join("tests/data/shaker-vm.toml")).unwrap();
    assert_eq!(settings(&made), settings(&fixture));
    let shipped = std::fs::read_to_string(root.join("rig/shaker-4post.toml")).unwrap();
    assert_ne!(settings(&made), settings(&shipped), "the watchdogs were widened");
}
