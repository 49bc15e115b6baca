//! rtcd-bridge: forwards the rtcd services its configuration names between this host's iceoryx2
//! and Zenoh, and watches a daemon's status from another host.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use rtcd::process::{EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, EXIT_UNAVAILABLE};
use rtcd_bridge::config::BridgeConfig;
use rtcd_bridge::error::BridgeError;
use rtcd_bridge::status::{self, Heard};

const PROGRAM: &str = "rtcd-bridge";

#[derive(Parser)]
#[command(
    name = "rtcd-bridge",
    version,
    about = "rtcd's services between this host's iceoryx2 and Zenoh, for benches and supervisors on other hosts"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Forward the routes of the configuration until SIGTERM or SIGINT.
    Run {
        /// The bridge's configuration (see config/bridge-a.toml).
        #[arg(long)]
        config: PathBuf,
        /// Write the closing figures (per route: forwarded, missing, refused) here as JSON.
        #[arg(long)]
        stats: Option<PathBuf>,
    },
    /// Check a configuration: exit 0 if valid, 78 with a one-line reason if not.
    CheckConfig {
        /// The configuration file.
        file: PathBuf,
    },
    /// Print the status of a daemon on another host, as its bridge publishes it.
    Monitor {
        /// The Zenoh endpoint of the daemon host's bridge (e.g. tcp/10.99.0.1:7447).
        #[arg(long, required = true)]
        connect: Vec<String>,
        /// The daemon's instance.
        #[arg(long, default_value = "main")]
        instance: String,
        /// Print the first status heard and exit: 0 if the daemon runs, 69 if it does not or
        /// nothing is heard within --silence.
        #[arg(long)]
        once: bool,
        /// Print each status as one line of JSON.
        #[arg(long)]
        json: bool,
        /// Say so when nothing is heard for this long (e.g. 3s).
        #[arg(long, default_value = "3s", value_parser = rtcd::cli::parse_duration)]
        silence: Duration,
    },
}

fn main() -> ExitCode {
    rtcd::cli::default_sigpipe();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => return rtcd::cli::usage_error(e),
    };
    rtcd::cli::init_logging();
    rtcd::cli::exit_code(match cli.cmd {
        Cmd::Run { config, stats } => run(&config, stats.as_deref()),
        Cmd::CheckConfig { file } => match BridgeConfig::load(&file) {
            Ok(c) => {
                println!(
                    "{}: valid: instance '{}', {} route(s)",
                    file.display(),
                    c.instance,
                    c.routes.len()
                );
                EXIT_OK
            }
            Err(e) => {
                eprintln!("{PROGRAM}: {e}");
                EXIT_CONFIG
            }
        },
        Cmd::Monitor {
            connect,
            instance,
            once,
            json,
            silence,
        } => monitor(&connect, &instance, once, json, silence),
    })
}

fn run(config: &std::path::Path, stats: Option<&std::path::Path>) -> i32 {
    let cfg = match BridgeConfig::load(config) {
        Ok(c) => c,
        Err(e) => {
            rtcd::cli::fatal(PROGRAM, &e);
            return EXIT_CONFIG;
        }
    };
    let stop = match rtcd::process::stop_flag() {
        Ok(s) => s,
        Err(e) => {
            rtcd::cli::fatal(PROGRAM, &e);
            return EXIT_FAILURE;
        }
    };
    match rtcd_bridge::bridge::run(&cfg, stop, || {}) {
        Ok(figures) => match rtcd::process::write_stats(stats, &figures) {
            Ok(()) => EXIT_OK,
            Err(e) => {
                rtcd::cli::fatal(PROGRAM, &e);
                rtcd::process::EXIT_CANTCREAT
            }
        },
        Err(e) => {
            rtcd::cli::fatal(PROGRAM, &e);
            match e {
                BridgeError::Config(_) => EXIT_CONFIG,
                BridgeError::Ipc(_) | BridgeError::Zenoh { .. } => EXIT_UNAVAILABLE,
                _ => EXIT_FAILURE,
            }
        }
    }
}

fn monitor(connect: &[String], instance: &str, once: bool, json: bool, silence: Duration) -> i32 {
    if let Err(e) = rtcd_hal::services::validate_instance(instance) {
        eprintln!("{PROGRAM}: --instance: {e}");
        return rtcd::process::EXIT_USAGE;
    }
    let stop = match rtcd::process::stop_flag() {
        Ok(s) => s,
        Err(e) => {
            rtcd::cli::fatal(PROGRAM, &e);
            return EXIT_FAILURE;
        }
    };
    let session = match rtcd_bridge::session::open(&[], connect) {
        Ok(s) => s,
        Err(e) => {
            rtcd::cli::fatal(PROGRAM, &e);
            return EXIT_UNAVAILABLE;
        }
    };
    let mut code = EXIT_UNAVAILABLE;
    let result = status::monitor(&session, instance, silence, &stop, |heard| {
        match heard {
            Heard::Status(s) => {
                code = if s.running() {
                    EXIT_OK
                } else {
                    EXIT_UNAVAILABLE
                };
                if json {
                    println!("{}", serde_json::to_string(&s).unwrap_or_default());
                } else {
                    println!("{}", s.render());
                }
            }
            Heard::Garbled(e) => {
                eprintln!("{PROGRAM}: a message on the status key is not a status: {e}")
            }
            Heard::Silence(d) => {
                code = EXIT_UNAVAILABLE;
                eprintln!(
                    "{PROGRAM}: nothing heard from instance '{instance}' for {:.0} s (its bridge stopped, or the link is down)",
                    d.as_secs_f64()
                );
            }
        }
        !once
    });
    let _ = zenoh::Wait::wait(session.close());
    match result {
        Ok(()) => code,
        Err(e) => {
            rtcd::cli::fatal(PROGRAM, &e);
            EXIT_UNAVAILABLE
        }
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
