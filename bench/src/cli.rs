//! The bench's argument sets, shared by `rtcd-bench` and the rtcd-plant, rtcd-actuator and
//! rtcd-lab binaries so that each takes the same flags.

use std::path::PathBuf;

use rtcd::config::DEFAULT_PATH;

/// `rtcd-bench lockstep` and `rtcd-lab lockstep`.
#[derive(Debug, clap::Args)]
pub struct LockstepArgs {
    /// Virtual time to run: 10s, 2m, or seconds (default: 10 s of the conveyor; the SRMS
    /// manoeuvre and 2 s more).
    #[arg(long, alias = "seconds", value_parser = rtcd::cli::parse_duration)]
    pub duration: Option<std::time::Duration>,
    /// Only this plant: "conveyor" or "srms" (default: the conveyor, then the SRMS if enabled).
    #[arg(long)]
    pub plant: Option<String>,
    /// Print the figures as JSON.
    #[arg(long)]
    pub json: bool,
    /// The daemon's configuration (default: the repository's config/rtcd.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The simulated world (default: the repository's config/bench.toml).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Write the traces (trace-conveyor.csv, trace-srms.csv) into this folder.
    #[arg(long)]
    pub trace: Option<PathBuf>,
}

impl LockstepArgs {
    pub fn run(&self) -> i32 {
        crate::lockstep::cli(
            self.duration.map(|d| d.as_secs_f64()),
            self.json,
            self.config.as_deref(),
            self.world.as_deref(),
            self.trace.as_deref(),
            self.plant.as_deref(),
        )
    }
}

/// `rtcd-bench plant` and `rtcd-plant`.
#[derive(Debug, clap::Args)]
pub struct PlantArgs {
    /// The daemon's configuration: instance, rates, which plants are enabled.
    #[arg(long, default_value = DEFAULT_PATH)]
    pub config: PathBuf,
    /// The simulated world (default: the repository's config/bench.toml).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Write closing figures here as JSON.
    #[arg(long)]
    pub stats: Option<PathBuf>,
}

impl PlantArgs {
    pub fn run(&self) -> i32 {
        crate::procs::plant::run(&self.config, self.world.as_deref(), self.stats.as_deref())
    }
}

/// `rtcd-bench actuator` and `rtcd-actuator`.
#[derive(Debug, clap::Args)]
pub struct ActuatorArgs {
    /// The configuration: the actuator group of --plant in it.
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
