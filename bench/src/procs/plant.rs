//! rtcd-plant: the simulated hardware as a process: the conveyor cell, the ultrasonic array
//! ([sonar]) and the SRMS arm ([srms]), each on its own thread. Each integrates what its actuator
//! reports as applied, samples its sensors at its task's rate, publishes them.

use std::path::Path;
use std::sync::atomic::Ordering;

use rtcd_hal::device::Source;
use rtcd_hal::ipc::IpcNode;
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{
    actuator_state, ActuatorReport, ConveyorSensors, SonarFrame, SrmsSensors, SONAR_CHANNELS,
    SONAR_SAMPLES_PER_CHANNEL,
};
use rtcd_sim::conveyor::ConveyorCell;
use serde::Serialize;

use rtcd::config::Config;
use rtcd::process::{EXIT_CONFIG, EXIT_UNAVAILABLE};
use rtcd::rt::setup::{setup_current_thread, RtReport};
use rtcd::rt::ticker::{RealTicker, Ticker};
use rtcd::telemetry::summary::{LatencyHistogram, Percentiles};
use rtcd_hal::clock::monotonic_ns;

use super::keep_up::{periods_due, KeepUp, Verdict};
use crate::config::{SonarScene, SrmsWorld, World};
use crate::error::BenchError;
use crate::hardware::arm::SimulatedArm;
use crate::hardware::cell::conveyor_sample;
use crate::hardware::sonar::{read_intruders, SimulatedArray};
use crate::sensor_faults::{Delivery, SensorFaults};

pub const ROLE: &str = "plant-conveyor";

#[derive(Debug, Default, Serialize)]
pub struct PlantStats {
    pub samples_published: u64,
    #[serde(flatten)]
    pub reports: ReportCounts,
    pub overruns: u64,
    pub final_table_x_m: f64,
    pub final_true_e_m: f64,
    /// Sonar frames published (0 without [sonar]).
    pub sonar_frames: u64,
    pub sonar_errors: u64,
    /// The simulated arm (with [srms] enabled).
    pub srms: Option<SrmsPlantStats>,
    /// Episodes of lying sensors begun, by kind (the world's `[conveyor.faults]`).
    pub faults_injected: Vec<(String, u64)>,
    /// The cell's simulation cost against wall time.
    pub keep_up: KeepUp,
}

impl PlantStats {
    /// Whether every simulated plant kept up with wall time (a run whose physics fell behind
    /// is not valid, whatever its figures say).
    pub fn kept_up(&self) -> bool {
        !self.keep_up.cannot_keep_up && self.srms.as_ref().is_none_or(|s| !s.keep_up.cannot_keep_up)
    }
}

/// The simulated arm's figures.
#[derive(Debug, Default, Serialize)]
pub struct SrmsPlantStats {
    pub samples_published: u64,
    #[serde(flatten)]
    pub reports: ReportCounts,
    pub overruns: u64,
    /// Wall time of one period's integration (the implicit midpoint with the drives' rate loop).
    pub step_cost: Percentiles,
    pub model_evals_per_period: f64,
    /// Integrator failures (the arm's thread stops at the first: its state is not to be trusted).
    pub integrator_failures: u64,
    /// Periods integrated late, at a tick that came after their time (a stalled process).
    pub periods_caught_up: u64,
    /// How old the physics was when its sample was sent: wall time at the send minus the time
    /// the physics stands at (the integration of caught-up periods included).
    pub physics_lag_at_send: Percentiles,
    /// The simulation's cost against wall time ([`KeepUp`]): `cannot_keep_up` makes the run invalid.
    pub keep_up: KeepUp,
    pub final_theta_rad: [f64; 6],
    pub simulated_s: f64,
    /// Episodes of lying sensors begun, by kind (the world's `[srms.faults]`).
    pub faults_injected: Vec<(String, u64)>,
}

/// The simulated plant's SCHED_FIFO priority: two above the task it serves (its drive is one
/// above), as real hardware is not preempted by the controller it serves.
pub fn priority_above(task_priority: u8) -> u8 {
    task_priority.saturating_add(2).min(99)
}

pub fn run(config_path: &Path, world_path: Option<&Path>, stats_path: Option<&Path>) -> i32 {
    let loaded =
        Config::load(config_path).and_then(|c| Ok((c, World::load_or_example(world_path)?)));
    let (cfg, world) = match loaded {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rtcd-plant: {e}");
            return EXIT_CONFIG;
        }
    };
    match run_with(&cfg, &world, stats_path) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("rtcd-plant: {e}");
            EXIT_UNAVAILABLE
        }
    }
}

/// The simulated parts started on threads of their own, as their errors name them.
const SONAR_ARRAY: &str = "the sonar array";
const SRMS_ARM: &str = "the SRMS arm";

fn run_with(cfg: &Config, world: &World, stats_path: Option<&Path>) -> Result<(), BenchError> {
    let stop = rtcd::process::stop_flag().map_err(BenchError::Process)?;
    let sonar = if cfg.sonar.enabled {
        let (cfg, world, stop) = (cfg.clone(), world.clone(), stop.clone());
        let (tx, rx) = std::sync::mpsc::channel();
        let h = std::thread::Builder::new()
            .name("plant-sonar".into())
            .spawn(move || sonar_array(&cfg, &world.sonar, &stop, tx))
            .map_err(|source| BenchError::Thread {
                what: SONAR_ARRAY,
                source,
            })?;
        rx.recv()
            .map_err(|_| BenchError::EndedDuringStartUp { what: SONAR_ARRAY })??;
        Some(h)
    } else {
        None
    };
    let srms = if cfg.srms.enabled {
        let (cfg, world, stop) = (cfg.clone(), world.srms, stop.clone());
        let (tx, rx) = std::sync::mpsc::channel();
        let h = std::thread::Builder::new()
            .name("plant-srms".into())
            .spawn(move || srms_arm(&cfg, &world, &stop, tx))
            .map_err(|source| BenchError::Thread {
                what: SRMS_ARM,
                source,
            })?;
        rx.recv()
            .map_err(|_| BenchError::EndedDuringStartUp { what: SRMS_ARM })??;
        Some(h)
    } else {
        None
    };
    let c = &cfg.conveyor;
    let mut cell =
        ConveyorCell::new(world.conveyor.params()).map_err(|source| BenchError::Model {
            part: "conveyor",
            source,
        })?;
    // Simulated hardware runs above the daemon and the drive: real hardware is not preempted by
    // the controller it serves.
    let mut rt = RtReport::default();
    setup_current_thread(priority_above(c.task.priority), None, 0, &mut rt);
    let node = IpcNode::open(&cfg.instance, ROLE)?;
    let mut sensors = node.publisher::<ConveyorSensors>(Plant::Conveyor, Channel::Sensors)?;
    let mut reports = node.subscriber::<ActuatorReport>(Plant::Conveyor, Channel::Reports)?;
    let period_ns = c.task.period_ns();
    let dt_s = period_ns as f64 * 1e-9;
    // Half a period before the daemon's deadlines (both on the CLOCK_MONOTONIC grid): each
    // sample is half a period old when the daemon reads it, whatever the wake-up jitter.
    let mut ticker = RealTicker::on_grid(period_ns, period_ns / 2);
    let mut stats = PlantStats::default();
    let silence_ns =
        u64::from(c.task.stale_after_periods + c.actuator.freshness_periods) * period_ns;
    let mut held = HeldReport::default();
    let mut faults = SensorFaults::new(world.conveyor.faults);
    let mut last_wake_ns: Option<u64> = None;
    let mut keep_up = KeepUp::default();
    while !stop.load(Ordering::Relaxed) {
        let tick = ticker.wait();
        // The physics runs in real time, up to the wake-up (a late wake-up, periods missed:
        // that time passed for the cell too), and the sample is stamped with that instant, not
        // the send's: the daemon's rate checks compare stamps, and a plant delayed between its
        // sample and its send must not make two samples look closer than they are.
        let physics_dt_s = match last_wake_ns {
            Some(t) => tick.wake_ns.saturating_sub(t) as f64 * 1e-9,
            None => dt_s,
        };
        last_wake_ns = Some(tick.wake_ns);
        let t0 = monotonic_ns();
        let u_v = if held.driving_at(tick.wake_ns, silence_ns, &mut stats.reports) {
            held.applied[0]
        } else {
            0.0
        };
        cell.step(u_v, physics_dt_s);
        let spent = monotonic_ns().saturating_sub(t0);
        if let Verdict::JustFellBehind { cost_ratio } =
            keep_up.add((physics_dt_s * 1e9) as u64, spent)
        {
            eprintln!("rtcd-plant: conveyor: the simulated cell cannot keep up with wall time: {cost_ratio:.2} s of work per simulated second, sustained; this run's figures are not valid");
        }
        let mut sample = conveyor_sample(&mut cell, held.seq);
        if faults.apply(tick.wake_ns, &mut sample) == Delivery::RepeatSequence {
            sensors.repeat_last_seq();
        }
        if sensors.send_sampled_at(sample, tick.wake_ns).is_ok() {
            stats.samples_published += 1;
        }
        held.take(&mut reports, monotonic_ns(), &mut stats.reports);
    }
    // Reports still queued when the stop came were delivered, not lost: take them into the count.
    held.take(&mut reports, monotonic_ns(), &mut stats.reports);
    stats.overruns = ticker.overruns();
    stats.keep_up = keep_up;
    stats.faults_injected = faults.injected_named();
    stats.final_table_x_m = cell.truth().table_x_m;
    stats.final_true_e_m = cell.truth().e_m;
    if let Some(h) = sonar {
        let (frames, errors) = h.join().unwrap_or((0, 1));
        stats.sonar_frames = frames;
        stats.sonar_errors = errors;
    }
    if let Some(h) = srms {
        stats.srms = h.join().ok();
    }
    rtcd::process::write_stats(stats_path, &stats).map_err(BenchError::Process)
}

/// The drives' newest report as a simulated plant holds it: what they applied, whether they
/// drive, and when it came. The reports are the simulated plant's only wire from the drives:
/// while they come late the output is held, as a drive's output stage holds it; once they have
/// been silent for longer than a working rtcd takes to reach the safe output (the daemon's
/// freshness budget on the plant's samples, `task.stale_after_periods`, then the drive's latch,
/// `actuator.freshness_periods`), the plant applies no drive output: between two hosts the link
/// is cut (and the drive beside the daemon has gone safe by then), on one host the drive died.
#[derive(Default)]
struct HeldReport {
    applied: [f64; 6],
    driving: bool,
    seq: u64,
    /// When the newest report was taken, ns (0: none yet).
    rx_ns: u64,
    /// Whether the reports are overdue now (an episode is counted once, at its start).
    overdue: bool,
}

/// What a plant counts of its drives' reports.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ReportCounts {
    pub reports_received: u64,
    pub report_gaps: u64,
    /// Episodes in which the reports stopped for longer than the daemon's freshness budget and
    /// the drive's latch together, so that the plant applied no drive output until they came
    /// again.
    pub report_timeouts: u64,
}

impl HeldReport {
    /// Takes the newest report, if one came, counting what was read.
    fn take(
        &mut self,
        reports: &mut rtcd_hal::ipc::IpcSubscriber<ActuatorReport>,
        now_ns: u64,
        counts: &mut ReportCounts,
    ) {
        if let Ok((Some(r), read)) = reports.read_latest() {
            counts.reports_received += read.taken as u64;
            counts.report_gaps += read.gaps;
            self.seq = r.header.seq;
            self.driving = r.state == actuator_state::DRIVING;
            self.applied.copy_from_slice(&r.applied[..6]);
            self.rx_ns = now_ns;
            self.overdue = false;
        }
    }

    /// Whether the drives drive now: they said so in their newest report, and that report is
    /// no older than `silence_ns`.
    fn driving_at(&mut self, now_ns: u64, silence_ns: u64, counts: &mut ReportCounts) -> bool {
        let overdue = self.rx_ns != 0 && now_ns.saturating_sub(self.rx_ns) > silence_ns;
        if overdue && !self.overdue {
            counts.report_timeouts += 1;
        }
        self.overdue = overdue;
        self.driving && !overdue
    }
}

/// Most periods one tick of the simulated arm integrates to catch up with wall time (about
/// 5 ms of work): a longer stall is caught up over the next ticks.
const MAX_CATCH_UP_PERIODS: u64 = 200;

/// The simulated arm: its physics integrated to each tick's deadline, however late the tick (the
/// real arm does not pause when a computer is late), with what the drives report as applied
/// (and their rate loop, see [`SimulatedArm`]); then the sensors' sample, stamped with the time
/// the physics stands at, and the next period integrated ahead.
fn srms_arm(
    cfg: &Config,
    world: &SrmsWorld,
    stop: &std::sync::atomic::AtomicBool,
    ready: std::sync::mpsc::Sender<Result<(), BenchError>>,
) -> SrmsPlantStats {
    let setup = (|| {
        let arm = SimulatedArm::new(cfg, world)?;
        let node = IpcNode::open(&cfg.instance, "plant-srms")?;
        let sensors = node.publisher::<SrmsSensors>(Plant::Srms, Channel::Sensors)?;
        let reports = node.subscriber::<ActuatorReport>(Plant::Srms, Channel::Reports)?;
        Ok::<_, BenchError>((arm, node, sensors, reports))
    })();
    let (mut arm, _node, mut sensors, mut reports) = match setup {
        Ok(s) => s,
        Err(e) => {
            let _ = ready.send(Err(e));
            return SrmsPlantStats::default();
        }
    };
    let _ = ready.send(Ok(()));
    let t = &cfg.srms.task;
    let period_ns = t.period_ns();
    let mut rt = RtReport::default();
    setup_current_thread(priority_above(t.priority), None, 0, &mut rt);
    let mut ticker = RealTicker::on_grid(period_ns, period_ns / 2);
    let mut stats = SrmsPlantStats::default();
    let mut cost = LatencyHistogram::default();
    let mut lag = LatencyHistogram::default();
    let mut keep_up = KeepUp::default();
    let mut held = HeldReport::default();
    let silence_ns =
        u64::from(t.stale_after_periods + cfg.srms.actuator.freshness_periods) * period_ns;
    let mut faults = SensorFaults::new(world.faults);
    // The time the arm's physics stands at, ns (CLOCK_MONOTONIC): the first tick's deadline.
    let mut physics_ns: Option<u64> = None;
    let mut failed = false;
    let mut integrate = |arm: &mut SimulatedArm,
                         applied: &[f64; 6],
                         driving: bool,
                         periods: u64,
                         stats: &mut SrmsPlantStats|
     -> bool {
        let t0 = monotonic_ns();
        if let Err(e) = arm.step(applied, driving, periods) {
            stats.integrator_failures += 1;
            eprintln!("rtcd-plant: srms: {e}; the simulated arm stops");
            return false;
        }
        let spent = monotonic_ns().saturating_sub(t0);
        cost.record_ns(spent / periods.max(1));
        if let Verdict::JustFellBehind { cost_ratio } = keep_up.add(periods * period_ns, spent) {
            eprintln!(
                "rtcd-plant: srms: the simulated arm cannot keep up with wall time: {cost_ratio:.2} s of work per simulated second, sustained; this run's figures are not valid"
            );
        }
        true
    };
    while !stop.load(Ordering::Relaxed) && !failed {
        let tick = ticker.wait();
        let at = *physics_ns.get_or_insert(tick.deadline_ns);
        let (due, owed) = periods_due(at, tick.deadline_ns, period_ns, MAX_CATCH_UP_PERIODS);
        if due > 0 {
            // A late tick: the periods it missed pass for the arm too, with what the drives
            // report now (they kept running while this process did not).
            held.take(&mut reports, tick.wake_ns, &mut stats.reports);
            let driving = held.driving_at(tick.wake_ns, silence_ns, &mut stats.reports);
            if !integrate(&mut arm, &held.applied, driving, due, &mut stats) {
                break;
            }
            stats.periods_caught_up += due;
        }
        let at = at + due * period_ns;
        physics_ns = Some(at);
        let mut sample = arm.sample(held.seq);
        if faults.apply(tick.wake_ns, &mut sample) == Delivery::RepeatSequence {
            sensors.repeat_last_seq();
        }
        // Stamped with the time its physics stands at: the deadline when caught up, earlier
        // (and then stale to the daemon, as it should be) while a long stall is caught up.
        lag.record_ns(monotonic_ns().saturating_sub(at));
        if sensors.send_sampled_at(sample, at).is_ok() {
            stats.samples_published += 1;
        }
        // What the drives applied (computed from an earlier sample: the daemon has not answered
        // this one yet), held over the coming period.
        held.take(&mut reports, monotonic_ns(), &mut stats.reports);
        // The coming period, ahead of its tick, unless a stall is still being caught up.
        if owed == 0 {
            let driving = held.driving_at(monotonic_ns(), silence_ns, &mut stats.reports);
            failed = !integrate(&mut arm, &held.applied, driving, 1, &mut stats);
            physics_ns = Some(at + period_ns);
        }
    }
    stats.overruns = ticker.overruns();
    stats.faults_injected = faults.injected_named();
    stats.step_cost = cost.percentiles();
    stats.physics_lag_at_send = lag.percentiles();
    stats.keep_up = keep_up;
    let simulated = (arm.time_s() / (period_ns as f64 * 1e-9)).round().max(1.0);
    stats.model_evals_per_period = arm.model_evals() as f64 / simulated;
    stats.final_theta_rad = arm.sample(0).theta_rad;
    stats.simulated_s = arm.time_s();
    stats
}

/// The simulated ultrasonic array: renders each ping straight into a loaned shared-memory frame
/// at the ping rate, with the configured reflectors and those of the intruder file.
fn sonar_array(
    cfg: &Config,
    scene: &SonarScene,
    stop: &std::sync::atomic::AtomicBool,
    ready: std::sync::mpsc::Sender<Result<(), BenchError>>,
) -> (u64, u64) {
    let setup = (|| {
        let array = SimulatedArray::new(scene)?;
        if array.frame_len() != SONAR_CHANNELS * SONAR_SAMPLES_PER_CHANNEL {
            return Err(BenchError::FrameSize {
                renders: array.frame_len(),
                holds: SONAR_CHANNELS * SONAR_SAMPLES_PER_CHANNEL,
            });
        }
        let node = IpcNode::open(&cfg.instance, "plant-sonar")?;
        let frames = node.publisher::<SonarFrame>(Plant::Sonar, Channel::Frames)?;
        Ok::<_, BenchError>((array, node, frames))
    })();
    let (mut array, _node, mut frames) = match setup {
        Ok(s) => s,
        Err(e) => {
            let _ = ready.send(Err(e));
            return (0, 1);
        }
    };
    let _ = ready.send(Ok(()));
    let mut rt = RtReport::default();
    setup_current_thread(cfg.sonar.priority, None, 0, &mut rt);
    let intruder_file = scene.intruder_file.as_ref().map(std::path::PathBuf::from);
    let mut ticker = RealTicker::new((1e9 / cfg.sonar.ping_rate_hz) as u64);
    let (mut sent, mut errors) = (0u64, 0u64);
    let mut ping = 0u64;
    let mut last_intruders = None;
    while !stop.load(Ordering::Relaxed) {
        ticker.wait();
        if let Some(path) = &intruder_file {
            match read_intruders(path) {
                Ok(list) => {
                    if last_intruders.as_ref() != Some(&list.len()) {
                        eprintln!(
                            "rtcd-plant: sonar scene: {} intruder(s) from {}",
                            list.len(),
                            path.display()
                        );
                        last_intruders = Some(list.len());
                    }
                    array.set_intruders(&list);
                }
                Err(e) => {
                    errors += 1;
                    eprintln!("rtcd-plant: {e}");
                }
            }
        }
        let mut result = Ok(());
        let sent_ok = frames.send_in_place(|f| {
            f.ping = ping;
            f.channels = SONAR_CHANNELS as u32;
            f.samples_per_channel = SONAR_SAMPLES_PER_CHANNEL as u32;
            result = array.render(ping, &mut f.samples).map(|air_c| {
                f.air_temperature_c = air_c;
            });
            // A ping that could not be rendered goes out silent (and counted as an error), never
            // holding the slot's earlier ping.
            if result.is_err() {
                f.samples.fill(0);
                f.air_temperature_c = rtcd_sim::sonar::SonarConfig::default().temperature_c;
            }
        });
        match (sent_ok, result) {
            (Ok(_), Ok(())) => sent += 1,
            _ => errors += 1,
        }
        ping += 1;
    }
    (sent, errors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_silent_drive_is_held_then_taken_as_gone_once_per_episode() {
        let mut held = HeldReport {
            applied: [2.5, 0.0, 0.0, 0.0, 0.0, 0.0],
            driving: true,
            seq: 1,
            rx_ns: 1_000_000,
            overdue: false,
        };
        let mut counts = ReportCounts::default();
        let silence_ns = 5_000_000;
        // Late, but within the silence: the output is held.
        assert!(held.driving_at(1_000_000 + silence_ns, silence_ns, &mut counts));
        assert_eq!(counts.report_timeouts, 0);
        // Silent past it: no drive output, counted once however long it lasts.
        let gone = 1_000_000 + silence_ns + 1;
        assert!(!held.driving_at(gone, silence_ns, &mut counts));
        assert!(!held.driving_at(gone + 1_000_000_000, silence_ns, &mut counts));
        assert_eq!(counts.report_timeouts, 1);
        // Never a report: not driving, and not a timeout.
        let mut none = HeldReport::default();
        assert!(!none.driving_at(gone, silence_ns, &mut counts));
        assert_eq!(counts.report_timeouts, 1);
    }
}
