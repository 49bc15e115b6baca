//! Predictive compensation of the conveyor cell's saturating relative sensor (a reading of the
//! paper's eq. (6), shared/specs/conveyor.md).
//!
//! While the sensor is saturated the controller is fed
//!   e_hat(t) = e_s + integral from t_s to t of (v_b_hat - v_t_hat) dt,
//! where t_s is the cycle saturation was first seen, e_s the sensor's reading then (its range
//! limit), v_b_hat the belt speed from the belt encoder and v_t_hat the table speed from the table
//! encoder. When the sensor is in range again its reading is passed through (hand-back).
//!
//! Filtering. Both speeds are difference quotients of encoder counts. The belt runs steadily and
//! long before a workpiece arrives, so its speed goes through a first-order low-pass
//! (`belt_filter_tau_s`, default 20 ms): that removes the count quantisation (a 77 um count is
//! 77 mm/s of quotient at 1 kHz) at the cost of a lag that only matters for the 1 % ripple. The
//! table accelerates hard exactly while the estimate is used, and the integral of its raw
//! difference quotient is exact (it telescopes to the count difference, error within one count),
//! so its filter defaults to none (`table_filter_tau_s` = 0); a filtered table speed is kept for
//! telemetry only.
//!
//! Saturation is the sensor's flag when it has one, else a reading at the range limit
//! (|e| >= range - resolution/2). The sign of the saturation is known, so the estimate is kept on
//! that side of the range limit (|e_hat| >= range while saturated).
//!
//! The baseline (`Mode::Raw`) feeds the raw, clipped reading.

/// What the controller is fed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The raw (saturated) sensor reading: the baseline.
    Raw,
    /// The predictive estimate while saturated.
    Predictive,
}

/// Configuration, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictiveConfig {
    pub mode: Mode,
    /// Half-range of the sensor's linear range, m.
    pub sensor_range_m: f64,
    /// Sensor resolution, m (for detecting the limit without a flag).
    pub sensor_resolution_m: f64,
    /// Whether the sensor's saturation flag is available (else the value at the limit is used).
    pub sensor_has_flag: bool,
    /// Belt travel per belt-encoder count, m.
    pub belt_count_m: f64,
    /// Table travel per table-encoder count, m.
    pub table_count_m: f64,
    /// First-order low-pass time constants of the speed estimates, s (0 = raw quotient).
    pub belt_filter_tau_s: f64,
    pub table_filter_tau_s: f64,
}

impl PredictiveConfig {
    /// The defaults above for a cell with these sensors.
    pub fn new(
        mode: Mode,
        sensor_range_m: f64,
        sensor_resolution_m: f64,
        sensor_has_flag: bool,
        belt_count_m: f64,
        table_count_m: f64,
    ) -> Self {
        Self {
            mode,
            sensor_range_m,
            sensor_resolution_m,
            sensor_has_flag,
            belt_count_m,
            table_count_m,
            belt_filter_tau_s: 0.02,
            table_filter_tau_s: 0.0,
        }
    }

    pub fn validate(&self) -> Result<(), PredictiveError> {
        for (name, v) in [
            ("sensor_range_m", self.sensor_range_m),
            ("sensor_resolution_m", self.sensor_resolution_m),
            ("belt_count_m", self.belt_count_m),
            ("table_count_m", self.table_count_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(PredictiveError::InvalidParameter {
                    name,
                    value: v,
                    requirement: "positive and finite",
                });
            }
        }
        for (name, v) in [
            ("belt_filter_tau_s", self.belt_filter_tau_s),
            ("table_filter_tau_s", self.table_filter_tau_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(PredictiveError::InvalidParameter {
                    name,
                    value: v,
                    requirement: "finite and >= 0",
                });
            }
        }
        Ok(())
    }
}

/// The estimator's state. No allocation anywhere.
#[derive(Debug, Clone)]
pub struct PredictiveEstimator {
    cfg: PredictiveConfig,
    prev_belt_counts: Option<i64>,
    prev_table_counts: Option<i64>,
    belt_v_m_per_s: f64,
    table_v_m_per_s: f64,
    table_v_filtered_m_per_s: f64,
    saturated: bool,
    /// +1 / -1: the side of the saturation.
    sat_sign: f64,
    e_hat_m: f64,
    /// Cycles spent saturated in the current episode.
    sat_cycles: u64,
}

impl PredictiveEstimator {
    pub fn new(cfg: PredictiveConfig) -> Result<Self, PredictiveError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            prev_belt_counts: None,
            prev_table_counts: None,
            belt_v_m_per_s: 0.0,
            table_v_m_per_s: 0.0,
            table_v_filtered_m_per_s: 0.0,
            saturated: false,
            sat_sign: 1.0,
            e_hat_m: 0.0,
            sat_cycles: 0,
        })
    }

    pub fn config(&self) -> &PredictiveConfig {
        &self.cfg
    }

    /// Forgets the saturation episode (keeps the speed estimates: the belt keeps running).
    pub fn reset_episode(&mut self) {
        self.saturated = false;
        self.sat_cycles = 0;
        self.e_hat_m = 0.0;
    }

    /// One cycle: the sensor and encoder readings of this cycle and the time since the last
    /// call; returns the error to feed the controller, m.
    #[inline]
    pub fn update(
        &mut self,
        belt_counts: i64,
        table_counts: i64,
        rel_e_m: f64,
        rel_saturated: bool,
        dt_s: f64,
    ) -> f64 {
        let dt_ok = dt_s.is_finite() && dt_s > 0.0;
        // Speeds from counts.
        let (mut belt_step_m, mut table_step_m) = (0.0, 0.0);
        if let (Some(pb), Some(pt)) = (self.prev_belt_counts, self.prev_table_counts) {
            belt_step_m = (belt_counts - pb) as f64 * self.cfg.belt_count_m;
            table_step_m = (table_counts - pt) as f64 * self.cfg.table_count_m;
            if dt_ok {
                let vb = belt_step_m / dt_s;
                let vt = table_step_m / dt_s;
                let lp = |y: f64, x: f64, tau: f64| {
                    if tau <= 0.0 {
                        x
                    } else {
                        y + (x - y) * (dt_s / (tau + dt_s))
                    }
                };
                self.belt_v_m_per_s = lp(self.belt_v_m_per_s, vb, self.cfg.belt_filter_tau_s);
                self.table_v_m_per_s = lp(self.table_v_m_per_s, vt, self.cfg.table_filter_tau_s);
                self.table_v_filtered_m_per_s = lp(self.table_v_filtered_m_per_s, vt, 0.005);
            }
        } else {
            // First call: seed the belt speed filter from nothing (settles in a few tau).
            self.belt_v_m_per_s = 0.0;
        }
        self.prev_belt_counts = Some(belt_counts);
        self.prev_table_counts = Some(table_counts);

        let range = self.cfg.sensor_range_m;
        let e = if rel_e_m.is_finite() { rel_e_m } else { 0.0 };
        let sat_now = if self.cfg.sensor_has_flag {
            rel_saturated
        } else {
            e.abs() >= range - 0.5 * self.cfg.sensor_resolution_m
        };
        if self.cfg.mode == Mode::Raw || !sat_now {
            self.saturated = false;
            self.sat_cycles = 0;
            self.e_hat_m = e;
            return e;
        }
        if !self.saturated {
            // Saturation begins: e_s is the reading now.
            self.saturated = true;
            self.sat_sign = if e >= 0.0 { 1.0 } else { -1.0 };
            self.e_hat_m = e;
            self.sat_cycles = 0;
        } else {
            // Integral of (v_b_hat - v_t_hat) over this step. With no table filter the table term
            // is the exact count difference.
            let vt_dt = if self.cfg.table_filter_tau_s > 0.0 && dt_ok {
                self.table_v_m_per_s * dt_s
            } else {
                table_step_m
            };
            let vb_dt = if self.cfg.belt_filter_tau_s > 0.0 && dt_ok {
                self.belt_v_m_per_s * dt_s
            } else {
                belt_step_m
            };
            self.e_hat_m += vb_dt - vt_dt;
            self.sat_cycles += 1;
        }
        // While saturated the true error is beyond the limit on the saturated side.
        if self.sat_sign * self.e_hat_m < range {
            self.e_hat_m = self.sat_sign * range;
        }
        self.e_hat_m
    }

    /// Whether the last update was in a saturation episode (predictive mode only).
    pub fn saturated(&self) -> bool {
        self.saturated
    }
    /// The belt speed estimate, m/s.
    pub fn belt_speed_m_per_s(&self) -> f64 {
        self.belt_v_m_per_s
    }
    /// The table speed estimate (5 ms low-pass, telemetry), m/s.
    pub fn table_speed_m_per_s(&self) -> f64 {
        self.table_v_filtered_m_per_s
    }
    /// The last value handed to the controller, m.
    pub fn e_hat_m(&self) -> f64 {
        self.e_hat_m
    }
}

/// Why the estimator refused a configuration.
#[derive(Debug, Clone, PartialEq)]
pub enum PredictiveError {
    /// A named parameter outside its domain: `"{name} must be {requirement}, got {value}"`.
    InvalidParameter {
        name: &'static str,
        value: f64,
        requirement: &'static str,
    },
}

impl std::fmt::Display for PredictiveError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PredictiveError::InvalidParameter {
                name,
                value,
                requirement,
            } => write!(f, "{name} must be {requirement}, got {value}"),
        }
    }
}

impl std::error::Error for PredictiveError {}

/// Callers that report errors as text keep using `?` into `String`.
impl From<PredictiveError> for String {
    fn from(e: PredictiveError) -> String {
        e.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rtcd_sim::conveyor::{ConveyorCell, ConveyorParams};

    const RANGE: f64 = 2e-3;
    const BELT_COUNT: f64 = 1e-4;
    const TABLE_COUNT: f64 = 1e-5;

    fn est(mode: Mode, flag: bool) -> PredictiveEstimator {
        PredictiveEstimator::new(PredictiveConfig::new(
            mode,
            RANGE,
            1e-6,
            flag,
            BELT_COUNT,
            TABLE_COUNT,
        ))
        .unwrap()
    }

    #[test]
    fn in_range_reading_passes_through() {
        let mut e = est(Mode::Predictive, true);
        assert_eq!(e.update(0, 0, 1.234e-3, false, 1e-3), 1.234e-3);
        assert_eq!(e.update(10, 3, -0.5e-3, false, 1e-3), -0.5e-3);
        assert!(!e.saturated());
    }

    /// Belt at 0.2 m/s (2 counts of 0.1 mm per ms), table at 0.05 m/s (5 counts of 10 um per ms).
    fn drive(e: &mut PredictiveEstimator, flag: bool, cycles: i64) -> f64 {
        let mut out = 0.0;
        // 200 ms of belt running before, in range.
        for k in 0..200 {
            out = e.update(2 * k, 0, 0.0, false, 1e-3);
        }
        for k in 0..cycles {
            out = e.update(400 + 2 * k, 5 * k, RANGE, flag, 1e-3);
        }
        out
    }

    #[test]
    fn saturated_estimate_integrates_the_speed_difference() {
        for flag in [true, false] {
            let mut e = est(Mode::Predictive, flag);
            // 100 ms saturated: e_s + (0.2 - 0.05) m/s * 99 ms (the first cycle sets e_s).
            let out = drive(&mut e, flag, 100);
            let want = RANGE + 0.15 * 0.099;
            assert!((out - want).abs() < 2e-4, "flag {flag}: {out} vs {want}");
            assert!(e.saturated());
            assert!((e.belt_speed_m_per_s() - 0.2).abs() < 1e-6);
        }
    }

    #[test]
    fn raw_mode_is_the_baseline() {
        let mut e = est(Mode::Raw, true);
        assert_eq!(drive(&mut e, true, 100), RANGE);
    }

    #[test]
    fn estimate_stays_beyond_the_limit_and_hands_back() {
        let mut e = est(Mode::Predictive, true);
        // Table faster than the belt while saturated: the estimate would fall inside the range.
        for k in 0..50 {
            let out = e.update(2 * k, 50 * k, RANGE, true, 1e-3);
            assert!(out >= RANGE);
        }
        // Back in range: the reading again.
        assert_eq!(e.update(100, 2500, 1.9e-3, false, 1e-3), 1.9e-3);
        assert!(!e.saturated());
        // Negative saturation keeps its sign.
        let out = e.update(102, 2700, -RANGE, true, 1e-3);
        assert_eq!(out, -RANGE);
    }

    #[test]
    fn flagless_detection_uses_the_limit_value() {
        let mut e = est(Mode::Predictive, false);
        e.update(0, 0, 0.0, false, 1e-3);
        e.update(2, 0, RANGE, false, 1e-3); // at the limit: saturation begins
        assert!(e.saturated());
        let out = e.update(4, 0, RANGE, false, 1e-3);
        assert!(out > RANGE, "{out}");
        // Just inside the limit: in range.
        assert_eq!(e.update(6, 0, RANGE - 2e-6, false, 1e-3), RANGE - 2e-6);
    }

    #[test]
    fn tracks_the_true_error_of_the_simulated_cell() {
        let p = ConveyorParams {
            belt_speed_m_per_s: 0.266,
            first_arrival_s: 0.3,
            ..Default::default()
        };
        let mut cell = ConveyorCell::new(p.clone()).unwrap();
        let mut e = PredictiveEstimator::new(PredictiveConfig::new(
            Mode::Predictive,
            p.sensor_range_m,
            p.sensor_resolution_m,
            true,
            p.belt_count_m(),
            p.table_count_m,
        ))
        .unwrap();
        let mut started = false;
        let mut worst: f64 = 0.0;
        let mut saturated_cycles = 0;
        for k in 0..600 {
            let r = cell.sense();
            let out = e.update(
                r.belt_counts,
                r.table_counts,
                r.rel_e_m,
                r.rel_saturated,
                1e-3,
            );
            if !started && r.workpiece_count >= 1 {
                started = true;
                e.reset_episode();
            }
            if started && e.saturated() {
                saturated_cycles += 1;
                worst = worst.max((out - cell.truth().e_m).abs());
            }
            // A table that moves a little (0.5 V).
            cell.step(if k > 300 { 0.5 } else { 0.0 }, 1e-3);
        }
        assert!(saturated_cycles > 200);
        // Belt count 77 um, table count 10 um, belt filter lag over the 1 % ripple.
        assert!(worst < 0.3e-3, "worst estimate error {worst}");
    }

    #[test]
    fn invalid_config_is_refused() {
        let mut c =
            PredictiveConfig::new(Mode::Predictive, RANGE, 1e-6, true, BELT_COUNT, TABLE_COUNT);
        c.belt_filter_tau_s = -1.0;
        assert!(PredictiveEstimator::new(c)
            .unwrap_err()
            .to_string()
            .contains("belt_filter_tau_s"));
    }
}
