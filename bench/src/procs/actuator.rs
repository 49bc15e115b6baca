//! `rtcd-bench actuator`: the daemon's actuator process with a simulated output stage. What the
//! drive applied reaches the simulated plant through the actuator's reports (the plant reads
//! `applied` from them), so the output stage itself only keeps the last output.

use std::path::Path;

use rtcd_hal::drive::{Drive, DriveError};
use rtcd_hal::wire::MAX_CHANNELS;

/// The simulated output stage.
#[derive(Debug, Clone, Default)]
pub struct SimulatedDrive {
    last: [f64; MAX_CHANNELS],
    channels: usize,
}

impl SimulatedDrive {
    pub fn new(channels: usize) -> Self {
        Self {
            last: [0.0; MAX_CHANNELS],
            channels: channels.min(MAX_CHANNELS),
        }
    }

    /// What the stage outputs now.
    pub fn last(&self) -> &[f64] {
        &self.last[..self.channels]
    }
}

impl Drive for SimulatedDrive {
    fn output(&mut self, values: &[f64]) -> Result<(), DriveError> {
        let n = values.len().min(self.channels);
        self.last[..n].copy_from_slice(&values[..n]);
        Ok(())
    }

    fn safe(&mut self) -> Result<(), DriveError> {
        self.last = [0.0; MAX_CHANNELS];
        Ok(())
    }
}

pub fn run(config_path: &Path, plant: &str, stats_path: Option<&Path>) -> i32 {
    rtcd::actuator::run("rtcd-actuator", config_path, plant, stats_path, |g| {
        Ok(SimulatedDrive::new(g.channels() as usize))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_what_it_is_given_and_zeros_when_safe() {
        let mut d = SimulatedDrive::new(2);
        d.output(&[1.5, -2.0]).unwrap();
        assert_eq!(d.last(), &[1.5, -2.0]);
        d.safe().unwrap();
        assert_eq!(d.last(), &[0.0, 0.0]);
    }
}
