//! What the trace's columns mean: the unit each name's suffix gives, a line of description for the
//! columns the daemon writes, which columns hold integers, and the names of the integer codes.
//!
//! The code tables repeat the daemon's enums (`rtcd::lifecycle::State` and `StopCause`,
//! `rtcd::safety::Fault`, the tasks' modes) because this crate does not depend on the daemon; a
//! test of `rtcd-lab` compares the two so that they cannot drift apart.

use std::borrow::Cow;

use crate::trace::STATE_NAMES;

/// Name suffixes and their units, longest first (`_m_per_s` before `_s`).
const UNITS: [(&str, &str); 9] = [
    ("_m_per_s", "m/s"),
    ("_rad_s", "rad/s"),
    ("_rad", "rad"),
    ("_ns", "ns"),
    ("_nm", "N·m"),
    ("_db", "dB"),
    ("_m", "m"),
    ("_v", "V"),
    ("_s", "s"),
];

/// The unit of a column, from its name's suffix (None: a count, a code or a ratio).
pub fn unit_of(column: &str) -> Option<&'static str> {
    UNITS
        .iter()
        .find(|(suffix, _)| column.len() > suffix.len() && column.ends_with(suffix))
        .map(|&(_, unit)| unit)
}

/// The columns every cycle trace starts with, in the daemon's order, with what each holds.
pub const CYCLE_COLUMNS: [(&str, &str); 22] = [
    ("cycle", "Cycle number of the task, from 1"),
    (
        "deadline_ns",
        "The cycle's deadline on the task's clock (CLOCK_MONOTONIC; virtual time in lockstep)",
    ),
    (
        "wake_ns",
        "When the task woke for the cycle, same clock (0: not measured)",
    ),
    ("end_ns", "When the cycle's work ended, same clock"),
    (
        "skipped",
        "Periods skipped before this cycle (an overrun when above 0)",
    ),
    ("state", "Lifecycle state after the cycle (code)"),
    ("fault", "Fault the safety checks found this cycle (code)"),
    ("mode", "The plant's operating mode (code)"),
    (
        "sensor_fresh",
        "1 when a new sensor sample arrived this cycle, else 0",
    ),
    ("sensor_seq", "Sequence number of the sensor sample used"),
    ("sensor_stamp_ns", "Stamp of the sensor sample used"),
    (
        "sensor_gaps",
        "Sensor samples missing from the sequence so far",
    ),
    (
        "cmd_seq",
        "Sequence number of the command published (0: none)",
    ),
    ("cmd_stamp_ns", "Stamp of the command published"),
    (
        "report_stamp_ns",
        "Stamp of the newest actuator report (0: none yet)",
    ),
    (
        "report_cmd_stamp_ns",
        "Stamp of the command that report refers to",
    ),
    (
        "report_sensor_stamp_ns",
        "Stamp of the sensor sample that report's command was computed from",
    ),
    ("report_state", "The actuator's own state in that report"),
    (
        "report_commands_received",
        "Commands the actuator says it received so far",
    ),
    (
        "report_command_gaps",
        "Commands the actuator saw missing so far",
    ),
    (
        "arm_epoch",
        "Arming epoch: rises by one at each re-arm after a SafeStop",
    ),
    (
        "stop_cause",
        "Why this cycle moved the plant from Active to SafeStop (code; 0 on other cycles)",
    ),
];

/// The plants' signals the daemon writes now, after the fixed columns.
pub const SIGNAL_COLUMNS: [(&str, &str); 36] = [
    ("e_meas_m", "Conveyor: measured tracking error"),
    (
        "e_used_m",
        "Conveyor: error the control law used (estimated when the sensor saturates)",
    ),
    ("u_cmd_v", "Conveyor: commanded motor voltage"),
    ("table_x_m", "Conveyor: table position"),
    ("belt_v_m_per_s", "Conveyor: belt speed"),
    ("u_applied_v", "Conveyor: voltage the actuator applied"),
    (
        "saturated",
        "Conveyor: 1 when the error sensor is saturated",
    ),
    ("in_mode_s", "Conveyor: time in the current mode"),
    ("traj_s", "SRMS: time along the manoeuvre's trajectory"),
    (
        "traj_rate",
        "SRMS: rate of the trajectory's clock (1 at full speed, 0 halted)",
    ),
    ("e_pos_m", "SRMS: payload position error"),
    ("e_att_rad", "SRMS: payload attitude error"),
    ("joint_rate_max_rad_s", "SRMS: largest joint rate"),
    ("tau_cmd_max_nm", "SRMS: largest commanded joint torque"),
    (
        "elastic_max",
        "SRMS: largest elastic deflection (m or rad by coordinate)",
    ),
    ("tau_applied_max_nm", "SRMS: largest applied joint torque"),
    (
        "tau_cmd_1_nm",
        "SRMS: commanded torque of joint 1 (0 outside Active)",
    ),
    (
        "tau_cmd_2_nm",
        "SRMS: commanded torque of joint 2 (0 outside Active)",
    ),
    (
        "tau_cmd_3_nm",
        "SRMS: commanded torque of joint 3 (0 outside Active)",
    ),
    (
        "tau_cmd_4_nm",
        "SRMS: commanded torque of joint 4 (0 outside Active)",
    ),
    (
        "tau_cmd_5_nm",
        "SRMS: commanded torque of joint 5 (0 outside Active)",
    ),
    (
        "tau_cmd_6_nm",
        "SRMS: commanded torque of joint 6 (0 outside Active)",
    ),
    (
        "path_d_m",
        "SRMS: the desired tip's distance from where the manoeuvre started",
    ),
    (
        "path_m",
        "SRMS: the actual tip's distance from where the manoeuvre started",
    ),
    ("theta_1_rad", "SRMS: angle of joint 1"),
    ("theta_2_rad", "SRMS: angle of joint 2"),
    ("theta_3_rad", "SRMS: angle of joint 3"),
    ("theta_4_rad", "SRMS: angle of joint 4"),
    ("theta_5_rad", "SRMS: angle of joint 5"),
    ("theta_6_rad", "SRMS: angle of joint 6"),
    ("theta_dot_1_rad_s", "SRMS: rate of joint 1"),
    ("theta_dot_2_rad_s", "SRMS: rate of joint 2"),
    ("theta_dot_3_rad_s", "SRMS: rate of joint 3"),
    ("theta_dot_4_rad_s", "SRMS: rate of joint 4"),
    ("theta_dot_5_rad_s", "SRMS: rate of joint 5"),
    ("theta_dot_6_rad_s", "SRMS: rate of joint 6"),
];

/// The columns of the sonar's trace (one row per detection).
pub const SONAR_COLUMNS: [(&str, &str); 11] = [
    ("ping", "Ping number"),
    (
        "frame_stamp_ns",
        "Stamp of the ping's ADC frame (CLOCK_MONOTONIC)",
    ),
    (
        "published_ns",
        "When the detections were published, same clock",
    ),
    ("processing_ns", "Beam former time for the ping"),
    ("n", "Detections in the ping"),
    (
        "k",
        "Index of this detection in the ping (-1: a ping without echoes)",
    ),
    ("range_m", "Range of the echo"),
    ("bearing_rad", "Bearing of the echo"),
    ("strength", "Echo strength"),
    ("snr_db", "Signal-to-noise ratio of the echo"),
    (
        "bearing_std_rad",
        "Standard deviation of the bearing estimate",
    ),
];

/// A column's description, when it is one the daemon writes now.
pub fn description_of(column: &str) -> Option<&'static str> {
    CYCLE_COLUMNS
        .iter()
        .chain(&SIGNAL_COLUMNS)
        .chain(&SONAR_COLUMNS)
        .find(|(name, _)| *name == column)
        .map(|&(_, d)| d)
}

/// Whether a column holds integers (written exactly, never through a float): the cycle trace's
/// fixed columns, or the sonar trace's counters and stamps. Every other column is a float.
pub fn is_integer(column: &str, sonar: bool) -> bool {
    let fixed: &[(&str, &str)] = if sonar {
        &SONAR_COLUMNS[..6]
    } else {
        &CYCLE_COLUMNS
    };
    fixed.iter().any(|(n, _)| *n == column)
}

/// `StopCause` codes and names (`rtcd::lifecycle::StopCause::as_str`).
pub const STOP_CAUSES: [(u8, &str); 6] = [
    (0, "none"),
    (1, "fault"),
    (2, "stale sensors"),
    (3, "actuator missing"),
    (4, "actuator latched (commands were late)"),
    (5, "stop requested"),
];

/// `Fault` codes and names (`rtcd::safety::Fault::as_str`).
pub const FAULTS: [(u8, &str); 8] = [
    (0, "none"),
    (1, "non-finite sensor value"),
    (2, "sensor value out of range"),
    (3, "axis out of travel"),
    (4, "non-finite command"),
    (5, "stuck sensor sequence number"),
    (6, "sensor reading jumped"),
    (7, "frozen sensor reading"),
];

/// The conveyor's modes (`rtcd::telemetry::summary::conveyor_mode`).
pub const CONVEYOR_MODES: [(u8, &str); 4] = [
    (0, "Waiting"),
    (1, "Tracking"),
    (2, "Returning"),
    (3, "ProtectiveStop"),
];

/// The SRMS's modes (`rtcd::telemetry::summary::srms_mode`).
pub const SRMS_MODES: [(u8, &str); 5] = [
    (0, "Waiting"),
    (1, "Manoeuvre"),
    (2, "Holding"),
    (3, "ProtectiveStop"),
    (4, "Resuming"),
];

fn lookup(table: &[(u8, &'static str)], code: u64) -> Option<&'static str> {
    table
        .iter()
        .find(|(c, _)| u64::from(*c) == code)
        .map(|&(_, n)| n)
}

/// A code column's name, for a plant: the name of `code` (or `"<column> <code>"` when the table has
/// none), or None when the column holds no code.
pub fn code_name(plant: &str, column: &str, code: u64) -> Option<Cow<'static, str>> {
    let name = match column {
        "state" => STATE_NAMES.get(code as usize).copied(),
        "fault" => lookup(&FAULTS, code),
        "stop_cause" => lookup(&STOP_CAUSES, code),
        "mode" => lookup(mode_table(plant)?, code),
        _ => return None,
    };
    Some(name.map_or_else(|| format!("{column} {code}").into(), Cow::Borrowed))
}

/// The modes of a plant, when the export knows them.
pub fn mode_table(plant: &str) -> Option<&'static [(u8, &'static str)]> {
    match plant {
        "conveyor" => Some(&CONVEYOR_MODES),
        "srms" => Some(&SRMS_MODES),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_suffix_gives_its_unit_and_the_longest_suffix_wins() {
        let cases = [
            ("deadline_ns", Some("ns")),
            ("e_meas_m", Some("m")),
            ("belt_v_m_per_s", Some("m/s")),
            ("joint_rate_max_rad_s", Some("rad/s")),
            ("qd_3_rad_s", Some("rad/s")),
            ("e_att_rad", Some("rad")),
            ("q_1_rad", Some("rad")),
            ("u_cmd_v", Some("V")),
            ("tau_cmd_1_nm", Some("N·m")),
            ("in_mode_s", Some("s")),
            ("snr_db", Some("dB")),
            ("elastic_max", None),
            ("traj_rate", None),
            ("cycle", None),
            // A bare suffix is a name, not a unit.
            ("_s", None),
        ];
        for (name, unit) in cases {
            assert_eq!(unit_of(name), unit, "{name}");
        }
    }

    #[test]
    fn codes_have_the_daemon_s_names_and_unknown_codes_their_number() {
        assert_eq!(code_name("srms", "state", 3).as_deref(), Some("SafeStop"));
        assert_eq!(code_name("srms", "state", 9).as_deref(), Some("state 9"));
        assert_eq!(
            code_name("conveyor", "stop_cause", 2).as_deref(),
            Some("stale sensors")
        );
        assert_eq!(
            code_name("conveyor", "fault", 6).as_deref(),
            Some("sensor reading jumped")
        );
        assert_eq!(
            code_name("conveyor", "mode", 1).as_deref(),
            Some("Tracking")
        );
        assert_eq!(code_name("srms", "mode", 1).as_deref(), Some("Manoeuvre"));
        assert_eq!(code_name("srms", "mode", 4).as_deref(), Some("Resuming"));
        assert_eq!(code_name("other", "mode", 1), None);
        assert_eq!(code_name("srms", "cycle", 1), None);
    }

    #[test]
    fn every_column_the_daemon_writes_is_described_and_typed() {
        for (name, _) in CYCLE_COLUMNS {
            assert!(is_integer(name, false), "{name}");
        }
        for (name, _) in SIGNAL_COLUMNS {
            assert!(!is_integer(name, false), "{name}");
            assert!(description_of(name).is_some());
        }
        assert!(is_integer("k", true) && is_integer("published_ns", true));
        assert!(!is_integer("range_m", true) && !is_integer("cycle", true));
        // A signal of a cycle trace is a float whatever its name.
        assert!(!is_integer("k", false));
        assert_eq!(description_of("q_1_rad"), None);
    }
}
