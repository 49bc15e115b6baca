//! The mu-tip law's trajectory-dependent parts checked along the whole Table II manoeuvre:
//! the feedforward against the rigid plant's inverse dynamics, the feedback at exact tracking, and
//! the rigid Jacobian the feedback uses against finite differences of the rigid forward
//! kinematics in the controller's own coordinates (position, 3-2-1 Euler angles).

// Index loops over fixed-size coordinates read closer to the equations.
#![allow(clippy::needless_range_loop)]

use rtcd_control::mutip::{measure, MuTip, MuTipConfig};
use rtcd_sim::srms::{Srms, SrmsParams, VecQ};

/// Joint state of the desired motion (37) at `t`, accelerations by central difference.
fn desired_state(c: &MuTip, t: f64) -> (VecQ, VecQ, VecQ) {
    let h = 1e-4;
    let (th, thd) = c.desired_joints(t);
    let (_, thd_p) = c.desired_joints(t + h);
    let (_, thd_m) = c.desired_joints(t - h);
    let mut q = VecQ::zeros();
    let mut qd = VecQ::zeros();
    let mut qdd = VecQ::zeros();
    for i in 0..6 {
        q[i] = th[i];
        qd[i] = thd[i];
        qdd[i] = (thd_p[i] - thd_m[i]) / (2.0 * h);
    }
    (q, qd, qdd)
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// With the arm rigid (q_e = 0) on the desired joint motion, the feedforward
/// `J_hat^T [M_t v_d' + v_d^x M_t v_t]` is the payload's share of the rigid inverse dynamics:
/// it differs from the whole `M(q) q'' + c` only by the links' inertia, 0.33-0.35 % of it with
/// the 15 t payload (links 411 kg), at every second of the manoeuvre.
#[test]
fn feedforward_is_the_rigid_inverse_dynamics_less_the_links() {
    let plant = Srms::new(SrmsParams::default()).unwrap();
    let ff = MuTip::new(MuTipConfig::ff23()).unwrap();
    for k in 1..20 {
        let t = k as f64;
        let (q, qd, qdd) = desired_state(&ff, t);
        let tau = ff.torque(t, &measure(&plant, &q, &qd));
        let id = plant.inverse_dynamics(&q, &qd, &qdd);
        let d: Vec<f64> = (0..6).map(|i| tau[i] - id[i]).collect();
        let rel = norm(&d) / norm(&id.as_slice()[..6]);
        assert!(rel < 4e-3, "t = {t}: |ff - id| / |id| = {rel:.3e}");
        assert!(
            norm(&id.as_slice()[..6]) > 1e4,
            "t = {t}: the manoeuvre needs tens of kN m"
        );
    }
}

/// Exact tracking (rigid arm on the desired motion): rho = rho_d = F(theta), rho' = rho_d', so
/// the mu-tip errors (35)-(36) and the feedback vanish, also with the full Jacobian.
#[test]
fn feedback_vanishes_at_exact_tracking() {
    let plant = Srms::new(SrmsParams::default()).unwrap();
    for cfg in [
        MuTipConfig::default(),
        MuTipConfig {
            jacobian: rtcd_control::mutip::JacobianMode::Full,
            ..MuTipConfig::default()
        },
    ] {
        let fb = MuTip::new(cfg).unwrap();
        let ff = MuTip::new(MuTipConfig {
            feedback: false,
            ..cfg
        })
        .unwrap();
        for k in 0..=40 {
            let t = 0.5 * k as f64;
            let (q, qd, _) = desired_state(&fb, t);
            let m = measure(&plant, &q, &qd);
            let (a, b) = (fb.torque(t, &m), ff.torque(t, &m));
            let d: Vec<f64> = (0..6).map(|i| a[i] - b[i]).collect();
            assert!(norm(&d) < 1e-6, "t = {t}: feedback {d:?}");
        }
    }
}

/// `J_theta(theta, 0)` against central differences of `F(theta)` (position and 3-2-1 Euler
/// angles, what (35)-(36) subtract) along the manoeuvre, and `J_hat_theta = P_t J_theta`.
#[test]
fn rigid_jacobian_matches_forward_kinematics_along_the_manoeuvre() {
    let plant = Srms::new(SrmsParams::default()).unwrap();
    let c = MuTip::new(MuTipConfig::default()).unwrap();
    for k in 1..=10 {
        let t = 2.0 * k as f64;
        let (th, _) = c.desired_joints(t);
        let (pose, j, jh) = plant.rigid_kinematics(&th);
        for col in 0..6 {
            let h = 1e-6;
            let mut tp = th;
            let mut tm = th;
            tp[col] += h;
            tm[col] -= h;
            let (pp, _, _) = plant.rigid_kinematics(&tp);
            let (pm, _, _) = plant.rigid_kinematics(&tm);
            for r in 0..6 {
                let fd = (pp[r] - pm[r]) / (2.0 * h);
                assert!(
                    (fd - j[(r, col)]).abs() < 1e-6 * (1.0 + j[(r, col)].abs()),
                    "t = {t}: J[{r},{col}] = {} vs {fd}",
                    j[(r, col)]
                );
            }
        }
        let pj = rtcd_sim::srms::p_t(&pose) * j;
        assert!((pj - jh).amax() < 1e-9 * jh.amax(), "t = {t}");
    }
}
