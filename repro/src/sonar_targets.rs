//! The beam former against extended targets: a straight segment whose echo is several
//! highlights (`rtcd_sim::sonar_target`), lying along the line of sight (its highlights spread
//! in range) or across it (spread in bearing), in free field.
//!
//! Per ping: a target of the cell's length and orientation at a bearing uniform in -60..60 deg
//! and a range uniform in 1..4 m, its highlights' speckle drawn anew, its expected echo energy
//! that of a point reflector at the cell's SNR. A ping is clean when some detection lies within
//! the target's bearing span widened by 3 degrees and its range span widened by 10 cm, and no
//! detection lies more than 3 degrees outside the bearing span.

use crate::error::ReproError;
use crate::sonar::{array_config, beamformer_config, strength_for};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rtcd_control::beamformer::{Beamformer, Detections};
use rtcd_sim::sonar::{Scene, SonarSim};
use rtcd_sim::sonar_target::ExtendedTarget;
use serde::Serialize;

/// How far outside the target's bearing span a detection may lie, deg.
const BEARING_MARGIN_DEG: f64 = 3.0;
/// How far outside its range span a detection that finds it may lie, m.
const RANGE_MARGIN_M: f64 = 0.10;

/// One (length, orientation, SNR) cell.
#[derive(Debug, Clone, Serialize)]
pub struct ExtendedCell {
    pub length_m: f64,
    /// "along" the line of sight or "across" it.
    pub orientation: &'static str,
    pub highlights: usize,
    pub snr_db: f64,
    pub trials: usize,
    /// Pings with a detection more than 3 degrees outside the target's bearing span.
    pub ghost_pings: usize,
    /// Pings with no detection on the target.
    pub missed_pings: usize,
    /// Pings with a ghost, a miss or both.
    pub bad_pings: usize,
    /// Detections per ping on the target, mean.
    pub detections_on_target: f64,
    /// Bearing RMSE of the strongest detection on the target from the segment's centre, deg.
    pub centre_rmse_deg: f64,
}

/// The Monte Carlo over `lengths_m` x {along, across} x `snrs_db`, `trials` pings a cell.
pub fn extended_targets(
    lengths_m: &[f64],
    snrs_db: &[f64],
    highlights: usize,
    trials: usize,
    seed: u64,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<ExtendedCell>, ReproError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut frame = vec![0i16; 16 * rtcd_sim::sonar::SAMPLES_PER_CHANNEL];
    let mut out = Detections::new();
    let mut bf = Beamformer::new(beamformer_config(&array_config(2.0, 0)?)?)?;
    let mut scene = Scene::default();
    let mut cells = Vec::new();
    for &length_m in lengths_m {
        for (orientation, orientation_rad) in [("along", 0.0), ("across", 90f64.to_radians())] {
            for &snr_db in snrs_db {
                let mut cell = ExtendedCell {
                    length_m,
                    orientation,
                    highlights,
                    snr_db,
                    trials,
                    ghost_pings: 0,
                    missed_pings: 0,
                    bad_pings: 0,
                    detections_on_target: 0.0,
                    centre_rmse_deg: 0.0,
                };
                let (mut on_target, mut sq, mut found) = (0usize, 0.0, 0usize);
                for t in 0..trials {
                    let mut sim = SonarSim::new(array_config(2.0, rng.random())?)?;
                    let th = rng.random_range(-60f64..=60.0).to_radians();
                    let r = rng.random_range(1.0..4.0);
                    let target = ExtendedTarget {
                        range_m: r,
                        bearing_rad: th,
                        length_m,
                        orientation_rad,
                        highlights,
                        strength: strength_for(&sim, r, th, snr_db),
                        seed: rng.random(),
                    };
                    scene.reflectors.clear();
                    target.scatterers_into(&mut scene.reflectors)?;
                    let air_c = sim
                        .render(&scene, t as u64, &mut frame)?
                        .measured_air_temperature_c;
                    bf.process(&frame, air_c, &mut out)?;
                    let v = judge(
                        &target,
                        out.as_slice()
                            .iter()
                            .map(|d| (d.bearing_rad, d.range_m, d.strength)),
                    );
                    cell.ghost_pings += v.ghost as usize;
                    cell.missed_pings += (v.on_target == 0) as usize;
                    cell.bad_pings += (v.ghost || v.on_target == 0) as usize;
                    on_target += v.on_target;
                    if let Some(b) = v.strongest_bearing_rad {
                        sq += (b - th).powi(2);
                        found += 1;
                    }
                }
                cell.detections_on_target = on_target as f64 / trials.max(1) as f64;
                cell.centre_rmse_deg = (sq / found.max(1) as f64).sqrt().to_degrees();
                progress(&format!(
                    "sonar: extended target {length_m} m {orientation}, SNR {snr_db:+} dB: {} ghost, {} missed of {trials}",
                    cell.ghost_pings, cell.missed_pings
                ));
                cells.push(cell);
            }
        }
    }
    Ok(cells)
}

/// What one ping's detections say about one target.
#[derive(Debug, PartialEq)]
struct Verdict {
    ghost: bool,
    on_target: usize,
    strongest_bearing_rad: Option<f64>,
}

/// Judges detections `(bearing_rad, range_m, amplitude)` against `target`.
fn judge(target: &ExtendedTarget, dets: impl Iterator<Item = (f64, f64, f64)>) -> Verdict {
    let (b0, b1) = target.bearing_span_rad();
    let (r0, r1) = target.range_span_m();
    let margin = BEARING_MARGIN_DEG.to_radians();
    let mut v = Verdict {
        ghost: false,
        on_target: 0,
        strongest_bearing_rad: None,
    };
    let mut strongest = f64::NEG_INFINITY;
    for (b, r, a) in dets {
        let in_bearing = b >= b0 - margin && b <= b1 + margin;
        v.ghost |= !in_bearing;
        if in_bearing && r >= r0 - RANGE_MARGIN_M && r <= r1 + RANGE_MARGIN_M {
            v.on_target += 1;
            if a > strongest {
                strongest = a;
                v.strongest_bearing_rad = Some(b);
            }
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn across() -> ExtendedTarget {
        ExtendedTarget {
            range_m: 2.0,
            bearing_rad: 0.3,
            length_m: 0.3,
            orientation_rad: 90f64.to_radians(),
            highlights: 5,
            strength: 1.0,
            seed: 1,
        }
    }

    #[test]
    fn detections_are_judged_against_the_targets_span() {
        let t = across();
        let (b0, b1) = t.bearing_span_rad();
        let deg = 1f64.to_radians();
        // Two detections on the segment's ends, one just inside the margin.
        let v = judge(
            &t,
            [(b0, 2.0, 1.0), (b1, 2.01, 3.0), (b1 + 2.9 * deg, 2.0, 0.5)].into_iter(),
        );
        assert_eq!(
            v,
            Verdict {
                ghost: false,
                on_target: 3,
                strongest_bearing_rad: Some(b1)
            }
        );
        // A detection beyond the margin is a ghost; one at the right bearing but 30 cm beyond
        // the target's far end finds nothing.
        let v = judge(
            &t,
            [(b1 + 3.1 * deg, 2.0, 1.0), (0.3, 2.4, 1.0)].into_iter(),
        );
        assert!(v.ghost);
        assert_eq!(v.on_target, 0);
        assert_eq!(v.strongest_bearing_rad, None);
    }

    #[test]
    fn a_target_of_one_highlight_is_found_as_a_point_is() {
        // One highlight of zero length is a point reflector with a Rayleigh amplitude: at 30 dB
        // expected SNR it is found, alone, in nearly every ping.
        let cells = extended_targets(&[0.0], &[30.0], 1, 12, 11, &mut |_| {}).unwrap();
        assert_eq!(cells.len(), 2);
        for c in &cells {
            assert_eq!((c.trials, c.highlights), (12, 1));
            assert_eq!(c.ghost_pings, 0, "{c:?}");
            assert!(c.missed_pings <= 1, "{c:?}");
            assert!(c.centre_rmse_deg < 0.2, "{c:?}");
        }
    }
}
