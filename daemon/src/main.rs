//! The rtcd binary: the daemon (`rtcd run`) and the configuration check. The simulated world,
//! the demo and the machine check are rtcd-bench's.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use rtcd::config::DEFAULT_PATH;
use rtcd::process::EXIT_CONFIG;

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
    /// Check a configuration file: exit 0 if valid, 78 with a one-line reason if not.
    CheckConfig { file: PathBuf },
}

fn main() -> ExitCode {
    rtcd::cli::init_logging();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => return rtcd::cli::usage_error(e),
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
    };
    rtcd::cli::exit_code(code)
}
