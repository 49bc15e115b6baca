//! The bench's errors: [`WorldError`] for the simulated world's configuration (bench.toml),
//! [`BenchError`] for the runs (the processes, the lockstep, the simulated hardware).

use std::fmt;
use std::io;
use std::path::PathBuf;
use std::process::ExitStatus;

use rtcd::config::ConfigError;
use rtcd_hal::ipc::IpcError;
use rtcd_sim::SimError;

use crate::sensor_faults::MAX_KINDS;

/// A value of the world's configuration that is refused; the text names its key.
#[derive(Debug, Clone, PartialEq)]
pub enum WorldError {
    /// The conveyor cell's parameters (the model's text after `conveyor.`).
    Conveyor(SimError),
    /// A number outside its range, as the daemon's range check words it.
    Range(String),
    /// The SRMS integration steps per period.
    Substeps { substeps: u32 },
    /// A fault schedule's first start.
    FaultStart { key: String, start_s: f64 },
    /// A fault schedule's period.
    FaultEvery { key: String, every_s: f64 },
    /// A fault episode longer than the schedule's period.
    FaultDuration {
        key: String,
        duration_ms: f64,
        every_ms: f64,
    },
    /// More fault kinds listed than a schedule holds.
    TooManyKinds { listed: usize },
    /// A CPU of the placement that the machine does not have.
    NoSuchCpu {
        key: &'static str,
        cpu: usize,
        ncpu: usize,
    },
    /// The bench's CPUs include the daemon's.
    BenchOnDaemonCpu { cpu: usize },
}

impl fmt::Display for WorldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WorldError::Conveyor(e) => write!(f, "conveyor.{e}"),
            WorldError::Range(why) => f.write_str(why),
            WorldError::NoSuchCpu { key, cpu, ncpu } => {
                write!(f, "{key}: CPU {cpu} does not exist (this machine has {ncpu})")
            }
            WorldError::BenchOnDaemonCpu { cpu } => write!(
                f,
                "placement.bench_cpus: holds CPU {cpu}, the daemon's (placement.daemon_cpu)"
            ),
            WorldError::Substeps { substeps } => {
                write!(f, "srms.substeps: {substeps} is outside 1..=100")
            }
            WorldError::FaultStart { key, start_s } => {
                write!(f, "{key}.start_s: {start_s} is outside 0..=1e6")
            }
            WorldError::FaultEvery { key, every_s } => {
                write!(f, "{key}.every_s: {every_s} is outside 0.001..=1e6")
            }
            WorldError::FaultDuration {
                key,
                duration_ms,
                every_ms,
            } => write!(
                f,
                "{key}.duration_ms: {duration_ms} must be above 0 and at most every_s ({every_ms} ms)"
            ),
            WorldError::TooManyKinds { listed } => {
                write!(f, "{listed} kinds listed, at most {MAX_KINDS}")
            }
        }
    }
}

impl std::error::Error for WorldError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            WorldError::Conveyor(e) => Some(e),
            _ => None,
        }
    }
}

/// What stopped a bench run, in kind; `Display` gives the one-line text (an early exit adds the
/// process' last log lines below it).
#[derive(Debug)]
pub enum BenchError {
    World(WorldError),
    Config(ConfigError),
    /// A daemon task could not be built from its parameters.
    Task(rtcd::tasks::TaskError),
    /// A trace could not be written.
    Trace(rtcd::telemetry::TraceError),
    /// Signal handlers or the closing figures of a process.
    Process(rtcd::process::ProcessError),
    Ipc(IpcError),
    /// A simulated part's model refused its parameters (`part`: "srms", "sonar", "conveyor").
    Model {
        part: &'static str,
        source: SimError,
    },
    /// An operating system call whose error text stands alone.
    System(io::Error),
    /// A file or folder the message names by its path.
    Io {
        path: PathBuf,
        source: io::Error,
    },
    /// A JSON file that does not parse.
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    /// An intruder file that does not parse (the parser's message without its excerpt).
    Intruders {
        path: PathBuf,
        source: toml::de::Error,
    },
    /// A configuration table that cannot be written back as TOML.
    Toml(toml::ser::Error),
    /// A demo length outside (0, 86400] s.
    Seconds {
        seconds: f64,
    },
    /// No rtcd-bench binary beside the running one.
    NoBenchBinary,
    /// The running binary's own path.
    OwnBinary(io::Error),
    /// A process of the demo that did not start.
    Start {
        name: &'static str,
        exe: PathBuf,
        source: io::Error,
    },
    /// A process of the demo that exited before the end, with its log's last lines.
    EarlyExit {
        name: &'static str,
        status: ExitStatus,
        log_tail: String,
    },
    /// A dotted configuration key without a name.
    EmptyKey {
        key: String,
    },
    /// A dotted configuration key through a value that is not a table.
    NotATable {
        key: String,
        part: String,
    },
    /// cyclictest's output without a histogram.
    NoHistogram,
    /// cyclictest could not be started.
    StartCyclictest(io::Error),
    /// A simulated part's thread could not be started (`what`: "the sonar array").
    Thread {
        what: &'static str,
        source: io::Error,
    },
    /// A simulated part's thread that ended before it said it was ready.
    EndedDuringStartUp {
        what: &'static str,
    },
    /// The simulated array's frame against the wire's.
    FrameSize {
        renders: usize,
        holds: usize,
    },
    /// The lockstep's telemetry consumer was taken already.
    TelemetryTaken,
    /// The lockstep had no telemetry consumer.
    NoTelemetry,
    /// The trace writer's thread panicked.
    WriterPanicked,
    /// The demo's daemon started no run folder under its trace folder.
    NoRun {
        parent: PathBuf,
    },
}

impl fmt::Display for BenchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use BenchError as E;
        match self {
            E::World(e) => e.fmt(f),
            E::Config(e) => e.fmt(f),
            E::Task(e) => e.fmt(f),
            E::Trace(e) => e.fmt(f),
            E::Process(e) => e.fmt(f),
            E::Ipc(e) => e.fmt(f),
            E::Model { part, source } => write!(f, "{part}: {source}"),
            E::System(e) => e.fmt(f),
            E::Io { path, source } => write!(f, "{}: {source}", path.display()),
            E::Json { path, source } => write!(f, "{}: {source}", path.display()),
            E::Intruders { path, source } => {
                write!(f, "{}: {}", path.display(), source.message())
            }
            E::Toml(e) => e.fmt(f),
            E::Seconds { seconds } => {
                write!(f, "--seconds {seconds}: must be above 0 and at most 86400")
            }
            E::NoBenchBinary => f.write_str(
                "no rtcd-bench binary beside this one (cargo build --release -p rtcd-bench)",
            ),
            E::OwnBinary(e) => write!(f, "cannot find my own binary: {e}"),
            E::Start { name, exe, source } => {
                write!(f, "cannot start {name} ({}): {source}", exe.display())
            }
            E::EarlyExit {
                name,
                status,
                log_tail,
            } => write!(f, "{name} exited early ({status}):\n{log_tail}"),
            E::EmptyKey { key } => write!(f, "empty key {key:?}"),
            E::NotATable { key, part } => write!(f, "{key}: {part} is not a table"),
            E::NoHistogram => f.write_str("cyclictest printed no histogram"),
            E::StartCyclictest(e) => write!(f, "cannot start cyclictest: {e}"),
            E::Thread { what, source } => write!(f, "cannot start {what}: {source}"),
            E::EndedDuringStartUp { what } => write!(f, "{what} ended during start-up"),
            E::FrameSize { renders, holds } => write!(
                f,
                "sonar: the array renders {renders} samples, a frame holds {holds}"
            ),
            E::TelemetryTaken => f.write_str("the telemetry was taken already"),
            E::NoTelemetry => f.write_str("no telemetry"),
            E::WriterPanicked => f.write_str("the trace writer panicked"),
            E::NoRun { parent } => {
                write!(f, "{}: the daemon started no run there", parent.display())
            }
        }
    }
}

impl std::error::Error for BenchError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        use BenchError as E;
        match self {
            E::World(e) => Some(e),
            E::Config(e) => Some(e),
            E::Ipc(e) => Some(e),
            E::Trace(e) => Some(e),
            E::Task(e) => Some(e),
            E::Process(e) => Some(e),
            E::Model { source, .. } => Some(source),
            E::System(e)
            | E::OwnBinary(e)
            | E::StartCyclictest(e)
            | E::Io { source: e, .. }
            | E::Start { source: e, .. }
            | E::Thread { source: e, .. } => Some(e),
            E::Json { source, .. } => Some(source),
            E::Intruders { source, .. } => Some(source),
            E::Toml(e) => Some(e),
            _ => None,
        }
    }
}

impl From<WorldError> for BenchError {
    fn from(e: WorldError) -> Self {
        BenchError::World(e)
    }
}

impl From<ConfigError> for BenchError {
    fn from(e: ConfigError) -> Self {
        BenchError::Config(e)
    }
}

impl From<IpcError> for BenchError {
    fn from(e: IpcError) -> Self {
        BenchError::Ipc(e)
    }
}

impl From<io::Error> for BenchError {
    fn from(e: io::Error) -> Self {
        BenchError::System(e)
    }
}

impl From<toml::ser::Error> for BenchError {
    fn from(e: toml::ser::Error) -> Self {
        BenchError::Toml(e)
    }
}

impl BenchError {
    /// A file or folder's error, naming it.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(io::Error) -> Self {
        let path = path.into();
        move |source| BenchError::Io { path, source }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error;

    #[test]
    fn texts_are_one_line_and_name_the_cause() {
        assert_eq!(
            BenchError::Thread {
                what: "the SRMS arm",
                source: io::Error::new(io::ErrorKind::OutOfMemory, "no memory"),
            }
            .to_string(),
            "cannot start the SRMS arm: no memory"
        );
        assert_eq!(
            BenchError::EndedDuringStartUp {
                what: "the sonar array"
            }
            .to_string(),
            "the sonar array ended during start-up"
        );
        assert_eq!(
            WorldError::FaultDuration {
                key: "srms.faults".into(),
                duration_ms: 5000.0,
                every_ms: 2000.0,
            }
            .to_string(),
            "srms.faults.duration_ms: 5000 must be above 0 and at most every_s (2000 ms)"
        );
    }

    #[test]
    fn a_model_error_is_prefixed_with_its_part_and_is_the_source() {
        let e = BenchError::Model {
            part: "srms",
            source: SimError::MassMatrixNotPositiveDefinite,
        };
        assert_eq!(e.to_string(), "srms: mass matrix not positive definite");
        assert!(e.source().unwrap().downcast_ref::<SimError>().is_some());
        let w = BenchError::from(WorldError::Substeps { substeps: 0 });
        assert_eq!(w.to_string(), "srms.substeps: 0 is outside 1..=100");
    }
}
