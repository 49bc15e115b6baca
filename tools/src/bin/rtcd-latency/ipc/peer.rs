//! The echo side, a second process: `rtcd-latency ipc-peer` (hidden), started by `ipc` through
//! std::env::current_exe(), and the guard the measuring side holds it by.
//!
//! Protocol on the peer's stdout: a line `ready` once its ports exist, then one JSON line of
//! [`PeerStats`] after it echoed every ping; it then waits for its stdin to close, so that its
//! last echo is never torn down before the measuring side has read it. It dies with its parent
//! (PR_SET_PDEATHSIG) and gives up after [`PEER_IDLE_TIMEOUT`] without a ping.

use std::io::Read;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::process::{Child, ChildStdin, ChildStdout, Command, ExitCode, Stdio};
use std::time::Duration;

use clap::Args;
use rtcd::rt::setup::{lock_memory, RtReport};
use rtcd_hal::clock::monotonic_ns;
use serde::{Deserialize, Serialize};

use super::link::{BareLink, Link, Mode, RtcdLink, Transport, UdsLink};
use super::payload::{with_payload, Payload};
use super::setup_thread;
use crate::error::LatencyError;

/// How long the peer waits for a ping before it gives up.
pub const PEER_IDLE_TIMEOUT: Duration = Duration::from_secs(5);

#[derive(Args, Debug)]
pub struct PeerArgs {
    /// The transport to echo on: rtcd, bare or uds.
    #[arg(long)]
    transport: String,
    /// The message size, bytes (one of the sizes compiled in).
    #[arg(long)]
    size: usize,
    /// poll or event.
    #[arg(long)]
    mode: String,
    /// Names this run's services.
    #[arg(long)]
    tag: String,
    /// The CPU to pin to.
    #[arg(long)]
    cpu: Option<usize>,
    /// SCHED_FIFO priority (0: none).
    #[arg(long)]
    priority: u8,
    /// Pings to echo.
    #[arg(long)]
    total: u64,
    /// The socket descriptor inherited for the uds transport.
    #[arg(long)]
    fd: Option<i32>,
}

/// What the peer reports at the end.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct PeerStats {
    pub received: u64,
    /// Pings missing from the sequence numbers the peer received.
    pub ping_gaps: u64,
    /// Real-time settings that did not take effect in the peer.
    pub rt_failures: Vec<String>,
}

pub fn run(a: PeerArgs) -> ExitCode {
    // SAFETY: prctl(PR_SET_PDEATHSIG) has no memory-safety preconditions.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    match peer(&a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rtcd-latency ipc-peer: {e}");
            rtcd::cli::exit_code(e.exit_code())
        }
    }
}

fn peer(a: &PeerArgs) -> Result<(), LatencyError> {
    let transport =
        Transport::parse(&a.transport).ok_or_else(|| LatencyError::UnknownTransport {
            name: a.transport.clone(),
        })?;
    let mode = Mode::parse(&a.mode).ok_or_else(|| LatencyError::UnknownMode {
        name: a.mode.clone(),
    })?;
    let mut rt = RtReport::default();
    lock_memory(&mut rt);
    setup_thread(a.priority, a.cpu, &mut rt);
    let rt_failures = rt
        .outcomes
        .iter()
        .filter_map(|o| o.failure.as_ref().map(|f| format!("{}: {f}", o.what)))
        .collect();
    let mut stats = with_payload!(
        a.size,
        Err(LatencyError::UnsupportedSize { bytes: a.size }),
        echo_typed(a, transport, mode)
    )?;
    stats.rt_failures = rt_failures;
    println!(
        "{}",
        serde_json::to_string(&stats).map_err(LatencyError::ReportJson)?
    );
    // Hold the ports until the measuring side is done with the last echo.
    let mut sink = [0u8; 64];
    while matches!(std::io::stdin().read(&mut sink), Ok(n) if n > 0) {}
    Ok(())
}

fn echo_typed<T: Payload>(
    a: &PeerArgs,
    transport: Transport,
    mode: Mode,
) -> Result<PeerStats, LatencyError> {
    match transport {
        Transport::Rtcd => echo(RtcdLink::<T>::open(&a.tag, false, mode)?, a.total),
        Transport::Bare => echo(BareLink::<T>::open(&a.tag, false, mode)?, a.total),
        Transport::Uds => {
            let fd = a.fd.ok_or(LatencyError::NoFd)?;
            // SAFETY: the measuring side passed this descriptor to us for our sole use.
            let fd = unsafe { OwnedFd::from_raw_fd(fd) };
            echo(
                UdsLink::new(fd, T::BYTES, mode, PEER_IDLE_TIMEOUT)?,
                a.total,
            )
        }
    }
}

fn echo(mut link: impl Link, total: u64) -> Result<PeerStats, LatencyError> {
    println!("ready");
    let mut received = 0;
    while received < total {
        match link.recv(monotonic_ns() + PEER_IDLE_TIMEOUT.as_nanos() as u64)? {
            Some(m) => {
                received += 1;
                link.send(m.seq)?;
            }
            None => {
                return Err(LatencyError::NoPing {
                    idle_s: PEER_IDLE_TIMEOUT.as_secs(),
                    received,
                    total,
                })
            }
        }
    }
    Ok(PeerStats {
        received,
        ping_gaps: link.gaps(),
        rt_failures: Vec::new(),
    })
}

/// The measuring side's hold on a peer: killed and reaped when dropped, on every path.
pub struct Peer {
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: ChildStdout,
    buf: Vec<u8>,
}

impl Peer {
    /// Starts `current_exe ipc-peer args`; `fd` is handed down (close-on-exec cleared in the
    /// child only).
    pub fn spawn(args: &[String], fd: Option<&OwnedFd>) -> Result<Self, LatencyError> {
        let exe = std::env::current_exe().map_err(LatencyError::OwnExecutable)?;
        let mut cmd = Command::new(exe);
        cmd.arg("ipc-peer")
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        if let Some(fd) = fd {
            let raw = fd.as_raw_fd();
            cmd.arg("--fd").arg(raw.to_string());
            use std::os::unix::process::CommandExt;
            // SAFETY: fcntl is async-signal-safe; it runs in the forked child before exec.
            unsafe {
                cmd.pre_exec(move || {
                    if libc::fcntl(raw, libc::F_SETFD, 0) == 0 {
                        Ok(())
                    } else {
                        Err(std::io::Error::last_os_error())
                    }
                });
            }
        }
        let mut child = cmd.spawn().map_err(LatencyError::StartPeer)?;
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(LatencyError::PeerPipes);
        };
        Ok(Self {
            child,
            stdin: Some(stdin),
            stdout,
            buf: Vec::new(),
        })
    }

    /// The next line the peer prints, within `timeout`.
    pub fn line(&mut self, timeout: Duration) -> Result<String, LatencyError> {
        let deadline = monotonic_ns() + timeout.as_nanos() as u64;
        loop {
            if let Some(i) = self.buf.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = self.buf.drain(..=i).collect();
                return Ok(String::from_utf8_lossy(&line).trim().to_string());
            }
            let now = monotonic_ns();
            if now >= deadline {
                return Err(LatencyError::PeerSilent { timeout });
            }
            let mut pfd = libc::pollfd {
                fd: self.stdout.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            let ms = ((deadline - now) / 1_000_000).max(1) as libc::c_int;
            // SAFETY: pfd is one valid pollfd.
            let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
            if rc <= 0 {
                continue;
            }
            let mut chunk = [0u8; 4096];
            match self.stdout.read(&mut chunk) {
                Ok(0) => return Err(self.exited()),
                Ok(n) => self.buf.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(LatencyError::PeerOutput(e)),
            }
        }
    }

    /// Err if the peer has exited.
    pub fn check_alive(&mut self) -> Result<(), LatencyError> {
        match self.child.try_wait() {
            Ok(None) => Ok(()),
            _ => Err(self.exited()),
        }
    }

    fn exited(&mut self) -> LatencyError {
        // Give it a moment to be reaped so that its status can be told.
        for _ in 0..50 {
            if let Ok(Some(st)) = self.child.try_wait() {
                return LatencyError::PeerExited(st);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        LatencyError::PeerClosedOutput
    }

    /// Reads the peer's final report, lets it go, and reaps it.
    pub fn finish(mut self, timeout: Duration) -> Result<PeerStats, LatencyError> {
        let line = self.line(timeout)?;
        let stats: PeerStats = match serde_json::from_str(&line) {
            Ok(s) => s,
            Err(source) => return Err(LatencyError::PeerReport { line, source }),
        };
        self.stdin = None;
        let deadline = monotonic_ns() + timeout.as_nanos() as u64;
        while monotonic_ns() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return Ok(stats);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        // Drop kills it; the measurement is complete anyway.
        Ok(stats)
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.stdin = None;
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}
