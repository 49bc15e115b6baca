//! End-effector kinematics: pose, rates, Cartesian and body-frame Jacobians, the rigid arm's
//! kinematics, and the end-effector's motion along a trajectory.

use nalgebra::{Matrix3, SMatrix, Vector3};

use super::coords::{rigid_q, Mat3Q, Mat6, Mat6Q, Pose, VecQ, NQ, N_JOINTS};
use super::frames::Tangent;
use super::model::Srms;
use super::motion::Mot;
use super::rotation::{euler321, euler_rate_inverse, rotate_about};

impl Srms {
    /// End-effector position (m) and 3-2-1 Euler angles (rad) at `q`.
    pub fn ee_pose(&self, q: &VecQ) -> Pose {
        let ee = self.ee_frame::<Vector3<f64>>(q, q);
        pose_of(&ee.rot, &ee.r)
    }

    /// End-effector pose, its Cartesian Jacobian `rho' = J q'` (6 x 18: `[J_theta, J_e]` of (3)),
    /// and the end-effector rotation matrix (body to inertial).
    pub fn ee_jacobian(&self, q: &VecQ) -> (Pose, Mat6Q, Matrix3<f64>) {
        let kin_ee = self.ee_frame::<Mat3Q>(q, q);
        let pose = pose_of(&kin_ee.rot, &kin_ee.r);
        let einv = euler_rate_inverse(&kin_ee.rot);
        let mut j = Mat6Q::zeros();
        j.fixed_view_mut::<3, NQ>(0, 0).copy_from(&kin_ee.tv);
        j.fixed_view_mut::<3, NQ>(3, 0)
            .copy_from(&(einv * kin_ee.tw));
        (pose, j, kin_ee.rot)
    }

    /// End-effector pose and rates `(rho, rho')` at `(q, q')`.
    pub fn ee_state(&self, q: &VecQ, qd: &VecQ) -> (Pose, Pose) {
        let ee = self.ee_frame::<Vector3<f64>>(q, qd);
        let pose = pose_of(&ee.rot, &ee.r);
        let psid = euler_rate_inverse(&ee.rot) * ee.tw;
        let v = ee.tv;
        (pose, [v.x, v.y, v.z, psid.x, psid.y, psid.z])
    }

    /// End-effector pose, Cartesian Jacobian (as [`Srms::ee_jacobian`]) and body-frame Jacobian
    /// (as [`Srms::ee_body_jacobian`]) from one pass.
    pub fn ee_jacobians(&self, q: &VecQ) -> (Pose, Mat6Q, Mat6Q) {
        let (rot, r, j, jb) = self.ee_jacobian_pair::<NQ>(q);
        (pose_of(&rot, &r), j, jb)
    }

    /// The joints' columns of [`Srms::ee_jacobians`]' two Jacobians (Cartesian, body-frame) at the
    /// deflected configuration `q`, from one pass that carries those columns only (no pose: a
    /// law has the measured one).
    pub fn ee_joint_jacobians(&self, q: &VecQ) -> (Mat6, Mat6) {
        let (_, _, j, jb) = self.ee_jacobian_pair::<N_JOINTS>(q);
        (j, jb)
    }

    /// The end-effector's rotation and position and the first `C` columns of the Cartesian and
    /// body-frame Jacobians.
    fn ee_jacobian_pair<const C: usize>(
        &self,
        q: &VecQ,
    ) -> (
        Matrix3<f64>,
        Vector3<f64>,
        SMatrix<f64, 6, C>,
        SMatrix<f64, 6, C>,
    )
    where
        SMatrix<f64, 3, C>: Tangent,
    {
        let kin_ee = self.ee_frame::<SMatrix<f64, 3, C>>(q, q);
        let einv = euler_rate_inverse(&kin_ee.rot);
        let rt = kin_ee.rot.transpose();
        let mut j = SMatrix::<f64, 6, C>::zeros();
        j.fixed_view_mut::<3, C>(0, 0).copy_from(&kin_ee.tv);
        j.fixed_view_mut::<3, C>(3, 0)
            .copy_from(&(einv * kin_ee.tw));
        let mut jb = SMatrix::<f64, 6, C>::zeros();
        jb.fixed_view_mut::<3, C>(0, 0).copy_from(&(rt * kin_ee.tv));
        jb.fixed_view_mut::<3, C>(3, 0).copy_from(&(rt * kin_ee.tw));
        (kin_ee.rot, kin_ee.r, j, jb)
    }

    /// The end-effector's body-frame velocity Jacobian `[C Jv; C Jw]` (6 x 18, `C = R^T`):
    /// `v_t = J_hat q'` of (4).
    pub fn ee_body_jacobian(&self, q: &VecQ) -> (Pose, Mat6Q) {
        let kin_ee = self.ee_frame::<Mat3Q>(q, q);
        let pose = pose_of(&kin_ee.rot, &kin_ee.r);
        let rt = kin_ee.rot.transpose();
        let mut j = Mat6Q::zeros();
        j.fixed_view_mut::<3, NQ>(0, 0).copy_from(&(rt * kin_ee.tv));
        j.fixed_view_mut::<3, NQ>(3, 0).copy_from(&(rt * kin_ee.tw));
        (pose, j)
    }

    /// Rigid kinematics (`q_e = 0`): end-effector pose `F(theta)`, Cartesian Jacobian
    /// `J_theta(theta, 0)` (6 x 6) and body-frame Jacobian `J_hat_theta(theta, 0)`.
    pub fn rigid_kinematics(&self, theta: &[f64; 6]) -> (Pose, Mat6, Mat6) {
        // The rigid chain's joint axes and points: column j is [a_j x (r_ee - p_j); a_j].
        let ls = &self.params.links;
        let b = &self.booms;
        let mut axes = [Vector3::zeros(); 6];
        let mut points = [Vector3::zeros(); 6];
        let mut rot = Matrix3::identity();
        let mut r = Vector3::zeros();
        // (local axis, offset along x before the joint)
        let chain = [
            (2, 0.0),
            (1, ls[0].length_m),
            (1, b[0].length_m),
            (1, b[1].length_m),
            (2, ls[3].length_m),
            (0, ls[4].length_m),
        ];
        for (j, &(axis, off)) in chain.iter().enumerate() {
            r += rot.column(0) * off;
            axes[j] = rot.column(axis).into_owned();
            points[j] = r;
            rot = rotate_about(&rot, axis, theta[j]);
        }
        r += rot.column(0) * ls[5].length_m;
        let pose = pose_of(&rot, &r);
        let einv = euler_rate_inverse(&rot);
        let mut j = Mat6::zeros();
        let mut jh = Mat6::zeros();
        for c in 0..6 {
            let jv = axes[c].cross(&(r - points[c]));
            let jw = einv * axes[c];
            let bv = rot.tr_mul(&jv);
            let bw = rot.tr_mul(&axes[c]);
            for i in 0..3 {
                j[(i, c)] = jv[i];
                j[(i + 3, c)] = jw[i];
                jh[(i, c)] = bv[i];
                jh[(i + 3, c)] = bw[i];
            }
        }
        (pose, j, jh)
    }

    /// The end-effector frame's motion along `(q, q', q'')`: rotation, origin, angular velocity
    /// and acceleration, origin velocity and acceleration (inertial components).
    pub fn ee_motion(&self, q: &VecQ, qd: &VecQ, qdd: &VecQ) -> EeMotion {
        self.ee_motion_of(q, qd, qdd, false)
    }

    /// [`Srms::ee_motion`] of the rigid arm (`q_e = 0`) along the joints' motion: the same
    /// figures to the bit, without the booms' tip steps (each a rotation by zero there).
    pub fn rigid_ee_motion(
        &self,
        theta_rad: &[f64; 6],
        theta_dot_rad_s: &[f64; 6],
        theta_ddot_rad_s2: &[f64; 6],
    ) -> EeMotion {
        self.ee_motion_of(
            &rigid_q(theta_rad),
            &rigid_q(theta_dot_rad_s),
            &rigid_q(theta_ddot_rad_s2),
            true,
        )
    }

    #[inline(always)]
    fn ee_motion_of(&self, q: &VecQ, qd: &VecQ, qdd: &VecQ, rigid: bool) -> EeMotion {
        let ls = &self.params.links;
        let tip = |root: &Mot, b: usize| {
            if rigid {
                root.offset_x(self.booms[b].length_m)
            } else {
                self.boom_tip(root, b, q, qd, qdd).0
            }
        };
        let (f1, _) = Mot::base().revolute(2, q[0], qd[0], qdd[0]);
        let (f2, _) = f1.offset_x(ls[0].length_m).revolute(1, q[1], qd[1], qdd[1]);
        let t2 = tip(&f2, 0);
        let (f3, _) = t2.revolute(1, q[2], qd[2], qdd[2]);
        let t3 = tip(&f3, 1);
        let (f4, _) = t3.revolute(1, q[3], qd[3], qdd[3]);
        let (f5, _) = f4.offset_x(ls[3].length_m).revolute(2, q[4], qd[4], qdd[4]);
        let (f6, _) = f5.offset_x(ls[4].length_m).revolute(0, q[5], qd[5], qdd[5]);
        let ee = f6.offset_x(ls[5].length_m);
        EeMotion {
            rot: ee.rot,
            r: ee.r,
            w: ee.w,
            v: ee.v,
            al: ee.al,
            a: ee.a,
        }
    }
}

/// The end-effector frame's motion (see [`Srms::ee_motion`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EeMotion {
    /// Rotation, body to inertial.
    pub rot: Matrix3<f64>,
    /// Origin (m).
    pub r: Vector3<f64>,
    /// Angular velocity (rad/s).
    pub w: Vector3<f64>,
    /// Origin velocity (m/s).
    pub v: Vector3<f64>,
    /// Angular acceleration (rad/s^2).
    pub al: Vector3<f64>,
    /// Origin acceleration (m/s^2).
    pub a: Vector3<f64>,
}

fn pose_of(rot: &Matrix3<f64>, r: &Vector3<f64>) -> Pose {
    let e = euler321(rot);
    [r.x, r.y, r.z, e[0], e[1], e[2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::srms::test_support::{model, random_q};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn rigid_motion_is_the_full_chains_with_the_booms_straight_to_the_bit() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        for _ in 0..5 {
            let mut th = [0.0; 6];
            let mut thd = [0.0; 6];
            let mut thdd = [0.0; 6];
            for i in 0..6 {
                th[i] = rng.random_range(-1.5..1.5);
                thd[i] = rng.random_range(-0.5..0.5);
                thdd[i] = rng.random_range(-2.0..2.0);
            }
            let full = m.ee_motion(&rigid_q(&th), &rigid_q(&thd), &rigid_q(&thdd));
            assert_eq!(m.rigid_ee_motion(&th, &thd, &thdd), full);
        }
    }

    #[test]
    fn joint_jacobians_are_the_full_ones_joint_columns() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for _ in 0..5 {
            let q = random_q(&mut rng);
            assert!(q.rows(6, NQ - 6).amax() > 0.0, "a deflected configuration");
            let (_, jc, jb) = m.ee_jacobians(&q);
            let (jc_j, jb_j) = m.ee_joint_jacobians(&q);
            let dc = (jc.fixed_columns::<6>(0) - jc_j).amax();
            let db = (jb.fixed_columns::<6>(0) - jb_j).amax();
            assert!(
                dc <= 1e-12 * jc.amax() && db <= 1e-12 * jb.amax(),
                "{dc:e} {db:e}"
            );
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..5 {
            let q = random_q(&mut rng);
            let (_, j, _) = m.ee_jacobian(&q);
            for c in 0..NQ {
                let h = 1e-6;
                let mut qp = q;
                let mut qm = q;
                qp[c] += h;
                qm[c] -= h;
                let (pp, pm) = (m.ee_pose(&qp), m.ee_pose(&qm));
                for r in 0..6 {
                    let fd = (pp[r] - pm[r]) / (2.0 * h);
                    assert!(
                        (fd - j[(r, c)]).abs() < 1e-6 * (1.0 + j[(r, c)].abs()),
                        "J[{r},{c}] = {} vs fd {fd}",
                        j[(r, c)]
                    );
                }
            }
            // ee_state rates agree with J q'.
            let mut qd = VecQ::zeros();
            for i in 0..NQ {
                qd[i] = rng.random_range(-0.1..0.1);
            }
            let (_, rd) = m.ee_state(&q, &qd);
            let jq = j * qd;
            for r in 0..6 {
                assert!((rd[r] - jq[r]).abs() < 1e-10 * (1.0 + jq[r].abs()));
            }
        }
    }

    #[test]
    fn rigid_kinematics_matches_full_model_at_zero_elastic() {
        let m = model();
        let th = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        let (p, j, _) = m.rigid_kinematics(&th);
        let (pf, jf, _) = m.ee_jacobian(&rigid_q(&th));
        for r in 0..6 {
            assert!((p[r] - pf[r]).abs() < 1e-12);
            for c in 0..6 {
                assert!((j[(r, c)] - jf[(r, c)]).abs() < 1e-12);
            }
        }
        // Home pose: straight along x, length 16.2 m.
        let (p0, j0, _) = m.rigid_kinematics(&[0.0; 6]);
        assert!((p0[0] - 16.2).abs() < 1e-12 && p0[1].abs() < 1e-12 && p0[2].abs() < 1e-12);
        assert!(
            j0.determinant().abs() < 1e-9,
            "rigid Jacobian singular at home"
        );
    }

    #[test]
    fn rigid_body_jacobian_and_ee_motion_match_the_general_paths() {
        let m = model();
        let th = [0.3, -0.2, 0.5, 0.1, -0.4, 0.7];
        let (_, _, jh) = m.rigid_kinematics(&th);
        let (_, jb) = m.ee_body_jacobian(&rigid_q(&th));
        for r in 0..6 {
            for c in 0..6 {
                assert!((jh[(r, c)] - jb[(r, c)]).abs() < 1e-12);
            }
        }
        // ee_motion: velocities agree with ee_state, accelerations with a central difference of
        // the velocities along q(t) = q + t q' + t^2/2 q''.
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let q = random_q(&mut rng);
        let mut qd = VecQ::zeros();
        let mut qdd = VecQ::zeros();
        for i in 0..NQ {
            qd[i] = rng.random_range(-0.5..0.5);
            qdd[i] = rng.random_range(-2.0..2.0);
        }
        let em = m.ee_motion(&q, &qd, &qdd);
        let ee = m.ee_frame::<Vector3<f64>>(&q, &qd);
        assert!((em.v - ee.tv).amax() < 1e-12 && (em.w - ee.tw).amax() < 1e-12);
        assert!((em.r - ee.r).amax() < 1e-12 && (em.rot - ee.rot).amax() < 1e-12);
        let dt = 1e-5;
        let at = |t: f64| {
            let e =
                m.ee_frame::<Vector3<f64>>(&(q + qd * t + qdd * (0.5 * t * t)), &(qd + qdd * t));
            (e.tv, e.tw)
        };
        let (vp, wp) = at(dt);
        let (vm, wm) = at(-dt);
        let a_fd = (vp - vm) / (2.0 * dt);
        let al_fd = (wp - wm) / (2.0 * dt);
        assert!(
            (em.a - a_fd).amax() < 1e-6 * (1.0 + a_fd.amax()),
            "{} vs {}",
            em.a,
            a_fd
        );
        assert!(
            (em.al - al_fd).amax() < 1e-6 * (1.0 + al_fd.amax()),
            "{} vs {}",
            em.al,
            al_fd
        );
    }
}
