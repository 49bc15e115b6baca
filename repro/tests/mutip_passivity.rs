//! Why FB(2,3) diverged for beta_t = 0.1 and 0.01 on the exact model with the gains (34)
//! fixed at the terminal pose ([`GainPose::Terminal`]). Not the trajectory, the reference or the
//! simplifications (35)-(36): that loop with mu = 0.99 is unstable at rest, on the manoeuvre's own
//! diagonal theta_n <= 0.2 rad, with the exact Jacobian too. Lemma 1 (passivity of
//! tau_hat -> rho'_mu for mu < 1) holds for the approximate dynamics (13)-(14), where the payload
//! clamps the tip in every vibration mode; in the exact model the first boom mode (~23 rad/s)
//! moves the true tip by a fraction of the joint-induced motion that, weighed by gains built in
//! another pose's frame, exceeds (1 - mu) / mu = 1 %, and then the true-tip part of the rate
//! feedback pumps energy into it faster than the (1 - mu) joint part takes it out. With the gains
//! evaluated at the arm's own pose `F(theta)` ([`GainPose::Rigid`], the default) the same ratio
//! stays below 1 %, the loop holds and is passive there, and Table II's rows are reproduced.

// Index loops over fixed-size coordinates read closer to the equations.
#![allow(clippy::needless_range_loop)]

use rtcd_control::mutip::{measure, GainPose, JacobianMode, MuTip, MuTipConfig, Reference};
use rtcd_sim::srms::{MidpointWorkspace, Srms, SrmsParams, Vec6, VecQ};

struct Hold {
    /// Envelope growth rate of the elastic coordinates over [1, 3] s (1/s).
    growth: f64,
    /// `int_0^T tau_hat^T rho'_mu dt` with the exact Jacobians (J).
    supply: f64,
    /// Energy at t = 0 (J): the bound passivity puts on `-supply`.
    h0: f64,
}

/// Regulation at rest on `theta_n = th` (rho_d = F(theta), v_d = 0) from a 1e-5 perturbation of
/// every elastic coordinate, 3 s on the exact model.
fn hold(beta: f64, th: f64, mu: f64, jacobian: JacobianMode, gain_pose: GainPose) -> Hold {
    let cfg = MuTipConfig {
        mu,
        jacobian,
        gain_pose,
        ..MuTipConfig::fb23(beta)
    };
    let plant = Srms::new(SrmsParams::with_payload_scale(beta)).unwrap();
    let ctrl = MuTip::new(cfg).unwrap();
    let (f, _, _) = plant.rigid_kinematics(&[th; 6]);
    let r = Reference {
        rho_d: f,
        ..Default::default()
    };
    let mut q = VecQ::zeros();
    for i in 0..6 {
        q[i] = th;
    }
    for i in 6..18 {
        q[i] = 1e-5;
    }
    let mut qd = VecQ::zeros();
    let supply_rate = |q: &VecQ, qd: &VecQ| {
        let tau = ctrl.torque_to(&r, &measure(&plant, q, qd));
        let (_, j, _) = plant.ee_jacobian(q);
        let jt = j.fixed_columns::<6>(0).into_owned();
        let je = j.fixed_columns::<12>(6).into_owned();
        let rho_mu_dot = jt * qd.fixed_rows::<6>(0) + je * qd.fixed_rows::<12>(6) * mu;
        let tau_hat = jt
            .transpose()
            .lu()
            .solve(&Vec6::from_column_slice(&tau))
            .unwrap();
        tau_hat.dot(&rho_mu_dot)
    };
    let h0 = plant.hamiltonian(&q, &qd);
    let mut ws = MidpointWorkspace::default();
    let h: f64 = 5e-4;
    let per_s = (1.0 / h).round() as usize;
    let mut peaks = [0.0f64; 3];
    let mut supply = 0.0;
    for k in 0..3 * per_s {
        let (q0, v0) = (q, qd);
        plant
            .step_midpoint(&mut ws, k as f64 * h, h, &mut q, &mut qd, |_, q, qd| {
                ctrl.torque_to(&r, &measure(&plant, q, qd))
            })
            .unwrap();
        supply += 0.5 * (supply_rate(&q0, &v0) + supply_rate(&q, &qd)) * h;
        let p = &mut peaks[k / per_s];
        *p = p.max(q.rows(6, 12).amax());
    }
    Hold {
        growth: (peaks[2] / peaks[1]).ln(),
        supply,
        h0,
    }
}

/// beta_t = 0.1, theta_n = 0.2, terminal-pose gains: the linearised closed loop's largest real
/// part is +2.07 1/s (23 rad/s; `rtcd-lab reproduce damaren` prints the diagonal); the nonlinear
/// model grows at the same rate, with either Jacobian, and the energy it takes from the
/// controller exceeds any storage bound: Lemma 1 fails there.
#[test]
fn terminal_pose_gains_unstable_at_rest_for_light_payload() {
    for jac in [JacobianMode::Approx, JacobianMode::Full] {
        let r = hold(0.1, 0.2, 0.99, jac, GainPose::Terminal);
        assert!(
            r.growth > 1.7 && r.growth < 2.5,
            "{jac:?}: growth {} 1/s, linear analysis +2.07",
            r.growth
        );
        assert!(
            r.supply < -20.0 * r.h0,
            "{jac:?}: supply {} vs -H(0) = {}",
            r.supply,
            -r.h0
        );
    }
}

/// The terminal-gain loop is stable at the terminal pose (where Table III's eigenvalues are
/// checked), and passive there (supply >= -H(0)); and with mu = 0.95 ((1 - mu) / mu = 5 %) at
/// theta_n = 0.2. With the gains at the arm's own pose (the default) it is stable and passive at
/// theta_n = 0.2 with mu = 0.99, also with the full Jacobian.
#[test]
fn mu_tip_loop_stable_with_own_pose_gains_terminal_pose_or_smaller_mu() {
    for (th, mu, jac, pose) in [
        (0.4, 0.99, JacobianMode::Approx, GainPose::Terminal),
        (0.2, 0.95, JacobianMode::Approx, GainPose::Terminal),
        (0.2, 0.99, JacobianMode::Approx, GainPose::Rigid),
        (0.2, 0.99, JacobianMode::Full, GainPose::Rigid),
        (0.02, 0.99, JacobianMode::Approx, GainPose::Rigid),
    ] {
        let r = hold(0.1, th, mu, jac, pose);
        assert!(
            r.growth < -0.3,
            "theta {th} mu {mu} {pose:?}: growth {}",
            r.growth
        );
        assert!(
            r.supply > -r.h0,
            "theta {th} mu {mu} {pose:?}: supply {} vs -H(0) = {}",
            r.supply,
            -r.h0
        );
    }
}

/// The mechanism, mode by mode: for an open-loop elastic mode phi (mass-normalised) the rate
/// feedback adds `-(1/2) [(1 - mu) x^T K_d x + mu x^T K_d t]` to its real part, x = J_theta phi_theta
/// the tip motion the joints make, t = J phi the true tip motion. For the first boom mode the
/// ratio `-x^T K_d t / x^T K_d x` (how far the payload fails to clamp the tip) is 0.06 % at the
/// terminal pose with beta_t = 1, 0.4 % with beta_t = 0.1, and 1.5 % at theta_n = 0.2 with
/// beta_t = 0.1: above (1 - mu) / mu = 1.01 %, so that mode is destabilised. All with the
/// terminal-pose gains; with the gains at the pose itself the ratio there stays below 1 %.
#[test]
fn first_boom_mode_loses_its_clamping_for_light_payload() {
    let ratio_with = |beta: f64, th: f64, pose: GainPose| {
        let plant = Srms::new(SrmsParams::with_payload_scale(beta)).unwrap();
        let cfg = MuTipConfig {
            gain_pose: pose,
            ..MuTipConfig::fb23(beta)
        };
        let (_, kd) = MuTip::new(cfg).unwrap().gains_at(&[th; 6]);
        let mut q = VecQ::zeros();
        for i in 0..6 {
            q[i] = th;
        }
        let l = plant.mass_matrix(&q).cholesky().unwrap().l();
        let li = l.try_inverse().unwrap();
        let e = (li * plant.stiffness() * li.transpose()).symmetric_eigen();
        let mut idx: Vec<usize> = (0..18).collect();
        idx.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
        // The six rigid modes (zero stiffness) first, then the first elastic mode.
        let i = idx[6];
        let phi = li.transpose() * e.eigenvectors.column(i);
        let (_, j, _) = plant.ee_jacobian(&q);
        let x = j.fixed_columns::<6>(0) * phi.fixed_rows::<6>(0);
        let t = j * phi;
        (
            -x.dot(&(kd * t)) / x.dot(&(kd * x)),
            e.eigenvalues[i].sqrt(),
        )
    };
    let ratio = |beta, th| ratio_with(beta, th, GainPose::Terminal);
    let crit = (1.0 - 0.99) / 0.99;
    let (own, _) = ratio_with(0.1, 0.2, GainPose::Rigid);
    assert!(own < crit, "beta 0.1, theta 0.2, own-pose gains: {own}");
    let (r1, w1) = ratio(1.0, 0.4);
    let (r2, _) = ratio(0.1, 0.4);
    let (r3, w3) = ratio(0.1, 0.2);
    assert!(
        (w1 - 16.95).abs() < 0.2,
        "first mode {w1} rad/s (Table III 16.95)"
    );
    assert!(r1 > 0.0 && r1 < 0.1 * crit, "beta 1, theta 0.4: {r1}");
    assert!(r2 > 0.0 && r2 < crit, "beta 0.1, theta 0.4: {r2}");
    assert!(r3 > 1.2 * crit, "beta 0.1, theta 0.2: {r3} ({w3} rad/s)");
}
