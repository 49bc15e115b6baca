//! A proximate time-optimal servo (PTOS; Workman 1987, Franklin, Powell and Workman, "Digital
//! Control of Dynamic Systems", ch. 14) for the conveyor table's catch-up under the voltage limit.
//!
//! Error coordinates. With e = x_workpiece - x_table, the relative speed r = v_table - v_belt and
//! the deviation du = u - v_b / K from the voltage that holds the belt's speed, the servo
//! K / (s (tau s + 1)) gives
//!   e' = -r,   tau r' = K du - r.
//! The time-optimal catch-up from e > 0 is full voltage until the state meets the switching
//! curve, then full braking along it. Braking with K du = -A (A = K U + v_b for e > 0: the limit
//! U below the holding voltage; K U - v_b for e < 0) from r reaches r = 0 after the distance
//!   S_A(r) = A tau (q - 1 - ln q),   q = 1 + r / A,
//! a closed form of the first-order lag, so the curve is exact for this plant (no double
//! integrator approximation of the lag).
//!
//! The law. PTOS replaces the bang-bang switch by a saturated velocity loop on a target speed
//! f(e): du = k2 (f(e) - r), u = clamp(v_b / K + du + integral, +-U), where beyond |e| > e_l
//! f(e) = sign(e) (G(|e|) - c), G the inverse of S with the braking authority scaled by
//! `decel_fraction` (alpha < 1 leaves authority for a plant slower than the model), and near the
//! origin f(e) = (k1 / k2) e, a linear PD region. With m = K k2 (the velocity loop's gain) and
//! k1 = K k2^2 / (2 tau), f and its slope are continuous at e_l: G'(e_l) = k1 / k2 gives the
//! speed there r_l = alpha A / (m / 2 - 1), and c makes the values meet. In the linear region an
//! integral of e (conditionally integrated: only there and unsaturated) removes the offset of a
//! wrong feed-forward gain; the linear region's characteristic polynomial is
//!   tau s^3 + (1 + m) s^2 + K k1 s + K k1 w_i.
//!
//! State. e and r come from a two-state observer on the model (the relative sensor, or the
//! predictive estimate while it saturates, corrects e; r is never differentiated from encoder
//! counts), and the observer predicts over the command's delay (`delay_cycles`, 0 or 1: the
//! command computed from a sample applied at the next sample) so that the law acts on the state
//! the command will meet. No allocation; all state is a few numbers.

/// Configuration, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatchUpConfig {
    /// Model servo gain K, m/(V s), and time constant tau, s.
    pub gain_m_per_v_s: f64,
    pub tau_s: f64,
    /// Amplifier limit U, V.
    pub voltage_limit_v: f64,
    /// Cycle period, s.
    pub dt_s: f64,
    /// Share of the braking authority the switching curve plans with (0 < alpha <= 1).
    pub decel_fraction: f64,
    /// m = K k2, the gain of the velocity loop (> 2); the linear region's bandwidth is about
    /// m / (sqrt 2 tau).
    pub loop_gain: f64,
    /// Integral action of the linear region, rad/s (0 = none).
    pub integral_rad_s: f64,
    /// Both observer poles, rad/s.
    pub observer_rad_s: f64,
    /// Cycles between the sample and the command's application (0 or 1).
    pub delay_cycles: u32,
}

impl CatchUpConfig {
    /// The defaults for a servo with these parameters at this period.
    pub fn new(gain_m_per_v_s: f64, tau_s: f64, voltage_limit_v: f64, dt_s: f64) -> Self {
        Self {
            gain_m_per_v_s,
            tau_s,
            voltage_limit_v,
            dt_s,
            decel_fraction: 0.6,
            loop_gain: 12.0,
            integral_rad_s: 15.0,
            observer_rad_s: 400.0,
            delay_cycles: 1,
        }
    }

    pub fn validate(&self) -> Result<(), CatchUpError> {
        let positive = [
            ("gain_m_per_v_s", self.gain_m_per_v_s),
            ("tau_s", self.tau_s),
            ("voltage_limit_v", self.voltage_limit_v),
            ("dt_s", self.dt_s),
            ("observer_rad_s", self.observer_rad_s),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(CatchUpError {
                    name,
                    value,
                    requirement: "positive and finite",
                });
            }
        }
        let checks = [
            (
                "decel_fraction",
                self.decel_fraction,
                self.decel_fraction > 0.0 && self.decel_fraction <= 1.0,
                "in (0, 1]",
            ),
            (
                "loop_gain",
                self.loop_gain,
                self.loop_gain > 2.0 && self.loop_gain <= 1000.0,
                "in (2, 1000]",
            ),
            (
                "integral_rad_s",
                self.integral_rad_s,
                self.integral_rad_s >= 0.0 && self.integral_rad_s <= 1e4,
                "in [0, 1e4]",
            ),
            (
                "observer_rad_s",
                self.observer_rad_s,
                self.observer_rad_s * self.dt_s < 2.0,
                "below 2 / dt_s (a discrete pole inside the unit circle and positive)",
            ),
            (
                "delay_cycles",
                self.delay_cycles as f64,
                self.delay_cycles <= 1,
                "0 or 1",
            ),
        ];
        for (name, value, ok, requirement) in checks {
            if !(value.is_finite() && ok) {
                return Err(CatchUpError {
                    name,
                    value,
                    requirement,
                });
            }
        }
        Ok(())
    }
}

/// A parameter outside its domain: `"{name} must be {requirement}, got {value}"`.
#[derive(Debug, Clone, PartialEq)]
pub struct CatchUpError {
    pub name: &'static str,
    pub value: f64,
    pub requirement: &'static str,
}

impl std::fmt::Display for CatchUpError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} must be {}, got {}",
            self.name, self.requirement, self.value
        )
    }
}

impl std::error::Error for CatchUpError {}

/// The braking distance S_A(r) from relative speed r >= 0 with authority A (m/s of K du), m.
pub fn braking_distance(r_m_per_s: f64, authority_m_per_s: f64, tau_s: f64) -> f64 {
    authority_m_per_s * tau_s * x_minus_ln_1p(r_m_per_s / authority_m_per_s)
}

/// x - ln(1 + x), by its series near 0 where the difference cancels.
fn x_minus_ln_1p(x: f64) -> f64 {
    if x.abs() < 0.1 {
        // sum over k >= 2 of (-1)^k x^k / k, to x^14 (the next term is below 1e-16 of the sum).
        let mut term = x;
        let mut sum = 0.0;
        for k in 2..=14 {
            term *= -x;
            sum -= term / k as f64;
        }
        sum
    } else {
        x - x.ln_1p()
    }
}

/// e^s - 1 - s, by its series near 0 where the difference cancels.
fn exp_m1_minus(s: f64) -> f64 {
    if s.abs() < 0.1 {
        let mut term = s;
        let mut sum = 0.0;
        for k in 2..=14 {
            term *= s / k as f64;
            sum += term;
        }
        sum
    } else {
        s.exp_m1() - s
    }
}

/// The inverse of [`braking_distance`]: the relative speed from which braking with authority A
/// covers exactly `e_m` >= 0. Newton on s = ln q of e^s - 1 - s = y, started from the smaller of
/// two upper bounds of the root (sqrt(2 y) and ln(2 (1 + y))): the function is convex and
/// increasing, so the iterates fall monotonically onto the root.
pub fn braking_speed(e_m: f64, authority_m_per_s: f64, tau_s: f64) -> f64 {
    let y = e_m / (authority_m_per_s * tau_s);
    if y.is_nan() || y <= 0.0 {
        return 0.0;
    }
    let mut s = (2.0 * y).sqrt().min((2.0 * (1.0 + y)).ln());
    for _ in 0..30 {
        let h = exp_m1_minus(s) - y;
        let d = s.exp_m1();
        if d <= 0.0 {
            break;
        }
        let step = h / d;
        s -= step;
        if step.abs() <= 1e-14 * s.abs().max(1e-300) {
            break;
        }
    }
    authority_m_per_s * s.exp_m1()
}

/// One side of the target-speed curve: braking authority, the linear region's edge and offset.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Side {
    authority: f64,
    e_l: f64,
    c: f64,
}

/// The law's state and its derived gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatchUp {
    cfg: CatchUpConfig,
    /// Velocity-loop gain k2, V/(m/s), and position gain k1, V/m.
    k2: f64,
    k1: f64,
    /// Integral gain, V/(m s).
    ki: f64,
    /// The model's ZOH step: e+ = e + phi_er r + gamma_e du, r+ = a r + gamma_r du.
    phi_er: f64,
    a: f64,
    gamma_e: f64,
    gamma_r: f64,
    /// Current-estimator gains (corrected = prior + l (y - e_prior)).
    l_e: f64,
    l_r: f64,
    /// Prior estimate of (e, r) at this cycle's sample.
    e_prior: f64,
    r_prior: f64,
    integral: f64,
    /// The command computed last cycle (what is applied until this cycle's takes over).
    u_prev: f64,
    started: bool,
}

impl CatchUp {
    pub fn new(cfg: CatchUpConfig) -> Result<Self, CatchUpError> {
        cfg.validate()?;
        let (k, tau, dt) = (cfg.gain_m_per_v_s, cfg.tau_s, cfg.dt_s);
        let k2 = cfg.loop_gain / k;
        let k1 = k * k2 * k2 / (2.0 * tau);
        let a = (-dt / tau).exp();
        let b = tau * (1.0 - a);
        let phi_er = -b;
        let gamma_r = (1.0 - a) * k;
        let gamma_e = -k * (dt - b);
        // Prior error dynamics Phi - lp C with C = [1 0], both poles at z0.
        let z0 = (-cfg.observer_rad_s * dt).exp();
        let lp_e = 1.0 + a - 2.0 * z0;
        let lp_r = ((1.0 - lp_e) * a - z0 * z0) / b;
        // l = Phi^-1 lp, Phi = [[1, -b], [0, a]].
        let l_r = lp_r / a;
        let l_e = lp_e + b * l_r;
        Ok(Self {
            cfg,
            k2,
            k1,
            ki: k1 * cfg.integral_rad_s,
            phi_er,
            a,
            gamma_e,
            gamma_r,
            l_e,
            l_r,
            e_prior: 0.0,
            r_prior: 0.0,
            integral: 0.0,
            u_prev: 0.0,
            started: false,
        })
    }

    pub fn config(&self) -> &CatchUpConfig {
        &self.cfg
    }

    /// Forgets the episode: the next `step` starts the observer from its inputs.
    pub fn reset(&mut self) {
        self.started = false;
        self.integral = 0.0;
        self.u_prev = 0.0;
        self.e_prior = 0.0;
        self.r_prior = 0.0;
    }

    /// The gains (k1 V/m, k2 V/(m/s), ki V/(m s)).
    pub fn gains(&self) -> (f64, f64, f64) {
        (self.k1, self.k2, self.ki)
    }

    fn side(&self, sign: f64, v_b: f64) -> Side {
        let cfg = &self.cfg;
        let ku = cfg.gain_m_per_v_s * cfg.voltage_limit_v;
        // Braking from e > 0 has the limit below the holding voltage, from e < 0 above it.
        let full = (ku + sign * v_b).max(1e-3 * ku);
        let authority = cfg.decel_fraction * full;
        let m = cfg.loop_gain;
        let r_l = authority / (0.5 * m - 1.0);
        let e_l = braking_distance(r_l, authority, cfg.tau_s);
        let c = r_l - self.k1 / self.k2 * e_l;
        Side { authority, e_l, c }
    }

    /// The target relative speed f(e) at belt speed v_b, and whether e is in the linear region.
    pub fn target_speed(&self, e_m: f64, v_b_m_per_s: f64) -> (f64, bool) {
        let sign = if e_m >= 0.0 { 1.0 } else { -1.0 };
        let s = self.side(sign, v_b_m_per_s);
        if e_m.abs() <= s.e_l {
            (self.k1 / self.k2 * e_m, true)
        } else {
            (
                sign * (braking_speed(e_m.abs(), s.authority, self.cfg.tau_s) - s.c),
                false,
            )
        }
    }

    /// The command for the estimated state (e, r) at the instant it will act, without the
    /// integral's update: (u within the limit, the unclamped u, in the linear region).
    fn command(&self, e_m: f64, r_m_per_s: f64, v_b: f64) -> (f64, f64, bool) {
        let (f, linear) = self.target_speed(e_m, v_b);
        let u = v_b / self.cfg.gain_m_per_v_s + self.k2 * (f - r_m_per_s) + self.ki * self.integral;
        let lim = self.cfg.voltage_limit_v;
        (u.clamp(-lim, lim), u, linear)
    }

    /// One cycle: the error the sensor (or the predictive estimate) gives now, m, the belt speed
    /// estimate, m/s, and the table's speed, m/s (read only on the first cycle of an episode, to
    /// start the observer at the relative speed r = v_t - v_b); returns the voltage, within the
    /// limit.
    #[inline]
    pub fn step(&mut self, e_m: f64, belt_v_m_per_s: f64, table_v_m_per_s: f64) -> f64 {
        let y = if e_m.is_finite() { e_m } else { self.e_prior };
        let v_b = if belt_v_m_per_s.is_finite() {
            belt_v_m_per_s
        } else {
            0.0
        };
        let hold = v_b / self.cfg.gain_m_per_v_s;
        let (e, r) = if self.started {
            let innov = y - self.e_prior;
            (
                self.e_prior + self.l_e * innov,
                self.r_prior + self.l_r * innov,
            )
        } else {
            self.started = true;
            let v_t = if table_v_m_per_s.is_finite() {
                table_v_m_per_s
            } else {
                0.0
            };
            self.u_prev = hold.clamp(-self.cfg.voltage_limit_v, self.cfg.voltage_limit_v);
            (y, v_t - v_b)
        };
        // The state the new command meets: one model step ahead with the pending command when
        // the command acts a cycle late.
        let (e_act, r_act) = if self.cfg.delay_cycles == 1 {
            self.predict(e, r, self.u_prev - hold)
        } else {
            (e, r)
        };
        let (u, u_raw, linear) = self.command(e_act, r_act, v_b);
        if linear && u == u_raw {
            self.integral += e_act * self.cfg.dt_s;
        }
        let applied_now = if self.cfg.delay_cycles == 1 {
            self.u_prev
        } else {
            u
        };
        (self.e_prior, self.r_prior) = self.predict(e, r, applied_now - hold);
        self.u_prev = u;
        u
    }

    fn predict(&self, e: f64, r: f64, du: f64) -> (f64, f64) {
        (
            e + self.phi_er * r + self.gamma_e * du,
            self.a * r + self.gamma_r * du,
        )
    }

    /// The estimated (e, r) for the next sample.
    pub fn estimate(&self) -> (f64, f64) {
        (self.e_prior, self.r_prior)
    }

    /// The sampled closed loop in the linear region (v_b = 0, small signals) on a plant with gain
    /// `k` and time constant `tau`: the exact ZOH plant, the observer, the delay and the integral,
    /// as the Jacobian of one cycle's map (exact: the map is linear there). State
    /// [e, r (plant), e_prior, r_prior, integral, u_prev]; stable iff its spectral radius < 1.
    pub fn linear_loop_matrix(&self, k: f64, tau: f64) -> nalgebra::DMatrix<f64> {
        let dt = self.cfg.dt_s;
        let map = |x: &[f64; 6]| -> [f64; 6] {
            let mut c = *self;
            c.started = true;
            (c.e_prior, c.r_prior, c.integral, c.u_prev) = (x[2], x[3], x[4], x[5]);
            let u = c.step(x[0], 0.0, 0.0);
            let a = (-dt / tau).exp();
            // With no delay the new command acts over this cycle, else the previous one does.
            let applied = if self.cfg.delay_cycles == 1 { x[5] } else { u };
            let r1 = a * x[1] + (1.0 - a) * k * applied;
            let e1 = x[0] - tau * (1.0 - a) * x[1] - k * applied * (dt - tau * (1.0 - a));
            [e1, r1, c.e_prior, c.r_prior, c.integral, u]
        };
        let scale = [1e-6, 1e-5, 1e-6, 1e-5, 1e-9, 1e-4];
        let mut m = nalgebra::DMatrix::zeros(6, 6);
        for j in 0..6 {
            let mut x = [0.0; 6];
            x[j] = scale[j];
            let y = map(&x);
            for i in 0..6 {
                m[(i, j)] = y[i] / scale[j];
            }
        }
        m
    }

    /// The linear region's continuous characteristic polynomial's roots, rad/s (the loop without
    /// sampling, observer or delay): tau s^3 + (1 + m) s^2 + K k1 s + K ki.
    pub fn linear_region_poles(&self) -> [nalgebra::Complex<f64>; 3] {
        let k = self.cfg.gain_m_per_v_s;
        let tau = self.cfg.tau_s;
        let m = nalgebra::Matrix3::new(
            -(1.0 + self.cfg.loop_gain) / tau,
            -k * self.k1 / tau,
            -k * self.ki / tau,
            1.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
        );
        let ev = m.complex_eigenvalues();
        [ev[0], ev[1], ev[2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rtcd_sim::conveyor::{ConveyorCell, ConveyorParams};

    const K: f64 = 0.10;
    const TAU: f64 = 0.05;
    const U: f64 = 10.0;
    const DT: f64 = 1e-3;

    fn law() -> CatchUp {
        CatchUp::new(CatchUpConfig::new(K, TAU, U, DT)).unwrap()
    }

    /// The time-optimal catch-up found by brute force on the simulated cell, independent of the
    /// closed forms: +U until t1, then -U until the table is back at the belt's speed; t1 by
    /// bisection on the sign of e at that instant. Returns the catch-up time.
    fn bang_bang_by_simulation(v_b: f64, k: f64, tau: f64) -> f64 {
        let dt = 2e-6;
        let run = |t1: f64| -> (f64, f64) {
            let mut cell = ConveyorCell::new(ConveyorParams {
                belt_speed_m_per_s: v_b,
                belt_ripple_rel: 0.0,
                sensor_noise_m: 0.0,
                gain_m_per_v_s: k,
                tau_s: tau,
                first_arrival_s: 0.0,
                ..Default::default()
            })
            .unwrap();
            let mut t = 0.0;
            loop {
                let u = if t < t1 { U } else { -U };
                cell.step(u, dt);
                t += dt;
                let tr = cell.truth();
                if t > t1 && tr.table_v_m_per_s <= v_b {
                    return (tr.e_m, t);
                }
                if t > 1.0 {
                    return (f64::NAN, t);
                }
            }
        };
        let (mut lo, mut hi) = (0.0, 0.5);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            // Switching too early leaves the table behind (e > 0).
            if run(mid).0 > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        run(0.5 * (lo + hi)).1
    }

    /// One tracking start on the simulated cell as the daemon's loop runs it (sample, law,
    /// command applied over the next cycle); true e each cycle, and the largest |u|.
    fn track(v_b: f64, k: f64, tau: f64, seconds: f64) -> (Vec<f64>, f64) {
        let mut cell = ConveyorCell::new(ConveyorParams {
            belt_speed_m_per_s: v_b,
            gain_m_per_v_s: k,
            tau_s: tau,
            first_arrival_s: 0.0,
            ..Default::default()
        })
        .unwrap();
        let mut c = law();
        let mut u_apply = 0.0;
        let mut e = Vec::new();
        let mut peak_u: f64 = 0.0;
        let mut e_est =
            crate::predictive::PredictiveEstimator::new(crate::predictive::PredictiveConfig::new(
                crate::predictive::Mode::Predictive,
                2e-3,
                1e-6,
                true,
                cell.params().belt_count_m(),
                10e-6,
            ))
            .unwrap();
        for _ in 0..(seconds / DT) as usize {
            let s = cell.sense();
            let fed = e_est.update(
                s.belt_counts,
                s.table_counts,
                s.rel_e_m,
                s.rel_saturated,
                DT,
            );
            e.push(cell.truth().e_m);
            // The belt speed as the daemon has it after its pre-roll (settled on the belt).
            let u = c.step(fed, v_b, 0.0);
            peak_u = peak_u.max(u.abs());
            cell.step(u_apply, DT);
            u_apply = u;
        }
        (e, peak_u)
    }

    fn settling(e: &[f64], band: f64) -> Option<f64> {
        match e.iter().rposition(|v| v.abs() > band) {
            None => Some(0.0),
            Some(i) if i + 1 < e.len() => Some((i + 1) as f64 * DT),
            Some(_) => None,
        }
    }

    #[test]
    fn braking_speed_inverts_braking_distance() {
        for a in [0.3, 1.0, 1.4] {
            for r in [1e-4, 0.01, 0.2, 1.0, 3.0] {
                let e = braking_distance(r, a, TAU);
                let back = braking_speed(e, a, TAU);
                assert!((back - r).abs() <= 1e-9 * r, "{a} {r}: {back}");
            }
        }
        assert_eq!(braking_speed(0.0, 1.0, TAU), 0.0);
        // Small speeds: the double integrator's r^2 / (2 a) with a = A / tau.
        let r = 1e-3;
        let e = braking_distance(r, 1.0, TAU);
        assert!((e / (r * r * TAU / 2.0) - 1.0).abs() < 1e-3);
    }

    #[test]
    fn braking_curve_is_the_plants_full_braking_trajectory() {
        // From relative speed r with u = -U at belt speed v_b, the simulated table covers
        // S_A(r) relative to the belt until it is back at the belt's speed.
        let v_b = 0.3;
        let r0 = 0.4;
        let mut cell = ConveyorCell::new(ConveyorParams {
            belt_speed_m_per_s: v_b,
            belt_ripple_rel: 0.0,
            first_arrival_s: 0.0,
            ..Default::default()
        })
        .unwrap();
        // Bring the table to v_b + r0 (hold the voltage for that speed for 2 s).
        for _ in 0..2000 {
            cell.step((v_b + r0) / K, 1e-3);
        }
        let e0 = cell.truth().e_m;
        while cell.truth().table_v_m_per_s > v_b {
            cell.step(-U, 1e-6);
        }
        let covered = e0 - cell.truth().e_m;
        let s = braking_distance(r0, K * U + v_b, TAU);
        assert!((covered - s).abs() < 1e-6, "{covered} vs {s}");
    }

    #[test]
    fn target_speed_is_continuous_with_its_slope_at_the_linear_edge() {
        let c = law();
        for v_b in [0.05, 0.266, 0.4] {
            for sign in [1.0, -1.0] {
                let s = c.side(sign, v_b);
                let h = 1e-9;
                let inside = c.target_speed(sign * (s.e_l - h), v_b).0;
                let outside = c.target_speed(sign * (s.e_l + h), v_b).0;
                assert!((inside - outside).abs() < 1e-6, "{v_b} {sign}");
                let further = c.target_speed(sign * (s.e_l + 2e-7), v_b).0;
                let slope_out = (further - outside) / (sign * (2e-7 - h));
                let (k1, k2, _) = c.gains();
                assert!((slope_out / (k1 / k2) - 1.0).abs() < 1e-3, "{slope_out}");
            }
        }
    }

    #[test]
    fn never_commands_beyond_the_limit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut c = law();
        for i in 0..20_000 {
            if i % 100 == 0 {
                c.reset();
            }
            let e = rng.random_range(-0.05..0.05);
            let vb = rng.random_range(0.0..0.5);
            let u = c.step(e, vb, rng.random_range(-1.0..1.0));
            assert!(u.abs() <= U, "{u}");
        }
        assert!(c.step(f64::NAN, f64::INFINITY, f64::NAN).abs() <= U);
    }

    fn linear_loop_matrix(k: f64, tau: f64) -> DMatrix<f64> {
        law().linear_loop_matrix(k, tau)
    }

    fn linear_loop_matrix_of(cfg: CatchUpConfig, k: f64, tau: f64) -> DMatrix<f64> {
        CatchUp::new(cfg).unwrap().linear_loop_matrix(k, tau)
    }

    #[test]
    fn linear_region_is_stable_on_the_model_and_the_corners() {
        let c = law();
        for p in c.linear_region_poles() {
            assert!(p.re < -10.0, "{p}");
        }
        for (k, tau) in [
            (K, TAU),
            (0.7 * K, 0.7 * TAU),
            (0.7 * K, 1.3 * TAU),
            (1.3 * K, 0.7 * TAU),
            (1.3 * K, 1.3 * TAU),
        ] {
            let m = linear_loop_matrix(k, tau);
            let rho = m
                .complex_eigenvalues()
                .iter()
                .map(|z| z.norm())
                .fold(0.0, f64::max);
            assert!(rho < 0.999, "K {k} tau {tau}: spectral radius {rho}");
        }
        // A velocity loop far too stiff for the period (r+ = (a - (1 - a) m) r) is unstable in
        // the same matrix: the test can fail.
        let cfg = CatchUpConfig {
            loop_gain: 200.0,
            ..CatchUpConfig::new(K, TAU, U, DT)
        };
        let rho = linear_loop_matrix_of(cfg, K, TAU)
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        assert!(rho > 1.0, "{rho}");
    }

    #[test]
    fn catches_up_within_twice_the_time_optimal_bound_and_never_beats_it() {
        for v_b in [0.0943, 0.20, 0.266, 0.40] {
            let bound = bang_bang_by_simulation(v_b, K, TAU);
            let (e, peak_u) = track(v_b, K, TAU, 1.0);
            let ts = settling(&e, 0.5e-3).unwrap();
            assert!(ts <= 2.0 * bound, "{v_b}: {ts} vs bound {bound}");
            assert!(peak_u <= U);
            // It uses the actuator: full voltage while catching up.
            assert!(peak_u > 0.99 * U, "{v_b}: peak {peak_u}");
            // Exact catch-up (|e| within 20 um, speed matched) is never faster than the bound.
            let exact = settling(&e, 20e-6).unwrap();
            assert!(exact >= bound, "{v_b}: {exact} < {bound}");
        }
    }

    #[test]
    fn corners_settle_within_four_times_their_bound() {
        for (k, tau) in [
            (0.7 * K, 0.7 * TAU),
            (0.7 * K, 1.3 * TAU),
            (1.3 * K, 0.7 * TAU),
            (1.3 * K, 1.3 * TAU),
        ] {
            for v_b in [0.05, 0.266, 0.4] {
                let bound = bang_bang_by_simulation(v_b, k, tau);
                let (e, _) = track(v_b, k, tau, 1.0);
                let ts = settling(&e, 0.5e-3);
                assert!(
                    ts.is_some_and(|t| t <= 4.0 * bound),
                    "K {k} tau {tau} v {v_b}: {ts:?} vs {bound}"
                );
            }
        }
    }

    #[test]
    fn refuses_bad_parameters_by_name() {
        let mut c = CatchUpConfig::new(K, TAU, U, DT);
        c.decel_fraction = 1.5;
        let e = CatchUp::new(c).unwrap_err();
        assert!(e.to_string().contains("decel_fraction"), "{e}");
        let mut c = CatchUpConfig::new(K, TAU, U, DT);
        c.loop_gain = 2.0;
        assert_eq!(CatchUp::new(c).unwrap_err().name, "loop_gain");
        let mut c = CatchUpConfig::new(K, TAU, U, DT);
        c.delay_cycles = 2;
        assert_eq!(CatchUp::new(c).unwrap_err().name, "delay_cycles");
    }
}
