//! The error of reading a trace and drawing its report; each names the file that is wrong.

use std::fmt;
use std::io;
use std::path::PathBuf;

/// Why no font could be registered for the charts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FontError {
    /// The font file exists but plotters cannot read it.
    NotTrueType { path: &'static str },
    /// None of the font files exists.
    Missing { searched: &'static [&'static str] },
}

impl fmt::Display for FontError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FontError::NotTrueType { path } => {
                write!(
                    f,
                    "font file {path} is not a TrueType font plotters can read"
                )
            }
            FontError::Missing { searched } => write!(
                f,
                "no font for plots: none of {} exists (apt-get install fonts-dejavu-core)",
                searched.join(", ")
            ),
        }
    }
}

impl std::error::Error for FontError {}

/// What stopped a report, in kind; `Display` gives the one-line text.
#[derive(Debug)]
pub enum ReportError {
    /// A file or folder that cannot be opened, read or written.
    Io { path: PathBuf, source: io::Error },
    /// An output folder that cannot be created.
    CreateDir { path: PathBuf, source: io::Error },
    /// A line of a trace that cannot be read (lines numbered from 1, the header included).
    ReadLine {
        path: PathBuf,
        line: usize,
        source: io::Error,
    },
    /// A JSON file that does not parse.
    NotJson {
        path: PathBuf,
        source: serde_json::Error,
    },
    /// A CSV file without even a header.
    EmptyFile { path: PathBuf },
    /// A data row, not the last, with a field count other than the header's.
    FieldCount {
        path: PathBuf,
        line: usize,
        expected: usize,
    },
    /// A trace without a column the report needs.
    MissingColumn { path: PathBuf, column: String },
    /// A folder without trace files.
    NoTraces { dir: PathBuf },
    /// A later part of a trace whose header is not its first part's.
    HeaderDiffers { path: PathBuf, first: PathBuf },
    /// A folder of several instances' runs: which one is meant.
    SeveralInstances { dir: PathBuf, latest: Vec<String> },
    /// No font to draw the charts' text with.
    Font(FontError),
    /// The plotting library failed to draw or write a chart.
    Plot(Box<dyn std::error::Error + Send + Sync>),
}

impl fmt::Display for ReportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReportError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            ReportError::CreateDir { path, source } => {
                write!(f, "{}: cannot create: {source}", path.display())
            }
            ReportError::ReadLine { path, line, source } => {
                write!(f, "{}: line {line}: {source}", path.display())
            }
            ReportError::NotJson { path, source } => {
                write!(f, "{}: not JSON: {source}", path.display())
            }
            ReportError::EmptyFile { path } => {
                write!(f, "{}: empty file, no header", path.display())
            }
            ReportError::FieldCount {
                path,
                line,
                expected,
            } => write!(
                f,
                "{}: line {line}: wrong number of fields (expected {expected})",
                path.display()
            ),
            ReportError::MissingColumn { path, column } => write!(
                f,
                "{}: no column '{column}' (is this an rtcd trace?)",
                path.display()
            ),
            ReportError::NoTraces { dir } => write!(
                f,
                "{}: no trace-<plant>.csv here (give a run's folder, the daemon's telemetry.trace_dir, or a trace file)",
                dir.display()
            ),
            ReportError::HeaderDiffers { path, first } => write!(
                f,
                "{}: its header differs from the trace's first part {}",
                path.display(),
                first.display()
            ),
            ReportError::SeveralInstances { dir, latest } => write!(
                f,
                "{}: runs of several instances: give one of {}",
                dir.display(),
                latest.join(", ")
            ),
            ReportError::Font(e) => e.fmt(f),
            ReportError::Plot(e) => write!(f, "plot: {e}"),
        }
    }
}

impl std::error::Error for ReportError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ReportError::Io { source, .. }
            | ReportError::CreateDir { source, .. }
            | ReportError::ReadLine { source, .. } => Some(source),
            ReportError::NotJson { source, .. } => Some(source),
            ReportError::Font(e) => Some(e),
            ReportError::Plot(e) => Some(e.as_ref()),
            _ => None,
        }
    }
}

impl From<FontError> for ReportError {
    fn from(e: FontError) -> Self {
        ReportError::Font(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error;

    #[test]
    fn messages_name_the_file() {
        let e = ReportError::FieldCount {
            path: PathBuf::from("/t/trace-srms.csv"),
            line: 7,
            expected: 12,
        };
        assert_eq!(
            e.to_string(),
            "/t/trace-srms.csv: line 7: wrong number of fields (expected 12)"
        );
        let io = ReportError::CreateDir {
            path: PathBuf::from("/r"),
            source: io::Error::new(io::ErrorKind::PermissionDenied, "denied"),
        };
        assert_eq!(io.to_string(), "/r: cannot create: denied");
        assert_eq!(io.source().unwrap().to_string(), "denied");
    }

    #[test]
    fn a_missing_font_says_what_to_install() {
        let e = ReportError::from(FontError::Missing {
            searched: &["/a.ttf", "/b.ttf"],
        });
        assert_eq!(
            e.to_string(),
            "no font for plots: none of /a.ttf, /b.ttf exists (apt-get install fonts-dejavu-core)"
        );
    }
}
