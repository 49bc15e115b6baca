//! The daemon's status on another host: the bridge beside the daemon reads the status file that
//! `rtcd status` reads, judges it there (alive, stopped, killed or hung: only that host can see
//! its process), and publishes both once a second; a monitor on any host prints what it hears,
//! and says so when it hears nothing.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use rtcd::status::{Seen, Status};
use serde::{Deserialize, Serialize};
use zenoh::{Session, Wait};

use crate::config::status_key;
use crate::error::BridgeError;

/// How often the status is published.
pub const PERIOD: Duration = Duration::from_secs(1);

/// What travels on `rtcd/<instance>/status`: the daemon's status as its own host judged it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RemoteStatus {
    /// The host's judgement: None while the daemon runs, else why it does not.
    pub not_running: Option<String>,
    /// The daemon's last status, if its file could be read.
    pub status: Option<Status>,
    /// Why the file could not be read, if it could not.
    pub error: Option<String>,
}

impl RemoteStatus {
    pub fn of(read: Result<Seen, rtcd::status::StatusError>) -> Self {
        match read {
            Ok(Seen::Running(s)) => Self {
                not_running: None,
                status: Some(s),
                error: None,
            },
            Ok(Seen::NotRunning { last, why }) => Self {
                not_running: Some(why),
                status: Some(last),
                error: None,
            },
            Err(e) => Self {
                not_running: Some("no status".into()),
                status: None,
                error: Some(e.to_string()),
            },
        }
    }

    /// As `rtcd status` prints it on the daemon's own host.
    pub fn render(&self) -> String {
        match (&self.status, &self.not_running) {
            (Some(s), None) => rtcd::status::render(&Seen::Running(s.clone())),
            (Some(s), Some(why)) => rtcd::status::render(&Seen::NotRunning {
                last: s.clone(),
                why: why.clone(),
            }),
            (None, _) => format!(
                "no status: {}",
                self.error
                    .as_deref()
                    .unwrap_or("the daemon's host sent none")
            ),
        }
    }

    pub fn running(&self) -> bool {
        self.not_running.is_none() && self.status.is_some()
    }
}

/// The status file of the daemon whose configuration is `daemon_config`, and its instance.
pub fn status_file(daemon_config: &Path) -> Result<(PathBuf, String), BridgeError> {
    let c = rtcd::config::Config::load(daemon_config)
        .map_err(|e| BridgeError::Config(format!("[status] daemon_config: {e}")))?;
    Ok((
        rtcd::status::path(Path::new(&c.telemetry.trace_dir), &c.instance),
        c.instance,
    ))
}

/// Publishes the status file's content once a second until `stop`.
pub fn publish(
    session: &Session,
    file: &Path,
    instance: &str,
    stop: &Arc<AtomicBool>,
) -> Result<(), BridgeError> {
    let key = status_key(instance);
    let publisher = session
        .declare_publisher(key.clone())
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .wait()
        .map_err(|e| BridgeError::zenoh("declare a publisher on", &key, e))?;
    while !stop.load(Ordering::Relaxed) {
        let report = RemoteStatus::of(rtcd::status::read(file, SystemTime::now()));
        let json = serde_json::to_vec(&report).map_err(|e| BridgeError::Status(e.to_string()))?;
        if let Err(e) = publisher.put(json).wait() {
            tracing::warn!("cannot publish the status on '{key}': {e}");
        }
        let until = Instant::now() + PERIOD;
        while !stop.load(Ordering::Relaxed) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    Ok(())
}

/// What the monitor heard: a status, or silence for this long.
pub enum Heard {
    Status(RemoteStatus),
    /// A message on the key that is not a status.
    Garbled(String),
    Silence(Duration),
}

/// Listens on `instance`'s status key and calls `f` with each status heard, or with the silence
/// when nothing came for `silence_after`; stops when `f` returns false or `stop` is set.
pub fn monitor(
    session: &Session,
    instance: &str,
    silence_after: Duration,
    stop: &Arc<AtomicBool>,
    mut f: impl FnMut(Heard) -> bool,
) -> Result<(), BridgeError> {
    let key = status_key(instance);
    let sub = session
        .declare_subscriber(key.clone())
        .with(zenoh::handlers::RingChannel::new(4))
        .wait()
        .map_err(|e| BridgeError::zenoh("subscribe to", &key, e))?;
    let mut last = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let heard = match sub.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(sample)) => {
                last = Instant::now();
                let bytes = sample.payload().to_bytes();
                match serde_json::from_slice::<RemoteStatus>(&bytes) {
                    Ok(s) => Heard::Status(s),
                    Err(e) => Heard::Garbled(e.to_string()),
                }
            }
            Ok(None) if last.elapsed() >= silence_after => Heard::Silence(last.elapsed()),
            Ok(None) => continue,
            Err(e) => return Err(BridgeError::zenoh("receive from", &key, e)),
        };
        if !f(heard) {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_file_is_sent_as_no_status_and_renders_its_reason() {
        let r = RemoteStatus::of(rtcd::status::read(
            Path::new("/nonexistent/x.status.json"),
            SystemTime::now(),
        ));
        assert!(!r.running());
        let back: RemoteStatus = serde_json::from_slice(&serde_json::to_vec(&r).unwrap()).unwrap();
        assert_eq!(back, r);
        assert!(
            back.render().starts_with("no status: "),
            "{}",
            back.render()
        );
        assert!(back.render().contains("/nonexistent/x.status.json"));
    }
}
