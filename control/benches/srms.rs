//! Criterion benchmarks of the SRMS arm and its mu-tip controller (targets: one
//! controller evaluation in at most 2 us; the 20 s manoeuvre in at most 0.4 s of one core).
//!
//! * `mutip_torque`: one evaluation of the law (32) (reference and feedback) on a measured state
//!   mid-manoeuvre.
//! * `srms_step_1ms_digital`: one 1 ms implicit-midpoint step of the full nonlinear arm as the
//!   daemon's simulated plant takes it: the sampled outer torque held, the drive loop's joint-rate
//!   feedback evaluated inside the integrator. Each iteration steps from the next of 200
//!   consecutive states (with their integrator workspaces) of the manoeuvre from t = 5 s, so the
//!   figure is the mean over 0.2 s of motion, not one particular step.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use rtcd_control::mutip::{measure, MuTip, MuTipConfig};
use rtcd_sim::srms::{MidpointWorkspace, Srms, SrmsParams, VecQ};
use rtcd_sim::SimError;
use std::hint::black_box;

const H_S: f64 = 1e-3;

#[derive(Clone)]
struct Snapshot {
    t: f64,
    q: VecQ,
    qd: VecQ,
    ws: MidpointWorkspace,
    held: [f64; 6],
}

fn inner_step(plant: &Srms, ctrl: &MuTip, s: &mut Snapshot) -> Result<usize, SimError> {
    let held = s.held;
    plant.step_midpoint(&mut s.ws, s.t, H_S, &mut s.q, &mut s.qd, |_, q, qd| {
        let mut th = [0.0; 6];
        let mut thd = [0.0; 6];
        for i in 0..6 {
            th[i] = q[i];
            thd[i] = qd[i];
        }
        let inner = ctrl.inner_rate_torque(&th, &thd);
        let mut tau = held;
        for i in 0..6 {
            tau[i] += inner[i];
        }
        tau
    })
}

fn bench(c: &mut Criterion) {
    let cfg = MuTipConfig::fb23(1.0);
    let plant = Srms::new(SrmsParams::with_payload_scale(cfg.beta_t)).expect("plant");
    let ctrl = MuTip::new(cfg).expect("controller");

    // The digital loop from rest to t = 5 s, then 200 snapshots.
    let mut s = Snapshot {
        t: 0.0,
        q: VecQ::zeros(),
        qd: VecQ::zeros(),
        ws: MidpointWorkspace::default(),
        held: [0.0; 6],
    };
    let mut next = [0.0; 6];
    let mut snaps = Vec::new();
    for k in 0..5200 {
        s.held = next;
        next = ctrl.outer_torque(s.t, &measure(&plant, &s.q, &s.qd));
        if k >= 5000 {
            snaps.push(s.clone());
        }
        inner_step(&plant, &ctrl, &mut s).expect("step");
        s.t += H_S;
    }

    let m = measure(&plant, &snaps[0].q, &snaps[0].qd);
    let mut t = snaps[0].t;
    c.bench_function("mutip_torque", |b| {
        b.iter(|| {
            t += 1e-6;
            black_box(ctrl.torque(black_box(t), black_box(&m)))
        })
    });

    let mut i = 0usize;
    c.bench_function("srms_step_1ms_digital", |b| {
        b.iter_batched(
            || {
                i = (i + 1) % snaps.len();
                snaps[i].clone()
            },
            |mut s| black_box(inner_step(&plant, &ctrl, &mut s).expect("step")),
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
