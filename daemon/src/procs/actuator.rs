//! rtcd-actuator: stands where a drive would. Sleeps on the command event (or spins, if the
//! config asks), applies valid fresh commands within its limit, latches the safe output when
//! commands stop coming, and reports what it applied.

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::device::Sink;
use rtcd_hal::ipc::IpcNode;
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{ActuatorCommand, ActuatorReport};
use serde::Serialize;

use crate::config::{Config, EXIT_CONFIG, EXIT_UNAVAILABLE};
use crate::drive::{Drive, DriveParams};
use crate::rt::setup::{setup_current_thread, RtReport};

pub const ROLE: &str = "actuator-conveyor";
pub const ROLE_SRMS: &str = "actuator-srms";

/// One actuator group: the plant's drives and their settings.
struct Group {
    plant: Plant,
    role: &'static str,
    priority: u8,
    period_ns: u64,
    channels: u32,
    output_limit: f64,
    freshness_periods: u32,
    busy_poll: bool,
}

/// An idle drive (unarmed or latched) still reports this often, so the daemon sees it present
/// (a driving one reports every command): often enough for an actuator timeout of 10 ms.
const HEARTBEAT_NS: u64 = 2_000_000;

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

pub fn run(config_path: &Path, plant: &str, stats_path: Option<&Path>) -> i32 {
    let cfg = match Config::load(config_path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rtcd-actuator: {e}");
            return EXIT_CONFIG;
        }
    };
    let group = if plant == Plant::Conveyor.as_str() {
        let c = &cfg.conveyor;
        Group {
            plant: Plant::Conveyor,
            role: ROLE,
            priority: c.task.priority,
            period_ns: c.task.period_ns(),
            channels: 1,
            output_limit: c.actuator.output_limit,
            freshness_periods: c.actuator.freshness_periods,
            busy_poll: c.actuator.busy_poll,
        }
    } else if plant == Plant::Srms.as_str() {
        let s = &cfg.srms;
        Group {
            plant: Plant::Srms,
            role: ROLE_SRMS,
            priority: s.task.priority,
            period_ns: s.task.period_ns(),
            channels: crate::tasks::srms::JOINTS as u32,
            output_limit: s.actuator.torque_limit_nm,
            freshness_periods: s.actuator.freshness_periods,
            busy_poll: s.actuator.busy_poll,
        }
    } else {
        eprintln!("rtcd-actuator: --plant {plant}: must be 'conveyor' or 'srms'");
        return EXIT_CONFIG;
    };
    match run_with(&cfg, &group, stats_path) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("rtcd-actuator: {e}");
            EXIT_UNAVAILABLE
        }
    }
}

fn run_with(cfg: &Config, c: &Group, stats_path: Option<&Path>) -> Result<(), String> {
    let stop = super::stop_flag()?;
    let mut rt = RtReport::default();
    // Above the daemon: a drive is not preempted by the controller it serves.
    setup_current_thread(c.priority.saturating_add(1).min(99), None, 0, &mut rt);
    let node = IpcNode::open(&cfg.instance, c.role)?;
    let mut commands = node.subscriber::<ActuatorCommand>(c.plant, Channel::Commands)?;
    let mut reports = node.publisher::<ActuatorReport>(c.plant, Channel::Reports)?;
    let deadline_ns = c.period_ns * c.freshness_periods as u64;
    let mut drive = Drive::new(DriveParams {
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
    while !stop.load(Ordering::Relaxed) {
        let now = monotonic_ns();
        alarm_at.store(
            drive.deadline_at_ns().unwrap_or(u64::MAX),
            Ordering::Release,
        );
        let wake_at = drive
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
            .map_err(|e| format!("receiving commands: {e}"))?
        {
            drive.on_command(&cmd, now);
            got = true;
        }
        let latched = drive.check_freshness(monotonic_ns());
        if got || latched || now.saturating_sub(last_report_ns) >= HEARTBEAT_NS {
            reports
                .send(drive.report())
                .map_err(|e| format!("publishing the report: {e}"))?;
            last_report_ns = now;
        }
        let r = drive.report();
        if latched && r.latches > latched_logged {
            latched_logged = r.latches;
            eprintln!(
                "rtcd-actuator: no fresh command within {:.1} ms: safe output latched until the daemon re-arms",
                deadline_ns as f64 * 1e-6
            );
        }
    }
    let _ = alarm.join();
    let r = drive.report();
    let stats = ActuatorStats {
        commands_received: r.commands_received,
        command_gaps: r.command_gaps,
        commands_refused: r.commands_refused,
        commands_invalid: drive.commands_invalid(),
        clamps: r.clamps,
        latches: r.latches,
        reports_published: reports.sent(),
        final_output: drive.outputs().iter().fold(0.0, |a: f64, v| a.max(v.abs())),
    };
    super::write_stats(stats_path, &stats)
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
) -> Result<std::thread::JoinHandle<()>, String> {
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
                    let _ = ready_tx.send(Err(e));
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
        .map_err(|e| format!("cannot start the freshness alarm: {e}"))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => Err(format!("the freshness alarm: {e}")),
        Err(_) => Err("the freshness alarm ended during start-up".into()),
    }
}
