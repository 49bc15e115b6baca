//! The equations of motion: the mass matrix, the velocity-product forces, the generalised force
//! and accelerations, and the Hamiltonian.

use nalgebra::Matrix3;
#[cfg(test)]
use nalgebra::Vector3;

use crate::SimError;

#[cfg(test)]
use super::coords::N_SECTIONS;
use super::coords::{Mat3Q, MatQ, VecQ};
use super::frames::{Fr, Kin};
use super::model::Srms;

/// The mass matrix `T_w^T R J R^T T_w` of the rotary inertia `j` (diagonal, in the frame's axes)
/// carried by the attitude of frame `f`.
fn rotary_mass(f: &Fr<Mat3Q>, j: &Matrix3<f64>) -> MatQ {
    let ji = f.rot * j * f.rot.transpose();
    f.tw.tr_mul(&(ji * f.tw))
}

impl Srms {
    /// The mass matrix `M(q)` (symmetric positive definite).
    pub fn mass_matrix(&self, q: &VecQ) -> MatQ {
        let mut kin = Self::kin_empty::<Mat3Q>();
        self.propagate(q, q, &mut kin, true);
        self.mass_from_kin(&kin)
    }

    fn mass_from_kin(&self, kin: &Kin<Mat3Q>) -> MatQ {
        let mut m = MatQ::zeros();
        for (bi, b) in kin.bodies.iter().enumerate() {
            m += b.tv.tr_mul(&b.tv) * self.body_mass[bi] + rotary_mass(b, &self.body_j[bi]);
        }
        for b in 0..2 {
            m += self.boom_mass(kin, b);
        }
        m
    }

    /// Boom `b`'s share of the mass matrix: its sections' translational and torsional inertia
    /// and the transverse rotary inertia its frame carries.
    fn boom_mass(&self, kin: &Kin<Mat3Q>, b: usize) -> MatQ {
        let bd = &self.booms[b];
        let mut m = rotary_mass(&kin.boom_frames[b], &bd.frame_j_kgm2);
        for (i, s) in kin.sections[b].iter().enumerate() {
            let g = s.n.transpose() * s.tw;
            m += s.tv.tr_mul(&s.tv) * bd.m[i] + g.tr_mul(&g) * bd.j[i];
        }
        m
    }

    /// The velocity-product forces `c(q, q')` (`= -f_non`) of `M q'' + c + D q' + K q = B tau`,
    /// given the Jacobian kinematics at `q`.
    #[cfg(test)]
    fn bias_from_kin(&self, kin: &Kin<Mat3Q>, q: &VecQ, qd: &VecQ) -> VecQ {
        let vmax = qd.amax();
        let mut c = VecQ::zeros();
        if vmax == 0.0 || !vmax.is_finite() {
            return c;
        }
        let delta = 1e-5 / vmax;
        let mut kp = Self::kin_empty::<Vector3<f64>>();
        let mut km = Self::kin_empty::<Vector3<f64>>();
        self.propagate(&(q + qd * delta), qd, &mut kp, true);
        self.propagate(&(q - qd * delta), qd, &mut km, true);
        let inv = 0.5 / delta;
        // Euler's moment `I al + w x I w` of the rotary inertia `j` carried by frame `f`.
        let euler_moment = |f: &Fr<Mat3Q>, j: &Matrix3<f64>, al: &Vector3<f64>| {
            let w = f.tw * qd;
            let ji = f.rot * j * f.rot.transpose();
            ji * al + w.cross(&(ji * w))
        };
        for bi in 0..5 {
            let b = &kin.bodies[bi];
            let a = (kp.bodies[bi].tv - km.bodies[bi].tv) * inv;
            let al = (kp.bodies[bi].tw - km.bodies[bi].tw) * inv;
            let f = a * self.body_mass[bi];
            let n = euler_moment(b, &self.body_j[bi], &al);
            c += b.tv.tr_mul(&f) + b.tw.tr_mul(&n);
        }
        for bb in 0..2 {
            let f = &kin.boom_frames[bb];
            let al = (kp.boom_frames[bb].tw - km.boom_frames[bb].tw) * inv;
            let n = euler_moment(f, &self.booms[bb].frame_j_kgm2, &al);
            c += f.tw.tr_mul(&n);
        }
        for bb in 0..2 {
            let bd = &self.booms[bb];
            for i in 0..N_SECTIONS {
                let s = &kin.sections[bb][i];
                let a = (kp.sections[bb][i].tv - km.sections[bb][i].tv) * inv;
                let al = (kp.sections[bb][i].tw - km.sections[bb][i].tw) * inv;
                let w = s.tw * qd;
                let f = a * bd.m[i];
                let n = (s.n * s.n.dot(&al) + w.cross(&s.n) * s.n.dot(&w)) * bd.j[i];
                c += s.tv.tr_mul(&f) + s.tw.tr_mul(&n);
            }
        }
        c
    }

    /// The velocity-product forces `c(q, q')` (`= -f_non` of (1)): [`Srms::inverse_dynamics`]
    /// at `q'' = 0` (analytic).
    pub fn bias_forces(&self, q: &VecQ, qd: &VecQ) -> VecQ {
        self.inverse_dynamics(q, qd, &VecQ::zeros())
    }

    /// The velocity-product forces by central differences of the bodies' Jacobian velocities
    /// along `q'` (the original formulation): the reference the analytic pass is tested against.
    #[cfg(test)]
    fn bias_forces_fd(&self, q: &VecQ, qd: &VecQ) -> VecQ {
        let mut kin = Self::kin_empty::<Mat3Q>();
        self.propagate(q, q, &mut kin, true);
        self.bias_from_kin(&kin, q, qd)
    }

    /// `M(q)` and the generalised force `B tau - c - D q' - K q` at `(q, q')`.
    pub fn dynamics(&self, q: &VecQ, qd: &VecQ, tau: &[f64; 6]) -> (MatQ, VecQ) {
        let m = self.mass_matrix(q);
        let mut f = -self.bias_forces(q, qd) - self.d * qd - self.k * q;
        for i in 0..6 {
            f[i] += tau[i];
        }
        (m, f)
    }

    /// The accelerations `q''` at `(q, q', tau)`.
    pub fn acceleration(&self, q: &VecQ, qd: &VecQ, tau: &[f64; 6]) -> Result<VecQ, SimError> {
        let (m, f) = self.dynamics(q, qd, tau);
        m.cholesky()
            .map(|c| c.solve(&f))
            .ok_or(SimError::MassMatrixNotPositiveDefinite)
    }

    /// The Hamiltonian `H0 = 1/2 q'^T M q' + 1/2 q_e^T K_ee q_e` of (2).
    pub fn hamiltonian(&self, q: &VecQ, qd: &VecQ) -> f64 {
        0.5 * (qd.dot(&(self.mass_matrix(q) * qd)) + q.dot(&(self.k * q)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::srms::coords::{BOOM_OFFSET, COORD_NAMES, NQ};
    use crate::srms::params::SrmsParams;
    use crate::srms::test_support::{model, random_q};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn mass_matrix_symmetric_positive_definite() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20 {
            let q = random_q(&mut rng);
            let mm = m.mass_matrix(&q);
            let asym = (mm - mm.transpose()).amax() / mm.amax();
            assert!(asym < 1e-12, "asymmetry {asym}");
            let eig = mm.symmetric_eigenvalues();
            assert!(eig.min() > 0.0, "min eigenvalue {}", eig.min());
        }
    }

    /// Table I's inertia of everything outboard of a joint about that joint's axis with the arm
    /// straight at home (each link a rod along x from `x0` to `x0 + l`, its J about its own
    /// inboard joint moved by the parallel-axis terms), from link `first` (0-based) on.
    fn table_i_inertia_about_joint_kgm2(m: &Srms, first: usize, about: Axis) -> f64 {
        let p = &m.params;
        let of = |pitch: f64, yaw: f64| match about {
            Axis::Pitch => pitch,
            Axis::Yaw => yaw,
        };
        let mut x0 = 0.0;
        let mut total = 0.0;
        for l in &p.links[first..] {
            total += of(l.j_pitch_kgm2, l.j_yaw_kgm2)
                + l.mass_kg * x0 * x0
                + l.mass_kg * x0 * l.length_m;
            x0 += l.length_m;
        }
        let pl = &p.payload;
        total
            + of(pl.j_pitch_kgm2, pl.j_yaw_kgm2)
            + pl.mass_kg * x0 * x0
            + 2.0 * pl.mass_kg * pl.cm_offset_m * x0
    }

    #[derive(Clone, Copy, Debug)]
    enum Axis {
        Pitch,
        Yaw,
    }

    fn assert_rel(got: f64, expect: f64, tol: f64, what: &str) {
        assert!(
            (got / expect - 1.0).abs() < tol,
            "{what}: {got} vs {expect} ({:e})",
            got / expect - 1.0
        );
    }

    /// The base is fixed, so no pure translation; but a joint's rotation at home has the inertia
    /// of everything outboard about its axis, Table I's J_pitch or J_yaw (booms included) plus
    /// the parallel-axis terms.
    #[test]
    fn rigid_body_mass_totals() {
        let m = model();
        let mm = m.mass_matrix(&VecQ::zeros());
        // (joint, first link it moves, axis)
        for (joint, first, about) in [
            (0, 0, Axis::Yaw),
            (1, 1, Axis::Pitch),
            (2, 2, Axis::Pitch),
            (3, 3, Axis::Pitch),
        ] {
            let expect = table_i_inertia_about_joint_kgm2(&m, first, about);
            assert_rel(
                mm[(joint, joint)],
                expect,
                1e-12,
                &format!("M[{joint},{joint}]"),
            );
        }
    }

    /// A boom in pure rigid rotation (elastic coordinates zero) has Table I's inertia: about the
    /// pitch axis through its own joint `1/2 J_pitch omega^2` in any pose, about the yaw axis
    /// through joint 1 at home `J_yaw` plus the parallel-axis terms, and about an axis parallel
    /// to its own `J_roll` plus `m d^2`. Its sections' masses
    /// hold `m l^2 / 3` of it, its frame the rest (`J_roll / 2` for Table I's booms).
    fn assert_boom_rigid_rotation_has_table_i_inertia(m: &Srms) {
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        let omega_rad_s = 0.3;
        for _ in 0..5 {
            let mut q = VecQ::zeros();
            for i in 0..6 {
                q[i] = rng.random_range(-1.5..1.5);
            }
            let mut kin = Srms::kin_empty::<Mat3Q>();
            m.propagate(&q, &q, &mut kin, true);
            for b in 0..2 {
                let link = &m.params.links[b + 1];
                let mut qd = VecQ::zeros();
                qd[b + 1] = omega_rad_s;
                let ke_j = 0.5 * qd.dot(&(m.boom_mass(&kin, b) * qd));
                let expect_j = 0.5 * link.j_pitch_kgm2 * omega_rad_s * omega_rad_s;
                assert_rel(ke_j, expect_j, 1e-12, &format!("boom {} pitch", b + 2));
            }
        }
        let mut kin = Srms::kin_empty::<Mat3Q>();
        m.propagate(&VecQ::zeros(), &VecQ::zeros(), &mut kin, true);
        let mut x0_m = m.params.links[0].length_m;
        for b in 0..2 {
            let link = &m.params.links[b + 1];
            let yaw = m.boom_mass(&kin, b)[(0, 0)];
            let expect =
                link.j_yaw_kgm2 + link.mass_kg * x0_m * x0_m + link.mass_kg * x0_m * link.length_m;
            assert_rel(yaw, expect, 1e-12, &format!("boom {} yaw", b + 2));
            x0_m += link.length_m;
        }
        // Shoulder pitched to vertical: joint 1 turns both booms about their own roll axes,
        // link 1's length off the axis.
        let mut q = VecQ::zeros();
        q[1] = -std::f64::consts::FRAC_PI_2;
        let mut kin = Srms::kin_empty::<Mat3Q>();
        m.propagate(&q, &q, &mut kin, true);
        let d_m = m.params.links[0].length_m;
        for b in 0..2 {
            let link = &m.params.links[b + 1];
            let roll = m.boom_mass(&kin, b)[(0, 0)];
            let expect = link.j_roll_kgm2 + link.mass_kg * d_m * d_m;
            assert_rel(roll, expect, 1e-12, &format!("boom {} roll", b + 2));
        }
    }

    #[test]
    fn boom_rigid_rotation_has_table_i_inertia() {
        assert_boom_rigid_rotation_has_table_i_inertia(&model());
        assert_boom_rigid_rotation_has_table_i_inertia(&model_with_heavy_boom_sections());
    }

    /// Engineering beam theory: the cross-section's transverse rotary inertia rides on the boom
    /// frame alone, so a boom's own bending coordinates see only its translational inertia,
    /// `sum m_i phi_j(x_i)^2 = m` for the normalised clamped-free shapes.
    #[test]
    fn boom_bending_carries_no_rotary_inertia() {
        let m = model();
        let mut kin = Srms::kin_empty::<Mat3Q>();
        m.propagate(&VecQ::zeros(), &VecQ::zeros(), &mut kin, true);
        for b in 0..2 {
            let mb = m.boom_mass(&kin, b);
            let o = BOOM_OFFSET + 6 * b;
            let mass_kg = m.params.links[b + 1].mass_kg;
            for c in o..o + 4 {
                assert_rel(mb[(c, c)], mass_kg, 1e-6, COORD_NAMES[c]);
            }
        }
    }

    /// A model whose booms' cross-sections carry large transverse rotary inertia (different
    /// about pitch and yaw), so that its terms dominate the consistency checks below.
    fn model_with_heavy_boom_sections() -> Srms {
        let mut p = SrmsParams::default();
        for (b, extra_kgm2) in [(1, [300.0, 120.0]), (2, [200.0, 450.0])] {
            p.links[b].j_pitch_kgm2 += extra_kgm2[0];
            p.links[b].j_yaw_kgm2 += extra_kgm2[1];
        }
        Srms::new(p).unwrap()
    }

    fn random_rates(rng: &mut ChaCha8Rng, max: f64) -> VecQ {
        let mut v = VecQ::zeros();
        for i in 0..NQ {
            v[i] = rng.random_range(-max..max);
        }
        v
    }

    /// The bias forces satisfy Lagrange's equations: c = M' q' - 1/2 d/dq (q'^T M q'),
    /// checked with finite differences of M.
    fn assert_bias_matches_lagrange(m: &Srms, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let q = random_q(&mut rng);
        let qd = random_rates(&mut rng, 0.5);
        let h = 1e-6;
        let mdot = (m.mass_matrix(&(q + qd * h)) - m.mass_matrix(&(q - qd * h))) / (2.0 * h);
        let mut grad = VecQ::zeros();
        for i in 0..NQ {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            grad[i] = (qd.dot(&(m.mass_matrix(&qp) * qd)) - qd.dot(&(m.mass_matrix(&qm) * qd)))
                / (2.0 * h);
        }
        let expect = mdot * qd - grad * 0.5;
        let c = m.bias_forces(&q, &qd);
        let err = (c - expect).amax();
        assert!(err < 1e-5 * expect.amax(), "err {err} vs {}", expect.amax());
    }

    /// The recursive inverse dynamics equals `M q'' + c` with `c` from central differences of
    /// the bodies' Jacobian velocities.
    fn assert_inverse_dynamics_matches_mass_and_bias(m: &Srms, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..10 {
            let q = random_q(&mut rng);
            let qd = random_rates(&mut rng, 0.5);
            let qdd = random_rates(&mut rng, 2.0);
            let mm = m.mass_matrix(&q);
            let bias = m.bias_forces_fd(&q, &qd);
            let expect = mm * qdd + bias;
            let got = m.inverse_dynamics(&q, &qd, &qdd);
            let err = (got - expect).amax();
            assert!(err < 1e-9 * expect.amax(), "err {err} vs {}", expect.amax());
            // Coordinate by coordinate too, against the size of the terms its row sums: the
            // booms' elastic forces are small beside the joints' torques.
            for i in 0..NQ {
                let scale =
                    (0..NQ).map(|j| (mm[(i, j)] * qdd[j]).abs()).sum::<f64>() + bias[i].abs();
                assert!(
                    (got[i] - expect[i]).abs() < 1e-7 * scale,
                    "{}: {} vs {} (terms {scale})",
                    COORD_NAMES[i],
                    got[i],
                    expect[i]
                );
            }
        }
    }

    #[test]
    fn bias_forces_match_lagrange() {
        assert_bias_matches_lagrange(&model(), 3);
    }

    #[test]
    fn inverse_dynamics_matches_mass_matrix_and_bias() {
        assert_inverse_dynamics_matches_mass_and_bias(&model(), 23);
    }

    /// The booms' transverse rotary inertia enters the mass matrix, the velocity-product forces
    /// and the recursive inverse dynamics alike: checked where it is large.
    #[test]
    fn boom_rotary_inertia_consistent_in_mass_bias_and_inverse_dynamics() {
        let m = model_with_heavy_boom_sections();
        assert_bias_matches_lagrange(&m, 5);
        assert_inverse_dynamics_matches_mass_and_bias(&m, 29);
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        for _ in 0..5 {
            let mm = m.mass_matrix(&random_q(&mut rng));
            assert!((mm - mm.transpose()).amax() < 1e-12 * mm.amax());
            assert!(mm.symmetric_eigenvalues().min() > 0.0);
        }
    }
}
