//! The implicit midpoint rule, solved by modified Newton iterations with a reused, Broyden-updated
//! Newton matrix, and the workspace it keeps between steps.

use super::coords::{MatQ, VecQ, BOOM_OFFSET, NQ, N_JOINTS};
use super::model::Srms;
use crate::SimError;

impl Srms {
    /// One implicit-midpoint step of length `h_s` from `(t, q, qd)`, updating `q`, `qd` in place.
    ///
    /// `torque(t, q, qd)` is evaluated at the midpoint (pass a closure returning a held value for a
    /// zero-order hold); it may be state feedback, whose stiffness and damping then enter the
    /// Newton matrix. The Newton matrix (a finite-difference Jacobian of the midpoint residual,
    /// including `torque`) lives in `ws` and is reused across steps, refreshed when the
    /// iteration converges slowly or every `ws.refresh_every` steps. Returns the number of model
    /// evaluations, or a one-line error if the iteration does not converge.
    pub fn step_midpoint<F>(
        &self,
        ws: &mut MidpointWorkspace,
        t: f64,
        h_s: f64,
        q: &mut VecQ,
        qd: &mut VecQ,
        mut torque: F,
    ) -> Result<usize, SimError>
    where
        F: FnMut(f64, &VecQ, &VecQ) -> [f64; 6],
    {
        if !(h_s.is_finite() && h_s > 0.0) {
            return Err(SimError::InvalidStep { h_s });
        }
        // Failures inside are data-free variants: a step that recovers by splitting allocates
        // nothing (the plant process steps in real time).
        self.step_split(ws, t, h_s, q, qd, &mut torque, 0)
    }

    /// [`Srms::step_midpoint`] with the torque behind a trait object: not generic, so it is
    /// compiled (and optimised) in this crate whatever the caller's profile (the plant process
    /// integrates in real time, also in debug builds).
    #[allow(clippy::too_many_arguments)]
    pub fn step_midpoint_dyn(
        &self,
        ws: &mut MidpointWorkspace,
        t: f64,
        h_s: f64,
        q: &mut VecQ,
        qd: &mut VecQ,
        torque: &mut dyn FnMut(f64, &VecQ, &VecQ) -> [f64; 6],
    ) -> Result<usize, SimError> {
        self.step_midpoint(ws, t, h_s, q, qd, torque)
    }

    /// A step, split into two halves (recursively, at most 4 levels) where Newton fails.
    #[allow(clippy::too_many_arguments)]
    fn step_split<F>(
        &self,
        ws: &mut MidpointWorkspace,
        t: f64,
        h_s: f64,
        q: &mut VecQ,
        qd: &mut VecQ,
        torque: &mut F,
        depth: usize,
    ) -> Result<usize, SimError>
    where
        F: FnMut(f64, &VecQ, &VecQ) -> [f64; 6],
    {
        let (q0, v0) = (*q, *qd);
        match self.step_once(ws, t, h_s, q, qd, &mut *torque) {
            Ok(n) => Ok(n),
            Err(e) if depth >= 4 => Err(e),
            Err(_) => {
                *q = q0;
                *qd = v0;
                ws.splits += 1;
                let a = self.step_split(ws, t, 0.5 * h_s, q, qd, torque, depth + 1)?;
                let b = self.step_split(ws, t + 0.5 * h_s, 0.5 * h_s, q, qd, torque, depth + 1)?;
                Ok(a + b)
            }
        }
    }

    fn step_once<F>(
        &self,
        ws: &mut MidpointWorkspace,
        t: f64,
        h_s: f64,
        q: &mut VecQ,
        qd: &mut VecQ,
        mut torque: F,
    ) -> Result<usize, SimError>
    where
        F: FnMut(f64, &VecQ, &VecQ) -> [f64; 6],
    {
        if ws.last_h != h_s {
            ws.lu = None;
            ws.last_dv = VecQ::zeros();
            ws.prev_dv = VecQ::zeros();
            ws.history = 0;
            ws.last_h = h_s;
        }
        let tm = t + 0.5 * h_s;
        let v0 = *qd;
        let q0 = *q;
        // M (x - v0) - h/2 (B tau - c - D x - K q_m) = h/2 (M q'' + c + D x + K q_m - B tau) with
        // q'' = 2 (x - v0) / h: one inverse-dynamics pass, M never formed.
        let mut residual = |x: &VecQ| {
            let qm = q0 + x * (0.5 * h_s);
            let tau = torque(tm, &qm, x);
            let qdd = (x - v0) * (2.0 / h_s);
            let mut g = self.inverse_dynamics(&qm, x, &qdd);
            for i in BOOM_OFFSET..NQ {
                g[i] += self.k_diag[i] * qm[i] + self.d_diag[i] * x[i];
            }
            for i in 0..N_JOINTS {
                g[i] -= tau[i];
            }
            g * (0.5 * h_s)
        };
        // Predictor: the velocity change extrapolated from the last two steps (quadratic in
        // time, so the iteration starts an order of h closer than with the last change alone),
        // or the last change while there is one only.
        let x_pred = if ws.history >= 2 {
            v0 + (ws.last_dv * 2.0 - ws.prev_dv) * 0.5
        } else {
            v0 + ws.last_dv * 0.5
        };
        let mut x = x_pred;
        let mut evals = 0;
        let mut refreshed = false;
        let mut last_dx = f64::INFINITY;
        // The previous iterate's step and residual, for Broyden's update of the inverse.
        let mut prev: Option<(VecQ, VecQ)> = None;
        ws.steps_since_refresh += 1;
        let mut it = 0;
        while it < 40 {
            let r = residual(&x);
            evals += 1;
            if let (Some((s_prev, r_prev)), Some(hinv)) = (prev, ws.lu.as_mut()) {
                // "Good" Broyden update of the inverse Newton matrix: H += (s - H y) s^T H / s^T H y.
                let y = r - r_prev;
                let hy = *hinv * y;
                let denom = s_prev.dot(&hy);
                if denom.abs() > 1e-300 && denom.is_finite() {
                    let sth = s_prev.transpose() * *hinv;
                    *hinv += (s_prev - hy) * sth / denom;
                }
            }
            let stale = ws.steps_since_refresh > ws.refresh_every;
            if ws.lu.is_none() || (it == 0 && stale && !refreshed) {
                let mut jac = MatQ::zeros();
                let eps = 1e-7 * (1.0 + x.amax());
                for j in 0..NQ {
                    let mut xp = x;
                    xp[j] += eps;
                    let col = (residual(&xp) - r) / eps;
                    jac.set_column(j, &col);
                }
                evals += NQ;
                ws.lu = Some(jac.try_inverse().ok_or(SimError::SingularNewtonMatrix)?);
                ws.refreshes += 1;
                ws.steps_since_refresh = 0;
                refreshed = true;
            }
            let hinv = ws.lu.as_ref().ok_or(SimError::MissingNewtonMatrix)?;
            let dx = hinv * r;
            let n_dx = dx.amax();
            let slow = !n_dx.is_finite() || (it > 1 && n_dx > 20.0 * last_dx) || it >= 12;
            if slow && !refreshed {
                // Slow or diverging with a stale matrix: restart from the predictor with a
                // matrix evaluated there.
                ws.lu = None;
                x = x_pred;
                last_dx = f64::INFINITY;
                prev = None;
                it = 0;
                continue;
            }
            if !n_dx.is_finite() {
                break;
            }
            let prev_dx = last_dx;
            last_dx = n_dx;
            x -= dx;
            prev = Some((-dx, r));
            it += 1;
            // Converged once the error left after this step, estimated from the observed
            // contraction rate (Hairer and Wanner's test: rate / (1 - rate) |dx|), is at
            // round-off level (relaxed after many iterations). A small step from a poor matrix
            // is not convergence: the rate must be seen, and below 1.
            let tol = if it > 12 { 1e-8 } else { 1e-10 };
            // (An exact zero step after an exact zero step is convergence too: a state at rest.)
            let rate = if prev_dx > 0.0 {
                n_dx / prev_dx
            } else if n_dx == 0.0 {
                0.0
            } else {
                f64::INFINITY
            };
            let converged =
                it >= 2 && rate < 1.0 && rate / (1.0 - rate) * n_dx <= tol * (1.0 + x.amax());
            if converged {
                *q = q0 + x * h_s;
                *qd = x * 2.0 - v0;
                ws.prev_dv = ws.last_dv;
                ws.last_dv = *qd - v0;
                ws.history = (ws.history + 1).min(2);
                ws.evals += evals as u64;
                return Ok(evals);
            }
        }
        ws.lu = None;
        Err(SimError::NewtonNotConverged)
    }
}

/// The implicit-midpoint integrator's reusable state: its Newton matrix and predictor.
#[derive(Clone, Debug)]
pub struct MidpointWorkspace {
    /// Inverse Newton matrix (finite-difference Jacobian, then Broyden updates).
    lu: Option<MatQ>,
    /// The velocity changes of the last two steps of length `last_h` (`history` of them).
    last_dv: VecQ,
    prev_dv: VecQ,
    history: usize,
    last_h: f64,
    steps_since_refresh: usize,
    /// Steps between refreshes of the Newton matrix (it is also refreshed on slow convergence).
    pub refresh_every: usize,
    /// Model evaluations so far.
    pub evals: u64,
    /// Newton-matrix refreshes so far.
    pub refreshes: u64,
    /// Steps split in halves because Newton failed.
    pub splits: u64,
}

impl Default for MidpointWorkspace {
    fn default() -> Self {
        MidpointWorkspace {
            lu: None,
            last_dv: VecQ::zeros(),
            prev_dv: VecQ::zeros(),
            history: 0,
            last_h: 0.0,
            steps_since_refresh: 0,
            refresh_every: 20,
            evals: 0,
            refreshes: 0,
            splits: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::srms::coords::Vec6;
    use crate::srms::params::SrmsParams;
    use crate::srms::test_support::model;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn energy_drift(h: f64, t_end: f64, rate: f64) -> f64 {
        let m = model();
        let mut q = VecQ::zeros();
        for i in 0..6 {
            q[i] = 0.4;
        }
        let mut qd = VecQ::zeros();
        for i in 0..6 {
            qd[i] = rate * (1.0 + 0.1 * i as f64);
        }
        q[6] = 1e-4;
        q[14] = -1e-4;
        qd[12] = 2e-3;
        qd[16] = 1e-5;
        let h0 = m.hamiltonian(&q, &qd);
        let mut ws = MidpointWorkspace::default();
        let n = (t_end / h).round() as usize;
        let mut worst: f64 = 0.0;
        for k in 0..n {
            m.step_midpoint(&mut ws, k as f64 * h, h, &mut q, &mut qd, |_, _, _| {
                [0.0; 6]
            })
            .unwrap();
            worst = worst.max((m.hamiltonian(&q, &qd) - h0).abs() / h0);
        }
        worst
    }

    #[test]
    fn hamiltonian_conserved_and_error_second_order() {
        let e1 = energy_drift(4e-3, 1.0, 0.08);
        let e2 = energy_drift(2e-3, 1.0, 0.08);
        let ratio = e1 / e2;
        assert!(
            ratio > 3.0 && ratio < 5.5,
            "error ratio {ratio} ({e1} / {e2})"
        );
    }

    /// With tau = 0 at the Table II step (2 ms, `rtcd_repro::srms::STEP_S`) and at the daemon's
    /// (1 ms): 2 s here; the full 20 s is the ignored test below.
    #[test]
    fn hamiltonian_conserved_at_table_step() {
        let e = energy_drift(2e-3, 2.0, 0.04);
        assert!(e < 1e-4, "relative energy error {e} at 2 ms");
        let e = energy_drift(1e-3, 2.0, 0.04);
        assert!(e < 1e-4, "relative energy error {e}");
    }

    #[test]
    #[ignore]
    fn hamiltonian_conserved_over_20_s_at_table_step() {
        let e = energy_drift(2e-3, 20.0, 0.04);
        assert!(e < 1e-4, "relative energy error {e}");
    }

    #[test]
    fn work_balance_with_torque() {
        let m = model();
        let mut q = VecQ::zeros();
        let mut qd = VecQ::zeros();
        let h = 1e-3;
        let mut ws = MidpointWorkspace::default();
        let h0 = m.hamiltonian(&q, &qd);
        let mut work = 0.0;
        let tau_of = |t: f64| {
            let mut tau = [0.0; 6];
            for (i, v) in tau.iter_mut().enumerate() {
                *v = 2000.0 * (0.7 * t * (i as f64 + 1.0)).sin();
            }
            tau
        };
        for k in 0..1000 {
            let t = k as f64 * h;
            let tau = tau_of(t + 0.5 * h);
            let before = qd;
            m.step_midpoint(&mut ws, t, h, &mut q, &mut qd, |_, _, _| tau)
                .unwrap();
            // Midpoint rule for the work: tau(t+h/2) . (theta'_n + theta'_n+1)/2.
            for i in 0..6 {
                work += tau[i] * 0.5 * (before[i] + qd[i]) * h;
            }
        }
        let h1 = m.hamiltonian(&q, &qd);
        let err = ((h1 - h0) - work).abs() / work.abs();
        assert!(work.abs() > 1.0, "work {work}");
        assert!(
            err < 1e-4,
            "work balance error {err}: dH {} work {work}",
            h1 - h0
        );
    }

    /// Lemma 1 / (19) on the exact model: from rest (`H_mu(0) = 0`) the supplied energy
    /// `int_0^t tau_hat^T rho'_mu dt` never goes negative for mu < 1, under a random piecewise-
    /// constant torque history; for mu = 1 (true tip rates) it is allowed to.
    #[test]
    fn passivity_inequality_for_mu_below_one() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(19);
        let h = 1e-3;
        let mut taus = Vec::new();
        for _ in 0..10 {
            let mut tau = [0.0; 6];
            for v in tau.iter_mut() {
                *v = rng.random_range(-1e3..1e3);
            }
            taus.push(tau);
        }
        let mus = [0.0, 0.5, 0.99];
        let mut q = VecQ::zeros();
        for i in 0..6 {
            q[i] = 0.4;
        }
        let mut qd = VecQ::zeros();
        let mut ws = MidpointWorkspace::default();
        let supply = |q: &VecQ, qd: &VecQ, tau: &[f64; 6], mu: f64| {
            let (_, j, _) = m.ee_jacobian(q);
            let jt = j.fixed_columns::<6>(0).into_owned();
            let je = j.fixed_columns::<12>(6).into_owned();
            let rho_mu = jt * qd.fixed_rows::<6>(0) + je * qd.fixed_rows::<12>(6) * mu;
            let tau_hat = jt
                .transpose()
                .lu()
                .solve(&Vec6::from_column_slice(tau))
                .unwrap();
            tau_hat.dot(&rho_mu)
        };
        let mut integral = [0.0; 3];
        let mut scale = [0.0; 3];
        for k in 0..600 {
            let tau = taus[k / 60];
            let (q0, v0) = (q, qd);
            m.step_midpoint(&mut ws, k as f64 * h, h, &mut q, &mut qd, |_, _, _| tau)
                .unwrap();
            for (i, mu) in mus.iter().enumerate() {
                let p = 0.5 * (supply(&q0, &v0, &tau, *mu) + supply(&q, &qd, &tau, *mu)) * h;
                integral[i] += p;
                scale[i] += p.abs();
                assert!(
                    integral[i] >= -1e-6 * scale[i],
                    "mu = {mu}: supplied energy {} < 0 at t = {}",
                    integral[i],
                    (k + 1) as f64 * h
                );
            }
        }
        assert!(scale.iter().all(|s| *s > 1.0), "{scale:?}");
    }

    #[test]
    fn bad_params_rejected() {
        let p = SrmsParams {
            payload_scale: -1.0,
            ..Default::default()
        };
        assert!(Srms::new(p).is_err());
        let mut p = SrmsParams::default();
        p.links[1].mass_kg = f64::NAN;
        assert!(Srms::new(p).is_err());
        let m = model();
        let mut q = VecQ::zeros();
        let mut qd = VecQ::zeros();
        let mut ws = MidpointWorkspace::default();
        assert!(m
            .step_midpoint(&mut ws, 0.0, -1.0, &mut q, &mut qd, |_, _, _| [0.0; 6])
            .is_err());
    }
}
