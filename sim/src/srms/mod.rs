//! The Shuttle Remote Manipulator System (SRMS) with a massive payload: the "exact" nonlinear
//! model (1) of Damaren, "Approximate Inverse Dynamics and Passive Feedback for Flexible
//! Manipulators with Large Payloads", reconstructed as in `shared/specs/srms.md`.
//!
//! # Model
//!
//! Six revolute joints (shoulder yaw z, shoulder pitch y, elbow pitch y, wrist pitch y, wrist yaw z,
//! wrist roll x, axes at the home pose theta = 0 where the arm lies straight along x, z up), the base
//! fixed. Links 1, 4, 5, 6 are rigid (uniform rods, inertia of Table I about the inboard joint);
//! links 2 and 3 (the booms) are flexible with six clamped-free assumed modes each, their rigid-body
//! rotation carrying Table I's J_pitch and J_yaw too; the rigid payload
//! is cantilevered to the end of link 6 (the end-effector frame), its centre of mass
//! `cm_offset_m` out along the roll axis, its inertia of Table I taken about the end-effector frame.
//!
//! # Coordinates (the order used everywhere in this module)
//!
//! `q = [theta_1 .. theta_6, boom2(6), boom3(6)]` (18 in all), each boom's six elastic coordinates
//! being `[w1, w2, v1, v2, s, t]`:
//! * `w1, w2`: in-plane bending (local z, the plane of the pitch joints), first and second
//!   clamped-free modes, `phi_j(x) = cosh(b x) - cos(b x) - s_j (sinh(b x) - sin(b x))`;
//! * `v1, v2`: out-of-plane bending (local y), the same shapes;
//! * `s`: stretch (local x), `sin(pi x / 2L)`; `t`: torsion about local x, `sin(pi x / 2L)`.
//!
//! The elastic coordinates are in metres (bending: `phi_j(L) = +-2`, so a tip deflection of
//! `2 w1`), stretch in metres of tip displacement, torsion in radians of tip twist.
//!
//! Each boom's mass is lumped on `N_SECTIONS` Gauss-Legendre points (exact for the rigid-body
//! moments and, to better than 1e-9, for the products of the shape functions), each carrying
//! translational inertia and the torsional inertia `J_roll / l` of its cross-section. The
//! sections' masses hold `m l^2 / 3` of Table I's J_pitch and J_yaw about the boom's joint; the
//! rest (the cross-section's `J_roll / 2` about its transverse axes) rides on the boom frame's
//! angular velocity, not on the elastic slopes (no bending rotary inertia: engineering beam
//! theory). The tip deflection and slopes
//! (`R_tip = Rz(v'(L)) Ry(-w'(L)) Rx(t)`) are carried into everything outboard, so the mass matrix
//! `M(q)` is the full nonlinear one, including its quadratic dependence on the elastic coordinates.
//!
//! Equations of motion: `M(q) q'' + c(q, q') + D q' + K q = B tau`, `B = [1_6; 0]`, where
//! `c = -f_non` collects the velocity-product inertial forces (Kane's method: `c = sum J_i^T m_i
//! a_i|_{q''=0}` plus the gyroscopic moments). [`Srms::inverse_dynamics`] computes `M q'' + c`
//! without forming `M`: a forward pass carries each frame's velocity and acceleration
//! analytically, a backward pass projects the wrench of everything outboard of each coordinate
//! on that coordinate's axis (the transposed Jacobian applied recursively). The tests check it
//! against `M(q) q''` from the Jacobians plus a central difference of the bodies' velocities
//! along `q'`, and against Lagrange's equations by finite differences of `M`.
//!
//! # Integrator
//!
//! The model's stiffest open-loop mode is about 3000 rad/s (the booms' stretch), and the paper's
//! continuous closed loop adds real poles near -3.2e3 and -3.8e4 rad/s (mu = 0.99). An explicit
//! method would need `h < 2 / 3.8e4 = 53 us` (about 380 000 steps for the 20 s manoeuvre); the
//! implicit midpoint rule is A-stable, second order, symmetric, and conserves the energy of the
//! linear part exactly, so its step is set by accuracy alone: at `h = 1 ms` the 17 rad/s mode's
//! frequency error is `(w h)^2 / 12 = 2.4e-5` and its phase drift over 20 s is 8e-3 rad, and the
//! 3000 rad/s stretch mode (hardly excited by smooth torques) is kept bounded at an apparent
//! 1970 rad/s. (The closed loop's fast real poles are not resolved at 1 ms, only kept stable;
//! Table II's rows still converge at second order with the step, and run at 2 ms:
//! `rtcd_repro::srms::STEP_S`.)
//!
//! The midpoint equations are solved by modified Newton iterations on the midpoint velocity,
//! the Newton matrix being a finite-difference Jacobian of the midpoint residual (model and
//! torque law together, so stiff state feedback is handled) kept in a [`MidpointWorkspace`],
//! improved by Broyden updates and refreshed every 20 steps or when the iteration stalls or
//! diverges. The iteration stops on Hairer and Wanner's estimate of the error left,
//! `rate / (1 - rate) |dx|` with the observed contraction rate, at round-off level. Each
//! residual is one [`Srms::inverse_dynamics`] pass (about 2 us) plus the torque law. The
//! velocity-product forces vary fast in one direction (boom-3 torsion against the wrist, where
//! the gyroscopic coupling to the 15 t payload is large beside the small inertia left when the
//! payload stands still), and the mass matrix with the elastic coordinates, so a stale matrix
//! contracts slowly: in Table II's feedback rows at 2 ms about 4-7 model evaluations a step,
//! 12-13 in the feedforward-only rows (undamped modes), against about 3 iterations with a
//! fresh matrix every step. A step whose Newton iteration fails is split in halves (at most
//! four levels).

// Index loops over fixed-size coordinates read closer to the equations.
#![allow(clippy::needless_range_loop)]

mod coords;
mod dynamics;
mod frames;
mod integrator;
mod inverse_dynamics;
mod kinematics;
mod model;
mod motion;
mod params;
mod quadrature;
mod rotation;
mod shapes;
mod trajectory;

#[cfg(test)]
mod test_support;

pub use coords::{
    rigid_q, Mat3Q, Mat6, Mat6Q, MatQ, Pose, Vec6, VecQ, BOOM_OFFSET, COORD_NAMES, NQ, N_ELASTIC,
    N_JOINTS, N_SECTIONS,
};
pub use integrator::MidpointWorkspace;
pub use kinematics::EeMotion;
pub use model::Srms;
pub use params::{BoomStiffness, LinkProps, PayloadProps, SrmsParams};
pub use rotation::{
    euler321, euler321_rotation, euler_rate_inverse, euler_rate_matrix, p_t, skew, v_cross,
};
pub use trajectory::trajectory37;
