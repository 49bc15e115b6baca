//! The simulated hardware, shared by the plant process and the lockstep runs: the SRMS arm and
//! its drives ([`arm`]), the conveyor cell's sensors ([`cell`]), the ultrasonic array
//! ([`sonar`]).

pub mod arm;
pub mod cell;
pub mod sonar;
