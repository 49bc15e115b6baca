//! The bridge's configuration: where it listens and connects, which of this host's rtcd services
//! it forwards and in which direction, how it stamps what arrives, and whether it publishes the
//! daemon's status. Nothing is forwarded that is not named here.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use rtcd_hal::services::{service_name, validate_instance, Channel, Plant};
use serde::Deserialize;

use crate::stamps::StampMode;

/// Which way one service flows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// This host's iceoryx2 service is published on its Zenoh key.
    ToZenoh,
    /// What arrives on the Zenoh key is published on this host's iceoryx2 service; the bridge is
    /// then that service's one publisher on this host.
    FromZenoh,
}

impl Direction {
    pub const fn as_str(self) -> &'static str {
        match self {
            Direction::ToZenoh => "to_zenoh",
            Direction::FromZenoh => "from_zenoh",
        }
    }
}

/// What Zenoh does with a message its link cannot take now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Congestion {
    /// Dropped (counted by the receiver through the sequence numbers): a control loop wants the
    /// newest sample, not a backlog.
    #[default]
    Drop,
    /// The forwarding thread waits (up to seconds during a cut) and nothing is lost.
    Block,
}

/// One forwarded service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Route {
    pub plant: Plant,
    pub channel: Channel,
    pub direction: Direction,
    pub congestion: Congestion,
    /// The Zenoh key expression: the service's own name unless configured.
    pub key: String,
}

impl Route {
    /// `plant/channel`, as the configuration names it.
    pub fn service(&self) -> String {
        format!("{}/{}", self.plant, self.channel.as_str())
    }
}

/// The bridge's configuration, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    pub instance: String,
    /// Zenoh endpoints this bridge listens on (e.g. `tcp/10.0.0.1:7447`); empty: none.
    pub listen: Vec<String>,
    /// Zenoh endpoints this bridge connects to; retried until they answer.
    pub connect: Vec<String>,
    pub stamps: StampMode,
    pub routes: Vec<Route>,
    /// Publish the status file of this host's daemon (the daemon's configuration names where
    /// it is) on `rtcd/<instance>/status`, once a second.
    pub status_from: Option<PathBuf>,
    /// Log each route's counts this often; 0: only at exit.
    pub progress_s: f64,
}

/// The Zenoh key a daemon's status is published on.
pub fn status_key(instance: &str) -> String {
    format!("rtcd/{instance}/status")
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    #[serde(default = "default_instance")]
    instance: String,
    #[serde(default)]
    zenoh: RawZenoh,
    #[serde(default)]
    stamps: RawStamps,
    #[serde(default, rename = "route")]
    routes: Vec<RawRoute>,
    #[serde(default)]
    status: RawStatus,
    #[serde(default = "default_progress_s")]
    progress_s: f64,
}

fn default_instance() -> String {
    "main".into()
}

fn default_progress_s() -> f64 {
    10.0
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawZenoh {
    #[serde(default)]
    listen: Vec<String>,
    #[serde(default)]
    connect: Vec<String>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawStamps {
    #[serde(default)]
    mode: StampMode,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRoute {
    service: String,
    direction: Direction,
    #[serde(default)]
    congestion: Congestion,
    key: Option<String>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawStatus {
    daemon_config: Option<PathBuf>,
}

/// A configuration that cannot be used; `Display` is one line naming the file and the key.
#[derive(Debug)]
pub enum ConfigError {
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    Parse {
        path: PathBuf,
        reason: String,
    },
    Invalid {
        path: PathBuf,
        reason: String,
    },
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ConfigError::Read { path, source } => write!(f, "{}: {source}", path.display()),
            ConfigError::Parse { path, reason } | ConfigError::Invalid { path, reason } => {
                write!(f, "{}: {reason}", path.display())
            }
        }
    }
}

impl std::error::Error for ConfigError {}

fn parse_plant(s: &str) -> Option<Plant> {
    [Plant::Conveyor, Plant::Srms, Plant::Sonar]
        .into_iter()
        .find(|p| p.as_str() == s)
}

fn parse_channel(s: &str) -> Option<Channel> {
    [
        Channel::Sensors,
        Channel::Commands,
        Channel::Reports,
        Channel::Frames,
        Channel::Detections,
    ]
    .into_iter()
    .find(|c| c.as_str() == s)
}

/// Whether rtcd has this service (the sonar has frames and detections; the others sensors,
/// commands and reports).
pub fn service_exists(plant: Plant, channel: Channel) -> bool {
    match plant {
        Plant::Sonar => matches!(channel, Channel::Frames | Channel::Detections),
        Plant::Conveyor | Plant::Srms => matches!(
            channel,
            Channel::Sensors | Channel::Commands | Channel::Reports
        ),
    }
}

/// A Zenoh key expression rtcd accepts: non-empty chunks of `[A-Za-z0-9_.-]` joined by '/'. No
/// wildcards: a route names one service.
fn valid_key(key: &str) -> bool {
    !key.is_empty()
        && key.split('/').all(|chunk| {
            !chunk.is_empty()
                && chunk
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        })
}

fn valid_endpoint(e: &str) -> bool {
    let Some((proto, addr)) = e.split_once('/') else {
        return false;
    };
    proto == "tcp"
        && addr
            .rsplit_once(':')
            .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok())
}

impl BridgeConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text).map_err(|e| match e {
            ConfigError::Parse { reason, .. } => ConfigError::Parse {
                path: path.to_path_buf(),
                reason,
            },
            ConfigError::Invalid { reason, .. } => ConfigError::Invalid {
                path: path.to_path_buf(),
                reason,
            },
            e => e,
        })
    }

    /// Parses and validates a configuration's text (errors carry an empty path).
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: PathBuf::new(),
            reason: e.message().replace('\n', " ")
                + &e.span()
                    .map(|s| format!(" (line {})", text[..s.start].lines().count().max(1)))
                    .unwrap_or_default(),
        })?;
        let invalid = |reason: String| ConfigError::Invalid {
            path: PathBuf::new(),
            reason,
        };
        validate_instance(&raw.instance).map_err(|e| invalid(format!("instance: {e}")))?;
        for (name, list) in [
            ("zenoh.listen", &raw.zenoh.listen),
            ("zenoh.connect", &raw.zenoh.connect),
        ] {
            if let Some(bad) = list.iter().find(|e| !valid_endpoint(e)) {
                return Err(invalid(format!(
                    "{name}: '{bad}' is not a Zenoh TCP endpoint (tcp/<address>:<port>)"
                )));
            }
        }
        if raw.zenoh.listen.is_empty() && raw.zenoh.connect.is_empty() {
            return Err(invalid(
                "zenoh: neither listen nor connect is given: the bridge would reach no other host"
                    .into(),
            ));
        }
        if !(raw.progress_s.is_finite() && raw.progress_s >= 0.0) {
            return Err(invalid(format!(
                "progress_s must be 0 or a positive number of seconds, got {}",
                raw.progress_s
            )));
        }
        let mut routes = Vec::new();
        let mut services = HashSet::new();
        let mut keys = HashSet::new();
        for (i, r) in raw.routes.iter().enumerate() {
            let at = format!("route[{i}]");
            let (plant, channel) = r
                .service
                .split_once('/')
                .and_then(|(p, c)| Some((parse_plant(p)?, parse_channel(c)?)))
                .filter(|&(p, c)| service_exists(p, c))
                .ok_or_else(|| {
                    invalid(format!(
                        "{at}.service: '{}' is not an rtcd service (conveyor|srms/sensors|commands|reports, sonar/frames|detections)",
                        r.service
                    ))
                })?;
            let key = r
                .key
                .clone()
                .unwrap_or_else(|| service_name(&raw.instance, plant, channel));
            if !valid_key(&key) {
                return Err(invalid(format!(
                    "{at}.key: '{key}' is not a plain Zenoh key (chunks of letters, digits, '_', '-', '.' joined by '/'; no wildcards)"
                )));
            }
            if !services.insert((plant, channel)) {
                return Err(invalid(format!(
                    "{at}: {} is routed twice (one direction per service)",
                    r.service
                )));
            }
            if !keys.insert(key.clone()) {
                return Err(invalid(format!("{at}.key: '{key}' is used by two routes")));
            }
            routes.push(Route {
                plant,
                channel,
                direction: r.direction,
                congestion: r.congestion,
                key,
            });
        }
        if routes.is_empty() && raw.status.daemon_config.is_none() {
            return Err(invalid(
                "no [[route]] and no [status]: the bridge would forward nothing".into(),
            ));
        }
        if let Some(k) = keys.iter().find(|k| **k == status_key(&raw.instance)) {
            return Err(invalid(format!("a route's key '{k}' is the status key")));
        }
        Ok(Self {
            instance: raw.instance,
            listen: raw.zenoh.listen,
            connect: raw.zenoh.connect,
            stamps: raw.stamps.mode,
            routes,
            status_from: raw.status.daemon_config,
            progress_s: raw.progress_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: &str = r#"
instance = "cell1"
[zenoh]
listen = ["tcp/10.99.0.1:7447"]
[[route]]
service = "conveyor/sensors"
direction = "from_zenoh"
[[route]]
service = "conveyor/reports"
direction = "to_zenoh"
congestion = "block"
"#;

    fn err(text: &str) -> String {
        BridgeConfig::parse(text).unwrap_err().to_string()
    }

    #[test]
    fn routes_default_to_the_service_names_and_drop() {
        let c = BridgeConfig::parse(A).unwrap();
        assert_eq!(c.instance, "cell1");
        assert_eq!(c.routes.len(), 2);
        assert_eq!(c.routes[0].key, "rtcd/cell1/conveyor/sensors");
        assert_eq!(c.routes[0].direction, Direction::FromZenoh);
        assert_eq!(c.routes[0].congestion, Congestion::Drop);
        assert_eq!(c.routes[1].congestion, Congestion::Block);
        assert_eq!(c.routes[1].service(), "conveyor/reports");
        assert_eq!(c.stamps, StampMode::Translate);
        assert!(c.connect.is_empty());
    }

    #[test]
    fn each_mistake_is_named_on_one_line() {
        let cases = [
            (
                A.replace("conveyor/sensors", "conveyor/frames"),
                "route[0].service",
            ),
            (
                A.replace("conveyor/sensors", "belt/sensors"),
                "route[0].service",
            ),
            (A.replace("from_zenoh", "sideways"), "unknown variant"),
            (
                A.replace("tcp/10.99.0.1:7447", "udp/10.99.0.1:7447"),
                "zenoh.listen",
            ),
            (
                A.replace("tcp/10.99.0.1:7447", "tcp/10.99.0.1"),
                "zenoh.listen",
            ),
            (
                A.replace("conveyor/reports", "conveyor/sensors"),
                "routed twice",
            ),
            (A.replace("cell1", "cell 1"), "instance"),
            (
                A.replace("congestion = \"block\"", "key = \"rtcd/*/x\""),
                "route[1].key",
            ),
            (A.replace("congestion = \"block\"", "bogus = 1"), "bogus"),
            (
                A.replace("listen = [\"tcp/10.99.0.1:7447\"]", ""),
                "neither listen nor connect",
            ),
            (format!("progress_s = -1.0\n{A}"), "progress_s"),
        ];
        for (text, named) in cases {
            let e = err(&text);
            assert!(e.contains(named) && !e.contains('\n'), "{named}: {e}");
        }
        assert!(
            err("instance = \"x\"\n[zenoh]\nconnect = [\"tcp/1.2.3.4:1\"]\n")
                .contains("forward nothing")
        );
    }

    #[test]
    fn the_example_configurations_are_valid_and_mirror_each_other() {
        let a = BridgeConfig::parse(include_str!("../../config/bridge-a.toml")).unwrap();
        let b = BridgeConfig::parse(include_str!("../../config/bridge-b.toml")).unwrap();
        assert_eq!(a.instance, b.instance);
        assert_eq!(a.connect.len() + b.listen.len(), 0);
        assert_eq!(b.connect, a.listen);
        for r in &a.routes {
            let other = b.routes.iter().find(|o| o.key == r.key).unwrap();
            assert_ne!(other.direction, r.direction, "{}", r.key);
        }
        assert!(a.status_from.is_some());
    }

    #[test]
    fn only_real_services_exist() {
        assert!(service_exists(Plant::Conveyor, Channel::Commands));
        assert!(service_exists(Plant::Sonar, Channel::Detections));
        assert!(!service_exists(Plant::Sonar, Channel::Commands));
        assert!(!service_exists(Plant::Srms, Channel::Frames));
    }
}
