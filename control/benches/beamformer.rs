//! Criterion benchmark: one 16-channel ping of 14,600 samples through the beam former
//! (target: at most 2 ms on one core).

use criterion::{criterion_group, criterion_main, Criterion};
use rtcd_control::beamformer::{Beamformer, BeamformerConfig, Detections, Method, Pulse};
use rtcd_sim::sonar::{Reflector, Scene, SonarConfig, SonarSim};
use std::hint::black_box;

fn config_for(sim: &SonarSim, method: Method) -> BeamformerConfig {
    let s = sim.config();
    BeamformerConfig {
        element_positions_m: sim.element_positions_m().to_vec(),
        carrier_hz: s.carrier_hz,
        sample_rate_hz: s.sample_rate_hz,
        samples_per_channel: s.samples_per_channel,
        pulse: Pulse::Transmitted(s.excitation),
        element_radius_m: s.element_radius_m,
        transmitter_radius_m: s.transmitter_radius_m,
        method,
        ..BeamformerConfig::default()
    }
}

fn bench(c: &mut Criterion) {
    let mut sim = SonarSim::new(SonarConfig::default()).expect("sim");
    let mut frame = vec![0i16; sim.frame_len()];
    let mut out = Detections::new();
    let scenes = [
        ("empty", Scene::default()),
        (
            "one_echo",
            Scene {
                reflectors: vec![Reflector {
                    range_m: 2.0,
                    bearing_rad: 0.35,
                    strength: 120.0,
                }],
            },
        ),
        (
            "three_echoes",
            Scene {
                reflectors: vec![
                    Reflector {
                        range_m: 1.2,
                        bearing_rad: -0.6,
                        strength: 60.0,
                    },
                    Reflector {
                        range_m: 2.5,
                        bearing_rad: 0.1,
                        strength: 150.0,
                    },
                    Reflector {
                        range_m: 3.7,
                        bearing_rad: 0.8,
                        strength: 900.0,
                    },
                ],
            },
        ),
    ];
    for (name, scene) in scenes {
        let air_c = sim
            .render(&scene, 1, &mut frame)
            .expect("render")
            .measured_air_temperature_c;
        let mut bf = Beamformer::new(config_for(&sim, Method::WidebandDas)).expect("beamformer");
        c.bench_function(&format!("beamformer_16x14600_{name}"), |b| {
            b.iter(|| {
                bf.process(black_box(&frame), air_c, &mut out)
                    .expect("process")
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
