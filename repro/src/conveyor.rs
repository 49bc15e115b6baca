//! The conveyor tracking cell (shared/specs/conveyor.md): H-infinity design report,
//! settling time and peak error against belt speed for the baseline (raw saturated sensor) and the
//! predictive method, Monte Carlo over the plant's uncertainty, the time-optimal catch-up under
//! the voltage limit, and plots of e(t).
//!
//! Every run is the daemon's loop in lockstep with `rtcd_sim::conveyor::ConveyorCell` at the task
//! rate: read the sensors at cycle k, compute the voltage, apply it over cycle k+1 (one-cycle
//! delay). The controller starts when the photo eye counts the workpiece (the tracking start;
//! the table is at rest then), after a pre-roll with the belt running so that the belt-speed
//! estimate has settled. Errors are evaluated on the true e.

use crate::catchup::CatchUpReport;
use crate::error::ReproError;
use rtcd_control::catchup::CatchUp;
use rtcd_control::hinf::conveyor::{
    design, loop_poles, loop_stability, sampled_disk_margin, ConveyorHinfConfig, ConveyorHinfDesign,
};
use rtcd_control::hinf::{closed_loop, hinf_norm_sweep, DiscreteController, StateSpace};
use rtcd_control::predictive::{Mode, PredictiveConfig, PredictiveEstimator};
use rtcd_sim::conveyor::{ConveyorCell, ConveyorParams};
use serde::Serialize;
use std::fmt;
use std::path::Path;
use std::time::Instant;

/// The paper's surviving numbers (its conclusion). Printed beside ours, never used as results.
pub const PAPER_SETTLING_S: (f64, f64) = (0.50, 0.65);
/// The paper's belt-speed range, cm/s (print edge only).
pub const PAPER_SPEEDS_CM_S: (f64, f64) = (9.43, 26.60);
/// Belt speeds of the sweep, m/s (5..40 cm/s incl. the paper's 9.43 and 26.60).
pub const SPEEDS_M_PER_S: [f64; 10] = [
    0.05, 0.0943, 0.10, 0.125, 0.15, 0.20, 0.2660, 0.30, 0.35, 0.40,
];
/// The catch-up law's braking fraction (chosen from `catchup::DECEL_FRACTIONS`).
pub const CATCH_UP_DECEL_FRACTION: f64 = 0.6;
/// Settling band, m.
pub const SETTLING_BAND_M: f64 = 0.5e-3;
/// Task rate of the experiments, Hz.
pub const RATE_HZ: f64 = 1000.0;
/// Simulated time after the tracking start, s.
pub const TRACK_WINDOW_S: f64 = 2.5;
/// Belt running before the workpiece reaches the start mark, s.
pub const PRE_ROLL_S: f64 = 0.3;

// ---------------------------------------------------------------------------------------------
// Small serialisable pieces.

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Pole {
    pub re: f64,
    pub im: f64,
}

fn poles_of(z: &[nalgebra::Complex<f64>]) -> Vec<Pole> {
    let mut v: Vec<Pole> = z.iter().map(|c| Pole { re: c.re, im: c.im }).collect();
    v.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
    v
}

fn rows(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

#[derive(Debug, Clone, Serialize)]
pub struct Matrices {
    pub a: Vec<Vec<f64>>,
    pub b: Vec<Vec<f64>>,
    pub c: Vec<Vec<f64>>,
    pub d: Vec<Vec<f64>>,
}

impl Matrices {
    fn of(ss: &StateSpace) -> Self {
        Self {
            a: rows(&ss.a),
            b: rows(&ss.b),
            c: rows(&ss.c),
            d: rows(&ss.d),
        }
    }
}

fn fmt_matrix(f: &mut fmt::Formatter<'_>, name: &str, m: &[Vec<f64>]) -> fmt::Result {
    writeln!(f, "  {name} =")?;
    for r in m {
        write!(f, "   ")?;
        for v in r {
            write!(f, " {v:>12.5e}")?;
        }
        writeln!(f)?;
    }
    Ok(())
}

fn fmt_poles(f: &mut fmt::Formatter<'_>, name: &str, p: &[Pole]) -> fmt::Result {
    write!(f, "  {name}:")?;
    for z in p {
        if z.im.abs() < 1e-12 {
            write!(f, " {:.6}", z.re)?;
        } else {
            write!(f, " {:.6}{:+.6}j", z.re, z.im)?;
        }
    }
    writeln!(f)
}

// ---------------------------------------------------------------------------------------------
// hinf_design

/// The H-infinity design at a task rate.
#[derive(Debug, Clone, Serialize)]
pub struct HinfReport {
    pub rate_hz: f64,
    pub weights: String,
    pub generalized_plant_states: Vec<String>,
    pub generalized_plant_inputs: Vec<String>,
    pub generalized_plant_outputs: Vec<String>,
    /// Synthesis plant (integrator at -shift); SI states, see `weights` for the length unit.
    pub generalized_plant: Matrices,
    pub integrator_shift_rad_s: f64,
    /// gamma_opt by bisection to `gamma_rel_tol`, and the gamma the controller is built at.
    pub gamma_opt: f64,
    pub gamma: f64,
    pub gamma_rel_tol: f64,
    pub gamma_over_opt: f64,
    pub bisection_tests: usize,
    pub x_riccati_rel_residual: f64,
    pub y_riccati_rel_residual: f64,
    pub x_min_eig: f64,
    pub y_min_eig: f64,
    pub rho_xy: f64,
    /// Closed-loop H-infinity norm on the synthesis plant by frequency sweep (independent).
    pub achieved_norm_sweep: f64,
    pub achieved_norm_at_rad_s: f64,
    /// Controller e (m) -> u (V).
    pub controller: Matrices,
    pub controller_poles: Vec<Pole>,
    pub discretisation: String,
    pub controller_discrete: Matrices,
    pub controller_discrete_poles: Vec<Pole>,
    /// Closed loop on the true plant (exact integrator), continuous and sampled with the
    /// one-cycle delay.
    pub closed_loop_poles: Vec<Pole>,
    pub closed_loop_poles_sampled: Vec<Pole>,
    pub closed_loop_spectral_abscissa: f64,
    pub closed_loop_sampled_spectral_radius: f64,
    pub anti_windup_gain: Vec<f64>,
    /// Wall time of synthesis (bisection + central controller) and discretisation, s: the
    /// first run and the median of 11.
    pub synthesis_time_first_s: f64,
    pub synthesis_time_median_s: f64,
    /// The tuned weights the experiments use, and their gamma_opt and gamma.
    pub tuned_weights: String,
    pub tuned_gamma_opt: f64,
    pub tuned_gamma: f64,
    /// The reduction of both designs' controllers before discretisation.
    pub reduction_reference: ReductionReport,
    pub reduction_tuned: ReductionReport,
}

fn weights_text(cfg: &ConveyorHinfConfig) -> String {
    let w = &cfg.weights;
    let extra: String = w
        .w1_extra
        .iter()
        .map(|f| {
            format!(
                " * ({} s + {})/({} s + {})",
                f.num[0], f.num[1], f.den[0], f.den[1]
            )
        })
        .collect();
    format!(
        "W1 = ({} s + {})/({} s + {}){extra}, W2 = {}, W3 = ({} s + {})/({} s + {}), d weight {}, lengths in {} m; plant K = {} m/(V s), tau = {} s",
        w.w1.num[0], w.w1.num[1], w.w1.den[0], w.w1.den[1], w.w2.num[1] / w.w2.den[1],
        w.w3.num[0], w.w3.num[1], w.w3.den[0], w.w3.den[1], w.disturbance_weight,
        w.length_unit_m, cfg.gain_m_per_v_s, cfg.tau_s
    )
}

/// The reference design (spec's weights, nominal plant) at `rate_hz`.
pub fn hinf_design(rate_hz: f64) -> Result<HinfReport, ReproError> {
    let cfg = ConveyorHinfConfig {
        rate_hz,
        ..Default::default()
    };
    let t0 = Instant::now();
    let d = design(&cfg)?;
    let first = t0.elapsed().as_secs_f64();
    let mut times = Vec::with_capacity(11);
    for _ in 0..11 {
        let t = Instant::now();
        let _ = design(&cfg)?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let tuned = design(&ConveyorHinfConfig {
        rate_hz,
        ..ConveyorHinfConfig::tuned()
    })?;
    let dt_s = 1.0 / rate_hz;
    let (pc, pd) = loop_poles(
        cfg.gain_m_per_v_s,
        cfg.tau_s,
        &d.controller,
        &d.controller_discrete,
        dt_s,
    )?;
    let (abscissa, radius) = loop_stability(
        cfg.gain_m_per_v_s,
        cfg.tau_s,
        &d.controller,
        &d.controller_discrete,
        dt_s,
    )?;
    let cl = closed_loop(&d.plant, &d.controller)?;
    let norm = hinf_norm_sweep(&cl, 1e-5, 1e6, 3000, None)?;
    let mut states = vec!["x_t (m)".to_string(), "v_t (m/s)".to_string()];
    states.push("W1 state".into());
    if d.plant.n() > 4 {
        states.push("W2 state".into());
    }
    states.push("W3 state".into());
    Ok(HinfReport {
        rate_hz,
        weights: weights_text(&cfg),
        generalized_plant_states: states,
        generalized_plant_inputs: vec!["w1 = r / length_unit".into(), "w2 = d".into(), "u (V)".into()],
        generalized_plant_outputs: vec![
            "z1 = W1 e".into(),
            "z2 = W2 u".into(),
            "z3 = W3 x_t".into(),
            "y = e (m)".into(),
        ],
        generalized_plant: Matrices::of(&d.plant.ss),
        integrator_shift_rad_s: cfg.integrator_shift_rad_s,
        gamma_opt: d.gamma_opt,
        gamma: d.gamma(),
        gamma_rel_tol: cfg.gamma_rel_tol,
        gamma_over_opt: d.gamma() / d.gamma_opt,
        bisection_tests: d.bisection_tests,
        x_riccati_rel_residual: d.solution.x_residual,
        y_riccati_rel_residual: d.solution.y_residual,
        x_min_eig: d.solution.x_min_eig,
        y_min_eig: d.solution.y_min_eig,
        rho_xy: d.solution.rho_xy,
        achieved_norm_sweep: norm.norm,
        achieved_norm_at_rad_s: norm.omega_rad_s,
        controller: Matrices::of(&d.controller),
        controller_poles: poles_of(&d.controller.poles()),
        discretisation: format!(
            "Tustin (bilinear) at {rate_hz} Hz: keeps stability and the H-infinity norm; warps 1.3 % at 200 rad/s"
        ),
        controller_discrete: Matrices::of(&d.controller_discrete),
        controller_discrete_poles: poles_of(&d.controller_discrete.poles()),
        closed_loop_poles: poles_of(&pc),
        closed_loop_poles_sampled: poles_of(&pd),
        closed_loop_spectral_abscissa: abscissa,
        closed_loop_sampled_spectral_radius: radius,
        anti_windup_gain: d.discrete.anti_windup_gain().to_vec(),
        synthesis_time_first_s: first,
        synthesis_time_median_s: times[times.len() / 2],
        tuned_weights: weights_text(&ConveyorHinfConfig::tuned()),
        tuned_gamma_opt: tuned.gamma_opt,
        tuned_gamma: tuned.gamma(),
        reduction_reference: reduction_report(&cfg)?,
        reduction_tuned: reduction_report(&ConveyorHinfConfig {
            rate_hz,
            ..ConveyorHinfConfig::tuned()
        })?,
    })
}

impl fmt::Display for HinfReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "H-infinity design of the conveyor table axis at {} Hz",
            self.rate_hz
        )?;
        writeln!(f, "  weights: {}", self.weights)?;
        writeln!(
            f,
            "  generalized plant (integrator shifted to s = -{}): states {:?}",
            self.integrator_shift_rad_s, self.generalized_plant_states
        )?;
        writeln!(f, "    inputs {:?}", self.generalized_plant_inputs)?;
        writeln!(f, "    outputs {:?}", self.generalized_plant_outputs)?;
        fmt_matrix(f, "A", &self.generalized_plant.a)?;
        fmt_matrix(f, "B = [B1 B2]", &self.generalized_plant.b)?;
        fmt_matrix(f, "C = [C1; C2]", &self.generalized_plant.c)?;
        fmt_matrix(f, "D", &self.generalized_plant.d)?;
        writeln!(
            f,
            "  gamma_opt = {:.5} (bisection to {:.0e}, {} two-Riccati tests); gamma = {:.5} ({:.2} % above)",
            self.gamma_opt,
            self.gamma_rel_tol,
            self.bisection_tests,
            self.gamma,
            100.0 * (self.gamma_over_opt - 1.0)
        )?;
        writeln!(
            f,
            "  checks: X, Y min eig {:.3e}, {:.3e} (PSD); rho(XY) = {:.4} < gamma^2 = {:.4}; Riccati rel. residuals {:.1e}, {:.1e}",
            self.x_min_eig, self.y_min_eig, self.rho_xy, self.gamma * self.gamma,
            self.x_riccati_rel_residual, self.y_riccati_rel_residual
        )?;
        writeln!(
            f,
            "  achieved closed-loop norm (frequency sweep) {:.5} at {:.2} rad/s (<= gamma)",
            self.achieved_norm_sweep, self.achieved_norm_at_rad_s
        )?;
        writeln!(f, "  controller e (m) -> u (V):")?;
        fmt_matrix(f, "Ak", &self.controller.a)?;
        fmt_matrix(f, "Bk", &self.controller.b)?;
        fmt_matrix(f, "Ck", &self.controller.c)?;
        fmt_matrix(f, "Dk", &self.controller.d)?;
        fmt_poles(f, "controller poles (rad/s)", &self.controller_poles)?;
        writeln!(f, "  {}", self.discretisation)?;
        fmt_matrix(f, "Ad", &self.controller_discrete.a)?;
        fmt_matrix(f, "Bd", &self.controller_discrete.b)?;
        fmt_matrix(f, "Cd", &self.controller_discrete.c)?;
        fmt_matrix(f, "Dd", &self.controller_discrete.d)?;
        fmt_poles(
            f,
            "discrete controller poles (z)",
            &self.controller_discrete_poles,
        )?;
        fmt_poles(
            f,
            "closed loop on the true plant (rad/s)",
            &self.closed_loop_poles,
        )?;
        fmt_poles(
            f,
            "sampled closed loop with one-cycle delay (z)",
            &self.closed_loop_poles_sampled,
        )?;
        writeln!(
            f,
            "  spectral abscissa {:.4} rad/s, sampled spectral radius {:.6}",
            self.closed_loop_spectral_abscissa, self.closed_loop_sampled_spectral_radius
        )?;
        writeln!(f, "  anti-windup gain H = {:?}", self.anti_windup_gain)?;
        writeln!(
            f,
            "  synthesis + discretisation: first {:.3} ms, median {:.3} ms",
            1e3 * self.synthesis_time_first_s,
            1e3 * self.synthesis_time_median_s
        )?;
        writeln!(
            f,
            "  tuned weights for the experiments: {}; gamma_opt {:.5}, gamma {:.5}",
            self.tuned_weights, self.tuned_gamma_opt, self.tuned_gamma
        )?;
        write!(f, "{}{}", self.reduction_reference, self.reduction_tuned)
    }
}

/// The controller reduction: gamma, the achieved norm and the sampled loop's disk margin with
/// the controller as synthesised and reduced.
#[derive(Debug, Clone, Serialize)]
pub struct ReductionReport {
    pub weights: String,
    pub gamma: f64,
    pub removed_poles_rad_s: Vec<f64>,
    pub order_full: usize,
    pub order_reduced: usize,
    /// The most negative real part of the discrete controller's poles (z), full and reduced.
    pub most_negative_discrete_pole_full: f64,
    pub most_negative_discrete_pole_reduced: f64,
    /// Closed-loop H-infinity norm on the synthesis plant (frequency sweep), full and reduced.
    pub achieved_norm_full: f64,
    pub achieved_norm_reduced: f64,
    /// Disk margin of the sampled loop (ZOH plant, one-cycle delay), nominal plant:
    /// (alpha, +-dB, +-degrees).
    pub disk_margin_full: (f64, f64, f64),
    pub disk_margin_reduced: (f64, f64, f64),
    /// The worst over the 4 corners of the +-30 % box, reduced controller.
    pub disk_margin_reduced_worst_corner: (f64, f64, f64),
}

/// The reduction's figures for the design `cfg` (with `reduce_above_nyquist` as given and its
/// opposite).
pub fn reduction_report(cfg: &ConveyorHinfConfig) -> Result<ReductionReport, ReproError> {
    let red = design(&ConveyorHinfConfig {
        reduce_above_nyquist: true,
        ..cfg.clone()
    })?;
    let full = design(&ConveyorHinfConfig {
        reduce_above_nyquist: false,
        ..cfg.clone()
    })?;
    let dt_s = 1.0 / cfg.rate_hz;
    let dm = |k: f64, tau: f64, d: &ConveyorHinfDesign| -> Result<(f64, f64, f64), ReproError> {
        let m = sampled_disk_margin(k, tau, &d.controller_discrete, dt_s)?;
        Ok((m.alpha, m.gain_db, m.phase_deg))
    };
    let norm = |d: &ConveyorHinfDesign| -> Result<f64, ReproError> {
        let cl = closed_loop(&d.plant, &d.controller)?;
        Ok(hinf_norm_sweep(&cl, 1e-5, 1e6, 3000, None)?.norm)
    };
    let most_negative = |d: &ConveyorHinfDesign| {
        d.controller_discrete
            .poles()
            .iter()
            .map(|z| z.re)
            .fold(f64::INFINITY, f64::min)
    };
    let (k0, tau0) = (cfg.gain_m_per_v_s, cfg.tau_s);
    let mut worst = (f64::INFINITY, 0.0, 0.0);
    for (k, tau) in [(0.7, 0.7), (0.7, 1.3), (1.3, 0.7), (1.3, 1.3)] {
        let m = dm(k * k0, tau * tau0, &red)?;
        if m.0 < worst.0 {
            worst = m;
        }
    }
    Ok(ReductionReport {
        weights: weights_text(cfg),
        gamma: red.gamma(),
        removed_poles_rad_s: red.removed_poles_rad_s.clone(),
        order_full: full.controller.order(),
        order_reduced: red.controller.order(),
        most_negative_discrete_pole_full: most_negative(&full),
        most_negative_discrete_pole_reduced: most_negative(&red),
        achieved_norm_full: norm(&full)?,
        achieved_norm_reduced: norm(&red)?,
        disk_margin_full: dm(k0, tau0, &full)?,
        disk_margin_reduced: dm(k0, tau0, &red)?,
        disk_margin_reduced_worst_corner: worst,
    })
}

impl fmt::Display for ReductionReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let dm =
            |m: (f64, f64, f64)| format!("alpha {:.3} (+-{:.2} dB, +-{:.1} deg)", m.0, m.1, m.2);
        writeln!(
            f,
            "Controller reduction before Tustin ({}): residualised pole(s) {:?} rad/s above Nyquist; order {} -> {}; most negative discrete pole {:.3} -> {:.3}",
            self.weights,
            self.removed_poles_rad_s,
            self.order_full,
            self.order_reduced,
            self.most_negative_discrete_pole_full,
            self.most_negative_discrete_pole_reduced
        )?;
        writeln!(
            f,
            "  gamma {:.4}; achieved closed-loop norm {:.4} (full) -> {:.4} (reduced)",
            self.gamma, self.achieved_norm_full, self.achieved_norm_reduced
        )?;
        writeln!(
            f,
            "  sampled loop's disk margin, nominal plant: {} (full) -> {} (reduced); worst corner (reduced) {}",
            dm(self.disk_margin_full),
            dm(self.disk_margin_reduced),
            dm(self.disk_margin_reduced_worst_corner)
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Simulation.

/// One tracking cycle's trace (from the tracking start).
#[derive(Debug, Clone, Default)]
pub struct Trace {
    pub t_s: Vec<f64>,
    pub e_m: Vec<f64>,
    pub e_fed_m: Vec<f64>,
    pub u_v: Vec<f64>,
    pub saturated: Vec<bool>,
}

/// What one run gives.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct RunResult {
    /// None: |e| was still above the band at the end of the window (or the loop diverged).
    pub settling_s: Option<f64>,
    pub peak_abs_e_m: f64,
    pub final_abs_e_m: f64,
    pub saturated_s: f64,
    /// Largest |u| commanded, V.
    pub peak_abs_u_v: f64,
}

/// Settling time: from the first sample until |e| stays within the band.
pub fn settling_time(t_s: &[f64], e_m: &[f64], band_m: f64) -> Option<f64> {
    let last_out = e_m.iter().rposition(|e| e.is_nan() || e.abs() > band_m);
    match last_out {
        None => Some(0.0),
        Some(i) if i + 1 < e_m.len() => Some(t_s[i + 1] - t_s[0]),
        Some(_) => None,
    }
}

/// A tracking law as the daemon's loop calls it: started at the tracking start, then one step
/// a cycle with the error it is fed (the estimator's output), the belt speed estimate and the
/// table speed estimate, m/s; returns the voltage.
pub trait TrackLaw {
    fn start(&mut self);
    fn step(&mut self, e_fed_m: f64, belt_v_m_per_s: f64, table_v_m_per_s: f64) -> f64;
}

impl TrackLaw for DiscreteController {
    fn start(&mut self) {
        self.reset();
    }
    fn step(&mut self, e_fed_m: f64, _: f64, _: f64) -> f64 {
        DiscreteController::step(self, e_fed_m)
    }
}

impl TrackLaw for CatchUp {
    fn start(&mut self) {
        self.reset();
    }
    fn step(&mut self, e_fed_m: f64, belt_v_m_per_s: f64, table_v_m_per_s: f64) -> f64 {
        CatchUp::step(self, e_fed_m, belt_v_m_per_s, table_v_m_per_s)
    }
}

/// Runs one tracking cycle at belt speed in `p` (the first workpiece; `p.first_arrival_s` is
/// overridden by the pre-roll) with a law and an estimator; returns the trace.
pub fn run_cycle(
    p: &ConveyorParams,
    law: &mut dyn TrackLaw,
    mode: Mode,
    rate_hz: f64,
    window_s: f64,
) -> Result<Trace, ReproError> {
    let p = ConveyorParams {
        first_arrival_s: PRE_ROLL_S,
        workpiece_period_s: PRE_ROLL_S + window_s + 10.0,
        ..p.clone()
    };
    let mut cell = ConveyorCell::new(p.clone())?;
    law.start();
    let mut est = PredictiveEstimator::new(PredictiveConfig::new(
        mode,
        p.sensor_range_m,
        p.sensor_resolution_m,
        p.sensor_has_flag,
        p.belt_count_m(),
        p.table_count_m,
    ))?;
    let dt_s = 1.0 / rate_hz;
    let n_pre = (PRE_ROLL_S * rate_hz * 2.0) as usize;
    let n_track = (window_s * rate_hz).round() as usize;
    let mut trace = Trace::default();
    let mut tracking = false;
    let mut u_apply_v = 0.0;
    let mut steps = 0usize;
    while trace.t_s.len() < n_track {
        let r = cell.sense();
        let e_fed = est.update(
            r.belt_counts,
            r.table_counts,
            r.rel_e_m,
            r.rel_saturated,
            dt_s,
        );
        if !tracking && r.workpiece_count >= 1 {
            tracking = true;
            est.reset_episode();
            law.start();
        }
        let u_next = if tracking {
            let tr = cell.truth();
            trace.t_s.push(tr.t_s);
            trace.e_m.push(tr.e_m);
            trace.e_fed_m.push(e_fed);
            trace.u_v.push(u_apply_v);
            trace
                .saturated
                .push(r.rel_saturated || r.rel_e_m.abs() >= p.sensor_range_m);
            law.step(e_fed, est.belt_speed_m_per_s(), est.table_speed_m_per_s())
        } else {
            0.0
        };
        cell.step(u_apply_v, dt_s);
        u_apply_v = u_next;
        steps += 1;
        if steps > n_pre + n_track + 10 {
            return Err(ReproError::TrackingNeverStarted);
        }
    }
    Ok(trace)
}

fn evaluate(trace: &Trace, dt_s: f64) -> RunResult {
    let finite = trace.e_m.iter().all(|e| e.is_finite());
    let peak = trace.e_m.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    RunResult {
        settling_s: if finite {
            settling_time(&trace.t_s, &trace.e_m, SETTLING_BAND_M)
        } else {
            None
        },
        peak_abs_e_m: peak,
        final_abs_e_m: trace.e_m.last().map(|e| e.abs()).unwrap_or(f64::NAN),
        saturated_s: trace.saturated.iter().filter(|s| **s).count() as f64 * dt_s,
        peak_abs_u_v: trace.u_v.iter().fold(0.0f64, |m, u| m.max(u.abs())),
    }
}

// ---------------------------------------------------------------------------------------------
// Time-optimal catch-up.

/// The time-optimal catch-up of a ramp under |u| <= U for P = K/(s(tau s + 1)) from rest:
/// u = +U on [0, t1], -U on [t1, t2] (one switch: a second-order plant with real poles), ending
/// with v = v_b and e = e_final. Returns (t1, t2).
pub fn bang_bang_schedule(
    v_b: f64,
    k: f64,
    tau: f64,
    u_max: f64,
    e_final_m: f64,
) -> Result<(f64, f64), ReproError> {
    let ku = k * u_max;
    if v_b >= ku {
        return Err(ReproError::BeltTooFast {
            v_b_m_per_s: v_b,
            top_m_per_s: ku,
        });
    }
    // Phase 1 from rest with +U.
    let v1 = |t: f64| ku * (1.0 - (-t / tau).exp());
    let x1 = |t: f64| ku * (t - tau * (1.0 - (-t / tau).exp()));
    // End error for a switch at t1 (v(t1) > v_b).
    let end = |t1: f64| -> (f64, f64) {
        let v = v1(t1);
        let s2 = tau * ((v + ku) / (v_b + ku)).ln();
        let x = x1(t1) - ku * s2 + (v + ku) * tau * (1.0 - (-s2 / tau).exp());
        (v_b * (t1 + s2) - x, t1 + s2)
    };
    // t1 where v1 = v_b: lower end of the bracket.
    let t_lo = -tau * (1.0 - v_b / ku).ln();
    let (e_lo, _) = end(t_lo);
    if e_lo < e_final_m {
        return Ok((t_lo, t_lo));
    }
    let mut lo = t_lo;
    let mut hi = t_lo + 1.0;
    while end(hi).0 > e_final_m {
        hi *= 2.0;
        if hi > 1e4 {
            return Err(ReproError::NoSwitchTime);
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if end(mid).0 > e_final_m {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let t1 = 0.5 * (lo + hi);
    Ok((t1, end(t1).1))
}

/// Time-optimal figures at one belt speed (nominal plant, no ripple).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct TimeOptimal {
    /// Exact catch-up (e = 0 and matched speed), s, and its switch time.
    pub catch_up_s: f64,
    pub switch_s: f64,
    /// Minimum settling time into the band: enter it at +band, leave the deceleration at -band
    /// with matched speed, s.
    pub settle_s: f64,
    /// The exact catch-up law replayed on the simulated cell (1 kHz, quiet sensor): |e| at t2, m.
    pub replay_final_abs_e_m: f64,
}

/// Time-optimal catch-up under |u| <= U at belt speed `v_b`.
pub fn time_optimal(v_b: f64, k: f64, tau: f64, u_max: f64) -> Result<TimeOptimal, ReproError> {
    let (t1, t2) = bang_bang_schedule(v_b, k, tau, u_max, 0.0)?;
    let (s1, s2) = bang_bang_schedule(v_b, k, tau, u_max, -SETTLING_BAND_M)?;
    // Error along the settle schedule; find the last time e crosses +band (before s2).
    let ku = k * u_max;
    let e_at = |t: f64| -> f64 {
        let x = if t <= s1 {
            ku * (t - tau * (1.0 - (-t / tau).exp()))
        } else {
            let v = ku * (1.0 - (-s1 / tau).exp());
            let x1 = ku * (s1 - tau * (1.0 - (-s1 / tau).exp()));
            let s = t - s1;
            x1 - ku * s + (v + ku) * tau * (1.0 - (-s / tau).exp())
        };
        v_b * t - x
    };
    // e is decreasing after its maximum (where v = v_b); bisection between there and s2.
    let t_peak = -tau * (1.0 - v_b / ku).ln();
    let (mut lo, mut hi) = (t_peak.min(s2), s2);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if e_at(mid) > SETTLING_BAND_M {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let settle_s = if e_at(t_peak.min(s2)) <= SETTLING_BAND_M {
        0.0
    } else {
        hi
    };
    // Replay on the cell.
    let p = ConveyorParams {
        belt_speed_m_per_s: v_b,
        belt_ripple_rel: 0.0,
        sensor_noise_m: 0.0,
        gain_m_per_v_s: k,
        tau_s: tau,
        voltage_limit_v: u_max,
        first_arrival_s: 0.0,
        ..Default::default()
    };
    let mut cell = ConveyorCell::new(p)?;
    let dt = 1e-5;
    let n = (t2 / dt).round() as usize;
    for i in 0..n {
        let t = i as f64 * dt;
        cell.step(if t < t1 { u_max } else { -u_max }, dt);
    }
    Ok(TimeOptimal {
        catch_up_s: t2,
        switch_s: t1,
        settle_s,
        replay_final_abs_e_m: cell.truth().e_m.abs(),
    })
}

// ---------------------------------------------------------------------------------------------
// reproduce

#[derive(Debug, Clone, Serialize)]
pub struct SpeedRow {
    pub speed_cm_s: f64,
    pub baseline: RunResult,
    pub predictive: RunResult,
    /// Predictive with a sensor that has no saturation flag (limit value detection).
    pub predictive_no_flag: RunResult,
    pub time_optimal: TimeOptimal,
    /// baseline settling / predictive settling.
    pub speedup: Option<f64>,
    /// predictive settling / time-optimal catch-up time.
    pub ratio_to_optimal: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct MonteCarlo {
    pub trials: usize,
    pub seed: u64,
    pub k_range_m_per_v_s: (f64, f64),
    pub tau_range_s: (f64, f64),
    /// Plants run (random + the 4 corners), each at every speed.
    pub plants: usize,
    pub unstable_plants: usize,
    pub worst_sampled_spectral_radius: f64,
    pub worst_predictive_settling_s: Option<f64>,
    pub worst_predictive_at: (f64, f64, f64),
    pub unsettled_predictive_runs: usize,
    pub worst_baseline_settling_s: Option<f64>,
    pub unsettled_baseline_runs: usize,
    pub worst_predictive_peak_m: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Check {
    pub name: String,
    pub target: String,
    pub measured: String,
    pub pass: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct ConveyorReport {
    pub paper_settling_s: (f64, f64),
    pub paper_speeds_cm_s: (f64, f64),
    pub rate_hz: f64,
    /// The design the experiments (and the checks) use: the tuned weights.
    pub weights: String,
    pub gamma: f64,
    pub gamma_opt: f64,
    pub anti_windup: bool,
    pub rows: Vec<SpeedRow>,
    /// The same sweep with the spec's reference weights, for comparison.
    pub reference_weights: String,
    pub reference_gamma: f64,
    pub reference_rows: Vec<SpeedRow>,
    pub monte_carlo: MonteCarlo,
    /// The tuned design's controller reduction, gamma and disk margin.
    pub reduction: ReductionReport,
    /// The catch-up laws against the linear design and the time-optimal bound.
    pub catch_up: CatchUpReport,
    pub checks: Vec<Check>,
    pub plots: Vec<String>,
    pub run_time_s: f64,
}

pub fn nominal_params(v_b: f64) -> ConveyorParams {
    ConveyorParams {
        belt_speed_m_per_s: v_b,
        ..Default::default()
    }
}

fn run(
    p: &ConveyorParams,
    k: &DiscreteController,
    mode: Mode,
) -> Result<(RunResult, Trace), ReproError> {
    run_law(p, &mut k.clone(), mode)
}

/// One tracking cycle of `law` at the experiments' rate and window, evaluated.
pub fn run_law(
    p: &ConveyorParams,
    law: &mut dyn TrackLaw,
    mode: Mode,
) -> Result<(RunResult, Trace), ReproError> {
    let tr = run_cycle(p, law, mode, RATE_HZ, TRACK_WINDOW_S)?;
    Ok((evaluate(&tr, 1.0 / RATE_HZ), tr))
}

type Traces = Vec<(f64, Trace, Trace)>;

/// The speed sweep at the nominal plant: baseline, predictive, predictive without the flag.
fn sweep(
    cfg: &ConveyorHinfConfig,
    d: &ConveyorHinfDesign,
    speeds: &[f64],
    progress: &mut dyn FnMut(&str),
) -> Result<(Vec<SpeedRow>, Traces), ReproError> {
    let mut rows_out = Vec::new();
    let mut traces = Vec::new();
    for &v in speeds {
        progress(&format!("belt speed {:.2} cm/s", 100.0 * v));
        let p = nominal_params(v);
        let (base, tb) = run(&p, &d.discrete, Mode::Raw)?;
        let (pred, tp) = run(&p, &d.discrete, Mode::Predictive)?;
        let (pred_nf, _) = run(
            &ConveyorParams {
                sensor_has_flag: false,
                ..p.clone()
            },
            &d.discrete,
            Mode::Predictive,
        )?;
        let to = time_optimal(v, cfg.gain_m_per_v_s, cfg.tau_s, cfg.voltage_limit_v)?;
        let speedup = match (base.settling_s, pred.settling_s) {
            (Some(b), Some(p)) if p > 0.0 => Some(b / p),
            _ => None,
        };
        let ratio = pred.settling_s.map(|s| s / to.catch_up_s);
        traces.push((v, tb, tp));
        rows_out.push(SpeedRow {
            speed_cm_s: 100.0 * v,
            baseline: base,
            predictive: pred,
            predictive_no_flag: pred_nf,
            time_optimal: to,
            speedup,
            ratio_to_optimal: ratio,
        });
    }
    Ok((rows_out, traces))
}

fn fmt_ratio(o: Option<f64>) -> String {
    o.map_or("not settled".into(), |r| format!("{r:.2}x"))
}

fn opt_max(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.max(y)),
        _ => None,
    }
}

/// The conveyor experiments: speed sweep, Monte Carlo (`mc_trials` random plants plus the 4
/// corners of the +-30 % box), time-optimal bound, plots into `out_dir`.
pub fn reproduce(
    out_dir: &Path,
    mc_trials: usize,
    progress: &mut dyn FnMut(&str),
) -> Result<ConveyorReport, ReproError> {
    let t0 = Instant::now();
    let cfg = ConveyorHinfConfig::tuned();
    progress("designing the H-infinity controller (tuned weights)");
    let d: ConveyorHinfDesign = design(&cfg)?;
    let mut speeds = SPEEDS_M_PER_S.to_vec();
    speeds.sort_by(f64::total_cmp);
    let (rows_out, traces) = sweep(&cfg, &d, &speeds, progress)?;
    progress("reference weights: speed sweep");
    let d_ref = design(&ConveyorHinfConfig::reference())?;
    let (reference_rows, _) = sweep(
        &ConveyorHinfConfig::reference(),
        &d_ref,
        &speeds,
        &mut |_| {},
    )?;

    // Monte Carlo.
    progress(&format!("Monte Carlo: {mc_trials} plants + 4 corners"));
    use rand::{Rng, SeedableRng};
    let seed = 2026u64;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (k0, tau0) = (cfg.gain_m_per_v_s, cfg.tau_s);
    let mut plants = vec![
        (0.7 * k0, 0.7 * tau0),
        (0.7 * k0, 1.3 * tau0),
        (1.3 * k0, 0.7 * tau0),
        (1.3 * k0, 1.3 * tau0),
    ];
    for _ in 0..mc_trials {
        plants.push((
            k0 * rng.random_range(0.7..=1.3),
            tau0 * rng.random_range(0.7..=1.3),
        ));
    }
    let dt_s = 1.0 / RATE_HZ;
    let mut mc = MonteCarlo {
        trials: mc_trials,
        seed,
        k_range_m_per_v_s: (0.7 * k0, 1.3 * k0),
        tau_range_s: (0.7 * tau0, 1.3 * tau0),
        plants: plants.len(),
        unstable_plants: 0,
        worst_sampled_spectral_radius: 0.0,
        worst_predictive_settling_s: Some(0.0),
        worst_predictive_at: (0.0, 0.0, 0.0),
        unsettled_predictive_runs: 0,
        worst_baseline_settling_s: Some(0.0),
        unsettled_baseline_runs: 0,
        worst_predictive_peak_m: 0.0,
    };
    for (i, &(k, tau)) in plants.iter().enumerate() {
        if i % 50 == 0 {
            progress(&format!("Monte Carlo plant {i}/{}", plants.len()));
        }
        let (abscissa, radius) =
            loop_stability(k, tau, &d.controller, &d.controller_discrete, dt_s)?;
        mc.worst_sampled_spectral_radius = mc.worst_sampled_spectral_radius.max(radius);
        if radius >= 1.0 || abscissa >= 0.0 {
            mc.unstable_plants += 1;
        }
        for &v in &speeds {
            let p = ConveyorParams {
                gain_m_per_v_s: k,
                tau_s: tau,
                seed: 1000 + i as u64,
                ..nominal_params(v)
            };
            let (pr, _) = run(&p, &d.discrete, Mode::Predictive)?;
            let (br, _) = run(&p, &d.discrete, Mode::Raw)?;
            mc.worst_predictive_peak_m = mc.worst_predictive_peak_m.max(pr.peak_abs_e_m);
            if pr.settling_s.is_none() {
                mc.unsettled_predictive_runs += 1;
            }
            if br.settling_s.is_none() {
                mc.unsettled_baseline_runs += 1;
            }
            let before = mc.worst_predictive_settling_s;
            mc.worst_predictive_settling_s = opt_max(before, pr.settling_s);
            if mc.worst_predictive_settling_s != before || pr.settling_s.is_none() {
                mc.worst_predictive_at = (k, tau, 100.0 * v);
            }
            mc.worst_baseline_settling_s = opt_max(mc.worst_baseline_settling_s, br.settling_s);
        }
    }

    let reduction = reduction_report(&cfg)?;
    let catch_up = crate::catchup::compare(
        &d.discrete,
        &speeds,
        &plants[4..],
        CATCH_UP_DECEL_FRACTION,
        progress,
    )?;

    progress("plots");
    let plots = plot_traces(out_dir, &traces)?;

    // Checks against the spec's targets.
    let mut checks = Vec::new();
    let in_paper = |r: &SpeedRow| r.speed_cm_s >= 9.43 - 1e-9 && r.speed_cm_s <= 26.60 + 1e-9;
    let worst = |f: &dyn Fn(&SpeedRow) -> bool| {
        rows_out
            .iter()
            .filter(|r| f(r))
            .try_fold(0.0f64, |m, r| r.predictive.settling_s.map(|s| m.max(s)))
    };
    let fmt_opt = |o: Option<f64>| o.map_or("not settled".to_string(), |s| format!("{s:.3} s"));
    let w1 = worst(&|r: &SpeedRow| in_paper(r));
    checks.push(Check {
        name: "predictive settling, 9.43..26.60 cm/s".into(),
        target: "<= 0.5 s".into(),
        measured: format!("worst {}", fmt_opt(w1)),
        pass: w1.is_some_and(|s| s <= 0.5),
    });
    let w2 = worst(&|_: &SpeedRow| true);
    checks.push(Check {
        name: "predictive settling, 5..40 cm/s".into(),
        target: "<= 0.65 s".into(),
        measured: format!("worst {}", fmt_opt(w2)),
        pass: w2.is_some_and(|s| s <= 0.65),
    });
    let r266 = rows_out
        .iter()
        .find(|r| (r.speed_cm_s - 26.60).abs() < 1e-6)
        .ok_or(ReproError::MissingSpeedRow {
            speed: "26.60 cm/s",
        })?;
    checks.push(Check {
        name: "speed-up over the baseline at 26.60 cm/s".into(),
        target: ">= 2x".into(),
        measured: match (r266.baseline.settling_s, r266.speedup) {
            (None, _) => "baseline never settles in the window".into(),
            (_, Some(s)) => format!("{s:.2}x"),
            _ => "predictive did not settle".into(),
        },
        pass: r266.predictive.settling_s.is_some()
            && (r266.baseline.settling_s.is_none() || r266.speedup.is_some_and(|s| s >= 2.0)),
    });
    let worst_ratio = rows_out
        .iter()
        .filter(|r| in_paper(r))
        .map(|r| r.ratio_to_optimal.unwrap_or(f64::INFINITY))
        .fold(0.0, f64::max);
    let worst_ratio_all = rows_out
        .iter()
        .map(|r| r.ratio_to_optimal.unwrap_or(f64::INFINITY))
        .fold(0.0, f64::max);
    checks.push(Check {
        name: "predictive settling / time-optimal catch-up".into(),
        target: "<= 3x".into(),
        measured: format!(
            "worst {worst_ratio:.2}x in 9.43..26.60 cm/s, {worst_ratio_all:.2}x over 5..40 cm/s"
        ),
        pass: worst_ratio_all <= 3.0,
    });
    checks.push(Check {
        name: "robust: +-30 % K and tau, all speeds".into(),
        target: "no instability, settling <= 1 s".into(),
        measured: format!(
            "{} unstable of {}; worst settling {} (K {:.4}, tau {:.4}, {:.2} cm/s), {} unsettled runs",
            mc.unstable_plants,
            mc.plants,
            fmt_opt(mc.worst_predictive_settling_s),
            mc.worst_predictive_at.0,
            mc.worst_predictive_at.1,
            mc.worst_predictive_at.2,
            mc.unsettled_predictive_runs
        ),
        pass: mc.unstable_plants == 0
            && mc.worst_predictive_settling_s.is_some_and(|s| s <= 1.0),
    });
    for (label, dd) in [("reference", &d_ref), ("tuned", &d)] {
        checks.push(Check {
            name: format!("gamma vs gamma_opt ({label} weights)"),
            target: "within 2 %".into(),
            measured: format!(
                "gamma {:.5}, gamma_opt {:.5} ({:+.2} %)",
                dd.gamma(),
                dd.gamma_opt,
                100.0 * (dd.gamma() / dd.gamma_opt - 1.0)
            ),
            pass: dd.gamma() / dd.gamma_opt <= 1.02,
        });
    }
    checks.push(Check {
        name: "catch-up settling / time-optimal, nominal plant, 5..40 cm/s".into(),
        target: format!("<= {}x", crate::catchup::NOMINAL_TARGET),
        measured: format!("worst {}", fmt_ratio(catch_up.nominal_worst())),
        pass: catch_up
            .nominal_worst()
            .is_some_and(|r| r <= crate::catchup::NOMINAL_TARGET),
    });
    checks.push(Check {
        name: "no catch-up settles faster than the band's time-optimal bound".into(),
        target: "0 speeds".into(),
        measured: format!("{} speeds", catch_up.beats_band_bound()),
        pass: catch_up.beats_band_bound() == 0,
    });
    checks.push(Check {
        name: "catch-up settling / own time-optimal, corners and Monte Carlo plants".into(),
        target: format!("<= {}x", crate::catchup::ROBUST_TARGET),
        measured: format!(
            "worst {}; {} of {} Monte Carlo plants over",
            fmt_ratio(catch_up.robust_worst()),
            catch_up.mc_over_target,
            catch_up.mc_plants
        ),
        pass: catch_up
            .robust_worst()
            .is_some_and(|r| r <= crate::catchup::ROBUST_TARGET)
            && catch_up.mc_over_target == 0,
    });
    checks.push(Check {
        name: "catch-up stability and voltage".into(),
        target: "stable linear region on every plant, |u| <= 10 V".into(),
        measured: format!(
            "{} unstable linear regions, {} unsettled runs, peak |u| {:.2} V",
            catch_up.mc_unstable_linear_regions
                + catch_up
                    .corners
                    .iter()
                    .filter(|r| r.linear_region_spectral_radius >= 1.0)
                    .count(),
            catch_up.mc_unsettled_runs,
            catch_up.peak_abs_u_v()
        ),
        pass: catch_up.mc_unstable_linear_regions == 0
            && catch_up
                .corners
                .iter()
                .all(|r| r.linear_region_spectral_radius < 1.0)
            && catch_up.mc_unsettled_runs == 0
            && catch_up.peak_abs_u_v() <= 10.0,
    });
    let ts = Instant::now();
    let _ = design(&cfg)?;
    let syn = ts.elapsed().as_secs_f64();
    checks.push(Check {
        name: "synthesis + discretisation".into(),
        target: "< 50 ms".into(),
        measured: format!("{:.2} ms (this build)", 1e3 * syn),
        pass: syn < 0.05,
    });

    Ok(ConveyorReport {
        paper_settling_s: PAPER_SETTLING_S,
        paper_speeds_cm_s: PAPER_SPEEDS_CM_S,
        rate_hz: RATE_HZ,
        weights: weights_text(&cfg),
        gamma: d.gamma(),
        gamma_opt: d.gamma_opt,
        anti_windup: cfg.anti_windup,
        rows: rows_out,
        reference_weights: weights_text(&ConveyorHinfConfig::reference()),
        reference_gamma: d_ref.gamma(),
        reference_rows,
        monte_carlo: mc,
        reduction,
        catch_up,
        checks,
        plots,
        run_time_s: t0.elapsed().as_secs_f64(),
    })
}

fn fmt_rows(f: &mut fmt::Formatter<'_>, rows: &[SpeedRow]) -> fmt::Result {
    let s = |o: Option<f64>| o.map_or("   n.s.".to_string(), |v| format!("{v:7.3}"));
    writeln!(
        f,
        "  belt cm/s | baseline: settle s  peak mm | predictive: settle s  peak mm  sat s | no flag: settle s | speed-up | t-opt catch-up s (band s) | pred/opt"
    )?;
    for r in rows {
        writeln!(
            f,
            "  {:9.2} | {}  {:8.2}          | {}  {:8.2}  {:5.3}         | {}           | {:>8} | {:7.4} ({:6.4})            | {:>6}",
            r.speed_cm_s,
            s(r.baseline.settling_s),
            1e3 * r.baseline.peak_abs_e_m,
            s(r.predictive.settling_s),
            1e3 * r.predictive.peak_abs_e_m,
            r.predictive.saturated_s,
            s(r.predictive_no_flag.settling_s),
            r.speedup.map_or("-".into(), |v| format!("{v:.2}x")),
            r.time_optimal.catch_up_s,
            r.time_optimal.settle_s,
            r.ratio_to_optimal.map_or("-".into(), |v| format!("{v:.2}x")),
        )?;
    }
    Ok(())
}

impl fmt::Display for ConveyorReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = |o: Option<f64>| o.map_or("   n.s.".to_string(), |v| format!("{v:7.3}"));
        writeln!(
            f,
            "Conveyor tracking at {} Hz, H-infinity gamma {:.4} (gamma_opt {:.4}), anti-windup {}",
            self.rate_hz, self.gamma, self.gamma_opt, self.anti_windup
        )?;
        writeln!(
            f,
            "Settling (|e| stays within {} mm, from the tracking start) and peak |e|; paper (conclusion): {:.2}-{:.2} s for {:.2}-{:.2} cm/s",
            SETTLING_BAND_M * 1e3,
            self.paper_settling_s.0,
            self.paper_settling_s.1,
            self.paper_speeds_cm_s.0,
            self.paper_speeds_cm_s.1
        )?;
        writeln!(f, "Tuned weights (used for the checks): {}", self.weights)?;
        fmt_rows(f, &self.rows)?;
        writeln!(
            f,
            "Reference weights (gamma {:.4}): {}",
            self.reference_gamma, self.reference_weights
        )?;
        fmt_rows(f, &self.reference_rows)?;
        let m = &self.monte_carlo;
        writeln!(
            f,
            "Monte Carlo: {} plants (K {:.3}..{:.3} m/(V s), tau {:.3}..{:.3} s; {} random, seed {}, + 4 corners) at every speed",
            m.plants, m.k_range_m_per_v_s.0, m.k_range_m_per_v_s.1, m.tau_range_s.0, m.tau_range_s.1, m.trials, m.seed
        )?;
        writeln!(
            f,
            "  unstable {}, worst sampled spectral radius {:.6}; predictive worst settling {} s (K {:.4}, tau {:.4}, {:.2} cm/s), unsettled {}, worst peak {:.2} mm; baseline worst {} s, unsettled {}",
            m.unstable_plants,
            m.worst_sampled_spectral_radius,
            s(m.worst_predictive_settling_s),
            m.worst_predictive_at.0,
            m.worst_predictive_at.1,
            m.worst_predictive_at.2,
            m.unsettled_predictive_runs,
            1e3 * m.worst_predictive_peak_m,
            s(m.worst_baseline_settling_s),
            m.unsettled_baseline_runs
        )?;
        write!(f, "{}", self.reduction)?;
        write!(f, "{}", self.catch_up)?;
        writeln!(f, "Targets (shared/specs/conveyor.md):")?;
        for c in &self.checks {
            writeln!(
                f,
                "  [{}] {}: target {}, measured {}",
                if c.pass { "pass" } else { "FAIL" },
                c.name,
                c.target,
                c.measured
            )?;
        }
        for p in &self.plots {
            writeln!(f, "plot: {p}")?;
        }
        writeln!(f, "run time {:.1} s", self.run_time_s)
    }
}

// ---------------------------------------------------------------------------------------------
// Plots.

fn plot_traces(out_dir: &Path, traces: &[(f64, Trace, Trace)]) -> Result<Vec<String>, ReproError> {
    use plotters::prelude::*;
    crate::plot::ensure_font()?;
    std::fs::create_dir_all(out_dir).map_err(|source| ReproError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let wanted = [0.0943, 0.20, 0.2660, 0.40];
    let sel: Vec<&(f64, Trace, Trace)> = traces
        .iter()
        .filter(|(v, _, _)| wanted.iter().any(|w| (w - v).abs() < 1e-9))
        .collect();
    let mut out = Vec::new();
    for (zoom, name) in [(false, "conveyor_e_t.png"), (true, "conveyor_e_t_zoom.png")] {
        let path = out_dir.join(name);
        let root = BitMapBackend::new(&path, (1400, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(ReproError::plot)?;
        let panels = root.split_evenly((1, 2));
        let t_max = if zoom { 1.0 } else { 1.5 };
        let (y_lo, y_hi) = if zoom {
            (-3.0, 3.0)
        } else {
            let peak = sel
                .iter()
                .flat_map(|(_, b, p)| b.e_m.iter().chain(p.e_m.iter()))
                .fold(0.0f64, |m, e| m.max(e.abs()));
            (-peak * 1e3 * 1.05 - 1.0, peak * 1e3 * 1.05 + 1.0)
        };
        for (pi, panel) in panels.iter().enumerate() {
            let title = if pi == 0 {
                "baseline (raw saturated sensor)"
            } else {
                "predictive (eq. 6 reading)"
            };
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("e(t), {title}{}", if zoom { ", zoom" } else { "" }),
                    ("sans-serif", 20),
                )
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(55)
                .build_cartesian_2d(0.0..t_max, y_lo..y_hi)
                .map_err(ReproError::plot)?;
            chart
                .configure_mesh()
                .x_desc("time from tracking start (s)")
                .y_desc("e (mm)")
                .draw()
                .map_err(ReproError::plot)?;
            for (band, style) in [(0.5, BLACK.mix(0.4)), (-0.5, BLACK.mix(0.4))] {
                chart
                    .draw_series(LineSeries::new(vec![(0.0, band), (t_max, band)], style))
                    .map_err(ReproError::plot)?;
            }
            let colours = [BLUE, GREEN, RED, MAGENTA];
            for (ci, (v, b, p)) in sel.iter().enumerate() {
                let tr = if pi == 0 { b } else { p };
                let c = colours[ci % colours.len()];
                let t0 = tr.t_s.first().copied().unwrap_or(0.0);
                chart
                    .draw_series(LineSeries::new(
                        tr.t_s
                            .iter()
                            .zip(&tr.e_m)
                            .filter(|(t, _)| **t - t0 <= t_max)
                            .map(|(t, e)| (t - t0, (e * 1e3).clamp(y_lo, y_hi))),
                        c.stroke_width(2),
                    ))
                    .map_err(ReproError::plot)?
                    .label(format!("{:.2} cm/s", 100.0 * v))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(ReproError::plot)?;
        }
        root.present().map_err(|e| ReproError::PlotFile {
            path: path.clone(),
            source: Box::new(e),
        })?;
        out.push(path.display().to_string());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settling_time_is_the_last_exit_from_the_band() {
        let t = [0.0, 0.1, 0.2, 0.3, 0.4];
        assert_eq!(
            settling_time(&t, &[0.0, 1.0, 0.2, 0.1, 0.0], 0.5),
            Some(0.2)
        );
        assert_eq!(
            settling_time(&t, &[0.0, 0.1, 0.2, 0.1, 0.0], 0.5),
            Some(0.0)
        );
        assert_eq!(settling_time(&t, &[0.0, 0.1, 0.2, 0.1, 0.9], 0.5), None);
        assert_eq!(
            settling_time(&t, &[0.0, f64::NAN, 0.0, 0.0, 0.0], 0.5),
            Some(0.2)
        );
    }

    #[test]
    fn bang_bang_catch_up_lands_on_the_belt() {
        for v in [0.0943, 0.266, 0.40] {
            let to = time_optimal(v, 0.1, 0.05, 10.0).unwrap();
            assert!(to.switch_s > 0.0 && to.switch_s < to.catch_up_s);
            assert!(to.settle_s <= to.catch_up_s);
            // Replayed on the cell at 10 us steps: within a few um of the workpiece.
            assert!(
                to.replay_final_abs_e_m < 20e-6,
                "{v}: {}",
                to.replay_final_abs_e_m
            );
        }
        // Faster belts take longer.
        let a = time_optimal(0.1, 0.1, 0.05, 10.0).unwrap();
        let b = time_optimal(0.3, 0.1, 0.05, 10.0).unwrap();
        assert!(b.catch_up_s > a.catch_up_s);
        assert!(time_optimal(1.5, 0.1, 0.05, 10.0).is_err());
    }

    #[test]
    fn no_controller_beats_the_time_optimal_bound() {
        let d = design(&ConveyorHinfConfig::tuned()).unwrap();
        for v in [0.20, 0.266, 0.40] {
            let (r, _) = run(&nominal_params(v), &d.discrete, Mode::Predictive).unwrap();
            let to = time_optimal(v, 0.1, 0.05, 10.0).unwrap();
            assert!(r.settling_s.unwrap() >= to.settle_s, "{v}");
        }
    }

    #[test]
    fn prediction_beats_the_baseline_at_high_speed() {
        let d = design(&ConveyorHinfConfig::tuned()).unwrap();
        let p = nominal_params(0.35);
        let (b, _) = run(&p, &d.discrete, Mode::Raw).unwrap();
        let (pr, tr) = run(&p, &d.discrete, Mode::Predictive).unwrap();
        assert!(pr.settling_s.unwrap() < 0.65);
        assert!(b
            .settling_s
            .is_none_or(|s| s > 2.0 * pr.settling_s.unwrap()));
        assert!(pr.peak_abs_e_m < b.peak_abs_e_m);
        // The sensor really saturated, and the trace starts with the table at rest, e ~ 0.
        assert!(pr.saturated_s > 0.01);
        assert!(tr.e_m[0].abs() < 1e-3);
    }

    #[test]
    fn hinf_report_is_consistent() {
        let h = hinf_design(RATE_HZ).unwrap();
        assert!(h.gamma_over_opt <= 1.02 && h.gamma_over_opt >= 1.0);
        assert!(h.achieved_norm_sweep <= h.gamma * (1.0 + 1e-9));
        assert!(h.closed_loop_sampled_spectral_radius < 1.0);
        assert_eq!(h.generalized_plant.a.len(), 4);
        // W3's 24,000 rad/s pole residualised: 3 of the 4 states remain.
        assert_eq!(h.controller_poles.len(), 3);
        assert_eq!(h.reduction_reference.order_full, 4);
        assert!(h.reduction_tuned.disk_margin_reduced.0 > 0.3);
        let text = h.to_string();
        assert!(text.contains("gamma_opt") && text.contains("Ak"));
        assert!(serde_json::to_string(&h).unwrap().contains("\"gamma\""));
    }

    #[test]
    fn reproduce_writes_plots_and_reports_the_paper_speeds() {
        let out = std::env::temp_dir().join(format!("rtcd-conveyor-test-{}", std::process::id()));
        let mut lines = 0;
        let r = reproduce(&out, 2, &mut |_| lines += 1).unwrap();
        assert!(lines > 3);
        for v in [9.43, 26.60, 5.0, 40.0] {
            assert!(
                r.rows.iter().any(|row| (row.speed_cm_s - v).abs() < 1e-9),
                "{v}"
            );
        }
        assert_eq!(r.monte_carlo.plants, 6);
        assert_eq!(r.monte_carlo.unstable_plants, 0);
        for p in &r.plots {
            let meta = std::fs::metadata(p).unwrap();
            assert!(meta.len() > 10_000, "{p}");
        }
        let text = r.to_string();
        assert!(text.contains("paper") && text.contains("0.50-0.65"));
        assert!(serde_json::to_string(&r)
            .unwrap()
            .contains("reference_rows"));
        let _ = std::fs::remove_dir_all(&out);
    }

    /// The full experiment, printed:
    /// `cargo test --release -p rtcd-repro conveyor::tests::full -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn full() {
        let h = hinf_design(RATE_HZ).unwrap();
        println!("{h}");
        let out = std::env::temp_dir().join("rtcd-conveyor");
        let r = reproduce(&out, 200, &mut |s| eprintln!("{s}")).unwrap();
        println!("{r}");
        assert!(r.checks.len() >= 7);
    }
}
