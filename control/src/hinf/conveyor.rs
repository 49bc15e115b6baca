//! The conveyor cell's H-infinity problem (shared/specs/conveyor.md): table axis
//! P(s) = K / (s (tau s + 1)) from volts to metres, mixed sensitivity with
//! w = [r, d], z = [W1 e, W2 u, W3 x_t], y = e, d an input disturbance weighted `disturbance_weight`.
//!
//! The weights are written, as in the spec, for lengths in `length_unit_m` (the paper's
//! centimetre): the SI problem uses r = length_unit_m * w_r, z1 = W1(e / length_unit_m) and
//! z3 = W3(x_t / length_unit_m), which is the same problem in other units. The plant's integrator
//! is moved to s = -integrator_shift_rad_s for synthesis only (the exact integrator puts a
//! Hamiltonian eigenvalue on the imaginary axis); the loop is then checked on the exact plant.

use super::discretise::{tustin, zoh, DiscreteController};
use super::error::HinfError;
use super::plant::GeneralizedPlant;
use super::reduce::{disk_margin_sampled, residualise_fast_modes, DiskMargin};
use super::state_space::{eigenvalues, spectral_abscissa, spectral_radius, StateSpace};
use super::synthesis::{central_controller, gamma_optimal, HinfSolution};
use nalgebra::{Complex, DMatrix};

/// A first-order weight (num[0] s + num[1]) / (den[0] s + den[1]) (den[0] may be 0 only with
/// num[0] = 0: a constant).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstOrderWeight {
    pub num: [f64; 2],
    pub den: [f64; 2],
}

impl FirstOrderWeight {
    pub const fn constant(k: f64) -> Self {
        Self {
            num: [0.0, k],
            den: [0.0, 1.0],
        }
    }
    /// Gain at s.
    pub fn at(&self, s: Complex<f64>) -> Complex<f64> {
        (s * self.num[0] + self.num[1]) / (s * self.den[0] + self.den[1])
    }
    /// (feedthrough, pole p > 0 or None, residue g): W = d + g / (s + p).
    fn parts(&self) -> Result<(f64, Option<(f64, f64)>), HinfError> {
        let [n1, n0] = self.num;
        let [d1, d0] = self.den;
        if d1 == 0.0 {
            if n1 != 0.0 || d0 == 0.0 {
                return Err(HinfError::WeightImproper);
            }
            return Ok((n0 / d0, None));
        }
        let p = d0 / d1;
        if p.is_nan() || p <= 0.0 {
            return Err(HinfError::WeightPoleUnstable { pole: -p });
        }
        let d = n1 / d1;
        let g = n0 / d1 - d * p;
        Ok((d, Some((p, g))))
    }
}

/// The mixed-sensitivity weights.
#[derive(Debug, Clone, PartialEq)]
pub struct ConveyorWeights {
    /// On the tracking error (sensitivity).
    pub w1: FirstOrderWeight,
    /// Optional further first-order factors of W1 (W1 = w1 * w1_extra[0] * ...), e.g. a second
    /// low-frequency zero for ramp tracking.
    pub w1_extra: Vec<FirstOrderWeight>,
    /// On the control voltage.
    pub w2: FirstOrderWeight,
    /// On the table position (complementary sensitivity).
    pub w3: FirstOrderWeight,
    /// Weight of the input disturbance d (V per unit d).
    pub disturbance_weight: f64,
    /// The length unit the weights are written for, m.
    pub length_unit_m: f64,
}

impl ConveyorWeights {
    /// The spec's starting point: W1 = (s/2 + 30)/(s + 0.003), W2 = 0.05,
    /// W3 = (s + 120)/(0.01 s + 240), d weighted 0.5, lengths in cm. gamma_opt = 1.087.
    pub fn reference() -> Self {
        Self {
            w1: FirstOrderWeight {
                num: [0.5, 30.0],
                den: [1.0, 0.003],
            },
            w1_extra: Vec::new(),
            w2: FirstOrderWeight::constant(0.05),
            w3: FirstOrderWeight {
                num: [1.0, 120.0],
                den: [0.01, 240.0],
            },
            disturbance_weight: 0.5,
            length_unit_m: 0.01,
        }
    }
}

impl ConveyorWeights {
    /// The weights the experiments use: the reference plus a second low-frequency factor
    /// (s + 30)/(s + 0.01) on W1, which asks for |S| falling as s^2 below ~30 rad/s (ramp
    /// tracking without the reference design's slow tail), and W2 = 0.1 (twice the reference's
    /// penalty on u, which keeps the integral action, and so the baseline, from getting too
    /// strong). gamma_opt = 1.994.
    pub fn tuned() -> Self {
        Self {
            w1_extra: vec![FirstOrderWeight {
                num: [1.0, 30.0],
                den: [1.0, 0.01],
            }],
            w2: FirstOrderWeight::constant(0.1),
            ..Self::reference()
        }
    }
}

impl Default for ConveyorWeights {
    /// The reference weights.
    fn default() -> Self {
        Self::reference()
    }
}

/// The table axis u (V) -> x_t (m), states [x_t, v_t], with the integrator at s = -shift.
pub fn table_plant(
    gain_m_per_v_s: f64,
    tau_s: f64,
    shift_rad_s: f64,
) -> Result<StateSpace, HinfError> {
    if !(gain_m_per_v_s > 0.0 && tau_s > 0.0 && shift_rad_s >= 0.0) {
        return Err(HinfError::PlantParameters {
            gain_m_per_v_s,
            tau_s,
            shift_rad_s,
        });
    }
    StateSpace::new(
        DMatrix::from_row_slice(2, 2, &[-shift_rad_s, 1.0, 0.0, -1.0 / tau_s]),
        DMatrix::from_row_slice(2, 1, &[0.0, gain_m_per_v_s / tau_s]),
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        DMatrix::zeros(1, 1),
    )
}

/// A signal of the generalized plant under construction: coefficients on the states and on
/// the inputs [w_r, d, u].
#[derive(Clone)]
struct Signal {
    x: Vec<f64>,
    w: [f64; 3],
}

/// Builder: states grow as weights are added.
struct Builder {
    a: Vec<Vec<f64>>,
    b: Vec<[f64; 3]>,
}

impl Builder {
    fn add_state(&mut self) -> usize {
        for r in self.a.iter_mut() {
            r.push(0.0);
        }
        let n = self.a.len() + 1;
        self.a.push(vec![0.0; n]);
        self.b.push([0.0; 3]);
        n - 1
    }
    /// Passes `s` through a first-order weight; returns the output signal.
    fn weight(&mut self, s: &Signal, w: &FirstOrderWeight) -> Result<Signal, HinfError> {
        let (d, dyn_part) = w.parts()?;
        let mut out = Signal {
            x: s.x.iter().map(|v| d * v).collect(),
            w: [d * s.w[0], d * s.w[1], d * s.w[2]],
        };
        if let Some((pole, g)) = dyn_part {
            let k = self.add_state();
            let sg = g.abs().sqrt();
            self.a[k][k] = -pole;
            for (j, v) in s.x.iter().enumerate() {
                self.a[k][j] += sg * v;
            }
            for j in 0..3 {
                self.b[k][j] += sg * s.w[j];
            }
            out.x.resize(self.a.len(), 0.0);
            out.x[k] = g.signum() * sg;
        }
        Ok(out)
    }
}

/// The generalized plant. States [x_t, v_t, then one per dynamic weight factor in the order
/// W1 (and its extra factors), W2, W3], inputs [r / length_unit, d, u], outputs [z1, z2, z3, y = e].
pub fn generalized_plant(
    gain_m_per_v_s: f64,
    tau_s: f64,
    shift_rad_s: f64,
    w: &ConveyorWeights,
) -> Result<GeneralizedPlant, HinfError> {
    let p = table_plant(gain_m_per_v_s, tau_s, shift_rad_s)?;
    let l = w.length_unit_m;
    if l.is_nan() || l <= 0.0 {
        return Err(HinfError::InvalidParameter {
            name: "length_unit_m",
            value: l,
            requirement: "positive",
        });
    }
    let kb = p.b[(1, 0)];
    let mut bld = Builder {
        a: vec![
            vec![p.a[(0, 0)], p.a[(0, 1)]],
            vec![p.a[(1, 0)], p.a[(1, 1)]],
        ],
        b: vec![[0.0; 3], [0.0, kb * w.disturbance_weight, kb]],
    };
    // e / l = w_r - x_t / l ; x_t / l ; u.
    let e_l = Signal {
        x: vec![-1.0 / l, 0.0],
        w: [1.0, 0.0, 0.0],
    };
    let x_l = Signal {
        x: vec![1.0 / l, 0.0],
        w: [0.0; 3],
    };
    let u = Signal {
        x: vec![0.0, 0.0],
        w: [0.0, 0.0, 1.0],
    };
    let mut z1 = bld.weight(&e_l, &w.w1).map_err(in_weight("W1", None))?;
    for (i, f) in w.w1_extra.iter().enumerate() {
        z1 = bld.weight(&z1, f).map_err(in_weight("W1", Some(i + 1)))?;
    }
    let z2 = bld.weight(&u, &w.w2).map_err(in_weight("W2", None))?;
    let z3 = bld.weight(&x_l, &w.w3).map_err(in_weight("W3", None))?;
    let n = bld.a.len();
    let (nw, nu, nz, ny) = (2, 1, 3, 1);
    let a = DMatrix::from_fn(n, n, |i, j| bld.a[i][j]);
    let b = DMatrix::from_fn(n, nw + nu, |i, j| bld.b[i][j]);
    let mut c = DMatrix::zeros(nz + ny, n);
    let mut d = DMatrix::zeros(nz + ny, nw + nu);
    for (row, sig) in [&z1, &z2, &z3].into_iter().enumerate() {
        for (j, v) in sig.x.iter().enumerate() {
            c[(row, j)] = *v;
        }
        for j in 0..3 {
            d[(row, j)] = sig.w[j];
        }
    }
    // y = e (m) = l w_r - x_t
    c[(3, 0)] = -1.0;
    d[(3, 0)] = l;
    GeneralizedPlant::new(StateSpace::new(a, b, c, d)?, nw, nu, nz, ny)
}

/// How the conveyor controller is designed.
#[derive(Debug, Clone, PartialEq)]
pub struct ConveyorHinfConfig {
    pub gain_m_per_v_s: f64,
    pub tau_s: f64,
    pub voltage_limit_v: f64,
    pub weights: ConveyorWeights,
    /// Integrator shift for synthesis, rad/s.
    pub integrator_shift_rad_s: f64,
    /// gamma = gamma_margin * gamma_opt (a little above the optimum keeps the controller well
    /// conditioned).
    pub gamma_margin: f64,
    /// Relative tolerance of the gamma bisection.
    pub gamma_rel_tol: f64,
    /// Task rate, Hz.
    pub rate_hz: f64,
    /// Observer-form anti-windup on the voltage limit.
    pub anti_windup: bool,
    /// Residualise the controller's real modes above the loop's Nyquist frequency (pi * rate)
    /// before discretising: W3's pole at 24,000 rad/s would otherwise become a controller pole
    /// near z = -0.85 at 1 kHz, ringing at half the sample rate.
    pub reduce_above_nyquist: bool,
}

impl ConveyorHinfConfig {
    /// The spec's reference weights (same as `default()`).
    pub fn reference() -> Self {
        Self::default()
    }
    /// The tuned weights ([`ConveyorWeights::tuned`]), otherwise as `default()`.
    pub fn tuned() -> Self {
        Self {
            weights: ConveyorWeights::tuned(),
            ..Self::default()
        }
    }
}

impl Default for ConveyorHinfConfig {
    fn default() -> Self {
        Self {
            gain_m_per_v_s: 0.10,
            tau_s: 0.05,
            voltage_limit_v: 10.0,
            weights: ConveyorWeights::default(),
            integrator_shift_rad_s: 0.001,
            gamma_margin: 1.01,
            gamma_rel_tol: 1e-4,
            rate_hz: 1000.0,
            anti_windup: true,
            reduce_above_nyquist: true,
        }
    }
}

/// The result of a design.
#[derive(Debug, Clone)]
pub struct ConveyorHinfDesign {
    /// The generalized plant synthesised on (shifted integrator).
    pub plant: GeneralizedPlant,
    pub gamma_opt: f64,
    /// Two-Riccati tests the bisection ran.
    pub bisection_tests: usize,
    pub solution: HinfSolution,
    /// The central controller as synthesised, e (m) -> u (V).
    pub controller_full: StateSpace,
    /// Its poles removed by the reduction, rad/s (none when off or none is above Nyquist).
    pub removed_poles_rad_s: Vec<f64>,
    /// Continuous controller e (m) -> u (V): the reduced one when reduction is on.
    pub controller: StateSpace,
    /// Its Tustin discretisation at the task rate.
    pub controller_discrete: StateSpace,
    /// Ready for the cycle.
    pub discrete: DiscreteController,
}

impl ConveyorHinfDesign {
    pub fn gamma(&self) -> f64 {
        self.solution.gamma
    }
}

/// Wraps a weight's error with the weight's name.
fn in_weight(weight: &'static str, factor: Option<usize>) -> impl FnOnce(HinfError) -> HinfError {
    move |e| HinfError::Weight {
        weight,
        factor,
        source: Box::new(e),
    }
}

/// Synthesis: bisection for gamma_opt, the central controller at gamma_margin * gamma_opt,
/// Tustin at the task rate.
pub fn design(cfg: &ConveyorHinfConfig) -> Result<ConveyorHinfDesign, HinfError> {
    if !(cfg.rate_hz > 0.0 && cfg.gamma_margin >= 1.0) {
        return Err(HinfError::DesignParameters {
            rate_hz: cfg.rate_hz,
            gamma_margin: cfg.gamma_margin,
        });
    }
    let plant = generalized_plant(
        cfg.gain_m_per_v_s,
        cfg.tau_s,
        cfg.integrator_shift_rad_s,
        &cfg.weights,
    )?;
    let (gamma_opt, tests) = gamma_optimal(&plant, cfg.gamma_rel_tol)?;
    let solution = central_controller(&plant, gamma_opt * cfg.gamma_margin)?;
    let controller_full = solution.controller.clone();
    let (controller, removed_poles_rad_s) = if cfg.reduce_above_nyquist {
        let r = residualise_fast_modes(&controller_full, std::f64::consts::PI * cfg.rate_hz)?;
        (r.controller, r.removed_poles_rad_s)
    } else {
        (controller_full.clone(), Vec::new())
    };
    let dt_s = 1.0 / cfg.rate_hz;
    let controller_discrete = tustin(&controller, dt_s)?;
    let discrete = DiscreteController::new(
        &controller_discrete,
        dt_s,
        cfg.voltage_limit_v,
        cfg.anti_windup,
    )?;
    Ok(ConveyorHinfDesign {
        plant,
        gamma_opt,
        bisection_tests: tests,
        solution,
        controller_full,
        removed_poles_rad_s,
        controller,
        controller_discrete,
        discrete,
    })
}

/// Continuous loop (plant with e = -x_t, no delay) with a continuous controller: closed-loop A.
pub fn loop_matrix_continuous(plant: &StateSpace, k: &StateSpace) -> DMatrix<f64> {
    let (np, nk) = (plant.order(), k.order());
    let mut a = DMatrix::zeros(np + nk, np + nk);
    // u = Ck xk + Dk e, e = -Cp xp
    a.view_mut((0, 0), (np, np))
        .copy_from(&(&plant.a - &plant.b * &k.d * &plant.c));
    a.view_mut((0, np), (np, nk)).copy_from(&(&plant.b * &k.c));
    a.view_mut((np, 0), (nk, np)).copy_from(&(-&k.b * &plant.c));
    a.view_mut((np, np), (nk, nk)).copy_from(&k.a);
    a
}

/// Sampled loop as the daemon runs it: plant ZOH at dt, discrete controller, its output applied
/// one cycle later. State [x_plant, x_controller, u_held].
pub fn loop_matrix_sampled(
    plant: &StateSpace,
    kd: &StateSpace,
    dt_s: f64,
) -> Result<DMatrix<f64>, HinfError> {
    let pd = zoh(plant, dt_s)?;
    let (np, nk) = (pd.order(), kd.order());
    let n = np + nk + 1;
    let mut a = DMatrix::zeros(n, n);
    a.view_mut((0, 0), (np, np)).copy_from(&pd.a);
    a.view_mut((0, np + nk), (np, 1)).copy_from(&pd.b);
    a.view_mut((np, 0), (nk, np)).copy_from(&(-&kd.b * &pd.c));
    a.view_mut((np, np), (nk, nk)).copy_from(&kd.a);
    a.view_mut((np + nk, 0), (1, np))
        .copy_from(&(-&kd.d * &pd.c));
    a.view_mut((np + nk, np), (1, nk)).copy_from(&kd.c);
    Ok(a)
}

/// Stability margins of the loop on the exact plant (integrator at 0) with gain K and tau:
/// (continuous spectral abscissa, sampled spectral radius with the one-cycle delay).
pub fn loop_stability(
    gain_m_per_v_s: f64,
    tau_s: f64,
    k: &StateSpace,
    kd: &StateSpace,
    dt_s: f64,
) -> Result<(f64, f64), HinfError> {
    let p = table_plant(gain_m_per_v_s, tau_s, 0.0)?;
    let ac = loop_matrix_continuous(&p, k);
    let ad = loop_matrix_sampled(&p, kd, dt_s)?;
    Ok((spectral_abscissa(&ac), spectral_radius(&ad)))
}

/// The disk margin of the sampled loop on the exact plant with gain K and tau: ZOH plant, the
/// discrete controller, its output applied one cycle later.
pub fn sampled_disk_margin(
    gain_m_per_v_s: f64,
    tau_s: f64,
    kd: &StateSpace,
    dt_s: f64,
) -> Result<DiskMargin, HinfError> {
    let p = table_plant(gain_m_per_v_s, tau_s, 0.0)?;
    disk_margin_sampled(&p, kd, dt_s, 1)
}

/// (continuous, sampled) closed-loop poles.
pub type LoopPoles = (Vec<Complex<f64>>, Vec<Complex<f64>>);

/// Closed-loop poles on the exact plant: (continuous, sampled with delay).
pub fn loop_poles(
    gain_m_per_v_s: f64,
    tau_s: f64,
    k: &StateSpace,
    kd: &StateSpace,
    dt_s: f64,
) -> Result<LoopPoles, HinfError> {
    let p = table_plant(gain_m_per_v_s, tau_s, 0.0)?;
    Ok((
        eigenvalues(&loop_matrix_continuous(&p, k)),
        eigenvalues(&loop_matrix_sampled(&p, kd, dt_s)?),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hinf::{closed_loop, hinf_norm_sweep};

    fn reference() -> ConveyorHinfDesign {
        design(&ConveyorHinfConfig::reference()).unwrap()
    }

    #[test]
    fn reference_gamma_is_near_the_spec_and_the_checks_hold() {
        let d = reference();
        // The spec expects gamma near 1.1.
        assert!(d.gamma_opt > 1.0 && d.gamma_opt < 1.2, "{}", d.gamma_opt);
        let s = &d.solution;
        assert!((s.gamma / d.gamma_opt - 1.01).abs() < 1e-12);
        assert!(
            s.x_residual < 1e-9 && s.y_residual < 1e-9,
            "{} {}",
            s.x_residual,
            s.y_residual
        );
        assert!(s.x_min_eig > -1e-7 * s.x.norm() && s.y_min_eig > -1e-7 * s.y.norm());
        assert!(s.rho_xy < s.gamma * s.gamma);
        // Just below the optimum the test must fail.
        assert!(central_controller(&d.plant, d.gamma_opt * 0.999).is_err());
    }

    #[test]
    fn achieved_norm_is_between_the_optimum_and_gamma() {
        for cfg in [ConveyorHinfConfig::reference(), ConveyorHinfConfig::tuned()] {
            let d = design(&cfg).unwrap();
            let cl = closed_loop(&d.plant, &d.controller).unwrap();
            assert!(spectral_abscissa(&cl.a) < 0.0);
            let est = hinf_norm_sweep(&cl, 1e-5, 1e6, 1500, None).unwrap();
            assert!(
                est.norm <= d.gamma() * (1.0 + 1e-9),
                "norm {} above gamma {}",
                est.norm,
                d.gamma()
            );
            // No controller beats the optimum (bisection tolerance 1e-4).
            assert!(
                est.norm >= d.gamma_opt * (1.0 - 2e-4),
                "norm {} below gamma_opt {}",
                est.norm,
                d.gamma_opt
            );
        }
    }

    #[test]
    fn loop_is_stable_on_the_true_plant_continuous_and_sampled() {
        for cfg in [ConveyorHinfConfig::reference(), ConveyorHinfConfig::tuned()] {
            let d = design(&cfg).unwrap();
            let (abscissa, radius) =
                loop_stability(0.10, 0.05, &d.controller, &d.controller_discrete, 1e-3).unwrap();
            assert!(abscissa < -1.0, "{abscissa}");
            assert!(radius < 0.999, "{radius}");
            // The +-30 % corners.
            for (k, tau) in [(0.07, 0.035), (0.07, 0.065), (0.13, 0.035), (0.13, 0.065)] {
                let (a, r) =
                    loop_stability(k, tau, &d.controller, &d.controller_discrete, 1e-3).unwrap();
                assert!(a < 0.0 && r < 1.0, "K {k} tau {tau}: {a} {r}");
            }
        }
    }

    #[test]
    fn integrator_shift_changes_gamma_little() {
        // With d in w the exact integrator is controllable from w, so the unshifted problem is
        // regular too here; the shift must not move the optimum.
        let w = ConveyorWeights::reference();
        let g0 = generalized_plant(0.1, 0.05, 0.0, &w).unwrap();
        let g1 = generalized_plant(0.1, 0.05, 0.001, &w).unwrap();
        let (a, _) = gamma_optimal(&g0, 1e-4).unwrap();
        let (b, _) = gamma_optimal(&g1, 1e-4).unwrap();
        assert!((a / b - 1.0).abs() < 0.01, "{a} vs {b}");
    }

    #[test]
    fn discrete_controller_matches_continuous_at_low_frequency() {
        let d = reference();
        let dt = 1e-3;
        for w in [0.1, 1.0, 10.0, 50.0] {
            let kc = d.controller.response(Complex::new(0.0, w)).unwrap()[(0, 0)];
            let kd = d
                .controller_discrete
                .response(Complex::new(0.0, w * dt).exp())
                .unwrap()[(0, 0)];
            assert!((kc - kd).norm() < 0.01 * kc.norm(), "w {w}: {kc} vs {kd}");
        }
        // And far above the loop's bandwidth they differ (the test can fail).
        let w = 2000.0;
        let kc = d.controller.response(Complex::new(0.0, w)).unwrap()[(0, 0)];
        let kd = d
            .controller_discrete
            .response(Complex::new(0.0, w * dt).exp())
            .unwrap()[(0, 0)];
        assert!((kc - kd).norm() > 0.01 * kc.norm());
    }

    #[test]
    fn discrete_controller_step_is_the_state_space_recursion() {
        let d = reference();
        let mut k = DiscreteController::new(&d.controller_discrete, 1e-3, 1e9, false).unwrap();
        let ss = &d.controller_discrete;
        let mut x = DMatrix::<f64>::zeros(ss.order(), 1);
        for i in 0..200 {
            let e = 1e-3 * ((i as f64) * 0.05).sin();
            let u_ref = (&ss.c * &x)[(0, 0)] + ss.d[(0, 0)] * e;
            x = &ss.a * &x + &ss.b * e;
            let u = k.step(e);
            assert!(
                (u - u_ref).abs() <= 1e-9 * u_ref.abs().max(1.0),
                "{u} vs {u_ref}"
            );
        }
    }

    #[test]
    fn discrete_controller_limits_its_output_and_resets() {
        let mut k = reference().discrete;
        let u = k.step(0.1); // 0.1 m of error asks for ~94 V
        assert_eq!(u, 10.0);
        k.reset();
        assert_eq!(k.step(-0.1), -10.0);
        k.reset();
        assert_eq!(k.step(0.0), 0.0);
        assert_eq!(k.step(f64::NAN), 0.0);
    }

    #[test]
    fn reduction_removes_the_weights_fast_pole_and_keeps_the_loop() {
        for cfg in [ConveyorHinfConfig::reference(), ConveyorHinfConfig::tuned()] {
            let d = design(&cfg).unwrap();
            let full = design(&ConveyorHinfConfig {
                reduce_above_nyquist: false,
                ..cfg.clone()
            })
            .unwrap();
            // W3's pole 240 / 0.01 = 24,000 rad/s, above pi * 1000.
            assert_eq!(d.removed_poles_rad_s.len(), 1);
            assert!((d.removed_poles_rad_s[0] / -24_000.0 - 1.0).abs() < 0.05);
            assert_eq!(d.controller.order() + 1, full.controller.order());
            // No discrete controller pole near z = -1 any more; the unreduced one has it.
            let most_negative = |ss: &StateSpace| {
                ss.poles()
                    .iter()
                    .map(|z| z.re)
                    .fold(f64::INFINITY, f64::min)
            };
            assert!(most_negative(&full.controller_discrete) < -0.8);
            assert!(most_negative(&d.controller_discrete) > -0.5);
            // The same controller below the loop's bandwidth (DC exactly).
            for w in [0.01, 1.0, 30.0, 100.0] {
                let s = Complex::new(0.0, w);
                let a = d.controller.response(s).unwrap()[(0, 0)];
                let b = full.controller.response(s).unwrap()[(0, 0)];
                assert!((a - b).norm() < 0.02 * b.norm(), "w {w}: {a} vs {b}");
            }
            // The closed loop with the reduced controller: stable, norm within 5 % of gamma.
            let cl = closed_loop(&d.plant, &d.controller).unwrap();
            assert!(spectral_abscissa(&cl.a) < 0.0);
            let est = hinf_norm_sweep(&cl, 1e-5, 1e6, 1500, None).unwrap();
            assert!(
                est.norm <= 1.05 * d.gamma(),
                "{} vs {}",
                est.norm,
                d.gamma()
            );
            // The sampled loop's disk margin is no worse with the reduced controller.
            let m_red = sampled_disk_margin(0.1, 0.05, &d.controller_discrete, 1e-3).unwrap();
            let m_full = sampled_disk_margin(0.1, 0.05, &full.controller_discrete, 1e-3).unwrap();
            assert!(
                m_red.alpha > 0.3 && m_full.alpha > 0.3,
                "{m_red:?} {m_full:?}"
            );
            assert!(m_red.alpha >= 0.95 * m_full.alpha, "{m_red:?} {m_full:?}");
        }
    }

    #[test]
    fn design_is_fast_enough_even_in_debug() {
        let t = std::time::Instant::now();
        let _ = design(&ConveyorHinfConfig::reference()).unwrap();
        // 50 ms is the target in release; a debug build may be ~5x slower.
        assert!(t.elapsed().as_secs_f64() < 0.5, "{:?}", t.elapsed());
    }
}
