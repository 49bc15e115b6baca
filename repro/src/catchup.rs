//! The conveyor's catch-up under the voltage limit: the laws that use the actuator compared with
//! the linear H-infinity design and with the time-optimal bound, on the nominal plant at every
//! belt speed, at the corners of the +-30 % box and on Monte Carlo plants.
//!
//! Laws:
//! - the linear design (H-infinity, tuned weights, predictive estimate): the reference;
//! - a planned bang-bang feed-forward under +-`PLAN_V` (the schedule of the nominal model from
//!   the belt speed at the tracking start) with the H-infinity loop acting on the deviation of
//!   the error from the plan's: open loop through the catch-up;
//! - the proximate time-optimal servo ([`rtcd_control::catchup`]) at several braking fractions.
//!
//! The bound of each plant is its own time-optimal catch-up under |u| <= 10 V
//! ([`crate::conveyor::time_optimal`]); the nominal bound is printed beside it.

use crate::conveyor::{
    bang_bang_schedule, nominal_params, run_law, time_optimal, RunResult, TrackLaw, RATE_HZ,
};
use crate::error::ReproError;
use rtcd_control::catchup::{CatchUp, CatchUpConfig};
use rtcd_control::hinf::{spectral_radius, DiscreteController};
use rtcd_control::predictive::Mode;
use rtcd_sim::conveyor::ConveyorParams;
use serde::Serialize;
use std::fmt;

/// The planned feed-forward's voltage, V (a margin below the limit for the loop).
pub const PLAN_V: f64 = 9.0;
/// The braking fractions of the PTOS alternatives.
pub const DECEL_FRACTIONS: [f64; 4] = [0.5, 0.6, 0.7, 0.85];
/// Settling targets: multiples of the plant's time-optimal catch-up.
pub const NOMINAL_TARGET: f64 = 2.0;
pub const ROBUST_TARGET: f64 = 4.0;

/// Bang-bang feed-forward on the nominal model and the H-infinity loop on the deviation.
#[derive(Debug, Clone)]
pub struct PlannedCatchUp {
    hinf: DiscreteController,
    k: f64,
    tau: f64,
    dt: f64,
    u_limit: f64,
    plan: Option<(f64, f64, f64)>,
    n: u64,
    x_model: f64,
    v_model: f64,
    u_plan_prev: f64,
}

impl PlannedCatchUp {
    pub fn new(hinf: DiscreteController, k: f64, tau: f64, u_limit: f64) -> Self {
        Self {
            dt: hinf.dt_s(),
            hinf,
            k,
            tau,
            u_limit,
            plan: None,
            n: 0,
            x_model: 0.0,
            v_model: 0.0,
            u_plan_prev: 0.0,
        }
    }

    /// The plan's voltage over the cycle [s, s + dt]: the continuous schedule's mean over it,
    /// so that the held voltages move the model as the continuous plan does (its switching
    /// instants fall between samples).
    fn planned_u(&self, s: f64) -> f64 {
        let n = 16;
        (0..n)
            .map(|i| self.planned_u_at(s + (i as f64 + 0.5) * self.dt / n as f64))
            .sum::<f64>()
            / n as f64
    }

    fn planned_u_at(&self, s: f64) -> f64 {
        match self.plan {
            Some((t1, _, _)) if s < t1 => PLAN_V,
            Some((_, t2, _)) if s < t2 => -PLAN_V,
            Some((_, _, v_b)) => v_b / self.k,
            None => 0.0,
        }
    }
}

impl TrackLaw for PlannedCatchUp {
    fn start(&mut self) {
        self.hinf.reset();
        self.plan = None;
        self.n = 0;
        self.x_model = 0.0;
        self.v_model = 0.0;
        self.u_plan_prev = 0.0;
    }

    fn step(&mut self, e_fed_m: f64, belt_v: f64, _: f64) -> f64 {
        if self.plan.is_none() {
            // The command acts a cycle late: plan to end at -v_b dt, which the first cycle
            // (at rest) adds back.
            let (t1, t2) = bang_bang_schedule(belt_v, self.k, self.tau, PLAN_V, -belt_v * self.dt)
                .unwrap_or((0.0, 0.0));
            self.plan = Some((t1, t2, belt_v));
        }
        let v_b = self.plan.map_or(0.0, |p| p.2);
        let t = self.n as f64 * self.dt;
        let e_plan = v_b * t - self.x_model;
        // This command acts over [t + dt, t + 2 dt], the plan's [t, t + dt].
        let u_ff = self.planned_u(t);
        let u = (u_ff + self.hinf.step(e_fed_m - e_plan)).clamp(-self.u_limit, self.u_limit);
        // The model under the plan's part of the command applied now.
        let a = (-self.dt / self.tau).exp();
        let v_ss = self.k * self.u_plan_prev;
        self.x_model += v_ss * self.dt + (self.v_model - v_ss) * self.tau * (1.0 - a);
        self.v_model = v_ss + (self.v_model - v_ss) * a;
        self.u_plan_prev = u_ff;
        self.n += 1;
        u
    }
}

/// A law's settling against the bound at one belt speed.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct LawRun {
    pub settling_s: Option<f64>,
    /// settling / the plant's time-optimal catch-up.
    pub ratio: Option<f64>,
    pub peak_abs_e_m: f64,
    pub peak_abs_u_v: f64,
}

impl LawRun {
    fn of(r: &RunResult, bound_s: f64) -> Self {
        Self {
            settling_s: r.settling_s,
            ratio: r.settling_s.map(|s| s / bound_s),
            peak_abs_e_m: r.peak_abs_e_m,
            peak_abs_u_v: r.peak_abs_u_v,
        }
    }
}

/// One row of the nominal sweep.
#[derive(Debug, Clone, Serialize)]
pub struct CatchUpRow {
    pub speed_cm_s: f64,
    pub bound_s: f64,
    /// The least settling time into the band any law under |u| <= 10 V can have, s.
    pub band_bound_s: f64,
    pub linear: LawRun,
    pub catch_up: LawRun,
}

/// One plant of the box, worst over the speeds.
#[derive(Debug, Clone, Serialize)]
pub struct PlantRow {
    pub k_m_per_v_s: f64,
    pub tau_s: f64,
    /// Worst ratio to the plant's own bound, and the speed where it is, cm/s (the linear
    /// design's only at the corners).
    pub linear_worst_ratio: Option<f64>,
    pub catch_up_worst_ratio: Option<f64>,
    pub catch_up_worst_at_cm_s: f64,
    /// The catch-up's worst settling over the nominal plant's bound at the same speed.
    pub catch_up_worst_ratio_nominal_bound: Option<f64>,
    pub catch_up_peak_abs_u_v: f64,
    /// The sampled linear region's spectral radius on this plant.
    pub linear_region_spectral_radius: f64,
}

/// An alternative's summary.
#[derive(Debug, Clone, Serialize)]
pub struct Alternative {
    pub name: String,
    pub nominal_worst_ratio: Option<f64>,
    pub corners_worst_ratio: Option<f64>,
    pub peak_abs_u_v: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct CatchUpReport {
    pub chosen: String,
    pub config: String,
    pub alternatives: Vec<Alternative>,
    pub rows: Vec<CatchUpRow>,
    pub corners: Vec<PlantRow>,
    /// Monte Carlo plants (without the corners): the worst of them, and counts.
    pub mc_plants: usize,
    pub mc_worst: Option<PlantRow>,
    pub mc_unsettled_runs: usize,
    pub mc_over_target: usize,
    pub mc_unstable_linear_regions: usize,
    pub mc_peak_abs_u_v: f64,
}

fn worst(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.max(y)),
        _ => None,
    }
}

fn params(v: f64, k: f64, tau: f64, seed: u64) -> ConveyorParams {
    ConveyorParams {
        gain_m_per_v_s: k,
        tau_s: tau,
        seed,
        ..nominal_params(v)
    }
}

/// The PTOS on the nominal model (what the controller knows) at the experiments' rate, with the
/// one-cycle delay of the experiments' loop.
pub fn catch_up_config(decel_fraction: f64) -> CatchUpConfig {
    CatchUpConfig {
        decel_fraction,
        delay_cycles: 1,
        ..CatchUpConfig::new(0.10, 0.05, 10.0, 1.0 / RATE_HZ)
    }
}

/// The worst settling ratio of `law` over `speeds` on plant (k, tau), with its speed and peak u.
fn plant_worst(
    law: &mut dyn TrackLaw,
    k: f64,
    tau: f64,
    speeds: &[f64],
    seed: u64,
) -> Result<(Option<f64>, f64, f64, usize), ReproError> {
    let mut w = Some(0.0);
    let mut at = 0.0;
    let mut peak_u: f64 = 0.0;
    let mut unsettled = 0;
    for &v in speeds {
        let bound = time_optimal(v, k, tau, 10.0)?.catch_up_s;
        let (r, _) = run_law(&params(v, k, tau, seed), law, Mode::Predictive)?;
        let run = LawRun::of(&r, bound);
        peak_u = peak_u.max(run.peak_abs_u_v);
        if run.ratio.is_none() {
            unsettled += 1;
        }
        let before = w;
        w = worst(w, run.ratio);
        if w != before || run.ratio.is_none() {
            at = 100.0 * v;
        }
    }
    Ok((w, at, peak_u, unsettled))
}

/// The comparison; `hinf` is the linear design's discrete controller, `mc` the Monte Carlo
/// plants (K, tau) beside the 4 corners.
pub fn compare(
    hinf: &DiscreteController,
    speeds: &[f64],
    mc: &[(f64, f64)],
    chosen_decel_fraction: f64,
    progress: &mut dyn FnMut(&str),
) -> Result<CatchUpReport, ReproError> {
    let (k0, tau0) = (0.10, 0.05);
    let corners = [
        (0.7 * k0, 0.7 * tau0),
        (0.7 * k0, 1.3 * tau0),
        (1.3 * k0, 0.7 * tau0),
        (1.3 * k0, 1.3 * tau0),
    ];
    progress("catch-up: the alternatives on the nominal plant and the corners");
    let mut alternatives = Vec::new();
    let mut laws: Vec<(String, Box<dyn TrackLaw>)> = vec![
        ("linear H-infinity (predictive)".into(), Box::new(*hinf)),
        (
            format!("bang-bang feed-forward +-{PLAN_V} V, H-infinity on the deviation"),
            Box::new(PlannedCatchUp::new(*hinf, k0, tau0, 10.0)),
        ),
    ];
    for a in DECEL_FRACTIONS {
        laws.push((
            format!("PTOS, braking fraction {a}"),
            Box::new(CatchUp::new(catch_up_config(a))?),
        ));
    }
    for (name, law) in laws.iter_mut() {
        let (nominal, _, pu, _) = plant_worst(law.as_mut(), k0, tau0, speeds, 1)?;
        let mut corner_w = Some(0.0);
        let mut peak_u = pu;
        for (i, &(k, tau)) in corners.iter().enumerate() {
            let (w, _, pu, _) = plant_worst(law.as_mut(), k, tau, speeds, 100 + i as u64)?;
            corner_w = worst(corner_w, w);
            peak_u = peak_u.max(pu);
        }
        alternatives.push(Alternative {
            name: name.clone(),
            nominal_worst_ratio: nominal,
            corners_worst_ratio: corner_w,
            peak_abs_u_v: peak_u,
        });
    }

    let cfg = catch_up_config(chosen_decel_fraction);
    let mut law = CatchUp::new(cfg)?;
    let mut lin = *hinf;
    progress("catch-up: the nominal sweep");
    let mut rows = Vec::new();
    for &v in speeds {
        let to = time_optimal(v, k0, tau0, 10.0)?;
        let bound = to.catch_up_s;
        let p = params(v, k0, tau0, 1);
        let (rl, _) = run_law(&p, &mut lin, Mode::Predictive)?;
        let (rc, _) = run_law(&p, &mut law, Mode::Predictive)?;
        rows.push(CatchUpRow {
            speed_cm_s: 100.0 * v,
            bound_s: bound,
            band_bound_s: to.settle_s,
            linear: LawRun::of(&rl, bound),
            catch_up: LawRun::of(&rc, bound),
        });
    }
    let nominal_bound: Vec<f64> = rows.iter().map(|r| r.bound_s).collect();
    let mut plant_row = |k: f64, tau: f64, seed: u64, with_linear: bool| {
        let (cw, at, pu, unsettled) = plant_worst(&mut law, k, tau, speeds, seed)?;
        let linear_worst_ratio = if with_linear {
            plant_worst(&mut lin, k, tau, speeds, seed)?.0
        } else {
            None
        };
        // The same worst settling over the nominal plant's bound at that speed.
        let i = speeds
            .iter()
            .position(|v| (100.0 * v - at).abs() < 1e-9)
            .unwrap_or(0);
        let own = time_optimal(speeds[i], k, tau, 10.0)?.catch_up_s;
        let rho = spectral_radius(&law.linear_loop_matrix(k, tau));
        Ok::<_, ReproError>((
            PlantRow {
                k_m_per_v_s: k,
                tau_s: tau,
                linear_worst_ratio,
                catch_up_worst_ratio: cw,
                catch_up_worst_at_cm_s: at,
                catch_up_worst_ratio_nominal_bound: cw.map(|r| r * own / nominal_bound[i]),
                catch_up_peak_abs_u_v: pu,
                linear_region_spectral_radius: rho,
            },
            unsettled,
        ))
    };
    progress("catch-up: the corners");
    let mut corner_rows = Vec::new();
    for (i, &(k, tau)) in corners.iter().enumerate() {
        corner_rows.push(plant_row(k, tau, 100 + i as u64, true)?.0);
    }
    progress(&format!("catch-up: {} Monte Carlo plants", mc.len()));
    let mut report = CatchUpReport {
        chosen: format!("PTOS, braking fraction {chosen_decel_fraction}"),
        config: format!("{cfg:?}"),
        alternatives,
        rows,
        corners: corner_rows,
        mc_plants: mc.len(),
        mc_worst: None,
        mc_unsettled_runs: 0,
        mc_over_target: 0,
        mc_unstable_linear_regions: 0,
        mc_peak_abs_u_v: 0.0,
    };
    for (i, &(k, tau)) in mc.iter().enumerate() {
        let (row, unsettled) = plant_row(k, tau, 1000 + i as u64, false)?;
        report.mc_unsettled_runs += unsettled;
        report.mc_peak_abs_u_v = report.mc_peak_abs_u_v.max(row.catch_up_peak_abs_u_v);
        if row.linear_region_spectral_radius >= 1.0 {
            report.mc_unstable_linear_regions += 1;
        }
        if row.catch_up_worst_ratio.is_none_or(|r| r > ROBUST_TARGET) {
            report.mc_over_target += 1;
        }
        let worse = match (&report.mc_worst, row.catch_up_worst_ratio) {
            (None, _) => true,
            (Some(_), None) => true,
            (Some(w), Some(r)) => w.catch_up_worst_ratio.is_some_and(|x| r > x),
        };
        if worse {
            report.mc_worst = Some(row);
        }
    }
    Ok(report)
}

impl CatchUpReport {
    /// Worst ratio of the catch-up on the nominal plant.
    pub fn nominal_worst(&self) -> Option<f64> {
        self.rows
            .iter()
            .try_fold(0.0f64, |m, r| r.catch_up.ratio.map(|x| m.max(x)))
    }
    /// Rows where the catch-up settled faster than the band's bound allows (by more than a
    /// cycle, the sampling of the settling instant): none if the bound and the runs are right.
    pub fn beats_band_bound(&self) -> usize {
        self.rows
            .iter()
            .filter(|r| {
                r.catch_up
                    .settling_s
                    .is_some_and(|s| s + 1.0 / RATE_HZ < r.band_bound_s)
            })
            .count()
    }
    /// Worst ratio over the corners and the Monte Carlo plants.
    pub fn robust_worst(&self) -> Option<f64> {
        self.corners
            .iter()
            .chain(self.mc_worst.iter())
            .try_fold(0.0f64, |m, r| r.catch_up_worst_ratio.map(|x| m.max(x)))
    }
    /// Largest |u| of the catch-up anywhere.
    pub fn peak_abs_u_v(&self) -> f64 {
        self.rows
            .iter()
            .map(|r| r.catch_up.peak_abs_u_v)
            .chain(self.corners.iter().map(|r| r.catch_up_peak_abs_u_v))
            .fold(self.mc_peak_abs_u_v, f64::max)
    }
}

fn ratio(o: Option<f64>) -> String {
    o.map_or("n.s.".into(), |v| format!("{v:.2}x"))
}

fn secs(o: Option<f64>) -> String {
    o.map_or("n.s.".into(), |v| format!("{v:.3}"))
}

impl fmt::Display for CatchUpReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Catch-up under |u| <= 10 V: settling over each plant's time-optimal catch-up (targets: <= {NOMINAL_TARGET}x nominal, <= {ROBUST_TARGET}x over the +-30 % box)"
        )?;
        writeln!(
            f,
            "  alternatives (worst over 5..40 cm/s):              nominal  corners  peak |u| V"
        )?;
        for a in &self.alternatives {
            writeln!(
                f,
                "    {:<62} {:>7}  {:>7}  {:6.2}",
                a.name,
                ratio(a.nominal_worst_ratio),
                ratio(a.corners_worst_ratio),
                a.peak_abs_u_v
            )?;
        }
        writeln!(f, "  chosen: {} ({})", self.chosen, self.config)?;
        writeln!(
            f,
            "  belt cm/s | bound s (band s) | linear: settle s  ratio  peak |u| V | catch-up: settle s  ratio  peak |u| V  peak e mm"
        )?;
        for r in &self.rows {
            writeln!(
                f,
                "  {:9.2} | {:7.4} ({:6.4}) | {:>15}  {:>6}  {:9.2} | {:>17}  {:>6}  {:10.2}  {:9.2}",
                r.speed_cm_s,
                r.bound_s,
                r.band_bound_s,
                secs(r.linear.settling_s),
                ratio(r.linear.ratio),
                r.linear.peak_abs_u_v,
                secs(r.catch_up.settling_s),
                ratio(r.catch_up.ratio),
                r.catch_up.peak_abs_u_v,
                1e3 * r.catch_up.peak_abs_e_m
            )?;
        }
        writeln!(
            f,
            "  plant K m/(V s), tau s | linear worst | catch-up worst (at cm/s) | over nominal bound | peak |u| V | linear-region rho"
        )?;
        let plant = |f: &mut fmt::Formatter<'_>, label: &str, r: &PlantRow, linear_run: bool| {
            writeln!(
                f,
                "  {label:<7} {:.3}, {:.4} | {:>12} | {:>8} ({:5.2})         | {:>18} | {:10.2} | {:.5}",
                r.k_m_per_v_s,
                r.tau_s,
                if linear_run {
                    ratio(r.linear_worst_ratio)
                } else {
                    "-".into()
                },
                ratio(r.catch_up_worst_ratio),
                r.catch_up_worst_at_cm_s,
                ratio(r.catch_up_worst_ratio_nominal_bound),
                r.catch_up_peak_abs_u_v,
                r.linear_region_spectral_radius
            )
        };
        for r in &self.corners {
            plant(f, "corner", r, true)?;
        }
        if let Some(r) = &self.mc_worst {
            // The linear design's Monte Carlo figures are in the sweep's Monte Carlo line.
            plant(f, "MC worst", r, false)?;
        }
        writeln!(
            f,
            "  Monte Carlo: {} plants, {} over {ROBUST_TARGET}x, {} unsettled runs, {} unstable linear regions, peak |u| {:.2} V",
            self.mc_plants,
            self.mc_over_target,
            self.mc_unsettled_runs,
            self.mc_unstable_linear_regions,
            self.mc_peak_abs_u_v
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rtcd_control::hinf::conveyor::{design, ConveyorHinfConfig};

    #[test]
    fn the_catch_up_beats_the_linear_design_and_the_plan_follows_its_schedule() {
        let d = design(&ConveyorHinfConfig::tuned()).unwrap();
        let r = compare(
            &d.discrete,
            &[0.0943, 0.40],
            &[(0.08, 0.06)],
            0.6,
            &mut |_| {},
        )
        .unwrap();
        for row in &r.rows {
            assert!(row.catch_up.ratio.unwrap() < row.linear.ratio.unwrap());
            assert!(
                row.catch_up.settling_s.unwrap() + 1e-3 >= row.band_bound_s,
                "{row:?}"
            );
            assert!(row.catch_up.peak_abs_u_v <= 10.0);
        }
        // The planned feed-forward on the nominal plant is near the bound (it is the bound's
        // schedule at 9 V).
        let plan = &r.alternatives[1];
        assert!(plan.nominal_worst_ratio.unwrap() < 1.5, "{plan:?}");
        assert_eq!(r.mc_plants, 1);
        assert_eq!(r.beats_band_bound(), 0);
        let text = r.to_string();
        assert!(text.contains("PTOS") && text.contains("bound"));
    }
}
