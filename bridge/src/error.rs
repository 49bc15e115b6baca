//! The bridge's errors; `Display` is one line naming what failed.

use rtcd_hal::device::PortError;
use rtcd_hal::ipc::IpcError;

#[derive(Debug, Clone)]
pub enum BridgeError {
    Config(String),
    /// This host's iceoryx2 node or port.
    Ipc(IpcError),
    /// A port of a route failed while forwarding.
    Port(String, PortError),
    /// A Zenoh operation: what was done, on which key or endpoint, and Zenoh's reason.
    Zenoh {
        what: &'static str,
        on: String,
        reason: String,
    },
    NoSuchService {
        service: String,
    },
    /// A route's thread could not start, or ended without its result.
    Thread(String),
    /// The daemon's status could not be read or sent.
    Status(String),
}

impl BridgeError {
    pub fn zenoh(what: &'static str, on: &str, reason: impl std::fmt::Display) -> Self {
        BridgeError::Zenoh {
            what,
            on: on.to_string(),
            reason: reason.to_string().replace('\n', " "),
        }
    }
}

impl std::fmt::Display for BridgeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BridgeError::Config(e) => f.write_str(e),
            BridgeError::Ipc(e) => write!(f, "{e}"),
            BridgeError::Port(service, e) => write!(f, "{service}: {e}"),
            BridgeError::Zenoh { what, on, reason } => {
                write!(f, "cannot {what} '{on}' in Zenoh: {reason}")
            }
            BridgeError::NoSuchService { service } => write!(f, "{service} is not an rtcd service"),
            BridgeError::Thread(e) => f.write_str(e),
            BridgeError::Status(e) => f.write_str(e),
        }
    }
}

impl std::error::Error for BridgeError {}
