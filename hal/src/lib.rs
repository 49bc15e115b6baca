//! rtcd-hal: the contract between rtcd and its hardware.
//!
//! - [`wire`]: the messages on the wire: `#[repr(C)]`, fixed size, `ZeroCopySend`, each with a
//!   `type_name` so that separately built binaries agree, each with a sequence number and a
//!   CLOCK_MONOTONIC stamp in nanoseconds.
//! - [`services`]: the one place that names every service and sets its quality of service.
//! - [`device`]: the port traits, [`device::Source`] and [`device::Sink`], that the daemon's tasks
//!   read sensors and write commands through: the newest sample or every one in order, with the
//!   samples lost counted from the sequence numbers; large frames written and read in place.
//! - [`backend`]: [`backend::Backend`], one type that names a whole transport (its sources,
//!   sinks and the endpoint that opens them) so that code generic over it runs on either
//!   backend; `tests/conformance.rs` runs one suite against both.
//! - [`ipc`]: the iceoryx2 backend, [`ipc::IpcBackend`]: ports on an [`ipc::IpcNode`], stamped
//!   with CLOCK_MONOTONIC.
//! - [`inproc`]: the in-process backend, [`inproc::InProcBackend`]: mailboxes on an
//!   [`inproc::InProcEndpoint`], stamped with a virtual clock, for lockstep runs in one thread.
//! - [`drive`]: the output stage of an actuator process ([`drive::Drive`]).
//! - [`clock`]: CLOCK_MONOTONIC in nanoseconds.
//! - [`bytes`]: messages from raw bytes, for the fuzz targets and property tests.
//! - [`air`]: the speed of sound and the air absorption, from the air temperature.
//! - [`sonar_waveform`]: the ultrasonic array's transmit waveform and the pulse it returns as,
//!   defined once for the simulated array and the beam former.

pub mod air;
pub mod backend;
pub mod bytes;
pub mod clock;
pub mod device;
pub mod drive;
pub mod inproc;
pub mod ipc;
pub mod ipc_open;
pub mod services;
pub mod sonar_waveform;
pub mod wire;
