//! The per-cycle record.

/// Room for plant-specific signals per cycle; each plant names the first few it uses (its
/// `SIGNAL_NAMES`), and the trace carries only those.
pub const SIGNALS: usize = 28;

/// What one cycle of one task leaves behind. Fixed size, `Copy`, no heap.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Record {
    pub cycle: u64,
    /// The ticker's deadline and wake-up, and the end of the cycle, ns (CLOCK_MONOTONIC, or
    /// virtual in lockstep).
    pub deadline_ns: u64,
    pub wake_ns: u64,
    pub end_ns: u64,
    /// Periods skipped before this cycle (an overrun when > 0).
    pub skipped: u64,
    /// [`crate::lifecycle::State`] after this cycle.
    pub state: u8,
    /// [`crate::safety::Fault`] found this cycle.
    pub fault: u8,
    /// The plant's own operating mode (conveyor: waiting, tracking, returning).
    pub mode: u8,
    /// [`crate::lifecycle::StopCause`] when this cycle moved the plant from Active to SafeStop.
    pub stop_cause: u8,
    /// Whether a new sensor sample arrived this cycle.
    pub sensor_fresh: bool,
    /// The sensor sample used: sequence and stamp.
    pub sensor_seq: u64,
    pub sensor_stamp_ns: u64,
    /// Sensor samples missing from the sequence so far.
    pub sensor_gaps: u64,
    /// The command published this cycle (seq 0: none).
    pub cmd_seq: u64,
    pub cmd_stamp_ns: u64,
    /// The newest actuator report read this cycle (stamp 0: none) and what it refers to.
    pub report_stamp_ns: u64,
    pub report_cmd_stamp_ns: u64,
    pub report_sensor_stamp_ns: u64,
    pub report_state: u32,
    /// Commands the actuator says it received, and saw missing, so far.
    pub report_commands_received: u64,
    pub report_command_gaps: u64,
    pub arm_epoch: u32,
    pub signals: [f64; SIGNALS],
}

impl Record {
    /// The newest actuator report this cycle knew of, as every task records it.
    pub fn note_report(&mut self, r: &rtcd_hal::wire::ActuatorReport) {
        self.report_stamp_ns = r.header.stamp_ns;
        self.report_cmd_stamp_ns = r.cmd_stamp_ns;
        self.report_sensor_stamp_ns = r.sensor_stamp_ns;
        self.report_state = r.state;
        self.report_commands_received = r.commands_received;
        self.report_command_gaps = r.command_gaps;
    }
}
