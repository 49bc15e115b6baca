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
}

impl Fault {
    pub const ALL: [Fault; 5] = [
        Fault::NonFiniteSensor,
        Fault::SensorOutOfRange,
        Fault::OutOfTravel,
        Fault::NonFiniteCommand,
        Fault::StuckSequence,
    ];

    pub const fn as_str(self) -> &'static str {
        match self {
            Fault::None => "none",
            Fault::NonFiniteSensor => "non-finite sensor value",
            Fault::SensorOutOfRange => "sensor value out of range",
            Fault::OutOfTravel => "axis out of travel",
            Fault::NonFiniteCommand => "non-finite command",
            Fault::StuckSequence => "stuck sensor sequence number",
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

#[cfg(test)]
mod tests {
    use super::*;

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
