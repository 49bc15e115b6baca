//! What a running daemon says of itself, for `rtcd status`: its plants' states, last SafeStop
//! causes, overruns, command counts and uptime. The supervising thread writes it once a second
//! to `<telemetry.trace_dir>/<instance>.status.json` (written aside, then renamed, so a reader
//! never sees half a file); it is readable by any user, unlike the daemon's shared memory, so
//! an operator needs no access to the channels to see how the daemon is doing.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::lifecycle::StopCause;
use crate::safety::Fault;
use crate::scheduler::Health;

/// A status older than this, or of a process that is gone, is not a running daemon's.
pub const STALE_AFTER: Duration = Duration::from_secs(5);

/// Where the daemon of `instance` writes its status.
pub fn path(trace_dir: &Path, instance: &str) -> PathBuf {
    trace_dir.join(format!("{instance}.status.json"))
}

/// One plant's part of the status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantStatus {
    pub plant: String,
    pub state: String,
    pub cycles: u64,
    pub overruns: u64,
    pub safe_stops: u64,
    /// The cause of the last SafeStop the plant went to on its own, if any.
    pub last_stop_cause: Option<String>,
    pub commands_sent: u64,
    pub commands_received: u64,
}

impl PlantStatus {
    pub fn of(plant: &str, h: &Health) -> Self {
        let cause = match StopCause::from_u8(h.last_stop_cause.load(Ordering::Relaxed)) {
            StopCause::None => None,
            StopCause::Fault => Some(format!(
                "fault: {}",
                Fault::from_u8(h.last_fault.load(Ordering::Relaxed)).as_str()
            )),
            c => Some(c.as_str().to_string()),
        };
        Self {
            plant: plant.to_string(),
            state: h.state().as_str().to_string(),
            cycles: h.cycles.load(Ordering::Relaxed),
            overruns: h.overruns.load(Ordering::Relaxed),
            safe_stops: h.safe_stops.load(Ordering::Relaxed),
            last_stop_cause: cause,
            commands_sent: h.commands_sent.load(Ordering::Relaxed),
            commands_received: h.commands_received.load(Ordering::Relaxed),
        }
    }

    /// The plant in a few words, for systemd's STATUS= line.
    pub fn brief(&self) -> String {
        format!(
            "{} {} cycles={} overruns={}",
            self.plant, self.state, self.cycles, self.overruns
        )
    }
}

/// The daemon's status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub instance: String,
    pub pid: u32,
    pub version: String,
    pub config: String,
    pub start_utc: String,
    pub start_unix_ns: u64,
    /// When this status was written, ns since the Unix epoch.
    pub updated_unix_ns: u64,
    pub uptime_s: f64,
    /// The folder this run writes its traces into.
    pub run_dir: String,
    /// Whether the daemon was still running when it wrote this (false: its last word at exit).
    pub running: bool,
    pub plants: Vec<PlantStatus>,
}

impl Status {
    /// systemd's STATUS= line: every plant's state and overruns.
    pub fn brief(&self) -> String {
        self.plants
            .iter()
            .map(PlantStatus::brief)
            .collect::<Vec<_>>()
            .join("; ")
    }

    /// Writes the status aside and renames it into place.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("json.new");
        let json = serde_json::to_vec_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(&tmp, json)?;
        std::fs::rename(&tmp, path)
    }
}

pub fn unix_ns(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// What `rtcd status` found.
#[derive(Debug, Clone, PartialEq)]
pub enum Seen {
    /// A daemon that wrote its status within [`STALE_AFTER`] and whose process is alive.
    Running(Status),
    /// A status file whose daemon is gone: stopped (it said so), or killed, or hung.
    NotRunning { last: Status, why: String },
}

/// Why no status could be read.
#[derive(Debug)]
pub enum StatusError {
    /// No daemon of this instance has written one under this `telemetry.trace_dir`.
    Missing { path: PathBuf },
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file is not a status the daemon writes.
    NotStatus {
        path: PathBuf,
        source: serde_json::Error,
    },
}

impl std::fmt::Display for StatusError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StatusError::Missing { path } => write!(
                f,
                "{}: no status: no daemon of this instance has run with this telemetry.trace_dir",
                path.display()
            ),
            StatusError::Read { path, source } => write!(f, "{}: {source}", path.display()),
            StatusError::NotStatus { path, source } => {
                write!(f, "{}: not an rtcd status: {source}", path.display())
            }
        }
    }
}

impl std::error::Error for StatusError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            StatusError::Missing { .. } => None,
            StatusError::Read { source, .. } => Some(source),
            StatusError::NotStatus { source, .. } => Some(source),
        }
    }
}

/// Reads the status of `instance` and judges whether its daemon runs, at wall-clock `now`.
pub fn read(path: &Path, now: SystemTime) -> Result<Seen, StatusError> {
    let text = std::fs::read_to_string(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => StatusError::Missing {
            path: path.to_path_buf(),
        },
        _ => StatusError::Read {
            path: path.to_path_buf(),
            source: e,
        },
    })?;
    let s: Status = serde_json::from_str(&text).map_err(|e| StatusError::NotStatus {
        path: path.to_path_buf(),
        source: e,
    })?;
    let age = Duration::from_nanos(unix_ns(now).saturating_sub(s.updated_unix_ns));
    let alive = process_alive(s.pid);
    let why = if !s.running {
        Some("stopped".to_string())
    } else if !alive {
        Some(format!("its process {} is gone (killed?)", s.pid))
    } else if age > STALE_AFTER {
        Some(format!(
            "its process {} has not written its status for {:.0} s (stopped or hung?)",
            s.pid,
            age.as_secs_f64()
        ))
    } else {
        None
    };
    Ok(match why {
        None => Seen::Running(s),
        Some(why) => Seen::NotRunning { last: s, why },
    })
}

fn process_alive(pid: u32) -> bool {
    // Signal 0 checks existence; EPERM means it exists under another user.
    // SAFETY: kill with signal 0 sends nothing.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

fn duration_text(s: f64) -> String {
    let t = s.max(0.0) as u64;
    let (h, m, sec) = (t / 3600, t / 60 % 60, t % 60);
    if h > 0 {
        format!("{h}h{m:02}m{sec:02}s")
    } else if m > 0 {
        format!("{m}m{sec:02}s")
    } else {
        format!("{sec}s")
    }
}

/// The status as a person reads it.
pub fn render(seen: &Seen) -> String {
    let (s, head) = match seen {
        Seen::Running(s) => (
            s,
            format!(
                "running, pid {}, up {} (since {})",
                s.pid,
                duration_text(s.uptime_s),
                s.start_utc
            ),
        ),
        Seen::NotRunning { last, why } => (
            last,
            format!(
                "not running: {why}; last seen up {} (started {})",
                duration_text(last.uptime_s),
                last.start_utc
            ),
        ),
    };
    let mut out = format!("rtcd instance '{}': {head}\n", s.instance);
    for p in &s.plants {
        let stops = match &p.last_stop_cause {
            Some(c) => format!("{} (last: {c})", p.safe_stops),
            None => p.safe_stops.to_string(),
        };
        out += &format!(
            "  {:<9} {:<9} cycles {}  overruns {}  SafeStops {}  commands {} sent, {} received\n",
            p.plant, p.state, p.cycles, p.overruns, stops, p.commands_sent, p.commands_received
        );
    }
    out += &format!("  traces    {}\n  config    {}", s.run_dir, s.config);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lifecycle::State;

    fn status(pid: u32, running: bool, updated: SystemTime) -> Status {
        let h = Health::default();
        h.cycles.store(5005, Ordering::Relaxed);
        h.overruns.store(1, Ordering::Relaxed);
        h.state.store(State::SafeStop as u8, Ordering::Relaxed);
        h.safe_stops.store(2, Ordering::Relaxed);
        h.last_stop_cause
            .store(StopCause::StaleSensors as u8, Ordering::Relaxed);
        Status {
            instance: "main".into(),
            pid,
            version: "0.1.0".into(),
            config: "/etc/rtcd/rtcd.toml".into(),
            start_utc: "2026-12-18T10:00:00.000Z".into(),
            start_unix_ns: 0,
            updated_unix_ns: unix_ns(updated),
            uptime_s: 3723.0,
            run_dir: "/var/lib/rtcd/trace/main-20261218T100000Z".into(),
            running,
            plants: vec![PlantStatus::of("conveyor", &h)],
        }
    }

    #[test]
    fn status_round_trips_and_judges_whether_the_daemon_runs() {
        let dir = std::env::temp_dir().join(format!("rtcd-status-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = path(&dir, "main");
        let now = SystemTime::now();
        let me = std::process::id();
        let s = status(me, true, now);
        s.write(&p).unwrap();
        assert_eq!(read(&p, now).unwrap(), Seen::Running(s.clone()));
        assert_eq!(
            s.brief(),
            "conveyor SafeStop cycles=5005 overruns=1",
            "STATUS= names the plant, its state and overruns"
        );
        let text = render(&Seen::Running(s.clone()));
        assert!(text.contains("up 1h02m03s"), "{text}");
        assert!(text.contains("SafeStops 2 (last: stale sensors)"), "{text}");
        // Old, stopped, or of a dead process: not running, and why.
        let later = now + Duration::from_secs(30);
        assert!(
            matches!(read(&p, later).unwrap(), Seen::NotRunning { why, .. } if why.contains("30 s"))
        );
        status(me, false, now).write(&p).unwrap();
        assert!(matches!(read(&p, now).unwrap(), Seen::NotRunning { why, .. } if why == "stopped"));
        status(i32::MAX as u32, true, now).write(&p).unwrap();
        assert!(
            matches!(read(&p, now).unwrap(), Seen::NotRunning { why, .. } if why.contains("gone"))
        );
        std::fs::write(&p, "{").unwrap();
        let e = read(&p, now).unwrap_err();
        assert!(e.to_string().contains("not an rtcd status"), "{e}");
        let e = read(&dir.join("x.json"), now).unwrap_err();
        assert!(matches!(e, StatusError::Missing { .. }), "{e}");
        assert!(e.to_string().contains("no status"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
