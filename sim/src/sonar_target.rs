//! Extended targets for the ultrasonic array: a body whose echo is not one point but several
//! highlights spread along it (a pallet's edge, a pole, a person), rendered as point reflectors.
//!
//! An [`ExtendedTarget`] is a straight segment of `length_m` centred at `range_m`, `bearing_rad`
//! in the array's plane, turned `orientation_rad` from the line of sight (0: lying along it, so
//! its highlights spread in range; pi/2: across it, so they spread in bearing by about
//! `length_m / range_m`). Its `highlights` points are equally spaced along the segment, each with
//! a Rayleigh-distributed amplitude of mean square `strength^2 / highlights` (the speckle of a
//! rough surface: the expected echo energy is that of a point of `strength`), drawn from `seed`
//! so that a scene is the same every ping.

use core::f64::consts::FRAC_PI_2;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::sonar::Reflector;
use crate::SimError;

/// Most highlights one target may have.
pub const MAX_HIGHLIGHTS: usize = 64;

/// A straight reflecting segment seen by the array.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtendedTarget {
    /// Range of the segment's centre from the array's centre, m.
    pub range_m: f64,
    /// Bearing of the centre from broadside, positive towards +x, rad.
    pub bearing_rad: f64,
    pub length_m: f64,
    /// The segment's angle from the line of sight, rad (0: radial, pi/2: tangential).
    pub orientation_rad: f64,
    pub highlights: usize,
    /// RMS echo amplitude of the whole target, as a point reflector's `strength`.
    pub strength: f64,
    /// Seed of the highlights' amplitudes.
    pub seed: u64,
}

impl ExtendedTarget {
    /// Checks the target; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |what: String| Err(SimError::SonarConfig(format!("extended target: {what}")));
        if !(self.range_m.is_finite() && self.range_m > 0.0) {
            return bad(format!("range_m {} must be positive", self.range_m));
        }
        if !(self.bearing_rad.is_finite() && self.bearing_rad.abs() < FRAC_PI_2) {
            return bad(format!(
                "bearing_rad {} must be within +-pi/2",
                self.bearing_rad
            ));
        }
        if !(self.length_m.is_finite() && self.length_m >= 0.0 && self.length_m < self.range_m) {
            return bad(format!(
                "length_m {} must be at least 0 and shorter than the range",
                self.length_m
            ));
        }
        if !self.orientation_rad.is_finite() {
            return bad(format!(
                "orientation_rad {} must be finite",
                self.orientation_rad
            ));
        }
        if !(1..=MAX_HIGHLIGHTS).contains(&self.highlights) {
            return bad(format!(
                "highlights {} must be 1 to {MAX_HIGHLIGHTS}",
                self.highlights
            ));
        }
        if !(self.strength.is_finite() && self.strength >= 0.0) {
            return bad(format!("strength {} must be at least 0", self.strength));
        }
        Ok(())
    }

    /// Where highlight `i` lies in the array's plane, (x along the array, y broadside), m.
    fn point_m(&self, i: usize) -> (f64, f64) {
        let (s, c) = self.bearing_rad.sin_cos();
        let (centre_x, centre_y) = (self.range_m * s, self.range_m * c);
        // The line of sight (s, c) turned by the orientation towards (c, -s).
        let (so, co) = self.orientation_rad.sin_cos();
        let (dx, dy) = (co * s + so * c, co * c - so * s);
        let along = if self.highlights == 1 {
            0.0
        } else {
            self.length_m * (i as f64 / (self.highlights - 1) as f64 - 0.5)
        };
        (centre_x + along * dx, centre_y + along * dy)
    }

    /// The target's highlights as point reflectors, appended to `out`.
    pub fn scatterers_into(&self, out: &mut Vec<Reflector>) -> Result<(), SimError> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        // Rayleigh amplitude of mean square 1: sqrt(-ln U) for U uniform in (0, 1].
        let rms_each = self.strength / (self.highlights as f64).sqrt();
        for i in 0..self.highlights {
            let u: f64 = 1.0 - rng.random::<f64>();
            let (x, y) = self.point_m(i);
            out.push(Reflector {
                range_m: x.hypot(y),
                bearing_rad: x.atan2(y),
                strength: rms_each * (-u.ln()).sqrt(),
            });
        }
        Ok(())
    }

    /// The bearings the target covers, (lowest, highest), rad.
    pub fn bearing_span_rad(&self) -> (f64, f64) {
        self.span(|x, y| x.atan2(y))
    }

    /// The ranges the target covers, (nearest, farthest), m.
    pub fn range_span_m(&self) -> (f64, f64) {
        self.span(f64::hypot)
    }

    /// The least and greatest of `f(x, y)` over the highlights.
    fn span(&self, f: impl Fn(f64, f64) -> f64) -> (f64, f64) {
        (0..self.highlights)
            .map(|i| {
                let (x, y) = self.point_m(i);
                f(x, y)
            })
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target(orientation_rad: f64) -> ExtendedTarget {
        ExtendedTarget {
            range_m: 3.0,
            bearing_rad: 0.4,
            length_m: 0.3,
            orientation_rad,
            highlights: 7,
            strength: 10.0,
            seed: 3,
        }
    }

    #[test]
    fn a_radial_target_spreads_in_range_a_tangential_one_in_bearing() {
        let radial = target(0.0);
        let (r0, r1) = radial.range_span_m();
        assert!((r1 - r0 - 0.3).abs() < 1e-12, "{r0} {r1}");
        let (b0, b1) = radial.bearing_span_rad();
        assert!((b0 - 0.4).abs() < 1e-12 && (b1 - 0.4).abs() < 1e-12);
        let across = target(FRAC_PI_2);
        let (b0, b1) = across.bearing_span_rad();
        // Half-length 0.15 m at 3 m on each side of the centre's bearing.
        let half = (0.15f64 / 3.0).atan();
        assert!((b0 - (0.4 - half)).abs() < 1e-12 && (b1 - (0.4 + half)).abs() < 1e-12);
        let (r0, r1) = across.range_span_m();
        assert!((r0 - 3.0).abs() < 1e-12 && (r1 - 3.0f64.hypot(0.15)).abs() < 1e-12);
    }

    #[test]
    fn the_highlights_lie_on_the_segment_about_its_centre() {
        for o in [0.0, 0.7, FRAC_PI_2, -1.2] {
            let t = target(o);
            let mut v = Vec::new();
            t.scatterers_into(&mut v).unwrap();
            assert_eq!(v.len(), 7);
            let xy: Vec<(f64, f64)> = v
                .iter()
                .map(|r| {
                    (
                        r.range_m * r.bearing_rad.sin(),
                        r.range_m * r.bearing_rad.cos(),
                    )
                })
                .collect();
            let (cx, cy) = xy
                .iter()
                .fold((0.0, 0.0), |a, p| (a.0 + p.0 / 7.0, a.1 + p.1 / 7.0));
            assert!((cx - 3.0 * 0.4f64.sin()).abs() < 1e-12);
            assert!((cy - 3.0 * 0.4f64.cos()).abs() < 1e-12);
            let end = (xy[6].0 - xy[0].0).hypot(xy[6].1 - xy[0].1);
            assert!((end - 0.3).abs() < 1e-12, "{end}");
            // Its angle from the line of sight is the orientation (modulo pi).
            let seg = (xy[6].0 - xy[0].0, xy[6].1 - xy[0].1);
            let los = (0.4f64.sin(), 0.4f64.cos());
            let cos = (seg.0 * los.0 + seg.1 * los.1) / end;
            assert!((cos.abs() - o.cos().abs()).abs() < 1e-9, "{o}: {cos}");
        }
    }

    #[test]
    fn the_expected_echo_energy_is_that_of_a_point_of_the_same_strength() {
        let n = 4000;
        let mut sum = 0.0;
        for seed in 0..n {
            let mut v = Vec::new();
            ExtendedTarget {
                seed,
                ..target(1.0)
            }
            .scatterers_into(&mut v)
            .unwrap();
            sum += v.iter().map(|r| r.strength.powi(2)).sum::<f64>();
        }
        let mean = sum / n as f64;
        // Each target's energy is 100/7 times a sum of 7 unit exponentials: sd 100/sqrt(7 n).
        let sd = 100.0 / (7.0 * n as f64).sqrt();
        assert!((mean - 100.0).abs() < 4.0 * sd, "{mean}");
        // The same seed gives the same target.
        let (mut a, mut b) = (Vec::new(), Vec::new());
        target(1.0).scatterers_into(&mut a).unwrap();
        target(1.0).scatterers_into(&mut b).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn bad_targets_are_one_line_errors_naming_the_field() {
        type Spoil = fn(&mut ExtendedTarget);
        let cases: [(Spoil, &str); 5] = [
            (|t| t.range_m = 0.0, "range_m"),
            (|t| t.bearing_rad = 2.0, "bearing_rad"),
            (|t| t.length_m = 5.0, "length_m"),
            (|t| t.highlights = 0, "highlights"),
            (|t| t.strength = f64::NAN, "strength"),
        ];
        for (f, name) in cases {
            let mut t = target(0.0);
            f(&mut t);
            let e = t.scatterers_into(&mut Vec::new()).unwrap_err().to_string();
            assert!(e.contains(name) && !e.contains('\n'), "{e}");
        }
    }
}
