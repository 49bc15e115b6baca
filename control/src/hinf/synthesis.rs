//! The two-Riccati test at one gamma, the central controller and the gamma iteration
//! (bisection).
//!
//! Generalized plant (D22 = 0 required):
//!   x' = A x + B1 w + B2 u,   z = C1 x + D11 w + D12 u,   y = C2 x + D21 w.
//! Assumptions: D12 full column rank, D21 full row rank, (A, B2) stabilisable, (C2, A) detectable,
//! no invariant zeros on the imaginary axis of (A,B2,C1,D12) and (A,B1,C2,D21).
//! The problem is first normalised: orthogonal changes of z and w and scalings of u and y bring
//! D12 to [0; I] and D21 to [0, I]; then the general-D11 formulas (Zhou, Doyle, Glover, "Robust and
//! Optimal Control", theorem 17.1) give the central controller, which is mapped back.

use super::error::{HinfError, Riccati};
use super::plant::GeneralizedPlant;
use super::riccati::care;
use super::state_space::{spectral_radius, StateSpace};
use nalgebra::DMatrix;

/// Everything the test at one gamma produced.
#[derive(Debug, Clone)]
pub struct HinfSolution {
    pub gamma: f64,
    /// The central controller, y -> u.
    pub controller: StateSpace,
    /// Riccati solutions of the normalised problem.
    pub x: DMatrix<f64>,
    pub y: DMatrix<f64>,
    /// Relative residuals of the two Riccati equations.
    pub x_residual: f64,
    pub y_residual: f64,
    /// rho(X Y) (must be below gamma^2).
    pub rho_xy: f64,
    /// Smallest eigenvalues of X and Y (PSD check).
    pub x_min_eig: f64,
    pub y_min_eig: f64,
}

/// Orthonormal basis split of the projector P: (eigenvectors with eigenvalue ~0, ~1).
fn split_projector(p: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let eig = nalgebra::SymmetricEigen::new(p.clone());
    let n = p.nrows();
    let zero: Vec<usize> = (0..n).filter(|&i| eig.eigenvalues[i] < 0.5).collect();
    let one: Vec<usize> = (0..n).filter(|&i| eig.eigenvalues[i] >= 0.5).collect();
    let pick = |idx: &[usize]| {
        let mut m = DMatrix::zeros(n, idx.len());
        for (k, &i) in idx.iter().enumerate() {
            m.set_column(k, &eig.eigenvectors.column(i));
        }
        m
    };
    (pick(&zero), pick(&one))
}

fn inv(m: &DMatrix<f64>, what: &'static str) -> Result<DMatrix<f64>, HinfError> {
    if m.nrows() == 0 {
        return Ok(m.clone());
    }
    m.clone().try_inverse().ok_or(HinfError::Singular { what })
}

/// Wraps a Riccati solver's error with the equation and the gamma it was solved at.
fn riccati_failed(which: Riccati, gamma: f64) -> impl FnOnce(HinfError) -> HinfError {
    move |e| HinfError::RiccatiFailed {
        which,
        gamma,
        source: Box::new(e),
    }
}

fn min_sym_eig(m: &DMatrix<f64>) -> f64 {
    if m.nrows() == 0 {
        return 0.0;
    }
    nalgebra::SymmetricEigen::new((m + m.transpose()) * 0.5)
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
}

fn max_sv(m: &DMatrix<f64>) -> f64 {
    if m.nrows() == 0 || m.ncols() == 0 {
        return 0.0;
    }
    m.clone()
        .singular_values()
        .iter()
        .copied()
        .fold(0.0, f64::max)
}

/// Cholesky factor L (L L' = M) of a symmetric positive-definite matrix.
fn chol(m: &DMatrix<f64>, what: &'static str) -> Result<DMatrix<f64>, HinfError> {
    if m.nrows() == 0 {
        return Ok(m.clone());
    }
    nalgebra::Cholesky::new((m + m.transpose()) * 0.5)
        .map(|c| c.l())
        .ok_or(HinfError::NotPositiveDefinite { what })
}

struct Normalised {
    a: DMatrix<f64>,
    b1: DMatrix<f64>,
    b2: DMatrix<f64>,
    c1: DMatrix<f64>,
    c2: DMatrix<f64>,
    d11: DMatrix<f64>,
    /// u = r12_inv * u_tilde, y_tilde = r21_inv * y.
    r12_inv: DMatrix<f64>,
    r21_inv: DMatrix<f64>,
}

fn normalise(g: &GeneralizedPlant) -> Result<Normalised, HinfError> {
    let d12 = g.d12();
    let d21 = g.d21();
    let p12 =
        &d12 * inv(
            &(d12.transpose() * &d12),
            "D12'D12 (D12 must have full column rank)",
        )? * d12.transpose();
    let (u2, u1) = split_projector(&p12);
    if u1.ncols() != g.nu {
        return Err(HinfError::D12Rank);
    }
    // theta = [U2'; U1'] orthogonal; theta D12 = [0; R12].
    let mut theta = DMatrix::zeros(g.nz, g.nz);
    theta.rows_mut(0, g.nz - g.nu).copy_from(&u2.transpose());
    theta.rows_mut(g.nz - g.nu, g.nu).copy_from(&u1.transpose());
    let r12 = u1.transpose() * &d12;
    let p21 = d21.transpose()
        * inv(
            &(&d21 * d21.transpose()),
            "D21D21' (D21 must have full row rank)",
        )?
        * &d21;
    let (v2, v1) = split_projector(&p21);
    if v1.ncols() != g.ny {
        return Err(HinfError::D21Rank);
    }
    let mut phi = DMatrix::zeros(g.nw, g.nw);
    phi.rows_mut(0, g.nw - g.ny).copy_from(&v2.transpose());
    phi.rows_mut(g.nw - g.ny, g.ny).copy_from(&v1.transpose());
    let r21 = &d21 * &v1;
    let r12_inv = inv(&r12, "R12")?;
    let r21_inv = inv(&r21, "R21")?;
    Ok(Normalised {
        a: g.ss.a.clone(),
        b1: g.b1() * phi.transpose(),
        b2: g.b2() * &r12_inv,
        c1: &theta * g.c1(),
        c2: &r21_inv * g.c2(),
        d11: &theta * g.d11() * phi.transpose(),
        r12_inv,
        r21_inv,
    })
}

/// Lower bound on gamma from D11 alone (no controller can do better):
/// max(sigma[D1111, D1112], sigma[D1111; D1121]) of the normalised problem.
pub fn d11_bound(g: &GeneralizedPlant) -> Result<f64, HinfError> {
    let nm = normalise(g)?;
    let (p1, m1, m2, p2) = (g.nz, g.nw, g.nu, g.ny);
    let top = nm.d11.rows(0, p1 - m2).into_owned();
    let left = nm.d11.columns(0, m1 - p2).into_owned();
    Ok(max_sv(&top).max(max_sv(&left)))
}

/// The two-Riccati test at `gamma` and, when it passes, the central controller.
pub fn central_controller(g: &GeneralizedPlant, gamma: f64) -> Result<HinfSolution, HinfError> {
    if !(gamma.is_finite() && gamma > 0.0) {
        return Err(HinfError::InvalidParameter {
            name: "gamma",
            value: gamma,
            requirement: "positive and finite",
        });
    }
    let nm = normalise(g)?;
    let n = g.n();
    let (p1, m1, m2, p2) = (g.nz, g.nw, g.nu, g.ny);
    let g2 = gamma * gamma;
    let d11 = &nm.d11;
    let d1111 = d11.view((0, 0), (p1 - m2, m1 - p2)).into_owned();
    let d1112 = d11.view((0, m1 - p2), (p1 - m2, p2)).into_owned();
    let d1121 = d11.view((p1 - m2, 0), (m2, m1 - p2)).into_owned();
    let d1122 = d11.view((p1 - m2, m1 - p2), (m2, p2)).into_owned();
    let bound = max_sv(&d11.rows(0, p1 - m2).into_owned())
        .max(max_sv(&d11.columns(0, m1 - p2).into_owned()));
    if gamma <= bound {
        return Err(HinfError::GammaBelowBound { gamma, bound });
    }
    // D1. = [D11 D12], D.1 = [D11; D21] (normalised).
    let mut d1dot = DMatrix::zeros(p1, m1 + m2);
    d1dot.columns_mut(0, m1).copy_from(d11);
    d1dot
        .view_mut((p1 - m2, m1), (m2, m2))
        .copy_from(&DMatrix::identity(m2, m2));
    let mut ddot1 = DMatrix::zeros(p1 + p2, m1);
    ddot1.rows_mut(0, p1).copy_from(d11);
    ddot1
        .view_mut((p1, m1 - p2), (p2, p2))
        .copy_from(&DMatrix::identity(p2, p2));
    let mut bb = DMatrix::zeros(n, m1 + m2);
    bb.columns_mut(0, m1).copy_from(&nm.b1);
    bb.columns_mut(m1, m2).copy_from(&nm.b2);
    let mut cc = DMatrix::zeros(p1 + p2, n);
    cc.rows_mut(0, p1).copy_from(&nm.c1);
    cc.rows_mut(p1, p2).copy_from(&nm.c2);

    // X Riccati.
    let mut rr = d1dot.transpose() * &d1dot;
    for i in 0..m1 {
        rr[(i, i)] -= g2;
    }
    let rr_inv = inv(&rr, "R = D1.'D1. - diag(gamma^2 I, 0)")?;
    let c1 = &nm.c1;
    let ax = &nm.a - &bb * &rr_inv * d1dot.transpose() * c1;
    let rx = &bb * &rr_inv * bb.transpose();
    let qx = c1.transpose() * c1 - c1.transpose() * &d1dot * &rr_inv * d1dot.transpose() * c1;
    let (rx, qx) = ((&rx + rx.transpose()) * 0.5, (&qx + qx.transpose()) * 0.5);
    let xs = care(&ax, &rx, &qx).map_err(riccati_failed(Riccati::X, gamma))?;
    // Y Riccati.
    let mut rt = &ddot1 * ddot1.transpose();
    for i in 0..p1 {
        rt[(i, i)] -= g2;
    }
    let rt_inv = inv(&rt, "R~ = D.1 D.1' - diag(gamma^2 I, 0)")?;
    let b1 = &nm.b1;
    let ay = nm.a.transpose() - cc.transpose() * &rt_inv * &ddot1 * b1.transpose();
    let ry = cc.transpose() * &rt_inv * &cc;
    let qy = b1 * b1.transpose() - b1 * ddot1.transpose() * &rt_inv * &ddot1 * b1.transpose();
    let (ry, qy) = ((&ry + ry.transpose()) * 0.5, (&qy + qy.transpose()) * 0.5);
    let ys = care(&ay, &ry, &qy).map_err(riccati_failed(Riccati::Y, gamma))?;

    // PSD up to rounding: eigenvalues of a few units of 1e-8 of the norm are noise from
    // near-unobservable weight modes.
    let tol = 1e-7;
    if xs.closed_loop_abscissa >= 0.0 {
        return Err(HinfError::NotStabilising {
            which: Riccati::X,
            gamma,
        });
    }
    if ys.closed_loop_abscissa >= 0.0 {
        return Err(HinfError::NotStabilising {
            which: Riccati::Y,
            gamma,
        });
    }
    let (x, y) = (xs.x, ys.x);
    let x_min = min_sym_eig(&x);
    let y_min = min_sym_eig(&y);
    if x_min < -tol * x.norm().max(1.0) {
        return Err(HinfError::NotPsd {
            which: Riccati::X,
            gamma,
            min_eig: x_min,
            norm: x.norm(),
        });
    }
    if y_min < -tol * y.norm().max(1.0) {
        return Err(HinfError::NotPsd {
            which: Riccati::Y,
            gamma,
            min_eig: y_min,
            norm: y.norm(),
        });
    }
    let rho = spectral_radius(&(&x * &y));
    if rho >= g2 * (1.0 - 1e-9) {
        return Err(HinfError::Coupling { rho, gamma_sq: g2 });
    }

    // Central controller.
    let f = -&rr_inv * (d1dot.transpose() * c1 + bb.transpose() * &x);
    let l = -(b1 * ddot1.transpose() + &y * cc.transpose()) * &rt_inv;
    let f12 = f.rows(m1 - p2, p2).into_owned();
    let f2 = f.rows(m1, m2).into_owned();
    let l12 = l.columns(p1 - m2, m2).into_owned();
    let l2 = l.columns(p1, p2).into_owned();
    let eye_a = DMatrix::<f64>::identity(p1 - m2, p1 - m2) * g2;
    let eye_b = DMatrix::<f64>::identity(m1 - p2, m1 - p2) * g2;
    let ga = inv(
        &(&eye_a - &d1111 * d1111.transpose()),
        "gamma^2 I - D1111 D1111'",
    )?;
    let gb = inv(
        &(&eye_b - d1111.transpose() * &d1111),
        "gamma^2 I - D1111' D1111",
    )?;
    let dh11 = -&d1121 * d1111.transpose() * &ga * &d1112 - &d1122;
    let dh12 = chol(
        &(DMatrix::identity(m2, m2) - &d1121 * &gb * d1121.transpose()),
        "I - D1121 (gamma^2 I - D1111'D1111)^-1 D1121'",
    )?;
    let dh21 = chol(
        &(DMatrix::identity(p2, p2) - d1112.transpose() * &ga * &d1112),
        "I - D1112' (gamma^2 I - D1111 D1111')^-1 D1112",
    )?
    .transpose();
    let z = inv(
        &(DMatrix::identity(n, n) - &y * &x / g2),
        "I - gamma^-2 Y X",
    )?;
    let dh12_inv = inv(&dh12, "D^12")?;
    let dh21_inv = inv(&dh21, "D^21")?;
    let bh2 = &z * (&nm.b2 + &l12) * &dh12;
    let ch2 = -&dh21 * (&nm.c2 + &f12);
    let bh1 = -&z * &l2 + &bh2 * &dh12_inv * &dh11;
    let ch1 = &f2 + &dh11 * &dh21_inv * &ch2;
    let ah = &nm.a + &bb * &f + &bh1 * &dh21_inv * &ch2;
    // Back to the original u and y.
    let controller = StateSpace::new(
        ah,
        &bh1 * &nm.r21_inv,
        &nm.r12_inv * ch1,
        &nm.r12_inv * dh11 * &nm.r21_inv,
    )?;
    Ok(HinfSolution {
        gamma,
        controller,
        x,
        y,
        x_residual: xs.relative_residual,
        y_residual: ys.relative_residual,
        rho_xy: rho,
        x_min_eig: x_min,
        y_min_eig: y_min,
    })
}

/// Bisection on gamma for the smallest gamma that passes the two-Riccati test, to relative
/// tolerance `rel_tol`. Returns (gamma_opt upper end of the final bracket, number of tests).
pub fn gamma_optimal(g: &GeneralizedPlant, rel_tol: f64) -> Result<(f64, usize), HinfError> {
    let mut lo = d11_bound(g)?;
    let mut tests = 0usize;
    let mut hi = (2.0 * lo).max(1.0);
    loop {
        tests += 1;
        if central_controller(g, hi).is_ok() {
            break;
        }
        lo = hi;
        hi *= 2.0;
        if hi > 1e8 {
            return Err(HinfError::NoGamma);
        }
    }
    while (hi - lo) > rel_tol * hi {
        let mid = 0.5 * (lo + hi);
        tests += 1;
        if central_controller(g, mid).is_ok() {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok((hi, tests))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hinf::{closed_loop, hinf_norm_sweep};

    /// x' = a x + w1 + u, z = [x; u], y = x + w2: the scalar output-feedback problem.
    fn scalar(a: f64) -> GeneralizedPlant {
        let ss = StateSpace::new(
            DMatrix::from_element(1, 1, a),
            DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 1.0]),
            DMatrix::from_row_slice(3, 1, &[1.0, 0.0, 1.0]),
            DMatrix::from_row_slice(3, 3, &[0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0]),
        )
        .unwrap();
        GeneralizedPlant::new(ss, 2, 1, 2, 1).unwrap()
    }

    /// Analytic optimum for a >= 0 (then gamma > 1 is needed): both Riccati equations are 2aX - (1 - g^-2) X^2 + 1 = 0, so
    /// X = Y = (a + sqrt(a^2 + b))/b with b = 1 - g^-2, and the coupling X < g decides.
    fn analytic_gamma_opt(a: f64) -> f64 {
        let f = |g: f64| {
            let b = 1.0 - 1.0 / (g * g);
            (a + (a * a + b).sqrt()) / b - g
        };
        let (mut lo, mut hi) = (1.0 + 1e-12, 100.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if f(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        hi
    }

    #[test]
    fn scalar_textbook_problem_has_gamma_opt_sqrt2() {
        let (g, _) = gamma_optimal(&scalar(0.0), 1e-6).unwrap();
        assert!((g - 2f64.sqrt()).abs() < 1e-5, "{g}");
        assert!((analytic_gamma_opt(0.0) - 2f64.sqrt()).abs() < 1e-9);
    }

    #[test]
    fn scalar_problem_matches_the_analytic_optimum_stable_and_unstable() {
        for a in [0.25, 0.5, 1.0, 3.0] {
            let want = analytic_gamma_opt(a);
            let (g, _) = gamma_optimal(&scalar(a), 1e-6).unwrap();
            assert!((g - want).abs() < 1e-5 * want, "a {a}: {g} vs {want}");
        }
    }

    #[test]
    fn central_controller_achieves_gamma_on_the_scalar_problem() {
        for a in [0.0, 0.5, 2.0] {
            let g = scalar(a);
            let gamma = analytic_gamma_opt(a) * 1.05;
            let sol = central_controller(&g, gamma).unwrap();
            let cl = closed_loop(&g, &sol.controller).unwrap();
            let est = hinf_norm_sweep(&cl, 1e-4, 1e4, 800, None).unwrap();
            assert!(est.norm <= gamma, "a {a}: {} > {gamma}", est.norm);
            assert!(est.norm > analytic_gamma_opt(a) * (1.0 - 1e-6));
            assert!(sol.x_residual < 1e-12 && sol.y_residual < 1e-12);
        }
    }

    #[test]
    fn below_the_d11_bound_is_refused() {
        // z = [x + 2 w1; u]: no controller gets below 2.
        let ss = StateSpace::new(
            DMatrix::from_element(1, 1, -1.0),
            DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 1.0]),
            DMatrix::from_row_slice(3, 1, &[1.0, 0.0, 1.0]),
            DMatrix::from_row_slice(3, 3, &[2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0]),
        )
        .unwrap();
        let g = GeneralizedPlant::new(ss, 2, 1, 2, 1).unwrap();
        assert!((d11_bound(&g).unwrap() - 2.0).abs() < 1e-12);
        assert!(central_controller(&g, 1.9).is_err());
        let (gopt, _) = gamma_optimal(&g, 1e-5).unwrap();
        let sol = central_controller(&g, gopt * 1.02).unwrap();
        let cl = closed_loop(&g, &sol.controller).unwrap();
        let est = hinf_norm_sweep(&cl, 1e-4, 1e4, 800, None).unwrap();
        assert!(gopt >= 2.0 && est.norm <= gopt * 1.02 && est.norm >= gopt * (1.0 - 1e-4));
    }

    #[test]
    fn non_zero_d22_is_refused() {
        let ss = StateSpace::new(
            DMatrix::from_element(1, 1, -1.0),
            DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
            DMatrix::from_row_slice(2, 1, &[1.0, 1.0]),
            DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 1.0, 0.5]),
        )
        .unwrap();
        assert!(GeneralizedPlant::new(ss, 1, 1, 1, 1)
            .unwrap_err()
            .to_string()
            .contains("D22"));
    }
}
