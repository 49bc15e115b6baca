//! Lockstep runs: the conveyor task against the simulated cell and the drive logic in one thread,
//! on a virtual clock. Same task code as in real time; only the ports and the clock differ.
//!
//! Each cycle at virtual time t: the plant samples its sensors at t and sends them; the task runs
//! read -> control -> safety -> publish; the drive takes the command and reports; the plant holds
//! the applied voltage from t to t + period.

use std::cell::Cell;
use std::rc::Rc;

use rtcd_hal::device::Sink;
use rtcd_hal::inproc::{mailbox, MailReceiver, MailSender, VirtualClock};
use rtcd_hal::wire::{
    rel_flags, ActuatorCommand, ActuatorReport, ConveyorSensors, SonarDetections,
};
use rtcd_sim::conveyor::{ConveyorCell, ConveyorTruth};
use rtcd_sim::sonar::Reflector;

use super::harness::Lockstep;
use crate::config::Config;
use crate::drive::{Drive, DriveParams};
use crate::scheduler::CycleHooks;
use crate::sensor_faults::{Send, SensorFaults};
use crate::tasks::conveyor::{ConveyorParams, ConveyorTask};

/// The simulated side: the cell and the drive.
pub struct ConveyorSim {
    clock: VirtualClock,
    cell: ConveyorCell,
    drive: Drive,
    dt_s: f64,
    sensors_tx: MailSender<ConveyorSensors>,
    commands_rx: MailReceiver<ActuatorCommand>,
    reports_tx: MailSender<ActuatorReport>,
    report_seq: u64,
    sonar: Option<SonarLockstep>,
    /// The sensors' lies (`[conveyor.plant.faults]`).
    pub faults: SensorFaults<ConveyorSensors>,
    /// What the drive was commanded, checked independently of the task.
    pub audit: CommandAudit,
    voltage_limit_v: f64,
}

/// Every command a simulated drive received, checked against its limit: the fault tests' proof
/// that nothing unsafe was published. Allocation-free.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CommandAudit {
    pub commands: u64,
    pub non_finite: u64,
    pub over_limit: u64,
    pub max_abs: f64,
}

impl CommandAudit {
    /// Records one command's first `channels` values against +-`limit`.
    pub fn check(&mut self, cmd: &ActuatorCommand, channels: usize, limit: f64) {
        self.commands += 1;
        for &v in cmd.values.iter().take(channels) {
            if !v.is_finite() {
                self.non_finite += 1;
            } else {
                if v.abs() > limit {
                    self.over_limit += 1;
                }
                self.max_abs = self.max_abs.max(v.abs());
            }
        }
    }

    /// Commands that were unsafe (non-finite or beyond the limit).
    pub fn unsafe_commands(&self) -> u64 {
        self.non_finite + self.over_limit
    }
}

/// The array and the sonar task in lockstep: a ping every `every` cycles, rendered and located.
pub struct SonarLockstep {
    array: crate::tasks::sonar::SimulatedArray,
    locator: crate::tasks::sonar::Locator,
    frame: Vec<i16>,
    every: u64,
    cycle: u64,
    ping: u64,
    tx: MailSender<SonarDetections>,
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

/// A plant sample as rtcd-plant sends it: shared by the lockstep backend and the plant process.
pub fn conveyor_sample(cell: &mut ConveyorCell, applied_report_seq: u64) -> ConveyorSensors {
    let r = cell.sense();
    let mut flags = 0;
    if cell.params().sensor_has_flag {
        flags |= rel_flags::FLAG_AVAILABLE;
        if r.rel_saturated {
            flags |= rel_flags::SATURATED;
        }
    }
    ConveyorSensors {
        belt_counts: r.belt_counts,
        table_counts: r.table_counts,
        rel_e_m: r.rel_e_m,
        rel_flags: flags,
        workpiece_count: r.workpiece_count,
        applied_report_seq,
        ..Default::default()
    }
}

impl SonarLockstep {
    /// The array and the beam former of `cfg.sonar` (None when it is disabled), pinging every
    /// `1 / ping_rate_hz` of a task with period `period_ns`, detections into `tx`.
    pub fn new(
        cfg: &Config,
        period_ns: u64,
        tx: MailSender<SonarDetections>,
    ) -> Result<Option<Self>, String> {
        if !cfg.sonar.enabled {
            return Ok(None);
        }
        let array = crate::tasks::sonar::SimulatedArray::new(&cfg.sonar)?;
        let frame = vec![0i16; array.frame_len()];
        Ok(Some(SonarLockstep {
            array,
            locator: crate::tasks::sonar::Locator::new()?,
            frame,
            every: ((1e9 / cfg.sonar.ping_rate_hz) as u64 / period_ns).max(1),
            cycle: 0,
            ping: 0,
            tx,
        }))
    }

    /// One cycle at `now_ns`: a ping rendered, located and published when one is due.
    pub fn tick(&mut self, now_ns: u64) {
        if self.cycle.is_multiple_of(self.every) {
            if self.array.render(self.ping, &mut self.frame).is_ok() {
                let mut msg = SonarDetections::default();
                if self
                    .locator
                    .locate(self.ping, now_ns, &self.frame, &mut msg)
                    .is_ok()
                {
                    let _ = self.tx.send(msg);
                }
            }
            self.ping += 1;
        }
        self.cycle += 1;
    }

    /// Reflectors added to the fixed scene from the next ping on.
    pub fn set_intruders(&mut self, intruders: &[Reflector]) {
        self.array.set_intruders(intruders);
    }
}

impl CycleHooks for ConveyorSim {
    fn before(&mut self, now_ns: u64) {
        self.clock.set(now_ns);
        if let Some(so) = self.sonar.as_mut() {
            so.tick(now_ns);
        }
        let mut s = conveyor_sample(&mut self.cell, self.report_seq);
        if self.faults.apply(now_ns, &mut s) == Send::RepeatSequence {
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
    pub fn new(cfg: &Config, ring_records: usize) -> Result<Self, String> {
        let c = &cfg.conveyor;
        let p = ConveyorParams::from_config(cfg)?;
        let clock: VirtualClock = Rc::new(Cell::new(0));
        let (sensors_tx, sensors_rx) = mailbox::<ConveyorSensors>(&clock);
        let (commands_tx, commands_rx) = mailbox::<ActuatorCommand>(&clock);
        let (reports_tx, reports_rx) = mailbox::<ActuatorReport>(&clock);
        let (detections_tx, detections_rx) = mailbox::<SonarDetections>(&clock);
        let sonar = SonarLockstep::new(cfg, p.period_ns, detections_tx)?;
        let cell =
            ConveyorCell::new(c.plant.params()).map_err(|e| format!("conveyor.plant: {e}"))?;
        let drive = Drive::new(DriveParams {
            channels: 1,
            output_limit: c.actuator.output_limit,
            deadline_ns: p.period_ns * c.actuator.freshness_periods as u64,
        });
        let task = ConveyorTask::guarded(p, sensors_rx, commands_tx, reports_rx, detections_rx)?;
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
            faults: SensorFaults::new(c.plant.faults),
            audit: CommandAudit::default(),
            voltage_limit_v: c.limits.voltage_limit_v,
        };
        Ok(Lockstep::from_parts(task, sim, p.period_ns, ring_records))
    }
}

/// `rtcd lockstep`: runs `seconds` of virtual time of each plant asked for (`plant`: "conveyor"
/// or "srms"; none: the conveyor, then the SRMS when it is enabled), prints each summary and the
/// speed. Without `seconds`: 10 s of the conveyor, the whole SRMS manoeuvre and 2 s of holding.
pub fn cli(
    seconds: Option<f64>,
    json: bool,
    config: Option<&std::path::Path>,
    trace_dir: Option<&std::path::Path>,
    plant: Option<&str>,
) -> i32 {
    use crate::config::EXIT_CONFIG;

    let cfg = match config {
        Some(p) => Config::load(p),
        None => Config::parse(crate::config::EXAMPLE),
    };
    let cfg = match cfg {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rtcd lockstep: {e}");
            return EXIT_CONFIG;
        }
    };
    if let Some(seconds) = seconds {
        if !(seconds.is_finite() && seconds > 0.0 && seconds <= 1e6) {
            eprintln!("rtcd lockstep: --seconds {seconds}: must be above 0 and at most 1e6");
            return EXIT_CONFIG;
        }
    }
    if let Some(d) = trace_dir {
        if let Err(e) = std::fs::create_dir_all(d) {
            eprintln!("rtcd lockstep: {}: {e}", d.display());
            return 73;
        }
    }
    let (conveyor, srms) = match plant {
        None => (true, cfg.srms.enabled),
        Some("conveyor") => (true, false),
        Some("srms") => (false, true),
        Some(other) => {
            eprintln!("rtcd lockstep: --plant {other}: must be 'conveyor' or 'srms'");
            return EXIT_CONFIG;
        }
    };
    if conveyor {
        let code = conveyor_cli(&cfg, seconds.unwrap_or(10.0), json, trace_dir);
        if code != 0 {
            return code;
        }
    }
    if srms {
        let s = seconds.unwrap_or(cfg.srms.control.t_final_s + 2.0);
        return super::srms::cli(&cfg, s, json, trace_dir);
    }
    0
}

fn conveyor_cli(
    cfg: &Config,
    seconds: f64,
    json: bool,
    trace_dir: Option<&std::path::Path>,
) -> i32 {
    use crate::config::EXIT_CONFIG;
    use crate::telemetry::writer::TraceWriter;
    let cfg = cfg.clone();
    let mut ls = match ConveyorLockstep::new(&cfg, 1 << 16) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("rtcd lockstep: {e}");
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
            eprintln!("rtcd lockstep: {e}");
            return 73;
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
    use crate::backend::harness::drain;
    use crate::lifecycle::State;
    use crate::tasks::Task;

    #[test]
    fn two_runs_give_identical_traces() {
        let cfg = Config::parse("").unwrap();
        let run = || {
            let mut ls = ConveyorLockstep::new(&cfg, 1 << 13).unwrap();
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
        let mut ls = ConveyorLockstep::new(&cfg, 1 << 14).unwrap();
        let mut c = ls.take_telemetry().unwrap();
        ls.run(1_900);
        let recs = drain(&mut c);
        assert_eq!(ls.task.state(), State::Active);
        assert!(recs
            .iter()
            .any(|r| r.mode == crate::telemetry::summary::conveyor_mode::TRACKING));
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
        let mut ls = ConveyorLockstep::new(&cfg, 1 << 14).unwrap();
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
        use crate::telemetry::summary::conveyor_mode;
        let cfg = Config::parse("[sonar]\nenabled = true\n").unwrap();
        let mut ls = ConveyorLockstep::new(&cfg, 1 << 15).unwrap();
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
