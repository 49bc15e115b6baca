//! The rtcd-bench binary: the demo, the lockstep runs and the machine check, and the processes
//! the demo starts: the simulated plant, the simulated drives, and the daemon itself (the same
//! code as `rtcd run`, so that one `cargo run -p rtcd-bench` builds everything a demo needs).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cycle_cost;
use rtcd::config::DEFAULT_PATH;

#[derive(Parser)]
#[command(
    name = "rtcd-bench",
    version,
    about = "rtcd-bench: the daemon on simulated hardware (demo, lockstep, machine check)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run plant, actuators and daemon as separate processes on simulated hardware, then judge
    /// the run: exit 0 if it was clean, 1 if not (the reasons are printed), 2 if it could not run.
    Demo {
        /// How long to run: 30s, 2m, or seconds (default 10 s; with the SRMS arm, its whole
        /// manoeuvre and 3 s).
        #[arg(long, alias = "seconds", value_parser = rtcd::cli::parse_duration)]
        duration: Option<std::time::Duration>,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
        /// The daemon's configuration to start from (default: the repository's config/rtcd.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The simulated world (default: the repository's config/bench.toml).
        #[arg(long)]
        world: Option<PathBuf>,
        /// Where the logs, traces and summaries go (default: a new folder in the temp dir).
        #[arg(long)]
        dir: Option<PathBuf>,
        /// Keep the configuration's time budgets even where the machine check finds this
        /// machine's wake-up tails beyond them (by default the demo widens its own run's).
        #[arg(long)]
        strict_budgets: bool,
    },
    /// Run the conveyor (and SRMS) task in lockstep against the simulated plant on a virtual clock.
    Lockstep(rtcd_bench::cli::LockstepArgs),
    /// Count the instructions of one cycle of each plant's task in lockstep beside its law's
    /// own, by phase when built with the `phase-split` feature (valgrind's callgrind; valgrind
    /// must be installed).
    CycleCost(cycle_cost::CycleCostArgs),
    /// Measure this machine's wake-up latency at the plants' rates and check the timing budgets
    /// against it: exit 0 if they cover the worst wake-up seen, 1 if not, 78 for a bad config.
    CheckMachine {
        /// The configuration (default: /etc/rtcd/rtcd.toml if it exists, else the repository's
        /// example).
        #[arg(long)]
        config: Option<PathBuf>,
        /// How long to measure: 5s, 1m, or seconds (all rates at once).
        #[arg(long, alias = "seconds", default_value = "5s", value_parser = rtcd::cli::parse_duration)]
        duration: std::time::Duration,
        /// Print the whole report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The simulated hardware: the conveyor cell, the sonar array, the SRMS arm (what rtcd-plant runs).
    Plant(rtcd_bench::cli::PlantArgs),
    /// An actuator process with a simulated output stage (what rtcd-actuator runs).
    Actuator(rtcd_bench::cli::ActuatorArgs),
    /// The daemon, exactly as `rtcd run` (the demo starts it so).
    Daemon {
        /// The configuration (SIGHUP reads it again).
        #[arg(long, default_value = DEFAULT_PATH)]
        config: PathBuf,
    },
}

fn main() -> ExitCode {
    rtcd::cli::init_logging();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => return rtcd::cli::usage_error(e),
    };
    if !matches!(cli.cmd, Cmd::Daemon { .. }) {
        rtcd::cli::default_sigpipe();
    }
    let code = match cli.cmd {
        Cmd::Demo {
            duration,
            json,
            config,
            world,
            dir,
            strict_budgets,
        } => rtcd_bench::demo::run(&rtcd_bench::demo::DemoOptions {
            seconds: duration.map(|d| d.as_secs_f64()),
            json,
            config,
            world,
            run_dir: dir,
            exe: None,
            strict_budgets,
        }),
        Cmd::Lockstep(a) => a.run(),
        Cmd::CycleCost(a) => cycle_cost::run(&a),
        Cmd::CheckMachine {
            config,
            duration,
            json,
        } => rtcd_bench::machine::cli(config.as_deref(), duration.as_secs_f64(), json),
        Cmd::Plant(a) => a.run(),
        Cmd::Actuator(a) => a.run(),
        Cmd::Daemon { config } => rtcd::service::run(&config),
    };
    rtcd::cli::exit_code(code)
}

#[cfg(test)]
mod cli_tests {
    use clap::CommandFactory;

    #[test]
    fn every_flag_has_help_and_the_command_line_is_consistent() {
        rtcd::cli::check_command_line(super::Cli::command());
    }

    /// The commands `rtcd` points here are this binary's.
    #[test]
    fn the_commands_rtcd_points_here_exist() {
        let cmd = super::Cli::command();
        for name in rtcd::cli::BENCH_COMMANDS {
            assert!(
                cmd.get_subcommands().any(|c| c.get_name() == name),
                "rtcd-bench has no command '{name}'"
            );
        }
    }
}
