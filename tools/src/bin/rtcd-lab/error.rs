//! rtcd-lab's error: its own output folders and demo series, and the reproductions' errors.

use std::fmt;
use std::io;
use std::path::PathBuf;

use rtcd_repro::ReproError;

/// What stopped a command of rtcd-lab; `Display` gives the one-line text it prints.
#[derive(Debug)]
pub enum LabError {
    /// An output folder that cannot be created.
    CreateDir {
        path: PathBuf,
        source: io::Error,
    },
    /// The running binary's own path, which the load's processes run.
    OwnBinary(io::Error),
    /// A load process that did not start.
    StartLoad {
        exe: PathBuf,
        source: io::Error,
    },
    /// A demo run that did not start.
    RunDemo {
        exe: PathBuf,
        source: io::Error,
    },
    /// A demo run whose JSON report does not parse (`code`: its exit code, -1 if signalled).
    DemoJson {
        run: usize,
        code: i32,
        source: serde_json::Error,
    },
    Repro(ReproError),
}

impl fmt::Display for LabError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LabError::CreateDir { path, source } => {
                write!(f, "{}: cannot create: {source}", path.display())
            }
            LabError::OwnBinary(e) => write!(f, "cannot find my own binary: {e}"),
            LabError::StartLoad { exe, source } => {
                write!(f, "cannot start the load ({}): {source}", exe.display())
            }
            LabError::RunDemo { exe, source } => {
                write!(f, "cannot run {}: {source}", exe.display())
            }
            LabError::DemoJson { run, code, source } => write!(
                f,
                "run {run}: the demo's JSON is unreadable ({source}); exit {code}"
            ),
            LabError::Repro(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for LabError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            LabError::CreateDir { source, .. }
            | LabError::StartLoad { source, .. }
            | LabError::RunDemo { source, .. }
            | LabError::OwnBinary(source) => Some(source),
            LabError::DemoJson { source, .. } => Some(source),
            LabError::Repro(e) => Some(e),
        }
    }
}

impl From<ReproError> for LabError {
    fn from(e: ReproError) -> Self {
        LabError::Repro(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texts_are_the_lines_rtcd_lab_prints() {
        let e = LabError::CreateDir {
            path: PathBuf::from("/out"),
            source: io::Error::new(io::ErrorKind::PermissionDenied, "denied"),
        };
        assert_eq!(e.to_string(), "/out: cannot create: denied");
        let r = LabError::from(ReproError::NoSwitchTime);
        assert_eq!(r.to_string(), "time-optimal schedule: no switch time found");
    }
}
