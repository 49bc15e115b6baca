//! Why the daemon could not start or run: one kind a cause, each with its exit code from the
//! table in [`crate::process`].

use rtcd_hal::ipc::IpcError;

use crate::config::ConfigError;
use crate::process::{EXIT_CANTCREAT, EXIT_CONFIG, EXIT_FAILURE, EXIT_NOPERM, EXIT_UNAVAILABLE};
use crate::rt::setup::StrictRefusal;
use crate::telemetry::TraceError;

#[derive(Debug)]
pub enum DaemonError {
    /// The configuration, or what is derived from it (a synthesis), was refused.
    Config(ConfigError),
    /// iceoryx2 could not be used (its registry, a node, a port).
    Ipc(IpcError),
    /// A port or a task could not be set up for another reason of iceoryx2's or the plant's.
    Unavailable(String),
    /// A daemon of the same instance runs already.
    AnotherDaemon { instance: String },
    /// The trace folder, a trace file or the summary could not be written.
    Trace(TraceError),
    /// `rt.policy = "strict"` and part of the real-time set-up did not take effect.
    RealTime(StrictRefusal),
    /// A thread could not start or ended during start-up; a summary could not be encoded.
    Internal(String),
}

impl DaemonError {
    /// The process's exit status for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            DaemonError::Config(_) => EXIT_CONFIG,
            DaemonError::Ipc(_)
            | DaemonError::Unavailable(_)
            | DaemonError::AnotherDaemon { .. } => EXIT_UNAVAILABLE,
            DaemonError::Trace(_) => EXIT_CANTCREAT,
            DaemonError::RealTime(_) => EXIT_NOPERM,
            DaemonError::Internal(_) => EXIT_FAILURE,
        }
    }
}

impl std::fmt::Display for DaemonError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DaemonError::Config(e) => write!(f, "{e}"),
            DaemonError::Ipc(e) => write!(f, "{e}"),
            DaemonError::Unavailable(why) | DaemonError::Internal(why) => f.write_str(why),
            DaemonError::Trace(e) => write!(f, "{e}"),
            DaemonError::AnotherDaemon { instance } => write!(
                f,
                "another rtcd daemon of instance '{instance}' is running; stop it first or give this one another `instance`"
            ),
            DaemonError::RealTime(e) => write!(f, "{e}"),
        }
    }
}

impl From<IpcError> for DaemonError {
    fn from(e: IpcError) -> Self {
        DaemonError::Ipc(e)
    }
}

impl std::error::Error for DaemonError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            DaemonError::Config(e) => Some(e),
            DaemonError::Ipc(e) => Some(e),
            DaemonError::Trace(e) => Some(e),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_has_its_exit_code() {
        let cases = [
            (DaemonError::Config(ConfigError::Invalid("k: v".into())), 78),
            (
                DaemonError::AnotherDaemon {
                    instance: "main".into(),
                },
                69,
            ),
            (DaemonError::Unavailable("x".into()), 69),
            (
                DaemonError::Trace(TraceError::new(
                    std::path::Path::new("x"),
                    "cannot create",
                    std::io::ErrorKind::PermissionDenied.into(),
                )),
                73,
            ),
            (
                DaemonError::RealTime(StrictRefusal {
                    what: "mlockall".into(),
                    why: "EPERM".into(),
                }),
                77,
            ),
            (DaemonError::Internal("x".into()), 1),
        ];
        for (e, code) in cases {
            assert_eq!(e.exit_code(), code, "{e}");
            assert!(!e.to_string().contains('\n'));
        }
    }
}
