//! The SRMS arm's task: Damaren's mu-tip controller moves the flexible arm and its 15-tonne
//! payload through the 20 s manoeuvre (37), then holds the final pose.
//!
//! What runs where (the lab's finding, `rtcd-lab reproduce damaren`): the continuous law's
//! closed loop has real poles near -3.2e3 and -3.8e4 rad/s for mu = 0.99, which a loop sampled at
//! 1 kHz, held and one cycle late cannot realise (it diverges within 10 ms). The variant that
//! tracks at 1 kHz runs the joint-rate part `-(1 - mu) J^T K_d J theta'` in the joint drives'
//! fast rate loop and samples the rest here: this task publishes
//! [`MuTip::outer_torque_to`], the drives add [`MuTip::drive_loop_torque`] (simulated as part of
//! the drive's own rate loop). With the joint loop (`srms.control.joint_loop_omega_rad_s`) the
//! drives also run `-K_j theta - D_j theta'` and this task feeds `K_j theta_d + D_j theta_d'`
//! forward in its torque (off by default; see the key).
//!
//! Modes ([`mode`]): Waiting (not yet armed) -> Manoeuvre -> Holding (after T, the final pose).
//! The protective stop ([`crate::safety::ZoneGuard`], `[srms.protective_zone]`): while the zone
//! is intruded or the sonar is silent, the trajectory's clock slows to a halt over `stop_ramp_s`
//! (the reference decelerates smoothly, never jumps) and the controller holds the pose it stopped
//! at; once the zone has been clear for `clear_ms` the clock ramps back to speed (Resuming) and
//! the manoeuvre continues from where it paused. A re-arm after a SafeStop resumes the same way.
//!
//! Safety: sensor values finite, joints within their travel, joint rates and elastic deflections
//! within their limits, the torques finite and within the limit; stale sensors, a missing or
//! latched actuator, or a stop request move the plant to SafeStop (0 N m).

use rtcd_control::mutip::{
    share_of_move, time_along, MuTip, Reference, SrmsMeasurement, TrackingErrors, TrackingFigures,
};
use rtcd_hal::device::Absent;
use rtcd_hal::wire::SrmsSensors;

use crate::config::{Config, ConfigError, SrmsLimits};
use crate::lifecycle::State;
use crate::rt::ticker::Tick;
use crate::runner::{Cycle, PlantLaw, Runner, RunnerParams};
use crate::safety::{check_range, jumped, sample_interval_s, Fault, FrozenWatch};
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
    "theta_1_rad",
    "theta_2_rad",
    "theta_3_rad",
    "theta_4_rad",
    "theta_5_rad",
    "theta_6_rad",
    "theta_dot_1_rad_s",
    "theta_dot_2_rad_s",
    "theta_dot_3_rad_s",
    "theta_dot_4_rad_s",
    "theta_dot_5_rad_s",
    "theta_dot_6_rad_s",
];

/// Joints, and torque channels of a command.
pub const JOINTS: usize = 6;

// The record has room for every signal the trace names.
const _: () = assert!(SIGNAL_NAMES.len() <= crate::telemetry::record::SIGNALS);

/// Resolution of the joint angle encoders, rad (a 26-bit absolute encoder: 9.4e-8 rad).
pub const JOINT_ANGLE_QUANTUM_RAD: f64 = 1e-7;

/// The configured law (one place: the task, the lockstep backend and the simulated drives build
/// it here).
pub fn build_law(cfg: &Config) -> Result<MuTip, ConfigError> {
    MuTip::new(cfg.srms.control.mutip())
        .map_err(|e| ConfigError::Invalid(format!("srms.control: {e}")))
}

/// Everything the cycle needs, copied in (reloadable).
#[derive(Debug, Clone, Copy)]
pub struct SrmsTaskParams {
    pub period_ns: u64,
    /// Freshness, actuator timeout, lifecycle timing, the sonar-guarded zone, the torque limit.
    pub runner: RunnerParams,
    pub law: MuTip,
    pub limits: SrmsLimits,
    pub stop_ramp_s: f64,
}

impl SrmsTaskParams {
    /// Builds the law (gains (34) at the terminal pose: start-up or reload, never the cycle).
    pub fn from_config(cfg: &Config) -> Result<Self, ConfigError> {
        let s = &cfg.srms;
        Ok(Self {
            period_ns: s.task.period_ns(),
            runner: RunnerParams::of(
                &s.task,
                &s.protective_zone,
                cfg.sonar.enabled,
                s.limits.torque_limit_nm,
            ),
            law: build_law(cfg)?,
            limits: s.limits,
            stop_ramp_s: s.control.stop_ramp_s,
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

/// The SRMS arm's task: the [`Runner`] around [`SrmsPlantLaw`].
pub type SrmsTask<S, C, R, D = Absent> = Runner<SrmsPlantLaw, S, C, R, D>;

impl<S, C, R, D> SrmsTask<S, C, R, D> {
    /// A task whose arm stops under control while the sonar sees an echo in the zone.
    pub fn guarded(p: SrmsTaskParams, sensors: S, commands: C, reports: R, detections: D) -> Self {
        Runner::new(SrmsPlantLaw::new(p), sensors, commands, reports, detections)
    }

    /// The trajectory's clock: where along (37) the reference is.
    pub fn clock(&self) -> TrajectoryClock {
        self.law().clock
    }

    /// See [`SrmsPlantLaw::progress_s`].
    pub fn progress_s(&self) -> f64 {
        self.law().progress_s()
    }

    /// The tracking measures (38) so far, over the manoeuvre's part run (t <= T).
    pub fn tracking(&self) -> TrackingFigures {
        self.law().errors.figures()
    }
}

/// What is the arm's own in its cycle: the manoeuvre (its reference, its clock, re-arming and
/// the torque blend), the mu-tip law, the sensor checks, the tracking measures and the signals.
pub struct SrmsPlantLaw {
    p: SrmsTaskParams,
    mode: u8,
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
    /// This cycle's reference, the clock's time it was taken at and the clock's rate.
    reference: Reference,
    s_now: f64,
    rate: f64,
    errors: TrackingErrors,
    /// The joint angles must move while their rates say so.
    theta_watch: FrozenWatch<[f64; JOINTS]>,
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

impl SrmsPlantLaw {
    pub fn new(p: SrmsTaskParams) -> Self {
        Self {
            p,
            mode: mode::WAITING,
            armed_once: false,
            start_pos_m: None,
            origin_rad: None,
            t_final_orig_s: 0.0,
            replanned_t_final_s: None,
            start_rate_rad_s: [0.0; JOINTS],
            torque_blend: 1.0,
            clock: TrajectoryClock { s: 0.0, phase: 0.0 },
            reference: Reference::default(),
            s_now: 0.0,
            rate: 0.0,
            errors: TrackingErrors::default(),
            theta_watch: FrozenWatch::default(),
        }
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

    /// The time this cycle covers, s (skipped periods included).
    fn dt_s(&self, tick: &Tick) -> f64 {
        self.p.period_ns as f64 * 1e-9 * (1 + tick.skipped) as f64
    }
}

impl PlantLaw for SrmsPlantLaw {
    type Sensors = SrmsSensors;
    type Params = SrmsTaskParams;
    /// The joint drives: a torque channel a joint.
    const CHANNELS: usize = JOINTS;

    fn runner_params(&self) -> RunnerParams {
        self.p.runner
    }

    /// Safety on the sample (`prev`: the newest sample that passed).
    fn check(&mut self, s: &SrmsSensors, prev: &SrmsSensors) -> Fault {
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
        Fault::None
    }

    fn control(&mut self, cx: &Cycle<'_, SrmsSensors>, raw: &mut [f64]) {
        let s = cx.sample;
        let dt_s = self.dt_s(cx.tick);
        if cx.sample_ok() && !self.armed_once {
            // The manoeuvre starts where the arm is when it is first armed.
            self.p.law.set_start(s.theta_rad);
        }

        // The reference: the trajectory's clock runs only while Active.
        self.s_now = self.clock.s;
        let (rate, rate_dot) = if cx.state == State::Active {
            let rr = self
                .clock
                .advance(dt_s, self.p.stop_ramp_s, !cx.zone_occupied);
            let t_final = self.p.law.config().t_final_s;
            let next_mode = if cx.zone_occupied {
                mode::PROTECTIVE_STOP
            } else if self.clock.rate() < 1.0 {
                mode::RESUMING
            } else if self.clock.s >= t_final {
                mode::HOLDING
            } else {
                mode::MANOEUVRE
            };
            self.mode = next_mode;
            rr
        } else {
            (0.0, 0.0)
        };
        self.rate = rate;
        self.reference = self.p.law.reference(self.s_now, rate, rate_dot);

        // A new sample gives a new torque; a missed one holds the last (a zero-order hold; a
        // sample stale past the limit stops the plant).
        if cx.sample_ok() {
            raw.copy_from_slice(&self.p.law.outer_torque_to(&self.reference, &measurement(s)));
        } else if cx.fault != Fault::None {
            raw.fill(0.0);
        }
    }

    /// The manoeuvre's tracking measures (38), over t <= T while the arm is driven.
    fn limited(&mut self, cx: &Cycle<'_, SrmsSensors>, cmd: &[f64]) {
        if cx.state == State::Active
            && cx.sample_ok()
            && self.s_now <= self.p.law.config().t_final_s
        {
            let m = measurement(cx.sample);
            let mut tau = [0.0; JOINTS];
            tau.copy_from_slice(cmd);
            self.errors.add(
                self.dt_s(cx.tick),
                &m.rho,
                &m.rho_dot,
                &self.reference.rho_d,
                &self.reference.rho_d_dot,
                &tau,
            );
        }
    }

    fn on_stopped(&mut self, _cx: &Cycle<'_, SrmsSensors>) {
        // The reference waits where it was; a re-arm ramps it back to speed.
        self.clock.phase = 0.0;
    }

    fn on_armed(&mut self, cx: &Cycle<'_, SrmsSensors>) {
        let s = cx.sample;
        let m = measurement(s);
        if self.armed_once {
            self.mode = mode::RESUMING;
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
                    let done = share_of_move(&origin, &self.p.law.config().theta_final_rad, &start)
                        .clamp(0.0, 1.0);
                    let t = self.t_final_orig_s * (1.0 - done).max(0.25);
                    if self.p.law.replan(start, start_rate, t).is_ok() {
                        self.replanned_t_final_s = Some(t);
                        self.start_rate_rad_s = start_rate;
                        // At full rate at once: the plan starts at the arm's own motion.
                        self.clock = TrajectoryClock { s: 0.0, phase: 1.0 };
                        // The joint loop's feedforward of this cycle follows the new plan.
                        self.reference = self.p.law.reference(0.0, 1.0, 0.0);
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
            self.mode = mode::MANOEUVRE;
        }
    }

    /// Blends the law's torque in after a re-arm. The joint loop's feedforward is not blended:
    /// the drives run its measured part at full strength from the first cycle.
    fn drive(&mut self, cx: &Cycle<'_, SrmsSensors>, tau: &mut [f64]) {
        if self.torque_blend < 1.0 {
            let b = TrajectoryClock::rate_of(self.torque_blend);
            let ff = self.p.law.joint_loop_feedforward(&self.reference);
            for (t, f) in tau.iter_mut().zip(ff) {
                *t = b * (*t - f) + f;
            }
            self.torque_blend =
                (self.torque_blend + self.dt_s(cx.tick) / self.p.stop_ramp_s).min(1.0);
        }
    }

    fn record(&self, cx: &Cycle<'_, SrmsSensors>, commanded: &[f64], rec: &mut Record) {
        let s = cx.sample;
        let m = measurement(s);
        let reference = &self.reference;
        let mut e_pos = 0.0;
        let mut e_att = 0.0;
        for i in 0..3 {
            e_pos += (m.rho[i] - reference.rho_d[i]).powi(2);
            e_att += rtcd_control::mutip::wrap_angle(m.rho[3 + i] - reference.rho_d[3 + i]).powi(2);
        }
        let mut path_d = 0.0;
        let mut path = 0.0;
        if let Some(p0) = self.start_pos_m {
            for (i, p0_i) in p0.iter().enumerate() {
                path_d += (reference.rho_d[i] - p0_i).powi(2);
                path += (m.rho[i] - p0_i).powi(2);
            }
        }
        rec.signals[..8].copy_from_slice(&[
            self.s_now,
            self.rate,
            e_pos.sqrt(),
            e_att.sqrt(),
            amax(&s.theta_dot_rad_s),
            amax(commanded),
            amax(&s.elastic_m_rad),
            amax(&cx.report.applied[..JOINTS]),
        ]);
        rec.signals[8..8 + JOINTS].copy_from_slice(commanded);
        rec.signals[8 + JOINTS] = path_d.sqrt();
        rec.signals[9 + JOINTS] = path.sqrt();
        let joints = 10 + JOINTS;
        rec.signals[joints..joints + JOINTS].copy_from_slice(&s.theta_rad);
        rec.signals[joints + JOINTS..joints + 2 * JOINTS].copy_from_slice(&s.theta_dot_rad_s);
    }

    fn mode(&self) -> u8 {
        self.mode
    }

    fn set_params(&mut self, p: SrmsTaskParams) {
        // The manoeuvre keeps its start (and a re-armed plant its new plan).
        let start = self.p.law.config().theta0_rad;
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
pub fn figures<S, C, R, D>(task: &SrmsTask<S, C, R, D>, cfg: &Config) -> SrmsRunFigures {
    SrmsRunFigures {
        tracking: task.tracking(),
        trajectory_s: task.progress_s(),
        t_final_s: cfg.srms.control.t_final_s,
    }
}
