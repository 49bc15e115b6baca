//! Each run of the daemon writes into a folder of its own under `telemetry.trace_dir`, named by
//! its instance and its start in UTC (`main-20261218T105512Z`), with `run.json` (the start in
//! wall-clock time beside CLOCK_MONOTONIC) written first. Before a run starts, the oldest runs
//! of the same instance are removed so that at most `keep_runs` remain and they hold at most
//! `keep_mib`; `<instance>-latest` links to the newest run.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::Serialize;

use crate::error::DaemonError;

/// The link to the newest run of `instance`.
pub fn latest_link(parent: &Path, instance: &str) -> PathBuf {
    parent.join(format!("{instance}-latest"))
}

/// The newest run folder of `instance` under `parent` (what `<instance>-latest` points at), if
/// any run has started there.
pub fn latest(parent: &Path, instance: &str) -> Option<PathBuf> {
    let link = latest_link(parent, instance);
    if let Ok(target) = std::fs::read_link(&link) {
        let dir = parent.join(target);
        if dir.is_dir() {
            return Some(dir);
        }
    }
    runs_of(parent, instance)
        .ok()?
        .pop()
        .map(|r| parent.join(r.name))
}

/// The folder name of a run of `instance` started at `start`: `<instance>-YYYYmmddTHHMMSSZ`.
pub fn folder_name(instance: &str, start: SystemTime) -> String {
    let stamp: String = humantime::format_rfc3339_seconds(start)
        .to_string()
        .chars()
        .filter(|c| *c != '-' && *c != ':')
        .collect();
    format!("{instance}-{stamp}")
}

/// Whether `name` is a run folder of `instance` (`<instance>-` then a UTC stamp).
fn is_run_of(name: &str, instance: &str) -> bool {
    name.strip_prefix(instance)
        .and_then(|r| r.strip_prefix('-'))
        .is_some_and(|stamp| {
            let b = stamp.as_bytes();
            // YYYYmmddTHHMMSSZ, optionally followed by -N when two runs start in one second.
            b.len() >= 16
                && b[..8].iter().all(u8::is_ascii_digit)
                && b[8] == b'T'
                && b[9..15].iter().all(u8::is_ascii_digit)
                && b[15] == b'Z'
        })
}

/// One earlier run: its folder name and the bytes its files hold.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PastRun {
    pub name: String,
    pub bytes: u64,
}

/// The runs of `instance` under `parent`, oldest first.
pub fn runs_of(parent: &Path, instance: &str) -> std::io::Result<Vec<PastRun>> {
    let mut runs = Vec::new();
    for entry in std::fs::read_dir(parent)? {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.file_type()?.is_dir() && is_run_of(&name, instance) {
            runs.push(PastRun {
                bytes: bytes_in(&entry.path()),
                name,
            });
        }
    }
    runs.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(runs)
}

fn bytes_in(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|it| {
            it.filter_map(Result::ok)
                .filter_map(|e| e.metadata().ok())
                .filter(|m| m.is_file())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

/// Which of `runs` (oldest first) to remove so that, with one new run to come, at most
/// `keep_runs` remain and the ones kept hold at most `keep_bytes`: the oldest go first.
pub fn to_remove(runs: &[PastRun], keep_runs: usize, keep_bytes: u64) -> Vec<String> {
    let room = keep_runs.saturating_sub(1);
    let mut kept_bytes = 0u64;
    let mut keep_from = runs.len();
    for (i, r) in runs.iter().enumerate().rev() {
        if runs.len() - i > room || kept_bytes + r.bytes > keep_bytes {
            break;
        }
        kept_bytes += r.bytes;
        keep_from = i;
    }
    runs[..keep_from].iter().map(|r| r.name.clone()).collect()
}

/// What `run.json` holds: when and what the run started, written before the first cycle.
#[derive(Debug, Clone, Serialize)]
pub struct RunStart {
    pub instance: String,
    pub version: &'static str,
    pub pid: u32,
    pub config: String,
    /// The start in UTC, RFC 3339.
    pub start_utc: String,
    /// The same moment as ns since the Unix epoch and as CLOCK_MONOTONIC ns: a trace stamp `t`
    /// (CLOCK_MONOTONIC) happened at `start_unix_ns + (t - start_monotonic_ns)` wall-clock.
    pub start_unix_ns: u64,
    pub start_monotonic_ns: u64,
    pub plants: Vec<&'static str>,
}

impl RunStart {
    pub fn now(instance: &str, config: &Path, plants: Vec<&'static str>) -> Self {
        let (wall, mono_ns) = clock_pair();
        Self {
            instance: instance.to_string(),
            version: env!("CARGO_PKG_VERSION"),
            pid: std::process::id(),
            config: config.display().to_string(),
            start_utc: humantime::format_rfc3339_millis(wall).to_string(),
            start_unix_ns: wall
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64),
            start_monotonic_ns: mono_ns,
            plants,
        }
    }

    pub fn start_wall(&self) -> SystemTime {
        UNIX_EPOCH + std::time::Duration::from_nanos(self.start_unix_ns)
    }
}

/// The wall clock and CLOCK_MONOTONIC read back to back (the monotonic read between two wall
/// reads, taking the middle one, so the pair is good to a few microseconds).
fn clock_pair() -> (SystemTime, u64) {
    let a = SystemTime::now();
    let mono = rtcd_hal::clock::monotonic_ns();
    let b = SystemTime::now();
    let mid = a + b.duration_since(a).unwrap_or_default() / 2;
    (mid, mono)
}

/// The retention of run folders.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Retention {
    pub keep_runs: usize,
    pub keep_bytes: u64,
}

/// Removes the old runs `retention` does not keep, creates this run's folder, writes its
/// `run.json` and points `<instance>-latest` at it. Returns the folder and the names removed.
pub fn start_run(
    parent: &Path,
    start: &RunStart,
    retention: Retention,
) -> Result<(PathBuf, Vec<String>), DaemonError> {
    let trace = |what: &'static str, p: &Path, e: std::io::Error| {
        DaemonError::Trace(super::TraceError::new(p, what, e))
    };
    std::fs::create_dir_all(parent)
        .map_err(|e| trace("telemetry.trace_dir: cannot create", parent, e))?;
    let runs =
        runs_of(parent, &start.instance).map_err(|e| trace("cannot list runs", parent, e))?;
    let removed = to_remove(&runs, retention.keep_runs, retention.keep_bytes);
    for name in &removed {
        let p = parent.join(name);
        std::fs::remove_dir_all(&p).map_err(|e| trace("cannot remove an old run", &p, e))?;
    }
    let base = folder_name(&start.instance, start.start_wall());
    let mut name = base.clone();
    let mut n = 1;
    while parent.join(&name).exists() {
        n += 1;
        name = format!("{base}-{n}");
    }
    let dir = parent.join(&name);
    std::fs::create_dir(&dir).map_err(|e| trace("cannot create the run's folder", &dir, e))?;
    let json = serde_json::to_string_pretty(start)
        .map_err(|e| DaemonError::Internal(format!("run.json: {e}")))?;
    let run_json = dir.join("run.json");
    std::fs::write(&run_json, json).map_err(|e| trace("cannot write", &run_json, e))?;
    let link = latest_link(parent, &start.instance);
    let tmp = parent.join(format!(".{}-latest.new", start.instance));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(&name, &tmp)
        .and_then(|()| std::fs::rename(&tmp, &link))
        .map_err(|e| trace("cannot link", &link, e))?;
    Ok((dir, removed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn run(name: &str, bytes: u64) -> PastRun {
        PastRun {
            name: name.into(),
            bytes,
        }
    }

    #[test]
    fn folder_names_sort_by_start_and_are_recognised() {
        let t = UNIX_EPOCH + Duration::from_secs(1_797_000_000);
        let a = folder_name("main", t);
        let b = folder_name("main", t + Duration::from_secs(1));
        assert_eq!(a, "main-20261211T144000Z");
        assert!(a < b);
        assert!(is_run_of(&a, "main"));
        assert!(is_run_of(&format!("{a}-2"), "main"));
        assert!(!is_run_of(&a, "mai"));
        assert!(!is_run_of("main-latest", "main"));
        assert!(!is_run_of("main-x-20261211T144000Z", "main"));
    }

    #[test]
    fn retention_removes_the_oldest_first_to_the_count_and_the_bytes() {
        let runs = [run("a", 10), run("b", 10), run("c", 10), run("d", 10)];
        // Room for 3 runs with the new one: two old ones stay.
        assert_eq!(to_remove(&runs, 3, u64::MAX), ["a", "b"]);
        // 25 bytes hold the newest two.
        assert_eq!(to_remove(&runs, 100, 25), ["a", "b"]);
        assert_eq!(to_remove(&runs, 100, 9), ["a", "b", "c", "d"]);
        assert!(to_remove(&runs, 100, u64::MAX).is_empty());
        // keep_runs = 1 keeps only the new run.
        assert_eq!(to_remove(&runs, 1, u64::MAX).len(), 4);
        // A big old run goes even when newer small ones fit.
        let runs = [run("a", 1), run("b", 100), run("c", 1)];
        assert_eq!(to_remove(&runs, 10, 50), ["a", "b"]);
    }

    #[test]
    fn a_run_gets_its_folder_run_json_and_the_latest_link() {
        let parent = std::env::temp_dir().join(format!("rtcd-rundir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&parent);
        std::fs::create_dir_all(parent.join("main-20200101T000000Z")).unwrap();
        std::fs::write(parent.join("main-20200101T000000Z/trace.csv"), [0u8; 100]).unwrap();
        std::fs::create_dir_all(parent.join("other-20200101T000000Z")).unwrap();
        let keep = Retention {
            keep_runs: 1,
            keep_bytes: u64::MAX,
        };
        let start = RunStart::now("main", Path::new("/etc/rtcd/rtcd.toml"), vec!["conveyor"]);
        let (dir, removed) = start_run(&parent, &start, keep).unwrap();
        assert_eq!(removed, ["main-20200101T000000Z"]);
        // Another instance's runs are not this one's to remove.
        assert!(parent.join("other-20200101T000000Z").is_dir());
        assert_eq!(latest(&parent, "main").unwrap(), dir);
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
        assert_eq!(json["instance"], "main");
        assert!(json["start_unix_ns"].as_u64().unwrap() > 1_700_000_000_000_000_000);
        assert!(json["start_monotonic_ns"].as_u64().unwrap() > 0);
        // A second run in the same second gets a folder of its own.
        let (dir2, _) = start_run(
            &parent,
            &start,
            Retention {
                keep_runs: 5,
                ..keep
            },
        )
        .unwrap();
        assert_ne!(dir, dir2);
        assert_eq!(latest(&parent, "main").unwrap(), dir2);
        std::fs::remove_dir_all(&parent).unwrap();
    }
}
