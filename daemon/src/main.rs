//! The rtcd binary: the daemon (`rtcd run`), the configuration check and the status of a
//! running daemon. The simulated world,
//! the demo and the machine check are rtcd-bench's.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use rtcd::config::DEFAULT_PATH;
use rtcd::process::{EXIT_CONFIG, EXIT_OK, EXIT_UNAVAILABLE, EXIT_USAGE};
use rtcd::status::Seen;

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
        /// The configuration (SIGHUP reads it again).
        #[arg(long, default_value = DEFAULT_PATH)]
        config: PathBuf,
    },
    /// Check a configuration file: exit 0 if valid, 78 with a one-line reason if not.
    CheckConfig {
        /// The configuration to check.
        file: PathBuf,
    },
    /// Show a daemon's plants, states, last SafeStop causes, overruns, command counts and
    /// uptime: exit 0 if it runs, 69 if it does not.
    Status {
        /// The daemon's configuration: its telemetry.trace_dir holds the status, its instance
        /// names it (the defaults when the file does not exist).
        #[arg(long, default_value = DEFAULT_PATH)]
        config: PathBuf,
        /// Another instance than the configuration's.
        #[arg(long)]
        instance: Option<String>,
        /// Print the status as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// `rtcd status`: reads the status the daemon writes beside its runs.
fn status(config: &std::path::Path, instance: Option<String>, json: bool) -> i32 {
    let cfg = if config.exists() || config != std::path::Path::new(DEFAULT_PATH) {
        match rtcd::config::Config::load(config) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("rtcd: {e}");
                return EXIT_CONFIG;
            }
        }
    } else {
        match rtcd::config::Config::parse("") {
            Ok(c) => c,
            Err(e) => {
                eprintln!("rtcd: the default configuration: {e}");
                return EXIT_CONFIG;
            }
        }
    };
    let instance = instance.unwrap_or(cfg.instance);
    let path = rtcd::status::path(std::path::Path::new(&cfg.telemetry.trace_dir), &instance);
    match rtcd::status::read(&path, std::time::SystemTime::now()) {
        Ok(seen) => {
            if json {
                let (s, why) = match &seen {
                    Seen::Running(s) => (s, None),
                    Seen::NotRunning { last, why } => (last, Some(why)),
                };
                let v = serde_json::json!({"running": why.is_none(), "why_not": why, "status": s});
                println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
            } else {
                println!("{}", rtcd::status::render(&seen));
            }
            if matches!(seen, Seen::Running(_)) {
                EXIT_OK
            } else {
                EXIT_UNAVAILABLE
            }
        }
        Err(e) => {
            eprintln!("rtcd: {e}");
            EXIT_UNAVAILABLE
        }
    }
}

fn main() -> ExitCode {
    rtcd::cli::init_logging();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            if let Some(line) = std::env::args()
                .nth(1)
                .as_deref()
                .and_then(rtcd::cli::bench_pointer)
            {
                eprintln!("{line}");
                return rtcd::cli::exit_code(EXIT_USAGE);
            }
            return rtcd::cli::usage_error(e);
        }
    };
    if !matches!(cli.cmd, Cmd::Run { .. }) {
        rtcd::cli::default_sigpipe();
    }
    let code = match cli.cmd {
        Cmd::Run { config } => rtcd::service::run(&config),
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
        Cmd::Status {
            config,
            instance,
            json,
        } => status(&config, instance, json),
    };
    rtcd::cli::exit_code(code)
}

#[cfg(test)]
mod cli_tests {
    use clap::CommandFactory;

    #[test]
    fn a_bench_command_given_to_rtcd_is_pointed_to_rtcd_bench() {
        let line = rtcd::cli::bench_pointer("demo").unwrap();
        assert!(
            line.contains("cargo run --release -p rtcd-bench -- demo"),
            "{line}"
        );
        assert!(rtcd::cli::bench_pointer("run").is_none());
        assert!(rtcd::cli::bench_pointer("dem").is_none());
        // None of them is one of rtcd's own (rtcd-bench's test checks they are all its).
        let ours: Vec<String> = super::Cli::command()
            .get_subcommands()
            .map(|c| c.get_name().to_string())
            .collect();
        assert!(rtcd::cli::BENCH_COMMANDS
            .iter()
            .all(|c| !ours.contains(&c.to_string())));
    }

    #[test]
    fn every_flag_has_help_and_the_command_line_is_consistent() {
        rtcd::cli::check_command_line(super::Cli::command());
    }
}
