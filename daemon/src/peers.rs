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
use rtcd_hal::ipc::{instance_nodes, reap_dead_nodes};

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
        // Who is there now, and whether anything of the instance died unseen (an unwatched
        // peer, or a watched one before its pidfd was held).
        match instance_nodes(instance) {
            Ok((alive, dead)) => {
                failing = false;
                for (i, (role, _)) in watched.iter().enumerate() {
                    let pid = alive.iter().find(|(r, _)| r == role).map(|(_, p)| *p);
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
                        // Not alive: dead (the reap tells its plant) or already cleaned away.
                        (None, _) if dead == 0 => tracked[i] = None,
                        (None, _) => {}
                    }
                }
                if dead > 0 {
                    reap(instance, watched, &mut tracked);
                }
            }
            Err(e) if !failing => {
                failing = true;
                tracing::warn!("peer watch: {e} (the report timeout still applies)");
            }
            Err(_) => {}
        }
        let until = monotonic_ns() + DISCOVER_NS;
        while !stop.load(Ordering::Relaxed) && monotonic_ns() < until {
            if pidfds_work {
                let exited = wait_exits(&tracked, 50);
                for &i in &exited {
                    tell_gone(watched, i);
                    tracked[i] = None;
                }
                if !exited.is_empty() {
                    reap(instance, watched, &mut tracked);
                }
            } else {
                std::thread::sleep(Duration::from_nanos(FALLBACK_POLL_NS));
                reap(instance, watched, &mut tracked);
            }
        }
    }
}

/// Sleeps up to `timeout_ms` in poll(2) on the tracked pidfds; returns the indices (into
/// `tracked`) of the processes that exited. A pidfd is readable once its process has ended.
fn wait_exits(tracked: &[Option<Tracked>], timeout_ms: i32) -> Vec<usize> {
    let (index, mut fds): (Vec<usize>, Vec<libc::pollfd>) = tracked
        .iter()
        .enumerate()
        .filter_map(|(i, t)| t.as_ref()?.fd.as_ref().map(|fd| (i, fd)))
        .map(|(i, fd)| {
            (
                i,
                libc::pollfd {
                    fd: fd.as_raw_fd(),
                    events: libc::POLLIN,
                    revents: 0,
                },
            )
        })
        .unzip();
    if fds.is_empty() {
        std::thread::sleep(Duration::from_millis(timeout_ms as u64));
        return Vec::new();
    }
    // SAFETY: fds is a valid array of fds.len() pollfd structures for the call's duration.
    let n = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, timeout_ms) };
    if n <= 0 {
        return Vec::new();
    }
    index
        .into_iter()
        .zip(&fds)
        .filter(|(_, p)| p.revents != 0)
        .map(|(i, _)| i)
        .collect()
}

/// Tells the plant of `watched[i]` its actuator's process is gone.
fn tell_gone(watched: &[Watched], i: usize) {
    let (role, health) = &watched[i];
    health
        .actuator_gone_ns
        .store(monotonic_ns(), Ordering::Relaxed);
    tracing::warn!(
        "{role}: its process died; its iceoryx2 resources are cleaned, the plant is in SafeStop until it is back"
    );
}

/// Removes the dead nodes' resources; tells the plants whose actuator died unseen by a pidfd.
fn reap(instance: &str, watched: &[Watched], tracked: &mut [Option<Tracked>]) {
    let result = reap_dead_nodes(instance, |role| {
        match watched.iter().position(|(r, _)| *r == role) {
            Some(i) if tracked[i].is_some() => {
                tell_gone(watched, i);
                tracked[i] = None;
            }
            // Its pidfd told already.
            Some(_) => tracing::debug!("{role}: its iceoryx2 resources are cleaned"),
            None => tracing::info!("{role}: its process died; its iceoryx2 resources are cleaned"),
        }
    });
    if let Err(e) = result {
        tracing::debug!("peer watch: {e}");
    }
}
