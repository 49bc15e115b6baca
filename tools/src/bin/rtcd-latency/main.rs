//! rtcd-latency: rtcd's latency measurements, each beside a baseline measured in the same run.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bridge;
mod closed_loop;
mod error;
mod ipc;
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
    /// One-way and round-trip latency between two processes over rtcd's iceoryx2 services,
    /// bare iceoryx2 and a Unix domain socket, busy-polling and event wake-up.
    Ipc(ipc::IpcArgs),
    /// Round trip of rtcd's command and report between two hosts through rtcd-bridge, beside
    /// the same on this host's iceoryx2 and Zenoh's own ping-pong on the same link.
    Bridge(bridge::BridgeArgs),
    /// The echo side of `bridge`, on the other host (and started by `bridge` for `local`).
    BridgeEcho(bridge::EchoArgs),
    /// The echo side of `ipc` (started by it).
    #[command(hide = true)]
    IpcPeer(ipc::peer::PeerArgs),
}

fn main() -> ExitCode {
    rtcd::cli::default_sigpipe();
    match Cli::parse().cmd {
        Cmd::Wakeup(a) => wakeup::run(a),
        Cmd::Loop(a) => closed_loop::run(a),
        Cmd::Ipc(a) => ipc::run(a),
        Cmd::Bridge(a) => bridge::run(a),
        Cmd::BridgeEcho(a) => bridge::echo(a),
        Cmd::IpcPeer(a) => ipc::peer::run(a),
    }
}

#[cfg(test)]
mod cli_tests {
    use clap::CommandFactory;

    #[test]
    fn every_flag_has_help_and_the_command_line_is_consistent() {
        rtcd::cli::check_command_line(super::Cli::command());
    }
}
