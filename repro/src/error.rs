//! The error of the reproductions: their own checks, the files they read and write, the plots,
//! and the models' and control laws' errors they pass on.

use std::fmt;
use std::io;
use std::path::{Path, PathBuf};

use rtcd_control::beamformer::BeamformerError;
use rtcd_control::catchup::CatchUpError;
use rtcd_control::hinf::HinfError;
use rtcd_control::mutip::MuTipError;
use rtcd_control::predictive::PredictiveError;
use rtcd_report::FontError;
use rtcd_sim::SimError;

/// What stopped an experiment, in kind; `Display` gives the one-line text.
#[derive(Debug)]
pub enum ReproError {
    /// An integration step outside (0, 0.01] s.
    Step {
        h_s: f64,
    },
    /// The Monte Carlo's trial scale outside (0, 100].
    TrialsScale {
        trials_scale: f64,
    },
    /// The conveyor's run never saw its first workpiece.
    TrackingNeverStarted,
    /// A belt faster than the table can go.
    BeltTooFast {
        v_b_m_per_s: f64,
        top_m_per_s: f64,
    },
    /// The bang-bang schedule's bisection found no bracket.
    NoSwitchTime,
    /// The speed sweep has no row at the belt speed a check needs.
    MissingSpeedRow {
        speed: &'static str,
    },
    /// An SRMS pose angle outside the model's range.
    Theta {
        theta_rad: f64,
    },
    /// A sample period that is not a whole number of integration steps.
    PeriodNotMultiple,
    /// A linear-algebra step of the modal analysis that failed, named by its text.
    Singular {
        what: &'static str,
    },
    /// A sonar array description the simulator cannot build.
    Array(ArrayError),
    /// A scene with a ping count out of range.
    Pings {
        path: PathBuf,
    },
    /// A frames folder written in another format.
    Format {
        path: PathBuf,
        got: String,
        expected: &'static str,
    },
    /// A frames file whose size does not match its metadata.
    FramesSize {
        path: PathBuf,
        bytes: usize,
        pings: u64,
        channels: usize,
        samples_per_channel: usize,
    },
    /// A file that cannot be read.
    Read {
        path: PathBuf,
        source: io::Error,
    },
    /// A folder that cannot be created.
    Create {
        path: PathBuf,
        source: io::Error,
    },
    /// A file that cannot be written.
    Write {
        path: PathBuf,
        source: io::Error,
    },
    /// A folder or file the message names only by its path.
    Io {
        path: PathBuf,
        source: io::Error,
    },
    /// A scene or metadata file that does not parse; the text is the parser's, on one line.
    Parse {
        path: PathBuf,
        message: String,
    },
    /// The metadata that could not be serialised.
    Serialize(serde_json::Error),
    /// The plotting library failed to draw a chart.
    Plot(Box<dyn std::error::Error + Send + Sync>),
    /// The plotting library failed to write the chart's file.
    PlotFile {
        path: PathBuf,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The plotting library failed to draw a chart whose message carries no prefix.
    Chart(Box<dyn std::error::Error + Send + Sync>),
    Font(FontError),
    Sim(SimError),
    Hinf(HinfError),
    Beamformer(BeamformerError),
    MuTip(MuTipError),
    Predictive(PredictiveError),
    CatchUp(CatchUpError),
}

/// Why a sonar array description was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayError {
    Spacing { wavelengths: f64 },
    Geometry { name: String },
    Excitation { name: String },
}

impl fmt::Display for ArrayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ArrayError::Spacing { wavelengths } => write!(
                f,
                "array: spacing of {wavelengths} wavelengths is out of range"
            ),
            ArrayError::Geometry { name } => {
                write!(f, "array: unknown geometry {name:?} (uniform or vernier)")
            }
            ArrayError::Excitation { name } => {
                write!(f, "array: unknown excitation {name:?} (burst or chirp)")
            }
        }
    }
}

impl std::error::Error for ArrayError {}

impl fmt::Display for ReproError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use ReproError as E;
        match self {
            E::Step { h_s } => write!(f, "step must be in (0, 0.01] s, got {h_s}"),
            E::TrialsScale { trials_scale } => {
                write!(f, "trials_scale {trials_scale} must be in (0, 100]")
            }
            E::TrackingNeverStarted => f.write_str("tracking never started"),
            E::BeltTooFast {
                v_b_m_per_s,
                top_m_per_s,
            } => write!(
                f,
                "belt speed {v_b_m_per_s} m/s is above the table's top speed {top_m_per_s} m/s"
            ),
            E::NoSwitchTime => f.write_str("time-optimal schedule: no switch time found"),
            E::MissingSpeedRow { speed } => write!(f, "no {speed} row"),
            E::Theta { theta_rad } => write!(
                f,
                "theta must be finite with |theta| <= 1.5 rad, got {theta_rad}"
            ),
            E::PeriodNotMultiple => f.write_str("sample period must be a multiple of the step"),
            E::Singular { what } => f.write_str(what),
            E::Array(e) => e.fmt(f),
            E::Pings { path } => write!(f, "{}: pings must be 1 to 10000", path.display()),
            E::Format {
                path,
                got,
                expected,
            } => write!(
                f,
                "{}: format {got:?}, expected {expected:?}",
                path.display()
            ),
            E::FramesSize {
                path,
                bytes,
                pings,
                channels,
                samples_per_channel,
            } => write!(
                f,
                "{}: {bytes} bytes do not hold {pings} pings of {channels} x {samples_per_channel} samples",
                path.display()
            ),
            E::Read { path, source } => write!(f, "cannot read {}: {source}", path.display()),
            E::Create { path, source } => {
                write!(f, "cannot create {}: {source}", path.display())
            }
            E::Write { path, source } => write!(f, "cannot write {}: {source}", path.display()),
            E::Io { path, source } => write!(f, "{}: {source}", path.display()),
            E::Parse { path, message } => write!(f, "{}: {message}", path.display()),
            E::Serialize(e) => e.fmt(f),
            E::Plot(e) => write!(f, "plot: {e}"),
            E::PlotFile { path, source } => write!(f, "plot {}: {source}", path.display()),
            E::Chart(e) => e.fmt(f),
            E::Font(e) => e.fmt(f),
            E::Sim(e) => e.fmt(f),
            E::Hinf(e) => e.fmt(f),
            E::Beamformer(e) => e.fmt(f),
            E::MuTip(e) => e.fmt(f),
            E::Predictive(e) => e.fmt(f),
            E::CatchUp(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for ReproError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        use ReproError as E;
        match self {
            E::Array(e) => Some(e),
            E::Read { source, .. }
            | E::Create { source, .. }
            | E::Write { source, .. }
            | E::Io { source, .. } => Some(source),
            E::Serialize(e) => Some(e),
            E::Plot(e) | E::Chart(e) | E::PlotFile { source: e, .. } => Some(e.as_ref()),
            E::Font(e) => Some(e),
            E::Sim(e) => Some(e),
            E::Hinf(e) => Some(e),
            E::Beamformer(e) => Some(e),
            E::MuTip(e) => Some(e),
            E::Predictive(e) => Some(e),
            E::CatchUp(e) => Some(e),
            _ => None,
        }
    }
}

impl ReproError {
    /// A file's read error, naming it.
    pub fn read(path: &Path) -> impl FnOnce(io::Error) -> Self + '_ {
        move |source| ReproError::Read {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A file's write error, naming it.
    pub fn write(path: &Path) -> impl FnOnce(io::Error) -> Self + '_ {
        move |source| ReproError::Write {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A folder's creation error, naming it.
    pub fn create(path: &Path) -> impl FnOnce(io::Error) -> Self + '_ {
        move |source| ReproError::Create {
            path: path.to_path_buf(),
            source,
        }
    }

    /// The plotting library's error while drawing, as `"plot: {e}"`.
    pub fn plot(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        ReproError::Plot(Box::new(e))
    }

    /// The plotting library's error while drawing, as its own text.
    pub fn chart(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        ReproError::Chart(Box::new(e))
    }
}

macro_rules! wrap {
    ($($from:ty => $variant:ident),* $(,)?) => {
        $(impl From<$from> for ReproError {
            fn from(e: $from) -> Self {
                ReproError::$variant(e)
            }
        })*
    };
}

wrap! {
    ArrayError => Array,
    FontError => Font,
    SimError => Sim,
    HinfError => Hinf,
    BeamformerError => Beamformer,
    MuTipError => MuTip,
    PredictiveError => Predictive,
    CatchUpError => CatchUp,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error;

    #[test]
    fn lower_layers_keep_their_text_and_are_the_source() {
        let e = ReproError::from(HinfError::NoGamma);
        assert_eq!(
            e.to_string(),
            "no gamma below 1e8 passes the two-Riccati test"
        );
        assert!(e.source().unwrap().downcast_ref::<HinfError>().is_some());
        let s = ReproError::from(SimError::NewtonNotConverged);
        assert_eq!(
            s.to_string(),
            "implicit midpoint: Newton iteration did not converge"
        );
    }

    #[test]
    fn file_errors_name_the_file() {
        let e = ReproError::Read {
            path: PathBuf::from("/s/scene.toml"),
            source: io::Error::new(io::ErrorKind::NotFound, "gone"),
        };
        assert_eq!(e.to_string(), "cannot read /s/scene.toml: gone");
        let a = ReproError::from(ArrayError::Geometry {
            name: "spiral".into(),
        });
        assert_eq!(
            a.to_string(),
            "array: unknown geometry \"spiral\" (uniform or vernier)"
        );
    }
}
