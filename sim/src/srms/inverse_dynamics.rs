//! Inverse dynamics `M(q) q'' + c(q, q')` without forming `M`: a forward pass of the motions and
//! a backward pass of the inertial wrenches (checked against the mass matrix in `dynamics`).

use nalgebra::{Matrix3, Matrix3x5, RowVector5, Vector3};

use super::coords::{VecQ, BOOM_OFFSET};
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
    ///
    /// In the root frame a section's point is `p_i = C(q) s_i`, linear in the shape basis `s_i`
    /// ([`BoomIntegrals`](super::model::BoomIntegrals)), and its acceleration
    /// `a0 + L p_i + 2 W p'_i + p''_i` (`W = [w]x`, `L = [al]x + W W`) is `a0 + T s_i` with
    /// `T = L C + 2 W C' + C''`. So the sums over the sections of `m_i a_i s_i^T` are
    /// `a0 G_0^T + T G` with `G = sum m_i s_i s_i^T`, and every force, moment and generalised
    /// force of the sections is read off that 3x5 matrix.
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
        let ints = &bd.integrals;
        let o = BOOM_OFFSET + 6 * b;
        let rot = &root.rot;
        let w = rot.tr_mul(&root.w);
        let al = rot.tr_mul(&root.al);
        let a0 = rot.tr_mul(&root.a);
        // C(q): the coefficients of the basis (1, x, sin, phi1, phi2) in p_i, by component.
        let coeffs = |v: &VecQ, x: f64| {
            Matrix3x5::from_rows(&[
                RowVector5::new(0.0, x, v[o + 4], 0.0, 0.0),
                RowVector5::new(0.0, 0.0, 0.0, v[o + 2], v[o + 3]),
                RowVector5::new(0.0, 0.0, 0.0, v[o], v[o + 1]),
            ])
        };
        let c = coeffs(q, 1.0);
        let wx = w.cross_matrix();
        let l = al.cross_matrix() + wx * wx;
        let t = l * c + wx * coeffs(qd, 0.0) * 2.0 + coeffs(qdd, 0.0);
        let g = &ints.mass_ss;
        // X = sum m_i a_i s_i^T (root-frame components).
        let x = a0 * g.row(0) + t * g;
        let f_b = x.column(0).into_owned();
        // sum m_i p_i x a_i from M = C X^T = sum m_i p_i a_i^T.
        let pm = c * x.transpose();
        let moment_b = Vector3::new(
            pm[(1, 2)] - pm[(2, 1)],
            pm[(2, 0)] - pm[(0, 2)],
            pm[(0, 1)] - pm[(1, 0)],
        );
        // The cross-sections' torsional inertia about the boom's axis x, twisting with
        // sin(pi x / 2L) q_twist.
        let [j0, j1, j2] = ints.roll_kgm2;
        let (twist_d, twist_dd) = (qd[o + 5], qdd[o + 5]);
        let spin = j0 * w.x + j1 * twist_d;
        let n_b = Vector3::new(j0 * al.x + j1 * twist_dd, w.z * spin, -w.y * spin);
        out[o] += x[(2, 3)];
        out[o + 1] += x[(2, 4)];
        out[o + 2] += x[(1, 3)];
        out[o + 3] += x[(1, 4)];
        out[o + 4] += x[(0, 2)];
        out[o + 5] += j1 * al.x + j2 * twist_dd;
        let f = rot * f_b;
        let mut sec = Wrench {
            f,
            m: root.r.cross(&f) + rot * (moment_b + n_b),
        };
        // The transverse rotary inertia rides on the root frame's rotation: it loads the joints
        // and everything inboard, not the boom's own elastic coordinates.
        sec.add_moment(&euler_moment(root, &bd.frame_j_kgm2));
        let (m3, ay, ax, tip) = self.boom_tip(root, b, q, qd, qdd);
        (
            m3,
            BoomPass {
                e: [
                    rot.column(0).into_owned(),
                    rot.column(1).into_owned(),
                    rot.column(2).into_owned(),
                ],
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
