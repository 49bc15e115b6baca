//! How Table II's rows converge with the integration step (the step is chosen with
//! numbers). Each row of the paper's experiment (the law inside the implicit-midpoint integrator)
//! is run at h = 0.25 ms as the reference and at 0.5, 1, 2 and 4 ms; printed: the largest relative
//! change of any of the row's five entries, the wall time and the model evaluations per step.
//!
//! `cargo run --release -p rtcd-repro --example srms_step_convergence` (about 40 s).
use rtcd_control::mutip::MuTipConfig;
use rtcd_repro::srms::{run_case, table2_cases, ControllerTiming, TableIIRow};

fn entries(r: &TableIIRow) -> [f64; 5] {
    [r.e_t_pos, r.e_b_pos, r.e_t_rate, r.e_b_rate, r.tau_norm_knm]
}

fn main() -> Result<(), rtcd_repro::ReproError> {
    let reference_s = 2.5e-4;
    println!("largest relative change of a row's entries against h = {reference_s} s");
    for (name, cfg) in table2_cases() {
        let cfg: MuTipConfig = cfg;
        let (r0, _, _) = run_case(name, cfg, ControllerTiming::Continuous, reference_s)?;
        let v0 = entries(&r0);
        let mut line = format!("{name:<8} beta_t {:<6}", cfg.beta_t);
        for h in [5e-4, 1e-3, 2e-3, 4e-3] {
            let (r, _, _) = run_case(name, cfg, ControllerTiming::Continuous, h)?;
            let worst = entries(&r)
                .iter()
                .zip(v0.iter())
                .map(|(a, b)| ((a - b) / b).abs())
                .fold(0.0, f64::max);
            line += &format!(
                " | h {:>4} ms: {worst:.1e} ({:.2} s, {:.1} ev/step)",
                h * 1e3,
                r.wall_s,
                r.model_evals_per_step
            );
        }
        println!("{line}");
    }
    Ok(())
}
