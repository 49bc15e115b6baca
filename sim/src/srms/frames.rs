//! The chain's frames carried with first-order tangents, a full Jacobian or one directional
//! derivative: the path behind the Jacobians and the mass matrix.

use nalgebra::{Matrix3, SMatrix, Vector3};

use super::coords::{Mat3J, Mat3Q, VecQ, BOOM_OFFSET, N_JOINTS, N_SECTIONS};
use super::model::Srms;
use super::rotation::rotate_about;

/// First-order "tangent" of a frame: a full Jacobian (3 x 18) or one directional derivative (3).
pub(super) trait Tangent: Copy {
    fn zero() -> Self;
    /// `self += v * dir[col]` (for a Jacobian: column `col` += `v`).
    fn add_dir(&mut self, col: usize, v: &Vector3<f64>, dir: &VecQ);
    /// `self - a x other`.
    fn sub_cross(&self, a: &Vector3<f64>, other: &Self) -> Self;
}

/// `m - a x other`, column by column: the cross products without `skew(a)`'s zeros.
#[inline(always)]
fn sub_cross_columns<const C: usize>(
    m: &SMatrix<f64, 3, C>,
    a: &Vector3<f64>,
    other: &SMatrix<f64, 3, C>,
) -> SMatrix<f64, 3, C> {
    let mut out = *m;
    for (mut o, t) in out.column_iter_mut().zip(other.column_iter()) {
        o -= a.cross(&t);
    }
    out
}

impl Tangent for Mat3Q {
    fn zero() -> Self {
        Mat3Q::zeros()
    }
    fn add_dir(&mut self, col: usize, v: &Vector3<f64>, _dir: &VecQ) {
        let mut c = self.column_mut(col);
        c += v;
    }
    fn sub_cross(&self, a: &Vector3<f64>, other: &Self) -> Self {
        sub_cross_columns(self, a, other)
    }
}

/// The joints' columns alone: every operation on a tangent acts column by column, so dropping the
/// elastic columns leaves the joints' ones exactly as in the full Jacobian, at a third of the work.
impl Tangent for Mat3J {
    fn zero() -> Self {
        Mat3J::zeros()
    }
    fn add_dir(&mut self, col: usize, v: &Vector3<f64>, _dir: &VecQ) {
        if col < N_JOINTS {
            let mut c = self.column_mut(col);
            c += v;
        }
    }
    fn sub_cross(&self, a: &Vector3<f64>, other: &Self) -> Self {
        sub_cross_columns(self, a, other)
    }
}

impl Tangent for Vector3<f64> {
    fn zero() -> Self {
        Vector3::zeros()
    }
    fn add_dir(&mut self, col: usize, v: &Vector3<f64>, dir: &VecQ) {
        *self += v * dir[col];
    }
    fn sub_cross(&self, a: &Vector3<f64>, other: &Self) -> Self {
        self - a.cross(other)
    }
}

/// A frame: rotation (body to inertial), origin, and tangents of origin (`tv`) and attitude
/// (`tw`, inertial angular), both in inertial components.
#[derive(Clone, Copy)]
pub(super) struct Fr<T: Tangent> {
    pub(super) rot: Matrix3<f64>,
    pub(super) r: Vector3<f64>,
    pub(super) tv: T,
    pub(super) tw: T,
}

impl<T: Tangent> Fr<T> {
    fn base() -> Self {
        Fr {
            rot: Matrix3::identity(),
            r: Vector3::zeros(),
            tv: T::zero(),
            tw: T::zero(),
        }
    }
    /// Rotation about the local `axis` (0 x, 1 y, 2 z) by `angle`, joint coordinate `col`.
    /// Inlined, like `Mot`'s: out of line, a call returns its frame (up to 1 KB) through memcpy.
    #[inline(always)]
    fn revolute(&self, axis: usize, angle: f64, col: usize, dir: &VecQ) -> Self {
        let mut tw = self.tw;
        tw.add_dir(col, &self.rot.column(axis).into_owned(), dir);
        Fr {
            rot: rotate_about(&self.rot, axis, angle),
            r: self.r,
            tv: self.tv,
            tw,
        }
    }
    #[inline(always)]
    fn offset_x(&self, d: f64) -> Self {
        let dw = self.rot.column(0) * d;
        Fr {
            rot: self.rot,
            r: self.r + dw,
            tv: self.tv.sub_cross(&dw, &self.tw),
            tw: self.tw,
        }
    }
}

/// A boom section: lumped mass and torsional inertia.
#[derive(Clone, Copy)]
pub(super) struct Sec<T: Tangent> {
    pub(super) n: Vector3<f64>,
    pub(super) tv: T,
    pub(super) tw: T,
}

#[derive(Clone, Copy)]
pub(super) struct Kin<T: Tangent> {
    /// Centre-of-mass frames of link 1, 4, 5, 6 and the payload.
    pub(super) bodies: [Fr<T>; 5],
    /// The booms' root frames (after joints 2 and 3), whose rotation carries the booms'
    /// transverse rotary inertia.
    pub(super) boom_frames: [Fr<T>; 2],
    pub(super) sections: [[Sec<T>; N_SECTIONS]; 2],
    pub(super) ee: Fr<T>,
}

impl Srms {
    fn boom<T: Tangent>(
        &self,
        root: &Fr<T>,
        b: usize,
        q: &VecQ,
        dir: &VecQ,
        secs: Option<&mut [Sec<T>; N_SECTIONS]>,
    ) -> Fr<T> {
        let bd = &self.booms[b];
        let o = BOOM_OFFSET + 6 * b;
        let (qw1, qw2, qv1, qv2, qs, qt) = (q[o], q[o + 1], q[o + 2], q[o + 3], q[o + 4], q[o + 5]);
        let e1 = root.rot.column(0).into_owned();
        let e2 = root.rot.column(1).into_owned();
        let e3 = root.rot.column(2).into_owned();
        if let Some(secs) = secs {
            for i in 0..N_SECTIONS {
                let [f1, f2, ps] = bd.shape[i];
                let p = Vector3::new(bd.x[i] + ps * qs, f1 * qv1 + f2 * qv2, f1 * qw1 + f2 * qw2);
                let dw = root.rot * p;
                let mut tv = root.tv.sub_cross(&dw, &root.tw);
                tv.add_dir(o, &(e3 * f1), dir);
                tv.add_dir(o + 1, &(e3 * f2), dir);
                tv.add_dir(o + 2, &(e2 * f1), dir);
                tv.add_dir(o + 3, &(e2 * f2), dir);
                tv.add_dir(o + 4, &(e1 * ps), dir);
                let mut tw = root.tw;
                tw.add_dir(o + 5, &(e1 * ps), dir);
                secs[i] = Sec { n: e1, tv, tw };
            }
        }
        let [f1, f2, d1, d2] = bd.tip;
        let p = Vector3::new(bd.length_m + qs, f1 * qv1 + f2 * qv2, f1 * qw1 + f2 * qw2);
        let alpha = d1 * qv1 + d2 * qv2;
        let beta = -(d1 * qw1 + d2 * qw2);
        // The tip's rotation Rz(alpha) Ry(beta) Rx(qt) relative to the root, applied one axis at
        // a time: each mixes two columns.
        let r_z = rotate_about(&root.rot, 2, alpha);
        let r_zy = rotate_about(&r_z, 1, beta);
        let dw = root.rot * p;
        let mut tv = root.tv.sub_cross(&dw, &root.tw);
        tv.add_dir(o, &(e3 * f1), dir);
        tv.add_dir(o + 1, &(e3 * f2), dir);
        tv.add_dir(o + 2, &(e2 * f1), dir);
        tv.add_dir(o + 3, &(e2 * f2), dir);
        tv.add_dir(o + 4, &e1, dir);
        let mut tw = root.tw;
        let ay = r_z.column(1).into_owned();
        let ax = r_zy.column(0).into_owned();
        tw.add_dir(o, &(-ay * d1), dir);
        tw.add_dir(o + 1, &(-ay * d2), dir);
        tw.add_dir(o + 2, &(e3 * d1), dir);
        tw.add_dir(o + 3, &(e3 * d2), dir);
        tw.add_dir(o + 5, &ax, dir);
        Fr {
            rot: rotate_about(&r_zy, 0, qt),
            r: root.r + dw,
            tv,
            tw,
        }
    }

    /// Propagates frames along the chain; `full` also fills the mass-carrying bodies and sections.
    pub(super) fn propagate<T: Tangent>(&self, q: &VecQ, dir: &VecQ, out: &mut Kin<T>, full: bool) {
        let ls = &self.params.links;
        let f1 = Fr::<T>::base().revolute(2, q[0], 0, dir);
        if full {
            out.bodies[0] = f1.offset_x(self.body_cm[0]);
        }
        let f2 = f1.offset_x(ls[0].length_m).revolute(1, q[1], 1, dir);
        let t2 = self.boom(&f2, 0, q, dir, full.then_some(&mut out.sections[0]));
        let f3 = t2.revolute(1, q[2], 2, dir);
        let t3 = self.boom(&f3, 1, q, dir, full.then_some(&mut out.sections[1]));
        let f4 = t3.revolute(1, q[3], 3, dir);
        let f5 = f4.offset_x(ls[3].length_m).revolute(2, q[4], 4, dir);
        let f6 = f5.offset_x(ls[4].length_m).revolute(0, q[5], 5, dir);
        let ee = f6.offset_x(ls[5].length_m);
        if full {
            out.boom_frames = [f2, f3];
            out.bodies[1] = f4.offset_x(self.body_cm[1]);
            out.bodies[2] = f5.offset_x(self.body_cm[2]);
            out.bodies[3] = f6.offset_x(self.body_cm[3]);
            out.bodies[4] = ee.offset_x(self.body_cm[4]);
        }
        out.ee = ee;
    }

    /// The end-effector frame alone (no mass-carrying bodies): the cheap path for kinematics.
    pub(super) fn ee_frame<T: Tangent>(&self, q: &VecQ, dir: &VecQ) -> Fr<T> {
        let ls = &self.params.links;
        let f1 = Fr::<T>::base().revolute(2, q[0], 0, dir);
        let f2 = f1.offset_x(ls[0].length_m).revolute(1, q[1], 1, dir);
        let t2 = self.boom(&f2, 0, q, dir, None);
        let f3 = t2.revolute(1, q[2], 2, dir);
        let t3 = self.boom(&f3, 1, q, dir, None);
        let f4 = t3.revolute(1, q[3], 3, dir);
        let f5 = f4.offset_x(ls[3].length_m).revolute(2, q[4], 4, dir);
        let f6 = f5.offset_x(ls[4].length_m).revolute(0, q[5], 5, dir);
        f6.offset_x(ls[5].length_m)
    }

    pub(super) fn kin_empty<T: Tangent>() -> Kin<T> {
        let s = Sec {
            n: Vector3::zeros(),
            tv: T::zero(),
            tw: T::zero(),
        };
        Kin {
            bodies: [Fr::base(); 5],
            boom_frames: [Fr::base(); 2],
            sections: [[s; N_SECTIONS]; 2],
            ee: Fr::base(),
        }
    }
}
