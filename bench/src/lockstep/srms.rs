//! The SRMS task in lockstep against the simulated arm ([`SimulatedArm`]).
//!
//! Lockstep, each cycle at virtual time t_k: the arm's sample at t_k goes to the task; the task
//! runs read -> control -> safety -> publish; the drive logic takes the command and reports; the
//! arm integrates [t_k, t_k+1] with what the drives applied one cycle earlier. That is the
//! timing of the real-time processes (the plant integrates a period with the report it read
//! after its previous sample), and of the lab's "sampled, held, one cycle late" experiment.

use std::cell::Cell;
use std::rc::Rc;

use rtcd_control::mutip::TrackingFigures;
use rtcd_hal::device::Sink;
use rtcd_hal::inproc::{mailbox, MailReceiver, MailSender, VirtualClock};
use rtcd_hal::wire::{
    actuator_state, ActuatorCommand, ActuatorReport, SonarDetections, SrmsSensors,
};
use rtcd_sim::sonar::Reflector;

use super::audit::CommandAudit;
use super::harness::Lockstep;
use super::sonar::SonarLockstep;
use crate::config::World;
use crate::error::BenchError;
use crate::hardware::arm::SimulatedArm;
use crate::sensor_faults::{Delivery, SensorFaults};
use rtcd::config::Config;
use rtcd::drive::{CommandGuard, GuardParams};
use rtcd::scheduler::CycleHooks;
use rtcd::tasks::srms::{figures, SrmsRunFigures, SrmsTask, SrmsTaskParams, JOINTS};

/// The simulated side in lockstep: the arm and the drives.
pub struct SrmsSim {
    clock: VirtualClock,
    pub arm: SimulatedArm,
    pub drive: CommandGuard,
    sensors_tx: MailSender<SrmsSensors>,
    commands_rx: MailReceiver<ActuatorCommand>,
    reports_tx: MailSender<ActuatorReport>,
    report_seq: u64,
    /// What the drives applied last cycle (applied over this cycle's period).
    held: [f64; JOINTS],
    held_driving: bool,
    sonar: Option<SonarLockstep>,
    /// Integrator failures.
    pub step_errors: u64,
    /// A plant that stopped publishing (fault injection).
    pub mute_sensors: bool,
    /// The sensors' lies (the world's `[srms.faults]`).
    pub faults: SensorFaults<SrmsSensors>,
    /// What the drives were commanded, checked against the daemon's torque limit.
    pub audit: CommandAudit,
    torque_limit_nm: f64,
}

impl SrmsSim {
    /// Reflectors added to the sonar's fixed scene from the next ping on (an intruder).
    pub fn set_intruders(&mut self, intruders: &[Reflector]) {
        if let Some(s) = self.sonar.as_mut() {
            s.set_intruders(intruders);
        }
    }
}

impl CycleHooks for SrmsSim {
    fn before(&mut self, now_ns: u64) {
        self.clock.set(now_ns);
        if let Some(so) = self.sonar.as_mut() {
            so.tick(now_ns);
        }
        if !self.mute_sensors {
            let mut s = self.arm.sample(self.report_seq);
            if self.faults.apply(now_ns, &mut s) == Delivery::RepeatSequence {
                self.sensors_tx.repeat_last_seq();
            }
            let _ = self.sensors_tx.send(s);
        }
    }

    fn after(&mut self, now_ns: u64) {
        while let Some(cmd) = self.commands_rx.receive_one() {
            self.audit.check(&cmd, JOINTS, self.torque_limit_nm);
            self.drive.on_command(&cmd, now_ns);
        }
        self.drive.check_freshness(now_ns);
        let report = self.drive.report();
        if let Ok(h) = self.reports_tx.send(report) {
            self.report_seq = h.seq;
        }
        if self.arm.step(&self.held, self.held_driving, 1).is_err() {
            self.step_errors += 1;
        }
        self.held.copy_from_slice(&report.applied[..JOINTS]);
        self.held_driving = report.state == actuator_state::DRIVING;
    }
}

type LockstepTask = SrmsTask<
    MailReceiver<SrmsSensors>,
    MailSender<ActuatorCommand>,
    MailReceiver<ActuatorReport>,
    MailReceiver<SonarDetections>,
>;

/// The SRMS task in lockstep, driven cycle by cycle.
pub type SrmsLockstep = Lockstep<LockstepTask, SrmsSim>;

impl Lockstep<LockstepTask, SrmsSim> {
    pub fn new(cfg: &Config, world: &World, ring_records: usize) -> Result<Self, BenchError> {
        let p = SrmsTaskParams::from_config(cfg)?;
        let clock: VirtualClock = Rc::new(Cell::new(0));
        let (sensors_tx, sensors_rx) = mailbox::<SrmsSensors>(&clock);
        let (commands_tx, commands_rx) = mailbox::<ActuatorCommand>(&clock);
        let (reports_tx, reports_rx) = mailbox::<ActuatorReport>(&clock);
        let (detections_tx, detections_rx) = mailbox::<SonarDetections>(&clock);
        let sonar = SonarLockstep::new(cfg, &world.sonar, p.period_ns, detections_tx)?;
        let a = &cfg.srms.actuator;
        let drive = CommandGuard::new(GuardParams {
            channels: JOINTS as u32,
            output_limit: a.torque_limit_nm,
            deadline_ns: p.period_ns * a.freshness_periods as u64,
        });
        let task = SrmsTask::guarded(p, sensors_rx, commands_tx, reports_rx, detections_rx);
        let sim = SrmsSim {
            clock,
            arm: SimulatedArm::new(cfg, &world.srms)?,
            drive,
            sensors_tx,
            commands_rx,
            reports_tx,
            report_seq: 0,
            held: [0.0; JOINTS],
            held_driving: false,
            sonar,
            step_errors: 0,
            mute_sensors: false,
            faults: SensorFaults::new(world.srms.faults),
            audit: CommandAudit::default(),
            torque_limit_nm: cfg.srms.limits.torque_limit_nm,
        };
        Ok(Lockstep::from_parts(task, sim, p.period_ns, ring_records))
    }

    /// The manoeuvre's tracking measures (38) so far.
    pub fn tracking(&self) -> TrackingFigures {
        self.task.tracking()
    }
}

/// Runs the SRMS task in lockstep for `seconds` of virtual time with `cfg` (trace-less) and
/// returns its figures, the wall time and the integrator failures: what `rtcd-bench lockstep` prints
/// and what the demo compares its real-time run with.
pub fn run_for(
    cfg: &Config,
    world: &World,
    seconds: f64,
) -> Result<(SrmsRunFigures, f64, u64), BenchError> {
    let mut ls = SrmsLockstep::new(cfg, world, 1 << 12)?;
    let mut telemetry = ls.take_telemetry().ok_or(BenchError::NoTelemetry)?;
    let cycles = (seconds * 1e9 / cfg.srms.task.period_ns() as f64).round() as u64;
    let t0 = std::time::Instant::now();
    let mut left = cycles;
    while left > 0 {
        let n = left.min(2048);
        ls.run(n);
        left -= n;
        while telemetry.pop().is_some() {}
    }
    let wall_s = t0.elapsed().as_secs_f64();
    Ok((figures(&ls.task, cfg), wall_s, ls.sim.step_errors))
}

/// `rtcd-bench lockstep --plant srms`: `seconds` of virtual time, the trace, the figures (38) and the
/// speed.
pub fn cli(
    cfg: &Config,
    world: &World,
    seconds: f64,
    json: bool,
    trace_dir: Option<&std::path::Path>,
) -> i32 {
    use rtcd::process::{EXIT_CANTCREAT, EXIT_CONFIG};
    use rtcd::telemetry::writer::TraceWriter;
    let mut ls = match SrmsLockstep::new(cfg, world, 1 << 16) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("rtcd-bench lockstep: {e}");
            return EXIT_CONFIG;
        }
    };
    let cycles = (seconds * 1e9 / cfg.srms.task.period_ns() as f64).round() as u64;
    let (result, wall_s) = match ls.run_traced(cycles, 4_096, |consumer| {
        TraceWriter::srms(consumer, cfg, trace_dir)
    }) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("rtcd-bench lockstep: {e}");
            return EXIT_CANTCREAT;
        }
    };
    let fig = figures(&ls.task, cfg);
    let evals = ls.sim.arm.model_evals();
    if json {
        let out = serde_json::json!({
            "plant": "srms",
            "cycles": cycles,
            "virtual_s": seconds,
            "wall_s": wall_s,
            "times_real_time": seconds / wall_s,
            "model_evals_per_cycle": evals as f64 / cycles.max(1) as f64,
            "integrator_failures": ls.sim.step_errors,
            "srms": fig,
            "trace_records_dropped": result.records_dropped,
            "summary": result.summary,
        });
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    } else {
        println!(
            "lockstep srms: {cycles} cycles ({seconds} s virtual) in {wall_s:.3} s wall, {:.1}x real time, {:.1} model evaluations a cycle, {} integrator failures",
            seconds / wall_s,
            evals as f64 / cycles.max(1) as f64,
            ls.sim.step_errors
        );
        println!("  {}", fig.line());
        println!(
            "  protective stops {}, SafeStops {}; trace records dropped: {}{}",
            result.summary.protective_stops,
            result.summary.safe_stops,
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
    use rtcd::lifecycle::{State, StopCause};
    use rtcd::tasks::srms::mode;
    use rtcd::tasks::Task;
    use rtcd_hal::wire::command_mode;

    fn cfg(extra: &str) -> Config {
        Config::parse(&format!("[srms]\nenabled = true\n{extra}")).unwrap()
    }

    /// The whole manoeuvre in lockstep, with the peaks (release: `cargo test --release -p rtcd-bench
    /// --lib lockstep::srms::tests::whole_manoeuvre -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn whole_manoeuvre() {
        let cfg = cfg("");
        let mut ls = SrmsLockstep::new(&cfg, &World::default(), 1 << 16).unwrap();
        let mut c = ls.take_telemetry().unwrap();
        let t0 = std::time::Instant::now();
        let mut peak = [0.0f64; 8];
        let mut cost = rtcd::telemetry::summary::LatencyHistogram::default();
        let mut worst = (0u64, 0usize);
        for k in 0..11 {
            for j in 0..2000 {
                let t = std::time::Instant::now();
                ls.run(1);
                let ns = t.elapsed().as_nanos() as u64;
                cost.record_ns(ns);
                if ns > worst.0 {
                    worst = (ns, k * 2000 + j);
                }
            }
            for r in drain(&mut c) {
                for (p, v) in peak.iter_mut().zip(r.signals) {
                    *p = p.max(v.abs());
                }
            }
        }
        eprintln!(
            "wall {:.2} s, evals {} ({:.1}/cycle), errors {}",
            t0.elapsed().as_secs_f64(),
            ls.sim.arm.model_evals(),
            ls.sim.arm.model_evals() as f64 / 22000.0,
            ls.sim.step_errors
        );
        eprintln!("peaks {:?}", peak);
        eprintln!("cycle cost {:?}, worst {:?}", cost.percentiles(), worst);
        eprintln!("{}", figures(&ls.task, &cfg).line());
    }

    /// The plant silent for 50 ms in the middle of the manoeuvre (a stalled plant process, as
    /// the real-time test does with SIGSTOP), three times: one SafeStop for stale sensors each, a
    /// re-arm after the hold, and the manoeuvre completed with no other stop.
    #[test]
    fn stalls_mid_manoeuvre_are_one_safestop_each_and_the_arm_still_finishes() {
        let cfg = cfg("");
        let mut ls = SrmsLockstep::new(&cfg, &World::default(), 1 << 16).unwrap();
        let mut c = ls.take_telemetry().unwrap();
        let mut recs = Vec::new();
        // Stalls at 6 s, 11 s (the arm at its fastest) and 13.5 s: each a SafeStop and a re-arm.
        ls.run(6_000);
        recs.extend(drain(&mut c));
        ls.sim.mute_sensors = true;
        ls.run(50);
        ls.sim.mute_sensors = false;
        for cycles in [5_000, 2_000] {
            ls.run(cycles);
            recs.extend(drain(&mut c));
            ls.sim.mute_sensors = true;
            ls.run(50);
            ls.sim.mute_sensors = false;
        }
        let t_final = cfg.srms.control.t_final_s;
        // The rest of the manoeuvre, the re-arm's hold and ramp, and some holding.
        for _ in 0..40 {
            ls.run(1_000);
            recs.extend(drain(&mut c));
            if ls.task.progress_s() >= t_final && ls.task.mode() == mode::HOLDING {
                break;
            }
        }
        let causes: Vec<u8> = recs
            .iter()
            .filter(|r| r.stop_cause != 0)
            .map(|r| r.stop_cause)
            .collect();
        let faults: Vec<u8> = recs
            .iter()
            .filter(|r| r.fault != 0)
            .map(|r| r.fault)
            .take(5)
            .collect();
        let peak_rate = recs.iter().map(|r| r.signals[4]).fold(0.0, f64::max);
        eprintln!(
            "stall: stops {causes:?}, faults {faults:?}, peak joint rate {peak_rate:.3} rad/s, reached {:.2} s, {}",
            ls.task.progress_s(),
            figures(&ls.task, &cfg).line()
        );
        assert_eq!(
            causes,
            vec![StopCause::StaleSensors as u8; 3],
            "one SafeStop for each stall"
        );
        assert!(faults.is_empty(), "no fault after the re-arm: {faults:?}");
        assert_eq!(ls.task.progress_s(), t_final, "the manoeuvre completed");
        assert_eq!(ls.task.state(), State::Active);
    }

    #[test]
    fn two_runs_give_identical_traces() {
        let cfg = cfg("");
        let run = || {
            let mut ls = SrmsLockstep::new(&cfg, &World::default(), 1 << 12).unwrap();
            let mut c = ls.take_telemetry().unwrap();
            ls.run(1_500);
            (drain(&mut c), ls.tracking())
        };
        let (a, b) = (run(), run());
        assert_eq!(a.0.len(), 1_500);
        assert!(a.0 == b.0, "lockstep runs differ");
        assert_eq!(a.1, b.1);
        assert!(a.0.iter().any(|r| r.mode == mode::MANOEUVRE));
    }

    /// The drives' joint loop on at 2 rad/s. Its damping ratio is 0.2, not the key's default
    /// 1: the law drives the joints ahead of the rigid plan by the booms' deflection, and the
    /// loop's damping, pulling the joint rates back to the plan's, costs most of its tracking
    /// (at zeta 1 the tip is 14 mm off at t = 1 s and 37 mm off the halted reference in the
    /// stop, past both checks below).
    const JOINT_LOOP: &str =
        "[srms.control]\njoint_loop_omega_rad_s = 2.0\njoint_loop_zeta = 0.2\n";

    #[test]
    fn the_arm_follows_the_manoeuvre_and_a_stale_sensor_gives_safe_stop() {
        follows_the_manoeuvre_and_stops_on_a_stale_sensor(&cfg(""));
    }

    #[test]
    fn with_the_joint_loop_the_arm_follows_the_manoeuvre_and_a_stale_sensor_gives_safe_stop() {
        let cfg = cfg(JOINT_LOOP);
        assert!(cfg.srms.control.mutip().joint_loop.omega_rad_s > 0.0);
        follows_the_manoeuvre_and_stops_on_a_stale_sensor(&cfg);
    }

    fn follows_the_manoeuvre_and_stops_on_a_stale_sensor(cfg: &Config) {
        let mut ls = SrmsLockstep::new(cfg, &World::default(), 1 << 12).unwrap();
        let mut c = ls.take_telemetry().unwrap();
        ls.run(1_000);
        assert_eq!(ls.task.state(), State::Active);
        assert_eq!(ls.task.mode(), mode::MANOEUVRE);
        let recs = drain(&mut c);
        let last = recs.last().unwrap();
        // Moving along (37), on the reference within a centimetre, torques commanded.
        assert!(last.signals[0] > 0.9, "trajectory at {} s", last.signals[0]);
        assert!(
            last.signals[2] < 0.01,
            "position error {} m",
            last.signals[2]
        );
        assert!(last.signals[5] > 1_000.0, "torque {} N m", last.signals[5]);
        assert!(ls.sim.arm.joint_rate_max() > 1e-3);
        // The plant stops publishing: SafeStop within the staleness limit (5 periods), 0 N m.
        ls.sim.mute_sensors = true;
        ls.run(5);
        assert_eq!(ls.task.state(), State::Active, "not before the limit");
        ls.run(3);
        let recs = drain(&mut c);
        assert_eq!(ls.task.state(), State::SafeStop);
        let stop = recs.iter().find(|r| r.stop_cause != 0).unwrap();
        assert_eq!(stop.stop_cause, StopCause::StaleSensors as u8);
        assert!(
            recs.last().unwrap().cmd_seq > 0,
            "safe commands are published"
        );
        assert_eq!(ls.sim.drive.outputs(), [0.0; 6]);
        assert_eq!(ls.sim.drive.state(), actuator_state::SAFE_COMMANDED);
        let _ = command_mode::SAFE;
    }

    #[test]
    fn an_intruder_stops_the_arm_smoothly_and_a_clear_zone_resumes_the_manoeuvre() {
        stops_for_an_intruder_and_resumes(&cfg(""));
    }

    #[test]
    fn with_the_joint_loop_an_intruder_stops_the_arm_smoothly_and_a_clear_zone_resumes() {
        let cfg = cfg(JOINT_LOOP);
        assert!(cfg.srms.control.mutip().joint_loop.omega_rad_s > 0.0);
        stops_for_an_intruder_and_resumes(&cfg);
    }

    fn stops_for_an_intruder_and_resumes(cfg: &Config) {
        let mut ls = SrmsLockstep::new(cfg, &World::default(), 1 << 13).unwrap();
        let mut c = ls.take_telemetry().unwrap();
        ls.run(1_200);
        let before = drain(&mut c);
        assert!(before.iter().all(|r| r.mode != mode::PROTECTIVE_STOP));
        let s_in = ls.task.clock().s;
        ls.sim.set_intruders(&[Reflector {
            range_m: 1.0,
            bearing_rad: 0.05,
            strength: 200.0,
        }]);
        // Engages within two pings; the clock slows over stop_ramp_s (1 s) and halts.
        ls.run(3_500);
        let during = drain(&mut c);
        let first = during
            .iter()
            .position(|r| r.mode == mode::PROTECTIVE_STOP)
            .expect("the protective stop must engage");
        assert!(first <= 80, "engaged after {first} cycles");
        let stopping = &during[first..];
        assert!(stopping.iter().all(|r| r.mode == mode::PROTECTIVE_STOP));
        // The reference decelerates smoothly: the clock's rate never jumps, and the reference
        // position moves on by about half the ramp (no jump back or forward).
        let max_step = stopping
            .windows(2)
            .map(|w| (w[1].signals[1] - w[0].signals[1]).abs())
            .fold(0.0, f64::max);
        assert!(max_step < 2.0e-3, "rate changed by {max_step} in one cycle");
        let s_stop = ls.task.clock().s;
        assert!(
            s_stop - s_in > 0.3 && s_stop - s_in < 0.6,
            "the reference went on {} s",
            s_stop - s_in
        );
        assert_eq!(ls.task.clock().rate(), 0.0);
        assert_eq!(
            ls.task.state(),
            State::Active,
            "a protective stop is not a fault"
        );
        // The arm is brought to rest and holds its pose: the joint rates excited by the stop die
        // away to a tenth, the end effector stays within 2 cm of the halted reference. What is
        // left (about 1e-2 rad/s, 1e-4 rad) is a ~100 rad/s boom mode in the elbow's null motion
        // of the straight arm, which the Cartesian law cannot see this close to the start
        // singularity (`rtcd-lab reproduce damaren`: closed loop at rest on theta_n = 0.01,
        // +0.00 @ 101 rad/s with the gains at the arm's pose).
        let peak = stopping.iter().map(|r| r.signals[4]).fold(0.0, f64::max);
        let tail = &stopping[stopping.len() - 200..];
        let rest = tail.iter().map(|r| r.signals[4]).fold(0.0, f64::max);
        assert!(
            rest < 1.5e-2 && rest < peak / 10.0,
            "joint rates up to {rest} rad/s at the end of the stop (peak {peak})"
        );
        let e_max_m = stopping.iter().map(|r| r.signals[2]).fold(0.0, f64::max);
        assert!(e_max_m < 0.02, "the pose is held: {e_max_m} m off");
        // Clear: held for clear_ms (1 s), then the manoeuvre resumes from where it paused.
        ls.sim.set_intruders(&[]);
        ls.run(900);
        let held = drain(&mut c);
        assert!(
            held.iter().all(|r| r.mode == mode::PROTECTIVE_STOP),
            "resumed too early"
        );
        assert_eq!(ls.task.clock().s, s_stop);
        ls.run(1_500);
        let after = drain(&mut c);
        let resumed = after
            .iter()
            .position(|r| r.mode == mode::RESUMING)
            .expect("the manoeuvre must resume");
        assert!(
            after[resumed].signals[0] == s_stop,
            "resumes where it paused"
        );
        assert_eq!(after.last().unwrap().mode, mode::MANOEUVRE);
        assert!(ls.task.clock().s > s_stop + 0.5);
        assert_eq!(ls.sim.step_errors, 0);
    }
}
