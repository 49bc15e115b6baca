//! rtcd-sim: the physics of rtcd's plants.
//!
//! Pure code: no threads, no I/O, no clocks. Every model advances by an explicit time step and is
//! reproducible from a seed, so the daemon can run it in lockstep on a virtual clock and the lab can
//! run it in Monte Carlo.

pub mod conveyor;
pub mod error;
pub mod sonar;
pub mod sonar_target;
pub mod srms;

pub use error::SimError;
