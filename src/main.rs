//! The `roller-hil` command line: the one place where files, terminals and
//! (later) sockets are wired to the pure core.
#![cfg_attr(test, allow(clippy::unwrap_used))]

mod cli;

fn main() -> std::process::ExitCode {
    cli::run()
}
