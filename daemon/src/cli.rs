//! What the command-line front ends share: their argument sets (so that `rtcd plant` and
//! `rtcd-plant`, `rtcd lockstep` and `rtcd-lab lockstep` take the same flags) and SIGPIPE.

use std::path::PathBuf;

use crate::config::DEFAULT_PATH;

/// `rtcd lockstep` and `rtcd-lab lockstep`.
#[derive(Debug, clap::Args)]
pub struct LockstepArgs {
    /// Virtual time to run, s (default: 10 s of the conveyor; the SRMS manoeuvre and 2 s more).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Only this plant: "conveyor" or "srms" (default: the conveyor, then the SRMS if enabled).
    #[arg(long)]
    pub plant: Option<String>,
    #[arg(long)]
    pub json: bool,
    /// The configuration (default: the repository's config/rtcd.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write the traces (trace-conveyor.csv, trace-srms.csv) into this folder.
    #[arg(long)]
    pub trace: Option<PathBuf>,
}

impl LockstepArgs {
    pub fn run(&self) -> i32 {
        crate::backend::lockstep::cli(
            self.seconds,
            self.json,
            self.config.as_deref(),
            self.trace.as_deref(),
            self.plant.as_deref(),
        )
    }
}

/// `rtcd plant` and `rtcd-plant`.
#[derive(Debug, clap::Args)]
pub struct PlantArgs {
    #[arg(long, default_value = DEFAULT_PATH)]
    pub config: PathBuf,
    /// Write closing figures here as JSON.
    #[arg(long)]
    pub stats: Option<PathBuf>,
}

impl PlantArgs {
    pub fn run(&self) -> i32 {
        crate::procs::plant::run(&self.config, self.stats.as_deref())
    }
}

/// `rtcd actuator` and `rtcd-actuator`.
#[derive(Debug, clap::Args)]
pub struct ActuatorArgs {
    #[arg(long, default_value = DEFAULT_PATH)]
    pub config: PathBuf,
    /// The plant whose actuator group this is.
    #[arg(long, default_value = "conveyor")]
    pub plant: String,
    /// Write closing figures here as JSON.
    #[arg(long)]
    pub stats: Option<PathBuf>,
}

impl ActuatorArgs {
    pub fn run(&self) -> i32 {
        crate::procs::actuator::run(&self.config, &self.plant, self.stats.as_deref())
    }
}

/// An exit code for `std::process::ExitCode`.
pub fn exit_code(code: i32) -> std::process::ExitCode {
    std::process::ExitCode::from(code.clamp(0, 255) as u8)
}

/// Restores the default SIGPIPE action, so that `rtcd-lab ... | head` ends quietly instead of
/// panicking on a closed pipe (Rust ignores SIGPIPE by default). Not for the daemon itself, which
/// must never die of a reader that went away.
pub fn default_sigpipe() {
    // SAFETY: setting a signal's disposition to its default has no memory-safety conditions.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
}
