//! rtcd-bench: the simulated world in front of the daemon, and the runs made with it.
//!
//! - [`config`]: the bench's own configuration (bench.toml): the world's physics, the sonar's
//!   scene, sensors that lie.
//! - [`hardware`]: the simulated arm, cell and array; [`sensor_faults`]: their lies.
//! - [`procs`]: the plant and actuator processes (`rtcd-bench plant`, `rtcd-bench actuator`).
//! - [`lockstep`]: a daemon task against its simulated plant in one thread on a virtual clock.
//! - [`demo`]: the daemon, plant and actuators as separate processes, and the run's verdict.
//! - [`soak`]: the long run's verdict; [`machine`]: whether this PC's wake-up latency fits the
//!   configured budgets; [`cyclictest`]: the kernel's own baseline beside it.
//! - [`cli`]: the argument sets the bench's binaries share.

pub mod cli;
pub mod config;
pub mod cyclictest;
pub mod demo;
pub mod error;
pub mod hardware;
pub mod lockstep;
pub mod machine;
pub mod placement;
pub mod procs;
pub mod sensor_faults;
pub mod soak;

pub use error::{BenchError, WorldError};
