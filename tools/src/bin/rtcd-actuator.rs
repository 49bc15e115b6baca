//! rtcd-actuator: an actuator group as a process: freshness, limits, latch, reports.

use clap::Parser;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "rtcd-actuator",
    version,
    about = "rtcd's actuator process: applies fresh commands within limits, latches the safe output when they stop"
)]
struct Cli {
    #[command(flatten)]
    args: rtcd_bench::cli::ActuatorArgs,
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
