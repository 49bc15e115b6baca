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
    use crate::srms::coords::NQ;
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

    #[test]
    fn rigid_body_mass_totals() {
        // Kinetic energy of a pure translation is impossible (base fixed), but the rotation about
        // joint 1 at home has inertia sum of the bodies' second moments about the z axis: Table
        // I's J_yaw of every link, booms included, plus the parallel-axis terms.
        let m = model();
        let q = VecQ::zeros();
        let mm = m.mass_matrix(&q);
        let p = &m.params;
        let mut x0 = 0.0;
        let mut expect = 0.0;
        for l in p.links.iter() {
            expect += l.j_yaw_kgm2 + l.mass_kg * x0 * x0 + l.mass_kg * x0 * l.length_m;
            x0 += l.length_m;
        }
        let pl = &p.payload;
        expect += pl.j_yaw_kgm2 + pl.mass_kg * x0 * x0 + 2.0 * pl.mass_kg * pl.cm_offset_m * x0;
        assert!(
            (mm[(0, 0)] / expect - 1.0).abs() < 1e-10,
            "{} vs {}",
            mm[(0, 0)],
            expect
        );
    }

    /// The bias forces satisfy Lagrange's equations: c = M' q' - 1/2 d/dq (q'^T M q'),
    /// checked with finite differences of M.
    #[test]
    fn bias_forces_match_lagrange() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let q = random_q(&mut rng);
        let mut qd = VecQ::zeros();
        for i in 0..NQ {
            qd[i] = rng.random_range(-0.5..0.5);
        }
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

    #[test]
    fn inverse_dynamics_matches_mass_matrix_and_bias() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        for _ in 0..10 {
            let q = random_q(&mut rng);
            let mut qd = VecQ::zeros();
            let mut qdd = VecQ::zeros();
            for i in 0..NQ {
                qd[i] = rng.random_range(-0.5..0.5);
                qdd[i] = rng.random_range(-2.0..2.0);
            }
            let expect = m.mass_matrix(&q) * qdd + m.bias_forces_fd(&q, &qd);
            let got = m.inverse_dynamics(&q, &qd, &qdd);
            let err = (got - expect).amax();
            assert!(err < 1e-9 * expect.amax(), "err {err} vs {}", expect.amax());
        }
    }
}
