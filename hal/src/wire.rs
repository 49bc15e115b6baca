//! The wire types: what crosses shared memory between rtcd's processes.
//!
//! Every message is `#[repr(C)]`, fixed size and self-contained (no heap, no pointers), derives
//! `ZeroCopySend`, and carries a `type_name` with a version so that binaries built apart agree or
//! refuse to connect. Every message starts with a [`Header`]: a sequence number per publisher
//! (gaps count lost samples) and a CLOCK_MONOTONIC stamp in ns taken just before the send.
//!
//! Units are SI: metres, seconds, volts, newton metres. Counts are counts.

use iceoryx2::prelude::ZeroCopySend;

/// Most actuator channels one command carries (the SRMS has six joints).
pub const MAX_CHANNELS: usize = 8;

/// The start of every message.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("rtcd.Header.v1")]
pub struct Header {
    /// Sequence number of this publisher, starting at 1; 0 means "never sent".
    pub seq: u64,
    /// CLOCK_MONOTONIC at the send, in nanoseconds.
    pub stamp_ns: u64,
}

/// A message type's versioned name (`rtcd.ConveyorSensors.v1`): what iceoryx2 checks when a
/// port opens a service, and what rtcd-bridge checks on each message from another host.
pub fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: ZeroCopySend::type_name only returns the string its derive was given.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// A message with a [`Header`].
pub trait Stamped: Copy + core::fmt::Debug + ZeroCopySend + 'static {
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! stamped {
    ($($t:ty),*) => {$(
        impl Stamped for $t {
            fn header(&self) -> &Header { &self.header }
            fn header_mut(&mut self) -> &mut Header { &mut self.header }
        }
    )*};
}

/// Flag bits of [`ConveyorSensors::rel_flags`].
pub mod rel_flags {
    /// The relative sensor reports that it is outside its linear range.
    pub const SATURATED: u32 = 1;
    /// The sensor has a saturation output at all; without it, [`SATURATED`] is never set and the
    /// reader has to infer saturation from the value sitting at the range limit.
    pub const FLAG_AVAILABLE: u32 = 2;
}

/// One sample of the conveyor tracking cell's sensors.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rtcd.ConveyorSensors.v1")]
pub struct ConveyorSensors {
    pub header: Header,
    /// Belt encoder, counts since power-up.
    pub belt_counts: i64,
    /// Table encoder, counts since power-up (zero at the home position).
    pub table_counts: i64,
    /// Relative-position sensor: workpiece minus table, metres, clipped to its linear range.
    pub rel_e_m: f64,
    /// [`rel_flags`] bits.
    pub rel_flags: u32,
    /// Workpieces that have passed the start mark (a photo eye), since power-up.
    pub workpiece_count: u32,
    /// Sequence number of the last actuator report the plant integrated.
    pub applied_report_seq: u64,
}

/// One sample of the SRMS arm's sensors: what the mu-tip controller's simplified errors (35)-(36)
/// read (joint angles and rates, the end-effector pose and its rates), plus the booms' elastic
/// coordinates (read only by the full-Jacobian cases FF(1,3)).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rtcd.SrmsSensors.v1")]
pub struct SrmsSensors {
    pub header: Header,
    /// Joint angles theta_1..theta_6, rad.
    pub theta_rad: [f64; 6],
    /// Joint rates, rad/s.
    pub theta_dot_rad_s: [f64; 6],
    /// End-effector pose rho = [x, y, z] m in the base frame, then 3-2-1 Euler angles
    /// [psi1, psi2, psi3] rad.
    pub ee_pose_m_rad: [f64; 6],
    /// Its time derivative: m/s, then rad/s.
    pub ee_rate_m_s_rad_s: [f64; 6],
    /// Elastic coordinates of link 2 then link 3, six each: in-plane bending 1, 2 (m),
    /// out-of-plane bending 1, 2 (m), stretch (m), torsion (rad).
    pub elastic_m_rad: [f64; 12],
    /// Sequence number of the last actuator report the plant integrated.
    pub applied_report_seq: u64,
}

/// Modes of an [`ActuatorCommand`].
pub mod command_mode {
    /// Apply the safe output (zero torque, zero volts) whatever `values` say.
    pub const SAFE: u32 = 0;
    /// Apply `values` (after the actuator's own limits).
    pub const DRIVE: u32 = 1;
}

/// A command from the daemon to one actuator group.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rtcd.ActuatorCommand.v2")]
pub struct ActuatorCommand {
    pub header: Header,
    /// [`command_mode`].
    pub mode: u32,
    /// The daemon's arming epoch: an actuator that latched resumes only on a command whose epoch is
    /// newer than the one it latched under.
    pub arm_epoch: u32,
    /// How many of `values` are used.
    pub n_channels: u32,
    pub _pad: u32,
    /// Set points in SI units (volts for the conveyor's servo amplifier, N m for the SRMS joints).
    pub values: [f64; MAX_CHANNELS],
    /// The sensor sample this command was computed from (sequence and stamp): closed-loop latency
    /// is measured from it.
    pub sensor_seq: u64,
    pub sensor_stamp_ns: u64,
    /// The daemon cycle that computed this command: its deadline and the ticker's wake-up
    /// (CLOCK_MONOTONIC ns), so that a tool attached to the running daemon can read its wake-up
    /// latency (wake - deadline) and its compute time (header stamp - wake) off the wire.
    pub cycle_deadline_ns: u64,
    pub cycle_wake_ns: u64,
}

/// What an actuator reports about what it applied.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rtcd.ActuatorReport.v1")]
pub struct ActuatorReport {
    pub header: Header,
    /// [`actuator_state`].
    pub state: u32,
    /// The arming epoch the actuator is driving under (or latched under).
    pub arm_epoch: u32,
    pub n_channels: u32,
    pub _pad: u32,
    /// Outputs applied, SI units, after limits; zeros while latched.
    pub applied: [f64; MAX_CHANNELS],
    /// The command these outputs came from (0 while latched).
    pub cmd_seq: u64,
    pub cmd_stamp_ns: u64,
    /// The sensor stamp that command was computed from: the end of the closed-loop path.
    pub sensor_stamp_ns: u64,
    /// Commands received, commands missing from the sequence (gaps), commands refused (invalid),
    /// outputs clamped at a limit, times latched for staleness.
    pub commands_received: u64,
    pub command_gaps: u64,
    pub commands_refused: u64,
    pub clamps: u64,
    pub latches: u64,
}

/// States in [`ActuatorReport::state`].
pub mod actuator_state {
    /// Not yet armed since start: safe output.
    pub const UNARMED: u32 = 0;
    /// Applying the daemon's commands.
    pub const DRIVING: u32 = 1;
    /// No fresh command within the deadline: safe output until re-armed.
    pub const LATCHED: u32 = 2;
    /// The daemon commanded the safe output.
    pub const SAFE_COMMANDED: u32 = 3;
}

/// Samples a sonar frame holds: 16 channels of one 5 m ping at 500 kHz (channel-major).
pub const SONAR_CHANNELS: usize = 16;
pub const SONAR_SAMPLES_PER_CHANNEL: usize = 14_600;
pub const SONAR_FRAME_SAMPLES: usize = SONAR_CHANNELS * SONAR_SAMPLES_PER_CHANNEL;

/// One ping of the ultrasonic array as its ADC delivers it: every channel's samples, signed
/// 12-bit codes in i16, channel-major. About 467 KB: loaned from shared memory, rendered in place,
/// read in place, never copied on the way.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("rtcd.SonarFrame.v2")]
pub struct SonarFrame {
    pub header: Header,
    /// Ping number since the array started.
    pub ping: u64,
    pub channels: u32,
    pub samples_per_channel: u32,
    /// The air temperature the array's sensor measured at this ping, C: the beam former takes
    /// its speed of sound (and absorption) from it.
    pub air_temperature_c: f64,
    pub samples: [i16; SONAR_FRAME_SAMPLES],
}

/// Most echoes one ping reports.
pub const MAX_DETECTIONS: usize = 16;

/// One echo the beam former found.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rtcd.SonarDetection.v1")]
pub struct SonarDetection {
    pub range_m: f64,
    /// From broadside, positive towards the last element.
    pub bearing_rad: f64,
    pub strength: f64,
    pub snr_db: f64,
    /// Cramer-Rao standard deviation of the bearing: the quality figure.
    pub bearing_std_rad: f64,
}

/// The echoes of one ping.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rtcd.SonarDetections.v1")]
pub struct SonarDetections {
    pub header: Header,
    pub ping: u64,
    /// The frame's own stamp (the ping's time).
    pub frame_stamp_ns: u64,
    pub n: u32,
    /// More echoes than fit.
    pub overflowed: u32,
    pub items: [SonarDetection; MAX_DETECTIONS],
}

impl SonarDetections {
    pub fn as_slice(&self) -> &[SonarDetection] {
        &self.items[..(self.n as usize).min(MAX_DETECTIONS)]
    }
}

/// A message for which all-zero bytes are a valid value, so that a loaned sample can be zeroed
/// and written in place.
///
/// # Safety
/// Implement only for `#[repr(C)]` types made of integers, floats and arrays of them.
pub unsafe trait ZeroValid {}

// SAFETY: integers, one float and an integer array only.
unsafe impl ZeroValid for SonarFrame {}

stamped!(
    ConveyorSensors,
    SrmsSensors,
    ActuatorCommand,
    ActuatorReport,
    SonarFrame,
    SonarDetections
);

/// Why a message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireError {
    /// `n_channels` larger than [`MAX_CHANNELS`] or than the receiver's group.
    ChannelCount { got: u32, max: u32 },
    /// A value is NaN or infinite.
    NonFinite { channel: u32 },
    /// `mode` is not one of [`command_mode`].
    UnknownMode { mode: u32 },
    /// The sequence number is zero (never a sent message).
    ZeroSequence,
    /// A count (detections, channels or samples of a frame) beyond what the message holds.
    Count { got: u64, max: u64 },
    /// A detection's range is negative or its bearing outside +-90 degrees.
    OutOfRange { item: u32 },
    /// A sonar frame's air temperature is not finite or outside the models' range.
    AirTemperature,
}

impl core::fmt::Display for WireError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            WireError::ChannelCount { got, max } => {
                write!(f, "n_channels {got} exceeds the group's {max}")
            }
            WireError::NonFinite { channel } => write!(f, "channel {channel} is not finite"),
            WireError::UnknownMode { mode } => write!(f, "unknown command mode {mode}"),
            WireError::ZeroSequence => write!(f, "sequence number 0"),
            WireError::Count { got, max } => write!(f, "count {got} exceeds the message's {max}"),
            WireError::OutOfRange { item } => {
                write!(
                    f,
                    "detection {item} outside range >= 0, bearing +-90 degrees"
                )
            }
            WireError::AirTemperature => write!(
                f,
                "air_temperature_c not finite or outside {} to {} C",
                crate::air::MIN_AIR_TEMPERATURE_C,
                crate::air::MAX_AIR_TEMPERATURE_C
            ),
        }
    }
}

/// A sequence number of 0 was never sent.
fn check_sequence(h: &Header) -> Result<(), WireError> {
    if h.seq == 0 {
        Err(WireError::ZeroSequence)
    } else {
        Ok(())
    }
}

/// `n_channels` fits both the message and the receiver's group.
fn check_channels(n_channels: u32, group_channels: u32) -> Result<(), WireError> {
    let max = group_channels.min(MAX_CHANNELS as u32);
    if n_channels > max {
        return Err(WireError::ChannelCount {
            got: n_channels,
            max,
        });
    }
    Ok(())
}

/// Every value is finite; the first that is not is named by its index.
fn check_finite<'a>(values: impl IntoIterator<Item = &'a f64>) -> Result<(), WireError> {
    match values.into_iter().position(|v| !v.is_finite()) {
        Some(i) => Err(WireError::NonFinite { channel: i as u32 }),
        None => Ok(()),
    }
}

impl ActuatorCommand {
    /// Checks a received command for a group of `group_channels` outputs. Does not allocate.
    pub fn validate(&self, group_channels: u32) -> Result<(), WireError> {
        check_sequence(&self.header)?;
        check_channels(self.n_channels, group_channels)?;
        if self.mode != command_mode::SAFE && self.mode != command_mode::DRIVE {
            return Err(WireError::UnknownMode { mode: self.mode });
        }
        check_finite(&self.values[..self.n_channels as usize])
    }
}

impl ConveyorSensors {
    /// Checks a received sample: sequence set and the relative reading finite. Physical range
    /// checks belong to the daemon's safety layer, which knows the configured limits.
    pub fn validate(&self) -> Result<(), WireError> {
        check_sequence(&self.header)?;
        check_finite(core::iter::once(&self.rel_e_m))
    }
}

impl ActuatorReport {
    /// Checks a received report for a group of `group_channels` outputs. Does not allocate.
    pub fn validate(&self, group_channels: u32) -> Result<(), WireError> {
        check_sequence(&self.header)?;
        check_channels(self.n_channels, group_channels)?;
        check_finite(&self.applied[..self.n_channels as usize])
    }
}

impl SrmsSensors {
    /// Checks a received sample: sequence set and every value finite (channel = the value's
    /// index in the order theta, theta_dot, pose, rates, elastic). Range checks belong to the
    /// daemon's safety layer.
    pub fn validate(&self) -> Result<(), WireError> {
        check_sequence(&self.header)?;
        check_finite(
            self.theta_rad
                .iter()
                .chain(&self.theta_dot_rad_s)
                .chain(&self.ee_pose_m_rad)
                .chain(&self.ee_rate_m_s_rad_s)
                .chain(&self.elastic_m_rad),
        )
    }
}

impl SonarDetections {
    /// Checks received detections: the count fits, every echo is finite with a range of at
    /// least 0 and a bearing within +-90 degrees of broadside. Does not allocate.
    pub fn validate(&self) -> Result<(), WireError> {
        check_sequence(&self.header)?;
        if self.n as usize > MAX_DETECTIONS {
            return Err(WireError::Count {
                got: self.n as u64,
                max: MAX_DETECTIONS as u64,
            });
        }
        for (i, d) in self.as_slice().iter().enumerate() {
            let fields = [
                d.range_m,
                d.bearing_rad,
                d.strength,
                d.snr_db,
                d.bearing_std_rad,
            ];
            if check_finite(&fields).is_err() {
                return Err(WireError::NonFinite { channel: i as u32 });
            }
            if d.range_m < 0.0 || d.bearing_rad.abs() > core::f64::consts::FRAC_PI_2 {
                return Err(WireError::OutOfRange { item: i as u32 });
            }
        }
        Ok(())
    }
}

impl SonarFrame {
    /// Checks a received frame's shape against its buffer (the samples themselves are ADC codes:
    /// any value is one) and its air temperature. Does not allocate.
    pub fn validate(&self) -> Result<(), WireError> {
        check_sequence(&self.header)?;
        if !crate::air::air_temperature_ok(self.air_temperature_c) {
            return Err(WireError::AirTemperature);
        }
        if self.channels as usize > SONAR_CHANNELS {
            return Err(WireError::Count {
                got: self.channels as u64,
                max: SONAR_CHANNELS as u64,
            });
        }
        let n = self.channels as u64 * self.samples_per_channel as u64;
        if n > SONAR_FRAME_SAMPLES as u64 {
            return Err(WireError::Count {
                got: n,
                max: SONAR_FRAME_SAMPLES as u64,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ZeroCopySend;

    #[test]
    fn srms_samples_refuse_non_finite_values_and_name_the_channel() {
        let mut s = SrmsSensors {
            header: Header {
                seq: 3,
                stamp_ns: 1,
            },
            ..Default::default()
        };
        assert_eq!(s.validate(), Ok(()));
        s.ee_pose_m_rad[2] = f64::NAN;
        assert_eq!(s.validate(), Err(WireError::NonFinite { channel: 14 }));
        s.ee_pose_m_rad[2] = 0.0;
        s.elastic_m_rad[11] = f64::INFINITY;
        assert_eq!(s.validate(), Err(WireError::NonFinite { channel: 35 }));
        s.elastic_m_rad[11] = 0.0;
        s.header.seq = 0;
        assert_eq!(s.validate(), Err(WireError::ZeroSequence));
    }

    #[test]
    fn type_names_are_versioned_and_distinct() {
        // SAFETY: type_name only returns the string given to the derive.
        let names = unsafe {
            [
                ConveyorSensors::type_name(),
                ActuatorCommand::type_name(),
                ActuatorReport::type_name(),
                SrmsSensors::type_name(),
            ]
        };
        for n in names {
            let version = n.rsplit_once(".v").map(|(_, v)| v);
            assert!(
                n.starts_with("rtcd.") && version.is_some_and(|v| v.parse::<u32>().is_ok()),
                "{n}"
            );
        }
        assert_ne!(names[0], names[1]);
        assert_ne!(names[1], names[2]);
        assert_ne!(names[0], names[3]);
    }

    #[test]
    fn layouts_are_fixed() {
        // A change here changes the wire: bump the type_name version with it.
        assert_eq!(core::mem::size_of::<Header>(), 16);
        assert_eq!(core::mem::size_of::<ConveyorSensors>(), 56);
        assert_eq!(core::mem::size_of::<ActuatorCommand>(), 128);
        assert_eq!(core::mem::size_of::<ActuatorReport>(), 160);
        assert_eq!(core::mem::size_of::<SrmsSensors>(), 16 + 8 * 36 + 8);
        assert_eq!(
            core::mem::size_of::<SonarFrame>(),
            40 + 2 * SONAR_FRAME_SAMPLES
        );
        assert_eq!(
            core::mem::size_of::<SonarDetections>(),
            40 + 40 * MAX_DETECTIONS
        );
    }

    fn command(values: &[f64]) -> ActuatorCommand {
        let mut c = ActuatorCommand {
            header: Header {
                seq: 1,
                stamp_ns: 5,
            },
            mode: command_mode::DRIVE,
            n_channels: values.len() as u32,
            ..Default::default()
        };
        c.values[..values.len()].copy_from_slice(values);
        c
    }

    #[test]
    fn command_validation_names_what_is_wrong() {
        assert_eq!(command(&[1.0]).validate(1), Ok(()));
        assert_eq!(
            command(&[1.0, f64::NAN]).validate(2),
            Err(WireError::NonFinite { channel: 1 })
        );
        assert_eq!(
            command(&[1.0, 2.0]).validate(1),
            Err(WireError::ChannelCount { got: 2, max: 1 })
        );
        let mut c = command(&[0.0]);
        c.mode = 7;
        assert_eq!(c.validate(1), Err(WireError::UnknownMode { mode: 7 }));
        c.header.seq = 0;
        assert_eq!(c.validate(1), Err(WireError::ZeroSequence));
        // Values beyond n_channels are not looked at.
        let mut c = command(&[0.5]);
        c.values[3] = f64::INFINITY;
        assert_eq!(c.validate(1), Ok(()));
    }
}
