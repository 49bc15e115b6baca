//! Discretisation and the allocation-free discrete SISO controller run in the cycle.
//!
//! `tustin` (bilinear, s = (2/T)(z-1)/(z+1)) maps the imaginary axis onto the unit circle, so a
//! stable controller stays stable and its H-infinity norm is kept exactly (only frequency is
//! warped: 1.3 % at 200 rad/s and 1 kHz); it is the choice for the controller. `zoh` (exact for
//! a held input) is what the plant sees from a DAC, used for the sampled closed loop.

use super::error::HinfError;
use super::state_space::{spectral_radius, StateSpace};
use nalgebra::DMatrix;

/// Largest controller order [`DiscreteController`] holds.
pub const MAX_ORDER: usize = 12;

/// A sample time must be finite and positive.
fn check_dt(dt_s: f64) -> Result<(), HinfError> {
    if dt_s.is_finite() && dt_s > 0.0 {
        Ok(())
    } else {
        Err(HinfError::InvalidParameter {
            name: "dt_s",
            value: dt_s,
            requirement: "positive",
        })
    }
}

/// Bilinear (Tustin) discretisation at sample time `dt_s`.
pub fn tustin(ss: &StateSpace, dt_s: f64) -> Result<StateSpace, HinfError> {
    check_dt(dt_s)?;
    let n = ss.order();
    let eye = DMatrix::<f64>::identity(n, n);
    let m = &eye - &ss.a * (dt_s / 2.0);
    let mi = m.try_inverse().ok_or(HinfError::TustinSingular)?;
    let ad = &mi * (&eye + &ss.a * (dt_s / 2.0));
    let bd = &mi * &ss.b * dt_s;
    let cd = &ss.c * &mi;
    let dd = &ss.d + &ss.c * &mi * &ss.b * (dt_s / 2.0);
    StateSpace::new(ad, bd, cd, dd)
}

/// Zero-order-hold discretisation at sample time `dt_s` (matrix exponential of [A B; 0 0] T).
pub fn zoh(ss: &StateSpace, dt_s: f64) -> Result<StateSpace, HinfError> {
    check_dt(dt_s)?;
    let (n, m) = (ss.order(), ss.inputs());
    let mut big = DMatrix::<f64>::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(&ss.a * dt_s));
    big.view_mut((0, n), (n, m)).copy_from(&(&ss.b * dt_s));
    let e = big.exp();
    StateSpace::new(
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
        ss.c.clone(),
        ss.d.clone(),
    )
}

/// A discrete SISO controller x+ = A x + B e + H (u_sat - u), u = C x + D e, u_sat = clamp(u).
/// H = 0 is the plain controller; a non-zero H (observer-form anti-windup, Astrom and Rundqwist
/// 1989) feeds back the part of u the amplifier could not deliver so that the states stay
/// consistent with the applied voltage while it saturates. Fixed-size storage: `step` performs no
/// allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscreteController {
    n: usize,
    a: [[f64; MAX_ORDER]; MAX_ORDER],
    b: [f64; MAX_ORDER],
    c: [f64; MAX_ORDER],
    d: f64,
    h: [f64; MAX_ORDER],
    x: [f64; MAX_ORDER],
    u_limit_v: f64,
    dt_s: f64,
}

impl DiscreteController {
    /// From a discrete SISO realisation, its sample time and the output limit (V).
    /// `anti_windup` chooses H as the steady-state predictor gain of (A, C) (a discrete Riccati
    /// equation iterated to convergence) so that A - H C is stable; false gives H = 0.
    pub fn new(
        ss: &StateSpace,
        dt_s: f64,
        u_limit_v: f64,
        anti_windup: bool,
    ) -> Result<Self, HinfError> {
        let n = ss.order();
        if ss.inputs() != 1 || ss.outputs() != 1 {
            return Err(HinfError::ControllerNotSiso {
                inputs: ss.inputs(),
                outputs: ss.outputs(),
            });
        }
        if n > MAX_ORDER {
            return Err(HinfError::ControllerOrder { n, max: MAX_ORDER });
        }
        if u_limit_v.is_nan() || u_limit_v <= 0.0 || !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(HinfError::ControllerLimits { u_limit_v, dt_s });
        }
        let mut k = Self {
            n,
            a: [[0.0; MAX_ORDER]; MAX_ORDER],
            b: [0.0; MAX_ORDER],
            c: [0.0; MAX_ORDER],
            d: ss.d[(0, 0)],
            h: [0.0; MAX_ORDER],
            x: [0.0; MAX_ORDER],
            u_limit_v,
            dt_s,
        };
        for i in 0..n {
            for j in 0..n {
                k.a[i][j] = ss.a[(i, j)];
            }
            k.b[i] = ss.b[(i, 0)];
            k.c[i] = ss.c[(0, i)];
        }
        if anti_windup && n > 0 {
            let h = predictor_gain(&ss.a, &ss.c)?;
            k.h[..n].copy_from_slice(&h[..n]);
        }
        Ok(k)
    }

    /// One cycle: the error (m) in, the voltage to apply (V, within the limit) out.
    #[inline]
    pub fn step(&mut self, e_m: f64) -> f64 {
        let n = self.n;
        let e = if e_m.is_finite() { e_m } else { 0.0 };
        let mut u = self.d * e;
        for i in 0..n {
            u += self.c[i] * self.x[i];
        }
        let u_sat = u.clamp(-self.u_limit_v, self.u_limit_v);
        let excess = u_sat - u;
        let mut next = [0.0; MAX_ORDER];
        for (i, nx) in next.iter_mut().enumerate().take(n) {
            let mut s = self.b[i] * e + self.h[i] * excess;
            for j in 0..n {
                s += self.a[i][j] * self.x[j];
            }
            *nx = s;
        }
        self.x[..n].copy_from_slice(&next[..n]);
        u_sat
    }

    /// Zeroes the state (e.g. at the start of each tracking cycle).
    pub fn reset(&mut self) {
        self.x = [0.0; MAX_ORDER];
    }
    pub fn order(&self) -> usize {
        self.n
    }
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }
    pub fn u_limit_v(&self) -> f64 {
        self.u_limit_v
    }
    /// The anti-windup gain H (zeros when off).
    pub fn anti_windup_gain(&self) -> &[f64] {
        &self.h[..self.n]
    }
}

/// Steady-state one-step predictor gain H = A P C' (C P C' + r)^-1 of the discrete Riccati
/// equation P = A P A' - A P C'(C P C' + r)^-1 C P A' + I, solved by the structure-preserving
/// doubling algorithm (quadratic convergence); A - H C is then stable when (A, C) is detectable.
fn predictor_gain(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<Vec<f64>, HinfError> {
    let n = a.nrows();
    // r scaled to C so that the gain is moderate.
    let r = (c * c.transpose())[(0, 0)].max(1e-300);
    let eye = DMatrix::<f64>::identity(n, n);
    // Dual (control-form) DARE in A' and C': A_0 = A', G_0 = C'C / r, H_0 = Q = I; H_k -> P.
    let mut ak = a.transpose();
    let mut gk = c.transpose() * c / r;
    let mut hk = eye.clone();
    for _ in 0..100 {
        let w = (&eye + &gk * &hk)
            .try_inverse()
            .ok_or(HinfError::AntiWindupSingular)?;
        let a_next = &ak * &w * &ak;
        let g_next = &gk + &ak * &w * &gk * ak.transpose();
        let h_next = &hk + ak.transpose() * &hk * &w * &ak;
        let done = (&h_next - &hk).norm() <= 1e-13 * h_next.norm();
        ak = a_next;
        gk = (&g_next + g_next.transpose()) * 0.5;
        hk = (&h_next + h_next.transpose()) * 0.5;
        if done {
            break;
        }
    }
    let p = hk;
    let s = (c * &p * c.transpose())[(0, 0)] + r;
    let h = a * &p * c.transpose() / s;
    let ahc = a - &h * c;
    if spectral_radius(&ahc) >= 1.0 || !h.iter().all(|v| v.is_finite()) {
        return Err(HinfError::NotDetectable);
    }
    Ok(h.iter().copied().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_order() -> StateSpace {
        StateSpace::new(
            DMatrix::from_element(1, 1, -2.0),
            DMatrix::from_element(1, 1, 3.0),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 0.5),
        )
        .unwrap()
    }

    #[test]
    fn zoh_of_a_first_order_lag_is_exact() {
        let dt = 0.01;
        let d = zoh(&first_order(), dt).unwrap();
        let a = (-2.0 * dt).exp();
        assert!((d.a[(0, 0)] - a).abs() < 1e-14);
        assert!((d.b[(0, 0)] - 1.5 * (1.0 - a)).abs() < 1e-14);
    }

    #[test]
    fn tustin_is_the_bilinear_substitution() {
        let dt = 0.01;
        let c = first_order();
        let d = tustin(&c, dt).unwrap();
        for w in [0.1, 10.0, 200.0] {
            let z = nalgebra::Complex::new(0.0, w * dt).exp();
            let s = (z - 1.0) / (z + 1.0) * (2.0 / dt);
            let gd = d.response(z).unwrap()[(0, 0)];
            let gc = c.response(s).unwrap()[(0, 0)];
            assert!((gd - gc).norm() < 1e-12, "{gd} vs {gc}");
        }
        // A pole at -2 maps to (1 - T)/(1 + T).
        assert!((d.a[(0, 0)] - (1.0 - dt) / (1.0 + dt)).abs() < 1e-14);
    }

    #[test]
    fn anti_windup_gain_is_stabilising_and_inactive_when_unsaturated() {
        // An integrator controller: windup is its failure mode.
        let c = StateSpace::new(
            DMatrix::from_element(1, 1, 0.0),
            DMatrix::from_element(1, 1, 100.0),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 1.0),
        )
        .unwrap();
        let d = tustin(&c, 1e-3).unwrap();
        let mut plain = DiscreteController::new(&d, 1e-3, 1.0, false).unwrap();
        let mut aw = DiscreteController::new(&d, 1e-3, 1.0, true).unwrap();
        let h = aw.anti_windup_gain()[0];
        assert!((d.a[(0, 0)] - h * d.c[(0, 0)]).abs() < 1.0 && h != 0.0);
        // Small signals: identical.
        for _ in 0..10 {
            assert_eq!(plain.step(1e-3), aw.step(1e-3));
        }
        // Long saturation, then the error reverses: the plain integrator stays stuck at the limit
        // longer than the anti-windup one.
        for _ in 0..2000 {
            plain.step(1.0);
            aw.step(1.0);
        }
        let (mut n_plain, mut n_aw) = (0, 0);
        for _ in 0..2000 {
            if plain.step(-0.5) >= 1.0 {
                n_plain += 1;
            }
            if aw.step(-0.5) >= 1.0 {
                n_aw += 1;
            }
        }
        assert!(n_aw < n_plain, "{n_aw} vs {n_plain}");
    }

    #[test]
    fn controller_refuses_bad_shapes() {
        let c = StateSpace::new(
            DMatrix::zeros(1, 1),
            DMatrix::zeros(1, 2),
            DMatrix::zeros(1, 1),
            DMatrix::zeros(1, 2),
        )
        .unwrap();
        assert!(DiscreteController::new(&c, 1e-3, 1.0, false).is_err());
        let big = StateSpace::new(
            DMatrix::zeros(MAX_ORDER + 1, MAX_ORDER + 1),
            DMatrix::zeros(MAX_ORDER + 1, 1),
            DMatrix::zeros(1, MAX_ORDER + 1),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        assert!(DiscreteController::new(&big, 1e-3, 1.0, false).is_err());
    }
}
