//! rtcd-actuator: stands where a drive would. Sleeps on the command event (or spins, if the
//! config asks), applies valid fresh commands within its limit, latches the safe output when
//! commands stop coming, and reports what it applied.

use std::path::Path;
use std::sync::atomic::Ordering;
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

/// An idle drive (unarmed or latched) still reports this often, so the daemon sees it present.
const HEARTBEAT_NS: u64 = 10_000_000;

#[derive(Debug, Default, Serialize)]
pub struct ActuatorStats {
    pub commands_received: u64,
    pub command_gaps: u64,
    pub commands_refused: u64,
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
    let mut last_report_ns = 0u64;
    let mut latched_logged = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let now = monotonic_ns();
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
    let r = drive.report();
    let stats = ActuatorStats {
        commands_received: r.commands_received,
        command_gaps: r.command_gaps,
        commands_refused: r.commands_refused,
        clamps: r.clamps,
        latches: r.latches,
        reports_published: reports.sent(),
        final_output: drive.outputs().iter().fold(0.0, |a: f64, v| a.max(v.abs())),
    };
    super::write_stats(stats_path, &stats)
}
