//! rtcd: a real-time control daemon.
//!
//! A fixed-rate loop reads sensors through the hardware abstraction layer (rtcd-hal), runs a
//! control law (rtcd-control), checks safety, and publishes commands over zero-copy iceoryx2
//! shared memory to separate actuator processes. This crate holds what runs on a control PC; the
//! simulated world, the demo and the lockstep runs are rtcd-bench's. The modules:
//!
//! - [`config`]: the TOML configuration and its checks.
//! - [`rt`]: real-time set-up and the ticker (absolute deadlines, or a virtual clock).
//! - [`lifecycle`]: Init -> Ready -> Active -> SafeStop -> Shutdown.
//! - [`tasks`]: one periodic task a plant; [`scheduler`] runs them. The actuated plants' tasks
//!   are a [`runner`] around the plant's own law.
//! - [`safety`]: limits and fault kinds.
//! - [`drive`]: the actuator's side of the contract (validity, limits, freshness latch);
//!   [`actuator`]: the actuator process around it, with an output stage of one's own.
//! - [`telemetry`] and [`ring`]: per-cycle records through a lock-free ring to a CSV trace.
//! - [`service`]: the daemon process (signals, reload, systemd; [`peers`] watches the other
//!   processes' liveness; [`status`] is what `rtcd status` reads of it).
//! - [`process`]: what every process shares: exit codes, the stop flag, closing figures;
//!   [`error`]: why the daemon could not start or run, each kind with its exit code.

pub mod actuator;
pub mod cli;
pub mod config;
pub mod drive;
pub mod error;
pub mod lifecycle;
pub mod peers;
pub mod process;
pub mod ring;
pub mod rt;
pub mod runner;
pub mod safety;
pub mod scheduler;
pub mod service;
pub mod status;
pub mod systemd;
pub mod tasks;
pub mod telemetry;
