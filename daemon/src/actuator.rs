//! The actuator process of one plant's actuator group: sleeps on the command event (or spins, if
//! the config asks), applies valid fresh commands within its limit, latches the safe output when
//! commands stop coming, and reports what it applied. What it applies goes to a [`Drive`], the
//! output stage: a DAC, a fieldbus, or the bench's simulated drive. A drive of one's own is a
//! type implementing [`Drive`] and a `main` that calls [`run_group`] with it.

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::device::Sink;
use rtcd_hal::drive::{Drive, DriveError};
use rtcd_hal::ipc::IpcNode;
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{ActuatorCommand, ActuatorReport};
use serde::Serialize;

use crate::config::{Config, ConfigError};
use crate::drive::{CommandGuard, GuardParams};
use crate::process::{EXIT_CONFIG, EXIT_UNAVAILABLE};
use crate::rt::setup::{setup_current_thread, RtReport};

pub use rtcd_hal::services::{ACTUATOR_CONVEYOR_ROLE as ROLE, ACTUATOR_SRMS_ROLE as ROLE_SRMS};

/// Why the actuator process could not start or had to end.
#[derive(Debug)]
pub enum ActuatorError {
    /// Signal handlers, or the closing figures.
    Process(crate::process::ProcessError),
    /// iceoryx2: the node or a port could not be opened.
    Ipc(rtcd_hal::ipc::IpcError),
    /// A port failed while running (`what`: receiving commands, publishing the report).
    Port {
        what: &'static str,
        source: rtcd_hal::device::PortError,
    },
    /// The output stage could not be opened, failed, or could not go safe at exit.
    Drive {
        what: &'static str,
        source: DriveError,
    },
    /// The freshness alarm's thread could not start (why, in its words).
    Alarm(String),
}

impl std::fmt::Display for ActuatorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ActuatorError::Process(e) => write!(f, "{e}"),
            ActuatorError::Ipc(e) => write!(f, "{e}"),
            ActuatorError::Port { what, source } => write!(f, "{what}: {source}"),
            ActuatorError::Drive { what: "", source } => write!(f, "{source}"),
            ActuatorError::Drive { what, source } => write!(f, "{what}: {source}"),
            ActuatorError::Alarm(why) => write!(f, "the freshness alarm: {why}"),
        }
    }
}

impl std::error::Error for ActuatorError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ActuatorError::Process(e) => Some(e),
            ActuatorError::Ipc(e) => Some(e),
            ActuatorError::Port { source, .. } => Some(source),
            ActuatorError::Drive { source, .. } => Some(source),
            ActuatorError::Alarm(_) => None,
        }
    }
}

impl From<crate::process::ProcessError> for ActuatorError {
    fn from(e: crate::process::ProcessError) -> Self {
        ActuatorError::Process(e)
    }
}

impl From<rtcd_hal::ipc::IpcError> for ActuatorError {
    fn from(e: rtcd_hal::ipc::IpcError) -> Self {
        ActuatorError::Ipc(e)
    }
}

fn drive_error(what: &'static str) -> impl Fn(DriveError) -> ActuatorError {
    move |source| ActuatorError::Drive { what, source }
}

/// One actuator group: the plant's drives and their settings.
#[derive(Debug, Clone)]
pub struct Group {
    plant: Plant,
    role: &'static str,
    priority: u8,
    period_ns: u64,
    channels: u32,
    output_limit: f64,
    freshness_periods: u32,
    busy_poll: bool,
}

use rtcd_hal::services::ACTUATOR_HEARTBEAT_NS as HEARTBEAT_NS;

#[derive(Debug, Default, Serialize)]
pub struct ActuatorStats {
    pub commands_received: u64,
    pub command_gaps: u64,
    /// Commands refused: invalid ones, and valid ones of an arming epoch the drive does not
    /// follow (sent before the daemon saw the latch).
    pub commands_refused: u64,
    /// Of those, the invalid ones: commands no drive may get.
    pub commands_invalid: u64,
    pub clamps: u64,
    pub latches: u64,
    pub reports_published: u64,
    /// The largest |output| when the process ended (the safe output after a clean stop).
    pub final_output: f64,
}

impl Group {
    /// The actuator group of `plant` ("conveyor" or "srms") as `cfg` sets it up.
    pub fn of(cfg: &Config, plant: &str) -> Result<Self, ConfigError> {
        if plant == Plant::Conveyor.as_str() {
            let c = &cfg.conveyor;
            Ok(Group {
                plant: Plant::Conveyor,
                role: ROLE,
                priority: c.task.priority,
                period_ns: c.task.period_ns(),
                channels: 1,
                output_limit: c.actuator.output_limit,
                freshness_periods: c.actuator.freshness_periods,
                busy_poll: c.actuator.busy_poll,
            })
        } else if plant == Plant::Srms.as_str() {
            let s = &cfg.srms;
            Ok(Group {
                plant: Plant::Srms,
                role: ROLE_SRMS,
                priority: s.task.priority,
                period_ns: s.task.period_ns(),
                channels: crate::tasks::srms::JOINTS as u32,
                output_limit: s.actuator.torque_limit_nm,
                freshness_periods: s.actuator.freshness_periods,
                busy_poll: s.actuator.busy_poll,
            })
        } else {
            Err(ConfigError::Invalid(format!(
                "--plant {plant}: must be 'conveyor' or 'srms'"
            )))
        }
    }

    /// Output channels of the group.
    pub fn channels(&self) -> u32 {
        self.channels
    }
}

/// The whole actuator process for the group of `plant` in the configuration at `config_path`,
/// outputting through the drive `make_drive` builds for it; `name` starts its error lines.
/// Returns the process's exit code.
pub fn run<D: Drive>(
    name: &str,
    config_path: &Path,
    plant: &str,
    stats_path: Option<&Path>,
    make_drive: impl FnOnce(&Group) -> Result<D, DriveError>,
) -> i32 {
    let setup = Config::load(config_path).and_then(|cfg| Ok((Group::of(&cfg, plant)?, cfg)));
    let (group, cfg) = match setup {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{name}: {e}");
            return EXIT_CONFIG;
        }
    };
    let result = make_drive(&group)
        .map_err(drive_error(""))
        .and_then(|mut drive| run_group(&cfg, &group, &mut drive, stats_path));
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("{name}: {e}");
            EXIT_UNAVAILABLE
        }
    }
}

/// The actuator loop of group `c` until SIGTERM or SIGINT, its outputs through `drive`. An
/// output stage that fails ends the loop with its error, after one last try at the safe output:
/// the daemon then sees the drive gone and stops the plant.
pub fn run_group<D: Drive>(
    cfg: &Config,
    c: &Group,
    drive: &mut D,
    stats_path: Option<&Path>,
) -> Result<(), ActuatorError> {
    let stop = crate::process::stop_flag()?;
    let mut rt = RtReport::default();
    // Above the daemon: a drive is not preempted by the controller it serves.
    setup_current_thread(c.priority.saturating_add(1).min(99), None, 0, &mut rt);
    let node = IpcNode::open(&cfg.instance, c.role)?;
    let mut commands = node.subscriber::<ActuatorCommand>(c.plant, Channel::Commands)?;
    let mut reports = node.publisher::<ActuatorReport>(c.plant, Channel::Reports)?;
    let deadline_ns = c.period_ns * c.freshness_periods as u64;
    drive.safe().map_err(drive_error(""))?;
    let mut guard = CommandGuard::new(GuardParams {
        channels: c.channels,
        output_limit: c.output_limit,
        deadline_ns,
    });
    // The freshness deadline is kept by an alarm thread on an absolute clock_nanosleep: the
    // event wait's own timeout is rounded to the kernel's tick and would latch up to 4 ms late.
    let alarm_at = Arc::new(AtomicU64::new(u64::MAX));
    let alarm = spawn_alarm(&cfg.instance, c, alarm_at.clone(), stop.clone())?;
    let mut last_report_ns = 0u64;
    let mut latched_logged = 0u64;
    let mut armed_logged = 0u32;
    while !stop.load(Ordering::Relaxed) {
        let now = monotonic_ns();
        alarm_at.store(
            guard.deadline_at_ns().unwrap_or(u64::MAX),
            Ordering::Release,
        );
        let wake_at = guard
            .deadline_at_ns()
            .unwrap_or(u64::MAX)
            .min(last_report_ns + HEARTBEAT_NS);
        if c.busy_poll {
            core::hint::spin_loop();
        } else if wake_at > now {
            // Capped so a stop request is seen within 50 ms even if nothing arrives.
            let timeout = Duration::from_nanos((wake_at - now).min(50_000_000));
            // An interrupted wait (a signal) is not an error: the loop checks the stop flag.
            let _ = commands.wait(timeout);
        }
        let now = monotonic_ns();
        let mut got = false;
        while let Some(cmd) = commands
            .receive_one()
            .map_err(|source| ActuatorError::Port {
                what: "receiving commands",
                source,
            })?
        {
            guard.on_command(&cmd, now);
            got = true;
        }
        let latched = guard.check_freshness(monotonic_ns());
        if got || latched {
            if let Err(e) = output(drive, &guard) {
                let _ = drive.safe();
                return Err(drive_error("")(e));
            }
        }
        if got || latched || now.saturating_sub(last_report_ns) >= HEARTBEAT_NS {
            reports
                .send(guard.report())
                .map_err(|source| ActuatorError::Port {
                    what: "publishing the report",
                    source,
                })?;
            last_report_ns = now;
        }
        let r = guard.report();
        // Both are rare (a daemon starting, commands stopping): one line each, to the journal.
        if r.state == rtcd_hal::wire::actuator_state::DRIVING && r.arm_epoch != armed_logged {
            armed_logged = r.arm_epoch;
            eprintln!(
                "{}: armed by the daemon (arming epoch {}): driving",
                c.role, r.arm_epoch
            );
        }
        if latched && r.latches > latched_logged {
            latched_logged = r.latches;
            eprintln!(
                "{}: no fresh command within {:.1} ms: safe output latched until the daemon re-arms",
                c.role,
                deadline_ns as f64 * 1e-6
            );
        }
    }
    let _ = alarm.join();
    let at_exit = drive.safe();
    let r = guard.report();
    let stats = ActuatorStats {
        commands_received: r.commands_received,
        command_gaps: r.command_gaps,
        commands_refused: r.commands_refused,
        commands_invalid: guard.commands_invalid(),
        clamps: r.clamps,
        latches: r.latches,
        reports_published: reports.sent(),
        final_output: guard.outputs().iter().fold(0.0, |a: f64, v| a.max(v.abs())),
    };
    crate::process::write_stats(stats_path, &stats)?;
    at_exit.map_err(drive_error("at exit"))
}

/// What the guard decided, through the output stage: its outputs while driving, the safe output
/// otherwise (unarmed, latched, commanded safe).
fn output<D: Drive>(
    drive: &mut D,
    guard: &CommandGuard,
) -> Result<(), rtcd_hal::drive::DriveError> {
    if guard.state() == rtcd_hal::wire::actuator_state::DRIVING {
        drive.output(guard.outputs())
    } else {
        drive.safe()
    }
}

/// The alarm: sleeps to the deadline the loop last published (absolute CLOCK_MONOTONIC) and
/// wakes the loop's event wait there, once per deadline. Started after the loop's thread took
/// its real-time priority, so it runs at that priority too. Its iceoryx2 node is its own (ports
/// do not cross threads).
fn spawn_alarm(
    instance: &str,
    c: &Group,
    deadline_ns: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<()>, ActuatorError> {
    /// Idle (no deadline) it looks again this often, and so sees a stop within this.
    const IDLE_NS: u64 = 10_000_000;
    /// After waking the loop for a deadline, it looks again this soon for the next one.
    const AFTER_WAKE_NS: u64 = 200_000;
    let (instance, plant, role) = (instance.to_string(), c.plant, format!("{}-alarm", c.role));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let handle = std::thread::Builder::new()
        .name("rtcd-actuator-alarm".into())
        .spawn(move || {
            let waker = match IpcNode::open(&instance, &role)
                .and_then(|n| Ok((n.waker(plant, Channel::Commands)?, n)))
            {
                Ok((w, node)) => {
                    let _ = ready_tx.send(Ok(()));
                    (w, node)
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return;
                }
            };
            let mut woken_for = u64::MAX;
            while !stop.load(Ordering::Relaxed) {
                let d = deadline_ns.load(Ordering::Acquire);
                let now = monotonic_ns();
                if d != u64::MAX && d <= now && d != woken_for {
                    let _ = waker.0.wake();
                    woken_for = d;
                    continue;
                }
                let next = if d == u64::MAX {
                    now + IDLE_NS
                } else if d == woken_for {
                    now + AFTER_WAKE_NS
                } else {
                    d.min(now + IDLE_NS)
                };
                crate::rt::ticker::sleep_until_ns(next);
            }
        })
        .map_err(|e| ActuatorError::Alarm(format!("cannot start: {e}")))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => Err(ActuatorError::Alarm(e)),
        Err(_) => Err(ActuatorError::Alarm("ended during start-up".into())),
    }
}
