//! Issue 7: why FB(2,3) diverges for beta_t = 0.1 and 0.01 on the exact model. Not the trajectory,
//! the reference or the simplifications (35)-(36): the mu-tip loop with mu = 0.99 is unstable at
//! rest, on the manoeuvre's own diagonal theta_n <= 0.2 rad, with the exact Jacobian too. Lemma 1
//! (passivity of tau_hat -> rho'_mu for mu < 1) holds for the approximate dynamics (13)-(14),
//! where the payload clamps the tip in every vibration mode; in the exact model the first boom
//! mode (~23 rad/s) moves the true tip by a fraction of the joint-induced motion that, for the
//! lighter payloads, exceeds (1 - mu) / mu = 1 %, and then the true-tip part of the rate feedback
//! pumps energy into it faster than the (1 - mu) joint part takes it out.

// Index loops over fixed-size coordinates read closer to the equations.
#![allow(clippy::needless_range_loop)]

use rtcd_control::mutip::{measure, JacobianMode, MuTip, MuTipConfig, Reference};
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
fn hold(beta: f64, th: f64, mu: f64, jacobian: JacobianMode) -> Hold {
    let cfg = MuTipConfig {
        mu,
        jacobian,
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

/// beta_t = 0.1, theta_n = 0.2: the linearised closed loop's largest real part is +2.07 1/s
/// (23 rad/s; `cargo test -p rtcd-repro --lib mu_sweep -- --ignored --nocapture`); the nonlinear
/// model grows at the same rate, with either Jacobian, and the energy it takes from the
/// controller exceeds any storage bound: Lemma 1 fails there.
#[test]
fn mu_tip_loop_unstable_at_rest_for_light_payload() {
    for jac in [JacobianMode::Approx, JacobianMode::Full] {
        let r = hold(0.1, 0.2, 0.99, jac);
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

/// The same loop is stable at the terminal pose (where Table III's eigenvalues are checked),
/// and passive there (supply >= -H(0)); and with mu = 0.95 ((1 - mu) / mu = 5 %) at theta_n = 0.2.
#[test]
fn mu_tip_loop_stable_at_terminal_pose_and_for_smaller_mu() {
    for (th, mu) in [(0.4, 0.99), (0.2, 0.95)] {
        let r = hold(0.1, th, mu, JacobianMode::Approx);
        assert!(r.growth < -0.3, "theta {th} mu {mu}: growth {}", r.growth);
        assert!(
            r.supply > -r.h0,
            "theta {th} mu {mu}: supply {} vs -H(0) = {}",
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
/// beta_t = 0.1: above (1 - mu) / mu = 1.01 %, so that mode is destabilised.
#[test]
fn first_boom_mode_loses_its_clamping_for_light_payload() {
    let ratio = |beta: f64, th: f64| {
        let plant = Srms::new(SrmsParams::with_payload_scale(beta)).unwrap();
        let (_, kd) = MuTip::new(MuTipConfig::fb23(beta)).unwrap().gains();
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
    let crit = (1.0 - 0.99) / 0.99;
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
