//! What an actuator does with commands: the drive's side of the contract, apart from its output
//! stage ([`rtcd_hal::drive::Drive`]).
//!
//! Shared by the actuator process ([`crate::actuator`]) and the bench's lockstep runs, so both
//! behave alike:
//! - a command is applied only if it is valid for the group (finite, right size, known mode);
//! - outputs are clamped to the drive's own limit (counted);
//! - no fresh command within the deadline: the safe output (zeros) is latched and reported, and
//!   the drive resumes only on a command of a newer arming epoch than the one it latched under;
//! - commanded safe mode gives the safe output at once.

use rtcd_hal::device::GapCounter;
use rtcd_hal::wire::{actuator_state, command_mode, ActuatorCommand, ActuatorReport, MAX_CHANNELS};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardParams {
    pub channels: u32,
    pub output_limit: f64,
    /// Freshness deadline, ns.
    pub deadline_ns: u64,
}

/// The drive's state machine: which output a command leads to. Allocation-free.
#[derive(Debug, Clone)]
pub struct CommandGuard {
    p: GuardParams,
    state: u32,
    epoch: u32,
    last_fresh_ns: u64,
    gaps: GapCounter,
    report: ActuatorReport,
    /// Commands refused because they were not valid (non-finite, bad mode or channel count):
    /// what a drive must never get. The report's `commands_refused` also counts valid commands
    /// of an arming epoch the drive does not follow (the latch protocol doing its job).
    invalid: u64,
}

impl CommandGuard {
    pub fn new(p: GuardParams) -> Self {
        let channels = p.channels.min(MAX_CHANNELS as u32);
        Self {
            p: GuardParams { channels, ..p },
            state: actuator_state::UNARMED,
            epoch: 0,
            last_fresh_ns: 0,
            gaps: GapCounter::default(),
            report: ActuatorReport {
                n_channels: channels,
                ..Default::default()
            },
            invalid: 0,
        }
    }

    /// Commands refused as invalid so far (see the field).
    pub fn commands_invalid(&self) -> u64 {
        self.invalid
    }

    pub fn state(&self) -> u32 {
        self.state
    }

    /// The report to publish (its header is filled by the sender).
    pub fn report(&self) -> ActuatorReport {
        self.report
    }

    /// Outputs to apply now.
    pub fn outputs(&self) -> &[f64] {
        &self.report.applied[..self.p.channels as usize]
    }

    fn go_safe(&mut self, state: u32) {
        self.state = state;
        self.report.applied = [0.0; MAX_CHANNELS];
        self.report.cmd_seq = 0;
        self.report.state = state;
    }

    /// A command arrived at `now_ns`. Returns whether it was accepted.
    pub fn on_command(&mut self, cmd: &ActuatorCommand, now_ns: u64) -> bool {
        self.report.commands_received += 1;
        self.report.command_gaps += self.gaps.record(cmd.header.seq);
        if cmd.validate(self.p.channels).is_err() {
            self.report.commands_refused += 1;
            self.invalid += 1;
            return false;
        }
        self.last_fresh_ns = now_ns;
        self.report.cmd_stamp_ns = cmd.header.stamp_ns;
        self.report.sensor_stamp_ns = cmd.sensor_stamp_ns;
        if cmd.mode == command_mode::SAFE {
            self.go_safe(actuator_state::SAFE_COMMANDED);
            self.report.cmd_seq = cmd.header.seq;
            return true;
        }
        let may_drive = match self.state {
            actuator_state::DRIVING => cmd.arm_epoch >= self.epoch,
            // Unarmed, latched or safe-commanded: only a newer epoch arms.
            _ => cmd.arm_epoch > self.epoch,
        };
        if !may_drive {
            self.report.commands_refused += 1;
            return false;
        }
        self.epoch = cmd.arm_epoch;
        self.state = actuator_state::DRIVING;
        let lim = self.p.output_limit;
        for i in 0..self.p.channels as usize {
            let v = if i < cmd.n_channels as usize {
                cmd.values[i]
            } else {
                0.0
            };
            let c = v.clamp(-lim, lim);
            if c != v {
                self.report.clamps += 1;
            }
            self.report.applied[i] = c;
        }
        self.report.state = self.state;
        self.report.arm_epoch = self.epoch;
        self.report.cmd_seq = cmd.header.seq;
        true
    }

    /// Checks freshness at `now_ns`; true if the drive latched just now.
    pub fn check_freshness(&mut self, now_ns: u64) -> bool {
        if self.state == actuator_state::DRIVING
            && now_ns.saturating_sub(self.last_fresh_ns) > self.p.deadline_ns
        {
            self.go_safe(actuator_state::LATCHED);
            self.report.latches += 1;
            return true;
        }
        false
    }

    /// When the freshness deadline falls, ns (for the wait); None unless driving.
    pub fn deadline_at_ns(&self) -> Option<u64> {
        (self.state == actuator_state::DRIVING).then(|| self.last_fresh_ns + self.p.deadline_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rtcd_hal::wire::Header;

    const P: GuardParams = GuardParams {
        channels: 1,
        output_limit: 10.0,
        deadline_ns: 3_000_000,
    };

    fn cmd(seq: u64, epoch: u32, v: f64) -> ActuatorCommand {
        let mut c = ActuatorCommand {
            header: Header { seq, stamp_ns: seq },
            mode: command_mode::DRIVE,
            arm_epoch: epoch,
            n_channels: 1,
            ..Default::default()
        };
        c.values[0] = v;
        c
    }

    #[test]
    fn starts_safe_and_arms_on_the_first_epoch() {
        let mut d = CommandGuard::new(P);
        assert_eq!(d.state(), actuator_state::UNARMED);
        assert_eq!(d.outputs(), [0.0]);
        assert!(!d.on_command(&cmd(1, 0, 5.0), 0));
        assert!(d.on_command(&cmd(2, 1, 5.0), 0));
        assert_eq!(d.outputs(), [5.0]);
    }

    #[test]
    fn stale_commands_latch_and_only_a_new_epoch_rearms() {
        let mut d = CommandGuard::new(P);
        d.on_command(&cmd(1, 1, 5.0), 1_000_000);
        assert!(!d.check_freshness(4_000_000));
        assert!(d.check_freshness(4_000_001));
        assert_eq!(d.state(), actuator_state::LATCHED);
        assert_eq!(d.outputs(), [0.0]);
        assert_eq!(d.report().latches, 1);
        // The daemon keeps sending under the old epoch: refused.
        assert!(!d.on_command(&cmd(2, 1, 5.0), 5_000_000));
        assert_eq!(d.outputs(), [0.0]);
        // Re-armed.
        assert!(d.on_command(&cmd(3, 2, 4.0), 6_000_000));
        assert_eq!(d.outputs(), [4.0]);
    }

    #[test]
    fn invalid_commands_are_refused_and_limits_clamp() {
        let mut d = CommandGuard::new(P);
        assert!(!d.on_command(&cmd(1, 1, f64::NAN), 0));
        assert!(!d.on_command(&cmd(2, 1, f64::INFINITY), 0));
        assert_eq!(d.outputs(), [0.0]);
        assert!(d.on_command(&cmd(3, 1, 50.0), 0));
        assert_eq!(d.outputs(), [10.0]);
        assert_eq!(d.report().clamps, 1);
        assert_eq!(d.report().commands_refused, 2);
        assert_eq!(d.commands_invalid(), 2);
    }

    #[test]
    fn commanded_safe_mode_zeros_at_once_and_gaps_are_counted() {
        let mut d = CommandGuard::new(P);
        d.on_command(&cmd(1, 1, 3.0), 0);
        let mut safe = cmd(4, 1, 3.0);
        safe.mode = command_mode::SAFE;
        assert!(d.on_command(&safe, 0));
        assert_eq!(d.outputs(), [0.0]);
        assert_eq!(d.state(), actuator_state::SAFE_COMMANDED);
        assert_eq!(d.report().command_gaps, 2);
    }
}
