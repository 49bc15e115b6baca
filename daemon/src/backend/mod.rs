//! Backends: how a task reaches its hardware.
//!
//! - IPC (real time): the ports of [`rtcd_hal::ipc`], to rtcd-plant and rtcd-actuator processes.
//! - In-process ([`rtcd_hal::inproc`]): the plant from rtcd-sim and the drive logic in the same
//!   thread, in lockstep on a virtual clock: deterministic, no sleeping, faster than real time;
//!   one [`harness::Lockstep`] for every plant ([`lockstep`]: the conveyor, [`srms`]: the arm).

pub mod harness;
pub mod lockstep;
pub mod srms;
