//! The simulated hardware's processes: `rtcd-bench plant` (the conveyor cell, the sonar array,
//! the SRMS arm) and `rtcd-bench actuator` (a drive whose output stage is simulated).

pub mod actuator;
pub mod keep_up;
pub mod plant;
