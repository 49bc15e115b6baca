//! The SRMS arm's task: Damaren's mu-tip controller moves the flexible arm and its 15-tonne
//! payload through the 20 s manoeuvre (37), then holds the final pose.
//!
//! What runs where (the lab's finding, `rtcd-lab reproduce damaren`): the continuous law's
//! closed loop has real poles near -3.2e3 and -3.8e4 rad/s for mu = 0.99, which a loop sampled at
//! 1 kHz, held and one cycle late cannot realise (it diverges within 10 ms). The variant that
//! tracks at 1 kHz runs the joint-rate part `-(1 - mu) J^T K_d J theta'` in the joint drives'
//! fast rate loop and samples the rest here: this task publishes
//! [`MuTip::outer_torque_to`], the drives add [`MuTip::inner_rate_torque`] (simulated as part of
//! the drive's own rate loop).
//!
//! Modes ([`mode`]): Waiting (not yet armed) -> Manoeuvre -> Holding (after T, the final pose).
//! The protective stop ([`ZoneGuard`], `[srms.protective_zone]`): while the zone is intruded or
//! the sonar is silent, the trajectory's clock slows to a halt over `stop_ramp_s` (the reference
//! decelerates smoothly, never jumps) and the controller holds the pose it stopped at; once the
//! zone has been clear for `clear_ms` the clock ramps back to speed (Resuming) and the manoeuvre
//! continues from where it paused. A re-arm after a SafeStop resumes the same way.
//!
//! Safety: sensor values finite, joints within their travel, joint rates and elastic deflections
//! within their limits, the torques finite and within the limit; stale sensors, a missing or
//! latched actuator, or a stop request move the plant to SafeStop (0 N m).

use rtcd_control::mutip::{
    share_of_move, time_along, MuTip, Reference, SrmsMeasurement, TrackingErrors, TrackingFigures,
};
use rtcd_hal::device::{Absent, Sink, Source};
use rtcd_hal::wire::{command_mode, ActuatorCommand, ActuatorReport, SonarDetections, SrmsSensors};

use super::Task;
use crate::config::{Config, ProtectiveZone, SrmsLimits};
use crate::lifecycle::{Publish, Seen, State, Supervisor, Timing};
use crate::rt::ticker::Tick;
use crate::safety::{
    check_range, jumped, limit_command, sample_interval_s, Fault, FrozenWatch, ZoneGuard,
};
pub use crate::telemetry::summary::srms_mode as mode;
use crate::telemetry::Record;

/// Names of the task's signals in the trace, in the order of `Record::signals`.
pub const SIGNAL_NAMES: &[&str] = &[
    "traj_s",
    "traj_rate",
    "e_pos_m",
    "e_att_rad",
    "joint_rate_max_rad_s",
    "tau_cmd_max_nm",
    "elastic_max",
    "tau_applied_max_nm",
    "tau_cmd_1_nm",
    "tau_cmd_2_nm",
    "tau_cmd_3_nm",
    "tau_cmd_4_nm",
    "tau_cmd_5_nm",
    "tau_cmd_6_nm",
    "path_d_m",
    "path_m",
];

/// Joints, and torque channels of a command.
pub const JOINTS: usize = 6;

/// Resolution of the joint angle encoders, rad (a 26-bit absolute encoder: 9.4e-8 rad).
pub const JOINT_ANGLE_QUANTUM_RAD: f64 = 1e-7;

/// The configured law (one place: the task, the lockstep backend and the simulated drives build
/// it here).
pub fn build_law(cfg: &Config) -> Result<MuTip, String> {
    MuTip::new(cfg.srms.control.mutip()).map_err(|e| format!("srms.control: {e}"))
}

/// Everything the cycle needs, copied in (reloadable).
#[derive(Debug, Clone, Copy)]
pub struct SrmsTaskParams {
    pub period_ns: u64,
    pub stale_after_ns: u64,
    pub actuator_timeout_ns: u64,
    pub timing: Timing,
    pub law: MuTip,
    pub limits: SrmsLimits,
    pub stop_ramp_s: f64,
    /// The sonar-guarded zone (enabled only when the sonar is).
    pub zone: ProtectiveZone,
}

impl SrmsTaskParams {
    /// Builds the law (gains (34) at the terminal pose: start-up or reload, never the cycle).
    pub fn from_config(cfg: &Config) -> Result<Self, String> {
        let s = &cfg.srms;
        let period_ns = s.task.period_ns();
        Ok(Self {
            period_ns,
            stale_after_ns: period_ns * s.task.stale_after_periods as u64,
            actuator_timeout_ns: s.task.actuator_timeout_ms as u64 * 1_000_000,
            timing: Timing {
                rearm_after_ns: s.task.rearm_after_ms as u64 * 1_000_000,
                safe_stop_ns: s.task.safe_stop_ms as u64 * 1_000_000,
            },
            law: build_law(cfg)?,
            limits: s.limits,
            stop_ramp_s: s.control.stop_ramp_s,
            zone: ProtectiveZone {
                enabled: s.protective_zone.enabled && cfg.sonar.enabled,
                ..s.protective_zone
            },
        })
    }
}

/// The trajectory's clock: time `s` along (37), advancing at `rate` in [0, 1]. The rate follows
/// a smooth-step of a phase that moves at 1/`ramp_s` towards 0 (stop) or 1 (go), so the
/// reference's speed and acceleration are continuous through a stop and a resume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryClock {
    pub s: f64,
    phase: f64,
}

impl TrajectoryClock {
    fn rate_of(phase: f64) -> f64 {
        phase * phase * (3.0 - 2.0 * phase)
    }

    pub fn rate(&self) -> f64 {
        Self::rate_of(self.phase)
    }

    /// Advances by `dt_s` towards running (`go`) or halted; returns `(rate, rate_dot)` at the
    /// start of the step (what the reference of this cycle uses).
    fn advance(&mut self, dt_s: f64, ramp_s: f64, go: bool) -> (f64, f64) {
        let dir = if go { 1.0 } else { -1.0 };
        let moving = (go && self.phase < 1.0) || (!go && self.phase > 0.0);
        let p = self.phase;
        let rate = Self::rate_of(p);
        let rate_dot = if moving {
            6.0 * p * (1.0 - p) * dir / ramp_s
        } else {
            0.0
        };
        let next = (p + dir * dt_s / ramp_s).clamp(0.0, 1.0);
        // The trapezoid of the rate over the step.
        self.s += 0.5 * (rate + Self::rate_of(next)) * dt_s;
        self.phase = next;
        (rate, rate_dot)
    }
}

pub struct SrmsTask<S, C, R, D = Absent> {
    sensors: S,
    commands: C,
    reports: R,
    detections: D,
    guard: ZoneGuard,
    p: SrmsTaskParams,
    life: Supervisor,
    stop_requested: bool,
    last: SrmsSensors,
    last_rx_ns: u64,
    sensor_gaps: u64,
    report: ActuatorReport,
    report_rx_ns: u64,
    mode: u8,
    mode_since_ns: u64,
    armed_once: bool,
    /// The tip's position when the manoeuvre started, m (the trace's path measures).
    start_pos_m: Option<[f64; 3]>,
    /// The manoeuvre as first armed: its start and length. A re-arm plans the rest anew
    /// (`replanned_t_final_s`); progress is still measured along this one.
    origin_rad: Option<[f64; JOINTS]>,
    t_final_orig_s: f64,
    replanned_t_final_s: Option<f64>,
    start_rate_rad_s: [f64; JOINTS],
    /// After a re-arm the law's torque is blended in over `stop_ramp_s` (0 -> 1): the braked arm
    /// may sit far from the reference, and a step of the feedback torque would spin the light
    /// wrist joints up past their rate limit within milliseconds.
    torque_blend: f64,
    clock: TrajectoryClock,
    tau_nm: [f64; JOINTS],
    errors: TrackingErrors,
    /// The joint angles must move while their rates say so.
    theta_watch: FrozenWatch<[f64; JOINTS]>,
    /// The newest sample that passed every check: what a jump is measured from.
    last_good: SrmsSensors,
}

impl<S, C, R> SrmsTask<S, C, R, Absent>
where
    S: Source<SrmsSensors>,
    C: Sink<ActuatorCommand>,
    R: Source<ActuatorReport>,
{
    pub fn new(p: SrmsTaskParams, sensors: S, commands: C, reports: R) -> Self {
        SrmsTask::guarded(p, sensors, commands, reports, Absent)
    }
}

fn measurement(s: &SrmsSensors) -> SrmsMeasurement {
    SrmsMeasurement {
        theta_rad: s.theta_rad,
        theta_dot_rad_s: s.theta_dot_rad_s,
        rho: s.ee_pose_m_rad,
        rho_dot: s.ee_rate_m_s_rad_s,
        q_e: s.elastic_m_rad,
    }
}

fn amax(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, x| a.max(x.abs()))
}

impl<S, C, R, D> SrmsTask<S, C, R, D>
where
    S: Source<SrmsSensors>,
    C: Sink<ActuatorCommand>,
    R: Source<ActuatorReport>,
    D: Source<SonarDetections>,
{
    /// A task whose arm stops under control while the sonar sees an echo in the zone.
    pub fn guarded(p: SrmsTaskParams, sensors: S, commands: C, reports: R, detections: D) -> Self {
        Self {
            sensors,
            commands,
            reports,
            detections,
            guard: ZoneGuard::new(p.zone),
            p,
            life: Supervisor::default(),
            stop_requested: false,
            last: SrmsSensors::default(),
            last_rx_ns: 0,
            sensor_gaps: 0,
            report: ActuatorReport::default(),
            report_rx_ns: 0,
            mode: mode::WAITING,
            mode_since_ns: 0,
            armed_once: false,
            start_pos_m: None,
            origin_rad: None,
            t_final_orig_s: 0.0,
            replanned_t_final_s: None,
            start_rate_rad_s: [0.0; JOINTS],
            torque_blend: 1.0,
            clock: TrajectoryClock { s: 0.0, phase: 0.0 },
            tau_nm: [0.0; JOINTS],
            errors: TrackingErrors::default(),
            theta_watch: FrozenWatch::default(),
            last_good: SrmsSensors::default(),
        }
    }

    pub fn epoch(&self) -> u32 {
        self.life.epoch()
    }

    pub fn mode(&self) -> u8 {
        self.mode
    }

    /// The trajectory's clock: where along (37) the reference is.
    pub fn clock(&self) -> TrajectoryClock {
        self.clock
    }

    /// How far along the manoeuvre as first armed the reference is, s in `[0, T]` (T once it
    /// is complete): the trajectory's clock until a re-arm plans the rest anew, then the
    /// original's time nearest the new plan's reference.
    pub fn progress_s(&self) -> f64 {
        let Some(origin) = self.origin_rad else {
            return 0.0;
        };
        if self.replanned_t_final_s.is_none() {
            return self.clock.s.min(self.t_final_orig_s);
        }
        let (theta_d, _) = self.p.law.desired_joints(self.clock.s);
        time_along(
            &origin,
            &self.p.law.config().theta_final_rad,
            self.t_final_orig_s,
            &theta_d,
        )
    }

    /// The tracking measures (38) so far, over the manoeuvre's part run (t <= T).
    pub fn tracking(&self) -> TrackingFigures {
        self.errors.figures()
    }

    fn set_mode(&mut self, m: u8, now_ns: u64) {
        if self.mode != m {
            self.mode = m;
            self.mode_since_ns = now_ns;
        }
    }

    /// Safety on the sample (`prev`: the newest sample that passed).
    fn check_sensors(&mut self, s: &SrmsSensors, prev: &SrmsSensors) -> Fault {
        if s.validate().is_err() {
            return Fault::NonFiniteSensor;
        }
        let l = self.p.limits;
        // Angles may not move further between two samples than the rate limit allows (a
        // restarted plant, whose sequence starts again, may start anywhere).
        if prev.header.seq != 0 && s.header.seq > prev.header.seq {
            let dt_s = sample_interval_s(s.header, prev.header, self.p.period_ns);
            let jump = (0..JOINTS).any(|j| {
                jumped(
                    prev.theta_rad[j],
                    s.theta_rad[j],
                    dt_s,
                    l.joint_rate_limit_rad_s,
                    JOINT_ANGLE_QUANTUM_RAD,
                )
            });
            if jump {
                return Fault::SensorJump;
            }
        } else {
            self.theta_watch.reset();
        }
        for &th in &s.theta_rad {
            if let Err(f) = check_range(
                th,
                -l.joint_limit_rad,
                l.joint_limit_rad,
                Fault::OutOfTravel,
            ) {
                return f;
            }
        }
        let r = l.joint_rate_limit_rad_s;
        for &w in &s.theta_dot_rad_s {
            if let Err(f) = check_range(w, -r, r, Fault::SensorOutOfRange) {
                return f;
            }
        }
        let e = l.elastic_limit;
        for &q in &s.elastic_m_rad {
            if let Err(f) = check_range(q, -e, e, Fault::SensorOutOfRange) {
                return f;
            }
        }
        let rate = s.theta_dot_rad_s.iter().fold(0.0f64, |m, w| m.max(w.abs()));
        if self.theta_watch.frozen(
            s.theta_rad,
            s.header.stamp_ns,
            rate,
            JOINT_ANGLE_QUANTUM_RAD,
        ) {
            return Fault::FrozenSensor;
        }
        self.last_good = *s;
        Fault::None
    }
}

impl<S, C, R, D> Task for SrmsTask<S, C, R, D>
where
    S: Source<SrmsSensors>,
    C: Sink<ActuatorCommand>,
    R: Source<ActuatorReport>,
    D: Source<SonarDetections>,
{
    type Params = SrmsTaskParams;

    fn cycle(&mut self, tick: &Tick, rec: &mut Record) {
        let now = tick.wake_ns;
        let dt_s = self.p.period_ns as f64 * 1e-9 * (1 + tick.skipped) as f64;
        // Read.
        let mut fault = Fault::None;
        let mut fresh = false;
        if let Ok((Some(s), stats)) = self.sensors.read_latest() {
            self.sensor_gaps += stats.gaps;
            if s.header.seq != self.last.header.seq {
                fresh = true;
                self.last = s;
                self.last_rx_ns = now;
            } else if s.header.stamp_ns != self.last.header.stamp_ns {
                fault = Fault::StuckSequence;
            }
        }
        // A report that does not validate is not the drives' word (see the conveyor task).
        if let Ok((Some(r), _)) = self.reports.read_latest() {
            if r.validate(JOINTS as u32).is_ok() {
                self.report = r;
                self.report_rx_ns = now;
            }
        }
        let s = self.last;
        if fresh && fault == Fault::None {
            let good = self.last_good;
            fault = self.check_sensors(&s, &good);
        }
        let sensors_fresh = self.last_rx_ns != 0
            && now.saturating_sub(self.last.header.stamp_ns) <= self.p.stale_after_ns;
        let m = measurement(&s);
        if fresh && fault == Fault::None && !self.armed_once {
            // The manoeuvre starts where the arm is when it is first armed.
            self.p.law.set_start(s.theta_rad);
        }

        // The sonar's verdict on the protective zone.
        let detections = match self.detections.read_latest() {
            Ok((msg, _)) => msg,
            Err(_) => None,
        };
        let zone_occupied = self.guard.must_stop(now, detections.as_ref());

        // The reference: the trajectory's clock runs only while Active.
        let s_now = self.clock.s;
        let (rate, rate_dot) = if self.life.state() == State::Active {
            let rr = self.clock.advance(dt_s, self.p.stop_ramp_s, !zone_occupied);
            let t_final = self.p.law.config().t_final_s;
            let next_mode = if zone_occupied {
                mode::PROTECTIVE_STOP
            } else if self.clock.rate() < 1.0 {
                mode::RESUMING
            } else if self.clock.s >= t_final {
                mode::HOLDING
            } else {
                mode::MANOEUVRE
            };
            self.set_mode(next_mode, now);
            rr
        } else {
            (0.0, 0.0)
        };
        let reference: Reference = self.p.law.reference(s_now, rate, rate_dot);

        // Control: a new sample gives a new torque; a missed one holds the last (a zero-order
        // hold; a sample stale past the limit stops the plant below).
        if fresh && fault == Fault::None {
            self.tau_nm = self.p.law.outer_torque_to(&reference, &m);
        } else if fault != Fault::None {
            self.tau_nm = [0.0; JOINTS];
        }
        // Safety on the command.
        let mut tau = [0.0; JOINTS];
        for (out, raw) in tau.iter_mut().zip(self.tau_nm) {
            match limit_command(raw, self.p.limits.torque_limit_nm) {
                Ok(v) => *out = v,
                Err(f) => {
                    fault = f;
                }
            }
        }
        if fault == Fault::NonFiniteCommand {
            tau = [0.0; JOINTS];
            self.tau_nm = tau;
        }

        // The manoeuvre's tracking measures (38), over t <= T while the arm is driven.
        if self.life.state() == State::Active
            && fresh
            && fault == Fault::None
            && s_now <= self.p.law.config().t_final_s
        {
            self.errors.add(
                dt_s,
                &m.rho,
                &m.rho_dot,
                &reference.rho_d,
                &reference.rho_d_dot,
                &tau,
            );
        }

        // Lifecycle.
        let step = self.life.step(
            now,
            &Seen {
                sensors_fresh,
                report: &self.report,
                report_rx_ns: self.report_rx_ns,
                actuator_timeout_ns: self.p.actuator_timeout_ns,
                fault: fault != Fault::None,
                stop_requested: self.stop_requested,
            },
            &self.p.timing,
        );
        if let Some(cause) = step.stop_cause {
            rec.stop_cause = cause as u8;
            // The reference waits where it was; a re-arm ramps it back to speed.
            self.clock.phase = 0.0;
        }
        if step.armed() {
            if self.armed_once {
                self.set_mode(mode::RESUMING, now);
                self.torque_blend = 0.0;
                // The braked arm went on from where its reference paused: a 15 t payload on
                // flexible booms coasts, and its joints do not keep to the path. Pulling it
                // back to the paused reference spun the wrist past its rate limit, so the rest
                // of the manoeuvre is planned anew from where the joints are, at rest, over
                // the original's time for the share of the move left (at least a quarter of
                // it, which bounds the new plan's accelerations).
                if self.clock.s < self.p.law.config().t_final_s {
                    if let Some(origin) = self.origin_rad {
                        // From the joints whose rigid pose is where the law's output (the tip,
                        // booms bent) stands: the new plan starts without an error to pull.
                        let (start, start_rate) = self
                            .p
                            .law
                            .bumpless_start(&m)
                            .unwrap_or((s.theta_rad, [0.0; JOINTS]));
                        let done =
                            share_of_move(&origin, &self.p.law.config().theta_final_rad, &start)
                                .clamp(0.0, 1.0);
                        let t = self.t_final_orig_s * (1.0 - done).max(0.25);
                        if self.p.law.replan(start, start_rate, t).is_ok() {
                            self.replanned_t_final_s = Some(t);
                            self.start_rate_rad_s = start_rate;
                            // At full rate at once: the plan starts at the arm's own motion.
                            self.clock = TrajectoryClock { s: 0.0, phase: 1.0 };
                        }
                    }
                }
            } else {
                // The first arming starts the manoeuvre at once: (37) starts at rest.
                self.armed_once = true;
                self.start_pos_m = Some([m.rho[0], m.rho[1], m.rho[2]]);
                self.origin_rad = Some(self.p.law.config().theta0_rad);
                self.t_final_orig_s = self.p.law.config().t_final_s;
                self.clock = TrajectoryClock { s: 0.0, phase: 1.0 };
                self.set_mode(mode::MANOEUVRE, now);
            }
        }

        // Publish.
        let publish = self.life.state().publishes();
        let drive = publish == Publish::Drive;
        if drive && self.torque_blend < 1.0 {
            let b = TrajectoryClock::rate_of(self.torque_blend);
            for t in tau.iter_mut() {
                *t *= b;
            }
            self.torque_blend = (self.torque_blend + dt_s / self.p.stop_ramp_s).min(1.0);
        }
        if publish != Publish::Nothing {
            let mut cmd = ActuatorCommand {
                mode: if drive {
                    command_mode::DRIVE
                } else {
                    command_mode::SAFE
                },
                arm_epoch: self.life.epoch(),
                n_channels: JOINTS as u32,
                sensor_seq: s.header.seq,
                sensor_stamp_ns: s.header.stamp_ns,
                cycle_deadline_ns: tick.deadline_ns,
                cycle_wake_ns: tick.wake_ns,
                ..Default::default()
            };
            if drive {
                cmd.values[..JOINTS].copy_from_slice(&tau);
            }
            if let Ok(h) = self.commands.send(cmd) {
                rec.cmd_seq = h.seq;
                rec.cmd_stamp_ns = h.stamp_ns;
            }
        }

        let mut e_pos = 0.0;
        let mut e_att = 0.0;
        for i in 0..3 {
            e_pos += (m.rho[i] - reference.rho_d[i]).powi(2);
            e_att += rtcd_control::mutip::wrap_angle(m.rho[3 + i] - reference.rho_d[3 + i]).powi(2);
        }
        rec.state = self.life.state() as u8;
        rec.fault = fault as u8;
        rec.mode = self.mode;
        rec.sensor_fresh = fresh;
        rec.sensor_seq = s.header.seq;
        rec.sensor_stamp_ns = s.header.stamp_ns;
        rec.sensor_gaps = self.sensor_gaps;
        rec.note_report(&self.report);
        rec.arm_epoch = self.life.epoch();
        let commanded = if drive { tau } else { [0.0; JOINTS] };
        let mut path_d = 0.0;
        let mut path = 0.0;
        if let Some(p0) = self.start_pos_m {
            for (i, p0_i) in p0.iter().enumerate() {
                path_d += (reference.rho_d[i] - p0_i).powi(2);
                path += (m.rho[i] - p0_i).powi(2);
            }
        }
        rec.signals[..8].copy_from_slice(&[
            s_now,
            rate,
            e_pos.sqrt(),
            e_att.sqrt(),
            amax(&s.theta_dot_rad_s),
            amax(&commanded),
            amax(&s.elastic_m_rad),
            amax(&self.report.applied[..JOINTS]),
        ]);
        rec.signals[8..8 + JOINTS].copy_from_slice(&commanded);
        rec.signals[8 + JOINTS] = path_d.sqrt();
        rec.signals[9 + JOINTS] = path.sqrt();
    }

    fn state(&self) -> State {
        self.life.state()
    }

    fn request_stop(&mut self) {
        self.stop_requested = true;
    }

    fn note_actuator_gone(&mut self, gone_ns: u64) {
        self.life.note_actuator_gone(gone_ns);
    }

    fn set_params(&mut self, p: SrmsTaskParams) {
        // The manoeuvre keeps its start (and a re-armed plant its new plan).
        let start = self.p.law.config().theta0_rad;
        self.guard.set_zone(p.zone);
        self.p = p;
        self.p.law.set_start(start);
        if let Some(t) = self.replanned_t_final_s {
            let _ = self.p.law.replan(start, self.start_rate_rad_s, t);
        }
    }
}

/// The SRMS figures of one run, as the daemon's summary, the lockstep run and the demo print
/// them.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct SrmsRunFigures {
    /// (38) over the part of the manoeuvre that was run.
    pub tracking: TrackingFigures,
    /// How far along (37) the reference got, s (T when the manoeuvre was completed).
    pub trajectory_s: f64,
    pub t_final_s: f64,
}

impl SrmsRunFigures {
    pub fn line(&self) -> String {
        let t = &self.tracking;
        format!(
            "E_t rho {:.2e}  E_b rho {:.2e}  E_t rho' {:.2e}  E_b rho' {:.2e}  ||tau_cmd||_2 {:.1} kN m  (manoeuvre {:.1} of {:.1} s)",
            t.e_t_pos,
            t.e_b_pos,
            t.e_t_rate,
            t.e_b_rate,
            t.tau_norm_knm,
            self.trajectory_s.min(self.t_final_s),
            self.t_final_s
        )
    }
}

/// The figures of a task, its manoeuvre configured by `cfg`.
pub fn figures<S, C, R, D>(task: &SrmsTask<S, C, R, D>, cfg: &Config) -> SrmsRunFigures
where
    S: rtcd_hal::device::Source<SrmsSensors>,
    C: Sink<ActuatorCommand>,
    R: rtcd_hal::device::Source<ActuatorReport>,
    D: rtcd_hal::device::Source<SonarDetections>,
{
    SrmsRunFigures {
        tracking: task.tracking(),
        trajectory_s: task.progress_s(),
        t_final_s: cfg.srms.control.t_final_s,
    }
}
