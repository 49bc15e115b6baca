//! rtcd-repro: the papers' experiments reproduced on rtcd's models and control laws.
//!
//! Each module runs one plant's experiments and returns plain report structs (printed by
//! `rtcd-lab`, serialised with `--json`); `plot` draws PNG figures.

pub mod catchup;
pub mod conveyor;
pub mod error;
pub mod plot;
pub mod sonar;
pub mod sonar_channel;
pub mod sonar_targets;
pub mod srms;
pub mod srms_conventions;
pub mod srms_stability;
pub mod srms_table3;

pub use error::ReproError;
