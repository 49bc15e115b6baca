//! Controller reduction before discretisation, and the disk margin of the sampled loop.
//!
//! A continuous controller's pole far above the sampled loop's Nyquist frequency pi / T cannot
//! be represented at the task rate: Tustin maps a real pole p << -2/T to
//! z = (1 + p T/2)/(1 - p T/2), near -1, a controller mode that rings at half the sample rate.
//! [`residualise_fast_modes`] removes such real modes by singular perturbation (the fast state is
//! set to its quasi-steady value), which keeps the controller's DC gain exactly and its response
//! below the removed pole: the mode is split off by its left and right eigenvectors (the
//! complement of a right eigenvector is the kernel of the left one, which is invariant), and its
//! steady contribution moves into the feedthrough.
//!
//! [`disk_margin_sampled`] is the symmetric disk margin (Blight, Dailey, Gangsaas 1994; Seiler,
//! Packard, Gahinet 2020) of the loop the daemon runs: ZOH plant, discrete controller, one cycle
//! of delay. alpha = 1 / max |S - 1/2| over the unit circle, S = 1 / (1 + L), L = z^-1 P(z) K(z);
//! the loop keeps its stability for every simultaneous gain and phase change in the disk, i.e.
//! gains in [(2 - alpha)/(2 + alpha), (2 + alpha)/(2 - alpha)] and phases within
//! +-2 atan(alpha / 2).

use super::discretise::zoh;
use super::error::HinfError;
use super::state_space::StateSpace;
use nalgebra::{Complex, DMatrix};

/// A controller reduced by residualisation, and the poles removed (rad/s).
#[derive(Debug, Clone)]
pub struct Reduced {
    pub controller: StateSpace,
    pub removed_poles_rad_s: Vec<f64>,
}

/// Residualises every real mode of `ss` faster than `above_rad_s` (|p| > above, p < 0). A fast
/// complex pair or a fast unstable mode is refused (neither is a quasi-steady state).
pub fn residualise_fast_modes(ss: &StateSpace, above_rad_s: f64) -> Result<Reduced, HinfError> {
    if !(above_rad_s.is_finite() && above_rad_s > 0.0) {
        return Err(HinfError::InvalidParameter {
            name: "above_rad_s",
            value: above_rad_s,
            requirement: "positive and finite",
        });
    }
    let mut cur = ss.clone();
    let mut removed = Vec::new();
    loop {
        let fast = cur
            .poles()
            .into_iter()
            .filter(|p| p.norm() > above_rad_s)
            .max_by(|a, b| a.norm().total_cmp(&b.norm()));
        let Some(p) = fast else { break };
        if p.im.abs() > 1e-9 * p.norm() || p.re >= 0.0 {
            return Err(HinfError::FastModeNotResidualisable { pole: p });
        }
        cur = residualise_one(&cur, p.re)?;
        removed.push(p.re);
    }
    Ok(Reduced {
        controller: cur,
        removed_poles_rad_s: removed,
    })
}

/// The unit vector spanning the (numerical) kernel of `m`: its last right singular vector.
fn kernel_vector(m: &DMatrix<f64>) -> Result<nalgebra::DVector<f64>, HinfError> {
    let svd = m.clone().svd(false, true);
    let v_t = svd.v_t.ok_or(HinfError::Singular {
        what: "eigenvector of the fast mode",
    })?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or(HinfError::Singular {
            what: "eigenvector of the fast mode",
        })?;
    Ok(v_t.row(imin).transpose())
}

/// Splits off the real mode at `lambda` and residualises it.
fn residualise_one(ss: &StateSpace, lambda: f64) -> Result<StateSpace, HinfError> {
    let n = ss.order();
    let eye = DMatrix::<f64>::identity(n, n);
    let shifted = &ss.a - &eye * lambda;
    let v = kernel_vector(&shifted)?;
    let w = kernel_vector(&shifted.transpose())?;
    // Slow coordinates: an orthonormal basis of w's orthogonal complement (A-invariant).
    let wn = &w / w.norm();
    let proj = &eye - &wn * wn.transpose();
    let svd = proj.svd(true, false);
    let u = svd.u.ok_or(HinfError::Singular {
        what: "slow subspace of the controller",
    })?;
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let mut t = DMatrix::<f64>::zeros(n, n);
    for (j, &i) in order.iter().take(n - 1).enumerate() {
        t.set_column(j, &u.column(i));
    }
    t.set_column(n - 1, &v);
    let ti = t.clone().try_inverse().ok_or(HinfError::Singular {
        what: "modal transformation of the controller",
    })?;
    let a = &ti * &ss.a * &t;
    let b = &ti * &ss.b;
    let c = &ss.c * &t;
    let s = n - 1;
    let af = a[(s, s)];
    let a_s = a.view((0, 0), (s, s)).into_owned();
    let a_sf = a.view((0, s), (s, 1)).into_owned();
    let a_fs = a.view((s, 0), (1, s)).into_owned();
    let b_s = b.view((0, 0), (s, b.ncols())).into_owned();
    let b_f = b.view((s, 0), (1, b.ncols())).into_owned();
    let c_s = c.view((0, 0), (c.nrows(), s)).into_owned();
    let c_f = c.view((0, s), (c.nrows(), 1)).into_owned();
    // x_f = -(a_fs x_s + b_f e) / af.
    let ar = &a_s - &a_sf * &a_fs / af;
    let br = &b_s - &a_sf * &b_f / af;
    let cr = &c_s - &c_f * &a_fs / af;
    let dr = &ss.d - &c_f * &b_f / af;
    StateSpace::new(ar, br, cr, dr)
}

/// The symmetric disk margin of a sampled loop and what it means in gain and phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiskMargin {
    pub alpha: f64,
    /// Gain margin +-dB and phase margin +-degrees of the disk.
    pub gain_db: f64,
    pub phase_deg: f64,
    /// Frequency of the worst point, rad/s.
    pub at_rad_s: f64,
}

impl DiskMargin {
    fn of_alpha(alpha: f64, at_rad_s: f64) -> Self {
        let gain_db = if alpha < 2.0 {
            20.0 * ((2.0 + alpha) / (2.0 - alpha)).log10()
        } else {
            f64::INFINITY
        };
        Self {
            alpha,
            gain_db,
            phase_deg: 2.0 * (alpha / 2.0).atan().to_degrees(),
            at_rad_s,
        }
    }
}

/// The disk margin of the loop L(z) = z^-delay P_zoh(z) K(z) (SISO, negative feedback on
/// e = -y), by a log-spaced sweep of the unit circle up to Nyquist with local refinement.
/// The loop must be stable (check its eigenvalues first): the margin of an unstable loop is 0.
pub fn disk_margin_sampled(
    plant: &StateSpace,
    kd: &StateSpace,
    dt_s: f64,
    delay_cycles: u32,
) -> Result<DiskMargin, HinfError> {
    let pd = zoh(plant, dt_s)?;
    let nyq = std::f64::consts::PI / dt_s;
    let s_half = |w: f64| -> Result<f64, HinfError> {
        let z = Complex::new(0.0, w * dt_s).exp();
        let p = pd.response(z)?[(0, 0)];
        let k = kd.response(z)?[(0, 0)];
        let l = p * k * z.powi(-(delay_cycles as i32));
        let s = (l + 1.0).inv();
        Ok((s - 0.5).norm())
    };
    let n = 4000;
    let w_lo = 1e-3 * nyq;
    let ratio = (nyq / w_lo).powf(1.0 / (n - 1) as f64);
    let (mut best, mut best_i) = (0.0, 0);
    let mut w = w_lo;
    let mut ws = Vec::with_capacity(n);
    for i in 0..n {
        let v = s_half(w.min(nyq * (1.0 - 1e-12)))?;
        ws.push(w);
        if v > best {
            best = v;
            best_i = i;
        }
        w *= ratio;
    }
    // Golden-section refinement between the neighbours of the worst sample.
    let (mut a, mut b) = (
        ws[best_i.saturating_sub(1)],
        ws[(best_i + 1).min(n - 1)].min(nyq * (1.0 - 1e-12)),
    );
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..60 {
        let c = b - g * (b - a);
        let d = a + g * (b - a);
        if s_half(c)? > s_half(d)? {
            b = d;
        } else {
            a = c;
        }
    }
    let wm = 0.5 * (a + b);
    let vm = s_half(wm)?;
    let (peak, at) = if vm > best {
        (vm, wm)
    } else {
        (best, ws[best_i])
    };
    Ok(DiskMargin::of_alpha(1.0 / peak, at))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ss(a: &[f64], b: &[f64], c: &[f64], d: f64) -> StateSpace {
        let n = b.len();
        StateSpace::new(
            DMatrix::from_row_slice(n, n, a),
            DMatrix::from_row_slice(n, 1, b),
            DMatrix::from_row_slice(1, n, c),
            DMatrix::from_element(1, 1, d),
        )
        .unwrap()
    }

    #[test]
    fn residualising_a_fast_lag_keeps_dc_gain_and_slow_response() {
        // 10 / ((s + 1)(s / 1e4 + 1)), coupled (a non-diagonal realisation).
        let g = ss(&[-1.0, 1.0, 0.0, -1e4], &[0.0, 1e5], &[1.0, 0.0], 0.0);
        let r = residualise_fast_modes(&g, 1e3).unwrap();
        assert_eq!(r.controller.order(), 1);
        assert!((r.removed_poles_rad_s[0] + 1e4).abs() < 1e-6);
        for w in [0.0, 0.1, 1.0, 10.0] {
            let s = Complex::new(0.0, w);
            let full = g.response(s).unwrap()[(0, 0)];
            let red = r.controller.response(s).unwrap()[(0, 0)];
            let tol = if w == 0.0 { 1e-9 } else { 2e-3 };
            assert!(
                (full - red).norm() <= tol * full.norm(),
                "{w}: {full} {red}"
            );
        }
        // The exact reduced model is 10 / (s + 1) at DC and differs at high frequency.
        let s = Complex::new(0.0, 5e3);
        let full = g.response(s).unwrap()[(0, 0)];
        let red = r.controller.response(s).unwrap()[(0, 0)];
        assert!((full - red).norm() > 0.1 * full.norm());
    }

    #[test]
    fn fast_complex_pair_is_refused() {
        let g = ss(&[-1e4, 1e4, -1e4, -1e4], &[1.0, 0.0], &[1.0, 0.0], 0.0);
        assert!(matches!(
            residualise_fast_modes(&g, 1e3),
            Err(HinfError::FastModeNotResidualisable { .. })
        ));
    }

    #[test]
    fn disk_margin_of_a_known_loop() {
        // An integrator k / s sampled with no delay: L(z) = kT / (z - 1); at low gain the disk
        // margin tends to the continuous one of k/s, alpha = 2 (S - 1/2 peaks at 1/2 at high
        // frequency only as L -> 0). With a one-cycle delay it must be smaller.
        let p = ss(&[0.0], &[1.0], &[1.0], 0.0);
        let k = ss(&[0.0], &[0.0], &[0.0], 10.0);
        let dt = 1e-3;
        let m0 = disk_margin_sampled(&p, &k, dt, 0).unwrap();
        let m1 = disk_margin_sampled(&p, &k, dt, 1).unwrap();
        assert!(m0.alpha > 1.9, "{m0:?}");
        assert!(m1.alpha < m0.alpha, "{m1:?} vs {m0:?}");
        // Independent: L(z) = 0.01 / (z (z - 1)); the margin's own definition on a fine grid.
        let mut worst: f64 = 0.0;
        for i in 1..200_000 {
            let w = i as f64 * std::f64::consts::PI / dt / 200_000.0;
            let z = Complex::new(0.0, w * dt).exp();
            let l = Complex::new(0.01, 0.0) / (z * (z - 1.0));
            worst = worst.max(((l + 1.0).inv() - 0.5).norm());
        }
        assert!(
            (m1.alpha - 1.0 / worst).abs() < 1e-6 * m1.alpha,
            "{m1:?} {worst}"
        );
        // The gain and phase of the disk.
        let d = DiskMargin::of_alpha(0.755, 1.0);
        assert!((d.gain_db - 6.9).abs() < 0.05 && (d.phase_deg - 41.3).abs() < 0.1);
    }
}
