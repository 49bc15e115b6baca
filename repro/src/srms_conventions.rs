//! Table II's measures (38) under the conventions the paper's text leaves open, each varied on
//! its own from the reading the reproduction uses (the end-effector frame's origin, 3-2-1 Euler
//! angles of the body-to-base rotation and their rates, L2 norms of error over desired), on the
//! paper's experiment (controller inside the integrator): the effect of each on every row.
//!
//! The conventions:
//! - rates: the 3-2-1 Euler rates, or the angular velocity in the base frame, or in the
//!   end-effector frame (Euler rates are the angular velocity times `E(psi)^-1`, whose entries
//!   grow as `sec(psi_2)`);
//! - attitude: 3-2-1 Euler angles of the body-to-base rotation `R`, of its transpose `C = R^T`
//!   (the same as a 1-2-3 sequence of `R`), or the rotation vector of `R R_d^T` against that of
//!   `R_d`;
//! - the point tracked: the end-effector frame's origin or the payload's centre of mass (5 m out
//!   along the roll axis);
//! - normalisation: `||e||_2 / ||d||_2`, or `||e||_2 / (sqrt(T) max_t |d(t)|)` (Fig. 3 normalises
//!   its curves by the maximum of the desired).

// Index loops over fixed-size coordinates read closer to the equations.
#![allow(clippy::needless_range_loop)]

use std::fmt;

use nalgebra::{Matrix3, Vector3};
use rtcd_control::mutip::{wrap_angle, MuTip, MuTipConfig};
use rtcd_sim::srms::{euler321, euler_rate_matrix, Srms, SrmsParams, VecQ};
use serde::Serialize;

use crate::error::ReproError;
use crate::srms::{run_case_observed, table2_cases, ControllerTiming, PAPER_TABLE2, STEP_S};

/// One reading of the measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Convention {
    /// The reproduction's own reading.
    Baseline,
    /// Rotational rates as the angular velocity in the base frame.
    SpaceAngularVelocity,
    /// Rotational rates as the angular velocity in the end-effector frame.
    BodyAngularVelocity,
    /// 3-2-1 Euler angles (and rates) of `C = R^T` instead of `R`.
    EulerOfTranspose,
    /// Attitude error as the rotation vector of `R R_d^T`, rates as the base-frame angular
    /// velocity.
    RotationVector,
    /// The payload's centre of mass instead of the end-effector frame's origin.
    PayloadCentre,
    /// Each norm over `sqrt(T)` times the desired's largest magnitude.
    NormalisedByMax,
}

/// Every convention, the baseline first.
pub const CONVENTIONS: [Convention; 7] = [
    Convention::Baseline,
    Convention::SpaceAngularVelocity,
    Convention::BodyAngularVelocity,
    Convention::EulerOfTranspose,
    Convention::RotationVector,
    Convention::PayloadCentre,
    Convention::NormalisedByMax,
];

/// The payload's centre of mass in the end-effector frame, m (Table I's drum, 5 m along roll).
const PAYLOAD_CENTRE_M: [f64; 3] = [5.0, 0.0, 0.0];

/// The errors and desired signals of one sample under one convention: (translation, rotation)
/// for positions and for rates.
struct Sample {
    e: [Vector3<f64>; 4],
    d: [Vector3<f64>; 4],
}

/// The rotation vector of `r` (axis times angle, rad).
fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    let c = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let angle = c.acos();
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    );
    if angle < 1e-9 {
        v * 0.5
    } else {
        v * (angle / (2.0 * angle.sin()))
    }
}

/// The end-effector's rotation, origin, angular velocity (base frame) and origin velocity.
struct Motion {
    rot: Matrix3<f64>,
    r: Vector3<f64>,
    w: Vector3<f64>,
    v: Vector3<f64>,
}

fn motion(model: &Srms, q: &VecQ, qd: &VecQ) -> Motion {
    let em = model.ee_motion(q, qd, &VecQ::zeros());
    Motion {
        rot: em.rot,
        r: em.r,
        w: em.w,
        v: em.v,
    }
}

/// Euler angles and rates of a rotation `rot` with base-frame angular velocity `w`, or of its
/// transpose (whose angular velocity, in the frame it maps into, is `-rot^T w`).
fn euler_and_rates(
    rot: &Matrix3<f64>,
    w: &Vector3<f64>,
    transpose: bool,
) -> ([f64; 3], Vector3<f64>) {
    let (r, w) = if transpose {
        (rot.transpose(), -(rot.transpose() * w))
    } else {
        (*rot, *w)
    };
    let psi = euler321(&r);
    let rates = euler_rate_matrix(&psi)
        .try_inverse()
        .unwrap_or_else(Matrix3::zeros)
        * w;
    (psi, rates)
}

fn sample(c: Convention, m: &Motion, d: &Motion) -> Sample {
    let v3 = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
    let (mut e_t, mut d_t, mut ed_t, mut dd_t) = (m.r - d.r, d.r, m.v - d.v, d.v);
    if c == Convention::PayloadCentre {
        let cm = Vector3::from(PAYLOAD_CENTRE_M);
        let (pm, pd) = (m.rot * cm, d.rot * cm);
        e_t = m.r + pm - (d.r + pd);
        d_t = d.r + pd;
        ed_t = m.v + m.w.cross(&pm) - (d.v + d.w.cross(&pd));
        dd_t = d.v + d.w.cross(&pd);
    }
    let transpose = c == Convention::EulerOfTranspose;
    let (pm, rm) = euler_and_rates(&m.rot, &m.w, transpose);
    let (pd, rd) = euler_and_rates(&d.rot, &d.w, transpose);
    let mut e_b = Vector3::new(
        wrap_angle(pm[0] - pd[0]),
        wrap_angle(pm[1] - pd[1]),
        wrap_angle(pm[2] - pd[2]),
    );
    let mut d_b = v3(pd);
    let (mut ed_b, mut dd_b) = (rm - rd, rd);
    match c {
        Convention::SpaceAngularVelocity => (ed_b, dd_b) = (m.w - d.w, d.w),
        Convention::BodyAngularVelocity => {
            let (bm, bd) = (m.rot.transpose() * m.w, d.rot.transpose() * d.w);
            (ed_b, dd_b) = (bm - bd, bd);
        }
        Convention::RotationVector => {
            e_b = rotation_vector(&(m.rot * d.rot.transpose()));
            d_b = rotation_vector(&d.rot);
            (ed_b, dd_b) = (m.w - d.w, d.w);
        }
        _ => {}
    }
    Sample {
        e: [e_t, e_b, ed_t, ed_b],
        d: [d_t, d_b, dd_t, dd_b],
    }
}

/// The accumulated integrals of one convention.
#[derive(Clone, Copy, Default)]
struct Acc {
    err: [f64; 4],
    des: [f64; 4],
    des_max: [f64; 4],
    duration_s: f64,
}

impl Acc {
    fn add(&mut self, w_s: f64, s: &Sample) {
        for i in 0..4 {
            self.err[i] += w_s * s.e[i].norm_squared();
            self.des[i] += w_s * s.d[i].norm_squared();
            self.des_max[i] = self.des_max[i].max(s.d[i].norm());
        }
        self.duration_s += w_s;
    }

    fn figures(&self, by_max: bool) -> [f64; 4] {
        let mut out = [0.0; 4];
        for i in 0..4 {
            let den = if by_max {
                self.des_max[i] * self.des_max[i] * self.duration_s
            } else {
                self.des[i]
            };
            out[i] = (self.err[i] / den).sqrt();
        }
        out
    }
}

/// One Table II row under every convention.
#[derive(Clone, Debug, Serialize)]
pub struct ConventionRow {
    pub controller: String,
    pub beta_t: f64,
    /// The paper's [E_t rho, E_b rho, E_t rho', E_b rho'] (None: lost in the extracted table).
    pub paper: [Option<f64>; 4],
    /// Per convention of [`CONVENTIONS`]: [E_t rho, E_b rho, E_t rho', E_b rho'].
    pub figures: Vec<(Convention, [f64; 4])>,
    /// The largest |psi_2| of the run, rad: of `R` and of `R^T` (sec(psi_2) scales Euler rates).
    pub max_psi2_rad: [f64; 2],
}

/// The study: the seven Table II rows under every convention.
#[derive(Clone, Debug, Serialize)]
pub struct ConventionsReport {
    pub rows: Vec<ConventionRow>,
}

/// Runs the seven Table II cases once each (the paper's experiment), measuring every
/// convention from the same run.
pub fn conventions_study(progress: &mut dyn FnMut(&str)) -> Result<ConventionsReport, ReproError> {
    let mut rows = Vec::new();
    for (name, cfg) in table2_cases() {
        progress(&format!("conventions: {name} beta_t = {}", cfg.beta_t));
        rows.push(row(name, cfg)?);
    }
    Ok(ConventionsReport { rows })
}

fn row(name: &str, cfg: MuTipConfig) -> Result<ConventionRow, ReproError> {
    let plant = Srms::new(SrmsParams::with_payload_scale(cfg.beta_t))?;
    let ctrl = MuTip::new(cfg)?;
    let mut acc = [Acc::default(); CONVENTIONS.len()];
    let mut max_psi2 = [0.0f64; 2];
    let n = (cfg.t_final_s / STEP_S).round() as usize;
    let mut observe = |k: usize, q: &VecQ, qd: &VecQ| {
        let t = k as f64 * STEP_S;
        let w = if k == 0 || k == n { 0.5 } else { 1.0 } * STEP_S;
        let (th, thd) = ctrl.desired_joints(t);
        let (mut q_d, mut qd_d) = (VecQ::zeros(), VecQ::zeros());
        for i in 0..6 {
            q_d[i] = th[i];
            qd_d[i] = thd[i];
        }
        let (m, d) = (motion(&plant, q, qd), motion(&plant, &q_d, &qd_d));
        max_psi2[0] = max_psi2[0].max(euler321(&m.rot)[1].abs());
        max_psi2[1] = max_psi2[1].max(euler321(&m.rot.transpose())[1].abs());
        for (a, c) in acc.iter_mut().zip(CONVENTIONS) {
            a.add(w, &sample(c, &m, &d));
        }
    };
    let (r, _, _) = run_case_observed(
        name,
        cfg,
        ControllerTiming::Continuous,
        STEP_S,
        &mut observe,
    )?;
    let paper = PAPER_TABLE2
        .iter()
        .find(|(c, b, _)| *c == name && (*b - cfg.beta_t).abs() < 1e-12)
        .map_or([None; 4], |p| [p.2[0], p.2[1], p.2[2], p.2[3]]);
    let figures = CONVENTIONS
        .iter()
        .zip(acc.iter())
        .map(|(c, a)| {
            let f = a.figures(*c == Convention::NormalisedByMax);
            (*c, if r.stable { f } else { [f64::NAN; 4] })
        })
        .collect();
    Ok(ConventionRow {
        controller: name.to_string(),
        beta_t: cfg.beta_t,
        paper,
        figures,
        max_psi2_rad: max_psi2,
    })
}

impl fmt::Display for ConventionsReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Table II under the conventions the text leaves open (paper's experiment, h = {STEP_S} s): ours / paper for each measure ('-': the paper's cell is lost)"
        )?;
        let measures = ["E_t rho", "E_b rho", "E_t rho'", "E_b rho'"];
        for r in &self.rows {
            writeln!(
                f,
                "{} beta_t = {}: max |psi_2| {:.1} deg (3-2-1 of R), {:.1} deg (of R^T)",
                r.controller,
                r.beta_t,
                r.max_psi2_rad[0].to_degrees(),
                r.max_psi2_rad[1].to_degrees()
            )?;
            write!(f, "  {:<22}", "convention")?;
            for m in measures {
                write!(f, " {m:>20}")?;
            }
            writeln!(f)?;
            for (c, v) in &r.figures {
                write!(f, "  {:<22}", format!("{c:?}"))?;
                for i in 0..4 {
                    let cell = match r.paper[i] {
                        Some(p) => format!("{:.2e} x{:.2}", v[i], v[i] / p),
                        None => format!("{:.2e}    -", v[i]),
                    };
                    write!(f, " {cell:>20}")?;
                }
                writeln!(f)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rotation vector of a rotation by `a` about an axis is that axis times `a`.
    #[test]
    fn rotation_vector_inverts_an_axis_angle_rotation() {
        let axis = Vector3::new(1.0, -2.0, 0.5).normalize();
        for a in [1e-4, 0.3, 2.0] {
            let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), a);
            let v = rotation_vector(r.matrix());
            assert!((v - axis * a).norm() < 1e-9, "{a}: {v}");
        }
    }

    /// The rates of `R^T`'s Euler angles are those angles' time derivative (checked by a
    /// central difference along a rotation that turns about a fixed axis).
    #[test]
    fn euler_rates_of_the_transpose_are_their_derivative() {
        let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, 0.5, -0.8));
        let w = axis.into_inner() * 0.7;
        let rot = |t: f64| *nalgebra::Rotation3::from_axis_angle(&axis, 0.2 + 0.7 * t).matrix();
        let (t, h) = (0.4, 1e-5);
        for transpose in [false, true] {
            let (_, rates) = euler_and_rates(&rot(t), &w, transpose);
            let (a, _) = euler_and_rates(&rot(t + h), &w, transpose);
            let (b, _) = euler_and_rates(&rot(t - h), &w, transpose);
            for i in 0..3 {
                let fd = (a[i] - b[i]) / (2.0 * h);
                assert!(
                    (fd - rates[i]).abs() < 1e-6,
                    "{transpose} {i}: {fd} vs {}",
                    rates[i]
                );
            }
        }
    }
}
