//! rtcd-plant: the simulated conveyor cell as a process (simulated hardware for the daemon).

use clap::Parser;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "rtcd-plant",
    version,
    about = "rtcd's simulated plant: publishes sensor samples, integrates what the actuators applied"
)]
struct Cli {
    #[command(flatten)]
    args: rtcd_bench::cli::PlantArgs,
}

fn main() -> ExitCode {
    rtcd::cli::exit_code(Cli::parse().args.run())
}
