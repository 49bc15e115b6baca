//! rtcd-hal: the contract between rtcd and its hardware.
//!
//! - [`wire`]: the messages on the wire: `#[repr(C)]`, fixed size, `ZeroCopySend`, each with a
//!   `type_name` so that separately built binaries agree, each with a sequence number and a
//!   CLOCK_MONOTONIC stamp in nanoseconds.
//! - [`services`]: the one place that names every service and sets its quality of service.
//! - [`device`]: small device traits (read sensors, write commands) that the daemon's tasks use,
//!   implemented by the iceoryx2 backend and by the in-process simulated backend alike.
//! - [`ipc`]: the iceoryx2 backend.
//! - [`inproc`]: the in-process backend: mailboxes stamped with a virtual clock, for lockstep
//!   runs in one thread.
//! - [`clock`]: CLOCK_MONOTONIC in nanoseconds.
//! - [`bytes`]: messages from raw bytes, for the fuzz targets and property tests.

pub mod bytes;
pub mod clock;
pub mod device;
pub mod inproc;
pub mod ipc;
pub mod services;
pub mod wire;
