//! The generalized plant, with inputs [w; u] and outputs [z; y], its partition into the blocks
//! of A, B, C, D, and its closed loop F_l(G, K) with a controller.

use super::error::HinfError;
use super::state_space::{spectral_abscissa, StateSpace};
use nalgebra::DMatrix;

/// A generalized plant: `ss` with inputs [w (nw); u (nu)] and outputs [z (nz); y (ny)].
#[derive(Debug, Clone, PartialEq)]
pub struct GeneralizedPlant {
    pub ss: StateSpace,
    pub nw: usize,
    pub nu: usize,
    pub nz: usize,
    pub ny: usize,
}

impl GeneralizedPlant {
    pub fn new(
        ss: StateSpace,
        nw: usize,
        nu: usize,
        nz: usize,
        ny: usize,
    ) -> Result<Self, HinfError> {
        if ss.inputs() != nw + nu || ss.outputs() != nz + ny {
            return Err(HinfError::PlantShape {
                inputs: ss.inputs(),
                outputs: ss.outputs(),
                nw_nu: nw + nu,
                nz_ny: nz + ny,
            });
        }
        if nu == 0 || ny == 0 || nw < ny || nz < nu {
            return Err(HinfError::PlantPartition { nw, nu, nz, ny });
        }
        let g = Self { ss, nw, nu, nz, ny };
        if g.d22().iter().any(|v| *v != 0.0) {
            return Err(HinfError::D22NotZero);
        }
        Ok(g)
    }
    pub fn n(&self) -> usize {
        self.ss.order()
    }
    pub fn b1(&self) -> DMatrix<f64> {
        self.ss.b.columns(0, self.nw).into_owned()
    }
    pub fn b2(&self) -> DMatrix<f64> {
        self.ss.b.columns(self.nw, self.nu).into_owned()
    }
    pub fn c1(&self) -> DMatrix<f64> {
        self.ss.c.rows(0, self.nz).into_owned()
    }
    pub fn c2(&self) -> DMatrix<f64> {
        self.ss.c.rows(self.nz, self.ny).into_owned()
    }
    pub fn d11(&self) -> DMatrix<f64> {
        self.ss.d.view((0, 0), (self.nz, self.nw)).into_owned()
    }
    pub fn d12(&self) -> DMatrix<f64> {
        self.ss
            .d
            .view((0, self.nw), (self.nz, self.nu))
            .into_owned()
    }
    pub fn d21(&self) -> DMatrix<f64> {
        self.ss
            .d
            .view((self.nz, 0), (self.ny, self.nw))
            .into_owned()
    }
    pub fn d22(&self) -> DMatrix<f64> {
        self.ss
            .d
            .view((self.nz, self.nw), (self.ny, self.nu))
            .into_owned()
    }
}

/// Lower fractional transformation of a generalized plant (D22 = 0) with a controller y -> u.
pub fn closed_loop(g: &GeneralizedPlant, k: &StateSpace) -> Result<StateSpace, HinfError> {
    if k.inputs() != g.ny || k.outputs() != g.nu {
        return Err(HinfError::ControllerShape {
            outputs: k.outputs(),
            inputs: k.inputs(),
            nu: g.nu,
            ny: g.ny,
        });
    }
    let (n, nk) = (g.n(), k.order());
    let (a, b1, b2, c1, c2) = (&g.ss.a, g.b1(), g.b2(), g.c1(), g.c2());
    let (d11, d12, d21) = (g.d11(), g.d12(), g.d21());
    let mut acl = DMatrix::zeros(n + nk, n + nk);
    acl.view_mut((0, 0), (n, n))
        .copy_from(&(a + &b2 * &k.d * &c2));
    acl.view_mut((0, n), (n, nk)).copy_from(&(&b2 * &k.c));
    acl.view_mut((n, 0), (nk, n)).copy_from(&(&k.b * &c2));
    acl.view_mut((n, n), (nk, nk)).copy_from(&k.a);
    let mut bcl = DMatrix::zeros(n + nk, g.nw);
    bcl.rows_mut(0, n).copy_from(&(&b1 + &b2 * &k.d * &d21));
    bcl.rows_mut(n, nk).copy_from(&(&k.b * &d21));
    let mut ccl = DMatrix::zeros(g.nz, n + nk);
    ccl.columns_mut(0, n).copy_from(&(&c1 + &d12 * &k.d * &c2));
    ccl.columns_mut(n, nk).copy_from(&(&d12 * &k.c));
    let dcl = &d11 + &d12 * &k.d * &d21;
    StateSpace::new(acl, bcl, ccl, dcl)
}

/// Spectral abscissa of the closed loop of the generalized plant with a controller (for checks).
pub fn closed_loop_abscissa(g: &GeneralizedPlant, k: &StateSpace) -> Result<f64, HinfError> {
    let cl = closed_loop(g, k)?;
    Ok(spectral_abscissa(&cl.a))
}
