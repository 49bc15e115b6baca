//! rtcd: a real-time control daemon.
//!
//! A fixed-rate loop reads sensors through the hardware abstraction layer (rtcd-hal), runs a
//! control law (rtcd-control), checks safety, and publishes commands over zero-copy iceoryx2
//! shared memory to separate actuator processes. The modules:
//!
//! - [`config`]: the TOML configuration and its checks.
//! - [`rt`]: real-time set-up and the ticker (absolute deadlines, or a virtual clock).
//! - [`lifecycle`]: Init -> Ready -> Active -> SafeStop -> Shutdown.
//! - [`tasks`]: one periodic task a plant; [`scheduler`] runs them.
//! - [`safety`]: limits and fault kinds. [`drive`]: the actuator's side of the contract.
//!   [`sensor_faults`]: the simulated sensors' lies, for fault injection.
//! - [`telemetry`] and [`ring`]: per-cycle records through a lock-free ring to a CSV trace.
//! - [`backend`]: the in-process lockstep backend.
//! - [`service`]: the daemon process (signals, reload, systemd; [`peers`] watches the other
//!   processes' liveness); [`procs`]: the simulated plant
//!   and actuator processes; [`demo`]: all of it at once.
//! - [`machine`]: `rtcd check-machine`, whether this PC's wake-up latency fits the configured
//!   timing budgets, and what to change on it.

pub mod backend;
pub mod cli;
pub mod config;
pub mod cyclictest;
pub mod demo;
pub mod drive;
pub mod lifecycle;
pub mod machine;
pub mod peers;
pub mod procs;
pub mod ring;
pub mod rt;
pub mod safety;
pub mod scheduler;
pub mod sensor_faults;
pub mod service;
pub mod soak;
pub mod systemd;
pub mod tasks;
pub mod telemetry;
