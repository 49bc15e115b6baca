//! An actuator's output stage: what puts commanded values into the world (a DAC, a fieldbus
//! PDO, a PWM unit, a simulated drive).
//!
//! The actuator process decides *what* to output: it validates each command, clamps it to the
//! drive's limit, follows the arming epoch and latches the safe output when commands stop coming
//! (`rtcd::drive::CommandGuard`). A [`Drive`] only outputs it, so a real output stage plugs in
//! without touching that logic.

/// Why an output stage could not output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DriveError {
    /// The device is not there or stopped answering (a closed file, a bus timeout).
    Unavailable(String),
    /// The device refused the values (a fault it reports itself).
    Refused(String),
}

impl core::fmt::Display for DriveError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DriveError::Unavailable(why) => write!(f, "the output stage is unavailable: {why}"),
            DriveError::Refused(why) => write!(f, "the output stage refused the output: {why}"),
        }
    }
}

impl std::error::Error for DriveError {}

/// One actuator group's output stage. Called from the actuator's loop: neither method may block
/// for longer than the device's own write takes, nor allocate.
pub trait Drive {
    /// Outputs `values` (one a channel, valid and within the drive's limit) from now on. Called
    /// whenever a command was applied.
    fn output(&mut self, values: &[f64]) -> Result<(), DriveError>;

    /// Puts the safe output on (zero torque or voltage, brakes where the hardware has them):
    /// before the first command, when the guard latches, on a commanded safe mode, at exit.
    fn safe(&mut self) -> Result<(), DriveError>;
}
