//! Why a trace, a run folder or a status file could not be written.

use std::path::{Path, PathBuf};

/// A file or folder of the telemetry that could not be created, written or removed.
#[derive(Debug)]
pub struct TraceError {
    pub path: PathBuf,
    /// What was being done: "cannot create trace", "trace write failed", ...
    pub what: &'static str,
    pub source: std::io::Error,
}

impl TraceError {
    pub fn new(path: &Path, what: &'static str, source: std::io::Error) -> Self {
        Self {
            path: path.to_path_buf(),
            what,
            source,
        }
    }

    /// The error-mapping closure for an operation on `path`.
    pub fn at<'a>(path: &'a Path, what: &'static str) -> impl Fn(std::io::Error) -> Self + 'a {
        move |e| Self::new(path, what, e)
    }
}

impl std::fmt::Display for TraceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}: {}", self.path.display(), self.what, self.source)
    }
}

impl std::error::Error for TraceError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.source)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_names_the_file_what_failed_and_why() {
        let e = TraceError::new(
            Path::new("/var/lib/rtcd/trace/x.csv"),
            "cannot create trace",
            std::io::Error::from(std::io::ErrorKind::PermissionDenied),
        );
        assert_eq!(
            e.to_string(),
            "/var/lib/rtcd/trace/x.csv: cannot create trace: permission denied"
        );
        assert!(std::error::Error::source(&e).is_some());
    }
}
