//! What rtcd's processes share: their exit codes (one table, sysexits.h's where one fits), the
//! stop flag that SIGTERM and SIGINT set, and closing figures written as JSON.

use std::path::Path;

/// The job was done (the demo: a clean run).
pub const EXIT_OK: i32 = 0;
/// The job failed for a reason of its own: the daemon's thread that could not start or ended
/// during start-up, a summary that could not be written; a tool's run that could not be made.
pub const EXIT_FAILURE: i32 = 1;
/// The demo ran, but the run was not clean (its verdict says why); `check-machine`: the budgets
/// do not cover this machine's wake-up latency.
pub const EXIT_NOT_CLEAN: i32 = 1;
/// The demo could not run (a process failed to start, its folder could not be written).
pub const EXIT_DEMO_FAILED: i32 = 2;
/// sysexits.h EX_USAGE: a command-line argument is wrong.
pub const EXIT_USAGE: i32 = 64;
/// sysexits.h EX_NOINPUT: an input file or folder is missing or unreadable (a trace folder).
pub const EXIT_NOINPUT: i32 = 66;
/// sysexits.h EX_UNAVAILABLE: a process the daemon needs is missing, or another instance runs.
pub const EXIT_UNAVAILABLE: i32 = 69;
/// sysexits.h EX_SOFTWARE: an internal error (a measurement thread failed).
pub const EXIT_SOFTWARE: i32 = 70;
/// sysexits.h EX_OSERR: a process the tool needs could not be started (a load generator).
pub const EXIT_OSERR: i32 = 71;
/// sysexits.h EX_CANTCREAT: an output (the trace folder, a stats file) cannot be written.
pub const EXIT_CANTCREAT: i32 = 73;
/// sysexits.h EX_NOPERM: the real-time set-up was refused under policy `strict`.
pub const EXIT_NOPERM: i32 = 77;
/// sysexits.h EX_CONFIG: the configuration is invalid.
pub const EXIT_CONFIG: i32 = 78;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// What a process's shared set-up and closing could not do.
#[derive(Debug)]
pub enum ProcessError {
    /// A signal handler could not be installed.
    Signal { signal: i32, source: std::io::Error },
    /// The closing figures could not be encoded or written.
    Stats {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
}

impl std::fmt::Display for ProcessError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ProcessError::Signal { signal, source } => {
                write!(f, "cannot install the handler of signal {signal}: {source}")
            }
            ProcessError::Stats { path, source } => {
                write!(f, "{}: cannot write: {source}", path.display())
            }
        }
    }
}

impl std::error::Error for ProcessError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ProcessError::Signal { source, .. } | ProcessError::Stats { source, .. } => {
                Some(source)
            }
        }
    }
}

impl From<ProcessError> for String {
    fn from(e: ProcessError) -> String {
        e.to_string()
    }
}

/// A flag set by SIGTERM or SIGINT.
pub fn stop_flag() -> Result<Arc<AtomicBool>, ProcessError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone()).map_err(|source| ProcessError::Signal {
            signal: sig,
            source,
        })?;
    }
    Ok(stop)
}

/// Writes a process's closing figures as JSON, if a path was given.
pub fn write_stats<T: serde::Serialize>(
    path: Option<&Path>,
    stats: &T,
) -> Result<(), ProcessError> {
    if let Some(p) = path {
        let stats_error = |source| ProcessError::Stats {
            path: p.to_path_buf(),
            source,
        };
        let json = serde_json::to_string_pretty(stats).map_err(|e| stats_error(e.into()))?;
        std::fs::write(p, json).map_err(stats_error)?;
    }
    Ok(())
}
