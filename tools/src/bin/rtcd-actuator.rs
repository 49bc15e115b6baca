//! rtcd-actuator: an actuator group as a process: freshness, limits, latch, reports.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "rtcd-actuator",
    version,
    about = "rtcd's actuator process: applies fresh commands within limits, latches the safe output when they stop"
)]
struct Cli {
    #[arg(long, default_value = rtcd::config::DEFAULT_PATH)]
    config: PathBuf,
    /// The plant whose actuator group this is.
    #[arg(long, default_value = "conveyor")]
    plant: String,
    #[arg(long)]
    stats: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    ExitCode::from(rtcd::procs::actuator::run(&cli.config, &cli.plant, cli.stats.as_deref()) as u8)
}
