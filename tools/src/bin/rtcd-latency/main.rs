//! rtcd-latency: rtcd's latency measurements, each beside a baseline measured in the same run.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod closed_loop;
mod wakeup;

#[derive(Parser)]
#[command(name = "rtcd-latency", version, about = "rtcd's latency measurements")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Wake-up latency of a SCHED_FIFO thread on absolute clock_nanosleep (cyclictest's method).
    Wakeup(wakeup::WakeupArgs),
    /// Closed-loop latency of a running daemon, per plant, from the stamps on its messages.
    Loop(closed_loop::LoopArgs),
}

fn main() -> ExitCode {
    rtcd::cli::default_sigpipe();
    match Cli::parse().cmd {
        Cmd::Wakeup(a) => wakeup::run(a),
        Cmd::Loop(a) => closed_loop::run(a),
    }
}
