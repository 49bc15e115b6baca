//! The lockstep runs' audit of what the daemon published.

use rtcd_hal::wire::ActuatorCommand;

/// Every command a simulated drive received, checked against its limit: the fault tests' proof
/// that nothing unsafe was published. Allocation-free.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CommandAudit {
    pub commands: u64,
    pub non_finite: u64,
    pub over_limit: u64,
    pub max_abs: f64,
}

impl CommandAudit {
    /// Records one command's first `channels` values against +-`limit`.
    pub fn check(&mut self, cmd: &ActuatorCommand, channels: usize, limit: f64) {
        self.commands += 1;
        for &v in cmd.values.iter().take(channels) {
            if !v.is_finite() {
                self.non_finite += 1;
            } else {
                if v.abs() > limit {
                    self.over_limit += 1;
                }
                self.max_abs = self.max_abs.max(v.abs());
            }
        }
    }

    /// Commands that were unsafe (non-finite or beyond the limit).
    pub fn unsafe_commands(&self) -> u64 {
        self.non_finite + self.over_limit
    }
}
