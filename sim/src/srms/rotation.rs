//! Rotations and the kinematic operators built from them: elementary rotations, 3-2-1 Euler
//! angles and their rate matrix, `P_t` and the velocity-product operator.

use nalgebra::{Matrix3, Vector3};

use super::coords::{Mat6, Vec6};

/// Skew-symmetric cross-product matrix `a^x`.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

pub(super) fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}
pub(super) fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}
pub(super) fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// 3-2-1 Euler angles `[psi1, psi2, psi3]` of a body-to-inertial rotation
/// `R = Rz(psi1) Ry(psi2) Rx(psi3)` (`C_{N+1,0} = R^T`).
pub fn euler321(r: &Matrix3<f64>) -> [f64; 3] {
    [
        r[(1, 0)].atan2(r[(0, 0)]),
        (-r[(2, 0)]).clamp(-1.0, 1.0).asin(),
        r[(2, 1)].atan2(r[(2, 2)]),
    ]
}

/// The rotation `Rz(psi1) Ry(psi2) Rx(psi3)` (body to inertial) of 3-2-1 Euler angles.
pub fn euler321_rotation(psi: &[f64; 3]) -> Matrix3<f64> {
    rot_z(psi[0]) * rot_y(psi[1]) * rot_x(psi[2])
}

/// `E(psi)`: inertial angular velocity `= E psi'` for 3-2-1 Euler angles.
pub fn euler_rate_matrix(psi: &[f64; 3]) -> Matrix3<f64> {
    let rz = rot_z(psi[0]);
    let ryz = rz * rot_y(psi[1]);
    let mut e = Matrix3::zeros();
    e.set_column(0, &Vector3::z());
    e.set_column(1, &(rz * Vector3::y()));
    e.set_column(2, &(ryz * Vector3::x()));
    e
}

/// `P_t(rho)` of (4): `diag(C, S)`, `C = R^T`, `S = R^T E`, mapping `rho'` to the end-effector's
/// velocity and angular velocity in the end-effector frame.
pub fn p_t(rho: &[f64; 6]) -> Mat6 {
    let rz = rot_z(rho[3]);
    let rzy = rz * rot_y(rho[4]);
    let r = rzy * rot_x(rho[5]);
    // E = [z, Rz y, Rz Ry x] (as euler_rate_matrix), S = R^T E.
    let mut e = Matrix3::zeros();
    e.set_column(0, &Vector3::z());
    e.set_column(1, &rz.column(1));
    e.set_column(2, &rzy.column(0));
    let rt = r.transpose();
    let mut p = Mat6::zeros();
    p.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    p.fixed_view_mut::<3, 3>(3, 3).copy_from(&(rt * e));
    p
}

/// The velocity-product operator `v^(x)` of (5) for `v = [v; w]`: `[w^x, 0; v^x, w^x]`.
pub fn v_cross(v: &Vec6) -> Mat6 {
    let lin = Vector3::new(v[0], v[1], v[2]);
    let ang = Vector3::new(v[3], v[4], v[5]);
    let mut m = Mat6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&skew(&ang));
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&skew(&lin));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&skew(&ang));
    m
}

/// `R * rot_axis(angle)` for a local axis 0 (x), 1 (y), 2 (z): two columns mixed.
#[inline(always)]
pub(super) fn rotate_about(rot: &Matrix3<f64>, axis: usize, angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    let mut out = *rot;
    if angle == 0.0 {
        return out;
    }
    let (i, j) = match axis {
        0 => (1, 2),
        1 => (2, 0),
        _ => (0, 1),
    };
    // Rx: [c1, c2] -> [c c1 + s c2, -s c1 + c c2]; Ry (cyclic: z, x); Rz (x, y).
    let ci = rot.column(i).into_owned();
    let cj = rot.column(j).into_owned();
    out.set_column(i, &(ci * c + cj * s));
    out.set_column(j, &(cj * c - ci * s));
    out
}
