//! One trait that names a whole backend: the ports it opens, what opens them, and its clock.
//!
//! Like iceoryx2's `Service` (one type, `ipc::Service` or `local::Service`, decides the
//! transport of everything built with it), a [`Backend`] is a type without values whose
//! associated types are its [`Source`] and [`Sink`] ports and its [`Backend::Endpoint`], the thing
//! that opens them. Code generic over `B: Backend` runs unchanged on iceoryx2
//! ([`crate::ipc::IpcBackend`]) and on in-process mailboxes ([`crate::inproc::InProcBackend`]);
//! `hal/tests/conformance.rs` holds both to the same contract:
//!
//! - a source sees a stream's samples in the order they were sent, each with the next sequence
//!   number and a stamp of the backend's clock ([`Backend::now_ns`]) taken at the send;
//! - a source buffers [`Channel::subscriber_buffer`] samples; a sink that outpaces its reader
//!   overwrites the oldest, and the reader counts each lost sample from the sequence numbers;
//! - a frame too large for the stack is written in its slot ([`Sink::send_in_place`]) and read
//!   where it lies ([`Source::read_latest_with`]);
//! - a stream has one sink: a second is refused with [`BackendError::SinkTaken`], and a stream
//!   opened with another message type with [`BackendError::TypeMismatch`]. An in-process stream
//!   also has one source ([`BackendError::SourceTaken`]); iceoryx2 lets a few subscribe.
//!
//! Open a stream's source before its sink sends: what was sent before the source opened may or
//! may not reach it (iceoryx2 keeps no history; a mailbox keeps what it holds). Ports are opened
//! before the cycle starts: opening allocates, sending and reading do not.

use core::fmt;

use crate::device::{Sink, Source};
use crate::ipc_open::IpcOpenError;
use crate::services::{Channel, Plant};
use crate::wire::Stamped;

/// A transport for rtcd's streams, named as one type.
pub trait Backend {
    /// What opens ports: an iceoryx2 node, or the registry of in-process mailboxes.
    type Endpoint;
    /// The reading end of a stream of `T`.
    type Source<T: Stamped>: Source<T>;
    /// The sending end of a stream of `T`.
    type Sink<T: Stamped>: Sink<T>;

    /// Now, on the clock the sinks stamp with: CLOCK_MONOTONIC in ns, or the virtual clock.
    fn now_ns(ep: &Self::Endpoint) -> u64;

    /// Opens the reading end of a plant's channel.
    fn source<T: Stamped>(
        ep: &Self::Endpoint,
        plant: Plant,
        channel: Channel,
    ) -> Result<Self::Source<T>, BackendError>;

    /// Opens the sending end of a plant's channel; there is one a stream.
    fn sink<T: Stamped>(
        ep: &Self::Endpoint,
        plant: Plant,
        channel: Channel,
    ) -> Result<Self::Sink<T>, BackendError>;
}

/// Why a backend could not open a port.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendError {
    /// Another sink already sends on the stream (a second daemon, plant or actuator of the same
    /// instance, or a second sender in one process).
    SinkTaken { plant: Plant, channel: Channel },
    /// Another source already reads the stream: an in-process mailbox has one reader.
    SourceTaken { plant: Plant, channel: Channel },
    /// The stream is open with another message type.
    TypeMismatch { plant: Plant, channel: Channel },
    /// iceoryx2 refused a step of opening the port.
    Ipc {
        plant: Plant,
        channel: Channel,
        cause: IpcOpenError,
    },
}

impl fmt::Display for BackendError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BackendError::SinkTaken { plant, channel } => write!(
                f,
                "{plant}/{}: another sink already sends on this stream",
                channel.as_str()
            ),
            BackendError::SourceTaken { plant, channel } => write!(
                f,
                "{plant}/{}: another source already reads this stream",
                channel.as_str()
            ),
            BackendError::TypeMismatch { plant, channel } => write!(
                f,
                "{plant}/{}: the stream is open with another message type",
                channel.as_str()
            ),
            BackendError::Ipc {
                plant,
                channel,
                cause,
            } => write!(
                f,
                "{} '{plant}/{}': {:?}",
                cause.what(),
                channel.as_str(),
                cause.reason()
            ),
        }
    }
}

impl std::error::Error for BackendError {}
