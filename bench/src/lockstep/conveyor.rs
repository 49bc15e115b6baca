//! Lockstep runs: the conveyor task against the simulated cell and the drive logic in one thread,
//! on a virtual clock. Same task code as in real time; only the ports and the clock differ.
//!
//! Each cycle at virtual time t: the plant samples its sensors at t and sends them; the task runs
//! read -> control -> safety -> publish; the drive takes the command and reports; the plant holds
//! the applied voltage from t to t + period.

use std::cell::Cell;
use std::rc::Rc;

use rtcd_hal::device::Sink;
use rtcd_hal::wire::{ActuatorCommand, ActuatorReport, ConveyorSensors, SonarDetections};
use rtcd_sim::conveyor::{ConveyorCell, ConveyorTruth};
use rtcd_sim::sonar::Reflector;

use super::audit::CommandAudit;
use super::harness::Lockstep;
use super::sonar::SonarLockstep;
use crate::config::World;
use crate::error::BenchError;
use crate::hardware::cell::conveyor_sample;
use crate::sensor_faults::{Delivery, SensorFaults};
use rtcd::config::Config;
use rtcd::drive::{CommandGuard, GuardParams};
use rtcd::scheduler::CycleHooks;
use rtcd::tasks::conveyor::{ConveyorParams, ConveyorTask};
use rtcd_hal::inproc::{mailbox, MailReceiver, MailSender, VirtualClock};

/// The simulated side: the cell and the drive.
pub struct ConveyorSim {
    clock: VirtualClock,
    cell: ConveyorCell,
    drive: CommandGuard,
    dt_s: f64,
    sensors_tx: MailSender<ConveyorSensors>,
    commands_rx: MailReceiver<ActuatorCommand>,
    reports_tx: MailSender<ActuatorReport>,
    report_seq: u64,
    sonar: Option<SonarLockstep>,
    /// The sensors' lies (the world's `[conveyor.faults]`).
    pub faults: SensorFaults<ConveyorSensors>,
    /// What the drive was commanded, checked independently of the task.
    pub audit: CommandAudit,
    voltage_limit_v: f64,
}

impl ConveyorSim {
    pub fn truth(&self) -> ConveyorTruth {
        self.cell.truth()
    }

    /// Reflectors added to the sonar's fixed scene from the next ping on (an intruder).
    pub fn set_intruders(&mut self, intruders: &[Reflector]) {
        if let Some(s) = self.sonar.as_mut() {
            s.set_intruders(intruders);
        }
    }
}

impl CycleHooks for ConveyorSim {
    fn before(&mut self, now_ns: u64) {
        self.clock.set(now_ns);
        if let Some(so) = self.sonar.as_mut() {
            so.tick(now_ns);
        }
        let mut s = conveyor_sample(&mut self.cell, self.report_seq);
        if self.faults.apply(now_ns, &mut s) == Delivery::RepeatSequence {
            self.sensors_tx.repeat_last_seq();
        }
        let _ = self.sensors_tx.send(s);
    }

    fn after(&mut self, now_ns: u64) {
        while let Some(cmd) = self.commands_rx.receive_one() {
            self.audit.check(&cmd, 1, self.voltage_limit_v);
            self.drive.on_command(&cmd, now_ns);
        }
        self.drive.check_freshness(now_ns);
        if let Ok(h) = self.reports_tx.send(self.drive.report()) {
            self.report_seq = h.seq;
        }
        let u = self.drive.outputs()[0];
        self.cell.step(u, self.dt_s);
    }
}

type LockstepTask = ConveyorTask<
    MailReceiver<ConveyorSensors>,
    MailSender<ActuatorCommand>,
    MailReceiver<ActuatorReport>,
    MailReceiver<SonarDetections>,
>;

/// A conveyor task in lockstep, driven cycle by cycle.
pub type ConveyorLockstep = Lockstep<LockstepTask, ConveyorSim>;

impl Lockstep<LockstepTask, ConveyorSim> {
    /// Builds the task and the simulated cell from a configuration; `ring_records` bounds the
    /// telemetry kept between drains.
    pub fn new(cfg: &Config, world: &World, ring_records: usize) -> Result<Self, BenchError> {
        let c = &cfg.conveyor;
        let p = ConveyorParams::from_config(cfg)?;
        let clock: VirtualClock = Rc::new(Cell::new(0));
        let (sensors_tx, sensors_rx) = mailbox::<ConveyorSensors>(&clock);
        let (commands_tx, commands_rx) = mailbox::<ActuatorCommand>(&clock);
        let (reports_tx, reports_rx) = mailbox::<ActuatorReport>(&clock);
        let (detections_tx, detections_rx) = mailbox::<SonarDetections>(&clock);
        let sonar = SonarLockstep::new(cfg, &world.sonar, p.period_ns, detections_tx)?;
        let cell =
            ConveyorCell::new(world.conveyor.params()).map_err(|source| BenchError::Model {
                part: "conveyor",
                source,
            })?;
        let drive = CommandGuard::new(GuardParams {
            channels: 1,
            output_limit: c.actuator.output_limit,
            deadline_ns: p.period_ns * c.actuator.freshness_periods as u64,
        });
        let task = ConveyorTask::guarded(p, sensors_rx, commands_tx, reports_rx, detections_rx)
            .map_err(BenchError::Task)?;
        let sim = ConveyorSim {
            clock,
            cell,
            drive,
            dt_s: p.period_ns as f64 * 1e-9,
            sensors_tx,
            commands_rx,
            reports_tx,
            report_seq: 0,
            sonar,
            faults: SensorFaults::new(world.conveyor.faults),
            audit: CommandAudit::default(),
            voltage_limit_v: c.limits.voltage_limit_v,
        };
        Ok(Lockstep::from_parts(task, sim, p.period_ns, ring_records))
    }
}

pub fn cli(
    cfg: &Config,
    world: &World,
    seconds: f64,
    json: bool,
    trace_dir: Option<&std::path::Path>,
) -> i32 {
    use rtcd::process::{EXIT_CANTCREAT, EXIT_CONFIG};
    use rtcd::telemetry::writer::TraceWriter;
    let cfg = cfg.clone();
    let mut ls = match ConveyorLockstep::new(&cfg, world, 1 << 16) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("rtcd-bench lockstep: {e}");
            return EXIT_CONFIG;
        }
    };
    let period_ns = cfg.conveyor.task.period_ns();
    let cycles = (seconds * 1e9 / period_ns as f64).round() as u64;
    let (result, wall_s) = match ls.run_traced(cycles, 16_384, |consumer| {
        TraceWriter::conveyor(consumer, &cfg, trace_dir)
    }) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("rtcd-bench lockstep: {e}");
            return EXIT_CANTCREAT;
        }
    };
    let speed = cycles as f64 / wall_s;
    let truth = ls.sim.truth();
    let out = serde_json::json!({
        "cycles": cycles,
        "virtual_s": seconds,
        "wall_s": wall_s,
        "cycles_per_s": speed,
        "times_real_time": seconds / wall_s,
        "trace_records_dropped": result.records_dropped,
        "final_true_e_m": truth.e_m,
        "summary": result.summary,
    });
    if json {
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    } else {
        println!(
            "lockstep: {cycles} cycles ({seconds} s virtual) in {wall_s:.3} s wall: {speed:.0} cycles/s, {:.0}x real time",
            seconds / wall_s
        );
        for (i, t) in result.summary.tracks.iter().enumerate() {
            println!(
                "  workpiece {}: settling {} s, peak |e| {:.3} mm",
                i + 1,
                t.settling_s.map_or("never".into(), |s| format!("{s:.3}")),
                t.peak_abs_e_m * 1e3
            );
        }
        println!(
            "  trace records dropped: {}{}",
            result.records_dropped,
            result
                .trace_path
                .as_ref()
                .map_or(String::new(), |p| format!(", trace in {}", p.display()))
        );
    }
    0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lockstep::harness::drain;
    use rtcd::lifecycle::State;
    use rtcd::tasks::Task;

    #[test]
    fn two_runs_give_identical_traces() {
        let cfg = Config::parse("").unwrap();
        let run = || {
            let mut ls = ConveyorLockstep::new(&cfg, &World::default(), 1 << 13).unwrap();
            let mut c = ls.take_telemetry().unwrap();
            ls.run(5_000);
            drain(&mut c)
        };
        let (a, b) = (run(), run());
        assert_eq!(a.len(), 5_000);
        assert!(a == b, "lockstep runs differ");
    }

    #[test]
    fn the_plant_becomes_active_and_tracks_a_workpiece() {
        let cfg = Config::parse("").unwrap();
        let mut ls = ConveyorLockstep::new(&cfg, &World::default(), 1 << 14).unwrap();
        let mut c = ls.take_telemetry().unwrap();
        ls.run(1_900);
        let recs = drain(&mut c);
        assert_eq!(ls.task.state(), State::Active);
        assert!(recs
            .iter()
            .any(|r| r.mode == rtcd::telemetry::summary::conveyor_mode::TRACKING));
        // The first workpiece passes at 0.5 s and is followed for 1.5 s: at 1.9 s the table is on it.
        let tr = ls.sim.truth();
        assert!(tr.e_m.abs() < 0.5e-3, "true error {} m", tr.e_m);
        assert!(
            tr.table_x_m > 0.2,
            "the table moved with the belt: {}",
            tr.table_x_m
        );
    }

    #[test]
    fn a_stop_request_publishes_safe_commands_then_shuts_down() {
        let cfg = Config::parse("").unwrap();
        let mut ls = ConveyorLockstep::new(&cfg, &World::default(), 1 << 14).unwrap();
        let mut c = ls.take_telemetry().unwrap();
        ls.run(1_000);
        ls.request_stop();
        ls.run(1_000);
        assert_eq!(ls.task.state(), State::Shutdown);
        let recs = drain(&mut c);
        let safe: Vec<_> = recs
            .iter()
            .filter(|r| r.state == State::SafeStop as u8 && r.cmd_seq > 0)
            .collect();
        // safe_stop_ms = 10 at 1 kHz: ten or eleven safe commands, and the drive applies zero.
        assert!(
            (10..=11).contains(&safe.len()),
            "{} safe commands",
            safe.len()
        );
        assert_eq!(ls.sim.drive.outputs(), [0.0]);
        assert!(recs.last().unwrap().state == State::Shutdown as u8);
    }

    #[test]
    fn an_echo_in_the_zone_stops_the_table_and_a_clear_zone_resumes_it() {
        use rtcd::telemetry::summary::conveyor_mode;
        let cfg = Config::parse("[sonar]\nenabled = true\n").unwrap();
        let mut ls = ConveyorLockstep::new(&cfg, &World::default(), 1 << 15).unwrap();
        let mut c = ls.take_telemetry().unwrap();
        // Tracking the first workpiece (0.5 s) at 0.2 m/s.
        ls.run(900);
        let before = drain(&mut c);
        assert!(before
            .iter()
            .all(|r| r.mode != conveyor_mode::PROTECTIVE_STOP));
        assert_eq!(before.last().unwrap().mode, conveyor_mode::TRACKING);
        let x0 = ls.sim.truth().table_x_m;
        // Somebody steps into the zone, 1 m in front of the array.
        ls.sim.set_intruders(&[Reflector {
            range_m: 1.0,
            bearing_rad: 0.05,
            strength: 200.0,
        }]);
        ls.run(400);
        let during = drain(&mut c);
        let first = during
            .iter()
            .position(|r| r.mode == conveyor_mode::PROTECTIVE_STOP)
            .expect("the protective stop must engage");
        // Within two pings (80 ms) of the intruder.
        assert!(first <= 80, "engaged after {first} cycles");
        let tr = ls.sim.truth();
        assert!(
            tr.table_v_m_per_s.abs() < 1e-3,
            "table still moving at {} m/s",
            tr.table_v_m_per_s
        );
        assert!(tr.table_x_m - x0 < 0.05, "the stop is controlled and short");
        assert_eq!(
            ls.task.state(),
            State::Active,
            "a protective stop is not a fault"
        );
        // The zone clears; after clear_ms (1 s) motion resumes (home first).
        ls.sim.set_intruders(&[]);
        ls.run(900);
        let held = drain(&mut c);
        assert!(
            held.iter()
                .all(|r| r.mode == conveyor_mode::PROTECTIVE_STOP),
            "resumed too early"
        );
        ls.run(300);
        let after = drain(&mut c);
        assert!(
            after.iter().any(|r| r.mode == conveyor_mode::RETURNING),
            "motion must resume"
        );
    }
}
