//! The rtcd binary: the daemon (`rtcd run`), the demo, the lockstep run, the config and machine
//! checks, and the simulated plant and actuator processes the demo starts.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use rtcd::config::{DEFAULT_PATH, EXIT_CONFIG};

#[derive(Parser)]
#[command(name = "rtcd", version, about = "rtcd: a real-time control daemon")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the daemon (as the systemd service does).
    Run {
        #[arg(long, default_value = DEFAULT_PATH)]
        config: PathBuf,
    },
    /// Run plant, actuator and daemon as separate processes on simulated hardware, then summarise.
    Demo {
        /// How long to run, s (default 10 s; with the SRMS arm, its whole manoeuvre and 3 s).
        #[arg(long)]
        seconds: Option<f64>,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
        /// A configuration to start from (default: the repository's config/rtcd.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Where the logs, traces and summaries go (default: a new folder in the temp dir).
        #[arg(long)]
        dir: Option<PathBuf>,
        /// Keep the configuration's time budgets even where the machine check finds this
        /// machine's wake-up tails beyond them (by default the demo widens its own run's).
        #[arg(long)]
        strict_budgets: bool,
    },
    /// Run the conveyor (and SRMS) task in lockstep against the simulated plant on a virtual clock.
    Lockstep(rtcd::cli::LockstepArgs),
    /// Check a configuration file: exit 0 if valid, 78 with a one-line reason if not.
    CheckConfig { file: PathBuf },
    /// Measure this machine's wake-up latency at the plants' rates and check the timing budgets
    /// against it: exit 0 if they cover the worst wake-up seen, 1 if not, 78 for a bad config.
    CheckMachine {
        /// The configuration (default: /etc/rtcd/rtcd.toml if it exists, else the repository's
        /// example).
        #[arg(long)]
        config: Option<PathBuf>,
        /// How long to measure, s (all rates at once).
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// Print the whole report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The simulated hardware: the conveyor cell, the sonar array, the SRMS arm (what rtcd-plant runs).
    Plant(rtcd::cli::PlantArgs),
    /// The actuator process of a plant (what rtcd-actuator runs).
    Actuator(rtcd::cli::ActuatorArgs),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .init();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 64 } else { 0 });
        }
    };
    if !matches!(cli.cmd, Cmd::Run { .. }) {
        rtcd::cli::default_sigpipe();
    }
    let code = match cli.cmd {
        Cmd::Run { config } => rtcd::service::run(&config),
        Cmd::Demo {
            seconds,
            json,
            config,
            dir,
            strict_budgets,
        } => rtcd::demo::run(&rtcd::demo::DemoOptions {
            seconds,
            json,
            config,
            run_dir: dir,
            rtcd_exe: None,
            strict_budgets,
        }),
        Cmd::Lockstep(a) => a.run(),
        Cmd::CheckConfig { file } => match rtcd::service::load_checked(&file) {
            Ok(_) => {
                println!("{}: valid", file.display());
                0
            }
            Err(e) => {
                eprintln!("rtcd: {e}");
                EXIT_CONFIG
            }
        },
        Cmd::CheckMachine {
            config,
            seconds,
            json,
        } => rtcd::machine::cli(config.as_deref(), seconds, json),
        Cmd::Plant(a) => a.run(),
        Cmd::Actuator(a) => a.run(),
    };
    rtcd::cli::exit_code(code)
}
