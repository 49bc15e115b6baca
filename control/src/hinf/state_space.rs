//! Linear time-invariant systems in state-space form, their frequency response and series
//! connection, and the eigenvalue measures (spectral abscissa, spectral radius) of their A.

use nalgebra::{Complex, DMatrix};

use super::error::HinfError;

/// A linear time-invariant system x' = A x + B u, y = C x + D u (or x+ = ... in discrete time).
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

impl StateSpace {
    /// Checks the dimensions agree and every entry is finite.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
    ) -> Result<Self, HinfError> {
        let n = a.nrows();
        if a.ncols() != n {
            return Err(HinfError::ANotSquare {
                rows: n,
                cols: a.ncols(),
            });
        }
        if b.nrows() != n || c.ncols() != n {
            return Err(HinfError::BcShape {
                n,
                b_rows: b.nrows(),
                b_cols: b.ncols(),
                c_rows: c.nrows(),
                c_cols: c.ncols(),
            });
        }
        if d.nrows() != c.nrows() || d.ncols() != b.ncols() {
            return Err(HinfError::DShape {
                rows: c.nrows(),
                cols: b.ncols(),
                got_rows: d.nrows(),
                got_cols: d.ncols(),
            });
        }
        let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
        if !(finite(&a) && finite(&b) && finite(&c) && finite(&d)) {
            return Err(HinfError::NonFiniteMatrix);
        }
        Ok(Self { a, b, c, d })
    }

    pub fn order(&self) -> usize {
        self.a.nrows()
    }
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }
    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }

    /// Eigenvalues of A.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        eigenvalues(&self.a)
    }

    /// G(s) = C (sI - A)^-1 B + D at one complex point (z for a discrete system).
    pub fn response(&self, s: Complex<f64>) -> Result<DMatrix<Complex<f64>>, HinfError> {
        let n = self.order();
        let cplx = |m: &DMatrix<f64>| m.map(|v| Complex::new(v, 0.0));
        let d = cplx(&self.d);
        if n == 0 {
            return Ok(d);
        }
        let m = DMatrix::<Complex<f64>>::identity(n, n) * s - cplx(&self.a);
        let x = m
            .lu()
            .solve(&cplx(&self.b))
            .ok_or(HinfError::ResponseSingular { s })?;
        Ok(cplx(&self.c) * x + d)
    }

    /// Series connection: `other` after `self` (u -> self -> other -> y).
    pub fn then(&self, other: &StateSpace) -> Result<StateSpace, HinfError> {
        if self.outputs() != other.inputs() {
            return Err(HinfError::SeriesShape {
                outputs: self.outputs(),
                inputs: other.inputs(),
            });
        }
        let (n1, n2) = (self.order(), other.order());
        let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, 0), (n2, n1))
            .copy_from(&(&other.b * &self.c));
        a.view_mut((n1, n1), (n2, n2)).copy_from(&other.a);
        let mut b = DMatrix::zeros(n1 + n2, self.inputs());
        b.view_mut((0, 0), (n1, self.inputs())).copy_from(&self.b);
        b.view_mut((n1, 0), (n2, self.inputs()))
            .copy_from(&(&other.b * &self.d));
        let mut c = DMatrix::zeros(other.outputs(), n1 + n2);
        c.view_mut((0, 0), (other.outputs(), n1))
            .copy_from(&(&other.d * &self.c));
        c.view_mut((0, n1), (other.outputs(), n2))
            .copy_from(&other.c);
        let d = &other.d * &self.d;
        StateSpace::new(a, b, c, d)
    }
}

/// Eigenvalues of a real square matrix (empty for 0x0).
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    if a.nrows() == 0 {
        return Vec::new();
    }
    a.clone().complex_eigenvalues().iter().copied().collect()
}

/// Largest real part of the eigenvalues (-inf for 0x0).
pub fn spectral_abscissa(a: &DMatrix<f64>) -> f64 {
    eigenvalues(a)
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Largest modulus of the eigenvalues (0 for 0x0).
pub fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    eigenvalues(a).iter().map(|z| z.norm()).fold(0.0, f64::max)
}
