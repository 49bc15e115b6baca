/*
 * rtcd_wire.h: the messages rtcd exchanges with its plants and drives over iceoryx2, for
 * drives written in C or C++. The contract is docs/wire.md.
 *
 * Generated from hal/src/wire.rs (cbindgen, then the layout and names of the compiled Rust
 * types): do not edit. Regenerate with RTCD_BLESS=1 cargo test -p rtcd-hal --test c_header
 */

#pragma once

#include <stddef.h>
#include <stdint.h>

/**
 * Most actuator channels one command carries (the SRMS has six joints).
 */
#define RTCD_MAX_CHANNELS 8

/**
 * Samples a sonar frame holds: 16 channels of one 5 m ping at 500 kHz (channel-major).
 */
#define RTCD_SONAR_CHANNELS 16

#define RTCD_SONAR_SAMPLES_PER_CHANNEL 14600

#define RTCD_SONAR_FRAME_SAMPLES (RTCD_SONAR_CHANNELS * RTCD_SONAR_SAMPLES_PER_CHANNEL)

/**
 * Most echoes one ping reports.
 */
#define RTCD_MAX_DETECTIONS 16

/**
 * The relative sensor reports that it is outside its linear range.
 */
#define RTCD_REL_FLAG_SATURATED 1

/**
 * The sensor has a saturation output at all; without it, [`SATURATED`] is never set and the
 * reader has to infer saturation from the value sitting at the range limit.
 */
#define RTCD_REL_FLAG_AVAILABLE 2

/**
 * Apply the safe output (zero torque, zero volts) whatever `values` say.
 */
#define RTCD_COMMAND_MODE_SAFE 0

/**
 * Apply `values` (after the actuator's own limits).
 */
#define RTCD_COMMAND_MODE_DRIVE 1

/**
 * Not yet armed since start: safe output.
 */
#define RTCD_STATE_UNARMED 0

/**
 * Applying the daemon's commands.
 */
#define RTCD_STATE_DRIVING 1

/**
 * No fresh command within the deadline: safe output until re-armed.
 */
#define RTCD_STATE_LATCHED 2

/**
 * The daemon commanded the safe output.
 */
#define RTCD_STATE_SAFE_COMMANDED 3

/**
 * The start of every message.
 */
typedef struct rtcd_Header {
    /**
     * Sequence number of this publisher, starting at 1; 0 means "never sent".
     */
    uint64_t seq;
    /**
     * CLOCK_MONOTONIC at the send, in nanoseconds.
     */
    uint64_t stamp_ns;
} rtcd_Header;

/**
 * One sample of the conveyor tracking cell's sensors.
 */
typedef struct rtcd_ConveyorSensors {
    struct rtcd_Header header;
    /**
     * Belt encoder, counts since power-up.
     */
    int64_t belt_counts;
    /**
     * Table encoder, counts since power-up (zero at the home position).
     */
    int64_t table_counts;
    /**
     * Relative-position sensor: workpiece minus table, metres, clipped to its linear range.
     */
    double rel_e_m;
    /**
     * [`rel_flags`] bits.
     */
    uint32_t rel_flags;
    /**
     * Workpieces that have passed the start mark (a photo eye), since power-up.
     */
    uint32_t workpiece_count;
    /**
     * Sequence number of the last actuator report the plant integrated.
     */
    uint64_t applied_report_seq;
} rtcd_ConveyorSensors;

/**
 * One sample of the SRMS arm's sensors: what the mu-tip controller's simplified errors (35)-(36)
 * read (joint angles and rates, the end-effector pose and its rates), plus the booms' elastic
 * coordinates (read only by the full-Jacobian cases FF(1,3)).
 */
typedef struct rtcd_SrmsSensors {
    struct rtcd_Header header;
    /**
     * Joint angles theta_1..theta_6, rad.
     */
    double theta_rad[6];
    /**
     * Joint rates, rad/s.
     */
    double theta_dot_rad_s[6];
    /**
     * End-effector pose rho = [x, y, z] m in the base frame, then 3-2-1 Euler angles
     * [psi1, psi2, psi3] rad.
     */
    double ee_pose_m_rad[6];
    /**
     * Its time derivative: m/s, then rad/s.
     */
    double ee_rate_m_s_rad_s[6];
    /**
     * Elastic coordinates of link 2 then link 3, six each: in-plane bending 1, 2 (m),
     * out-of-plane bending 1, 2 (m), stretch (m), torsion (rad).
     */
    double elastic_m_rad[12];
    /**
     * Sequence number of the last actuator report the plant integrated.
     */
    uint64_t applied_report_seq;
} rtcd_SrmsSensors;

/**
 * A command from the daemon to one actuator group.
 */
typedef struct rtcd_ActuatorCommand {
    struct rtcd_Header header;
    /**
     * [`command_mode`].
     */
    uint32_t mode;
    /**
     * The daemon's arming epoch: an actuator that latched resumes only on a command whose epoch is
     * newer than the one it latched under.
     */
    uint32_t arm_epoch;
    /**
     * How many of `values` are used.
     */
    uint32_t n_channels;
    uint32_t _pad;
    /**
     * Set points in SI units (volts for the conveyor's servo amplifier, N m for the SRMS joints).
     */
    double values[RTCD_MAX_CHANNELS];
    /**
     * The sensor sample this command was computed from (sequence and stamp): closed-loop latency
     * is measured from it.
     */
    uint64_t sensor_seq;
    uint64_t sensor_stamp_ns;
    /**
     * The daemon cycle that computed this command: its deadline and the ticker's wake-up
     * (CLOCK_MONOTONIC ns), so that a tool attached to the running daemon can read its wake-up
     * latency (wake - deadline) and its compute time (header stamp - wake) off the wire.
     */
    uint64_t cycle_deadline_ns;
    uint64_t cycle_wake_ns;
} rtcd_ActuatorCommand;

/**
 * What an actuator reports about what it applied.
 */
typedef struct rtcd_ActuatorReport {
    struct rtcd_Header header;
    /**
     * [`actuator_state`].
     */
    uint32_t state;
    /**
     * The arming epoch the actuator is driving under (or latched under).
     */
    uint32_t arm_epoch;
    uint32_t n_channels;
    uint32_t _pad;
    /**
     * Outputs applied, SI units, after limits; zeros while latched.
     */
    double applied[RTCD_MAX_CHANNELS];
    /**
     * The command these outputs came from (0 while latched).
     */
    uint64_t cmd_seq;
    uint64_t cmd_stamp_ns;
    /**
     * The sensor stamp that command was computed from: the end of the closed-loop path.
     */
    uint64_t sensor_stamp_ns;
    /**
     * Commands received, commands missing from the sequence (gaps), commands refused (invalid),
     * outputs clamped at a limit, times latched for staleness.
     */
    uint64_t commands_received;
    uint64_t command_gaps;
    uint64_t commands_refused;
    uint64_t clamps;
    uint64_t latches;
} rtcd_ActuatorReport;

/**
 * One ping of the ultrasonic array as its ADC delivers it: every channel's samples, signed
 * 12-bit codes in i16, channel-major. About 467 KB: loaned from shared memory, rendered in place,
 * read in place, never copied on the way.
 */
typedef struct rtcd_SonarFrame {
    struct rtcd_Header header;
    /**
     * Ping number since the array started.
     */
    uint64_t ping;
    uint32_t channels;
    uint32_t samples_per_channel;
    /**
     * The air temperature the array's sensor measured at this ping, C: the beam former takes
     * its speed of sound (and absorption) from it.
     */
    double air_temperature_c;
    int16_t samples[RTCD_SONAR_FRAME_SAMPLES];
} rtcd_SonarFrame;

/**
 * One echo the beam former found.
 */
typedef struct rtcd_SonarDetection {
    double range_m;
    /**
     * From broadside, positive towards the last element.
     */
    double bearing_rad;
    double strength;
    double snr_db;
    /**
     * Cramer-Rao standard deviation of the bearing: the quality figure.
     */
    double bearing_std_rad;
} rtcd_SonarDetection;

/**
 * The echoes of one ping.
 */
typedef struct rtcd_SonarDetections {
    struct rtcd_Header header;
    uint64_t ping;
    /**
     * The frame's own stamp (the ping's time).
     */
    uint64_t frame_stamp_ns;
    uint32_t n;
    /**
     * More echoes than fit.
     */
    uint32_t overflowed;
    struct rtcd_SonarDetection items[RTCD_MAX_DETECTIONS];
} rtcd_SonarDetections;

/* The iceoryx2 type name of each message: a publish-subscribe service
 * connects only ports that agree on it, on the size and on the alignment. */
#define RTCD_TYPE_NAME_HEADER "rtcd.Header.v1"
#define RTCD_TYPE_NAME_CONVEYOR_SENSORS "rtcd.ConveyorSensors.v1"
#define RTCD_TYPE_NAME_SRMS_SENSORS "rtcd.SrmsSensors.v1"
#define RTCD_TYPE_NAME_ACTUATOR_COMMAND "rtcd.ActuatorCommand.v2"
#define RTCD_TYPE_NAME_ACTUATOR_REPORT "rtcd.ActuatorReport.v1"
#define RTCD_TYPE_NAME_SONAR_FRAME "rtcd.SonarFrame.v2"
#define RTCD_TYPE_NAME_SONAR_DETECTION "rtcd.SonarDetection.v1"
#define RTCD_TYPE_NAME_SONAR_DETECTIONS "rtcd.SonarDetections.v1"

/* Service names: RTCD_SERVICE_NAME_FORMAT with the instance, a plant and a channel, e.g.
 * "rtcd/main/conveyor/commands". Each publish-subscribe service has an event service
 * of the same name: a publisher notifies it after every send, a subscriber waits on it. */
#define RTCD_SERVICE_NAME_FORMAT "rtcd/%s/%s/%s"
#define RTCD_PLANT_CONVEYOR "conveyor"
#define RTCD_PLANT_SRMS "srms"
#define RTCD_PLANT_SONAR "sonar"
#define RTCD_CHANNEL_SENSORS "sensors"
#define RTCD_CHANNEL_COMMANDS "commands"
#define RTCD_CHANNEL_REPORTS "reports"
#define RTCD_CHANNEL_FRAMES "frames"
#define RTCD_CHANNEL_DETECTIONS "detections"

/* Node names: RTCD_NODE_NAME_FORMAT with the instance and the process's role, e.g.
 * "rtcd.main.actuator-conveyor". */
#define RTCD_NODE_NAME_FORMAT "rtcd.%s.%s"

/* The quality of service every process opens each service with: the first process fixes
 * it for all, and a process that asks for more than that is refused. */
#define RTCD_QOS_MAX_PUBLISHERS 1
#define RTCD_QOS_MAX_SUBSCRIBERS 4
#define RTCD_QOS_SUBSCRIBER_MAX_BUFFER_SIZE 128
#define RTCD_QOS_SUBSCRIBER_MAX_BUFFER_SIZE_FRAMES 2
#define RTCD_QOS_HISTORY_SIZE 0
#define RTCD_QOS_ENABLE_SAFE_OVERFLOW 1
#define RTCD_QOS_MAX_NODES 16
#define RTCD_QOS_EVENT_MAX_NOTIFIERS 4
#define RTCD_QOS_EVENT_MAX_LISTENERS 4

/* The layout of each message, as the Rust compiler laid it out. */
#ifdef __cplusplus
#define RTCD_STATIC_ASSERT(c, m) static_assert(c, m)
#define RTCD_ALIGNOF(t) alignof(t)
#else
#define RTCD_STATIC_ASSERT(c, m) _Static_assert(c, m)
#define RTCD_ALIGNOF(t) _Alignof(t)
#endif

RTCD_STATIC_ASSERT(sizeof(rtcd_Header) == 16, "rtcd_Header is 16 bytes");
RTCD_STATIC_ASSERT(RTCD_ALIGNOF(rtcd_Header) == 8, "rtcd_Header is aligned to 8 bytes");
RTCD_STATIC_ASSERT(offsetof(rtcd_Header, seq) == 0, "rtcd_Header.seq at byte 0");
RTCD_STATIC_ASSERT(offsetof(rtcd_Header, stamp_ns) == 8, "rtcd_Header.stamp_ns at byte 8");

RTCD_STATIC_ASSERT(sizeof(rtcd_ConveyorSensors) == 56, "rtcd_ConveyorSensors is 56 bytes");
RTCD_STATIC_ASSERT(RTCD_ALIGNOF(rtcd_ConveyorSensors) == 8, "rtcd_ConveyorSensors is aligned to 8 bytes");
RTCD_STATIC_ASSERT(offsetof(rtcd_ConveyorSensors, header) == 0, "rtcd_ConveyorSensors.header at byte 0");
RTCD_STATIC_ASSERT(offsetof(rtcd_ConveyorSensors, belt_counts) == 16, "rtcd_ConveyorSensors.belt_counts at byte 16");
RTCD_STATIC_ASSERT(offsetof(rtcd_ConveyorSensors, table_counts) == 24, "rtcd_ConveyorSensors.table_counts at byte 24");
RTCD_STATIC_ASSERT(offsetof(rtcd_ConveyorSensors, rel_e_m) == 32, "rtcd_ConveyorSensors.rel_e_m at byte 32");
RTCD_STATIC_ASSERT(offsetof(rtcd_ConveyorSensors, rel_flags) == 40, "rtcd_ConveyorSensors.rel_flags at byte 40");
RTCD_STATIC_ASSERT(offsetof(rtcd_ConveyorSensors, workpiece_count) == 44, "rtcd_ConveyorSensors.workpiece_count at byte 44");
RTCD_STATIC_ASSERT(offsetof(rtcd_ConveyorSensors, applied_report_seq) == 48, "rtcd_ConveyorSensors.applied_report_seq at byte 48");

RTCD_STATIC_ASSERT(sizeof(rtcd_SrmsSensors) == 312, "rtcd_SrmsSensors is 312 bytes");
RTCD_STATIC_ASSERT(RTCD_ALIGNOF(rtcd_SrmsSensors) == 8, "rtcd_SrmsSensors is aligned to 8 bytes");
RTCD_STATIC_ASSERT(offsetof(rtcd_SrmsSensors, header) == 0, "rtcd_SrmsSensors.header at byte 0");
RTCD_STATIC_ASSERT(offsetof(rtcd_SrmsSensors, theta_rad) == 16, "rtcd_SrmsSensors.theta_rad at byte 16");
RTCD_STATIC_ASSERT(offsetof(rtcd_SrmsSensors, theta_dot_rad_s) == 64, "rtcd_SrmsSensors.theta_dot_rad_s at byte 64");
RTCD_STATIC_ASSERT(offsetof(rtcd_SrmsSensors, ee_pose_m_rad) == 112, "rtcd_SrmsSensors.ee_pose_m_rad at byte 112");
RTCD_STATIC_ASSERT(offsetof(rtcd_SrmsSensors, ee_rate_m_s_rad_s) == 160, "rtcd_SrmsSensors.ee_rate_m_s_rad_s at byte 160");
RTCD_STATIC_ASSERT(offsetof(rtcd_SrmsSensors, elastic_m_rad) == 208, "rtcd_SrmsSensors.elastic_m_rad at byte 208");
RTCD_STATIC_ASSERT(offsetof(rtcd_SrmsSensors, applied_report_seq) == 304, "rtcd_SrmsSensors.applied_report_seq at byte 304");

RTCD_STATIC_ASSERT(sizeof(rtcd_ActuatorCommand) == 128, "rtcd_ActuatorCommand is 128 bytes");
RTCD_STATIC_ASSERT(RTCD_ALIGNOF(rtcd_ActuatorCommand) == 8, "rtcd_ActuatorCommand is aligned to 8 bytes");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, header) == 0, "rtcd_ActuatorCommand.header at byte 0");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, mode) == 16, "rtcd_ActuatorCommand.mode at byte 16");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, arm_epoch) == 20, "rtcd_ActuatorCommand.arm_epoch at byte 20");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, n_channels) == 24, "rtcd_ActuatorCommand.n_channels at byte 24");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, _pad) == 28, "rtcd_ActuatorCommand._pad at byte 28");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, values) == 32, "rtcd_ActuatorCommand.values at byte 32");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, sensor_seq) == 96, "rtcd_ActuatorCommand.sensor_seq at byte 96");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, sensor_stamp_ns) == 104, "rtcd_ActuatorCommand.sensor_stamp_ns at byte 104");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, cycle_deadline_ns) == 112, "rtcd_ActuatorCommand.cycle_deadline_ns at byte 112");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorCommand, cycle_wake_ns) == 120, "rtcd_ActuatorCommand.cycle_wake_ns at byte 120");

RTCD_STATIC_ASSERT(sizeof(rtcd_ActuatorReport) == 160, "rtcd_ActuatorReport is 160 bytes");
RTCD_STATIC_ASSERT(RTCD_ALIGNOF(rtcd_ActuatorReport) == 8, "rtcd_ActuatorReport is aligned to 8 bytes");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, header) == 0, "rtcd_ActuatorReport.header at byte 0");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, state) == 16, "rtcd_ActuatorReport.state at byte 16");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, arm_epoch) == 20, "rtcd_ActuatorReport.arm_epoch at byte 20");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, n_channels) == 24, "rtcd_ActuatorReport.n_channels at byte 24");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, _pad) == 28, "rtcd_ActuatorReport._pad at byte 28");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, applied) == 32, "rtcd_ActuatorReport.applied at byte 32");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, cmd_seq) == 96, "rtcd_ActuatorReport.cmd_seq at byte 96");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, cmd_stamp_ns) == 104, "rtcd_ActuatorReport.cmd_stamp_ns at byte 104");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, sensor_stamp_ns) == 112, "rtcd_ActuatorReport.sensor_stamp_ns at byte 112");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, commands_received) == 120, "rtcd_ActuatorReport.commands_received at byte 120");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, command_gaps) == 128, "rtcd_ActuatorReport.command_gaps at byte 128");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, commands_refused) == 136, "rtcd_ActuatorReport.commands_refused at byte 136");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, clamps) == 144, "rtcd_ActuatorReport.clamps at byte 144");
RTCD_STATIC_ASSERT(offsetof(rtcd_ActuatorReport, latches) == 152, "rtcd_ActuatorReport.latches at byte 152");

RTCD_STATIC_ASSERT(sizeof(rtcd_SonarFrame) == 467240, "rtcd_SonarFrame is 467240 bytes");
RTCD_STATIC_ASSERT(RTCD_ALIGNOF(rtcd_SonarFrame) == 8, "rtcd_SonarFrame is aligned to 8 bytes");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarFrame, header) == 0, "rtcd_SonarFrame.header at byte 0");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarFrame, ping) == 16, "rtcd_SonarFrame.ping at byte 16");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarFrame, channels) == 24, "rtcd_SonarFrame.channels at byte 24");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarFrame, samples_per_channel) == 28, "rtcd_SonarFrame.samples_per_channel at byte 28");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarFrame, air_temperature_c) == 32, "rtcd_SonarFrame.air_temperature_c at byte 32");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarFrame, samples) == 40, "rtcd_SonarFrame.samples at byte 40");

RTCD_STATIC_ASSERT(sizeof(rtcd_SonarDetection) == 40, "rtcd_SonarDetection is 40 bytes");
RTCD_STATIC_ASSERT(RTCD_ALIGNOF(rtcd_SonarDetection) == 8, "rtcd_SonarDetection is aligned to 8 bytes");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetection, range_m) == 0, "rtcd_SonarDetection.range_m at byte 0");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetection, bearing_rad) == 8, "rtcd_SonarDetection.bearing_rad at byte 8");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetection, strength) == 16, "rtcd_SonarDetection.strength at byte 16");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetection, snr_db) == 24, "rtcd_SonarDetection.snr_db at byte 24");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetection, bearing_std_rad) == 32, "rtcd_SonarDetection.bearing_std_rad at byte 32");

RTCD_STATIC_ASSERT(sizeof(rtcd_SonarDetections) == 680, "rtcd_SonarDetections is 680 bytes");
RTCD_STATIC_ASSERT(RTCD_ALIGNOF(rtcd_SonarDetections) == 8, "rtcd_SonarDetections is aligned to 8 bytes");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetections, header) == 0, "rtcd_SonarDetections.header at byte 0");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetections, ping) == 16, "rtcd_SonarDetections.ping at byte 16");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetections, frame_stamp_ns) == 24, "rtcd_SonarDetections.frame_stamp_ns at byte 24");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetections, n) == 32, "rtcd_SonarDetections.n at byte 32");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetections, overflowed) == 36, "rtcd_SonarDetections.overflowed at byte 36");
RTCD_STATIC_ASSERT(offsetof(rtcd_SonarDetections, items) == 40, "rtcd_SonarDetections.items at byte 40");
