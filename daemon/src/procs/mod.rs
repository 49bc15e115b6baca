//! The simulated hardware's processes, run as `rtcd plant` and `rtcd actuator` (and as the
//! rtcd-plant and rtcd-actuator binaries of rtcd-tools, which call the same functions).
//!
//! They live in the daemon's library, not in rtcd-tools, so that `cargo run -p rtcd -- demo`
//! builds one binary that can start all three processes on a fresh machine.

pub mod actuator;
pub mod keep_up;
pub mod plant;

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// A flag set by SIGTERM or SIGINT.
pub fn stop_flag() -> Result<Arc<AtomicBool>, String> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone())
            .map_err(|e| format!("cannot install the handler of signal {sig}: {e}"))?;
    }
    Ok(stop)
}

/// Writes a process's closing figures as JSON, if a path was given.
pub fn write_stats<T: serde::Serialize>(path: Option<&Path>, stats: &T) -> Result<(), String> {
    if let Some(p) = path {
        let json = serde_json::to_string_pretty(stats).map_err(|e| e.to_string())?;
        std::fs::write(p, json).map_err(|e| format!("{}: cannot write: {e}", p.display()))?;
    }
    Ok(())
}
