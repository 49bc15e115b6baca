//! `rtcd-latency loop`: attaches to a running daemon as one more subscriber of its commands and
//! its actuators' reports (and the sonar's detections) and measures, per plant, the closed loop
//! from the plant's sensor stamp through the daemon's publish to the actuator's report of what it
//! applied, plus the daemon's wake-up latency and compute per cycle, from the stamps every
//! message carries. It reads; it never publishes, so the daemon runs exactly as without it.

use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Args;
use rtcd::telemetry::summary::{LatencyHistogram, Percentiles};
use rtcd_hal::device::GapCounter;
use rtcd_hal::ipc::{live_node_exists, IpcNode, IpcSubscriber};
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{ActuatorCommand, ActuatorReport, SonarDetections};
use serde::Serialize;

use crate::error::LatencyError;

#[derive(Args)]
pub struct LoopArgs {
    /// The daemon's instance (config key `instance`).
    #[arg(long, default_value = "main")]
    instance: String,
    /// How long to measure: 10s, 5m, or seconds.
    #[arg(short = 'D', long, default_value = "10s", value_parser = rtcd::cli::parse_duration)]
    duration: Duration,
    /// A servo plant's commands must arrive within this (2s, 500ms, or seconds), or the plant
    /// is reported absent.
    #[arg(long, default_value = "2s", value_parser = rtcd::cli::parse_duration)]
    wait: Duration,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

/// The budget for the daemon's added compute per cycle, at p99, as a share of the period.
const COMPUTE_BUDGET_OF_PERIOD: f64 = 0.01;

/// The servo plants whose command and report services the tool subscribes to.
const SERVO_PLANTS: [Plant; 2] = [Plant::Conveyor, Plant::Srms];

/// What one servo plant's stream of commands and reports adds up to.
#[derive(Default)]
pub struct LoopStats {
    wake: LatencyHistogram,
    compute: LatencyHistogram,
    sensor_to_publish: LatencyHistogram,
    publish_to_applied: LatencyHistogram,
    closed_loop: LatencyHistogram,
    commands: u64,
    reports: u64,
    command_gaps: GapCounter,
    report_gaps: GapCounter,
    /// The actuator's own count of commands missing from the sequence, first and last seen.
    actuator_gaps: Option<(u64, u64)>,
    period_ns: Option<u64>,
    last_deadline_ns: u64,
}

impl LoopStats {
    pub fn command(&mut self, c: &ActuatorCommand) {
        self.commands += 1;
        self.command_gaps.record(c.header.seq);
        if c.cycle_wake_ns != 0 && c.cycle_deadline_ns != 0 {
            self.wake
                .record_ns(c.cycle_wake_ns.saturating_sub(c.cycle_deadline_ns));
            self.compute
                .record_ns(c.header.stamp_ns.saturating_sub(c.cycle_wake_ns));
            // The period: the smallest deadline step seen (a skipped period makes a larger one).
            if self.last_deadline_ns != 0 && c.cycle_deadline_ns > self.last_deadline_ns {
                let step = c.cycle_deadline_ns - self.last_deadline_ns;
                self.period_ns = Some(self.period_ns.map_or(step, |p| p.min(step)));
            }
            self.last_deadline_ns = c.cycle_deadline_ns;
        }
        if c.sensor_stamp_ns != 0 {
            self.sensor_to_publish
                .record_ns(c.header.stamp_ns.saturating_sub(c.sensor_stamp_ns));
        }
    }

    pub fn report(&mut self, r: &ActuatorReport) {
        self.reports += 1;
        self.report_gaps.record(r.header.seq);
        let g = r.command_gaps;
        self.actuator_gaps = Some(self.actuator_gaps.map_or((g, g), |(first, _)| (first, g)));
        // A report applies a command only while driving or commanded safe; 0 stamps: latched.
        if r.cmd_stamp_ns != 0 {
            self.publish_to_applied
                .record_ns(r.header.stamp_ns.saturating_sub(r.cmd_stamp_ns));
        }
        if r.sensor_stamp_ns != 0 {
            self.closed_loop
                .record_ns(r.header.stamp_ns.saturating_sub(r.sensor_stamp_ns));
        }
    }

    pub fn figures(&self, plant: Plant) -> PlantLoop {
        let period_ns = self.period_ns.unwrap_or(0);
        let compute = self.compute.percentiles();
        PlantLoop {
            plant: plant.as_str(),
            period_us: period_ns as f64 / 1e3,
            commands: self.commands,
            reports: self.reports,
            commands_lost: self.command_gaps.gaps,
            reports_lost: self.report_gaps.gaps,
            actuator_command_gaps: self.actuator_gaps.map_or(0, |(a, b)| b.saturating_sub(a)),
            wakeup: self.wake.percentiles(),
            compute_p99_of_period: if period_ns > 0 {
                compute.p99_us * 1e3 / period_ns as f64
            } else {
                0.0
            },
            compute,
            sensor_to_publish: self.sensor_to_publish.percentiles(),
            publish_to_applied: self.publish_to_applied.percentiles(),
            closed_loop: self.closed_loop.percentiles(),
            closed_loop_over_one_period: self.closed_loop.count_above_ns(period_ns.max(1)),
            wakeup_over_one_period: self.wake.count_above_ns(period_ns.max(1)),
        }
    }
}

/// One servo plant's figures.
#[derive(Debug, Serialize)]
pub struct PlantLoop {
    pub plant: &'static str,
    pub period_us: f64,
    pub commands: u64,
    pub reports: u64,
    /// Missing from the sequence numbers this tool saw.
    pub commands_lost: u64,
    pub reports_lost: u64,
    /// The actuator's own gap count grew by this during the run.
    pub actuator_command_gaps: u64,
    /// The daemon's cycle: ticker deadline -> wake-up.
    pub wakeup: Percentiles,
    /// The daemon's cycle: wake-up -> command published (read, law, safety, publish).
    pub compute: Percentiles,
    pub compute_p99_of_period: f64,
    /// Plant's sensor stamp -> daemon's publish (sensor age at the tick plus compute).
    pub sensor_to_publish: Percentiles,
    /// Daemon's publish -> actuator's report of the applied output.
    pub publish_to_applied: Percentiles,
    /// Plant's sensor stamp -> actuator's report: the closed loop.
    pub closed_loop: Percentiles,
    /// Outliers, counted: samples longer than one period.
    pub closed_loop_over_one_period: u64,
    pub wakeup_over_one_period: u64,
}

/// The sonar's ping -> detections path.
#[derive(Debug, Serialize)]
pub struct SonarLoop {
    pub pings: u64,
    pub pings_lost: u64,
    pub detections: u64,
    /// Frame stamp (the ping) -> detections published.
    pub ping_to_detections: Percentiles,
}

#[derive(Debug, Serialize)]
struct LoopReport {
    instance: String,
    seconds: f64,
    plants: Vec<PlantLoop>,
    sonar: Option<SonarLoop>,
    compute_budget_of_period: f64,
}

struct Servo {
    plant: Plant,
    commands: IpcSubscriber<ActuatorCommand>,
    reports: IpcSubscriber<ActuatorReport>,
    stats: LoopStats,
}

pub fn run(a: LoopArgs) -> ExitCode {
    match measure(&a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rtcd-latency loop: {e}");
            rtcd::cli::exit_code(e.exit_code())
        }
    }
}

fn measure(a: &LoopArgs) -> Result<(), LatencyError> {
    let ipc = LatencyError::Attach;
    rtcd_hal::services::validate_instance(&a.instance)?;
    if !live_node_exists(&a.instance, rtcd_hal::services::DAEMON_ROLE).map_err(ipc)? {
        return Err(LatencyError::NoDaemon {
            instance: a.instance.clone(),
        });
    }
    let node = IpcNode::open(&a.instance, "latency-loop").map_err(ipc)?;
    let mut servos = Vec::new();
    for plant in SERVO_PLANTS {
        servos.push(Servo {
            plant,
            commands: node.subscriber(plant, Channel::Commands).map_err(ipc)?,
            reports: node.subscriber(plant, Channel::Reports).map_err(ipc)?,
            stats: LoopStats::default(),
        });
    }
    let mut sonar = node
        .subscriber::<SonarDetections>(Plant::Sonar, Channel::Detections)
        .map_err(ipc)?;
    let mut sonar_hist = LatencyHistogram::default();
    let (mut pings, mut detections) = (0u64, 0u64);

    let tty = std::io::stderr().is_terminal();
    let start = Instant::now();
    let end = start + a.duration;
    let mut next_progress = start + Duration::from_secs(1);
    let mut io_error = None;
    while Instant::now() < end {
        // Sleep on the first servo's command event; a short timeout keeps every buffer drained
        // well inside its 128 samples at 10 kHz.
        let _ = servos[0].commands.wait(Duration::from_millis(2));
        for s in servos.iter_mut() {
            loop {
                match s.commands.receive_one() {
                    Ok(Some(c)) => s.stats.command(&c),
                    Ok(None) => break,
                    Err(e) => {
                        io_error = Some(e);
                        break;
                    }
                }
            }
            loop {
                match s.reports.receive_one() {
                    Ok(Some(r)) => s.stats.report(&r),
                    Ok(None) => break,
                    Err(e) => {
                        io_error = Some(e);
                        break;
                    }
                }
            }
        }
        while let Ok(Some(d)) = sonar.receive_one() {
            pings += 1;
            detections += d.n as u64;
            sonar_hist.record_ns(d.header.stamp_ns.saturating_sub(d.frame_stamp_ns));
        }
        if let Some(e) = io_error.take() {
            return Err(LatencyError::ReadServices(e));
        }
        let now = Instant::now();
        if start.elapsed() >= a.wait && servos.iter().all(|s| s.stats.commands == 0) {
            return Err(LatencyError::NoCommands {
                instance: a.instance.clone(),
                wait_s: a.wait.as_secs_f64(),
            });
        }
        if tty && now >= next_progress {
            next_progress += Duration::from_secs(1);
            let mut line = format!(
                "\r{:5.1}/{:.0} s",
                start.elapsed().as_secs_f64(),
                a.duration.as_secs_f64()
            );
            for s in servos.iter().filter(|s| s.stats.commands > 0) {
                let f = s.stats.figures(s.plant);
                line += &format!(
                    "  {}: {} cmds, closed loop p50 {:.0} us p99 {:.0} us, compute p99 {:.1} us, lost {}",
                    f.plant,
                    f.commands,
                    f.closed_loop.p50_us,
                    f.closed_loop.p99_us,
                    f.compute.p99_us,
                    f.commands_lost + f.reports_lost
                );
            }
            let mut err = std::io::stderr();
            let _ = write!(err, "{line}\x1b[K");
            let _ = err.flush();
        }
    }
    if tty {
        eprintln!();
    }
    let report = LoopReport {
        instance: a.instance.clone(),
        seconds: start.elapsed().as_secs_f64(),
        plants: servos
            .iter()
            .filter(|s| s.stats.commands > 0)
            .map(|s| s.stats.figures(s.plant))
            .collect(),
        sonar: (pings > 0).then(|| SonarLoop {
            pings,
            pings_lost: sonar.gap_counter().gaps,
            detections,
            ping_to_detections: sonar_hist.percentiles(),
        }),
        compute_budget_of_period: COMPUTE_BUDGET_OF_PERIOD,
    };
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).unwrap_or_default()
        );
    } else {
        print_report(&report);
    }
    Ok(())
}

fn row(name: &str, p: &Percentiles) {
    println!(
        "  {name:<22} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
        p.count, p.p50_us, p.p90_us, p.p99_us, p.p999_us, p.p9999_us, p.max_us
    );
}

fn print_report(r: &LoopReport) {
    println!(
        "rtcd-latency loop: instance '{}', {:.1} s",
        r.instance, r.seconds
    );
    for p in &r.plants {
        println!(
            "{} at {:.0} Hz: {} commands, {} reports; lost: commands {}, reports {}, at the actuator {}",
            p.plant,
            1e6 / p.period_us.max(1e-9),
            p.commands,
            p.reports,
            p.commands_lost,
            p.reports_lost,
            p.actuator_command_gaps
        );
        println!(
            "  {:<22} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "us", "count", "p50", "p90", "p99", "p99.9", "p99.99", "max"
        );
        row("wake-up", &p.wakeup);
        row("compute", &p.compute);
        row("sensor -> publish", &p.sensor_to_publish);
        row("publish -> applied", &p.publish_to_applied);
        row("closed loop", &p.closed_loop);
        println!(
            "  compute p99 {:.2} % of the period (budget {:.0} %): {}; longer than a period: closed loop {}, wake-up {}",
            p.compute_p99_of_period * 100.0,
            r.compute_budget_of_period * 100.0,
            if p.compute_p99_of_period < r.compute_budget_of_period {
                "within"
            } else {
                "OVER"
            },
            p.closed_loop_over_one_period,
            p.wakeup_over_one_period
        );
    }
    if let Some(s) = &r.sonar {
        println!(
            "sonar: {} pings ({} lost), {} detections",
            s.pings, s.pings_lost, s.detections
        );
        row("ping -> detections", &s.ping_to_detections);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rtcd_hal::wire::Header;

    fn cmd(seq: u64, deadline: u64, wake: u64, sent: u64, sensor: u64) -> ActuatorCommand {
        ActuatorCommand {
            header: Header {
                seq,
                stamp_ns: sent,
            },
            sensor_stamp_ns: sensor,
            cycle_deadline_ns: deadline,
            cycle_wake_ns: wake,
            ..Default::default()
        }
    }

    #[test]
    fn stamps_become_segments_and_gaps_are_counted() {
        let mut s = LoopStats::default();
        // 1 kHz: deadlines 1 ms apart, wake 20 us late, publish 5 us after waking.
        for (i, seq) in [1u64, 2, 3, 5].iter().enumerate() {
            let d = 1_000_000 * (*seq);
            s.command(&cmd(*seq, d, d + 20_000, d + 25_000, d - 200_000));
            let r = ActuatorReport {
                header: Header {
                    seq: i as u64 + 1,
                    stamp_ns: d + 35_000,
                },
                cmd_stamp_ns: d + 25_000,
                sensor_stamp_ns: d - 200_000,
                command_gaps: if *seq == 5 { 1 } else { 0 },
                ..Default::default()
            };
            s.report(&r);
        }
        let f = s.figures(Plant::Conveyor);
        assert_eq!(f.commands, 4);
        assert_eq!(f.commands_lost, 1, "seq 4 never came");
        assert_eq!(f.reports_lost, 0);
        assert_eq!(f.actuator_command_gaps, 1);
        assert_eq!(f.period_us, 1000.0);
        assert!((f.wakeup.p50_us - 20.0).abs() < 0.1, "{:?}", f.wakeup);
        assert!((f.compute.p50_us - 5.0).abs() < 0.01, "{:?}", f.compute);
        assert!((f.sensor_to_publish.p50_us - 225.0).abs() < 0.5);
        assert!((f.publish_to_applied.p50_us - 10.0).abs() < 0.01);
        assert!((f.closed_loop.p50_us - 235.0).abs() < 0.5);
        assert!((f.compute_p99_of_period - 0.005).abs() < 1e-4);
        assert_eq!(f.closed_loop_over_one_period, 0);
    }

    #[test]
    fn a_latched_report_adds_no_latency_and_outliers_are_counted() {
        let mut s = LoopStats::default();
        s.report(&ActuatorReport::default());
        s.command(&cmd(1, 1_000_000, 1_010_000, 1_012_000, 900_000));
        s.command(&cmd(2, 2_000_000, 5_000_000, 5_002_000, 1_900_000));
        let f = s.figures(Plant::Srms);
        assert_eq!(f.closed_loop.count, 0);
        assert_eq!(f.publish_to_applied.count, 0);
        assert_eq!(f.wakeup.count, 2);
        assert_eq!(f.wakeup_over_one_period, 1, "a 3 ms late wake-up");
    }
}
