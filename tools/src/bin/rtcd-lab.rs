//! rtcd-lab: experiments on rtcd's models and control laws, in lockstep, with figures and plots.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "rtcd-lab",
    version,
    about = "rtcd's lab: lockstep runs, reproductions of the papers, reports"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The daemon's conveyor task in lockstep against the simulated cell (same code as real time).
    Lockstep {
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        #[arg(long)]
        json: bool,
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        trace: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let code = match cli.cmd {
        Cmd::Lockstep {
            seconds,
            json,
            config,
            trace,
        } => rtcd::backend::lockstep::cli(seconds, json, config.as_deref(), trace.as_deref()),
    };
    ExitCode::from(code.clamp(0, 255) as u8)
}
