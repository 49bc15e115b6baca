//! The periodic tasks: one a plant, each read -> control -> safety -> publish.
//!
//! A task ([`Task`]) has one time-critical method, [`Task::cycle`], and no-op defaults for the
//! rest; [`crate::scheduler`] runs it on its ticker and owns the telemetry ring and the stop
//! flag. The actuated plants' tasks (conveyor, SRMS) are a [`crate::runner::Runner`] around the
//! plant's own law; the sonar's is a beam former a frame, run by the daemon on the frame's event.

pub mod conveyor;
pub mod sonar;
pub mod srms;

/// The periodic task's contract, as the scheduler runs it.
pub use crate::scheduler::Task;

use rtcd_control::beamformer::BeamformerError;
use rtcd_control::predictive::PredictiveError;

/// Why a task could not be built from its parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskError {
    /// The sonar's beam former refused its configuration.
    Beamformer(BeamformerError),
    /// The conveyor's predictive estimator refused its parameters.
    Predictive(PredictiveError),
}

impl std::fmt::Display for TaskError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TaskError::Beamformer(e) => write!(f, "sonar: beam former: {e}"),
            TaskError::Predictive(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for TaskError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            TaskError::Beamformer(e) => Some(e),
            TaskError::Predictive(e) => Some(e),
        }
    }
}
