//! The conveyor tracking cell's task: the table axis follows each workpiece on the belt.
//!
//! Modes: Waiting (the table holds home) -> Tracking (a workpiece passed the start mark: follow it
//! on the relative sensor for `track_s`) -> Returning (back home on the table encoder) -> Waiting.
//! The law is PD with belt-speed feed-forward (the H-infinity controller takes its
//! place where configured). Safety: sensor values finite and in range, the table inside its
//! travel, the command finite and within the voltage limit; stale sensors, a missing or latched
//! actuator, or a stop request move the plant to SafeStop.

use rtcd_control::hinf::conveyor::{design, ConveyorHinfConfig, ConveyorWeights};
use rtcd_control::hinf::DiscreteController;
use rtcd_control::pd::{Pd, PdGains};
use rtcd_control::predictive::{Mode, PredictiveConfig, PredictiveEstimator};
use rtcd_hal::device::{Absent, Sink, Source};
use rtcd_hal::wire::{
    command_mode, rel_flags, ActuatorCommand, ActuatorReport, ConveyorSensors, SonarDetections,
};

use super::Task;
use crate::config::{
    Config, ConveyorControl, ConveyorLaw, ConveyorLimits, ConveyorModel, HinfWeights,
    ProtectiveZone, SaturationMode,
};
use crate::lifecycle::{Publish, Seen, State, Supervisor, Timing};
use crate::rt::ticker::Tick;
use crate::safety::{
    check_range, jumped, limit_command, sample_interval_s, Fault, FrozenWatch, ZoneGuard,
};
use crate::telemetry::summary::conveyor_mode as mode;
use crate::telemetry::Record;

/// Names of the task's signals in the trace, in the order of `Record::signals`.
/// Outputs of the conveyor's actuator group: the table's servo amplifier.
const CHANNELS: u32 = 1;

pub const SIGNAL_NAMES: &[&str] = &[
    "e_meas_m",
    "e_used_m",
    "u_cmd_v",
    "table_x_m",
    "belt_v_m_per_s",
    "u_applied_v",
    "saturated",
    "in_mode_s",
];

/// Encoder scale factors of the cell (the hardware's, from `[conveyor.model]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoders {
    pub belt_count_m: f64,
    pub table_count_m: f64,
}

impl Encoders {
    pub fn of(m: &ConveyorModel) -> Self {
        Self {
            belt_count_m: m.belt_count_m(),
            table_count_m: m.table_count_m,
        }
    }
}

/// Everything the cycle needs, copied in (reloadable).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConveyorParams {
    pub period_ns: u64,
    pub stale_after_ns: u64,
    pub actuator_timeout_ns: u64,
    pub timing: Timing,
    pub control: ConveyorControl,
    pub limits: ConveyorLimits,
    pub encoders: Encoders,
    /// The servo gain the feed-forward inverts, m/(V s).
    pub model_gain_m_per_v_s: f64,
    /// The H-infinity controller, synthesised from the config (law = "hinf").
    pub hinf: Option<DiscreteController>,
    pub predictive: PredictiveConfig,
    /// The sonar-guarded zone (enabled only when the sonar is).
    pub zone: ProtectiveZone,
}

impl ConveyorParams {
    /// Everything the task needs; synthesises the H-infinity controller when configured (a few
    /// milliseconds, at start-up or on a reload, never on the cycle path).
    pub fn from_config(cfg: &Config) -> Result<Self, String> {
        let c = &cfg.conveyor;
        let period_ns = c.task.period_ns();
        let encoders = Encoders::of(&c.model);
        let hinf = match c.control.law {
            ConveyorLaw::Pd => None,
            ConveyorLaw::Hinf => {
                let cfg = ConveyorHinfConfig {
                    gain_m_per_v_s: c.model.gain_m_per_v_s,
                    tau_s: c.model.tau_s,
                    voltage_limit_v: c.limits.voltage_limit_v,
                    weights: match c.control.hinf_weights {
                        HinfWeights::Reference => ConveyorWeights::reference(),
                        HinfWeights::Tuned => ConveyorWeights::tuned(),
                    },
                    rate_hz: c.task.rate_hz,
                    ..ConveyorHinfConfig::default()
                };
                let d = design(&cfg)
                    .map_err(|e| format!("conveyor.control: H-infinity synthesis failed: {e}"))?;
                Some(d.discrete)
            }
        };
        let mode = match c.control.saturation {
            SaturationMode::Raw => Mode::Raw,
            SaturationMode::Predictive => Mode::Predictive,
        };
        let predictive = PredictiveConfig::new(
            mode,
            c.limits.sensor_range_m,
            c.model.sensor_resolution_m,
            c.model.sensor_has_flag,
            encoders.belt_count_m,
            encoders.table_count_m,
        );
        predictive
            .validate()
            .map_err(|e| format!("conveyor: {e}"))?;
        Ok(Self {
            hinf,
            predictive,
            zone: ProtectiveZone {
                enabled: c.protective_zone.enabled && cfg.sonar.enabled,
                ..c.protective_zone
            },
            period_ns,
            stale_after_ns: period_ns * c.task.stale_after_periods as u64,
            actuator_timeout_ns: c.task.actuator_timeout_ms as u64 * 1_000_000,
            timing: Timing {
                rearm_after_ns: c.task.rearm_after_ms as u64 * 1_000_000,
                safe_stop_ns: c.task.safe_stop_ms as u64 * 1_000_000,
            },
            control: c.control,
            limits: c.limits,
            encoders,
            model_gain_m_per_v_s: c.model.gain_m_per_v_s,
        })
    }
}

pub struct ConveyorTask<S, C, R, D = Absent> {
    sensors: S,
    commands: C,
    reports: R,
    detections: D,
    guard: ZoneGuard,
    p: ConveyorParams,
    pd: Pd,
    hinf: Option<DiscreteController>,
    est: PredictiveEstimator,
    /// The estimator's output this cycle (the raw reading in "raw" mode).
    e_est_m: f64,
    life: Supervisor,
    stop_requested: bool,
    last: ConveyorSensors,
    last_rx_ns: u64,
    sensor_gaps: u64,
    report: ActuatorReport,
    report_rx_ns: u64,
    mode: u8,
    mode_since_ns: u64,
    workpieces_seen: Option<u32>,
    last_table_x_m: Option<f64>,
    /// The belt encoder must move while the belt runs.
    belt_watch: FrozenWatch<i64>,
    /// The newest sample that passed every check: what a jump is measured from.
    last_good: ConveyorSensors,
}

impl<S, C, R> ConveyorTask<S, C, R, Absent>
where
    S: Source<ConveyorSensors>,
    C: Sink<ActuatorCommand>,
    R: Source<ActuatorReport>,
{
    /// `p` from [`ConveyorParams::from_config`], whose checks the estimator relies on.
    pub fn new(p: ConveyorParams, sensors: S, commands: C, reports: R) -> Result<Self, String> {
        ConveyorTask::guarded(p, sensors, commands, reports, Absent)
    }
}

impl<S, C, R, D> ConveyorTask<S, C, R, D>
where
    S: Source<ConveyorSensors>,
    C: Sink<ActuatorCommand>,
    R: Source<ActuatorReport>,
    D: Source<SonarDetections>,
{
    /// A task whose table stops under control while the sonar sees an echo in the zone.
    pub fn guarded(
        p: ConveyorParams,
        sensors: S,
        commands: C,
        reports: R,
        detections: D,
    ) -> Result<Self, String> {
        let dt_s = p.period_ns as f64 * 1e-9;
        Ok(Self {
            sensors,
            commands,
            reports,
            detections,
            guard: ZoneGuard::new(p.zone),
            pd: Pd::new(gains(&p.control), dt_s),
            hinf: p.hinf,
            est: PredictiveEstimator::new(p.predictive)?,
            e_est_m: 0.0,
            p,
            life: Supervisor::default(),
            stop_requested: false,
            last: ConveyorSensors::default(),
            last_rx_ns: 0,
            sensor_gaps: 0,
            report: ActuatorReport::default(),
            report_rx_ns: 0,
            mode: mode::RETURNING,
            mode_since_ns: 0,
            workpieces_seen: None,
            last_table_x_m: None,
            belt_watch: FrozenWatch::default(),
            last_good: ConveyorSensors::default(),
        })
    }

    /// The arming epoch of the current (or last) Active period.
    pub fn epoch(&self) -> u32 {
        self.life.epoch()
    }

    /// Belt speed from the belt encoder, m/s (the predictive estimator's filtered estimate: one
    /// estimate serves the feed-forward, the prediction and the trace).
    fn belt_speed(&self) -> f64 {
        self.est.belt_speed_m_per_s()
    }

    fn set_mode(&mut self, m: u8, now_ns: u64) {
        if self.mode != m {
            self.mode = m;
            self.mode_since_ns = now_ns;
            self.pd.reset();
            if m == mode::TRACKING {
                self.est.reset_episode();
                if let Some(h) = self.hinf.as_mut() {
                    h.reset();
                }
            }
        }
    }

    /// The law: returns (error used, command before limits).
    fn control(
        &mut self,
        s: &ConveyorSensors,
        table_x_m: f64,
        now_ns: u64,
        zone_occupied: bool,
    ) -> (f64, f64) {
        let c = self.p.control;
        let v_t = self
            .last_table_x_m
            .map(|x| (table_x_m - x) / (self.p.period_ns as f64 * 1e-9))
            .unwrap_or(0.0);
        // The protective stop overrides every mode: brake to rest, hold there.
        if zone_occupied {
            self.set_mode(mode::PROTECTIVE_STOP, now_ns);
            return (0.0, -self.p.zone.brake_v_s_per_m * v_t);
        }
        if self.mode == mode::PROTECTIVE_STOP {
            // Clear long enough: go home, then wait for the next workpiece.
            self.set_mode(mode::RETURNING, now_ns);
        }
        // A new workpiece at the start mark starts a track from whatever mode.
        if let Some(seen) = self.workpieces_seen {
            if s.workpiece_count > seen && self.mode == mode::WAITING {
                self.set_mode(mode::TRACKING, now_ns);
            }
        }
        self.workpieces_seen = Some(s.workpiece_count);
        let in_mode_s = now_ns.saturating_sub(self.mode_since_ns) as f64 * 1e-9;
        match self.mode {
            mode::TRACKING => {
                if in_mode_s >= c.track_s {
                    self.set_mode(mode::RETURNING, now_ns);
                    return self.control(s, table_x_m, now_ns, false);
                }
                let e = self.e_est_m;
                match self.hinf.as_mut() {
                    Some(h) => (e, h.step(e)),
                    None => {
                        let ff = c.feedforward * self.belt_speed() / self.p.model_gain_m_per_v_s;
                        (e, self.pd.step(e, ff))
                    }
                }
            }
            _ => {
                let e = -table_x_m;
                let v = self
                    .last_table_x_m
                    .map(|x| (table_x_m - x) / (self.p.period_ns as f64 * 1e-9))
                    .unwrap_or(0.0);
                if self.mode == mode::RETURNING && e.abs() < c.home_tolerance_m && v.abs() < 0.01 {
                    self.set_mode(mode::WAITING, now_ns);
                }
                (e, self.pd.step(e, 0.0))
            }
        }
    }

    /// Safety on the sample (`prev`: the newest sample that passed): returns the fault, if any.
    fn check_sensors(
        &mut self,
        s: &ConveyorSensors,
        prev: &ConveyorSensors,
        table_x_m: f64,
    ) -> Fault {
        let l = &self.p.limits;
        let enc = &self.p.encoders;
        // A little beyond the nominal range allows for noise at the clip; more is a lie.
        let r = l.sensor_range_m * 1.05;
        if let Err(f) = check_range(s.rel_e_m, -r, r, Fault::SensorOutOfRange) {
            return f;
        }
        // Encoders count from power-up: across a restarted plant (its sequence starts again)
        // the readings need not be continuous.
        if prev.header.seq != 0 && s.header.seq > prev.header.seq {
            let dt_s = sample_interval_s(s.header, prev.header, self.p.period_ns);
            let prev_table_m = prev.table_counts as f64 * enc.table_count_m;
            let prev_belt_m = prev.belt_counts as f64 * enc.belt_count_m;
            let belt_m = s.belt_counts as f64 * enc.belt_count_m;
            if jumped(
                prev_table_m,
                table_x_m,
                dt_s,
                l.table_speed_max_m_per_s,
                enc.table_count_m,
            ) || jumped(
                prev_belt_m,
                belt_m,
                dt_s,
                l.belt_speed_max_m_per_s,
                enc.belt_count_m,
            ) {
                return Fault::SensorJump;
            }
        } else {
            self.belt_watch.reset();
        }
        if let Err(f) = check_range(table_x_m, l.table_min_m, l.table_max_m, Fault::OutOfTravel) {
            return f;
        }
        let belt_speed = self.belt_speed().abs();
        if self.belt_watch.frozen(
            s.belt_counts,
            s.header.stamp_ns,
            belt_speed,
            enc.belt_count_m,
        ) {
            return Fault::FrozenSensor;
        }
        self.last_good = *s;
        Fault::None
    }
}

fn gains(c: &ConveyorControl) -> PdGains {
    PdGains {
        kp: c.kp_v_per_m,
        kd: c.kd_v_s_per_m,
        filter_s: c.derivative_filter_s,
    }
}

impl<S, C, R, D> Task for ConveyorTask<S, C, R, D>
where
    S: Source<ConveyorSensors>,
    C: Sink<ActuatorCommand>,
    R: Source<ActuatorReport>,
    D: Source<SonarDetections>,
{
    type Params = ConveyorParams;

    fn cycle(&mut self, tick: &Tick, rec: &mut Record) {
        let now = tick.wake_ns;
        // Read.
        let mut fault = Fault::None;
        let mut fresh = false;
        let prev_stamp_ns = self.last.header.stamp_ns;
        match self.sensors.read_latest() {
            Ok((Some(s), stats)) => {
                self.sensor_gaps += stats.gaps;
                if s.header.seq != self.last.header.seq {
                    // Advanced (or a restarted plant starting again from 1).
                    fresh = true;
                    self.last = s;
                    self.last_rx_ns = now;
                } else if s.header.stamp_ns != self.last.header.stamp_ns {
                    fault = Fault::StuckSequence;
                }
            }
            Ok((None, _)) => {}
            Err(_) => {}
        }
        // A report that does not validate is not the actuator's word: it is ignored, and an
        // actuator that only sends such reports goes missing after actuator_timeout_ms.
        if let Ok((Some(r), _)) = self.reports.read_latest() {
            if r.validate(CHANNELS).is_ok() {
                self.report = r;
                self.report_rx_ns = now;
            }
        }
        let s = self.last;
        let table_x_m = s.table_counts as f64 * self.p.encoders.table_count_m;
        if fresh {
            let dt_s = if prev_stamp_ns > 0 {
                s.header.stamp_ns.saturating_sub(prev_stamp_ns) as f64 * 1e-9
            } else {
                self.p.period_ns as f64 * 1e-9
            };
            if fault == Fault::None {
                let good = self.last_good;
                fault = self.check_sensors(&s, &good, table_x_m);
            }
            if fault == Fault::None {
                // Every cycle, so the belt-speed filter has settled before a track starts.
                self.e_est_m = self.est.update(
                    s.belt_counts,
                    s.table_counts,
                    s.rel_e_m,
                    s.rel_flags & rel_flags::SATURATED != 0,
                    dt_s,
                );
            }
        }
        // Fresh by the sample's own stamp: a daemon that woke late still finds the plant's recent
        // samples fresh; a stalled plant's newest sample ages past the limit.
        let sensors_fresh = self.last_rx_ns != 0
            && now.saturating_sub(self.last.header.stamp_ns) <= self.p.stale_after_ns;

        // The sonar's verdict on the protective zone.
        let detections = match self.detections.read_latest() {
            Ok((m, _)) => m,
            Err(_) => None,
        };
        let zone_occupied = self.guard.must_stop(now, detections.as_ref());

        // Control (computed in every state so the trace shows what the law wants).
        let (e_used, u_raw) = if fresh && fault == Fault::None {
            self.control(&s, table_x_m, now, zone_occupied)
        } else {
            (s.rel_e_m, 0.0)
        };
        if fresh {
            self.last_table_x_m = Some(table_x_m);
        }

        // Safety on the command.
        let u = match limit_command(u_raw, self.p.limits.voltage_limit_v) {
            Ok(u) => u,
            Err(f) => {
                fault = f;
                0.0
            }
        };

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
        }
        if step.armed() {
            // A new arming epoch: the table first goes home.
            self.set_mode(mode::RETURNING, now);
        }

        // Publish.
        let publish = self.life.state().publishes();
        if publish != Publish::Nothing {
            let mut cmd = ActuatorCommand {
                mode: if publish == Publish::Drive {
                    command_mode::DRIVE
                } else {
                    command_mode::SAFE
                },
                arm_epoch: self.life.epoch(),
                n_channels: CHANNELS,
                sensor_seq: s.header.seq,
                sensor_stamp_ns: s.header.stamp_ns,
                cycle_deadline_ns: tick.deadline_ns,
                cycle_wake_ns: tick.wake_ns,
                ..Default::default()
            };
            cmd.values[0] = if publish == Publish::Drive { u } else { 0.0 };
            if let Ok(h) = self.commands.send(cmd) {
                rec.cmd_seq = h.seq;
                rec.cmd_stamp_ns = h.stamp_ns;
            }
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
        rec.signals[..SIGNAL_NAMES.len()].copy_from_slice(&[
            s.rel_e_m,
            e_used,
            if publish == Publish::Drive { u } else { 0.0 },
            table_x_m,
            self.belt_speed(),
            self.report.applied[0],
            if s.rel_flags & rel_flags::SATURATED != 0
                || s.rel_e_m.abs() >= self.p.limits.sensor_range_m
            {
                1.0
            } else {
                0.0
            },
            now.saturating_sub(self.mode_since_ns) as f64 * 1e-9,
        ]);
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

    fn set_params(&mut self, p: ConveyorParams) {
        self.pd.set_gains(gains(&p.control));
        self.guard.set_zone(p.zone);
        if p.hinf != self.p.hinf {
            // A new design starts from rest.
            self.hinf = p.hinf;
        }
        if p.predictive != self.p.predictive {
            if let Ok(est) = PredictiveEstimator::new(p.predictive) {
                self.est = est;
            }
        }
        self.p = p;
    }
}
