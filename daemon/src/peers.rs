//! The peers' liveness, by iceoryx2's node registry and the kernel: a thread of its own finds
//! the watched peers' nodes (the actuators) and their process ids every [`DISCOVER_NS`], holds a
//! pidfd of each, and sleeps in poll(2) on them. A pidfd becomes readable the moment its process
//! has died: the plant whose actuator it was is told at once (through
//! [`Health::actuator_gone_ns`]), and the dead nodes' stale iceoryx2 resources are removed.
//! The plant then stops within a cycle or two instead of at the report timeout; a hung actuator
//! (alive but silent) is still caught by the timeout. Where pidfds are not available, the node
//! list itself is polled every [`FALLBACK_POLL_NS`] (iceoryx2 marks a node dead as soon as the
//! kernel releases its process's lock on the node's monitor). Not on any cycle path.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::ipc::{live_nodes, reap_dead_nodes};

use crate::scheduler::Health;

/// How often the node registry is read for new peers (a restarted actuator), ns.
pub const DISCOVER_NS: u64 = 100_000_000;

/// Without pidfds: how often the node registry is read for dead peers, ns (a listing costs
/// about 0.7 ms here, so this is a fallback, not the way).
pub const FALLBACK_POLL_NS: u64 = 10_000_000;

/// A watched peer: the node role (e.g. "actuator-conveyor") and the health of the plant whose
/// actuator it is.
pub type Watched = (&'static str, Arc<Health>);

/// Starts the watcher; it ends when `stop` is set (within [`DISCOVER_NS`]).
pub fn spawn(
    instance: String,
    stop: Arc<AtomicBool>,
    watched: Vec<Watched>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("rtcd-peers".into())
        .spawn(move || run(&instance, &stop, &watched))
}

/// A process handle that becomes readable when the process exits.
fn pidfd_open(pid: i32) -> std::io::Result<OwnedFd> {
    // SAFETY: pidfd_open(2) takes a pid and flags and returns a new descriptor or -1.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
    if fd < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: fd is a fresh descriptor this process owns.
    Ok(unsafe { OwnedFd::from_raw_fd(fd as i32) })
}

/// One watched peer's process, once found.
struct Tracked {
    pid: i32,
    fd: Option<OwnedFd>,
}

fn run(instance: &str, stop: &AtomicBool, watched: &[Watched]) {
    let mut tracked: Vec<Option<Tracked>> = watched.iter().map(|_| None).collect();
    let mut pidfds_work = true;
    let mut failing = false;
    while !stop.load(Ordering::Relaxed) {
        // Who is there now (and who died without our noticing: an unwatched peer).
        match live_nodes(instance) {
            Ok(nodes) => {
                failing = false;
                for (i, (role, _)) in watched.iter().enumerate() {
                    let pid = nodes.iter().find(|(r, _)| r == role).map(|(_, p)| *p);
                    match (pid, tracked[i].as_ref()) {
                        (Some(p), Some(t)) if t.pid == p => {}
                        (Some(p), _) => {
                            let fd = if pidfds_work {
                                pidfd_open(p)
                                    .map_err(|e| {
                                        pidfds_work = false;
                                        tracing::warn!("peer watch: pidfd_open: {e}; polling the node list every {} ms instead", FALLBACK_POLL_NS / 1_000_000);
                                    })
                                    .ok()
                            } else {
                                None
                            };
                            tracked[i] = Some(Tracked { pid: p, fd });
                        }
                        (None, _) => {}
                    }
                }
            }
            Err(e) if !failing => {
                failing = true;
                tracing::warn!("peer watch: {e} (the report timeout still applies)");
            }
            Err(_) => {}
        }
        reap(instance, watched, &mut tracked);
        let until = monotonic_ns() + DISCOVER_NS;
        while !stop.load(Ordering::Relaxed) && monotonic_ns() < until {
            if pidfds_work {
                if wait_exits(&mut tracked, 50) {
                    reap(instance, watched, &mut tracked);
                }
            } else {
                std::thread::sleep(Duration::from_nanos(FALLBACK_POLL_NS));
                reap(instance, watched, &mut tracked);
            }
        }
    }
}

/// Sleeps up to `timeout_ms` in poll(2) on the tracked pidfds; true if a process exited.
fn wait_exits(tracked: &mut [Option<Tracked>], timeout_ms: i32) -> bool {
    let mut fds: Vec<libc::pollfd> = tracked
        .iter()
        .flatten()
        .filter_map(|t| t.fd.as_ref())
        .map(|fd| libc::pollfd {
            fd: fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    if fds.is_empty() {
        std::thread::sleep(Duration::from_millis(timeout_ms as u64));
        return false;
    }
    // SAFETY: fds is a valid array of fds.len() pollfd structures for the call's duration.
    let n = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, timeout_ms) };
    n > 0 && fds.iter().any(|p| p.revents != 0)
}

/// Tells the plants whose actuator died, then removes the dead nodes' resources.
fn reap(instance: &str, watched: &[Watched], tracked: &mut [Option<Tracked>]) {
    let result = reap_dead_nodes(instance, |role| {
        let now = monotonic_ns();
        match watched.iter().position(|(r, _)| *r == role) {
            Some(i) => {
                watched[i].1.actuator_gone_ns.store(now, Ordering::Relaxed);
                tracked[i] = None;
                tracing::warn!(
                    "{role}: its process died; its iceoryx2 resources are cleaned, the plant is in SafeStop until it is back"
                );
            }
            None => tracing::info!("{role}: its process died; its iceoryx2 resources are cleaned"),
        }
    });
    if let Err(e) = result {
        tracing::debug!("peer watch: {e}");
    }
}
