//! The periodic tasks: one a plant, each read -> control -> safety -> publish.
//!
//! A task has one time-critical method, [`Task::cycle`], and no-op defaults for the rest.
//! [`crate::scheduler`] runs a task on its ticker and owns the telemetry ring and the stop flag.
//! The actuated plants' tasks (conveyor, SRMS) are a [`crate::runner::Runner`] around the
//! plant's own law; the sonar's is a beam former a frame, run by the daemon on the frame's event.

pub mod conveyor;
pub mod sonar;
pub mod srms;

use crate::lifecycle::State;
use crate::rt::ticker::Tick;
use crate::telemetry::Record;

pub trait Task {
    /// Parameters that can change while running (SIGHUP): plain values, copied in.
    type Params: Copy + Send + 'static;

    /// One cycle. Must not allocate, lock, log or block outside the ports' calls.
    fn cycle(&mut self, tick: &Tick, rec: &mut Record);

    /// The lifecycle state after the last cycle.
    fn state(&self) -> State;

    /// A stop was requested (SIGTERM, SIGINT): go to SafeStop, then Shutdown.
    fn request_stop(&mut self) {}

    /// New parameters from a reload, applied at the start of the next cycle.
    fn set_params(&mut self, _p: Self::Params) {}

    /// When the plant's actuator process was last seen dead (0: never): its reports stamped
    /// before then are a dead process's, and the plant stops without waiting for the timeout.
    fn note_actuator_gone(&mut self, _gone_ns: u64) {}
}
