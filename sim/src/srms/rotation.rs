//! Rotations and the kinematic operators built from them: elementary rotations, 3-2-1 Euler
//! angles and their rate matrix, `P_t` and the velocity-product operator.

use nalgebra::{Matrix3, Vector3};

use super::coords::{Mat6, Vec6};

/// Skew-symmetric cross-product matrix `a^x`.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Below this magnitude (rad) [`sin_cos`] takes the Taylor series: the booms' elastic slopes and
/// twists, which are milliradians, are the most common angles of an evaluation.
const SMALL_ANGLE_RAD: f64 = 1.0 / 32.0;

/// `(sin a, cos a)`. For `|a| < 1/32` the Taylor series to `a^7` and `a^8`, whose truncation
/// (below `a^9 / 9!` and `a^10 / 10!`) is under 1e-18 relative, a quarter of libm's cost;
/// elsewhere the `libm` crate's (musl's kernels: about half the instructions of the system
/// libm's `sincos`, within a unit in its last place).
#[inline(always)]
pub(super) fn sin_cos(a: f64) -> (f64, f64) {
    if a.abs() < SMALL_ANGLE_RAD {
        let a2 = a * a;
        let s = a * (1.0 + a2 * (-1.0 / 6.0 + a2 * (1.0 / 120.0 + a2 * (-1.0 / 5040.0))));
        let c = 1.0 + a2 * (-0.5 + a2 * (1.0 / 24.0 + a2 * (-1.0 / 720.0 + a2 * (1.0 / 40320.0))));
        (s, c)
    } else {
        libm::sincos(a)
    }
}

pub(super) fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = sin_cos(a);
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}
pub(super) fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = sin_cos(a);
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}
pub(super) fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = sin_cos(a);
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

/// `E(psi)^-1` for the 3-2-1 Euler angles `psi` of `rot` ([`euler321`]), from the rotation
/// itself: `psi' = E^-1 w`. `E`'s columns are `z`, `Rz(psi1) y = (-s1, c1, 0)` and
/// `Rz Ry x`, `rot`'s first column `(c1 c2, s1 c2, -s2)`, so `c1 c2 = R00`, `s1 c2 = R10` and
/// the inverse needs no trigonometry: `psi3' = (R00 wx + R10 wy) / c2^2`,
/// `psi2' = (R00 wy - R10 wx) / c2`, `psi1' = wz + s2 psi3'`. Zero at the angles' singularity
/// (`c2 = 0`, `psi2 = +-90 deg`), where `E` has no inverse.
pub fn euler_rate_inverse(rot: &Matrix3<f64>) -> Matrix3<f64> {
    let (r00, r10, s2) = (rot[(0, 0)], rot[(1, 0)], -rot[(2, 0)]);
    let c2_sq = r00 * r00 + r10 * r10;
    if c2_sq == 0.0 {
        return Matrix3::zeros();
    }
    let c2 = c2_sq.sqrt();
    let (a, b) = (r00 / c2_sq, r10 / c2_sq);
    Matrix3::new(s2 * a, s2 * b, 1.0, -r10 / c2, r00 / c2, 0.0, a, b, 0.0)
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
    let (s, c) = sin_cos(angle);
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn small_angles_sin_cos_is_libms_to_rounding() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut worst = 0.0f64;
        let edge = SMALL_ANGLE_RAD * (1.0 - f64::EPSILON);
        let fixed = [0.0, -0.0, 1e-300, 1e-9, -3e-4, edge, -edge];
        for a in fixed.into_iter().chain((0..100_000).map(|_| {
            // Log-uniform magnitudes from 1e-12 up to the threshold, both signs.
            let m = SMALL_ANGLE_RAD * 10f64.powf(-rng.random_range(0.0..10.5));
            if rng.random_bool(0.5) {
                m
            } else {
                -m
            }
        })) {
            let (s, c) = sin_cos(a);
            let (s_ref, c_ref) = a.sin_cos();
            // Within two units in the last place of libm's result.
            let ds = (s - s_ref).abs() / (s_ref.abs() * f64::EPSILON).max(f64::MIN_POSITIVE);
            let dc = (c - c_ref).abs() / f64::EPSILON;
            assert!(
                ds <= 2.0 && dc <= 2.0,
                "a = {a:e}: sin {s:e} vs {s_ref:e}, cos {c} vs {c_ref}"
            );
            worst = worst.max(ds).max(dc);
        }
        assert!(
            worst > 0.0,
            "the Taylor branch was never different from libm: not taken?"
        );
        // Above the threshold the `libm` crate's: within a unit in the last place of the
        // system libm's over the joints' range and beyond.
        for a in
            [SMALL_ANGLE_RAD, -0.5, 2.0, 100.0]
                .into_iter()
                .chain((0..100_000).map(|_| {
                    rng.random_range(-2.0 * std::f64::consts::TAU..2.0 * std::f64::consts::TAU)
                }))
        {
            if a.abs() < SMALL_ANGLE_RAD {
                continue;
            }
            let (s, c) = sin_cos(a);
            let (s_ref, c_ref) = a.sin_cos();
            assert!(
                (s - s_ref).abs() <= f64::EPSILON * s_ref.abs()
                    && (c - c_ref).abs() <= f64::EPSILON * c_ref.abs(),
                "a = {a:e}: sin {s:e} vs {s_ref:e}, cos {c:e} vs {c_ref:e}"
            );
        }
    }

    #[test]
    fn euler_rate_inverse_inverts_the_rate_matrix_of_the_rotations_angles() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..2000 {
            let psi = [
                rng.random_range(-3.1..3.1),
                rng.random_range(-1.55..1.55),
                rng.random_range(-3.1..3.1),
            ];
            let rot = euler321_rotation(&psi);
            let inv = euler_rate_inverse(&rot);
            let e = euler_rate_matrix(&psi);
            let err = (inv * e - Matrix3::identity()).abs().max();
            // E^-1 grows as 1 / cos(psi2): the error is relative to its size.
            let scale = e.try_inverse().unwrap().abs().max();
            assert!(err < 1e-13 * scale, "psi {psi:?}: |E^-1 E - I| = {err:e}");
        }
        // At gimbal lock E is singular and the inverse is zero, as a failed inverse gives.
        let rot = euler321_rotation(&[0.3, std::f64::consts::FRAC_PI_2, -0.2]);
        let mut locked = rot;
        locked[(0, 0)] = 0.0;
        locked[(1, 0)] = 0.0;
        assert_eq!(euler_rate_inverse(&locked), Matrix3::zeros());
    }
}
