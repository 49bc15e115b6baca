//! The conveyor tracking cell: a belt carrying workpieces, a table axis that follows them, and the
//! sensors a real cell has.
//!
//! Reconstruction (shared/specs/conveyor.md): the table is a DC servo with ball screw,
//! P(s) = K / (s (tau s + 1)) from amplifier voltage to table position; the belt runs at a set
//! speed with a small ripple; a photo eye at the start mark counts workpieces; the belt encoder is
//! quantised (counts per pulley revolution), the table encoder has 10 um counts; the relative
//! sensor measures workpiece minus table with a +-2 mm linear range, ~1 um resolution and a few um
//! of noise, and sits at its range limit outside it, with or without a saturation flag.
//!
//! The table's linear part is integrated exactly for a voltage held over the step (zero-order
//! hold), so the step size changes nothing but the hold; Coulomb friction, when configured, is
//! applied as an opposing voltage that cannot reverse the motion within a step.

use crate::SimError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Everything about the cell that a user may change. SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct ConveyorParams {
    /// Servo gain K: table speed per volt at steady state, m/(V s). The spec: 10 cm/(V s).
    pub gain_m_per_v_s: f64,
    /// Servo time constant tau, s.
    pub tau_s: f64,
    /// Amplifier limit |u|, V.
    pub voltage_limit_v: f64,
    /// Coulomb friction as an equivalent voltage, V (0 = none).
    pub coulomb_friction_v: f64,
    /// Nominal belt speed, m/s.
    pub belt_speed_m_per_s: f64,
    /// Belt speed ripple, relative amplitude (0.01 = 1 %), and its frequency, Hz.
    pub belt_ripple_rel: f64,
    pub belt_ripple_hz: f64,
    /// Belt encoder counts per pulley revolution and pulley diameter, m.
    pub belt_counts_per_rev: u32,
    pub belt_pulley_diameter_m: f64,
    /// Table encoder count, m.
    pub table_count_m: f64,
    /// Relative sensor: half-range of the linear range, resolution and noise (1 sigma), m.
    pub sensor_range_m: f64,
    pub sensor_resolution_m: f64,
    pub sensor_noise_m: f64,
    /// Whether the relative sensor has a saturation output.
    pub sensor_has_flag: bool,
    /// A workpiece passes the start mark every this many seconds; the first at `first_arrival_s`.
    pub workpiece_period_s: f64,
    pub first_arrival_s: f64,
    /// Seed of the sensor noise.
    pub seed: u64,
}

impl Default for ConveyorParams {
    fn default() -> Self {
        Self {
            gain_m_per_v_s: 0.10,
            tau_s: 0.05,
            voltage_limit_v: 10.0,
            coulomb_friction_v: 0.0,
            belt_speed_m_per_s: 0.20,
            belt_ripple_rel: 0.01,
            belt_ripple_hz: 1.5,
            belt_counts_per_rev: 2048,
            belt_pulley_diameter_m: 0.05,
            table_count_m: 10e-6,
            sensor_range_m: 2e-3,
            sensor_resolution_m: 1e-6,
            sensor_noise_m: 3e-6,
            sensor_has_flag: true,
            workpiece_period_s: 3.0,
            first_arrival_s: 0.5,
            seed: 1,
        }
    }
}

impl ConveyorParams {
    /// Checks every value; the message names the field and the reason.
    pub fn validate(&self) -> Result<(), SimError> {
        let positive = [
            ("gain_m_per_v_s", self.gain_m_per_v_s),
            ("tau_s", self.tau_s),
            ("voltage_limit_v", self.voltage_limit_v),
            ("belt_pulley_diameter_m", self.belt_pulley_diameter_m),
            ("table_count_m", self.table_count_m),
            ("sensor_range_m", self.sensor_range_m),
            ("sensor_resolution_m", self.sensor_resolution_m),
            ("workpiece_period_s", self.workpiece_period_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::InvalidParameter {
                    name,
                    value: v,
                    requirement: "a positive finite number",
                });
            }
        }
        let non_negative = [
            ("coulomb_friction_v", self.coulomb_friction_v),
            ("belt_speed_m_per_s", self.belt_speed_m_per_s),
            ("belt_ripple_rel", self.belt_ripple_rel),
            ("belt_ripple_hz", self.belt_ripple_hz),
            ("sensor_noise_m", self.sensor_noise_m),
            ("first_arrival_s", self.first_arrival_s),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::InvalidParameter {
                    name,
                    value: v,
                    requirement: "finite and >= 0",
                });
            }
        }
        if self.belt_ripple_rel >= 1.0 {
            return Err(SimError::InvalidParameter {
                name: "belt_ripple_rel",
                value: self.belt_ripple_rel,
                requirement: "below 1 (the belt never runs backwards)",
            });
        }
        if self.belt_counts_per_rev == 0 {
            return Err(SimError::InvalidSetting {
                name: "belt_counts_per_rev",
                requirement: "at least 1",
            });
        }
        Ok(())
    }

    /// Belt travel per encoder count, m.
    pub fn belt_count_m(&self) -> f64 {
        core::f64::consts::PI * self.belt_pulley_diameter_m / self.belt_counts_per_rev as f64
    }
}

/// What the cell's sensors read at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ConveyorReading {
    pub belt_counts: i64,
    pub table_counts: i64,
    /// Workpiece minus table as the sensor reads it (quantised, noisy, clipped), m.
    pub rel_e_m: f64,
    /// The sensor's saturation output (always false without one).
    pub rel_saturated: bool,
    pub workpiece_count: u32,
}

/// The true state, for evaluation; no real sensor gives this.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ConveyorTruth {
    pub t_s: f64,
    pub table_x_m: f64,
    pub table_v_m_per_s: f64,
    pub belt_x_m: f64,
    pub belt_v_m_per_s: f64,
    /// Position of the current workpiece relative to the start mark (negative before it arrives).
    pub workpiece_x_m: f64,
    /// Workpiece minus table, m.
    pub e_m: f64,
    /// Voltage applied over the last step after the limit, V.
    pub applied_u_v: f64,
}

/// The cell, advanced by explicit steps.
#[derive(Debug, Clone)]
pub struct ConveyorCell {
    p: ConveyorParams,
    t_s: f64,
    table_x_m: f64,
    table_v_m_per_s: f64,
    applied_u_v: f64,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
}

impl ConveyorCell {
    pub fn new(p: ConveyorParams) -> Result<Self, SimError> {
        p.validate()?;
        let noise =
            Normal::new(0.0, p.sensor_noise_m).map_err(|source| SimError::NoiseDistribution {
                name: "sensor_noise_m",
                source,
            })?;
        Ok(Self {
            rng: ChaCha8Rng::seed_from_u64(p.seed),
            noise,
            p,
            t_s: 0.0,
            table_x_m: 0.0,
            table_v_m_per_s: 0.0,
            applied_u_v: 0.0,
        })
    }

    pub fn params(&self) -> &ConveyorParams {
        &self.p
    }

    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Belt position at time t (the exact integral of the rippled speed), m.
    fn belt_x_at(&self, t_s: f64) -> f64 {
        let v = self.p.belt_speed_m_per_s;
        if self.p.belt_ripple_hz == 0.0 {
            return v * t_s;
        }
        let w = 2.0 * core::f64::consts::PI * self.p.belt_ripple_hz;
        v * t_s + v * self.p.belt_ripple_rel * (1.0 - (w * t_s).cos()) / w
    }

    fn belt_v_at(&self, t_s: f64) -> f64 {
        let w = 2.0 * core::f64::consts::PI * self.p.belt_ripple_hz;
        self.p.belt_speed_m_per_s * (1.0 + self.p.belt_ripple_rel * (w * t_s).sin())
    }

    /// Workpieces that have passed the start mark by time t.
    fn arrivals_at(&self, t_s: f64) -> u32 {
        if t_s < self.p.first_arrival_s {
            0
        } else {
            ((t_s - self.p.first_arrival_s) / self.p.workpiece_period_s).floor() as u32 + 1
        }
    }

    /// Position of the current workpiece relative to the start mark: the latest one that passed,
    /// or the first one still upstream.
    fn workpiece_x_at(&self, t_s: f64) -> f64 {
        let n = self.arrivals_at(t_s).max(1);
        let arrival_s = self.p.first_arrival_s + (n - 1) as f64 * self.p.workpiece_period_s;
        self.belt_x_at(t_s) - self.belt_x_at(arrival_s)
    }

    /// Holds voltage `u_v` (clipped to the amplifier limit) for `dt_s`. Non-finite input is
    /// treated as 0 V: an amplifier does not produce NaN volts.
    pub fn step(&mut self, u_v: f64, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let lim = self.p.voltage_limit_v;
        let u = if u_v.is_finite() {
            u_v.clamp(-lim, lim)
        } else {
            0.0
        };
        self.applied_u_v = u;
        let k = self.p.gain_m_per_v_s;
        let tau = self.p.tau_s;
        let mut u_eff = u;
        let f = self.p.coulomb_friction_v;
        if f > 0.0 {
            if self.table_v_m_per_s != 0.0 {
                u_eff -= f * self.table_v_m_per_s.signum();
            } else if u.abs() <= f {
                u_eff = 0.0;
            } else {
                u_eff -= f * u.signum();
            }
        }
        // Exact solution of tau v' + v = K u over the step, and x' = v.
        let a = (-dt_s / tau).exp();
        let v_ss = k * u_eff;
        let v0 = self.table_v_m_per_s;
        let mut v1 = v_ss + (v0 - v_ss) * a;
        let mut dx = v_ss * dt_s + (v0 - v_ss) * tau * (1.0 - a);
        // Friction stops the table rather than reversing it within a step.
        if f > 0.0 && v0 != 0.0 && v1.signum() != v0.signum() && (k * u).abs() <= k * f {
            v1 = 0.0;
            dx = v0 * tau * (1.0 - a).min(1.0);
        }
        self.table_x_m += dx;
        self.table_v_m_per_s = v1;
        self.t_s += dt_s;
    }

    /// Reads the sensors (advances the noise generator).
    pub fn sense(&mut self) -> ConveyorReading {
        let truth = self.truth();
        let range = self.p.sensor_range_m;
        let noisy = truth.e_m + self.noise.sample(&mut self.rng);
        let res = self.p.sensor_resolution_m;
        let quantised = (noisy / res).round() * res;
        let saturated = truth.e_m.abs() >= range;
        let rel_e_m = quantised.clamp(-range, range);
        ConveyorReading {
            belt_counts: (truth.belt_x_m / self.p.belt_count_m()).floor() as i64,
            table_counts: (truth.table_x_m / self.p.table_count_m).round() as i64,
            rel_e_m,
            rel_saturated: self.p.sensor_has_flag && saturated,
            workpiece_count: self.arrivals_at(self.t_s),
        }
    }

    pub fn truth(&self) -> ConveyorTruth {
        let workpiece_x_m = self.workpiece_x_at(self.t_s);
        ConveyorTruth {
            t_s: self.t_s,
            table_x_m: self.table_x_m,
            table_v_m_per_s: self.table_v_m_per_s,
            belt_x_m: self.belt_x_at(self.t_s),
            belt_v_m_per_s: self.belt_v_at(self.t_s),
            workpiece_x_m,
            e_m: workpiece_x_m - self.table_x_m,
            applied_u_v: self.applied_u_v,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet() -> ConveyorParams {
        ConveyorParams {
            belt_ripple_rel: 0.0,
            sensor_noise_m: 0.0,
            ..Default::default()
        }
    }

    #[test]
    fn step_response_matches_the_transfer_function() {
        // Constant u from rest: v(t) = K u (1 - e^{-t/tau}), x(t) = K u (t - tau (1 - e^{-t/tau})).
        let p = quiet();
        let (k, tau) = (p.gain_m_per_v_s, p.tau_s);
        let mut cell = ConveyorCell::new(p).unwrap();
        for _ in 0..500 {
            cell.step(2.0, 1e-3);
        }
        let t = 0.5;
        let tr = cell.truth();
        let x = k * 2.0 * (t - tau * (1.0 - (-t / tau).exp()));
        let v = k * 2.0 * (1.0 - (-t / tau).exp());
        assert!((tr.table_x_m - x).abs() < 1e-12, "{} vs {x}", tr.table_x_m);
        assert!((tr.table_v_m_per_s - v).abs() < 1e-12);
    }

    #[test]
    fn step_size_does_not_change_the_held_response() {
        let mut a = ConveyorCell::new(quiet()).unwrap();
        let mut b = ConveyorCell::new(quiet()).unwrap();
        for _ in 0..100 {
            a.step(3.0, 1e-3);
        }
        for _ in 0..1000 {
            b.step(3.0, 1e-4);
        }
        assert!((a.truth().table_x_m - b.truth().table_x_m).abs() < 1e-12);
    }

    #[test]
    fn voltage_is_limited_and_nan_is_zero() {
        let mut cell = ConveyorCell::new(quiet()).unwrap();
        cell.step(1e6, 1e-3);
        assert_eq!(cell.truth().applied_u_v, 10.0);
        cell.step(f64::NAN, 1e-3);
        assert_eq!(cell.truth().applied_u_v, 0.0);
        assert!(cell.truth().table_x_m.is_finite());
    }

    #[test]
    fn sensor_saturates_at_its_range_with_and_without_flag() {
        for flag in [true, false] {
            let p = ConveyorParams {
                sensor_has_flag: flag,
                first_arrival_s: 0.0,
                ..quiet()
            };
            let mut cell = ConveyorCell::new(p).unwrap();
            // Table at rest, workpiece arriving at 0.2 m/s: 2 mm after 10 ms.
            cell.step(0.0, 0.005);
            let r = cell.sense();
            assert!((r.rel_e_m - 1e-3).abs() < 2e-6, "{}", r.rel_e_m);
            assert!(!r.rel_saturated);
            cell.step(0.0, 0.1);
            let r = cell.sense();
            assert_eq!(r.rel_e_m, 2e-3);
            assert_eq!(r.rel_saturated, flag);
            assert!(cell.truth().e_m > 0.019);
        }
    }

    #[test]
    fn workpieces_arrive_on_schedule_at_the_start_mark() {
        let p = ConveyorParams {
            first_arrival_s: 0.5,
            workpiece_period_s: 1.0,
            ..quiet()
        };
        let mut cell = ConveyorCell::new(p).unwrap();
        cell.step(0.0, 0.25);
        assert_eq!(cell.sense().workpiece_count, 0);
        assert!((cell.truth().workpiece_x_m + 0.05).abs() < 1e-12);
        cell.step(0.0, 0.5);
        assert_eq!(cell.sense().workpiece_count, 1);
        assert!((cell.truth().workpiece_x_m - 0.05).abs() < 1e-12);
        cell.step(0.0, 1.0);
        assert_eq!(cell.sense().workpiece_count, 2);
    }

    #[test]
    fn encoders_quantise() {
        let mut cell = ConveyorCell::new(quiet()).unwrap();
        cell.step(1.0, 0.3);
        let r = cell.sense();
        let tr = cell.truth();
        let count = cell.params().belt_count_m();
        assert!((r.belt_counts as f64 * count - tr.belt_x_m).abs() <= count);
        assert!((r.table_counts as f64 * 10e-6 - tr.table_x_m).abs() <= 5e-6 + 1e-12);
    }

    #[test]
    fn same_seed_same_noise() {
        let p = ConveyorParams::default();
        let mut a = ConveyorCell::new(p.clone()).unwrap();
        let mut b = ConveyorCell::new(p).unwrap();
        for _ in 0..100 {
            a.step(0.1, 1e-3);
            b.step(0.1, 1e-3);
            assert_eq!(a.sense(), b.sense());
        }
    }

    #[test]
    fn invalid_params_name_the_field() {
        let p = ConveyorParams {
            tau_s: -1.0,
            ..Default::default()
        };
        assert!(ConveyorCell::new(p)
            .unwrap_err()
            .to_string()
            .contains("tau_s"));
    }

    #[test]
    fn friction_holds_a_table_at_rest_below_breakaway() {
        let p = ConveyorParams {
            coulomb_friction_v: 0.5,
            ..quiet()
        };
        let mut cell = ConveyorCell::new(p).unwrap();
        for _ in 0..100 {
            cell.step(0.4, 1e-3);
        }
        assert_eq!(cell.truth().table_x_m, 0.0);
        for _ in 0..100 {
            cell.step(1.0, 1e-3);
        }
        assert!(cell.truth().table_x_m > 0.0);
    }
}
