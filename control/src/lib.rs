//! rtcd-control: the control laws and the signal processing of rtcd's plants.
//!
//! Pure numerical code, apart from I/O and threads, so that every law can be tested alone: the
//! daemon's tasks call these with measured values and publish what they return.

pub mod beamformer;
pub mod catchup;
pub mod hinf;
pub mod mutip;
pub mod pd;
pub mod predictive;
