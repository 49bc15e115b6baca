//! Diagnostics of Damaren's mu-tip controller on the exact SRMS model.
//!
//! `cargo run --release -p rtcd-repro --example srms_diag -- <subcommand>`:
//!
//! - `[beta] [fb|fb1|ff] [h]`: one Table II run (FB(2,3), FB(1,3) or FF(2,3) with payload scale
//!   `beta`, step `h`), printed every `EVERY` s (0.25) up to `TSTOP` (20): tip position and
//!   attitude errors, largest elastic coordinate, largest joint deviation from (37), torque and
//!   its feedforward/feedback parts, smallest singular value of `J_theta(theta, 0)`; then (38).
//!   `ERR=1` adds rho - rho_d, F(theta) - rho_d and the mu-tip rate error, `DTH=1` theta - theta_d,
//!   `THETAS=1` theta; `MU=` overrides mu. FB(2,3), beta 1, h 0.5 ms gives the lab's row
//!   (E_t rho 7.59e-3) and shows the joints oscillating at ~60 rad/s from t ~ 1.5 s, the arm
//!   driven back through the start singularity (sv 3e-3 at 2.6 s) into the other elbow branch
//!   (theta_3 - theta_3d = -0.4 rad at 7 s) and back by ~10 s.
//! - `ff_vs_id`: the feedforward at exact rigid tracking against the rigid inverse dynamics
//!   (0.33 % apart: the links' inertia) and the feedback there (0).
//! - `hold <beta> <theta> <t_end> [mu] [full]`: regulation at rest on theta_n = theta (or
//!   `THETA=a,b,..`) from a 1e-5 elastic perturbation: envelope growth rate and the supply
//!   integral of Lemma 1 with the exact Jacobians against -H(0) (`LINKS=s` scales the links).
//! - `frozen <beta> <t1,t2,..>`: eigenvalues of the Jacobian of the whole closed-loop vector field
//!   at the states the FB(2,3) run reaches (`PART=fb` holds the feedforward at its value,
//!   `FULL=1` FB(1,3), `NOFB=1` feedforward only, `MU=`). `STRUCT=1` replaces it by the at-rest
//!   linearisation (33) + (32) built from M, J and J_theta(theta, 0) at the run's q (no velocity,
//!   bias-wrench or inertial-force terms), `STRUCT_QE0=1` at the same theta with q_e = 0: FB(2,3)
//!   beta 1 gives +4.6 / +5.7 / +5.2 / +5.0 1/s at t = 0.5 / 1 / 1.5 / 1.9 s with the run's
//!   deflection, +0.24 / +0.09 / stable / stable without it.
//!
//! `GAINS=terminal` fixes the gains (34) at the terminal pose (`GainPose::Terminal`); the figures
//! quoted above for FB(2,3) (oscillation, branch change, frozen-time growth) are with it. The
//! default evaluates them at the arm's pose F(theta), which tracks (Table II's FB rows).
//! - `modal`: the first-order damping the rate feedback adds to each open-loop elastic mode on the
//!   diagonal theta_n, with the clamping ratio -x^T K_d t / x^T K_d x against (1 - mu) / mu.
#![allow(clippy::needless_range_loop)]
use rtcd_control::mutip::{measure, wrap_angle, GainPose, MuTip, MuTipConfig, TrackingErrors};

/// The reading of (34): `GAINS=terminal` or the default (the arm's pose).
fn gain_pose() -> GainPose {
    match std::env::var("GAINS").as_deref() {
        Ok("terminal") => GainPose::Terminal,
        _ => GainPose::Rigid,
    }
}
use rtcd_sim::srms::{MidpointWorkspace, Srms, SrmsParams, VecQ};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(|s| s.as_str()) == Some("hold") {
        return hold(&args);
    }
    if args.get(1).map(|s| s.as_str()) == Some("modal") {
        return modal();
    }
    if args.get(1).map(|s| s.as_str()) == Some("frozen") {
        return frozen(&args);
    }
    if args.get(1).map(|s| s.as_str()) == Some("ff_vs_id") {
        return ff_vs_id();
    }
    let beta: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let mode = args.get(2).cloned().unwrap_or_else(|| "fb".into());
    let h: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(5e-4);
    let cfg = match mode.as_str() {
        "ff" => MuTipConfig {
            beta_t: beta,
            ..MuTipConfig::ff23()
        },
        "fb1" => MuTipConfig {
            jacobian: rtcd_control::mutip::JacobianMode::Full,
            ..MuTipConfig::fb23(beta)
        },
        _ => MuTipConfig::fb23(beta),
    };
    let mu: f64 = std::env::var("MU")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(cfg.mu);
    let cfg = MuTipConfig {
        mu,
        gain_pose: gain_pose(),
        ..cfg
    };
    let ffcfg = MuTipConfig {
        feedback: false,
        ..cfg
    };
    let plant = Srms::new(SrmsParams::with_payload_scale(beta)).unwrap();
    let ctrl = MuTip::new(cfg).unwrap();
    let ff = MuTip::new(ffcfg).unwrap();
    let mut q = VecQ::zeros();
    let mut qd = VecQ::zeros();
    let mut ws = MidpointWorkspace::default();
    let n = (20.0 / h).round() as usize;
    let mut acc = TrackingErrors::default();
    let mut max_el = 0.0f64;
    let mut max_rate = 0.0f64;
    let every = (std::env::var("EVERY")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(0.25)
        / h)
        .round() as usize;
    let t_stop: f64 = std::env::var("TSTOP")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20.0);
    println!(
        "   t   |e_pos|(m) |e_ang|   max|qe| (i)   |dth|max  |tau|   |tau_ff|  |tau_fb|  min sv J"
    );
    for k in 0..=n {
        let t = k as f64 * h;
        if k % every == 0 {
            let m = measure(&plant, &q, &qd);
            let (rd, _, _) = ctrl.desired(t);
            let (thd, _) = ctrl.desired_joints(t);
            let ep = ((m.rho[0] - rd[0]).powi(2)
                + (m.rho[1] - rd[1]).powi(2)
                + (m.rho[2] - rd[2]).powi(2))
            .sqrt();
            let ea = (3..6)
                .map(|i| wrap_angle(m.rho[i] - rd[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            let (mut qe, mut qi) = (0.0f64, 0);
            for i in 6..18 {
                if q[i].abs() > qe {
                    qe = q[i].abs();
                    qi = i;
                }
            }
            let dth = (0..6).map(|i| (q[i] - thd[i]).abs()).fold(0.0, f64::max);
            let tau = ctrl.torque(t, &m);
            let tf = ff.torque(t, &m);
            let nrm = |v: &[f64; 6]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let mut fb = [0.0; 6];
            for i in 0..6 {
                fb[i] = tau[i] - tf[i];
            }
            let (_, j0, _) = plant.rigid_kinematics(&m.theta_rad);
            let sv = j0.singular_values().min();
            if std::env::var("ERR").is_ok() {
                let (f, j0, _) = plant.rigid_kinematics(&m.theta_rad);
                let (_, rdd, _) = ctrl.desired(t);
                let e: Vec<String> = (0..6)
                    .map(|i| {
                        format!(
                            "{:+.1e}",
                            if i < 3 {
                                m.rho[i] - rd[i]
                            } else {
                                wrap_angle(m.rho[i] - rd[i])
                            }
                        )
                    })
                    .collect();
                let ef: Vec<String> = (0..6)
                    .map(|i| {
                        format!(
                            "{:+.1e}",
                            if i < 3 {
                                f[i] - rd[i]
                            } else {
                                wrap_angle(f[i] - rd[i])
                            }
                        )
                    })
                    .collect();
                let thdv = rtcd_sim::srms::Vec6::from_column_slice(&m.theta_dot_rad_s);
                let jt = j0 * thdv;
                let ed: Vec<String> = (0..6)
                    .map(|i| format!("{:+.1e}", 0.99 * m.rho_dot[i] + 0.01 * jt[i] - rdd[i]))
                    .collect();
                println!(
                    "        rho~ {}  F-rd {}  ed {}",
                    e.join(" "),
                    ef.join(" "),
                    ed.join(" ")
                );
            }
            if std::env::var("THETAS").is_ok() {
                let d: Vec<String> = (0..6).map(|i| format!("{:.4}", q[i])).collect();
                println!("        theta {}", d.join(","));
            }
            if std::env::var("DTH").is_ok() {
                let d: Vec<String> = (0..6).map(|i| format!("{:+.2e}", q[i] - thd[i])).collect();
                println!(
                    "        dth {}  qe {:+.2e} {:+.2e} {:+.2e} {:+.2e}",
                    d.join(" "),
                    q[6],
                    q[7],
                    q[12],
                    q[13]
                );
            }
            println!(
                "{t:6.2} {ep:9.2e} {ea:9.2e} {qe:9.2e} ({qi:2}) {dth:9.2e} {:8.1} {:8.1} {:8.1} {sv:8.2e}",
                nrm(&tau), nrm(&tf), nrm(&fb)
            );
        }
        {
            let m = measure(&plant, &q, &qd);
            let (rd, rdd, _) = ctrl.desired(t);
            let w = if k == 0 || k == n { 0.5 } else { 1.0 } * h;
            acc.add(w, &m.rho, &m.rho_dot, &rd, &rdd, &ctrl.torque(t, &m));
            max_el = max_el.max(q.rows(6, 12).amax());
            max_rate = max_rate.max(qd.rows(0, 6).amax());
        }
        if k == n || t > t_stop {
            break;
        }
        let r = plant.step_midpoint(&mut ws, t, h, &mut q, &mut qd, |t, q, qd| {
            ctrl.torque(t, &measure(&plant, q, qd))
        });
        if r.is_err() || q.rows(6, 12).amax() > 1.0 {
            println!("stopped at {t}");
            break;
        }
    }
    let f = acc.figures();
    println!(
        "E_t rho {:.2e} E_b rho {:.2e} E_t rho' {:.2e} E_b rho' {:.2e} ||tau|| {:.1} kN m, max |q_e| {max_el:.3}, max |theta'| {max_rate:.3} rad/s (mu {})",
        f.e_t_pos, f.e_b_pos, f.e_t_rate, f.e_b_rate, f.tau_norm_knm, cfg.mu
    );
}

/// Regulation at a fixed setpoint `theta_n = th` (rho_d = F(theta), v_d = 0) from a small elastic
/// perturbation: the envelope growth rate of the elastic coordinates, against the linearised
/// closed loop's largest real part. `srms_diag hold <beta> <theta> <t_end> [mu]`
fn hold(args: &[String]) {
    use rtcd_control::mutip::Reference;
    let beta: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let th: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.01);
    let t_end: f64 = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let mu: f64 = args.get(5).and_then(|s| s.parse().ok()).unwrap_or(0.99);
    let jac = args.get(6).map(|s| s.as_str()) == Some("full");
    let cfg = MuTipConfig {
        mu,
        jacobian: if jac {
            rtcd_control::mutip::JacobianMode::Full
        } else {
            rtcd_control::mutip::JacobianMode::Approx
        },
        gain_pose: gain_pose(),
        ..MuTipConfig::fb23(beta)
    };
    // LINKS=s scales every link's mass and inertia (the payload-dominance the theory assumes).
    let ls: f64 = std::env::var("LINKS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0);
    let mut params = SrmsParams::with_payload_scale(beta);
    for l in params.links.iter_mut() {
        l.mass_kg *= ls;
        l.j_roll_kgm2 *= ls;
        l.j_pitch_kgm2 *= ls;
        l.j_yaw_kgm2 *= ls;
    }
    let plant = Srms::new(params).unwrap();
    let ctrl = MuTip::with_params(cfg, params).unwrap();
    let mut q = VecQ::zeros();
    for i in 0..6 {
        q[i] = th;
    }
    // THETA="a,b,c,d,e,f": hold at these joint angles instead of the diagonal.
    if let Ok(v) = std::env::var("THETA") {
        for (i, x) in v.split(',').enumerate() {
            q[i] = x.trim().parse().unwrap();
        }
    }
    let mut th6 = [0.0; 6];
    for i in 0..6 {
        th6[i] = q[i];
    }
    let (f, _, _) = plant.rigid_kinematics(&th6);
    let r = Reference {
        rho_d: f,
        ..Default::default()
    };
    for i in 6..18 {
        q[i] = 1e-5;
    }
    let mut qd = VecQ::zeros();
    let mut ws = MidpointWorkspace::default();
    let h = 2.5e-4;
    let n = (t_end / h).round() as usize;
    let win = (1.0 / h).round() as usize;
    let mut peak = 0.0f64;
    let mut first = None;
    let mut last = 0.0;
    // Supply rate of Lemma 1 with the exact Jacobians: tau_hat^T rho'_mu, tau_hat = J_theta^-T tau,
    // rho'_mu = J_theta theta' + mu J_e q_e'. Passivity (storage S <= H) needs its integral to
    // stay >= -H(0).
    let supply = |q: &VecQ, qd: &VecQ| {
        let tau = ctrl.torque_to(&r, &measure(&plant, q, qd));
        let (_, j, _) = plant.ee_jacobian(q);
        let jt = j.fixed_columns::<6>(0).into_owned();
        let je = j.fixed_columns::<12>(6).into_owned();
        let rmu = jt * qd.fixed_rows::<6>(0) + je * qd.fixed_rows::<12>(6) * mu;
        let th = jt
            .transpose()
            .lu()
            .solve(&rtcd_sim::srms::Vec6::from_column_slice(&tau))
            .unwrap();
        th.dot(&rmu)
    };
    let h0 = plant.hamiltonian(&q, &qd);
    let mut integral = 0.0;
    let mut min_int = 0.0f64;
    for k in 0..n {
        let (q0, v0) = (q, qd);
        plant
            .step_midpoint(&mut ws, k as f64 * h, h, &mut q, &mut qd, |_, q, qd| {
                ctrl.torque_to(&r, &measure(&plant, q, qd))
            })
            .unwrap();
        integral += 0.5 * (supply(&q0, &v0) + supply(&q, &qd)) * h;
        min_int = min_int.min(integral);
        peak = peak.max(q.rows(6, 12).amax());
        if (k + 1) % win == 0 {
            let t = (k + 1) as f64 * h;
            println!("t {t:5.1}  max|q_e| over the last second {peak:.3e}  int supply {integral:+.3e} (min {min_int:+.3e}, H(0) {h0:.3e}, H {:.3e})", plant.hamiltonian(&q, &qd));
            if first.is_none() && t >= 2.0 {
                first = Some((t, peak));
            }
            last = peak;
            peak = 0.0;
        }
    }
    if let Some((t0, p0)) = first {
        println!(
            "envelope growth rate {:+.3} 1/s",
            (last / p0).ln() / (t_end - t0)
        );
    }
}

/// The feedforward torque at exact rigid tracking (theta = theta_d, q_e = 0) against the rigid
/// plant's inverse dynamics along the trajectory; and the feedback term there (must be 0).
fn ff_vs_id() {
    let plant = Srms::new(SrmsParams::default()).unwrap();
    let ff = MuTip::new(MuTipConfig::ff23()).unwrap();
    let fb = MuTip::new(MuTipConfig::default()).unwrap();
    println!("   t   |tau_ff|   |tau_id|   |ff-id|/|id|  |fb-ff| at exact tracking");
    for k in 0..=20 {
        let t = k as f64;
        let (th, thd) = ff.desired_joints(t);
        let h = 1e-4;
        let (_, thd_p) = ff.desired_joints(t + h);
        let (_, thd_m) = ff.desired_joints(t - h);
        let mut q = VecQ::zeros();
        let mut qd = VecQ::zeros();
        let mut qdd = VecQ::zeros();
        for i in 0..6 {
            q[i] = th[i];
            qd[i] = thd[i];
            qdd[i] = (thd_p[i] - thd_m[i]) / (2.0 * h);
        }
        let m = measure(&plant, &q, &qd);
        let a = ff.torque(t, &m);
        let b = fb.torque(t, &m);
        let id = plant.inverse_dynamics(&q, &qd, &qdd);
        let n = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let d: Vec<f64> = (0..6).map(|i| a[i] - id[i]).collect();
        let e: Vec<f64> = (0..6).map(|i| b[i] - a[i]).collect();
        println!(
            "{t:5.1} {:10.1} {:10.1} {:10.3e} {:10.3e}",
            n(&a),
            n(&id.as_slice()[..6]),
            n(&d) / n(&id.as_slice()[..6]).max(1e-9),
            n(&e)
        );
    }
}

/// Frozen-time eigenvalues of the closed loop along the FB(2,3) run: the Jacobian of the whole
/// vector field `x' = f(t, x)` (plant + controller, central differences) at the state reached at
/// each listed time. `srms_diag frozen <beta> <t1,t2,...>`; FFTH=1 evaluates the feedforward
/// Jacobian at the measured theta frozen at the linearisation point (removes its q-dependence).
fn frozen(args: &[String]) {
    use nalgebra::DMatrix;
    let beta: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let times: Vec<f64> = args
        .get(3)
        .map(|s| s.split(',').map(|x| x.parse().unwrap()).collect())
        .unwrap_or_else(|| vec![1.0, 1.5, 2.0]);
    let mu: f64 = std::env::var("MU")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.99);
    let full = std::env::var("FULL").is_ok();
    let cfg = MuTipConfig {
        mu,
        jacobian: if full {
            rtcd_control::mutip::JacobianMode::Full
        } else {
            rtcd_control::mutip::JacobianMode::Approx
        },
        feedback: std::env::var("NOFB").is_err(),
        gain_pose: gain_pose(),
        ..MuTipConfig::fb23(beta)
    };
    let plant = Srms::new(SrmsParams::with_payload_scale(beta)).unwrap();
    let ctrl = MuTip::new(cfg).unwrap();
    let ffonly = MuTip::new(MuTipConfig {
        feedback: false,
        ..cfg
    })
    .unwrap();
    let fbonly_parts = std::env::var("PART").unwrap_or_default();
    let mut q = VecQ::zeros();
    let mut qd = VecQ::zeros();
    let mut ws = MidpointWorkspace::default();
    let h = 5e-4;
    let mut k = 0usize;
    for &t0 in &times {
        while (k as f64) * h < t0 - 1e-9 {
            let t = k as f64 * h;
            plant
                .step_midpoint(&mut ws, t, h, &mut q, &mut qd, |t, q, qd| {
                    ctrl.torque(t, &measure(&plant, q, qd))
                })
                .unwrap();
            k += 1;
        }
        let t = k as f64 * h;
        let ff0 = ffonly.torque(t, &measure(&plant, &q, &qd));
        let f = |q: &VecQ, qd: &VecQ| -> VecQ {
            let m = measure(&plant, q, qd);
            let tau = match fbonly_parts.as_str() {
                // Feedback only (feedforward held at its value at the linearisation point).
                "fb" => {
                    let a = ctrl.torque(t, &m);
                    let b = ffonly.torque(t, &m);
                    let mut out = [0.0; 6];
                    for i in 0..6 {
                        out[i] = a[i] - b[i] + ff0[i];
                    }
                    out
                }
                _ => ctrl.torque(t, &m),
            };
            plant.acceleration(q, qd, &tau).unwrap()
        };
        let mut a = DMatrix::<f64>::zeros(36, 36);
        for c in 0..36 {
            let eps = if c < 18 { 1e-7 } else { 1e-6 };
            let (mut qp, mut qdp, mut qm, mut qdm) = (q, qd, q, qd);
            if c < 18 {
                qp[c] += eps;
                qm[c] -= eps;
            } else {
                qdp[c - 18] += eps;
                qdm[c - 18] -= eps;
            }
            let ap = f(&qp, &qdp);
            let am = f(&qm, &qdm);
            for r in 0..18 {
                a[(r, c)] = if c >= 18 && r == c - 18 { 1.0 } else { 0.0 };
                a[(18 + r, c)] = (ap[r] - am[r]) / (2.0 * eps);
            }
        }
        if std::env::var("STRUCT").is_ok() {
            // The at-rest linearisation's structure, with M, J and J_theta(theta, 0) taken at the
            // run's (deflected) q: no velocity, bias-wrench or inertial-force terms.
            let mut th_now = [0.0; 6];
            for i in 0..6 {
                th_now[i] = q[i];
            }
            let (kp, kd) = ctrl.gains_at(&th_now);
            let mut qz = q;
            if std::env::var("STRUCT_QE0").is_ok() {
                for i in 6..18 {
                    qz[i] = 0.0;
                }
            }
            let mm = plant.mass_matrix(&qz);
            let (_, j, _) = plant.ee_jacobian(&qz);
            let mut th6 = [0.0; 6];
            for i in 0..6 {
                th6[i] = q[i];
            }
            let (_, j0, _) = plant.rigid_kinematics(&th6);
            let mut g = j * mu;
            for r in 0..6 {
                for c in 0..6 {
                    g[(r, c)] += (1.0 - mu) * j0[(r, c)];
                }
            }
            let minv = mm.try_inverse().unwrap();
            let mut bk = rtcd_sim::srms::MatQ::zeros();
            let mut bc = rtcd_sim::srms::MatQ::zeros();
            let fk = j0.transpose() * kp * g;
            let fc = j0.transpose() * kd * g;
            for r in 0..6 {
                for c in 0..18 {
                    bk[(r, c)] = fk[(r, c)];
                    bc[(r, c)] = fc[(r, c)];
                }
            }
            let a21 = -(minv * (plant.stiffness() + bk));
            let a22 = -(minv * bc);
            for r in 0..18 {
                for c in 0..18 {
                    a[(18 + r, c)] = a21[(r, c)];
                    a[(18 + r, 18 + c)] = a22[(r, c)];
                }
            }
        }
        let ev = a.complex_eigenvalues();
        let mut v: Vec<(f64, f64)> = ev
            .iter()
            .filter(|c| c.im >= 0.0)
            .map(|c| (c.re, c.im))
            .collect();
        v.sort_by(|x, y| y.0.total_cmp(&x.0));
        let top: Vec<String> = v
            .iter()
            .take(4)
            .map(|(r, i)| format!("{r:+.2}{i:+.1}j"))
            .collect();
        println!("t {t:5.2}: largest real parts {}", top.join("  "));
    }
}

/// First-order (light-coupling) damping the mu-tip rate feedback adds to each open-loop elastic
/// mode phi at rest on the diagonal theta_n = th: with x = J_theta phi_theta (the tip motion the
/// joints make) and t = J phi (the true tip motion), phi^T C phi = (1 - mu) x^T K_d x +
/// mu x^T K_d t, and sigma = -phi^T C phi / 2 (phi mass-normalised). The collocated part is
/// stabilising; the true-tip part has either sign: a mode is destabilised when
/// -x^T K_d t / x^T K_d x > (1 - mu) / mu (0.0101 for mu = 0.99), i.e. when the payload no
/// longer clamps the tip in that mode.
fn modal() {
    let mu = 0.99;
    for beta in [1.0, 0.1, 0.01] {
        for th in [0.4, 0.2, 0.05, 0.01] {
            let plant = Srms::new(SrmsParams::with_payload_scale(beta)).unwrap();
            let ctrl = MuTip::new(MuTipConfig {
                gain_pose: gain_pose(),
                ..MuTipConfig::fb23(beta)
            })
            .unwrap();
            let (_, kd) = ctrl.gains_at(&[th; 6]);
            let mut q = VecQ::zeros();
            for i in 0..6 {
                q[i] = th;
            }
            let m = plant.mass_matrix(&q);
            let k = *plant.stiffness();
            let l = m.cholesky().unwrap().l();
            let li = l.try_inverse().unwrap();
            let a = li * k * li.transpose();
            let e = a.symmetric_eigen();
            let (_, j, _) = plant.ee_jacobian(&q);
            let jt = j.fixed_columns::<6>(0).into_owned();
            let mut idx: Vec<usize> = (0..18).collect();
            idx.sort_by(|&x, &y| e.eigenvalues[x].total_cmp(&e.eigenvalues[y]));
            let mut line = format!("beta {beta:5} theta {th:4}:");
            for &i in idx.iter().skip(6).take(6) {
                let phi = li.transpose() * e.eigenvectors.column(i);
                let w = e.eigenvalues[i].max(0.0).sqrt();
                let x = jt * phi.fixed_rows::<6>(0);
                let t = j * phi;
                let xx = x.dot(&(kd * x));
                let xt = x.dot(&(kd * t));
                let sigma = -0.5 * ((1.0 - mu) * xx + mu * xt);
                line += &format!(" {w:.0}:{:+.4}/{sigma:+.2}", -xt / xx);
            }
            println!("{line}");
        }
    }
}
