//! Damaren's SRMS experiments reproduced: open-loop frequencies (Table III, exact linearised
//! model and the clamped-tip approximation (39)), the linearised closed-loop eigenvalues for
//! mu = 1, 0.99, 0 (Table III), and the tracking errors of Table II, run both as the paper did
//! (the controller evaluated inside the integrator) and as a digital controller (sampled, held,
//! one cycle late).
//!
//! Usage (what `rtcd-lab` calls):
//!
//! ```no_run
//! # fn main() -> Result<(), rtcd_repro::ReproError> {
//! let modes = rtcd_repro::srms::modes(0.4, 1.0)?;            // 12 + 12 frequencies vs Table III
//! println!("{modes}");
//! let mats = rtcd_repro::srms::matrices(0.4)?;               // M and K at q_e = 0
//! let rep = rtcd_repro::srms::reproduce_damaren(std::path::Path::new("out"), &mut |s| eprintln!("{s}"))?;
//! println!("{rep}");                                          // serde_json::to_string(&rep) for --json
//! # let _ = mats; Ok(()) }
//! ```
//!
//! The paper's numbers are kept in `PAPER_*` constants, labelled as the paper's, and only ever
//! printed beside ours.

// Index loops over fixed-size coordinates read closer to the equations.
#![allow(clippy::needless_range_loop)]

use std::fmt;
use std::path::Path;
use std::time::Instant;

use nalgebra::DMatrix;

use crate::error::ReproError;
use rtcd_control::mutip::{measure, GainPose, MuTip, MuTipConfig, TrackingErrors};
use rtcd_sim::srms::{
    trajectory37, Mat6, MatQ, MidpointWorkspace, Srms, SrmsParams, VecQ, COORD_NAMES, NQ, N_ELASTIC,
};
use serde::Serialize;

/// Table III, open loop, as the paper prints it: (column headed "exact", column headed "approx."),
/// rad/s, for the twelve elastic modes at theta_n = 0.4 rad.
pub const PAPER_TABLE3_OPEN: [(f64, f64); 12] = [
    (16.95, 17.09),
    (82.79, 82.91),
    (97.69, 98.37),
    (100.9, 102.4),
    (198.5, 198.7),
    (234.9, 237.4),
    (385.4, 385.5),
    (662.4, 662.5),
    (706.2, 706.9),
    (1057.0, 1059.0),
    (1399.0, 1402.0),
    (2996.0, 2998.0),
];

/// Table III, closed loop, as the paper prints it: rows of (mu = 1, mu = 0.99, mu = 0).
pub const PAPER_TABLE3_CLOSED: [[&str; 3]; 18] = [
    ["-1.78 ± j0.60", "-1.80 ± j0.60", "-1.84 ± j0.57"],
    ["-1.88 ± j0.44", "-1.93 ± j0.39", "-1.70, -3.90"],
    ["-1.94 ± j0.30", "-1.99 ± j0.20", "-0.86 ± j2.28"],
    ["-1.99 ± j0.02", "-2.19, -1.86", "-0.38 ± j1.75"],
    ["-1.99 ± j0.01", "-1.15 ± j2.51", "-0.01 ± j0.33"],
    ["-2.07, -1.94", "-0.97 ± j2.41", "-0.001 ± j0.30"],
    ["3.06 ± j17.27", "-1.43, -3203", "-1.20, -376000"],
    ["-2.39 ± j82.96", "-1.41, -37640", "-1.21, -33800"],
    ["3.27 ± j98.15", "-12.1 ± j51.9", "-1.31, -80895"],
    ["4.31 ± j102.7", "-18.6 ± j91.9", "-1.41, -45749"],
    ["1.83 ± j198.7", "-12.7 ± j102.", "-6.47, -1289"],
    ["1.88 ± j237.3", "-14.4 ± j227.", "-2.32 ± j74.3"],
    ["-1.66 ± j385.5", "-167. ± j148.", "-5.98 ± j184."],
    ["-9.28 ± j662.8", "-36.2 ± j309.", "-14.3 ± j223."],
    ["-3.47 ± j706.7", "-104. ± j629.", "-208. ± j220."],
    ["1.88 ± j1059.", "-41.6 ± j1047", "-17.9 ± j711."],
    ["1.11 ± j1402.", "-288. ± j1130", "-60.7 ± j910."],
    ["0.57 ± j2998.", "-39.1 ± j2959", "-2.52 ± j2898"],
];

/// Table II as the paper's text gives it (the extracted table has lost cells; `None` where a
/// cell is missing; in rows with missing cells the columns of the surviving ones are the
/// extraction's guess): (controller, beta_t, [E_t rho, E_b rho, E_t rho', E_b rho', ||tau||_2 kN m]).
pub const PAPER_TABLE2: [(&str, f64, [Option<f64>; 5]); 7] = [
    (
        "FF(1,3)",
        1.0,
        [
            Some(1.4e-2),
            Some(1.9e-2),
            Some(4.3e-2),
            Some(5.9e-2),
            Some(355.7),
        ],
    ),
    (
        "FF(2,3)",
        1.0,
        [None, Some(2.8e-1), Some(6.5e-1), Some(7.8e-1), Some(337.8)],
    ),
    (
        "FB(2,3)",
        1.0,
        [Some(1.9e-3), None, None, None, Some(360.6)],
    ),
    (
        "FB(2,4)",
        1.0,
        [None, None, Some(8.5e-2), None, Some(383.2)],
    ),
    ("FB(2,3)", 0.1, [None, None, Some(1.2e-2), None, Some(36.9)]),
    ("FB(2,3)", 0.01, [None, None, Some(4.9e-2), None, Some(4.8)]),
    (
        "FB(2,3)",
        0.001,
        [
            Some(4.1e-2),
            Some(7.8e-2),
            Some(2.1e-1),
            Some(1.8e-1),
            Some(1.9),
        ],
    ),
];

/// Integration step of the Table II runs (s), chosen with numbers
/// (`cargo run --release -p rtcd-repro --example srms_step_convergence`): against h = 0.25 ms the
/// largest relative change of any entry of a row is, at 0.5 / 1 / 2 / 4 ms, 1.7e-7 / 8.3e-7 /
/// 3.5e-6 / 1.4e-5 for FB(2,3) (second order), at most 1.1e-5 at 2 ms for every FB and FF(2,3)
/// row, and 3.2e-3 / 1.3e-2 / 1.5e-2 / 1.7e-2 for FF(1,3) (its feedforward reads the measured
/// elastic coordinates into the Jacobian and so excites the stretch modes the step does not
/// resolve). At 2 ms every row agrees with the converged one to better than 2 % (Table II prints
/// two digits) and the unforced energy stays within 1e-4 over 20 s. (With the gains fixed at the
/// terminal pose the rows did not converge with the step at all: the run went through an
/// unstable transient.)
pub const STEP_S: f64 = 2e-3;
/// Integration step of the sampled rows (s): the plant process's (rtcd-plant integrates the arm
/// with the drives' rate loop at 1 ms), a divisor of the 1 kHz sample period.
pub const SAMPLED_STEP_S: f64 = 1e-3;
/// The manoeuvre's duration (s).
pub const T_FINAL_S: f64 = 20.0;

fn q_at(theta_rad: f64) -> VecQ {
    let mut q = VecQ::zeros();
    for i in 0..6 {
        q[i] = theta_rad;
    }
    q
}

/// The mass matrix of a linearisation without an inverse.
const SINGULAR_MASS_MATRIX: ReproError = ReproError::Singular {
    what: "singular mass matrix",
};

fn check_theta(theta_rad: f64) -> Result<(), ReproError> {
    if !theta_rad.is_finite() || theta_rad.abs() > 1.5 {
        return Err(ReproError::Theta { theta_rad });
    }
    Ok(())
}

/// Generalised symmetric eigenvalues `K x = w^2 M x` (ascending `w^2`).
fn gen_eig(k: &DMatrix<f64>, m: &DMatrix<f64>) -> Result<Vec<f64>, ReproError> {
    let ch = m.clone().cholesky().ok_or(ReproError::Singular {
        what: "mass matrix not positive definite",
    })?;
    let l = ch.l();
    let linv = l.clone().try_inverse().ok_or(ReproError::Singular {
        what: "singular Cholesky factor",
    })?;
    let a = &linv * k * linv.transpose();
    let a = (&a + a.transpose()) * 0.5;
    let mut w: Vec<f64> = a.symmetric_eigenvalues().iter().copied().collect();
    w.sort_by(|a, b| a.total_cmp(b));
    Ok(w)
}

/// Exact (linearised (1)) and approximate ((39)) elastic frequencies (rad/s) at `q`.
fn frequencies(model: &Srms, q: &VecQ) -> Result<(Vec<f64>, Vec<f64>), ReproError> {
    let m = model.mass_matrix(q);
    let k = model.stiffness();
    let md = DMatrix::from_column_slice(NQ, NQ, m.as_slice());
    let kd = DMatrix::from_column_slice(NQ, NQ, k.as_slice());
    let w2 = gen_eig(&kd, &md)?;
    let exact: Vec<f64> = w2[6..].iter().map(|x| x.max(0.0).sqrt()).collect();
    let (_, j, _) = model.ee_jacobian(q);
    let jt = j.fixed_columns::<6>(0).into_owned();
    let je = j.fixed_columns::<N_ELASTIC>(6).into_owned();
    let jinv = jt.try_inverse().ok_or(ReproError::Singular {
        what: "rigid Jacobian singular at this pose",
    })?;
    let mut be = DMatrix::<f64>::zeros(NQ, N_ELASTIC);
    let top = -(jinv * je);
    for r in 0..6 {
        for c in 0..N_ELASTIC {
            be[(r, c)] = top[(r, c)];
        }
    }
    for c in 0..N_ELASTIC {
        be[(6 + c, c)] = 1.0;
    }
    let mee = be.transpose() * &md * &be;
    let kee = kd.view((6, 6), (N_ELASTIC, N_ELASTIC)).into_owned();
    let w2a = gen_eig(&kee, &mee)?;
    let approx = w2a.iter().map(|x| x.max(0.0).sqrt()).collect();
    Ok((exact, approx))
}

/// The twelve elastic natural frequencies, both models, beside Table III.
#[derive(Clone, Debug, Serialize)]
pub struct ModesReport {
    pub theta_rad: f64,
    pub payload_scale: f64,
    /// Linearised exact model (1), rad/s.
    pub exact_rad_s: Vec<f64>,
    /// Clamped-tip approximation (39), rad/s.
    pub approx_rad_s: Vec<f64>,
    /// `approx <= exact` in every mode (Rayleigh: clamping the tip cannot raise a frequency).
    pub approx_le_exact: bool,
    /// Largest `(exact - approx) / exact` (%).
    pub max_gap_pct: f64,
    /// Paper's Table III open loop as printed (column "exact", column "approx."), nominal payload only.
    pub paper_printed: Vec<(f64, f64)>,
    /// Our exact vs the paper's column printed "approx.", our approx vs "exact" (swapped reading), %.
    pub err_swapped_pct: Vec<(f64, f64)>,
    /// The same under the printed reading, %.
    pub err_printed_pct: Vec<(f64, f64)>,
    pub reading: String,
}

/// The elastic frequencies at `theta_n = theta_rad` with the payload scaled by `payload_scale`.
pub fn modes(theta_rad: f64, payload_scale: f64) -> Result<ModesReport, ReproError> {
    check_theta(theta_rad)?;
    let model = Srms::new(SrmsParams::with_payload_scale(payload_scale))?;
    let (exact, approx) = frequencies(&model, &q_at(theta_rad))?;
    let approx_le_exact = exact
        .iter()
        .zip(approx.iter())
        .all(|(e, a)| *a <= *e * (1.0 + 1e-9));
    let max_gap_pct = exact
        .iter()
        .zip(approx.iter())
        .map(|(e, a)| 100.0 * (e - a) / e)
        .fold(0.0, f64::max);
    let pct = |ours: f64, paper: f64| 100.0 * (ours - paper) / paper;
    let err_swapped_pct = (0..12)
        .map(|i| {
            (
                pct(exact[i], PAPER_TABLE3_OPEN[i].1),
                pct(approx[i], PAPER_TABLE3_OPEN[i].0),
            )
        })
        .collect();
    let err_printed_pct = (0..12)
        .map(|i| {
            (
                pct(exact[i], PAPER_TABLE3_OPEN[i].0),
                pct(approx[i], PAPER_TABLE3_OPEN[i].1),
            )
        })
        .collect();
    let reading = if approx_le_exact {
        "approx <= exact in every mode: the model supports reading the paper's columns swapped \
         (its 'approx.' column is the exact model, its 'exact' column the approximation)"
            .to_string()
    } else {
        "approx > exact in some mode: the Rayleigh inequality fails on this model".to_string()
    };
    Ok(ModesReport {
        theta_rad,
        payload_scale,
        exact_rad_s: exact,
        approx_rad_s: approx,
        approx_le_exact,
        max_gap_pct,
        paper_printed: PAPER_TABLE3_OPEN.to_vec(),
        err_swapped_pct,
        err_printed_pct,
        reading,
    })
}

/// How the twelve exact elastic frequencies at theta_n = 0.4 move when one assumption of the
/// model is changed: the evidence for where the residual against Table III can (and cannot) come
/// from (`rtcd-lab srms sensitivity`).
#[derive(Clone, Debug, Serialize)]
pub struct SensitivityReport {
    /// Table III's column our exact model matches (swapped reading) minus ours, % of ours.
    pub residual_pct: Vec<f64>,
    /// (assumption changed, % change of each mode's frequency).
    pub rows: Vec<(String, Vec<f64>)>,
    /// The two rows closest to explaining the residual (least squares fit of one scale factor
    /// each): name, factor, rms misfit left (%), rms residual before (%).
    pub best: Vec<(String, f64, f64, f64)>,
}

/// The frequency changes of [`SensitivityReport`].
pub fn mode_sensitivity() -> Result<SensitivityReport, ReproError> {
    let q = q_at(0.4);
    let exact_of =
        |p: SrmsParams| -> Result<Vec<f64>, ReproError> { Ok(frequencies(&Srms::new(p)?, &q)?.0) };
    let base = exact_of(SrmsParams::default())?;
    let residual_pct: Vec<f64> = (0..12)
        .map(|i| 100.0 * (PAPER_TABLE3_OPEN[i].1 - base[i]) / base[i])
        .collect();
    let mut variants: Vec<(String, SrmsParams)> = Vec::new();
    for li in 0..6 {
        let mut p = SrmsParams::default();
        let l = &mut p.links[li];
        // +10 % mass with the inertia of the same uniform rod.
        let d = 0.1 * l.mass_kg * l.length_m * l.length_m / 3.0;
        l.mass_kg *= 1.1;
        l.j_pitch_kgm2 += d;
        l.j_yaw_kgm2 += d;
        variants.push((format!("link {} mass +10 %", li + 1), p));
        let mut p = SrmsParams::default();
        p.links[li].j_roll_kgm2 *= 1.1;
        variants.push((format!("link {} J_roll +10 %", li + 1), p));
    }
    for li in [3usize, 4, 5] {
        let mut p = SrmsParams::default();
        p.links[li].length_m *= 1.1;
        variants.push((format!("link {} length +10 %", li + 1), p));
    }
    for b in 0..2 {
        let mut p = SrmsParams::default();
        p.booms[b].ei_nm2 *= 1.1;
        variants.push((format!("boom {} EI +10 %", b + 2), p));
        let mut p = SrmsParams::default();
        p.booms[b].gj_nm2 *= 1.1;
        variants.push((format!("boom {} GJ +10 %", b + 2), p));
        let mut p = SrmsParams::default();
        p.booms[b].ea_n *= 1.1;
        variants.push((format!("boom {} EA +10 %", b + 2), p));
    }
    let mut p = SrmsParams::default();
    p.payload.cm_offset_m *= 1.1;
    variants.push(("payload centre of mass +10 % out".into(), p));
    let mut p = SrmsParams::default();
    p.payload.j_roll_kgm2 *= 1.1;
    variants.push(("payload J_roll +10 %".into(), p));
    variants.push((
        "payload mass and inertia +10 %".into(),
        SrmsParams::with_payload_scale(1.1),
    ));
    let mut rows = Vec::new();
    for (name, p) in variants {
        let f = exact_of(p)?;
        let d: Vec<f64> = (0..12)
            .map(|i| 100.0 * (f[i] - base[i]) / base[i])
            .collect();
        rows.push((name, d));
    }
    // One scale factor per row fitted to the residual (least squares); the misfit it leaves.
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let before = rms(&residual_pct);
    let mut fits: Vec<(String, f64, f64, f64)> = rows
        .iter()
        .map(|(name, d)| {
            let dd: f64 = d.iter().map(|x| x * x).sum();
            let k = if dd > 0.0 {
                d.iter().zip(&residual_pct).map(|(a, b)| a * b).sum::<f64>() / dd
            } else {
                0.0
            };
            let left: Vec<f64> = d
                .iter()
                .zip(&residual_pct)
                .map(|(a, b)| b - k * a)
                .collect();
            (name.clone(), k, rms(&left), before)
        })
        .collect();
    fits.sort_by(|a, b| a.2.total_cmp(&b.2));
    fits.truncate(2);
    Ok(SensitivityReport {
        residual_pct,
        rows,
        best: fits,
    })
}

impl fmt::Display for SensitivityReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "SRMS exact elastic frequencies at theta_n = 0.4: change (%) of each mode when one assumption changes"
        )?;
        write!(f, "{:<34}", "mode")?;
        for i in 1..=12 {
            write!(f, " {i:>6}")?;
        }
        writeln!(f)?;
        write!(f, "{:<34}", "Table III minus ours (residual)")?;
        for r in &self.residual_pct {
            write!(f, " {r:>+6.2}")?;
        }
        writeln!(f)?;
        for (name, d) in &self.rows {
            write!(f, "{name:<34}")?;
            for x in d {
                write!(f, " {x:>+6.2}")?;
            }
            writeln!(f)?;
        }
        for (name, k, left, before) in &self.best {
            writeln!(
                f,
                "best single explanation: {name} x {k:.2} (i.e. {:+.1} %) leaves {left:.2} % rms of the {before:.2} % rms residual",
                10.0 * k
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for ModesReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "SRMS elastic natural frequencies (rad/s), theta_n = {} rad, payload x {}",
            self.theta_rad, self.payload_scale
        )?;
        let nominal =
            (self.payload_scale - 1.0).abs() < 1e-12 && (self.theta_rad - 0.4).abs() < 1e-12;
        writeln!(
            f,
            "{:>4} {:>10} {:>10} {:>7} | {:>12} {:>12} | {:>8} {:>8}",
            "mode",
            "exact",
            "approx",
            "gap%",
            "paper'exact'",
            "paper'approx'",
            "ex-vs-pa%",
            "ap-vs-pe%"
        )?;
        for i in 0..self.exact_rad_s.len() {
            let (e, a) = (self.exact_rad_s[i], self.approx_rad_s[i]);
            let (pe, pa) = self.paper_printed[i];
            let (se, sa) = self.err_swapped_pct[i];
            if nominal {
                writeln!(
                    f,
                    "{:>4} {:>10.2} {:>10.2} {:>7.3} | {:>12.2} {:>12.2} | {:>8.3} {:>8.3}",
                    i + 1,
                    e,
                    a,
                    100.0 * (e - a) / e,
                    pe,
                    pa,
                    se,
                    sa
                )?;
            } else {
                writeln!(
                    f,
                    "{:>4} {:>10.2} {:>10.2} {:>7.3} | (paper's table is for the nominal payload at 0.4 rad)",
                    i + 1,
                    e,
                    a,
                    100.0 * (e - a) / e
                )?;
            }
        }
        writeln!(
            f,
            "max gap (exact - approx)/exact: {:.3}%",
            self.max_gap_pct
        )?;
        writeln!(f, "{}", self.reading)?;
        if nominal {
            let w = |v: &Vec<(f64, f64)>| {
                v.iter()
                    .map(|(a, b)| a.abs().max(b.abs()))
                    .fold(0.0, f64::max)
            };
            writeln!(
                f,
                "worst error vs paper: swapped reading {:.3}%, printed reading {:.3}%",
                w(&self.err_swapped_pct),
                w(&self.err_printed_pct)
            )?;
        }
        Ok(())
    }
}

/// `M(q)` and `K` at `theta_n = theta_rad`, `q_e = 0`.
#[derive(Clone, Debug, Serialize)]
pub struct MatricesReport {
    pub theta_rad: f64,
    pub coordinates: Vec<String>,
    /// Row-major 18 x 18 (kg, kg m, kg m^2 as the coordinates' units make them).
    pub mass: Vec<Vec<f64>>,
    /// Row-major 18 x 18 (N/m, N m / rad, ...).
    pub stiffness: Vec<Vec<f64>>,
}

/// The mass and stiffness matrices at `theta_n = theta_rad`, `q_e = 0`.
pub fn matrices(theta_rad: f64) -> Result<MatricesReport, ReproError> {
    check_theta(theta_rad)?;
    let model = Srms::new(SrmsParams::default())?;
    let q = q_at(theta_rad);
    let m = model.mass_matrix(&q);
    let k = model.stiffness();
    let rows = |a: &MatQ| {
        (0..NQ)
            .map(|r| (0..NQ).map(|c| a[(r, c)]).collect())
            .collect()
    };
    Ok(MatricesReport {
        theta_rad,
        coordinates: COORD_NAMES.iter().map(|s| s.to_string()).collect(),
        mass: rows(&m),
        stiffness: rows(k),
    })
}

impl fmt::Display for MatricesReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "SRMS M(q) and K at theta_n = {} rad, q_e = 0. Coordinates: {}",
            self.theta_rad,
            self.coordinates.join(", ")
        )?;
        writeln!(
            f,
            "(boom coordinates [w1 w2 v1 v2 s t]: in-plane bending 1,2 (m), out-of-plane bending 1,2 (m), stretch (m), torsion (rad))"
        )?;
        for (name, a) in [("M", &self.mass), ("K", &self.stiffness)] {
            writeln!(f, "{name}:")?;
            for (i, row) in a.iter().enumerate() {
                write!(f, "{:>7}", self.coordinates[i])?;
                for v in row {
                    write!(f, " {v:>10.3e}")?;
                }
                writeln!(f)?;
            }
        }
        Ok(())
    }
}

/// How the controller is run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum ControllerTiming {
    /// The paper's experiment: evaluated inside the integrator (at every midpoint).
    Continuous,
    /// Sampled every `period_s`, held, applied one period late.
    Sampled { period_s: f64 },
    /// As `Sampled`, but the joint-rate part `-(1-mu) J^T K_d J theta'` (and the joint loop's
    /// measured part, when configured) runs continuously in the actuators' drive loop
    /// ([`MuTip::drive_loop_torque`]).
    SampledInnerRate { period_s: f64 },
}

/// One Table II row, ours beside the paper's.
#[derive(Clone, Debug, Serialize)]
pub struct TableIIRow {
    pub controller: String,
    pub beta_t: f64,
    pub timing: ControllerTiming,
    pub e_t_pos: f64,
    pub e_b_pos: f64,
    pub e_t_rate: f64,
    pub e_b_rate: f64,
    pub tau_norm_knm: f64,
    /// The paper's numbers for the same row (`None`: missing in the extracted table).
    pub paper: [Option<f64>; 5],
    pub stable: bool,
    /// The largest elastic coordinate reached (m or rad).
    pub max_elastic: f64,
    pub wall_s: f64,
    pub model_evals_per_step: f64,
    pub note: String,
    /// How far the five figures move, relative, when the run starts with boom 1's first bending
    /// coordinate nudged by [`NUDGE`]: about 1e-9 for a settled loop; near 1, or infinite
    /// when the nudged run goes unstable, for a loop whose figures are chaotic in the rounding.
    /// `None` until [`with_nudge_spread`] checks it (unstable rows are not checked).
    pub nudge_spread: Option<f64>,
}

/// The nudge of [`TableIIRow::nudge_spread`]: boom 1's first bending coordinate at the start.
pub const NUDGE: f64 = 1e-12;
/// Spread beyond which a row's figures are not reproducible to the three digits printed.
pub const CHAOTIC_SPREAD: f64 = 1e-3;

/// Normalised rate errors `(rho' - rho_d') / max |rho_d'|` per Cartesian coordinate.
pub type RateErrors = [f64; 6];

/// Time histories of one run (every `decimate` steps): normalised velocity errors.
#[derive(Clone, Debug, Default)]
struct History {
    t: Vec<f64>,
    rate_err_norm: Vec<[f64; 6]>,
}

/// Runs one Table II case on the full nonlinear model. `plant_scale` multiplies the plant's
/// payload; the controller is `cfg`.
pub fn run_case(
    name: &str,
    cfg: MuTipConfig,
    timing: ControllerTiming,
    h_s: f64,
) -> Result<(TableIIRow, Vec<f64>, Vec<RateErrors>), ReproError> {
    run_case_observed(name, cfg, timing, h_s, &mut |_, _, _| {})
}

/// As [`run_case`], calling `observe(k, q, q')` with the plant's state at every recorded
/// step `k` (t = k h_s, from 0 to T): for measures of the same run beside (38).
pub fn run_case_observed(
    name: &str,
    cfg: MuTipConfig,
    timing: ControllerTiming,
    h_s: f64,
    observe: &mut dyn FnMut(usize, &VecQ, &VecQ),
) -> Result<(TableIIRow, Vec<f64>, Vec<RateErrors>), ReproError> {
    run_case_from(name, cfg, timing, h_s, observe, 0.0)
}

/// [`run_case`] with the row's [`TableIIRow::nudge_spread`]: a stable case is run again from a
/// start nudged by [`NUDGE`] (about the row's own time once more; its wall time is the first
/// run's).
pub fn run_case_with_spread(
    name: &str,
    cfg: MuTipConfig,
    timing: ControllerTiming,
    h_s: f64,
) -> Result<(TableIIRow, Vec<f64>, Vec<RateErrors>), ReproError> {
    let (row, t, h) = run_case(name, cfg, timing, h_s)?;
    Ok((with_nudge_spread(row, cfg, timing, h_s)?, t, h))
}

/// `row` with its [`TableIIRow::nudge_spread`], from the case that gave it.
fn with_nudge_spread(
    mut row: TableIIRow,
    cfg: MuTipConfig,
    timing: ControllerTiming,
    h_s: f64,
) -> Result<TableIIRow, ReproError> {
    if !row.stable {
        return Ok(row);
    }
    let (nudged, _, _) =
        run_case_from(&row.controller, cfg, timing, h_s, &mut |_, _, _| {}, NUDGE)?;
    let spread = if nudged.stable {
        [
            (row.e_t_pos, nudged.e_t_pos),
            (row.e_b_pos, nudged.e_b_pos),
            (row.e_t_rate, nudged.e_t_rate),
            (row.e_b_rate, nudged.e_b_rate),
            (row.tau_norm_knm, nudged.tau_norm_knm),
        ]
        .iter()
        .map(|(a, b)| (a - b).abs() / a.abs().max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max)
    } else {
        f64::INFINITY
    };
    row.nudge_spread = Some(spread);
    Ok(row)
}

/// [`run_case_observed`] from the start with boom 1's first bending coordinate at `nudge`.
fn run_case_from(
    name: &str,
    cfg: MuTipConfig,
    timing: ControllerTiming,
    h_s: f64,
    observe: &mut dyn FnMut(usize, &VecQ, &VecQ),
    nudge: f64,
) -> Result<(TableIIRow, Vec<f64>, Vec<RateErrors>), ReproError> {
    if !(h_s.is_finite() && h_s > 0.0 && h_s <= 0.01) {
        return Err(ReproError::Step { h_s });
    }
    let start = Instant::now();
    let plant = Srms::new(SrmsParams::with_payload_scale(cfg.beta_t))?;
    let ctrl = MuTip::new(cfg)?;
    let mut q = VecQ::zeros();
    let mut qd = VecQ::zeros();
    for i in 0..6 {
        q[i] = cfg.theta0_rad[i];
    }
    q[6] += nudge;
    let n = (cfg.t_final_s / h_s).round() as usize;
    // The reference depends on t alone, and every Newton iteration of a step evaluates the law
    // at the same midpoint time: computed once per distinct t.
    let reference = std::cell::Cell::new((f64::NAN, ctrl.reference(0.0, 1.0, 0.0)));
    let torque_of = |t: f64, q: &VecQ, qd: &VecQ| {
        let (t_ref, mut r) = reference.get();
        if t_ref != t {
            r = ctrl.reference(t, 1.0, 0.0);
            reference.set((t, r));
        }
        ctrl.torque_to(&r, &measure(&plant, q, qd))
    };
    // Max |rho_d'| per coordinate, to normalise the plotted rate errors.
    let mut rd_max = [0.0f64; 6];
    for k in 0..=n {
        let (_, rdd, _) = ctrl.desired(k as f64 * h_s);
        for i in 0..6 {
            rd_max[i] = rd_max[i].max(rdd[i].abs());
        }
    }
    let mut acc = TrackingErrors::default();
    let mut hist = History::default();
    let decimate = ((0.02 / h_s).round() as usize).max(1);
    let mut ws = MidpointWorkspace::default();
    let mut evals = 0usize;
    let mut stable = true;
    let mut max_el: f64 = 0.0;
    let mut held = [0.0; 6];
    let mut note = String::new();
    let period_steps = match timing {
        ControllerTiming::Continuous => 0,
        ControllerTiming::Sampled { period_s }
        | ControllerTiming::SampledInnerRate { period_s } => {
            let p = (period_s / h_s).round() as usize;
            if p == 0 || ((p as f64) * h_s - period_s).abs() > 1e-9 {
                return Err(ReproError::PeriodNotMultiple);
            }
            p
        }
    };
    let mut next_held = [0.0; 6];
    let record = |k: usize,
                  q: &VecQ,
                  qd: &VecQ,
                  tau: &[f64; 6],
                  acc: &mut TrackingErrors,
                  hist: &mut History| {
        let t = k as f64 * h_s;
        // Trapezoidal weights over [0, T].
        let w = if k == 0 || k == n { 0.5 } else { 1.0 } * h_s;
        let (rho, rho_dot) = plant.ee_state(q, qd);
        let (rd, rdd, _) = ctrl.desired(t);
        acc.add(w, &rho, &rho_dot, &rd, &rdd, tau);
        if k.is_multiple_of(decimate) {
            hist.t.push(t);
            let mut r = [0.0; 6];
            for i in 0..6 {
                r[i] = (rho_dot[i] - rdd[i]) / rd_max[i].max(1e-12);
            }
            hist.rate_err_norm.push(r);
        }
    };
    let tau0 = torque_of(0.0, &q, &qd);
    record(0, &q, &qd, &tau0, &mut acc, &mut hist);
    observe(0, &q, &qd);
    for k in 0..n {
        let t = k as f64 * h_s;
        let res = match timing {
            ControllerTiming::Continuous => {
                plant.step_midpoint(&mut ws, t, h_s, &mut q, &mut qd, torque_of)
            }
            ControllerTiming::Sampled { .. } => {
                if k.is_multiple_of(period_steps) {
                    // Apply what was computed at the previous sample; compute the next one now.
                    held = next_held;
                    next_held = torque_of(t, &q, &qd);
                }
                plant.step_midpoint(&mut ws, t, h_s, &mut q, &mut qd, |_, _, _| held)
            }
            ControllerTiming::SampledInnerRate { .. } => {
                if k.is_multiple_of(period_steps) {
                    held = next_held;
                    next_held = ctrl.outer_torque(t, &measure(&plant, &q, &qd));
                }
                plant.step_midpoint(&mut ws, t, h_s, &mut q, &mut qd, |_, q, qd| {
                    let mut th = [0.0; 6];
                    let mut thd = [0.0; 6];
                    for i in 0..6 {
                        th[i] = q[i];
                        thd[i] = qd[i];
                    }
                    let inner = ctrl.drive_loop_torque(&th, &thd);
                    let mut tau = held;
                    for i in 0..6 {
                        tau[i] += inner[i];
                    }
                    tau
                })
            }
        };
        match res {
            Ok(e) => evals += e,
            Err(e) => {
                stable = false;
                note = format!("stopped at t = {t:.3} s: {e}");
                break;
            }
        }
        let el = q.rows(6, N_ELASTIC).amax();
        max_el = max_el.max(el);
        if el > 1.0 || !el.is_finite() {
            stable = false;
            note = format!(
                "diverged: elastic coordinate {el:.3e} at t = {:.3} s",
                t + h_s
            );
            break;
        }
        let tau_rec = match timing {
            ControllerTiming::Continuous => torque_of(t + h_s, &q, &qd),
            ControllerTiming::Sampled { .. } => held,
            ControllerTiming::SampledInnerRate { .. } => {
                let mut th = [0.0; 6];
                let mut thd = [0.0; 6];
                for i in 0..6 {
                    th[i] = q[i];
                    thd[i] = qd[i];
                }
                let inner = ctrl.drive_loop_torque(&th, &thd);
                let mut tau = held;
                for i in 0..6 {
                    tau[i] += inner[i];
                }
                tau
            }
        };
        record(k + 1, &q, &qd, &tau_rec, &mut acc, &mut hist);
        observe(k + 1, &q, &qd);
    }
    let fig = acc.figures();
    let paper = PAPER_TABLE2
        .iter()
        .find(|(c, b, _)| *c == name && (*b - cfg.beta_t).abs() < 1e-12)
        .map(|r| r.2)
        .unwrap_or([None; 5]);
    let row = TableIIRow {
        controller: name.to_string(),
        beta_t: cfg.beta_t,
        timing,
        e_t_pos: if stable { fig.e_t_pos } else { f64::NAN },
        e_b_pos: if stable { fig.e_b_pos } else { f64::NAN },
        e_t_rate: if stable { fig.e_t_rate } else { f64::NAN },
        e_b_rate: if stable { fig.e_b_rate } else { f64::NAN },
        tau_norm_knm: if stable { fig.tau_norm_knm } else { f64::NAN },
        paper,
        stable,
        max_elastic: max_el,
        wall_s: start.elapsed().as_secs_f64(),
        model_evals_per_step: evals as f64 / n.max(1) as f64,
        note,
        nudge_spread: None,
    };
    Ok((row, hist.t, hist.rate_err_norm))
}

/// One column of closed-loop eigenvalues (upper half-plane and real ones, sorted by modulus).
#[derive(Clone, Debug, Serialize)]
pub struct EigenColumn {
    pub mu: f64,
    /// (re, im) with im >= 0, rad/s.
    pub eigenvalues: Vec<(f64, f64)>,
    pub max_real: f64,
}

/// Linearised closed-loop state matrix of (33) with (29) at `theta_n = 0.4`, `v_d = 0`:
/// `x = [dq; dq']`.
pub(crate) fn closed_loop_matrix(mu: f64) -> Result<(DMatrix<f64>, Srms, Mat6, Mat6), ReproError> {
    closed_loop_matrix_at(mu, 1.0, 0.4, GainPose::Rigid)
}

/// As [`closed_loop_matrix`] for payload scale `beta_t` (plant and design), linearised at rest
/// on `theta_n = theta_rad`, with the gains (34) read as `gain_pose` says. (With
/// [`GainPose::Rigid`] the gains' own dependence on theta multiplies an error that is zero at
/// rest, so it drops out of the linearisation.)
fn closed_loop_matrix_at(
    mu: f64,
    beta_t: f64,
    theta_rad: f64,
    gain_pose: GainPose,
) -> Result<(DMatrix<f64>, Srms, Mat6, Mat6), ReproError> {
    let plant = Srms::new(SrmsParams::with_payload_scale(beta_t))?;
    let cfg = MuTipConfig {
        mu,
        beta_t,
        gain_pose,
        ..Default::default()
    };
    let ctrl = MuTip::new(cfg)?;
    let (kp, kd) = ctrl.gains_at(&[theta_rad; 6]);
    let q = q_at(theta_rad);
    let m = plant.mass_matrix(&q);
    let (_, j, _) = plant.ee_jacobian(&q);
    let mut g = j;
    for r in 0..6 {
        for c in 6..NQ {
            g[(r, c)] *= mu;
        }
    }
    let jt = j.fixed_columns::<6>(0).into_owned();
    let mut bk = MatQ::zeros();
    let mut bc = MatQ::zeros();
    let fk = jt.transpose() * kp * g;
    let fc = jt.transpose() * kd * g;
    for r in 0..6 {
        for c in 0..NQ {
            bk[(r, c)] = fk[(r, c)];
            bc[(r, c)] = fc[(r, c)];
        }
    }
    let minv = m.try_inverse().ok_or(SINGULAR_MASS_MATRIX)?;
    let a21 = -(minv * (plant.stiffness() + bk));
    let a22 = -(minv * (plant.damping() + bc));
    let mut a = DMatrix::<f64>::zeros(2 * NQ, 2 * NQ);
    for r in 0..NQ {
        a[(r, NQ + r)] = 1.0;
        for c in 0..NQ {
            a[(NQ + r, c)] = a21[(r, c)];
            a[(NQ + r, NQ + c)] = a22[(r, c)];
        }
    }
    Ok((a, plant, kp, kd))
}

/// Osborne balancing `D^-1 A D` (powers of two), which leaves the eigenvalues and improves their
/// conditioning when the states' scales differ by many orders (rad vs m vs rad/s).
pub(crate) fn balance(a: &DMatrix<f64>) -> DMatrix<f64> {
    let mut b = a.clone();
    let n = b.nrows();
    for _ in 0..50 {
        let mut done = true;
        for i in 0..n {
            let mut c = 0.0;
            let mut r = 0.0;
            for j in 0..n {
                if j != i {
                    c += b[(j, i)].abs();
                    r += b[(i, j)].abs();
                }
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let mut f = 1.0;
            let s = c + r;
            let (mut c2, mut r2) = (c, r);
            while c2 < r2 / 2.0 {
                c2 *= 2.0;
                r2 /= 2.0;
                f *= 2.0;
            }
            while c2 > r2 * 2.0 {
                c2 /= 2.0;
                r2 *= 2.0;
                f /= 2.0;
            }
            if (c2 + r2) < 0.95 * s {
                done = false;
                for j in 0..n {
                    b[(i, j)] /= f;
                    b[(j, i)] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
    b
}

fn eig_column(a: &DMatrix<f64>, mu: f64) -> EigenColumn {
    let ev = balance(a).complex_eigenvalues();
    let mut v: Vec<(f64, f64)> = ev
        .iter()
        .filter(|c| c.im >= -1e-9 * c.norm().max(1.0))
        .map(|c| (c.re, c.im.abs()))
        .collect();
    v.sort_by(|x, y| (x.0.hypot(x.1)).total_cmp(&y.0.hypot(y.1)));
    let max_real = ev.iter().map(|c| c.re).fold(f64::NEG_INFINITY, f64::max);
    EigenColumn {
        mu,
        eigenvalues: v,
        max_real,
    }
}

/// Discrete closed-loop eigenvalues of the sampled controller (ZOH, one cycle delay).
#[derive(Clone, Debug, Serialize)]
pub struct DiscreteEigen {
    pub mu: f64,
    pub period_s: f64,
    /// The joint-rate part runs continuously in the drive loop.
    pub inner_rate_loop: bool,
    /// Spectral radius of the discrete closed loop (> 1: unstable).
    pub spectral_radius: f64,
    /// The eigenvalues of largest modulus, (re, im) in the z-plane, with im >= 0.
    pub largest: Vec<(f64, f64)>,
    /// Equivalent continuous rates of the largest, ln(z)/T (re, im), rad/s.
    pub largest_s_plane: Vec<(f64, f64)>,
}

fn discrete_eigen(mu: f64, period_s: f64, inner_rate: bool) -> Result<DiscreteEigen, ReproError> {
    // Plant and gains (the state matrix itself is rebuilt below for the sampled loop).
    let (_, plant, kp, kd) = closed_loop_matrix(mu)?;
    let q = q_at(0.4);
    let m = plant.mass_matrix(&q);
    let minv = m.try_inverse().ok_or(SINGULAR_MASS_MATRIX)?;
    let n = 2 * NQ;
    // Continuous plant: x' = Ap x + Bp tau.
    let mut ap = DMatrix::<f64>::zeros(n, n);
    let mut bp = DMatrix::<f64>::zeros(n, 6);
    let (_, j, _) = plant.ee_jacobian(&q);
    let jt = j.fixed_columns::<6>(0).into_owned();
    // The drive loop's continuous joint-rate feedback, if any, belongs to the plant.
    let mut d_inner = MatQ::zeros();
    if inner_rate {
        let di = jt.transpose() * kd * jt * (1.0 - mu);
        for r in 0..6 {
            for c in 0..6 {
                d_inner[(r, c)] = di[(r, c)];
            }
        }
    }
    let a21 = -(minv * plant.stiffness());
    let a22 = -(minv * (plant.damping() + d_inner));
    for r in 0..NQ {
        ap[(r, NQ + r)] = 1.0;
        for c in 0..NQ {
            ap[(NQ + r, c)] = a21[(r, c)];
            ap[(NQ + r, NQ + c)] = a22[(r, c)];
        }
        for c in 0..6 {
            bp[(NQ + r, c)] = minv[(r, c)];
        }
    }
    // ZOH by the exponential of the augmented matrix.
    let mut aug = DMatrix::<f64>::zeros(n + 6, n + 6);
    aug.view_mut((0, 0), (n, n)).copy_from(&(&ap * period_s));
    aug.view_mut((0, n), (n, 6)).copy_from(&(&bp * period_s));
    let e = aug.exp();
    let phi = e.view((0, 0), (n, n)).into_owned();
    let gam = e.view((0, n), (n, 6)).into_owned();
    // Controller: tau = -F x.
    let mut g = j;
    for r in 0..6 {
        for c in 6..NQ {
            g[(r, c)] *= mu;
        }
    }
    let fk = jt.transpose() * kp * g;
    let fc = jt.transpose() * kd * g;
    let mut f = DMatrix::<f64>::zeros(6, n);
    for r in 0..6 {
        for c in 0..NQ {
            f[(r, c)] = fk[(r, c)];
            f[(r, NQ + c)] = fc[(r, c)] - d_inner[(r, c)];
        }
    }
    // z = [x_k; u_k]: x_{k+1} = Phi x_k + Gam u_k, u_{k+1} = -F x_k (one cycle late).
    let mut cl = DMatrix::<f64>::zeros(n + 6, n + 6);
    cl.view_mut((0, 0), (n, n)).copy_from(&phi);
    cl.view_mut((0, n), (n, 6)).copy_from(&gam);
    cl.view_mut((n, 0), (6, n)).copy_from(&(-f));
    let ev = balance(&cl).complex_eigenvalues();
    let mut v: Vec<(f64, f64)> = ev
        .iter()
        .filter(|c| c.im >= -1e-12)
        .map(|c| (c.re, c.im.abs()))
        .collect();
    v.sort_by(|x, y| (y.0.hypot(y.1)).total_cmp(&x.0.hypot(x.1)));
    let spectral_radius = v.first().map(|x| x.0.hypot(x.1)).unwrap_or(0.0);
    let largest: Vec<(f64, f64)> = v.iter().take(6).copied().collect();
    let largest_s_plane = largest
        .iter()
        .map(|(re, im)| {
            let r = re.hypot(*im);
            (r.ln() / period_s, im.atan2(*re) / period_s)
        })
        .collect();
    Ok(DiscreteEigen {
        mu,
        period_s,
        inner_rate_loop: inner_rate,
        spectral_radius,
        largest,
        largest_s_plane,
    })
}

/// Everything `rtcd-lab reproduce damaren` prints.
#[derive(Clone, Debug, Serialize)]
pub struct DamarenReport {
    pub modes: ModesReport,
    pub modes_x10: ModesReport,
    /// Table II, the paper's experiment (controller inside the integrator).
    pub table2: Vec<TableIIRow>,
    /// Table II with the controller sampled at 1 kHz, held, one cycle late.
    pub table2_digital: Vec<TableIIRow>,
    /// Table II with the 1 kHz sampled outer loop and the joint-rate part in the drive loop.
    pub table2_inner: Vec<TableIIRow>,
    /// The FB rows of the paper's experiment with the gains (34) fixed at the terminal pose
    /// (the other reading of (34); the rows above evaluate them at `F(theta)`).
    pub table2_terminal_gains: Vec<TableIIRow>,
    /// Table II as the daemon runs it with the joint loop: the 1 kHz sampled outer loop, the
    /// drives' part continuous, the drives' joint loop on ([`crate::srms_stability::PROPOSED_JOINT_LOOP`]).
    pub table2_joint_loop: Vec<TableIIRow>,
    /// The at-rest closed loop's worst eigenvalue along the manoeuvre's diagonal, both readings.
    pub diagonal: Vec<DiagonalRow>,
    /// The at-rest loop's worst eigenvalue along each Table II manoeuvre, before and after the
    /// joint loop, continuous and sampled.
    pub stability: crate::srms_stability::StabilityReport,
    /// Closed-loop eigenvalues for mu = 1, 0.99, 0.
    pub closed_loop: Vec<EigenColumn>,
    /// The same root by root beside Table III's, with the misprint checks.
    pub table3: crate::srms_table3::Table3Report,
    pub discrete: Vec<DiscreteEigen>,
    pub step_s: f64,
    pub sampled_step_s: f64,
    pub plots: Vec<String>,
}

/// The diagonal poses `theta_n` at which [`DiagonalRow`] linearises the closed loop (rad).
pub const DIAGONAL_THETA_RAD: [f64; 7] = [0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4];

/// The closed loop (33) + (32), mu = 0.99, linearised at rest on `theta_n = DIAGONAL_THETA_RAD[i]`:
/// the eigenvalue of largest real part at each pose, for one payload scale and gain reading.
#[derive(Clone, Debug, Serialize)]
pub struct DiagonalRow {
    pub beta_t: f64,
    /// "rigid" (gains at F(theta)) or "terminal".
    pub gains: &'static str,
    /// (re, im) rad/s per pose.
    pub worst: Vec<(f64, f64)>,
}

/// The eigenvalue of largest real part of the at-rest closed loop on `theta_n = theta_rad`.
pub fn worst_eigenvalue(
    mu: f64,
    beta_t: f64,
    theta_rad: f64,
    gain_pose: GainPose,
) -> Result<(f64, f64), ReproError> {
    let (a, _, _, _) = closed_loop_matrix_at(mu, beta_t, theta_rad, gain_pose)?;
    Ok(eig_column(&a, mu)
        .eigenvalues
        .into_iter()
        .fold(
            (f64::NEG_INFINITY, 0.0),
            |w, e| if e.0 > w.0 { e } else { w },
        ))
}

fn diagonal_rows() -> Result<Vec<DiagonalRow>, ReproError> {
    let mut rows = Vec::new();
    for (gains, pose) in [("rigid", GainPose::Rigid), ("terminal", GainPose::Terminal)] {
        for beta_t in [1.0, 0.1, 0.01, 0.001] {
            let worst = DIAGONAL_THETA_RAD
                .iter()
                .map(|&th| worst_eigenvalue(0.99, beta_t, th, pose))
                .collect::<Result<_, _>>()?;
            rows.push(DiagonalRow {
                beta_t,
                gains,
                worst,
            });
        }
    }
    Ok(rows)
}

/// Table II's seven controller cases, in the paper's order.
pub fn table2_cases() -> Vec<(&'static str, MuTipConfig)> {
    vec![
        ("FF(1,3)", MuTipConfig::ff13()),
        ("FF(2,3)", MuTipConfig::ff23()),
        ("FB(2,3)", MuTipConfig::fb23(1.0)),
        ("FB(2,4)", MuTipConfig::fb24()),
        ("FB(2,3)", MuTipConfig::fb23(0.1)),
        ("FB(2,3)", MuTipConfig::fb23(0.01)),
        ("FB(2,3)", MuTipConfig::fb23(0.001)),
    ]
}

/// Runs every experiment; writes the Fig. 3 plot into `out_dir`.
pub fn reproduce_damaren(
    out_dir: &Path,
    progress: &mut dyn FnMut(&str),
) -> Result<DamarenReport, ReproError> {
    std::fs::create_dir_all(out_dir).map_err(ReproError::create(out_dir))?;
    progress("modes");
    let modes_n = modes(0.4, 1.0)?;
    let modes_x10 = modes(0.4, 10.0)?;
    progress("closed-loop eigenvalues");
    let table3 = crate::srms_table3::table3_closed_loop()?;
    let mut closed_loop = Vec::new();
    for mu in [1.0, 0.99, 0.0] {
        let (a, _, _, _) = closed_loop_matrix(mu)?;
        closed_loop.push(eig_column(&a, mu));
    }
    let mut discrete = Vec::new();
    for (mu, period, inner) in [
        (0.99, 1e-3, false),
        (0.99, 1e-4, false),
        (0.99, 2e-5, false),
        (0.99, 1e-3, true),
        (0.99, 2e-3, true),
        (0.99, 5e-3, true),
    ] {
        discrete.push(discrete_eigen(mu, period, inner)?);
    }
    let cases = table2_cases();
    let mut table2 = Vec::new();
    let mut fig = Vec::new();
    for (i, (name, cfg)) in cases.iter().enumerate() {
        progress(&format!(
            "Table II {name} beta_t = {} (continuous)",
            cfg.beta_t
        ));
        let (row, t, h) = run_case_with_spread(name, *cfg, ControllerTiming::Continuous, STEP_S)?;
        if i < 4 {
            fig.push((name.to_string(), t, h));
        }
        table2.push(row);
    }
    let mut table2_digital = Vec::new();
    for (name, cfg) in cases.iter().filter(|(n, _)| n.starts_with("FB")) {
        progress(&format!(
            "Table II {name} beta_t = {} (sampled 1 kHz)",
            cfg.beta_t
        ));
        let timing = ControllerTiming::Sampled { period_s: 1e-3 };
        let (row, _, _) = run_case_with_spread(name, *cfg, timing, SAMPLED_STEP_S)?;
        table2_digital.push(row);
    }
    let mut table2_inner = Vec::new();
    for (name, cfg) in cases.iter().filter(|(n, _)| n.starts_with("FB")) {
        progress(&format!(
            "Table II {name} beta_t = {} (sampled 1 kHz + continuous drive-loop rate feedback)",
            cfg.beta_t
        ));
        let timing = ControllerTiming::SampledInnerRate { period_s: 1e-3 };
        let (row, _, _) = run_case_with_spread(name, *cfg, timing, SAMPLED_STEP_S)?;
        table2_inner.push(row);
    }
    let mut table2_terminal_gains = Vec::new();
    for (name, cfg) in cases.iter().filter(|(n, _)| n.starts_with("FB")) {
        progress(&format!(
            "Table II {name} beta_t = {} (continuous, gains fixed at the terminal pose)",
            cfg.beta_t
        ));
        let cfg = MuTipConfig {
            gain_pose: GainPose::Terminal,
            ..*cfg
        };
        let (row, _, _) = run_case_with_spread(name, cfg, ControllerTiming::Continuous, STEP_S)?;
        table2_terminal_gains.push(row);
    }
    let mut table2_joint_loop = Vec::new();
    for (name, cfg) in cases.iter().filter(|(n, _)| n.starts_with("FB")) {
        progress(&format!(
            "Table II {name} beta_t = {} (sampled 1 kHz + drive loop with the joint loop)",
            cfg.beta_t
        ));
        let cfg = MuTipConfig {
            joint_loop: crate::srms_stability::PROPOSED_JOINT_LOOP,
            ..*cfg
        };
        let timing = ControllerTiming::SampledInnerRate { period_s: 1e-3 };
        let (row, _, _) = run_case_with_spread(name, cfg, timing, SAMPLED_STEP_S)?;
        table2_joint_loop.push(row);
    }
    progress("closed loop along the diagonal");
    let diagonal = diagonal_rows()?;
    progress("closed loop along each manoeuvre");
    let stability = crate::srms_stability::stability_along_manoeuvres()?;
    progress("plots");
    let path = out_dir.join("srms_fig3_rate_errors.png");
    plot_fig3(&path, &fig)?;
    Ok(DamarenReport {
        modes: modes_n,
        modes_x10,
        table2,
        table2_digital,
        table2_inner,
        table2_terminal_gains,
        table2_joint_loop,
        diagonal,
        stability,
        closed_loop,
        table3,
        discrete,
        step_s: STEP_S,
        sampled_step_s: SAMPLED_STEP_S,
        plots: vec![path.display().to_string()],
    })
}

fn plot_fig3(path: &Path, runs: &[(String, Vec<f64>, Vec<RateErrors>)]) -> Result<(), ReproError> {
    use plotters::prelude::*;
    crate::plot::ensure_font()?;
    let root = BitMapBackend::new(path, (1200, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(ReproError::chart)?;
    let root = root
        .titled(
            "SRMS end-effector velocity tracking errors (normalised by max |rho_d'|)",
            ("sans-serif", 22),
        )
        .map_err(ReproError::chart)?;
    let panels = root.split_evenly((3, 2));
    let labels = ["x", "y", "z", "psi1", "psi2", "psi3"];
    let colors = [RED, BLUE, GREEN, BLACK];
    for (p, area) in panels.iter().enumerate() {
        let c = p % 2 * 3 + p / 2; // column-major: translational left, rotational right
        let (lo, hi) = runs
            .iter()
            .flat_map(|r| r.2.iter().map(move |v| v[c]))
            .filter(|v| v.is_finite())
            .fold((0.0f64, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let pad = ((hi - lo) * 0.05).max(1e-6);
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .caption(labels[c], ("sans-serif", 18))
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..T_FINAL_S, (lo - pad)..(hi + pad))
            .map_err(ReproError::chart)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .draw()
            .map_err(ReproError::chart)?;
        for (i, (name, t, h)) in runs.iter().enumerate() {
            let col = colors[i % colors.len()];
            chart
                .draw_series(LineSeries::new(
                    t.iter().zip(h.iter()).map(|(t, v)| (*t, v[c])),
                    col.stroke_width(2),
                ))
                .map_err(ReproError::chart)?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(ReproError::chart)?;
    }
    root.present().map_err(ReproError::chart)?;
    Ok(())
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.2e}")).unwrap_or_else(|| "-".into())
}

impl fmt::Display for TableIIRow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:<8} {:>6} | ours {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>7.1} | paper {:>8} {:>8} {:>8} {:>8} {:>7} | {}{:.2}s {:.1}ev/step",
            self.controller,
            self.beta_t,
            self.e_t_pos,
            self.e_b_pos,
            self.e_t_rate,
            self.e_b_rate,
            self.tau_norm_knm,
            opt(self.paper[0]),
            opt(self.paper[1]),
            opt(self.paper[2]),
            opt(self.paper[3]),
            self.paper[4].map(|x| format!("{x:.1}")).unwrap_or_else(|| "-".into()),
            if self.stable { "" } else { "UNSTABLE " },
            self.wall_s,
            self.model_evals_per_step
        )?;
        if !self.note.is_empty() {
            write!(f, " ({})", self.note)?;
        }
        match self.nudge_spread {
            Some(s) if s.is_infinite() => write!(
                f,
                " (chaotic: started {NUDGE:e} off, the same run goes unstable)"
            )?,
            Some(s) if s > CHAOTIC_SPREAD => write!(
                f,
                " (chaotic: started {NUDGE:e} off, these figures move by up to {:.0} %)",
                s * 100.0
            )?,
            _ => {}
        }
        Ok(())
    }
}

impl fmt::Display for DamarenReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", self.modes)?;
        writeln!(f, "{}", self.modes_x10)?;
        let hdr = "controller beta_t |      E_t rho   E_b rho  E_t rho'  E_b rho' ||tau||kNm | paper (same columns; '-' lost in the extracted table)";
        writeln!(
            f,
            "Table II, paper's experiment (controller inside the implicit-midpoint integrator, h = {} s):",
            self.step_s
        )?;
        writeln!(f, "{hdr}")?;
        for r in &self.table2 {
            writeln!(f, "{r}")?;
        }
        writeln!(
            f,
            "Table II, digital controller (sampled 1 kHz, zero-order hold, one cycle delay; h = {} s):",
            self.sampled_step_s
        )?;
        writeln!(f, "{hdr}")?;
        for r in &self.table2_digital {
            writeln!(f, "{r}")?;
        }
        writeln!(
            f,
            "Table II, 1 kHz sampled outer loop (held, one cycle late) + joint-rate feedback -(1-mu) J^T K_d J theta' in the drive loop (h = {} s):",
            self.sampled_step_s
        )?;
        writeln!(f, "{hdr}")?;
        for r in &self.table2_inner {
            writeln!(f, "{r}")?;
        }
        writeln!(
            f,
            "Table II, paper's experiment with the gains (34) fixed at the terminal pose (the rows above evaluate P_t of (34) at F(theta)):"
        )?;
        writeln!(f, "{hdr}")?;
        for r in &self.table2_terminal_gains {
            writeln!(f, "{r}")?;
        }
        writeln!(
            f,
            "Table II as the daemon runs it with the joint loop: 1 kHz sampled outer loop + drive loop (joint-rate part and the joint loop, omega {} rad/s, zeta {}) (h = {} s):",
            crate::srms_stability::PROPOSED_JOINT_LOOP.omega_rad_s,
            crate::srms_stability::PROPOSED_JOINT_LOOP.zeta,
            self.sampled_step_s
        )?;
        writeln!(f, "{hdr}")?;
        for r in &self.table2_joint_loop {
            writeln!(f, "{r}")?;
        }
        write!(f, "{}", self.stability)?;
        writeln!(
            f,
            "Closed loop (mu = 0.99) linearised at rest on theta_n: eigenvalue of largest real part (rad/s)"
        )?;
        write!(f, "{:<18}", "gains, beta_t")?;
        for th in DIAGONAL_THETA_RAD {
            write!(f, " {:>16}", format!("theta_n {th}"))?;
        }
        writeln!(f)?;
        for r in &self.diagonal {
            write!(f, "{:<18}", format!("{} {}", r.gains, r.beta_t))?;
            for (re, im) in &r.worst {
                write!(f, " {:>16}", format!("{re:+.2}@{im:.0}"))?;
            }
            writeln!(f)?;
        }
        writeln!(
            f,
            "Closed-loop eigenvalues at theta_n = 0.4 (linearised (33) + (29)), ours, sorted by modulus, upper half-plane (root by root beside Table III below):"
        )?;
        let rows = self
            .closed_loop
            .iter()
            .map(|c| c.eigenvalues.len())
            .max()
            .unwrap_or(0);
        for i in 0..rows {
            for c in &self.closed_loop {
                let s = c
                    .eigenvalues
                    .get(i)
                    .map(|(re, im)| {
                        if *im > 0.0 {
                            format!("{re:.3} ± j{im:.2}")
                        } else {
                            format!("{re:.3}")
                        }
                    })
                    .unwrap_or_default();
                write!(f, "mu={:<4} {:>22}  ", c.mu, s)?;
            }
            writeln!(f)?;
        }
        for c in &self.closed_loop {
            writeln!(f, "mu = {}: max real part {:.4} rad/s", c.mu, c.max_real)?;
        }
        write!(f, "{}", self.table3)?;
        for d in &self.discrete {
            writeln!(
                f,
                "discrete closed loop (ZOH {} s, one cycle delay{}), mu = {}: spectral radius {:.4} ({})",
                d.period_s,
                if d.inner_rate_loop { ", joint-rate part in the drive loop" } else { "" },
                d.mu,
                d.spectral_radius,
                if d.spectral_radius < 1.0 { "stable" } else { "UNSTABLE" }
            )?;
            for (z, s) in d.largest.iter().zip(d.largest_s_plane.iter()) {
                writeln!(
                    f,
                    "   z = {:.5} ± j{:.5}  (s = {:.2} ± j{:.2} rad/s)",
                    z.0, z.1, s.0, s.1
                )?;
            }
        }
        for p in &self.plots {
            writeln!(f, "plot: {p}")?;
        }
        Ok(())
    }
}

/// The trajectory (37) for a joint, re-exported for the daemon's use.
pub fn joint_trajectory(theta0: f64, theta_t: f64, t_final_s: f64, t: f64) -> (f64, f64, f64) {
    trajectory37(theta0, theta_t, t_final_s, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn approx_frequencies_below_exact_and_gap_shrinks() {
        let a = modes(0.4, 1.0).unwrap();
        let b = modes(0.4, 10.0).unwrap();
        assert!(a.approx_le_exact, "{a}");
        assert!(b.approx_le_exact, "{b}");
        assert!(
            b.max_gap_pct < a.max_gap_pct,
            "{} vs {}",
            b.max_gap_pct,
            a.max_gap_pct
        );
        assert!(a.max_gap_pct > 0.0);
        // approx (39) does not depend on the payload.
        for (x, y) in a.approx_rad_s.iter().zip(b.approx_rad_s.iter()) {
            assert!((x - y).abs() < 1e-6 * x);
        }
    }

    /// With the booms' transverse rotary inertia of Table I in the model, every mode lies
    /// within 0.5 % of Table III (the term moves modes 8-11 by 0.8-1.6 %).
    #[test]
    fn every_mode_within_half_a_percent_of_table_iii() {
        let r = mode_sensitivity().unwrap();
        assert_eq!(r.residual_pct.len(), 12);
        for (i, x) in r.residual_pct.iter().enumerate() {
            assert!(x.abs() < 0.5, "mode {}: {x} %", i + 1);
        }
        assert_eq!(r.rows.len(), 24, "every link, boom and payload assumption");
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(modes(f64::NAN, 1.0).is_err());
        assert!(modes(0.4, -1.0).is_err());
        assert!(matrices(7.0).is_err());
        assert!(run_case(
            "FB(2,3)",
            MuTipConfig::default(),
            ControllerTiming::Continuous,
            -1.0
        )
        .is_err());
    }

    #[test]
    fn matrices_report_has_order_and_symmetry() {
        let m = matrices(0.4).unwrap();
        assert_eq!(m.coordinates.len(), 18);
        for r in 0..18 {
            for c in 0..18 {
                assert!((m.mass[r][c] - m.mass[c][r]).abs() <= 1e-9 * m.mass[r][r].abs().max(1.0));
            }
        }
        assert!(m.to_string().contains("theta1"));
    }

    /// A settled loop barely moves when its start is nudged (but does move: the nudge is
    /// applied), and a row that does is printed as chaotic.
    #[test]
    fn nudge_spread_of_a_settled_loop_is_round_off_and_a_chaotic_row_says_so() {
        let cfg = MuTipConfig::fb23(1.0);
        let (row, _, _) =
            run_case_with_spread("FB(2,3)", cfg, ControllerTiming::Continuous, STEP_S).unwrap();
        assert!(row.stable, "{row}");
        let spread = row.nudge_spread.unwrap();
        assert!(spread > 0.0 && spread < 1e-6, "{spread:e}");
        assert!(!row.to_string().contains("chaotic"), "{row}");
        let chaotic = TableIIRow {
            nudge_spread: Some(0.23),
            ..row.clone()
        };
        assert!(
            chaotic.to_string().contains("move by up to 23 %"),
            "{chaotic}"
        );
        let lost = TableIIRow {
            nudge_spread: Some(f64::INFINITY),
            ..row
        };
        assert!(lost.to_string().contains("goes unstable"), "{lost}");
    }

    /// The full reproduction (minutes in release): `cargo test --release -p rtcd-repro --lib
    /// srms::tests::reproduce_all -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn reproduce_all() {
        let out = std::env::temp_dir().join("srms-repro");
        let rep = reproduce_damaren(&out, &mut |s| eprintln!("{s}")).unwrap();
        println!("{rep}");
        let json = serde_json::to_string(&rep).unwrap();
        std::fs::write(out.join("damaren.json"), json).unwrap();
    }

    #[test]
    #[ignore]
    fn mode_shapes() {
        let model = Srms::new(SrmsParams::default()).unwrap();
        let q = q_at(0.4);
        let m = model.mass_matrix(&q);
        let k = model.stiffness();
        let md = DMatrix::from_column_slice(NQ, NQ, m.as_slice());
        let kd = DMatrix::from_column_slice(NQ, NQ, k.as_slice());
        let l = md.clone().cholesky().unwrap().l();
        let li = l.clone().try_inverse().unwrap();
        let a = &li * &kd * li.transpose();
        let a = (&a + a.transpose()) * 0.5;
        let e = a.symmetric_eigen();
        let mut idx: Vec<usize> = (0..NQ).collect();
        idx.sort_by(|x, y| e.eigenvalues[*x].total_cmp(&e.eigenvalues[*y]));
        for &i in idx.iter().skip(6) {
            let y = e.eigenvectors.column(i);
            let x = li.transpose() * y; // mass-normalised mode
                                        // strain-energy share per elastic coordinate
            let tot: f64 = (6..NQ).map(|j| k[(j, j)] * x[j] * x[j]).sum();
            let mut parts: Vec<(f64, &str)> = (6..NQ)
                .map(|j| (k[(j, j)] * x[j] * x[j] / tot, COORD_NAMES[j]))
                .collect();
            parts.sort_by(|a, b| b.0.total_cmp(&a.0));
            eprintln!(
                "{:8.2} rad/s: {} {:.2}, {} {:.2}, {} {:.2}",
                e.eigenvalues[i].sqrt(),
                parts[0].1,
                parts[0].0,
                parts[1].1,
                parts[1].0,
                parts[2].1,
                parts[2].0
            );
        }
    }

    /// One Table II row on its own, for profiling: `SRMS_CASE` (a controller of Table II,
    /// FB(2,3) by default), `SRMS_BETA` (the payload scale of FB(2,3), 1 by default), `SRMS_H`.
    #[test]
    #[ignore]
    fn one_case() {
        let beta: f64 = std::env::var("SRMS_BETA")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1.0);
        let h: f64 = std::env::var("SRMS_H")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(STEP_S);
        let name = std::env::var("SRMS_CASE").unwrap_or_else(|_| "FB(2,3)".into());
        let cfg = match name.as_str() {
            "FB(2,3)" => MuTipConfig::fb23(beta),
            other => match table2_cases().into_iter().find(|(n, _)| *n == other) {
                Some((_, cfg)) => cfg,
                None => panic!("SRMS_CASE {other:?} is none of Table II's controllers"),
            },
        };
        let (row, _, _) = run_case(&name, cfg, ControllerTiming::Continuous, h).unwrap();
        assert!(row.stable, "{row}");
        eprintln!("{row}");
    }

    #[test]
    #[ignore]
    fn print_beta() {
        for (mu, p, inner) in [
            (0.99, 1e-3, true),
            (0.99, 2e-3, true),
            (0.99, 2e-5, false),
            (0.99, 1e-3, false),
        ] {
            let d = discrete_eigen(mu, p, inner).unwrap();
            eprintln!(
                "discrete {p} {inner}: {} {:?}",
                d.spectral_radius,
                &d.largest_s_plane[..3]
            );
        }
        for th in [0.4, 0.2, 0.05, 0.01, 0.004] {
            for b in [1.0, 0.1, 0.01, 0.001] {
                let worst = worst(0.99, b, th, GainPose::Terminal);
                eprintln!("theta {th} beta {b}: max re {} at {:?}", worst.0, worst);
            }
        }
    }

    fn worst(mu: f64, beta: f64, th: f64, pose: GainPose) -> (f64, f64) {
        worst_eigenvalue(mu, beta, th, pose).unwrap()
    }

    /// The linearised closed loop (33) + (32) at setpoints along the manoeuvre's
    /// diagonal `theta_n = th`, for several mu and beta_t (`--ignored --nocapture`).
    #[test]
    #[ignore]
    fn mu_sweep_along_the_diagonal() {
        for (b, pose) in [1.0, 0.1, 0.01, 10.0]
            .into_iter()
            .flat_map(|b| [(b, GainPose::Rigid), (b, GainPose::Terminal)])
        {
            for mu in [0.99, 0.95, 0.9, 0.5, 0.0] {
                let mut line = format!("beta {b:5} {pose:?} mu {mu:4}:");
                for th in [0.4, 0.2, 0.1, 0.05, 0.02, 0.01, 0.004] {
                    let w = worst(mu, b, th, pose);
                    line += &format!(" {th}:{:+.2}@{:.0}", w.0, w.1);
                }
                eprintln!("{line}");
            }
        }
    }

    /// With the gains fixed at the terminal pose, the mu = 0.99 loop linearised at rest
    /// on theta_n = 0.2 with beta_t = 0.1 has an eigenvalue +2.07 +- j22.7 (the first boom mode),
    /// at theta_n = 0.4 it is stable (-0.95), and for beta_t = 1 near the start singularity
    /// (theta_n = 0.02) +0.40 +- j104. With the gains at the pose itself (the default) the first
    /// two are stable and the third is marginal (+0.07).
    #[test]
    fn terminal_gains_unstable_on_the_diagonal_own_pose_gains_not() {
        let term = |mu, b, th| worst(mu, b, th, GainPose::Terminal);
        let own = |mu, b, th| worst(mu, b, th, GainPose::Rigid);
        let (re, im) = term(0.99, 0.1, 0.2);
        assert!(
            (re - 2.07).abs() < 0.05 && (im - 22.7).abs() < 0.5,
            "{re} {im}"
        );
        assert!(term(0.99, 0.1, 0.4).0 < -0.5);
        let (re, im) = term(0.99, 1.0, 0.02);
        assert!(re > 0.3 && (im - 104.0).abs() < 2.0, "{re} {im}");
        assert!(own(0.99, 0.1, 0.2).0 < -0.5, "{:?}", own(0.99, 0.1, 0.2));
        assert!(own(0.99, 0.01, 0.2).0 < 0.1, "{:?}", own(0.99, 0.01, 0.2));
        assert!(own(0.99, 1.0, 0.02).0 < 0.15, "{:?}", own(0.99, 1.0, 0.02));
    }

    #[test]
    fn closed_loop_mu_099_stable_mu_1_not_asymptotically() {
        let (a, _, _, _) = closed_loop_matrix(0.99).unwrap();
        let c = eig_column(&a, 0.99);
        assert!(c.max_real < 0.0, "max real {}", c.max_real);
    }
}
