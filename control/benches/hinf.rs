//! Criterion benchmarks of the conveyor's H-infinity controller (targets: one controller
//! step under 1 us; synthesis + discretisation at start-up under 50 ms), and of the predictive
//! estimator's update.

use criterion::{criterion_group, criterion_main, Criterion};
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

criterion_group!(benches, bench);
criterion_main!(benches);
