//! Criterion benchmarks of the conveyor's H-infinity controller (targets: one controller
//! step under 1 us; synthesis + discretisation at start-up under 50 ms), of the predictive
//! estimator's update and of the catch-up law's step (through the braking curve's Newton
//! solve, outside the linear region).

use criterion::{criterion_group, criterion_main, Criterion};
use rtcd_control::catchup::{CatchUp, CatchUpConfig};
use rtcd_control::hinf::conveyor::{design, ConveyorHinfConfig};
use rtcd_control::predictive::{Mode, PredictiveConfig, PredictiveEstimator};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    for (name, cfg) in [
        ("reference", ConveyorHinfConfig::reference()),
        ("tuned", ConveyorHinfConfig::tuned()),
    ] {
        let d = design(&cfg).expect("design");
        let mut k = d.discrete;
        let mut i = 0u32;
        c.bench_function(&format!("hinf_step_{name}"), |b| {
            b.iter(|| {
                i = i.wrapping_add(1);
                let e = 1e-3 * ((i % 200) as f64 - 100.0) * 1e-2;
                black_box(k.step(black_box(e)))
            })
        });
        c.bench_function(&format!("hinf_design_{name}"), |b| {
            b.iter(|| black_box(design(black_box(&cfg)).expect("design")))
        });
    }
    let mut est = PredictiveEstimator::new(PredictiveConfig::new(
        Mode::Predictive,
        2e-3,
        1e-6,
        true,
        7.67e-5,
        1e-5,
    ))
    .expect("estimator");
    let mut n = 0i64;
    c.bench_function("predictive_update", |b| {
        b.iter(|| {
            n += 1;
            black_box(est.update(black_box(3 * n), black_box(n), 2e-3, true, 1e-3))
        })
    });
}

fn bench_catch_up(c: &mut Criterion) {
    let mut law = CatchUp::new(CatchUpConfig::new(0.1, 0.05, 10.0, 1e-3)).expect("catch-up");
    let mut i = 0u32;
    c.bench_function("catch_up_step", |b| {
        b.iter(|| {
            i = i.wrapping_add(1);
            if i.is_multiple_of(64) {
                law.reset();
            }
            // 2..5 mm of error: beyond the linear region, on the braking curve's branch.
            let e = 2e-3 + 3e-3 * ((i % 64) as f64 / 64.0);
            black_box(law.step(black_box(e), black_box(0.4), 0.0))
        })
    });
}

criterion_group!(benches, bench, bench_catch_up);
criterion_main!(benches);
