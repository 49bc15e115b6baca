//! The conveyor tracking cell's task: the table axis follows each workpiece on the belt.
//!
//! Modes: Waiting (the table holds home) -> Tracking (a workpiece passed the start mark: follow it
//! on the relative sensor for `track_s`) -> Returning (back home on the table encoder) -> Waiting.
//! The law is PD with belt-speed feed-forward (the H-infinity controller or the proximate
//! time-optimal catch-up takes its place where configured). Safety: sensor values finite and in
//! range, the table inside its travel, the command finite and within the voltage limit; stale
//! sensors, a missing or latched actuator, or a stop request move the plant to SafeStop.

use rtcd_control::catchup::CatchUp;
use rtcd_control::hinf::conveyor::{design, ConveyorHinfConfig, ConveyorWeights};
use rtcd_control::hinf::DiscreteController;
use rtcd_control::pd::{Pd, PdGains};
use rtcd_control::predictive::{Mode, PredictiveConfig, PredictiveEstimator};
use rtcd_hal::device::Absent;
use rtcd_hal::wire::{rel_flags, ConveyorSensors};

use crate::config::{
    Config, ConfigError, ConveyorControl, ConveyorLaw, ConveyorLimits, ConveyorModel, HinfWeights,
    SaturationMode,
};
use crate::runner::{Cycle, PlantLaw, Runner, RunnerParams};
use crate::safety::{check_range, jumped, sample_interval_s, Fault, FrozenWatch};
use crate::telemetry::summary::conveyor_mode as mode;
use crate::telemetry::Record;

/// Names of the task's signals in the trace, in the order of `Record::signals`.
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
    /// Freshness, actuator timeout, lifecycle timing, the sonar-guarded zone, the voltage limit.
    pub runner: RunnerParams,
    pub control: ConveyorControl,
    pub limits: ConveyorLimits,
    pub encoders: Encoders,
    /// The servo gain the feed-forward inverts, m/(V s).
    pub model_gain_m_per_v_s: f64,
    /// The H-infinity controller, synthesised from the config (law = "hinf").
    pub hinf: Option<DiscreteController>,
    /// The proximate time-optimal servo (law = "ptos").
    pub catch_up: Option<CatchUp>,
    pub predictive: PredictiveConfig,
}

impl ConveyorParams {
    /// Everything the task needs; synthesises the H-infinity controller when configured (a few
    /// milliseconds, at start-up or on a reload, never on the cycle path).
    pub fn from_config(cfg: &Config) -> Result<Self, ConfigError> {
        let c = &cfg.conveyor;
        let period_ns = c.task.period_ns();
        let encoders = Encoders::of(&c.model);
        let catch_up = match c.control.law {
            ConveyorLaw::Ptos => Some(
                CatchUp::new(c.control.catch_up(&c.model, &c.limits, &c.task))
                    .map_err(|e| ConfigError::Invalid(format!("conveyor.control.catch_up_{e}")))?,
            ),
            _ => None,
        };
        let hinf = match c.control.law {
            ConveyorLaw::Pd | ConveyorLaw::Ptos => None,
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
                let d = design(&cfg).map_err(|e| {
                    ConfigError::Invalid(format!(
                        "conveyor.control: H-infinity synthesis failed: {e}"
                    ))
                })?;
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
            .map_err(|e| ConfigError::Invalid(format!("conveyor: {e}")))?;
        Ok(Self {
            hinf,
            catch_up,
            predictive,
            period_ns,
            runner: RunnerParams::of(
                &c.task,
                &c.protective_zone,
                cfg.sonar.enabled,
                c.limits.voltage_limit_v,
            ),
            control: c.control,
            limits: c.limits,
            encoders,
            model_gain_m_per_v_s: c.model.gain_m_per_v_s,
        })
    }
}

/// The conveyor's task: the [`Runner`] around [`ConveyorPlantLaw`].
pub type ConveyorTask<S, C, R, D = Absent> = Runner<ConveyorPlantLaw, S, C, R, D>;

impl<S, C, R, D> ConveyorTask<S, C, R, D> {
    /// A task whose table stops under control while the sonar sees an echo in the zone.
    pub fn guarded(
        p: ConveyorParams,
        sensors: S,
        commands: C,
        reports: R,
        detections: D,
    ) -> Result<Self, super::TaskError> {
        Ok(Runner::new(
            ConveyorPlantLaw::new(p)?,
            sensors,
            commands,
            reports,
            detections,
        ))
    }
}

/// What is the conveyor's own in its cycle: the modes, the law, the estimator, the sensor
/// checks and the signals.
pub struct ConveyorPlantLaw {
    p: ConveyorParams,
    pd: Pd,
    hinf: Option<DiscreteController>,
    catch_up: Option<CatchUp>,
    est: PredictiveEstimator,
    /// The estimator's output this cycle (the raw reading in "raw" mode).
    e_est_m: f64,
    /// The error the law used this cycle (the raw reading when it did not run).
    e_used_m: f64,
    mode: u8,
    mode_since_ns: u64,
    workpieces_seen: Option<u32>,
    last_table_x_m: Option<f64>,
    /// The belt encoder must move while the belt runs.
    belt_watch: FrozenWatch<i64>,
}

impl ConveyorPlantLaw {
    /// `p` from [`ConveyorParams::from_config`], whose checks the estimator relies on.
    pub fn new(p: ConveyorParams) -> Result<Self, super::TaskError> {
        let dt_s = p.period_ns as f64 * 1e-9;
        Ok(Self {
            pd: Pd::new(gains(&p.control), dt_s),
            hinf: p.hinf,
            catch_up: p.catch_up,
            est: PredictiveEstimator::new(p.predictive).map_err(super::TaskError::Predictive)?,
            e_est_m: 0.0,
            e_used_m: 0.0,
            p,
            mode: mode::RETURNING,
            mode_since_ns: 0,
            workpieces_seen: None,
            last_table_x_m: None,
            belt_watch: FrozenWatch::default(),
        })
    }

    /// Belt speed from the belt encoder, m/s (the predictive estimator's filtered estimate: one
    /// estimate serves the feed-forward, the prediction and the trace).
    fn belt_speed(&self) -> f64 {
        self.est.belt_speed_m_per_s()
    }

    fn table_x_m(&self, s: &ConveyorSensors) -> f64 {
        s.table_counts as f64 * self.p.encoders.table_count_m
    }

    /// The table's speed from its step since the last fresh sample, m/s (0 before the first).
    fn table_step_speed(&self, table_x_m: f64) -> f64 {
        self.last_table_x_m
            .map(|x| (table_x_m - x) / (self.p.period_ns as f64 * 1e-9))
            .unwrap_or(0.0)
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
                if let Some(c) = self.catch_up.as_mut() {
                    c.reset();
                }
            }
        }
    }

    /// The law on a sample that passed: returns (error used, command before limits).
    fn law(
        &mut self,
        s: &ConveyorSensors,
        table_x_m: f64,
        now_ns: u64,
        zone_occupied: bool,
    ) -> (f64, f64) {
        let c = self.p.control;
        // The protective stop overrides every mode: brake to rest, hold there.
        if zone_occupied {
            self.set_mode(mode::PROTECTIVE_STOP, now_ns);
            let v_t = self.table_step_speed(table_x_m);
            return (0.0, -self.p.runner.zone.brake_v_s_per_m * v_t);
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
        match self.mode {
            mode::TRACKING => {
                let in_mode_s = now_ns.saturating_sub(self.mode_since_ns) as f64 * 1e-9;
                if in_mode_s >= c.track_s {
                    self.set_mode(mode::RETURNING, now_ns);
                    return self.law(s, table_x_m, now_ns, false);
                }
                let e = self.e_est_m;
                (e, self.track(e))
            }
            _ => {
                let e = -table_x_m;
                let v = self.table_step_speed(table_x_m);
                if self.mode == mode::RETURNING && e.abs() < c.home_tolerance_m && v.abs() < 0.01 {
                    self.set_mode(mode::WAITING, now_ns);
                }
                (e, self.pd.step(e, 0.0))
            }
        }
    }
}

impl ConveyorPlantLaw {
    /// The tracking law on the error `e_m`: the catch-up when configured, else the H-infinity
    /// controller, else PD with the belt's feed-forward.
    #[inline]
    fn track(&mut self, e_m: f64) -> f64 {
        let (v_b, v_t) = (self.belt_speed(), self.est.table_speed_m_per_s());
        if let Some(c) = self.catch_up.as_mut() {
            return c.step(e_m, v_b, v_t);
        }
        match self.hinf.as_mut() {
            Some(h) => h.step(e_m),
            None => {
                let ff = self.p.control.feedforward * v_b / self.p.model_gain_m_per_v_s;
                self.pd.step(e_m, ff)
            }
        }
    }

    /// Which law [`Self::law_alone`] runs.
    pub fn tracking_law(&self) -> &'static str {
        if self.catch_up.is_some() {
            "catch-up (ptos)"
        } else if self.hinf.is_some() {
            "H-infinity step"
        } else {
            "PD with the belt's feed-forward"
        }
    }

    /// The law alone, as a tracking cycle runs it: the predictive estimator's update on a
    /// sample's readings (sensor not saturated), then the tracking law on its estimate; the
    /// command before limits, V. What `rtcd-bench cycle-cost` sets the cycle beside.
    #[inline]
    pub fn law_alone(
        &mut self,
        belt_counts: i64,
        table_counts: i64,
        rel_e_m: f64,
        dt_s: f64,
    ) -> f64 {
        let e = self
            .est
            .update(belt_counts, table_counts, rel_e_m, false, dt_s);
        self.track(e)
    }
}

fn gains(c: &ConveyorControl) -> PdGains {
    PdGains {
        kp: c.kp_v_per_m,
        kd: c.kd_v_s_per_m,
        filter_s: c.derivative_filter_s,
    }
}

impl PlantLaw for ConveyorPlantLaw {
    type Sensors = ConveyorSensors;
    type Params = ConveyorParams;
    /// The conveyor's actuator group: the table's servo amplifier.
    const CHANNELS: usize = 1;

    fn runner_params(&self) -> RunnerParams {
        self.p.runner
    }

    /// Safety on the sample (`prev`: the newest sample that passed).
    fn check(&mut self, s: &ConveyorSensors, prev: &ConveyorSensors) -> Fault {
        let table_x_m = self.table_x_m(s);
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
        Fault::None
    }

    fn control(&mut self, cx: &Cycle<'_, ConveyorSensors>, raw: &mut [f64]) {
        let s = cx.sample;
        let table_x_m = self.table_x_m(s);
        if cx.sample_ok() {
            let dt_s = if cx.prev_stamp_ns > 0 {
                s.header.stamp_ns.saturating_sub(cx.prev_stamp_ns) as f64 * 1e-9
            } else {
                self.p.period_ns as f64 * 1e-9
            };
            // Every cycle, so the belt-speed filter has settled before a track starts.
            self.e_est_m = self.est.update(
                s.belt_counts,
                s.table_counts,
                s.rel_e_m,
                s.rel_flags & rel_flags::SATURATED != 0,
                dt_s,
            );
            (self.e_used_m, raw[0]) = self.law(s, table_x_m, cx.now_ns(), cx.zone_occupied);
        } else {
            (self.e_used_m, raw[0]) = (s.rel_e_m, 0.0);
        }
        if cx.fresh {
            self.last_table_x_m = Some(table_x_m);
        }
    }

    fn on_armed(&mut self, cx: &Cycle<'_, ConveyorSensors>) {
        // A new arming epoch: the table first goes home.
        self.set_mode(mode::RETURNING, cx.now_ns());
    }

    fn record(&self, cx: &Cycle<'_, ConveyorSensors>, commanded: &[f64], rec: &mut Record) {
        let s = cx.sample;
        rec.signals[..SIGNAL_NAMES.len()].copy_from_slice(&[
            s.rel_e_m,
            self.e_used_m,
            commanded[0],
            self.table_x_m(s),
            self.belt_speed(),
            cx.report.applied[0],
            if s.rel_flags & rel_flags::SATURATED != 0
                || s.rel_e_m.abs() >= self.p.limits.sensor_range_m
            {
                1.0
            } else {
                0.0
            },
            cx.now_ns().saturating_sub(self.mode_since_ns) as f64 * 1e-9,
        ]);
    }

    fn mode(&self) -> u8 {
        self.mode
    }

    fn set_params(&mut self, p: ConveyorParams) {
        self.pd.set_gains(gains(&p.control));
        if p.hinf != self.p.hinf {
            // A new design starts from rest.
            self.hinf = p.hinf;
        }
        if p.catch_up != self.p.catch_up {
            self.catch_up = p.catch_up;
        }
        if p.predictive != self.p.predictive {
            if let Ok(est) = PredictiveEstimator::new(p.predictive) {
                self.est = est;
            }
        }
        self.p = p;
    }
}
