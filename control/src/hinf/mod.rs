//! H-infinity synthesis: the generalized plant, the gamma iteration, the two-Riccati central
//! controller (Doyle, Glover, Khargonekar, Francis 1989; the general-D11 formulas of Glover and
//! Doyle 1988 as printed in Zhou, Doyle, Glover, "Robust and Optimal Control", thm. 17.1), a
//! Riccati solver for the indefinite quadratic term (matrix sign function by scaled Newton
//! iteration, then Newton-Kleinman refinement), an independent H-infinity norm (frequency sweep
//! with local refinement), discretisation (Tustin, ZOH) and an allocation-free discrete SISO
//! controller for the cycle, the reduction of fast controller modes before discretisation and the
//! sampled loop's disk margin.
//!
//! Synthesis allocates (start-up); [`DiscreteController::step`] does not.
//!
//! `conveyor` builds the conveyor cell's mixed-sensitivity problem (shared/specs/conveyor.md).

pub mod conveyor;
pub mod discretise;
pub mod error;
pub mod norm;
pub mod plant;
pub mod reduce;
pub mod riccati;
pub mod state_space;
pub mod synthesis;

pub use discretise::{tustin, zoh, DiscreteController, MAX_ORDER};
pub use error::{HinfError, Riccati};
pub use norm::{hinf_norm_sweep, NormEstimate};
pub use plant::{closed_loop, GeneralizedPlant};
pub use reduce::{disk_margin_sampled, residualise_fast_modes, DiskMargin, Reduced};
pub use riccati::{care, care_residual, lyapunov};
pub use state_space::{eigenvalues, spectral_abscissa, spectral_radius, StateSpace};
pub use synthesis::{central_controller, gamma_optimal, HinfSolution};
