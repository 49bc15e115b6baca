//! The SRMS closed loop linearised at rest at the poses of each Table II manoeuvre: the
//! eigenvalue of largest real part along the way, for the loop the paper analyses (the whole law
//! evaluated continuously) and the loop the daemon runs (the outer loop sampled every 1 ms, held,
//! one cycle late; the drives' part continuous), each with the paper's law and with the drives'
//! joint loop ([`JointLoop`]).
//!
//! At rest on `theta_n` with `v_d = 0` the law (32) with (35)-(36) linearises to
//! `tau = -J^T K_p G dq - J^T K_d G dq'`, `G = [J_theta, mu J_e]`, and the joint loop to
//! `-K_j dtheta - D_j dtheta'`; the plant to `M dq'' + D dq' + K dq = B tau`.

// Index loops over fixed-size coordinates read closer to the equations.
#![allow(clippy::needless_range_loop)]

use std::fmt;

use nalgebra::DMatrix;
use rtcd_control::mutip::{JointLoop, MuTip, MuTipConfig};
use rtcd_sim::srms::{trajectory37, MatQ, Srms, SrmsParams, VecQ, COORD_NAMES, NQ};
use serde::Serialize;

use crate::error::ReproError;
use crate::srms::{balance, table2_cases};

/// The times along the manoeuvre (37) at which the loop is linearised, s (T = 20 s). The first
/// seconds are dense: the arm leaves its singular, straight start slowly (theta_n = 3e-4 rad at
/// 1 s, 0.01 rad at 3.1 s).
pub const MANOEUVRE_TIMES_S: [f64; 17] = [
    0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0,
];

/// The margin asked of the loop: every eigenvalue's real part at most this, 1/s.
pub const MARGIN_1_S: f64 = -0.05;

/// The period of the daemon's outer loop, s.
pub const DAEMON_PERIOD_S: f64 = 1e-3;

/// The joint loop of the "after" rows (`srms.control.joint_loop_omega_rad_s = 2`).
pub const PROPOSED_JOINT_LOOP: JointLoop = JointLoop {
    omega_rad_s: 2.0,
    zeta: 1.0,
};

/// Which loop is linearised.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum LoopTiming {
    /// The whole law evaluated continuously (the paper's experiment and Table III).
    Continuous,
    /// The daemon's: the outer loop sampled every `period_s`, zero-order hold, one period late;
    /// the drives' part ([`MuTip::drive_loop_torque`]) continuous.
    Sampled { period_s: f64 },
}

/// The linearised parts of plant and law at rest on one pose.
struct AtRest {
    m: MatQ,
    k: MatQ,
    d: MatQ,
    /// `J^T K_p G` and `J^T K_d G` (6 x NQ, in the top rows of an NQ x NQ matrix).
    fk: MatQ,
    fc: MatQ,
    /// The joint-rate part of (32), `(1 - mu) J_theta^T K_d J_theta`, on the joints: part of
    /// `fc`, run by the drives in the daemon's loop.
    inner: MatQ,
    /// The joint loop's `K_j`, `D_j` on the joints (drives).
    joint_k: MatQ,
    joint_d: MatQ,
}

fn at_rest(cfg: &MuTipConfig, plant: &PlantModel, theta_n_rad: f64) -> Result<AtRest, ReproError> {
    let plant = Srms::new(SrmsParams {
        stiffness_damping_s: plant.stiffness_damping_s,
        ..SrmsParams::with_payload_scale(cfg.beta_t)
    })?;
    let ctrl = MuTip::new(*cfg)?;
    let (kp, kd) = ctrl.gains_at(&[theta_n_rad; 6]);
    let mut q = VecQ::zeros();
    q.fixed_rows_mut::<6>(0).fill(theta_n_rad);
    let (_, j, _) = plant.ee_jacobian(&q);
    let mut g = j;
    for r in 0..6 {
        for c in 6..NQ {
            g[(r, c)] *= cfg.mu;
        }
    }
    let jt = j.fixed_columns::<6>(0).into_owned();
    let (fk6, fc6) = (jt.transpose() * kp * g, jt.transpose() * kd * g);
    let inner6 = jt.transpose() * kd * jt * (1.0 - cfg.mu);
    let (kj, dj) = ctrl.joint_loop_gains();
    let mut p = AtRest {
        m: plant.mass_matrix(&q),
        k: *plant.stiffness(),
        d: *plant.damping(),
        fk: MatQ::zeros(),
        fc: MatQ::zeros(),
        inner: MatQ::zeros(),
        joint_k: MatQ::zeros(),
        joint_d: MatQ::zeros(),
    };
    if cfg.feedback {
        for r in 0..6 {
            for c in 0..NQ {
                p.fk[(r, c)] = fk6[(r, c)];
                p.fc[(r, c)] = fc6[(r, c)];
            }
            for c in 0..6 {
                p.inner[(r, c)] = inner6[(r, c)];
            }
            p.joint_k[(r, r)] = kj[r];
            p.joint_d[(r, r)] = dj[r];
        }
    }
    Ok(p)
}

/// `[0 1; -M^-1 K_s  -M^-1 D_s]`.
fn first_order(m: &MatQ, k_s: &MatQ, d_s: &MatQ) -> Result<DMatrix<f64>, ReproError> {
    let minv = m.try_inverse().ok_or(SINGULAR)?;
    let (a21, a22) = (-(minv * k_s), -(minv * d_s));
    let mut a = DMatrix::<f64>::zeros(2 * NQ, 2 * NQ);
    for r in 0..NQ {
        a[(r, NQ + r)] = 1.0;
        for c in 0..NQ {
            a[(NQ + r, c)] = a21[(r, c)];
            a[(NQ + r, NQ + c)] = a22[(r, c)];
        }
    }
    Ok(a)
}

const SINGULAR: ReproError = ReproError::Singular {
    what: "singular mass matrix",
};

/// The plant's side of a linearisation: the booms' structural damping (the paper's: none).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PlantModel {
    /// Stiffness-proportional damping `D_ee = c K_ee`, s (modal damping ratio `c w / 2`).
    pub stiffness_damping_s: f64,
}

/// The least stable eigenvalue `(re, im)` of the loop linearised at rest on `theta_n_rad`,
/// rad/s (im >= 0). For the sampled loop, the z-plane eigenvalue of largest modulus as
/// `ln(z) / T`.
pub fn worst_at(
    cfg: &MuTipConfig,
    theta_n_rad: f64,
    timing: LoopTiming,
) -> Result<(f64, f64), ReproError> {
    let ev = eigenvalues_at(cfg, &PlantModel::default(), theta_n_rad, timing)?;
    Ok(worst_of(&ev, |_| true))
}

/// The eigenvalue of largest real part among those `keep` accepts.
fn worst_of(ev: &[(f64, f64)], keep: impl Fn(&(f64, f64)) -> bool) -> (f64, f64) {
    ev.iter().filter(|e| keep(e)).fold(
        (f64::NEG_INFINITY, 0.0),
        |w, e| if e.0 > w.0 { *e } else { w },
    )
}

/// Every eigenvalue `(re, |im|)` of the loop linearised at rest on `theta_n_rad`, rad/s (the
/// sampled loop's as `ln(z) / T`).
pub fn eigenvalues_at(
    cfg: &MuTipConfig,
    plant: &PlantModel,
    theta_n_rad: f64,
    timing: LoopTiming,
) -> Result<Vec<(f64, f64)>, ReproError> {
    let p = at_rest(cfg, plant, theta_n_rad)?;
    match timing {
        LoopTiming::Continuous => {
            let a = first_order(&p.m, &(p.k + p.fk + p.joint_k), &(p.d + p.fc + p.joint_d))?;
            let ev = balance(&a).complex_eigenvalues();
            Ok(ev.iter().map(|e| (e.re, e.im.abs())).collect())
        }
        LoopTiming::Sampled { period_s } => {
            let n = 2 * NQ;
            // The plant with the drives' continuous part; the outer loop is the rest.
            let ap = first_order(&p.m, &(p.k + p.joint_k), &(p.d + p.inner + p.joint_d))?;
            let (outer_k, outer_d) = (p.fk, p.fc - p.inner);
            let minv = p.m.try_inverse().ok_or(SINGULAR)?;
            let mut aug = DMatrix::<f64>::zeros(n + 6, n + 6);
            aug.view_mut((0, 0), (n, n)).copy_from(&(&ap * period_s));
            for r in 0..NQ {
                for c in 0..6 {
                    aug[(NQ + r, n + c)] = minv[(r, c)] * period_s;
                }
            }
            // Zero-order hold by the exponential of the augmented matrix.
            let e = aug.exp();
            // z = [x_k; u_k]: x_{k+1} = Phi x_k + Gamma u_k, u_{k+1} = -F x_k (one cycle late).
            let mut cl = DMatrix::<f64>::zeros(n + 6, n + 6);
            cl.view_mut((0, 0), (n, n + 6))
                .copy_from(&e.view((0, 0), (n, n + 6)));
            for r in 0..6 {
                for c in 0..NQ {
                    cl[(n + r, c)] = -outer_k[(r, c)];
                    cl[(n + r, NQ + c)] = -outer_d[(r, c)];
                }
            }
            let ev = balance(&cl).complex_eigenvalues();
            Ok(ev
                .iter()
                .map(|z| (z.norm().ln() / period_s, z.im.atan2(z.re).abs() / period_s))
                .collect())
        }
    }
}

/// `theta_n` of the manoeuvre (37) at `t_s` (every joint from 0 to its final angle, 0.4 rad).
fn theta_n_at(cfg: &MuTipConfig, t_s: f64) -> f64 {
    trajectory37(
        cfg.theta0_rad[0],
        cfg.theta_final_rad[0],
        cfg.t_final_s,
        t_s,
    )
    .0
}

/// The open-loop elastic modes at rest on `theta_n_rad`: (frequency rad/s, the coordinate with
/// the largest share of its strain energy), ascending.
pub fn open_loop_modes(
    beta_t: f64,
    theta_n_rad: f64,
) -> Result<Vec<(f64, &'static str)>, ReproError> {
    let plant = Srms::new(SrmsParams::with_payload_scale(beta_t))?;
    let mut q = VecQ::zeros();
    q.fixed_rows_mut::<6>(0).fill(theta_n_rad);
    let md = DMatrix::from_column_slice(NQ, NQ, plant.mass_matrix(&q).as_slice());
    let k = plant.stiffness();
    let kd = DMatrix::from_column_slice(NQ, NQ, k.as_slice());
    let l = md.cholesky().ok_or(SINGULAR)?.l();
    let li = l.try_inverse().ok_or(SINGULAR)?;
    let a = &li * &kd * li.transpose();
    let e = ((&a + a.transpose()) * 0.5).symmetric_eigen();
    let mut modes = Vec::new();
    for i in 0..NQ {
        let w2 = e.eigenvalues[i];
        // The six rigid modes have w^2 = 0 (to rounding).
        if w2 <= 1e-6 * e.eigenvalues.amax() {
            continue;
        }
        let x = li.transpose() * e.eigenvectors.column(i);
        let share = |j: usize| k[(j, j)] * x[j] * x[j];
        let top = (6..NQ).max_by(|a, b| share(*a).total_cmp(&share(*b)));
        modes.push((w2.sqrt(), top.map_or("?", |j| COORD_NAMES[j])));
    }
    modes.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(modes)
}

/// The open-loop mode a closed-loop eigenvalue of frequency `freq_rad_s` sits beside: the
/// nearest in frequency, or "rigid" below half the first elastic mode.
fn mode_name(modes: &[(f64, &'static str)], freq_rad_s: f64) -> &'static str {
    if modes.first().is_none_or(|m| freq_rad_s < 0.5 * m.0) {
        return "rigid";
    }
    modes
        .iter()
        .min_by(|a, b| {
            (a.0 - freq_rad_s)
                .abs()
                .total_cmp(&(b.0 - freq_rad_s).abs())
        })
        .map_or("rigid", |m| m.1)
}

/// Whether a mode is one of the booms' stretch modes (axial: `b2_s`, `b3_s`).
fn is_stretch(name: &str) -> bool {
    name.ends_with("_s")
}

/// One manoeuvre's worst eigenvalues, one loop.
#[derive(Clone, Debug, Serialize)]
pub struct StabilityRow {
    pub controller: String,
    pub beta_t: f64,
    /// The joint loop's omega (0: the paper's law).
    pub joint_loop_omega_rad_s: f64,
    pub timing: LoopTiming,
    pub plant: PlantModel,
    /// (re, im) rad/s at each of [`MANOEUVRE_TIMES_S`].
    pub worst: Vec<(f64, f64)>,
    /// The same without the booms' stretch modes (the modes the joints cannot reach on the
    /// straight arm).
    pub worst_without_stretch: Vec<(f64, f64)>,
    /// The largest real part over the manoeuvre, where (s) and which open-loop mode it is.
    pub worst_re: f64,
    pub worst_at_s: f64,
    pub worst_mode: &'static str,
    /// The largest real part over the manoeuvre without the stretch modes.
    pub worst_re_without_stretch: f64,
    /// From this time on every point is within [`MARGIN_1_S`] (None: not even at the end).
    pub within_margin_from_s: Option<f64>,
}

/// The table: every Table II manoeuvre with feedback, before and after, both loops.
#[derive(Clone, Debug, Serialize)]
pub struct StabilityReport {
    pub times_s: Vec<f64>,
    pub theta_n_rad: Vec<f64>,
    pub margin_1_s: f64,
    pub rows: Vec<StabilityRow>,
}

/// One row: `cfg`'s loop along its manoeuvre on `plant`.
pub fn stability_row(
    name: &str,
    cfg: &MuTipConfig,
    plant: &PlantModel,
    timing: LoopTiming,
) -> Result<StabilityRow, ReproError> {
    let (mut worst, mut worst_without_stretch, mut names) = (Vec::new(), Vec::new(), Vec::new());
    for &t in &MANOEUVRE_TIMES_S {
        let th = theta_n_at(cfg, t);
        let ev = eigenvalues_at(cfg, plant, th, timing)?;
        let modes = open_loop_modes(cfg.beta_t, th)?;
        let w = worst_of(&ev, |_| true);
        worst.push(w);
        names.push(mode_name(&modes, w.1));
        worst_without_stretch.push(worst_of(&ev, |e| !is_stretch(mode_name(&modes, e.1))));
    }
    let k_worst = (0..worst.len())
        .max_by(|a, b| worst[*a].0.total_cmp(&worst[*b].0))
        .unwrap_or(0);
    let within_margin_from_s = (0..worst.len())
        .find(|&k| worst[k..].iter().all(|w| w.0 <= MARGIN_1_S))
        .map(|k| MANOEUVRE_TIMES_S[k]);
    Ok(StabilityRow {
        controller: name.to_string(),
        beta_t: cfg.beta_t,
        joint_loop_omega_rad_s: cfg.joint_loop.omega_rad_s,
        timing,
        plant: *plant,
        worst_re: worst[k_worst].0,
        worst_at_s: MANOEUVRE_TIMES_S[k_worst],
        worst_mode: names[k_worst],
        worst_re_without_stretch: worst_without_stretch
            .iter()
            .map(|w| w.0)
            .fold(f64::NEG_INFINITY, f64::max),
        worst,
        worst_without_stretch,
        within_margin_from_s,
    })
}

/// The booms' structural damping of the illustrative rows: `c = 2e-5 s`, damping ratios `c w / 2`
/// of 0.1 % at the payload's axial mode on the booms' stretch (~100 rad/s), 2.9 % at the
/// booms' stretch against each other (~2.9e3 rad/s) and 0.017 % at the first bending mode (17
/// rad/s): below what built booms show (typically 0.5-2 %).
pub const ILLUSTRATIVE_STIFFNESS_DAMPING_S: f64 = 2e-5;

/// Every Table II manoeuvre with feedback: the paper's law and with the joint loop,
/// each continuous and sampled as the daemon runs it; then both sampled on booms with a little
/// structural damping ([`ILLUSTRATIVE_STIFFNESS_DAMPING_S`]).
pub fn stability_along_manoeuvres() -> Result<StabilityReport, ReproError> {
    let mut rows = Vec::new();
    let sampled = LoopTiming::Sampled {
        period_s: DAEMON_PERIOD_S,
    };
    let bare = PlantModel::default();
    let damped = PlantModel {
        stiffness_damping_s: ILLUSTRATIVE_STIFFNESS_DAMPING_S,
    };
    let cases: Vec<_> = table2_cases()
        .into_iter()
        .filter(|(_, c)| c.feedback)
        .collect();
    for (name, cfg) in &cases {
        for joint_loop in [JointLoop::OFF, PROPOSED_JOINT_LOOP] {
            for timing in [LoopTiming::Continuous, sampled] {
                let cfg = MuTipConfig { joint_loop, ..*cfg };
                rows.push(stability_row(name, &cfg, &bare, timing)?);
            }
        }
    }
    for (name, cfg) in &cases {
        for joint_loop in [JointLoop::OFF, PROPOSED_JOINT_LOOP] {
            let cfg = MuTipConfig { joint_loop, ..*cfg };
            rows.push(stability_row(name, &cfg, &damped, sampled)?);
        }
    }
    let cfg = MuTipConfig::default();
    Ok(StabilityReport {
        times_s: MANOEUVRE_TIMES_S.to_vec(),
        theta_n_rad: MANOEUVRE_TIMES_S
            .iter()
            .map(|&t| theta_n_at(&cfg, t))
            .collect(),
        margin_1_s: MARGIN_1_S,
        rows,
    })
}

impl fmt::Display for StabilityReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Closed loop linearised at rest along each Table II manoeuvre (v_d = 0): largest real part (1/s) @ its frequency (rad/s)"
        )?;
        writeln!(
            f,
            "  loop: 'cont' the whole law continuous (the paper's); 'daemon' outer loop sampled {} ms, held, one cycle late, drives' part continuous",
            DAEMON_PERIOD_S * 1e3
        )?;
        writeln!(
            f,
            "  joint loop: 'paper' none; 'jl w' the drives' joint PD about the plan, omega w rad/s, zeta 1, on the links' inertia"
        )?;
        writeln!(
            f,
            "  booms: no structural damping (the paper's) unless 'c=' (stiffness-proportional D_ee = c K_ee, s); mode: the open-loop mode nearest in frequency"
        )?;
        write!(f, "{:<34}", "t (s)")?;
        for t in &self.times_s {
            write!(f, " {t:>12}")?;
        }
        writeln!(
            f,
            " | worst over the manoeuvre (mode) | without stretch | <= {} from",
            self.margin_1_s
        )?;
        write!(f, "{:<34}", "theta_n (rad)")?;
        for th in &self.theta_n_rad {
            write!(f, " {:>12}", format!("{th:.2e}"))?;
        }
        writeln!(f)?;
        for r in &self.rows {
            let jl = if r.joint_loop_omega_rad_s > 0.0 {
                format!("jl {}", r.joint_loop_omega_rad_s)
            } else {
                "paper".to_string()
            };
            let timing = match r.timing {
                LoopTiming::Continuous => "cont",
                LoopTiming::Sampled { .. } => "daemon",
            };
            let booms = if r.plant.stiffness_damping_s > 0.0 {
                format!(" c={:e}", r.plant.stiffness_damping_s)
            } else {
                String::new()
            };
            write!(
                f,
                "{:<34}",
                format!("{} {} {} {}{}", r.controller, r.beta_t, jl, timing, booms)
            )?;
            for (re, im) in &r.worst {
                write!(f, " {:>12}", format!("{re:+.3}@{im:.0}"))?;
            }
            writeln!(
                f,
                " | {:+.3}@{:.0} at {} s ({}) | {:+.3} | {}",
                r.worst_re,
                r.worst[r.worst.iter().position(|w| w.0 == r.worst_re).unwrap_or(0)].1,
                r.worst_at_s,
                r.worst_mode,
                r.worst_re_without_stretch,
                r.within_margin_from_s
                    .map_or("never".to_string(), |t| format!("{t} s"))
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn daemon(joint_loop: JointLoop, beta_t: f64) -> MuTipConfig {
        MuTipConfig {
            joint_loop,
            ..MuTipConfig::fb23(beta_t)
        }
    }

    const SAMPLED: LoopTiming = LoopTiming::Sampled {
        period_s: DAEMON_PERIOD_S,
    };

    /// At 5 s into the manoeuvre (theta_n = 0.036 rad) the paper's law has a growing
    /// oscillation near 110 rad/s; with the joint loop every mode but the axial ones is within
    /// the margin, in the daemon's sampled loop as in the continuous one.
    #[test]
    fn the_joint_loop_stabilises_the_loop_near_the_start() {
        let th = theta_n_at(&MuTipConfig::default(), 5.0);
        for timing in [LoopTiming::Continuous, SAMPLED] {
            let bare = PlantModel::default();
            let before = eigenvalues_at(&daemon(JointLoop::OFF, 1.0), &bare, th, timing).unwrap();
            let after =
                eigenvalues_at(&daemon(PROPOSED_JOINT_LOOP, 1.0), &bare, th, timing).unwrap();
            let modes = open_loop_modes(1.0, th).unwrap();
            let reach = |e: &(f64, f64)| !is_stretch(mode_name(&modes, e.1));
            let (b, a) = (worst_of(&before, reach), worst_of(&after, reach));
            assert!(b.0 > 0.1, "{timing:?}: before {b:?}");
            assert!(a.0 < MARGIN_1_S, "{timing:?}: after {a:?}");
            assert_eq!(before.len(), after.len());
        }
    }

    /// On the straight arm the payload's axial motion on the booms' stretch is out of every
    /// joint torque's reach (each joint moves the chain across it, not along): the loop cannot
    /// damp it, whatever the joint loop's gains, and the booms' own damping does.
    #[test]
    fn the_axial_modes_of_the_straight_arm_are_beyond_the_joints() {
        let bare = PlantModel::default();
        for omega in [2.0, 20.0] {
            let jl = JointLoop {
                omega_rad_s: omega,
                zeta: 1.0,
            };
            let ev = eigenvalues_at(&daemon(jl, 1.0), &bare, 0.0, LoopTiming::Continuous).unwrap();
            let w = worst_of(&ev, |_| true);
            assert!(w.0.abs() < 1e-6 && w.1 > 50.0, "omega {omega}: {w:?}");
        }
        let damped = PlantModel {
            stiffness_damping_s: ILLUSTRATIVE_STIFFNESS_DAMPING_S,
        };
        let row = stability_row(
            "FB(2,3)",
            &daemon(PROPOSED_JOINT_LOOP, 1.0),
            &damped,
            SAMPLED,
        )
        .unwrap();
        assert!(row.worst_re <= MARGIN_1_S, "{row:?}");
        assert_eq!(row.within_margin_from_s, Some(0.0));
    }

    #[test]
    fn open_loop_modes_at_the_terminal_pose_match_their_ordering() {
        let modes = open_loop_modes(1.0, 0.4).unwrap();
        assert_eq!(modes.len(), 12);
        assert!(modes.windows(2).all(|w| w[0].0 <= w[1].0));
        assert!((modes[0].0 - 16.95).abs() < 0.2, "{modes:?}");
        assert_eq!(mode_name(&modes, 1.0), "rigid");
    }
}
