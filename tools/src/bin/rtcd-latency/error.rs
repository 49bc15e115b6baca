//! rtcd-latency's error: what stops a measurement, in kind, with the data its message names.
//! `Display` gives the one-line text after the command's prefix ("rtcd-latency: ",
//! "rtcd-latency loop: ", "rtcd-latency: ipc: ", "rtcd-latency ipc-peer: "); `exit_code` the
//! process' exit status.

use std::fmt;
use std::io;
use std::process::ExitStatus;
use std::time::Duration;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use rtcd::process::{EXIT_SOFTWARE, EXIT_UNAVAILABLE, EXIT_USAGE};
use rtcd_hal::device::PortError;
use rtcd_hal::ipc::IpcError;
use rtcd_hal::services::InstanceNameError;

use crate::ipc::payload::{PROBE_MIN_BYTES, SIZES};

/// What stopped a command of rtcd-latency.
#[derive(Debug)]
pub enum LatencyError {
    // wakeup
    /// An interval or a duration of zero.
    ZeroIntervalOrDuration,
    /// --vs-cyclictest without cyclictest on the PATH.
    NoCyclictest,
    /// cyclictest could not be run beside the measurement, or printed nothing to read.
    Baseline(rtcd_bench::error::BenchError),
    /// The measurement's thread could not be started or ended without its figures.
    WakeupThread(rtcd_bench::error::BenchError),

    // loop
    /// The daemon's instance name is refused.
    Instance(InstanceNameError),
    /// No live daemon node of the instance.
    NoDaemon {
        instance: String,
    },
    /// The daemon's services could not be listed or subscribed to.
    Attach(IpcError),
    /// A receive from the daemon's services failed.
    ReadServices(PortError),
    /// The daemon published no command within the wait.
    NoCommands {
        instance: String,
        wait_s: f64,
    },

    // ipc: the arguments
    /// A --sizes item that is not a number.
    SizeNotANumber {
        item: String,
    },
    /// A size below a header and the echo field.
    SizeTooSmall {
        bytes: usize,
    },
    /// A size without a compiled-in type.
    SizeNotCompiledIn {
        bytes: usize,
    },
    /// A name that is not one of `names` (`flag`: "--mode", "--transport").
    UnknownName {
        flag: &'static str,
        item: String,
        names: &'static str,
    },
    /// A --cpus value that is not two items.
    CpusNotTwo {
        given: String,
    },
    /// A --cpus item that is not a number.
    CpuNotANumber {
        item: String,
    },
    /// A CPU beyond the machine's.
    CpuOutOfRange {
        cpu: usize,
        ncpu: usize,
    },
    /// Busy-polling with both processes on one CPU.
    PollNeedsTwoCpus,
    /// --samples 0.
    NoSamples,
    /// --rounds 0, or more rounds than samples.
    Rounds {
        rounds: u64,
        samples: u64,
    },
    /// A negative or non-finite --rate-hz.
    Rate {
        rate_hz: f64,
    },
    /// A priority beyond SCHED_FIFO's range.
    Priority {
        priority: u8,
    },

    // ipc: the measurement
    /// The measuring thread did not start or panicked.
    MeasuringThread,
    /// One (transport, size, mode) run failed.
    Run {
        transport: &'static str,
        bytes: usize,
        mode: &'static str,
        source: Box<LatencyError>,
    },
    /// A size that no compiled-in type has.
    UnsupportedSize {
        bytes: usize,
    },
    /// The peer's first line was not `ready`.
    NotReady {
        said: String,
    },
    /// Echoes that timed out, in a row.
    NoEcho {
        in_a_row: u32,
        timeout_s: u64,
    },
    /// An echo naming a ping not sent yet.
    FutureEcho {
        echo_of: u64,
        newest: u64,
    },

    // ipc: the peer process, seen from the measuring side
    /// The running executable's own path, which the peer runs.
    OwnExecutable(io::Error),
    /// The peer process did not start.
    StartPeer(io::Error),
    /// The peer process was started without its pipes.
    PeerPipes,
    /// No line from the peer within the timeout.
    PeerSilent {
        timeout: Duration,
    },
    /// The peer's output could not be read.
    PeerOutput(io::Error),
    /// The peer process has exited.
    PeerExited(ExitStatus),
    /// The peer closed its output and was not seen to exit.
    PeerClosedOutput,
    /// The peer's final report is not its JSON.
    PeerReport {
        line: String,
        source: serde_json::Error,
    },

    // ipc-peer
    /// A --transport the peer does not know.
    UnknownTransport {
        name: String,
    },
    /// A --mode the peer does not know.
    UnknownMode {
        name: String,
    },
    /// The uds transport without its descriptor.
    NoFd,
    /// No ping within the idle timeout.
    NoPing {
        idle_s: u64,
        received: u64,
        total: u64,
    },
    /// The peer's report could not be written as JSON.
    ReportJson(serde_json::Error),

    // bridge
    /// --transport zenoh without --listen.
    ZenohNeedsListen,
    /// No echo within --wait on a transport.
    EchoSilent {
        transport: &'static str,
        wait_s: f64,
    },
    /// A Zenoh session, publisher or subscriber.
    Zenoh(rtcd_bridge::error::BridgeError),
    /// The stop signal's handler could not be installed.
    Signal(String),

    // ipc: the transports
    /// rtcd's node or ports of a run.
    Open(IpcError),
    /// rtcd's port failed (`op`: "send", "receive", "wait").
    RtcdPort {
        op: &'static str,
        source: PortError,
    },
    BareNode(NodeCreationFailure),
    BareServiceName {
        name: String,
        source: ServiceNameError,
    },
    BareService {
        name: String,
        source: PublishSubscribeOpenOrCreateError,
    },
    BarePublisher {
        name: String,
        source: PublisherCreateError,
    },
    BareSubscriber {
        name: String,
        source: SubscriberCreateError,
    },
    BareEventService {
        name: String,
        source: EventOpenOrCreateError,
    },
    BareNotifier {
        name: String,
        source: NotifierCreateError,
    },
    BareListener {
        name: String,
        source: ListenerCreateError,
    },
    BareReceive(ReceiveError),
    BareLoan(LoanError),
    BareSend(SendError),
    BareNotify(NotifierNotifyError),
    BareWait(ListenerWaitError),
    /// socketpair(2) failed.
    SocketPair(io::Error),
    /// The receive timeout could not be set on the socket.
    UdsTimeout(io::Error),
    /// The other end closed the socket.
    UdsClosed,
    UdsRecv(io::Error),
    UdsSend(io::Error),
    /// A message cut short at the deadline.
    UdsStalled {
        got: usize,
        total: usize,
    },
}

impl fmt::Display for LatencyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use LatencyError as E;
        match self {
            E::ZeroIntervalOrDuration => {
                f.write_str("--interval and --duration must be at least 1")
            }
            E::NoCyclictest => f.write_str(
                "--vs-cyclictest: cyclictest is not installed (apt-get install rt-tests)",
            ),
            E::Baseline(e) => write!(f, "cyclictest beside the measurement: {e}"),
            E::WakeupThread(e) => e.fmt(f),

            E::Instance(e) => e.fmt(f),
            E::NoDaemon { instance } => write!(
                f,
                "no running rtcd daemon of instance '{instance}' (start it, or name its instance with --instance)"
            ),
            E::Attach(e) | E::Open(e) => e.fmt(f),
            E::ReadServices(e) => write!(f, "reading the daemon's services failed: {e:?}"),
            E::NoCommands { instance, wait_s } => write!(
                f,
                "the daemon of instance '{instance}' published no command in {wait_s} s: no plant is running (are rtcd-plant and rtcd-actuator up?)"
            ),

            E::SizeNotANumber { item } => {
                write!(f, "--sizes: '{item}' is not a number of bytes")
            }
            E::SizeTooSmall { bytes } => write!(
                f,
                "--sizes: {bytes} B is below the {PROBE_MIN_BYTES} B every message needs (16 B header, 8 B echo sequence)"
            ),
            E::SizeNotCompiledIn { bytes } => {
                write!(
                    f,
                    "--sizes: {bytes} B is not compiled in (rtcd's ports are typed); one of "
                )?;
                for (i, s) in SIZES.iter().enumerate() {
                    if i > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "{}", s.bytes)?;
                }
                Ok(())
            }
            E::UnknownName { flag, item, names } => {
                write!(f, "{flag}: unknown '{item}' ({names})")
            }
            E::CpusNotTwo { given } => {
                write!(f, "--cpus: expected two CPUs A,B, got '{given}'")
            }
            E::CpuNotANumber { item } => write!(f, "--cpus: '{item}' is not a CPU number"),
            E::CpuOutOfRange { cpu, ncpu } => write!(
                f,
                "--cpus: CPU {cpu} is out of range (this machine has CPUs 0-{})",
                ncpu - 1
            ),
            E::PollNeedsTwoCpus => f.write_str(
                "busy-polling needs the two processes on two different CPUs (--cpus A,B), or use --mode event",
            ),
            E::NoSamples => f.write_str("--samples must be at least 1"),
            E::Rounds { rounds, samples } => write!(
                f,
                "--rounds {rounds}: must be at least 1 and at most --samples ({samples})"
            ),
            E::Rate { rate_hz } => {
                write!(f, "--rate-hz: {rate_hz} is not a rate (0 for back to back)")
            }
            E::Priority { priority } => write!(
                f,
                "--priority: {priority} is beyond SCHED_FIFO's 1-99 (0: none)"
            ),

            E::ZenohNeedsListen => f.write_str(
                "--transport zenoh needs --listen, the endpoint the echo on the other host connects to",
            ),
            E::EchoSilent { transport, wait_s } => write!(
                f,
                "{transport}: no echo within {wait_s} s (is rtcd-latency bridge-echo running there, and for bridged both hosts' rtcd-bridge with the instance's conveyor commands and reports routed?)"
            ),
            E::Zenoh(e) => e.fmt(f),
            E::Signal(e) => f.write_str(e),

            E::MeasuringThread => f.write_str("the measuring thread failed"),
            E::Run {
                transport,
                bytes,
                mode,
                source,
            } => write!(f, "{transport} {bytes} B {mode}: {source}"),
            E::UnsupportedSize { bytes } => write!(f, "unsupported size {bytes} B"),
            E::NotReady { said } => write!(f, "the peer said '{said}' instead of 'ready'"),
            E::NoEcho {
                in_a_row,
                timeout_s,
            } => write!(f, "no echo for {in_a_row} pings in a row ({timeout_s} s each)"),
            E::FutureEcho { echo_of, newest } => write!(
                f,
                "an echo of ping {echo_of} came while ping {newest} was the newest"
            ),

            E::OwnExecutable(e) => write!(f, "cannot find my own executable: {e}"),
            E::StartPeer(e) => write!(f, "cannot start the peer process: {e}"),
            E::PeerPipes => f.write_str("the peer process has no pipes"),
            E::PeerSilent { timeout } => write!(
                f,
                "the peer process did not answer within {:.1} s",
                timeout.as_secs_f64()
            ),
            E::PeerOutput(e) => write!(f, "reading the peer's output: {e}"),
            E::PeerExited(status) => write!(f, "the peer process exited ({status})"),
            E::PeerClosedOutput => f.write_str("the peer process closed its output"),
            E::PeerReport { line, source } => {
                write!(f, "the peer's report '{line}' does not parse: {source}")
            }

            E::UnknownTransport { name } => write!(f, "unknown transport '{name}'"),
            E::UnknownMode { name } => write!(f, "unknown mode '{name}'"),
            E::NoFd => f.write_str("the uds transport needs --fd"),
            E::NoPing {
                idle_s,
                received,
                total,
            } => write!(f, "no ping for {idle_s} s after {received} of {total}"),
            E::ReportJson(e) => e.fmt(f),

            E::RtcdPort { op, source } => write!(f, "rtcd {op}: {source}"),
            E::BareNode(e) => write!(f, "cannot create an iceoryx2 node: {e:?}"),
            E::BareServiceName { name, source } => {
                write!(f, "invalid service name '{name}': {source:?}")
            }
            E::BareService { name, source } => {
                write!(f, "cannot open service '{name}': {source:?}")
            }
            E::BarePublisher { name, source } => {
                write!(f, "cannot publish on '{name}': {source:?}")
            }
            E::BareSubscriber { name, source } => {
                write!(f, "cannot subscribe to '{name}': {source:?}")
            }
            E::BareEventService { name, source } => {
                write!(f, "cannot open event service '{name}': {source:?}")
            }
            E::BareNotifier { name, source } => {
                write!(f, "cannot notify on '{name}': {source:?}")
            }
            E::BareListener { name, source } => {
                write!(f, "cannot listen on '{name}': {source:?}")
            }
            E::BareReceive(e) => write!(f, "bare receive: {e:?}"),
            E::BareLoan(e) => write!(f, "bare loan: {e:?}"),
            E::BareSend(e) => write!(f, "bare send: {e:?}"),
            E::BareNotify(e) => write!(f, "bare notify: {e:?}"),
            E::BareWait(e) => write!(f, "bare wait: {e:?}"),
            E::SocketPair(e) => write!(f, "socketpair: {e}"),
            E::UdsTimeout(e) => write!(f, "uds: SO_RCVTIMEO: {e}"),
            E::UdsClosed => f.write_str("uds: the other process closed the socket"),
            E::UdsRecv(e) => write!(f, "uds recv: {e}"),
            E::UdsSend(e) => write!(f, "uds send: {e}"),
            E::UdsStalled { got, total } => write!(
                f,
                "uds: the other process stalled after {got} of {total} bytes"
            ),
        }
    }
}

impl std::error::Error for LatencyError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        use LatencyError as E;
        match self {
            E::OwnExecutable(e)
            | E::StartPeer(e)
            | E::PeerOutput(e)
            | E::SocketPair(e)
            | E::UdsTimeout(e)
            | E::UdsRecv(e)
            | E::UdsSend(e) => Some(e),
            E::Instance(e) => Some(e),
            E::Baseline(e) | E::WakeupThread(e) => Some(e),
            E::Attach(e) | E::Open(e) => Some(e),
            E::ReadServices(e) | E::RtcdPort { source: e, .. } => Some(e),
            E::Run { source, .. } => Some(source.as_ref()),
            E::PeerReport { source: e, .. } | E::ReportJson(e) => Some(e),
            E::BareNode(e) => Some(e),
            E::BareServiceName { source, .. } => Some(source),
            E::BareService { source, .. } => Some(source),
            E::BarePublisher { source, .. } => Some(source),
            E::BareSubscriber { source, .. } => Some(source),
            E::BareEventService { source, .. } => Some(source),
            E::BareNotifier { source, .. } => Some(source),
            E::BareListener { source, .. } => Some(source),
            E::BareReceive(e) => Some(e),
            E::BareLoan(e) => Some(e),
            E::BareSend(e) => Some(e),
            E::BareNotify(e) => Some(e),
            E::BareWait(e) => Some(e),
            _ => None,
        }
    }
}

impl LatencyError {
    /// The exit status: a refused argument is a usage error, a missing daemon, plant or
    /// cyclictest an unavailable service, cyclictest's unwritable output a file that cannot be
    /// created; a failed IPC measurement, and every error of the peer process, a software error.
    pub fn exit_code(&self) -> i32 {
        use LatencyError as E;
        match self {
            E::ZeroIntervalOrDuration
            | E::Instance(_)
            | E::SizeNotANumber { .. }
            | E::SizeTooSmall { .. }
            | E::SizeNotCompiledIn { .. }
            | E::UnknownName { .. }
            | E::CpusNotTwo { .. }
            | E::CpuNotANumber { .. }
            | E::CpuOutOfRange { .. }
            | E::PollNeedsTwoCpus
            | E::NoSamples
            | E::Rounds { .. }
            | E::Rate { .. }
            | E::Priority { .. }
            | E::ZenohNeedsListen => EXIT_USAGE,
            E::NoCyclictest
            | E::Baseline(_)
            | E::NoDaemon { .. }
            | E::Attach(_)
            | E::ReadServices(_)
            | E::NoCommands { .. }
            | E::EchoSilent { .. }
            | E::Zenoh(_) => EXIT_UNAVAILABLE,
            _ => EXIT_SOFTWARE,
        }
    }
}

impl From<InstanceNameError> for LatencyError {
    fn from(e: InstanceNameError) -> Self {
        LatencyError::Instance(e)
    }
}

impl From<IpcError> for LatencyError {
    /// rtcd's IPC errors inside a measurement's own links; the loop's attach maps to
    /// [`LatencyError::Attach`] by name.
    fn from(e: IpcError) -> Self {
        LatencyError::Open(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error;

    #[test]
    fn texts_are_the_lines_rtcd_latency_prints() {
        let e = LatencyError::Run {
            transport: "uds",
            bytes: 64,
            mode: "event",
            source: Box::new(LatencyError::UdsStalled { got: 16, total: 64 }),
        };
        assert_eq!(
            e.to_string(),
            "uds 64 B event: uds: the other process stalled after 16 of 64 bytes"
        );
        assert!(e
            .source()
            .and_then(|s| s.downcast_ref::<LatencyError>())
            .is_some());
        assert_eq!(
            LatencyError::CpuOutOfRange { cpu: 4, ncpu: 2 }.to_string(),
            "--cpus: CPU 4 is out of range (this machine has CPUs 0-1)"
        );
        let s = LatencyError::SizeNotCompiledIn { bytes: 100 }.to_string();
        assert!(
            s.starts_with(
                "--sizes: 100 B is not compiled in (rtcd's ports are typed); one of 64, 128, 256,"
            ) && s.ends_with(", 524288, 1048576"),
            "{s}"
        );
    }

    #[test]
    fn each_cause_keeps_its_exit_code() {
        let io = || io::Error::new(io::ErrorKind::NotFound, "absent");
        assert_eq!(LatencyError::NoSamples.exit_code(), 64);
        assert_eq!(
            LatencyError::Baseline(rtcd_bench::error::BenchError::StartCyclictest(io()))
                .exit_code(),
            69
        );
        assert_eq!(
            LatencyError::NoCommands {
                instance: "main".into(),
                wait_s: 2.0
            }
            .exit_code(),
            69
        );
        assert_eq!(LatencyError::StartPeer(io()).exit_code(), 70);
        assert_eq!(LatencyError::MeasuringThread.exit_code(), 70);
        // The same IPC error is unavailable when attaching to a daemon, a software error in
        // a measurement's own links.
        let ipc = || IpcError::List("no registry".into());
        assert_eq!(LatencyError::Attach(ipc()).exit_code(), 69);
        assert_eq!(LatencyError::from(ipc()).exit_code(), 70);
    }
}
