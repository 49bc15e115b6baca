//! Frames in motion along a trajectory: velocities and accelerations carried analytically
//! through joints, rigid offsets and the booms' tips.

use nalgebra::{Matrix3, Vector3};

use super::coords::{VecQ, BOOM_OFFSET};
use super::model::Srms;
use super::rotation::rotate_about;

/// A frame's motion along a trajectory: rotation (body to inertial), origin, angular velocity and
/// acceleration, and the origin's velocity and acceleration (inertial components).
#[derive(Clone, Copy)]
pub(super) struct Mot {
    pub(super) rot: Matrix3<f64>,
    pub(super) r: Vector3<f64>,
    pub(super) w: Vector3<f64>,
    pub(super) v: Vector3<f64>,
    pub(super) al: Vector3<f64>,
    pub(super) a: Vector3<f64>,
}

impl Mot {
    pub(super) fn base() -> Self {
        Mot {
            rot: Matrix3::identity(),
            r: Vector3::zeros(),
            w: Vector3::zeros(),
            v: Vector3::zeros(),
            al: Vector3::zeros(),
            a: Vector3::zeros(),
        }
    }
    /// Rotation about the local `axis` by `angle` at `rate`, `acc`; returns the child and the
    /// rotation's inertial axis.
    #[inline(always)]
    pub(super) fn revolute(
        &self,
        axis: usize,
        angle: f64,
        rate: f64,
        acc: f64,
    ) -> (Self, Vector3<f64>) {
        let ax = self.rot.column(axis).into_owned();
        (
            Mot {
                rot: rotate_about(&self.rot, axis, angle),
                r: self.r,
                w: self.w + ax * rate,
                v: self.v,
                al: self.al + ax * acc + self.w.cross(&ax) * rate,
                a: self.a,
            },
            ax,
        )
    }
    /// The frame moved by the local offset `p` (changing at `pd`, `pdd` in local components).
    #[inline(always)]
    pub(super) fn offset(&self, p: &Vector3<f64>, pd: &Vector3<f64>, pdd: &Vector3<f64>) -> Self {
        let d = self.rot * p;
        let dd = self.rot * pd;
        let ddd = self.rot * pdd;
        let wd = self.w.cross(&d);
        Mot {
            rot: self.rot,
            r: self.r + d,
            w: self.w,
            v: self.v + wd + dd,
            al: self.al,
            a: self.a + self.al.cross(&d) + self.w.cross(&wd) + self.w.cross(&dd) * 2.0 + ddd,
        }
    }
    /// The frame moved by `d` along its local x (rigid).
    #[inline(always)]
    pub(super) fn offset_x(&self, d: f64) -> Self {
        let dw = self.rot.column(0) * d;
        let wd = self.w.cross(&dw);
        Mot {
            rot: self.rot,
            r: self.r + dw,
            w: self.w,
            v: self.v + wd,
            al: self.al,
            a: self.a + self.al.cross(&dw) + self.w.cross(&wd),
        }
    }
}

impl Srms {
    /// The motion of boom `b`'s tip frame from its root's, with the tip's rotation axes (the
    /// slope about the intermediate y, the twist about the final x) and the tip point.
    #[inline(always)]
    pub(super) fn boom_tip(
        &self,
        root: &Mot,
        b: usize,
        q: &VecQ,
        qd: &VecQ,
        qdd: &VecQ,
    ) -> (Mot, Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let bd = &self.booms[b];
        let o = BOOM_OFFSET + 6 * b;
        let [f1, f2, d1, d2] = bd.tip;
        let lin = |v: &VecQ| {
            (
                Vector3::new(
                    v[o + 4],
                    f1 * v[o + 2] + f2 * v[o + 3],
                    f1 * v[o] + f2 * v[o + 1],
                ),
                d1 * v[o + 2] + d2 * v[o + 3],
                -(d1 * v[o] + d2 * v[o + 1]),
                v[o + 5],
            )
        };
        let (mut p, alpha, beta, t) = lin(q);
        p.x += bd.length_m;
        let (pd, alphad, betad, td) = lin(qd);
        let (pdd, alphadd, betadd, tdd) = lin(qdd);
        let m0 = root.offset(&p, &pd, &pdd);
        let (m1, _) = m0.revolute(2, alpha, alphad, alphadd);
        let (m2, ay) = m1.revolute(1, beta, betad, betadd);
        let (m3, ax) = m2.revolute(0, t, td, tdd);
        (m3, ay, ax, m0.r)
    }
}
