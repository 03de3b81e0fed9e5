//! `[loop] spin_us`: the loop wakes early, rehearses each tick and spins to
//! the deadline, and the CAN TX thread anticipates each tick's frames. None
//! of it may change what the bridge sends or records: two real-time runs
//! on the null bus, one sleeping and one spinning, must write the same CSV
//! bytes and the same CAN frames.
#![allow(clippy::unwrap_used)] // tests fail loudly by design

mod common;

use common::{bin, tmpdir};

fn run(dir: &std::path::Path, name: &str, spin_us: u32) -> (Vec<u8>, Vec<String>) {
    let launch = dir.join(format!("{name}.toml"));
    std::fs::write(
        &launch,
        format!(
            "[session]\nscenario = \"travel\"\nmount = \"hydraulic\"\nseed = 4\nduration = 1.5\n\
             [loop]\nspin_us = {spin_us}\n\
             [can]\ninterface = \"null\"\nsend = [\"SEAT_ACCEL\", \"CAB_ANGULAR_ACCEL\", \"CAB_FLOOR_ACCEL_A\", \"CAB_FLOOR_ACCEL_B\"]\n\
             candump_log = \"{name}.log\"\n\
             [outputs]\ncsv = \"{name}.csv\"\n"
        ),
    )
    .unwrap();
    let o = bin().args(["run", "-q", launch.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read(dir.join(format!("{name}.csv"))).unwrap();
    // `(time) iface id#data`: the frames without their wall-clock stamps.
    let log = std::fs::read_to_string(dir.join(format!("{name}.log"))).unwrap();
    let frames = log.lines().filter_map(|l| l.split_once(") ").map(|(_, f)| f.to_string())).collect();
    (csv, frames)
}

#[test]
fn a_spinning_loop_sends_and_records_the_same_bits_as_a_sleeping_one() {
    let dir = tmpdir("loop-spin");
    let (csv_a, frames_a) = run(&dir, "sleeping", 0);
    let (csv_b, frames_b) = run(&dir, "spinning", 50);
    assert!(csv_a.len() > 100_000 && csv_a == csv_b, "the CSVs differ ({} and {} bytes)", csv_a.len(), csv_b.len());
    // Four 1 kHz messages for 1.5 s (the status message is not listed).
    assert_eq!(frames_a.len(), 6_000, "{:?}", &frames_a[..frames_a.len().min(3)]);
    let first = frames_a.iter().zip(&frames_b).position(|(a, b)| a != b);
    assert!(
        frames_a == frames_b,
        "the CAN frames differ: {} and {} frames, first difference at {first:?}: {:?}",
        frames_a.len(),
        frames_b.len(),
        first.map(|k| (&frames_a[k], &frames_b[k]))
    );
}
