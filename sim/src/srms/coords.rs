//! The generalised coordinates' layout (joints, then each boom's six elastic coordinates) and the
//! fixed-size vectors and matrices sized by it.

use nalgebra::{SMatrix, SVector};

/// Number of joints.
pub const N_JOINTS: usize = 6;
/// Number of elastic coordinates (six per boom).
pub const N_ELASTIC: usize = 12;
/// Number of generalised coordinates.
pub const NQ: usize = 18;
/// Gauss-Legendre points per boom.
pub const N_SECTIONS: usize = 8;
/// Index of the first elastic coordinate of boom 2 (link 2); boom 3 starts at `BOOM_OFFSET + 6`.
pub const BOOM_OFFSET: usize = 6;
/// Names of the 18 coordinates, in order.
pub const COORD_NAMES: [&str; NQ] = [
    "theta1", "theta2", "theta3", "theta4", "theta5", "theta6", "b2_w1", "b2_w2", "b2_v1", "b2_v2",
    "b2_s", "b2_t", "b3_w1", "b3_w2", "b3_v1", "b3_v2", "b3_s", "b3_t",
];

/// Column of the 18 coordinates.
pub type VecQ = SVector<f64, NQ>;
/// 18 x 18 matrix (mass, stiffness).
pub type MatQ = SMatrix<f64, NQ, NQ>;
/// 3 x 18 (translational or rotational Jacobian).
pub type Mat3Q = SMatrix<f64, 3, NQ>;
/// 3 x 6: the joints' columns of a translational or rotational Jacobian.
pub type Mat3J = SMatrix<f64, 3, N_JOINTS>;
/// 6 x 18 (Cartesian Jacobian).
pub type Mat6Q = SMatrix<f64, 6, NQ>;
/// 6 x 6.
pub type Mat6 = SMatrix<f64, 6, 6>;
/// 6-column.
pub type Vec6 = SVector<f64, 6>;

/// End-effector position and 3-2-1 Euler angles `[x, y, z, psi1, psi2, psi3]` (m, rad).
pub type Pose = [f64; 6];

/// The coordinates of the rigid arm at the joints' `v` (angles, rates or accelerations): the
/// elastic ones zero.
pub fn rigid_q(v: &[f64; N_JOINTS]) -> VecQ {
    let mut q = VecQ::zeros();
    q.fixed_rows_mut::<N_JOINTS>(0).copy_from_slice(v);
    q
}
