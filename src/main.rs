//! The `roller-hil` command line: the one place where files, terminals and
//! (later) sockets are wired to the pure core.
#![cfg_attr(test, allow(clippy::unwrap_used))]

mod cli;

fn main() -> std::process::ExitCode {
    // zenoh reads its runtime layout once, from the environment; a user's
    // own `ZENOH_RUNTIME` wins. Set before any thread exists.
    // SAFETY: the process is still single-threaded here.
    unsafe { roller_hil::io::zenoh_io::use_default_runtime() };
    cli::run()
}
