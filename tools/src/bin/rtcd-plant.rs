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

#[cfg(test)]
mod cli_tests {
    use clap::CommandFactory;

    #[test]
    fn every_flag_has_help_and_the_command_line_is_consistent() {
        rtcd::cli::check_command_line(super::Cli::command());
    }
}
