//! The one place that names rtcd's services and sets their quality of service.
//!
//! Names are `rtcd/<instance>/<plant>/<channel>`. The instance (config key `instance`, default
//! "main") keeps several daemons, or several test runs, apart on one machine. A publish-subscribe
//! service and an event service may share a name in iceoryx2; rtcd pairs them so that a receiver
//! can sleep on the event instead of spinning.

use core::fmt;

/// The plants rtcd drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Plant {
    Conveyor,
    Srms,
    Sonar,
}

impl Plant {
    pub const fn as_str(self) -> &'static str {
        match self {
            Plant::Conveyor => "conveyor",
            Plant::Srms => "srms",
            Plant::Sonar => "sonar",
        }
    }
}

impl fmt::Display for Plant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What flows on a service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Plant -> daemon: sensor samples.
    Sensors,
    /// Daemon -> actuator: commands.
    Commands,
    /// Actuator -> daemon and plant: what was applied.
    Reports,
    /// Sonar ADC -> daemon: whole pings.
    Frames,
    /// Daemon's sonar task -> the guarded tasks: echoes.
    Detections,
}

impl Channel {
    pub const fn as_str(self) -> &'static str {
        match self {
            Channel::Sensors => "sensors",
            Channel::Commands => "commands",
            Channel::Reports => "reports",
            Channel::Frames => "frames",
            Channel::Detections => "detections",
        }
    }

    /// Publishers allowed on the service. One each: a second daemon (or a second plant, or a
    /// second actuator of the same group) is refused when it tries to publish.
    pub const fn max_publishers(self) -> usize {
        1
    }

    /// Subscribers allowed: the consumer, plus room for measurement tools (rtcd-latency loop).
    pub const fn max_subscribers(self) -> usize {
        4
    }

    /// Samples a subscriber buffers: enough for a reader stalled 12 ms at 10 kHz (the machine's
    /// scheduling tails) to lose nothing. The daemon takes the newest sample each cycle; the
    /// actuator applies every command in order; anything beyond this is counted through the
    /// sequence numbers, never hidden.
    pub const fn subscriber_buffer(self) -> usize {
        match self {
            // Half a megabyte a frame: the newest two pings are what a beam former wants.
            Channel::Frames => 2,
            _ => 128,
        }
    }
}

/// Most nodes on one service: the three processes, tools, and a test harness.
pub const MAX_NODES: usize = 16;

/// Samples a subscriber is given from before it connected: none; it reads what is published
/// after it connected.
pub const HISTORY_SIZE: usize = 0;

/// A subscriber whose buffer is full loses its oldest sample to the newest one (counted through
/// the sequence numbers); the publisher never blocks.
pub const SAFE_OVERFLOW: bool = true;

/// Notifiers on the event service paired with each publish-subscribe service: the publisher's
/// and the wakers of the subscribers' processes ([`crate::ipc::IpcNode::waker`]).
pub const EVENT_MAX_NOTIFIERS: usize = 4;

/// Listeners on the event service paired with each publish-subscribe service: one a subscriber.
pub const EVENT_MAX_LISTENERS: usize = 4;

/// Why an instance name was refused; `Display` gives the one-line text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum InstanceNameError {
    /// Empty or longer than 48 characters.
    Length { instance: String },
    /// A character other than an ASCII letter, a digit, '-' or '_'.
    Character { instance: String },
}

impl fmt::Display for InstanceNameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InstanceNameError::Length { instance } => {
                write!(f, "instance name '{instance}' must have 1 to 48 characters")
            }
            InstanceNameError::Character { instance } => write!(
                f,
                "instance name '{instance}' may hold only ASCII letters, digits, '-' and '_'"
            ),
        }
    }
}

impl std::error::Error for InstanceNameError {}

/// Instance names are restricted so that they are safe in service names and file names.
pub fn validate_instance(instance: &str) -> Result<(), InstanceNameError> {
    if instance.is_empty() || instance.len() > 48 {
        return Err(InstanceNameError::Length {
            instance: instance.to_owned(),
        });
    }
    if !instance
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(InstanceNameError::Character {
            instance: instance.to_owned(),
        });
    }
    Ok(())
}

/// What every service name of one instance starts with.
pub fn service_prefix(instance: &str) -> String {
    format!("rtcd/{instance}/")
}

/// The service name of one plant's channel in one instance.
pub fn service_name(instance: &str, plant: Plant, channel: Channel) -> String {
    format!("{}{plant}/{}", service_prefix(instance), channel.as_str())
}

/// The node role of the daemon: one live node of this name per instance.
pub const DAEMON_ROLE: &str = "daemon";
/// The node roles of the actuator processes: the daemon's death watch looks for these names, so
/// a drive of one's own opens its node under its group's.
pub const ACTUATOR_CONVEYOR_ROLE: &str = "actuator-conveyor";
pub const ACTUATOR_SRMS_ROLE: &str = "actuator-srms";

/// An idle drive (unarmed or latched) still reports this often, ns, so that the daemon sees it
/// present (a driving one reports every command); well inside the daemon's actuator timeout
/// (100 ms by default, `actuator_timeout_ms`).
pub const ACTUATOR_HEARTBEAT_NS: u64 = 2_000_000;

/// The iceoryx2 node name of a process role, for `Node::list` and diagnostics.
pub fn node_name(instance: &str, role: &str) -> String {
    format!("rtcd.{instance}.{role}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_distinct_per_instance_plant_and_channel() {
        let mut seen = std::collections::HashSet::new();
        for inst in ["main", "test-1"] {
            for plant in [Plant::Conveyor, Plant::Srms, Plant::Sonar] {
                for ch in [
                    Channel::Sensors,
                    Channel::Commands,
                    Channel::Reports,
                    Channel::Frames,
                    Channel::Detections,
                ] {
                    assert!(seen.insert(service_name(inst, plant, ch)));
                }
            }
        }
        assert_eq!(
            service_name("main", Plant::Conveyor, Channel::Commands),
            "rtcd/main/conveyor/commands"
        );
    }

    #[test]
    fn instance_names_are_checked() {
        assert!(validate_instance("bench_2").is_ok());
        assert!(validate_instance("").is_err());
        assert!(validate_instance("a/b")
            .unwrap_err()
            .to_string()
            .contains("a/b"));
        assert!(validate_instance(&"x".repeat(49)).is_err());
        assert_eq!(
            validate_instance("").unwrap_err().to_string(),
            "instance name '' must have 1 to 48 characters"
        );
        assert_eq!(
            validate_instance("a b").unwrap_err().to_string(),
            "instance name 'a b' may hold only ASCII letters, digits, '-' and '_'"
        );
    }
}
