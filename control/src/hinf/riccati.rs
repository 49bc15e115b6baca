//! The continuous algebraic Riccati equation A'X + XA - XRX + Q = 0 with symmetric R of any
//! sign (H-infinity's R = B2B2' - gamma^-2 B1B1' is indefinite), and the Lyapunov equation.
//!
//! Method: the stabilising solution spans the stable invariant subspace of the Hamiltonian
//! H = [A, -R; -Q, -A']. sign(H) is computed by Newton's iteration Z <- (cZ + (cZ)^-1)/2 with
//! determinant scaling c = |det Z|^(-1/2n) (Byers 1987); the subspace is the kernel of sign(H) + I,
//! from which X is the least-squares solution of [W12; W22 + I] X = -[W11 + I; W21]. Then up to
//! a few Newton-Kleinman steps (a Lyapunov solve each) refine X while the residual falls.
//! Failure to converge means eigenvalues of H on (or too near) the imaginary axis: no stabilising
//! solution. The caller checks stability of A - RX (returned) and the sign of X.

use super::error::HinfError;
use super::state_space::spectral_abscissa;
use nalgebra::DMatrix;

/// Result of a Riccati solve.
#[derive(Debug, Clone)]
pub struct CareSolution {
    pub x: DMatrix<f64>,
    /// Largest real part of the eigenvalues of A - R X (< 0: stabilising).
    pub closed_loop_abscissa: f64,
    /// ||A'X + XA - XRX + Q||_F / max(1, ||Q||_F + ||A'X||_F*2 + ||XRX||_F).
    pub relative_residual: f64,
}

/// Frobenius residual of the Riccati equation at X.
pub fn care_residual(
    a: &DMatrix<f64>,
    r: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> DMatrix<f64> {
    a.transpose() * x + x * a - x * r * x + q
}

fn relative(a: &DMatrix<f64>, r: &DMatrix<f64>, q: &DMatrix<f64>, x: &DMatrix<f64>) -> f64 {
    let res = care_residual(a, r, q, x).norm();
    let scale = q.norm() + 2.0 * (a.transpose() * x).norm() + (x * r * x).norm();
    res / scale.max(1e-300)
}

/// Solves A'X + XA + C = 0 (C symmetric) by the Kronecker form; fine for the small orders of
/// controller synthesis (n up to ~30).
pub fn lyapunov(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<DMatrix<f64>, HinfError> {
    let n = a.nrows();
    let at = a.transpose();
    let mut k = DMatrix::<f64>::zeros(n * n, n * n);
    // vec(A'X) = (I kron A') vec X ; vec(XA) = (A' kron I) vec X  (column-major vec)
    for j in 0..n {
        for i in 0..n {
            let row = i + j * n;
            for l in 0..n {
                // (A'X)_{ij} = sum_l A'_{il} X_{lj}
                k[(row, l + j * n)] += at[(i, l)];
                // (XA)_{ij} = sum_l X_{il} A_{lj}
                k[(row, i + l * n)] += a[(l, j)];
            }
        }
    }
    let rhs = DMatrix::from_iterator(n * n, 1, c.iter().map(|v| -v));
    let sol = k.lu().solve(&rhs).ok_or(HinfError::LyapunovSingular)?;
    let x = DMatrix::from_column_slice(n, n, sol.as_slice());
    Ok((&x + x.transpose()) * 0.5)
}

/// Matrix sign function by scaled Newton iteration.
pub fn matrix_sign(h: &DMatrix<f64>) -> Result<DMatrix<f64>, HinfError> {
    let n = h.nrows();
    let mut z = h.clone();
    let mut scale = true;
    for _ in 0..200 {
        let lu = z.clone().lu();
        let inv = lu.try_inverse().ok_or(HinfError::SignSingular)?;
        let c = if scale {
            let lu = z.clone().lu();
            let log_det: f64 = (0..n).map(|i| lu.u()[(i, i)].abs().ln()).sum();
            let c = (-log_det / n as f64).exp();
            if c.is_finite() && c > 0.0 {
                c
            } else {
                1.0
            }
        } else {
            1.0
        };
        let next = (&z * c + inv / c) * 0.5;
        let delta = (&next - &z).norm() / next.norm().max(1e-300);
        if !delta.is_finite() {
            return Err(HinfError::SignDiverged);
        }
        z = next;
        if delta < 1e-2 {
            scale = false;
        }
        if delta < 1e-13 {
            return Ok(z);
        }
    }
    // Converged well enough for the subspace if the square is the identity.
    let err = (&z * &z - DMatrix::<f64>::identity(n, n)).norm();
    if err < 1e-8 * n as f64 {
        Ok(z)
    } else {
        Err(HinfError::SignNotConverged { residual: err })
    }
}

/// The stabilising solution of A'X + XA - XRX + Q = 0 (R, Q symmetric, R of any sign).
pub fn care(
    a: &DMatrix<f64>,
    r: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<CareSolution, HinfError> {
    let n = a.nrows();
    if a.ncols() != n || r.shape() != (n, n) || q.shape() != (n, n) {
        return Err(HinfError::CareShape { n });
    }
    if n == 0 {
        return Ok(CareSolution {
            x: DMatrix::zeros(0, 0),
            closed_loop_abscissa: f64::NEG_INFINITY,
            relative_residual: 0.0,
        });
    }
    // Balance the Hamiltonian's two halves: X -> s X with s = ||R||/||Q|| balance keeps the sign
    // iteration well scaled when Q and R differ by many orders of magnitude.
    let rn = r.norm();
    let qn = q.norm();
    let s = if rn > 0.0 && qn > 0.0 {
        (qn / rn).sqrt()
    } else {
        1.0
    };
    // With X = s Xs: A'Xs + Xs A - Xs (sR) Xs + Q/s = 0.
    let rs = r * s;
    let qs = q / s;
    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-&rs));
    h.view_mut((n, 0), (n, n)).copy_from(&(-&qs));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let w = matrix_sign(&h)?;
    let eye = DMatrix::<f64>::identity(n, n);
    let mut m = DMatrix::<f64>::zeros(2 * n, n);
    m.view_mut((0, 0), (n, n))
        .copy_from(&w.view((0, n), (n, n)));
    m.view_mut((n, 0), (n, n))
        .copy_from(&(w.view((n, n), (n, n)) + &eye));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(w.view((0, 0), (n, n)) + &eye)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-w.view((n, 0), (n, n))));
    let mtm = m.transpose() * &m;
    let xs = mtm
        .lu()
        .solve(&(m.transpose() * rhs))
        .ok_or(HinfError::CareNoStabilising)?;
    let mut x = (&xs + xs.transpose()) * (0.5 * s);
    if !x.iter().all(|v| v.is_finite()) {
        return Err(HinfError::CareNonFinite);
    }
    // Newton-Kleinman refinement while it helps.
    let mut rel = relative(a, r, q, &x);
    for _ in 0..4 {
        if rel < 1e-15 {
            break;
        }
        let ak = a - r * &x;
        let c = q + &x * r * &x;
        let Ok(xn) = lyapunov(&ak, &c) else { break };
        let reln = relative(a, r, q, &xn);
        if reln.is_finite() && reln < rel {
            x = xn;
            rel = reln;
        } else {
            break;
        }
    }
    let closed_loop_abscissa = spectral_abscissa(&(a - r * &x));
    Ok(CareSolution {
        x,
        closed_loop_abscissa,
        relative_residual: rel,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lqr_riccati_of_a_double_integrator_is_the_known_solution() {
        // A = [0 1; 0 0], B = [0; 1], Q = I, R = 1: X = [sqrt3 1; 1 sqrt3].
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let r = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let sol = care(&a, &r, &q).unwrap();
        let s3 = 3f64.sqrt();
        let want = DMatrix::from_row_slice(2, 2, &[s3, 1.0, 1.0, s3]);
        assert!((&sol.x - want).norm() < 1e-10, "{}", sol.x);
        assert!(sol.closed_loop_abscissa < 0.0);
        assert!(care_residual(&a, &r, &q, &sol.x).norm() < 1e-10);
    }

    #[test]
    fn indefinite_quadratic_term_scalar() {
        // 2aX - (1 - g^-2) X^2 + 1 = 0, a = -1, g = 2: X = (a + sqrt(a^2 + b))/b, b = 0.75.
        let a = DMatrix::from_element(1, 1, -1.0);
        let b = 0.75;
        let r = DMatrix::from_element(1, 1, b);
        let q = DMatrix::from_element(1, 1, 1.0);
        let sol = care(&a, &r, &q).unwrap();
        let want = (-1.0 + (1.0f64 + b).sqrt()) / b;
        assert!((sol.x[(0, 0)] - want).abs() < 1e-12);
        // Negative R (more disturbance than control): still a stabilising solution.
        let r = DMatrix::from_element(1, 1, -0.5);
        let sol = care(&a, &r, &q).unwrap();
        // 2(-1)X + 0.5X^2 + 1 = 0 -> X = 2 - sqrt(2) (stabilising root: A - RX = -1 + 0.5X < 0)
        assert!((sol.x[(0, 0)] - (2.0 - 2f64.sqrt())).abs() < 1e-12);
        assert!(sol.closed_loop_abscissa < 0.0);
    }

    #[test]
    fn no_stabilising_solution_is_an_error() {
        // 2aX + 0.5 X^2 + 1 = 0 with a = 0: X^2 = -2, Hamiltonian eigenvalues on the axis.
        let a = DMatrix::from_element(1, 1, 0.0);
        let r = DMatrix::from_element(1, 1, -0.5);
        let q = DMatrix::from_element(1, 1, 1.0);
        assert!(care(&a, &r, &q).is_err());
    }

    #[test]
    fn lyapunov_solves_its_equation() {
        let a = DMatrix::from_row_slice(3, 3, &[-1.0, 2.0, 0.0, 0.0, -3.0, 1.0, 0.5, 0.0, -2.0]);
        let c = DMatrix::from_row_slice(3, 3, &[2.0, 0.5, 0.0, 0.5, 1.0, 0.2, 0.0, 0.2, 3.0]);
        let x = lyapunov(&a, &c).unwrap();
        let res = a.transpose() * &x + &x * &a + &c;
        assert!(res.norm() < 1e-12, "{res}");
    }
}
