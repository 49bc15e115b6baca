//! rtcd-plant: the simulated conveyor cell as a process (simulated hardware for the daemon).

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "rtcd-plant",
    version,
    about = "rtcd's simulated plant: publishes sensor samples, integrates what the actuators applied"
)]
struct Cli {
    #[arg(long, default_value = rtcd::config::DEFAULT_PATH)]
    config: PathBuf,
    /// Write closing figures here as JSON.
    #[arg(long)]
    stats: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    ExitCode::from(rtcd::procs::plant::run(&cli.config, cli.stats.as_deref()) as u8)
}
