//! The shaker rig on real SocketCAN: the bridge (`run`) and the rig
//! emulator (`rig-emulator`) as two processes on one vcan interface, with
//! an independent candump capture as the judge (tests/common/rig_peers.rs).
//! Behind `vcan-tests`; run inside the user-mode-linux harness (see
//! tests/vcan.rs), one test at a time (`--test-threads=1`): the guest has
//! one CPU.
#![allow(clippy::unwrap_used)] // tests and benches fail loudly by design
#![cfg(feature = "vcan-tests")]

mod common;
#[path = "common/rig_peers.rs"]
mod rig_peers;

use rig_peers::Link;

const LINK: Link = Link::Vcan("vcan3");

#[test]
fn closed_loop_reproduces_the_simulated_cab_within_ten_percent() {
    rig_peers::closed_loop(LINK, "rig-closed-loop");
}

#[test]
fn fault_heartbeat_stop() {
    rig_peers::fault_case(LINK, "heartbeat-stop", "heartbeat-stop", 1);
}

#[test]
fn fault_crc_corrupt() {
    rig_peers::fault_case(LINK, "crc-corrupt", "crc-corrupt", 2);
}

#[test]
fn fault_counter_freeze() {
    rig_peers::fault_case(LINK, "counter-freeze", "counter-freeze", 2);
}

#[test]
fn fault_drop() {
    rig_peers::fault_case(LINK, "drop", "drop", 3);
}

#[test]
fn fault_delay() {
    // Longer than the (widened) feedback timeout of the test rig.
    rig_peers::fault_case(LINK, "delay-200", "delay-200", 3);
}

#[test]
fn fault_nan() {
    rig_peers::fault_case(LINK, "nan", "nan", 4);
}

#[test]
fn fault_out_of_range() {
    rig_peers::fault_case(LINK, "out-of-range", "out-of-range", 5);
}

#[test]
fn fault_bus_off() {
    rig_peers::fault_case(LINK, "bus-off", "bus-off", 8);
}

#[test]

fn commands_in_invalid_states_are_refused_and_rogue_frames_never_move_the_state() {
    rig_peers::commands(LINK);
}

#[test]
fn drive_iteration_on_the_hydraulic_rig_reduces_the_error_on_a_travel_target() {
    rig_peers::drive_iteration(LINK, "rig-drive", 0.75);
}
