//! Inverse dynamics `M(q) q'' + c(q, q')` without forming `M`: a forward pass of the motions and
//! a backward pass of the inertial wrenches (checked against the mass matrix in `dynamics`).

use nalgebra::{Matrix3, Vector3};

use super::coords::{VecQ, BOOM_OFFSET, N_SECTIONS};
use super::model::Srms;
use super::motion::Mot;

/// A force system: resultant and moment about the inertial origin.
#[derive(Clone, Copy)]
struct Wrench {
    f: Vector3<f64>,
    m: Vector3<f64>,
}

impl Wrench {
    fn zero() -> Self {
        Wrench {
            f: Vector3::zeros(),
            m: Vector3::zeros(),
        }
    }
    #[inline(always)]
    fn add(&mut self, r: &Vector3<f64>, f: &Vector3<f64>, n: &Vector3<f64>) {
        self.f += f;
        self.m += r.cross(f) + n;
    }
    #[inline(always)]
    fn add_moment(&mut self, n: &Vector3<f64>) {
        self.m += n;
    }
    #[inline(always)]
    fn add_w(&mut self, o: &Wrench) {
        self.f += o.f;
        self.m += o.m;
    }
    /// Moment about the point `p`.
    #[inline(always)]
    fn moment_about(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.m - p.cross(&self.f)
    }
}

/// Euler's moment `I al + w x (I w)` of the rotary inertia `j` (diagonal, in the frame's axes)
/// carried by a frame in motion `m`.
#[inline(always)]
fn euler_moment(m: &Mot, j: &Matrix3<f64>) -> Vector3<f64> {
    // I = R J R^T with J diagonal: I x = R (J (R^T x)).
    let iw = |x: &Vector3<f64>| {
        let b = m.rot.tr_mul(x);
        m.rot * Vector3::new(j[(0, 0)] * b.x, j[(1, 1)] * b.y, j[(2, 2)] * b.z)
    };
    iw(&m.al) + m.w.cross(&iw(&m.w))
}

/// What the backward pass needs of a boom: its root's axes, the tip's rotation axes and point,
/// and its sections' inertial forces.
#[derive(Clone, Copy)]
struct BoomPass {
    e: [Vector3<f64>; 3],
    ay: Vector3<f64>,
    ax: Vector3<f64>,
    tip: Vector3<f64>,
    sections: Wrench,
}

impl Srms {
    /// The inertial force (about the body's centre of mass) of rigid body `bi` in motion `m`.
    #[inline(always)]
    fn body_wrench(&self, bi: usize, m: &Mot, acc: &mut Wrench) {
        let n = euler_moment(m, &self.body_j[bi]);
        acc.add(&m.r, &(m.a * self.body_mass[bi]), &n);
    }

    /// Forward pass through boom `b` from its root motion; adds the sections' generalised forces
    /// along the boom's own elastic coordinates to `out`, returns the tip's motion and what the
    /// backward pass needs.
    #[inline(always)]
    fn boom_pass(
        &self,
        root: &Mot,
        b: usize,
        q: &VecQ,
        qd: &VecQ,
        qdd: &VecQ,
        out: &mut VecQ,
    ) -> (Mot, BoomPass) {
        let bd = &self.booms[b];
        let o = BOOM_OFFSET + 6 * b;
        let e1 = root.rot.column(0).into_owned();
        let e2 = root.rot.column(1).into_owned();
        let e3 = root.rot.column(2).into_owned();
        let mut sec = Wrench::zero();
        let (mut gw1, mut gw2, mut gv1, mut gv2, mut gs, mut gt) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let w_twist = root.w.cross(&e1);
        for i in 0..N_SECTIONS {
            let [f1, f2, ps] = bd.shape[i];
            let p = Vector3::new(
                bd.x[i] + ps * q[o + 4],
                f1 * q[o + 2] + f2 * q[o + 3],
                f1 * q[o] + f2 * q[o + 1],
            );
            let pd = Vector3::new(
                ps * qd[o + 4],
                f1 * qd[o + 2] + f2 * qd[o + 3],
                f1 * qd[o] + f2 * qd[o + 1],
            );
            let pdd = Vector3::new(
                ps * qdd[o + 4],
                f1 * qdd[o + 2] + f2 * qdd[o + 3],
                f1 * qdd[o] + f2 * qdd[o + 1],
            );
            let s = root.offset(&p, &pd, &pdd);
            let f = s.a * bd.m[i];
            // Torsional inertia of the cross-section about e1 (the root's axis).
            let w = root.w + e1 * (ps * qd[o + 5]);
            let al = root.al + e1 * (ps * qdd[o + 5]) + w_twist * (ps * qd[o + 5]);
            let n = (e1 * e1.dot(&al) + w.cross(&e1) * e1.dot(&w)) * bd.j[i];
            sec.add(&s.r, &f, &n);
            let (f3, f2d, f1d) = (e3.dot(&f), e2.dot(&f), e1.dot(&f));
            gw1 += f1 * f3;
            gw2 += f2 * f3;
            gv1 += f1 * f2d;
            gv2 += f2 * f2d;
            gs += ps * f1d;
            gt += ps * e1.dot(&n);
        }
        out[o] += gw1;
        out[o + 1] += gw2;
        out[o + 2] += gv1;
        out[o + 3] += gv2;
        out[o + 4] += gs;
        out[o + 5] += gt;
        // The transverse rotary inertia rides on the root frame's rotation: it loads the joints
        // and everything inboard, not the boom's own elastic coordinates.
        sec.add_moment(&euler_moment(root, &bd.frame_j_kgm2));
        let (m3, ay, ax, tip) = self.boom_tip(root, b, q, qd, qdd);
        (
            m3,
            BoomPass {
                e: [e1, e2, e3],
                ay,
                ax,
                tip,
                sections: sec,
            },
        )
    }

    /// The generalised forces of the boom's tip motion from the wrench `outboard` of everything
    /// beyond the tip.
    #[inline(always)]
    fn boom_tip_forces(&self, b: usize, bp: &BoomPass, outboard: &Wrench, out: &mut VecQ) {
        let bd = &self.booms[b];
        let o = BOOM_OFFSET + 6 * b;
        let [f1, f2, d1, d2] = bd.tip;
        let [e1, e2, e3] = bp.e;
        let f = &outboard.f;
        let mt = outboard.moment_about(&bp.tip);
        let (fz, fy) = (e3.dot(f), e2.dot(f));
        let (mz, my) = (e3.dot(&mt), bp.ay.dot(&mt));
        out[o] += f1 * fz - d1 * my;
        out[o + 1] += f2 * fz - d2 * my;
        out[o + 2] += f1 * fy + d1 * mz;
        out[o + 3] += f2 * fy + d2 * mz;
        out[o + 4] += e1.dot(f);
        out[o + 5] += bp.ax.dot(&mt);
    }

    /// Inverse dynamics `M(q) q'' + c(q, q')` by one forward pass of the motions (analytic
    /// velocities and accelerations) and one backward pass of the inertial forces: the
    /// generalised force of each coordinate is its axis against the wrench of everything it
    /// moves. About 20 times cheaper than forming `M(q)`.
    pub fn inverse_dynamics(&self, q: &VecQ, qd: &VecQ, qdd: &VecQ) -> VecQ {
        let ls = &self.params.links;
        let mut out = VecQ::zeros();
        let z0 = Vector3::zeros();
        let (f1, a1) = Mot::base().revolute(2, q[0], qd[0], qdd[0]);
        let mut w_body0 = Wrench::zero();
        self.body_wrench(0, &f1.offset_x(self.body_cm[0]), &mut w_body0);
        let (f2, a2) = f1.offset_x(ls[0].length_m).revolute(1, q[1], qd[1], qdd[1]);
        let (t2, bp2) = self.boom_pass(&f2, 0, q, qd, qdd, &mut out);
        let (f3, a3) = t2.revolute(1, q[2], qd[2], qdd[2]);
        let (t3, bp3) = self.boom_pass(&f3, 1, q, qd, qdd, &mut out);
        let (f4, a4) = t3.revolute(1, q[3], qd[3], qdd[3]);
        let (f5, a5) = f4.offset_x(ls[3].length_m).revolute(2, q[4], qd[4], qdd[4]);
        let (f6, a6) = f5.offset_x(ls[4].length_m).revolute(0, q[5], qd[5], qdd[5]);
        let ee = f6.offset_x(ls[5].length_m);
        // Backward: the wrench of everything outboard, growing towards the base.
        let mut acc = Wrench::zero();
        self.body_wrench(4, &ee.offset_x(self.body_cm[4]), &mut acc);
        self.body_wrench(3, &f6.offset_x(self.body_cm[3]), &mut acc);
        out[5] = a6.dot(&acc.moment_about(&f6.r));
        self.body_wrench(2, &f5.offset_x(self.body_cm[2]), &mut acc);
        out[4] = a5.dot(&acc.moment_about(&f5.r));
        self.body_wrench(1, &f4.offset_x(self.body_cm[1]), &mut acc);
        out[3] = a4.dot(&acc.moment_about(&f4.r));
        self.boom_tip_forces(1, &bp3, &acc, &mut out);
        acc.add_w(&bp3.sections);
        out[2] = a3.dot(&acc.moment_about(&f3.r));
        self.boom_tip_forces(0, &bp2, &acc, &mut out);
        acc.add_w(&bp2.sections);
        out[1] = a2.dot(&acc.moment_about(&f2.r));
        acc.add_w(&w_body0);
        out[0] = a1.dot(&acc.moment_about(&z0));
        out
    }
}
