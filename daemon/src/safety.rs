//! The safety layer: what a task checks before a command may leave.
//!
//! Faults have a kind so each is reported once by name; the checks are pure functions of the
//! values and the configured limits, and allocate nothing.

/// A fault's kind, as it appears in the trace (`fault` column) and in the summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Fault {
    #[default]
    None = 0,
    /// A sensor value is NaN or infinite.
    NonFiniteSensor = 1,
    /// A sensor value is outside what the sensor can physically report.
    SensorOutOfRange = 2,
    /// The axis is outside its travel limits.
    OutOfTravel = 3,
    /// The control law produced NaN or infinity (never published).
    NonFiniteCommand = 4,
    /// A sample's sequence number did not advance while its stamp did (a stuck publisher).
    StuckSequence = 5,
    /// A reading moved further between two samples than its rate limit allows.
    SensorJump = 6,
    /// A reading stopped changing while its own rate says it moves.
    FrozenSensor = 7,
}

impl Fault {
    pub const ALL: [Fault; 7] = [
        Fault::NonFiniteSensor,
        Fault::SensorOutOfRange,
        Fault::OutOfTravel,
        Fault::NonFiniteCommand,
        Fault::StuckSequence,
        Fault::SensorJump,
        Fault::FrozenSensor,
    ];

    /// Codes are 0 (none) to this.
    pub const MAX_CODE: usize = Fault::ALL.len();

    pub const fn as_str(self) -> &'static str {
        match self {
            Fault::None => "none",
            Fault::NonFiniteSensor => "non-finite sensor value",
            Fault::SensorOutOfRange => "sensor value out of range",
            Fault::OutOfTravel => "axis out of travel",
            Fault::NonFiniteCommand => "non-finite command",
            Fault::StuckSequence => "stuck sensor sequence number",
            Fault::SensorJump => "sensor reading jumped",
            Fault::FrozenSensor => "frozen sensor reading",
        }
    }

    pub fn from_u8(v: u8) -> Fault {
        Fault::ALL
            .iter()
            .copied()
            .find(|f| *f as u8 == v)
            .unwrap_or(Fault::None)
    }
}

/// A value within [lo, hi] and finite, or the fault it is.
pub fn check_range(v: f64, lo: f64, hi: f64, out_of_range: Fault) -> Result<f64, Fault> {
    if !v.is_finite() {
        Err(Fault::NonFiniteSensor)
    } else if v < lo || v > hi {
        Err(out_of_range)
    } else {
        Ok(v)
    }
}

/// Clamps a command to +-limit; a non-finite command is a fault and never published.
pub fn limit_command(u: f64, limit: f64) -> Result<f64, Fault> {
    if u.is_finite() {
        Ok(u.clamp(-limit, limit))
    } else {
        Err(Fault::NonFiniteCommand)
    }
}

/// The time between two samples for a rate check, s: their stamps' difference, but at least one
/// sample period per sequence step. A stamp is taken when a sample is sent; a publisher delayed
/// after sampling sends the next one right behind it, and those two stamps may be microseconds
/// apart for a period's motion.
pub fn sample_interval_s(
    now: rtcd_hal::wire::Header,
    prev: rtcd_hal::wire::Header,
    period_ns: u64,
) -> f64 {
    let by_stamp = now.stamp_ns.saturating_sub(prev.stamp_ns);
    let by_seq = now.seq.saturating_sub(prev.seq).saturating_mul(period_ns);
    by_stamp.max(by_seq) as f64 * 1e-9
}

/// Whether a reading moved from `prev` to `now` in `dt_s` faster than `max_rate` (units per
/// second) allows, beyond two resolution steps `quantum`: a jump.
pub fn jumped(prev: f64, now: f64, dt_s: f64, max_rate: f64, quantum: f64) -> bool {
    (now - prev).abs() > max_rate * dt_s + 2.0 * quantum
}

/// Resolution steps a reading may stay unchanged, at the rate it last moved, before it is
/// frozen (a few, so that noise in the rate estimate does not flag a slow reading).
pub const FROZEN_AFTER_QUANTA: f64 = 4.0;

/// Watches a reading whose own rate says it moves: unchanged for longer than it takes to move
/// [`FROZEN_AFTER_QUANTA`] resolution steps at the rate it had when it last changed, it is
/// frozen. A reading that slows down before it stops (a belt that halts) is not. Pure, `Copy`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrozenWatch<T: Copy + PartialEq> {
    last: Option<T>,
    changed_ns: u64,
    rate_at_change: f64,
}

impl<T: Copy + PartialEq> FrozenWatch<T> {
    /// Feeds one sample: `value` stamped `stamp_ns`, the magnitude of its rate now, the
    /// reading's resolution. Returns whether it is frozen.
    pub fn frozen(&mut self, value: T, stamp_ns: u64, rate_abs: f64, quantum: f64) -> bool {
        if self.last != Some(value) {
            self.last = Some(value);
            self.changed_ns = stamp_ns;
            self.rate_at_change = if rate_abs.is_finite() { rate_abs } else { 0.0 };
            return false;
        }
        let still_s = stamp_ns.saturating_sub(self.changed_ns) as f64 * 1e-9;
        still_s * self.rate_at_change > FROZEN_AFTER_QUANTA * quantum
    }

    /// Forgets the history (after a gap in the samples, or a restart).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jumps_beyond_the_rate_limit_and_two_quanta() {
        // 1 m/s for 1 ms: 1 mm, plus 2 x 10 um.
        assert!(!jumped(0.0, 1.0e-3, 1e-3, 1.0, 10e-6));
        assert!(!jumped(0.0, -1.01e-3, 1e-3, 1.0, 10e-6));
        assert!(jumped(0.0, 1.03e-3, 1e-3, 1.0, 10e-6));
        assert!(jumped(0.5, 0.52, 1e-3, 1.0, 10e-6));
        // A longer interval allows more.
        assert!(!jumped(0.5, 0.52, 25e-3, 1.0, 10e-6));
    }

    #[test]
    fn samples_sent_back_to_back_are_a_period_apart_for_the_rate_check() {
        use rtcd_hal::wire::Header;
        let h = |seq, stamp_ns| Header { seq, stamp_ns };
        // A delayed sample and the next one 50 us behind it: one period, not 50 us.
        assert_eq!(
            sample_interval_s(h(11, 6_050_000), h(10, 6_000_000), 1_000_000),
            1e-3
        );
        // A publisher that skipped periods: its stamps say how long.
        assert_eq!(
            sample_interval_s(h(11, 9_000_000), h(10, 4_000_000), 1_000_000),
            5e-3
        );
        // Samples lost on the way: a period per sequence step.
        assert_eq!(
            sample_interval_s(h(14, 4_000_100), h(10, 4_000_000), 1_000_000),
            4e-3
        );
    }

    #[test]
    fn a_reading_that_stops_while_moving_is_frozen_and_one_that_slows_is_not() {
        const MS: u64 = 1_000_000;
        // A belt at 0.2 m/s on 77 um counts moves 2.6 counts a millisecond.
        let q = 76.7e-6;
        let mut w = FrozenWatch::default();
        assert!(!w.frozen(100i64, 0, 0.2, q));
        assert!(!w.frozen(103, MS, 0.2, q));
        assert!(
            !w.frozen(103, 2 * MS, 0.2, q),
            "1 ms still: 0.2 mm < 4 counts"
        );
        assert!(
            w.frozen(103, 3 * MS, 0.2, q),
            "2 ms still: 0.4 mm > 4 counts"
        );
        // A belt that slows to a halt: the rate when it last changed was small.
        let mut w = FrozenWatch::default();
        assert!(!w.frozen(5i64, 0, 0.001, q));
        for ms in 1..200 {
            assert!(!w.frozen(5, ms * MS, 0.0, q), "at {ms} ms");
        }
        // A reading at rest is never frozen; a non-finite rate counts as rest.
        let mut w = FrozenWatch::default();
        for ms in 0..100 {
            assert!(!w.frozen([1.0f64; 6], ms * MS, f64::NAN, 1e-7));
        }
    }

    #[test]
    fn ranges_and_non_finite_values() {
        assert_eq!(check_range(1.0, 0.0, 2.0, Fault::OutOfTravel), Ok(1.0));
        assert_eq!(
            check_range(3.0, 0.0, 2.0, Fault::OutOfTravel),
            Err(Fault::OutOfTravel)
        );
        assert_eq!(
            check_range(f64::NAN, 0.0, 2.0, Fault::OutOfTravel),
            Err(Fault::NonFiniteSensor)
        );
        assert_eq!(
            check_range(f64::NEG_INFINITY, 0.0, 2.0, Fault::SensorOutOfRange),
            Err(Fault::NonFiniteSensor)
        );
    }

    #[test]
    fn commands_are_clamped_and_nan_is_refused() {
        assert_eq!(limit_command(12.0, 10.0), Ok(10.0));
        assert_eq!(limit_command(-12.0, 10.0), Ok(-10.0));
        assert_eq!(limit_command(f64::NAN, 10.0), Err(Fault::NonFiniteCommand));
        assert_eq!(
            limit_command(f64::INFINITY, 10.0),
            Err(Fault::NonFiniteCommand)
        );
    }

    #[test]
    fn fault_codes_round_trip() {
        for f in Fault::ALL {
            assert_eq!(Fault::from_u8(f as u8), f);
            assert_ne!(f.as_str(), "none");
        }
        assert_eq!(Fault::from_u8(200), Fault::None);
    }
}

/// The protective stop: decides from the sonar's detections whether the guarded plant must
/// stop, and when it may move again. Pure and allocation-free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZoneGuard {
    zone: crate::config::ProtectiveZone,
    last_msg_ns: Option<u64>,
    last_intrusion_ns: Option<u64>,
    started_ns: Option<u64>,
}

impl ZoneGuard {
    pub fn new(zone: crate::config::ProtectiveZone) -> Self {
        Self {
            zone,
            last_msg_ns: None,
            last_intrusion_ns: None,
            started_ns: None,
        }
    }

    pub fn set_zone(&mut self, zone: crate::config::ProtectiveZone) {
        self.zone = zone;
    }

    /// Whether a detection lies inside the zone.
    pub fn inside(&self, d: &rtcd_hal::wire::SonarDetection) -> bool {
        let z = &self.zone;
        let b = d.bearing_rad.to_degrees();
        d.range_m.is_finite()
            && b.is_finite()
            && d.range_m >= z.range_min_m
            && d.range_m <= z.range_max_m
            && b >= z.bearing_min_deg
            && b <= z.bearing_max_deg
    }

    /// Feeds this cycle's detections (if a message arrived) and says whether the plant must be
    /// stopped now: an echo in the zone within the last `clear_ms`, or no message for
    /// `sonar_timeout_ms`.
    pub fn must_stop(
        &mut self,
        now_ns: u64,
        msg: Option<&rtcd_hal::wire::SonarDetections>,
    ) -> bool {
        if !self.zone.enabled {
            return false;
        }
        let started = *self.started_ns.get_or_insert(now_ns);
        // Detections that do not validate count as no message: a sonar that only lies goes
        // silent, and the timeout stops the plant.
        if let Some(m) = msg.filter(|m| m.validate().is_ok()) {
            self.last_msg_ns = Some(now_ns);
            if m.as_slice().iter().any(|d| self.inside(d)) {
                self.last_intrusion_ns = Some(now_ns);
            }
        }
        let timeout_ns = self.zone.sonar_timeout_ms as u64 * 1_000_000;
        let silent = now_ns.saturating_sub(self.last_msg_ns.unwrap_or(started)) > timeout_ns;
        let recent = self
            .last_intrusion_ns
            .is_some_and(|t| now_ns.saturating_sub(t) < self.zone.clear_ms as u64 * 1_000_000);
        silent || recent
    }
}

#[cfg(test)]
mod zone_tests {
    use super::*;
    use crate::config::ProtectiveZone;
    use rtcd_hal::wire::{SonarDetection, SonarDetections};

    fn msg(range_m: f64, bearing_deg: f64) -> SonarDetections {
        let mut m = SonarDetections { n: 1, ..empty() };
        m.items[0] = SonarDetection {
            range_m,
            bearing_rad: bearing_deg.to_radians(),
            ..Default::default()
        };
        m
    }

    /// A valid message without echoes (sequence numbers start at 1).
    fn empty() -> SonarDetections {
        let mut m = SonarDetections::default();
        m.header.seq = 1;
        m
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn an_echo_in_the_zone_stops_and_clear_time_resumes() {
        let mut g = ZoneGuard::new(ProtectiveZone::default());
        assert!(!g.must_stop(0, Some(&msg(3.0, 0.0))), "outside by range");
        assert!(
            !g.must_stop(40 * MS, Some(&msg(1.0, 45.0))),
            "outside by bearing"
        );
        assert!(g.must_stop(80 * MS, Some(&msg(1.0, 5.0))), "inside");
        assert!(
            g.must_stop(500 * MS, Some(&empty())),
            "clear for 420 ms only"
        );
        assert!(g.must_stop(1079 * MS, Some(&empty())));
        assert!(!g.must_stop(1081 * MS, Some(&empty())), "clear for 1 s");
    }

    #[test]
    fn a_silent_sonar_counts_as_an_occupied_zone() {
        let mut g = ZoneGuard::new(ProtectiveZone::default());
        assert!(!g.must_stop(0, None));
        assert!(!g.must_stop(499 * MS, None));
        assert!(g.must_stop(501 * MS, None));
        assert!(!g.must_stop(502 * MS, Some(&empty())));
        // Non-finite detections fail validation: the message counts as none, so a sonar that
        // only lies goes silent and the timeout stops the plant.
        assert!(!g.must_stop(503 * MS, Some(&msg(f64::NAN, 0.0))));
        assert!(!g.must_stop(900 * MS, Some(&msg(f64::NAN, 0.0))));
        assert!(g.must_stop(1003 * MS, Some(&msg(f64::NAN, 0.0))));
        assert!(
            g.must_stop(1004 * MS, Some(&SonarDetections::default())),
            "seq 0"
        );
        assert!(!g.must_stop(1005 * MS, Some(&empty())));
    }

    #[test]
    fn a_disabled_zone_never_stops() {
        let mut g = ZoneGuard::new(ProtectiveZone {
            enabled: false,
            ..Default::default()
        });
        assert!(!g.must_stop(10_000 * MS, Some(&msg(1.0, 0.0))));
    }
}
