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
