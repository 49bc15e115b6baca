//! The beam former against the channel it works in: a ground bounce behind every echo
//! (multipath), and air whose temperature is not what the beam former was built for.
//!
//! * [`ground_bounce`]: one reflector over a reflecting ground. The ground's depth below the array
//!   is chosen per trial so that the first bounce (out by the ground and back directly, or out
//!   directly and back by the ground: equal lengths at the array centre) arrives
//!   `bounce_behind_m` (2 to 15 cm, uniform) behind the direct echo in range, and its reflection
//!   coefficient so that those two bounced paths together reach `level_db` (-6 or 0 dB) of the
//!   direct echo's amplitude at the centre element; the double bounce follows at twice the delay.
//!   The path back by the ground arrives at the line array from a smaller cone angle,
//!   `sin(theta) r / sqrt(r^2 + 4 h^2)`: up to 7 degrees from the target's bearing. A ping is a
//!   ghost ping when any detection is more than 3 degrees from the target's bearing, a miss when
//!   no detection is within 3 degrees and 10 cm of it.
//! * [`air_temperature`]: one reflector in air 15..25 C (uniform per trial, drifting during the
//!   run), the beam former given either the fixed 20 C it was built for or the frame's measured
//!   temperature (sensor of +-0.5 C calibration error and 0.05 C reading noise): bearing RMSE
//!   beside the Cramer-Rao bound at 20 dB.

use crate::error::ReproError;
use crate::sonar::{array_config, beamformer_config, crb_var_rad2, strength_for, upper95};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rtcd_control::beamformer::{Beamformer, Detections};
use rtcd_sim::sonar::{Reflector, Scene, SonarConfig, SonarSim, Surface};
use serde::Serialize;

/// One (bounce level, SNR) cell of the ground-bounce Monte Carlo.
#[derive(Debug, Clone, Serialize)]
pub struct BounceCell {
    /// The first bounce's amplitude over the direct echo's, dB.
    pub level_db: f64,
    pub snr_db: f64,
    pub trials: usize,
    /// Pings with a detection more than 3 degrees from the target's bearing.
    pub ghost_pings: usize,
    /// Pings without a detection within 3 degrees and 10 cm of the target.
    pub missed_pings: usize,
    /// Pings with a ghost, a miss or both.
    pub bad_pings: usize,
    /// Bearing RMSE of the detection nearest the target (good pings), deg.
    pub rmse_deg: f64,
}

impl BounceCell {
    /// Pings that are not clean (a ghost or a miss), over all.
    pub fn bad_rate(&self) -> f64 {
        self.bad() as f64 / self.trials.max(1) as f64
    }
    /// Pings with a ghost, a miss or both (each counted once).
    pub fn bad(&self) -> usize {
        self.bad_pings
    }
}

/// The ground's depth and reflection coefficient that put the first bounce of a reflector at
/// `range_m` (on any bearing) `behind_m` behind the direct echo at `level` of its amplitude, at
/// the centre element of `cfg`'s array.
pub fn ground_for(
    cfg: &SonarConfig,
    reflector: &Reflector,
    behind_m: f64,
    level: f64,
) -> Result<Surface, ReproError> {
    let r = reflector.range_m;
    // One leg by the ground is sqrt(r^2 + 4 h^2) long: r + 2 behind_m.
    let depth_m = (behind_m * (r + behind_m)).sqrt();
    let probe = SonarSim::new(SonarConfig {
        surfaces: vec![Surface::ground(depth_m, 1.0)],
        ..cfg.clone()
    })?;
    let centre = probe.channels() / 2;
    let paths = probe.echo_paths(reflector, centre);
    let direct = paths[0].amplitude_lsb;
    let once: f64 = paths
        .iter()
        .filter(|p| p.bounces == 1)
        .map(|p| p.amplitude_lsb)
        .sum();
    Ok(Surface::ground(depth_m, (level * direct / once).min(1.0)))
}

/// The ground-bounce Monte Carlo at each level and SNR, `trials` pings a cell.
pub fn ground_bounce(
    levels_db: &[f64],
    snrs_db: &[f64],
    trials: usize,
    seed: u64,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<BounceCell>, ReproError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut frame = vec![0i16; 16 * rtcd_sim::sonar::SAMPLES_PER_CHANNEL];
    let mut out = Detections::new();
    let mut bf = Beamformer::new(beamformer_config(&array_config(2.0, 0)?)?)?;
    let mut cells = Vec::new();
    for &level_db in levels_db {
        for &snr_db in snrs_db {
            let mut cell = BounceCell {
                level_db,
                snr_db,
                trials,
                ghost_pings: 0,
                missed_pings: 0,
                bad_pings: 0,
                rmse_deg: 0.0,
            };
            let mut sq = 0.0;
            let mut good = 0usize;
            for t in 0..trials {
                let base = array_config(2.0, rng.random())?;
                let th = rng.random_range(-60f64..=60.0).to_radians();
                let r = rng.random_range(1.0..4.0);
                let behind = rng.random_range(0.02..=0.15);
                let mut refl = Reflector {
                    range_m: r,
                    bearing_rad: th,
                    strength: 1.0,
                };
                let ground = ground_for(&base, &refl, behind, 10f64.powf(level_db / 20.0))?;
                let mut sim = SonarSim::new(SonarConfig {
                    surfaces: vec![ground],
                    ..base
                })?;
                refl.strength = strength_for(&sim, r, th, snr_db);
                let air_c = sim
                    .render(
                        &Scene {
                            reflectors: vec![refl],
                        },
                        t as u64,
                        &mut frame,
                    )?
                    .measured_air_temperature_c;
                bf.process(&frame, air_c, &mut out)?;
                let dets = out.as_slice();
                let ghost = dets
                    .iter()
                    .any(|d| (d.bearing_rad - th).abs().to_degrees() > 3.0);
                let hit = dets
                    .iter()
                    .filter(|d| {
                        (d.bearing_rad - th).abs().to_degrees() <= 3.0
                            && (d.range_m - r).abs() < 0.1
                    })
                    .min_by(|a, b| {
                        (a.bearing_rad - th)
                            .abs()
                            .total_cmp(&(b.bearing_rad - th).abs())
                    });
                cell.ghost_pings += ghost as usize;
                cell.missed_pings += hit.is_none() as usize;
                cell.bad_pings += (ghost || hit.is_none()) as usize;
                if let Some(d) = hit {
                    sq += (d.bearing_rad - th).powi(2);
                    good += 1;
                }
            }
            cell.rmse_deg = (sq / good.max(1) as f64).sqrt().to_degrees();
            progress(&format!(
                "sonar: ground bounce {level_db:+} dB, SNR {snr_db:+} dB: {} ghost, {} missed of {trials}",
                cell.ghost_pings, cell.missed_pings
            ));
            cells.push(cell);
        }
    }
    Ok(cells)
}

/// Bearing accuracy in air off the beam former's assumption.
#[derive(Debug, Clone, Serialize)]
pub struct AirCell {
    /// "assumed 20 C" or "measured".
    pub temperature_source: String,
    pub snr_db: f64,
    pub trials: usize,
    /// Pings without a detection within 3 degrees and 10 cm of the target.
    pub gross: usize,
    pub rmse_deg: f64,
    pub crb_deg: f64,
    pub rmse_over_crb: f64,
}

/// One reflector in air of a temperature drawn per trial in `20 +- spread_c` C, drifting
/// during the run; the beam former given the fixed 20 C (first cell) or each frame's measured
/// temperature (second cell).
pub fn air_temperature(
    spread_c: f64,
    snr_db: f64,
    trials: usize,
    seed: u64,
) -> Result<[AirCell; 2], ReproError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut frame = vec![0i16; 16 * rtcd_sim::sonar::SAMPLES_PER_CHANNEL];
    let mut out = Detections::new();
    let mut bf = Beamformer::new(beamformer_config(&array_config(2.0, 0)?)?)?;
    let nominal_c = bf.config().nominal_air_temperature_c;
    let mut acc = [(0.0f64, 0.0f64, 0usize, 0usize); 2];
    for _ in 0..trials {
        let mean_c = 20.0 + rng.random_range(-spread_c..=spread_c);
        let cfg = SonarConfig {
            temperature_c: mean_c,
            temperature_drift_c: 1.0,
            temperature_drift_period_s: 60.0,
            temperature_sensor_accuracy_c: 0.5,
            temperature_sensor_noise_c: 0.05,
            ..array_config(2.0, rng.random())?
        };
        let mut sim = SonarSim::new(cfg)?;
        let th = rng.random_range(-60f64..=60.0).to_radians();
        let r = rng.random_range(1.0..4.0);
        let st = strength_for(&sim, r, th, snr_db);
        // A ping somewhere in the drift's cycle.
        let ping = rng.random_range(0..1500u64);
        let stats = sim.render(
            &Scene {
                reflectors: vec![Reflector {
                    range_m: r,
                    bearing_rad: th,
                    strength: st,
                }],
            },
            ping,
            &mut frame,
        )?;
        let lambda = rtcd_sim::sonar::speed_of_sound_m_per_s(stats.air_temperature_c)
            / sim.config().carrier_hz;
        let crb = crb_var_rad2(
            sim.element_positions_m(),
            lambda,
            10f64.powf(snr_db / 10.0),
            th,
        );
        for (i, air_c) in [nominal_c, stats.measured_air_temperature_c]
            .into_iter()
            .enumerate()
        {
            bf.process(&frame, air_c, &mut out)?;
            let best = out
                .as_slice()
                .iter()
                .filter(|d| (d.range_m - r).abs() < 0.1)
                .min_by(|a, b| {
                    (a.bearing_rad - th)
                        .abs()
                        .total_cmp(&(b.bearing_rad - th).abs())
                });
            match best {
                Some(d) if (d.bearing_rad - th).abs().to_degrees() <= 3.0 => {
                    acc[i].0 += (d.bearing_rad - th).powi(2);
                    acc[i].1 += crb;
                    acc[i].2 += 1;
                }
                _ => acc[i].3 += 1,
            }
        }
    }
    let cell = |i: usize, name: &str| {
        let (sq, crb, good, gross) = acc[i];
        let rmse = (sq / good.max(1) as f64).sqrt().to_degrees();
        let crb = (crb / good.max(1) as f64).sqrt().to_degrees();
        AirCell {
            temperature_source: name.into(),
            snr_db,
            trials,
            gross,
            rmse_deg: rmse,
            crb_deg: crb,
            rmse_over_crb: rmse / crb,
        }
    };
    Ok([cell(0, "assumed 20 C"), cell(1, "measured")])
}

/// Pooled bad pings of the cells at `level_db`: (bad, trials, 95% upper bound).
pub fn pooled(cells: &[BounceCell], level_db: f64) -> (usize, usize, f64) {
    let (k, n) = cells
        .iter()
        .filter(|c| c.level_db == level_db)
        .fold((0, 0), |a, c| (a.0 + c.bad(), a.1 + c.trials));
    (k, n, upper95(k, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ground_is_placed_for_the_asked_delay_and_level() {
        let cfg = array_config(2.0, 3).unwrap();
        let refl = Reflector {
            range_m: 2.0,
            bearing_rad: 0.4,
            strength: 1.0,
        };
        let g = ground_for(&cfg, &refl, 0.08, 0.5).unwrap();
        let sim = SonarSim::new(SonarConfig {
            surfaces: vec![g],
            ..cfg
        })
        .unwrap();
        let paths = sim.echo_paths(&refl, sim.channels() / 2);
        let direct = paths[0];
        let once: Vec<_> = paths.iter().filter(|p| p.bounces == 1).collect();
        assert_eq!(once.len(), 2);
        for p in &once {
            // Range is half the path: 8 cm behind (the centre element sits 4 mm off the axis).
            let behind = (p.length_m - direct.length_m) / 2.0;
            assert!((behind - 0.08).abs() < 2e-4, "{behind}");
        }
        let level = once.iter().map(|p| p.amplitude_lsb).sum::<f64>() / direct.amplitude_lsb;
        assert!((level - 0.5).abs() < 1e-9, "{level}");
    }

    /// A small version of the repro's rows: at -6 dB and 0 dB, 20 dB SNR, no ghost in a few
    /// pings, and the measured temperature beats the assumed one.
    #[test]
    fn small_multipath_and_air_runs() {
        let cells = ground_bounce(&[-6.0, 0.0], &[20.0], 12, 7, &mut |_| {}).unwrap();
        for c in &cells {
            assert!(c.bad() <= 1, "{c:?}");
        }
        let [assumed, measured] = air_temperature(5.0, 20.0, 24, 9).unwrap();
        assert!(
            measured.rmse_deg < 0.5 * assumed.rmse_deg,
            "{measured:?} vs {assumed:?}"
        );
    }
}
