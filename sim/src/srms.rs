//! The Shuttle Remote Manipulator System (SRMS) with a massive payload: the "exact" nonlinear
//! model (1) of Damaren, "Approximate Inverse Dynamics and Passive Feedback for Flexible
//! Manipulators with Large Payloads", reconstructed as in `shared/specs/srms.md`.
//!
//! # Model
//!
//! Six revolute joints (shoulder yaw z, shoulder pitch y, elbow pitch y, wrist pitch y, wrist yaw z,
//! wrist roll x, axes at the home pose theta = 0 where the arm lies straight along x, z up), the base
//! fixed. Links 1, 4, 5, 6 are rigid (uniform rods, inertia of Table I about the inboard joint);
//! links 2 and 3 (the booms) are flexible with six clamped-free assumed modes each; the rigid payload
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
//! translational inertia and the torsional inertia `J_roll / l` of its cross-section (no bending
//! rotary inertia: engineering beam theory). The tip deflection and slopes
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

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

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
/// 6 x 18 (Cartesian Jacobian).
pub type Mat6Q = SMatrix<f64, 6, NQ>;
/// 6 x 6.
pub type Mat6 = SMatrix<f64, 6, 6>;
/// 6-column.
pub type Vec6 = SVector<f64, 6>;

const BETA_L: [f64; 2] = [1.875_104_068_711_961, 4.694_091_132_974_175];

/// A link's Table I properties (inertia about the inboard joint; roll about the link axis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkProps {
    pub length_m: f64,
    pub mass_kg: f64,
    pub j_roll_kgm2: f64,
    pub j_pitch_kgm2: f64,
    pub j_yaw_kgm2: f64,
}

/// A boom's stiffnesses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoomStiffness {
    pub ei_nm2: f64,
    pub gj_nm2: f64,
    pub ea_n: f64,
}

/// The rigid payload (inertia about the end-effector frame, before `payload_scale`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PayloadProps {
    pub mass_kg: f64,
    /// Centre of mass along the end-effector roll axis.
    pub cm_offset_m: f64,
    pub j_roll_kgm2: f64,
    pub j_pitch_kgm2: f64,
    pub j_yaw_kgm2: f64,
}

/// All the model's parameters. `Default` is Table I of the paper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SrmsParams {
    pub links: [LinkProps; 6],
    pub payload: PayloadProps,
    /// Stiffnesses of link 2 and link 3.
    pub booms: [BoomStiffness; 2],
    /// Multiplies the payload's mass and inertia (the paper's beta_t, or 10 for `M_t -> 10 M_t`).
    pub payload_scale: f64,
    /// Stiffness-proportional structural damping `D_ee = c K_ee` (s); 0 as in the paper.
    pub stiffness_damping_s: f64,
}

impl Default for SrmsParams {
    fn default() -> Self {
        let l = |length_m, mass_kg, j_roll_kgm2, j_pitch_kgm2: f64| LinkProps {
            length_m,
            mass_kg,
            j_roll_kgm2,
            j_pitch_kgm2,
            j_yaw_kgm2: j_pitch_kgm2,
        };
        SrmsParams {
            links: [
                l(0.9, 95.0, 0.2, 25.75),
                l(6.4, 138.0, 0.4, 1884.36),
                l(7.0, 85.0, 0.4, 1388.53),
                l(0.5, 8.0, 0.2, 0.76),
                l(0.8, 44.0, 0.2, 9.49),
                l(0.6, 41.0, 0.2, 5.02),
            ],
            payload: PayloadProps {
                mass_kg: 15_000.0,
                cm_offset_m: 5.0,
                j_roll_kgm2: 30_000.0,
                j_pitch_kgm2: 515_000.0,
                j_yaw_kgm2: 515_000.0,
            },
            booms: [
                BoomStiffness {
                    ei_nm2: 4.046e6,
                    gj_nm2: 2.040e6,
                    ea_n: 2.790e9,
                },
                BoomStiffness {
                    ei_nm2: 2.812e6,
                    gj_nm2: 1.417e6,
                    ea_n: 1.194e9,
                },
            ],
            payload_scale: 1.0,
            stiffness_damping_s: 0.0,
        }
    }
}

impl SrmsParams {
    /// Table I with the payload's mass and inertia multiplied by `scale`.
    pub fn with_payload_scale(scale: f64) -> Self {
        SrmsParams {
            payload_scale: scale,
            ..Default::default()
        }
    }

    /// The payload mass matrix `M_t` (7) about the end-effector frame, in that frame, with the
    /// scale applied: `[m 1, -c^x; c^x, J]`, `c = m cm_offset e1`.
    pub fn payload_mass_matrix(&self) -> Mat6 {
        let p = &self.payload;
        let s = self.payload_scale;
        let m = p.mass_kg * s;
        let c = Vector3::new(m * p.cm_offset_m, 0.0, 0.0);
        let mut mt = Mat6::zeros();
        mt.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * m));
        mt.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(&c)));
        mt.fixed_view_mut::<3, 3>(3, 0).copy_from(&skew(&c));
        mt.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&Matrix3::from_diagonal(&Vector3::new(
                p.j_roll_kgm2 * s,
                p.j_pitch_kgm2 * s,
                p.j_yaw_kgm2 * s,
            )));
        mt
    }

    fn validate(&self) -> Result<(), String> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        for (i, l) in self.links.iter().enumerate() {
            if !(pos(l.length_m)
                && pos(l.mass_kg)
                && l.j_roll_kgm2.is_finite()
                && l.j_roll_kgm2 >= 0.0)
            {
                return Err(format!(
                    "link {}: length, mass must be > 0 and J_roll >= 0",
                    i + 1
                ));
            }
            let rod = l.mass_kg * l.length_m * l.length_m / 4.0;
            if i != 1 && i != 2 && (l.j_pitch_kgm2 < rod || l.j_yaw_kgm2 < rod) {
                return Err(format!(
                    "link {}: J_pitch and J_yaw about the joint must be at least m l^2 / 4",
                    i + 1
                ));
            }
        }
        let p = &self.payload;
        if !(pos(p.mass_kg) && p.cm_offset_m.is_finite() && pos(p.j_roll_kgm2)) {
            return Err("payload: mass and J_roll must be > 0, offset finite".into());
        }
        let md2 = p.mass_kg * p.cm_offset_m * p.cm_offset_m;
        if p.j_pitch_kgm2 <= md2 || p.j_yaw_kgm2 <= md2 {
            return Err(
                "payload: J_pitch and J_yaw about the end-effector must exceed m d^2".into(),
            );
        }
        for (i, b) in self.booms.iter().enumerate() {
            if !(pos(b.ei_nm2) && pos(b.gj_nm2) && pos(b.ea_n)) {
                return Err(format!("boom {}: EI, GJ, EA must be > 0", i + 2));
            }
        }
        if !pos(self.payload_scale) {
            return Err(format!(
                "payload_scale must be > 0, got {}",
                self.payload_scale
            ));
        }
        if !(self.stiffness_damping_s.is_finite() && self.stiffness_damping_s >= 0.0) {
            return Err("stiffness_damping_s must be >= 0".into());
        }
        Ok(())
    }
}

/// Skew-symmetric cross-product matrix `a^x`.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}
fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}
fn rot_z(a: f64) -> Matrix3<f64> {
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

/// Clamped-free bending mode `j` (0 or 1) of a beam of length `l`: value and slope at `x`.
fn bending_mode(j: usize, l: f64, x: f64) -> (f64, f64) {
    let b = BETA_L[j] / l;
    let bl = BETA_L[j];
    let s = (bl.cosh() + bl.cos()) / (bl.sinh() + bl.sin());
    let bx = b * x;
    let phi = bx.cosh() - bx.cos() - s * (bx.sinh() - bx.sin());
    let dphi = b * (bx.sinh() + bx.sin() - s * (bx.cosh() - bx.cos()));
    (phi, dphi)
}

/// Gauss-Legendre nodes and weights on [-1, 1].
fn gauss_legendre<const N: usize>() -> ([f64; N], [f64; N]) {
    let mut xs = [0.0; N];
    let mut ws = [0.0; N];
    let n = N as f64;
    for i in 0..N {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=N {
                let kf = k as f64;
                let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
                p0 = p1;
                p1 = p2;
            }
            dp = n * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-15 {
                break;
            }
        }
        xs[i] = x;
        ws[i] = 2.0 / ((1.0 - x * x) * dp * dp);
    }
    (xs, ws)
}

/// First-order "tangent" of a frame: a full Jacobian (3 x 18) or one directional derivative (3).
trait Tangent: Copy {
    fn zero() -> Self;
    /// `self += v * dir[col]` (for a Jacobian: column `col` += `v`).
    fn add_dir(&mut self, col: usize, v: &Vector3<f64>, dir: &VecQ);
    /// `self - a x other`.
    fn sub_cross(&self, a: &Vector3<f64>, other: &Self) -> Self;
}

impl Tangent for Mat3Q {
    fn zero() -> Self {
        Mat3Q::zeros()
    }
    fn add_dir(&mut self, col: usize, v: &Vector3<f64>, _dir: &VecQ) {
        let mut c = self.column_mut(col);
        c += v;
    }
    fn sub_cross(&self, a: &Vector3<f64>, other: &Self) -> Self {
        self - skew(a) * other
    }
}

impl Tangent for Vector3<f64> {
    fn zero() -> Self {
        Vector3::zeros()
    }
    fn add_dir(&mut self, col: usize, v: &Vector3<f64>, dir: &VecQ) {
        *self += v * dir[col];
    }
    fn sub_cross(&self, a: &Vector3<f64>, other: &Self) -> Self {
        self - a.cross(other)
    }
}

/// A frame: rotation (body to inertial), origin, and tangents of origin (`tv`) and attitude
/// (`tw`, inertial angular), both in inertial components.
#[derive(Clone, Copy)]
struct Fr<T: Tangent> {
    rot: Matrix3<f64>,
    r: Vector3<f64>,
    tv: T,
    tw: T,
}

impl<T: Tangent> Fr<T> {
    fn base() -> Self {
        Fr {
            rot: Matrix3::identity(),
            r: Vector3::zeros(),
            tv: T::zero(),
            tw: T::zero(),
        }
    }
    fn revolute(&self, axis: &Vector3<f64>, angle: f64, col: usize, dir: &VecQ) -> Self {
        let r_rel = match (axis.x != 0.0, axis.y != 0.0) {
            (true, _) => rot_x(angle),
            (_, true) => rot_y(angle),
            _ => rot_z(angle),
        };
        let mut tw = self.tw;
        tw.add_dir(col, &(self.rot * axis), dir);
        Fr {
            rot: self.rot * r_rel,
            r: self.r,
            tv: self.tv,
            tw,
        }
    }
    fn offset_x(&self, d: f64) -> Self {
        let dw = self.rot.column(0) * d;
        Fr {
            rot: self.rot,
            r: self.r + dw,
            tv: self.tv.sub_cross(&dw, &self.tw),
            tw: self.tw,
        }
    }
}

/// A boom section: lumped mass and torsional inertia.
#[derive(Clone, Copy)]
struct Sec<T: Tangent> {
    n: Vector3<f64>,
    tv: T,
    tw: T,
}

#[derive(Clone, Copy)]
struct Kin<T: Tangent> {
    /// Centre-of-mass frames of link 1, 4, 5, 6 and the payload.
    bodies: [Fr<T>; 5],
    sections: [[Sec<T>; N_SECTIONS]; 2],
    ee: Fr<T>,
}

#[derive(Clone, Copy, Debug)]
struct BoomData {
    length_m: f64,
    /// Per section: position along the boom, mass, torsional inertia, phi1, phi2, sin(pi x / 2L).
    x: [f64; N_SECTIONS],
    m: [f64; N_SECTIONS],
    j: [f64; N_SECTIONS],
    shape: [[f64; 3]; N_SECTIONS],
    /// phi1(L), phi2(L), phi1'(L), phi2'(L).
    tip: [f64; 4],
}

/// The SRMS model. Construct once with [`Srms::new`]; every method afterwards is heap-free.
#[derive(Clone, Copy, Debug)]
pub struct Srms {
    params: SrmsParams,
    booms: [BoomData; 2],
    /// Centre-of-mass inertia of link 1, 4, 5, 6 and the payload, in their frames.
    body_mass: [f64; 5],
    body_j: [Matrix3<f64>; 5],
    body_cm: [f64; 5],
    k: MatQ,
    d: MatQ,
    /// Diagonals of `K` and `D` (both diagonal).
    k_diag: VecQ,
    d_diag: VecQ,
}

const LINK_OF_BODY: [usize; 4] = [0, 3, 4, 5];

/// End-effector position and 3-2-1 Euler angles `[x, y, z, psi1, psi2, psi3]` (m, rad).
pub type Pose = [f64; 6];

impl Srms {
    /// Builds the model; a one-line error on invalid parameters.
    pub fn new(params: SrmsParams) -> Result<Self, String> {
        params.validate()?;
        let (gx, gw) = gauss_legendre::<N_SECTIONS>();
        let mut booms = [BoomData {
            length_m: 0.0,
            x: [0.0; N_SECTIONS],
            m: [0.0; N_SECTIONS],
            j: [0.0; N_SECTIONS],
            shape: [[0.0; 3]; N_SECTIONS],
            tip: [0.0; 4],
        }; 2];
        let mut k = MatQ::zeros();
        for (b, boom) in booms.iter_mut().enumerate() {
            let link = &params.links[b + 1];
            let l = link.length_m;
            boom.length_m = l;
            for i in 0..N_SECTIONS {
                let x = 0.5 * l * (gx[i] + 1.0);
                let w = 0.5 * l * gw[i];
                boom.x[i] = x;
                boom.m[i] = link.mass_kg / l * w;
                boom.j[i] = link.j_roll_kgm2 / l * w;
                boom.shape[i] = [
                    bending_mode(0, l, x).0,
                    bending_mode(1, l, x).0,
                    (std::f64::consts::PI * x / (2.0 * l)).sin(),
                ];
            }
            let (p1, d1) = bending_mode(0, l, l);
            let (p2, d2) = bending_mode(1, l, l);
            boom.tip = [p1, p2, d1, d2];
            let st = &params.booms[b];
            let o = BOOM_OFFSET + 6 * b;
            let kb = |j: usize| st.ei_nm2 * (BETA_L[j] / l).powi(4) * l;
            let axial = (std::f64::consts::PI / (2.0 * l)).powi(2) * l / 2.0;
            k[(o, o)] = kb(0);
            k[(o + 1, o + 1)] = kb(1);
            k[(o + 2, o + 2)] = kb(0);
            k[(o + 3, o + 3)] = kb(1);
            k[(o + 4, o + 4)] = st.ea_n * axial;
            k[(o + 5, o + 5)] = st.gj_nm2 * axial;
        }
        let mut body_mass = [0.0; 5];
        let mut body_j = [Matrix3::zeros(); 5];
        let mut body_cm = [0.0; 5];
        for (bi, &li) in LINK_OF_BODY.iter().enumerate() {
            let l = &params.links[li];
            let md2 = l.mass_kg * l.length_m * l.length_m / 4.0;
            body_mass[bi] = l.mass_kg;
            body_cm[bi] = l.length_m / 2.0;
            body_j[bi] = Matrix3::from_diagonal(&Vector3::new(
                l.j_roll_kgm2,
                l.j_pitch_kgm2 - md2,
                l.j_yaw_kgm2 - md2,
            ));
        }
        let p = &params.payload;
        let s = params.payload_scale;
        let md2 = p.mass_kg * p.cm_offset_m * p.cm_offset_m;
        body_mass[4] = p.mass_kg * s;
        body_cm[4] = p.cm_offset_m;
        body_j[4] = Matrix3::from_diagonal(&Vector3::new(
            p.j_roll_kgm2 * s,
            (p.j_pitch_kgm2 - md2) * s,
            (p.j_yaw_kgm2 - md2) * s,
        ));
        let d = k * params.stiffness_damping_s;
        let k_diag = k.diagonal();
        let d_diag = d.diagonal();
        Ok(Srms {
            params,
            booms,
            body_mass,
            body_j,
            body_cm,
            k,
            d,
            k_diag,
            d_diag,
        })
    }

    /// The parameters the model was built from.
    pub fn params(&self) -> &SrmsParams {
        &self.params
    }

    /// The stiffness matrix `K = diag(0, K_ee)` (constant).
    pub fn stiffness(&self) -> &MatQ {
        &self.k
    }

    /// The damping matrix `D = diag(0, D_ee)` (constant).
    pub fn damping(&self) -> &MatQ {
        &self.d
    }

    fn boom<T: Tangent>(
        &self,
        root: &Fr<T>,
        b: usize,
        q: &VecQ,
        dir: &VecQ,
        secs: Option<&mut [Sec<T>; N_SECTIONS]>,
    ) -> Fr<T> {
        let bd = &self.booms[b];
        let o = BOOM_OFFSET + 6 * b;
        let (qw1, qw2, qv1, qv2, qs, qt) = (q[o], q[o + 1], q[o + 2], q[o + 3], q[o + 4], q[o + 5]);
        let e1 = root.rot.column(0).into_owned();
        let e2 = root.rot.column(1).into_owned();
        let e3 = root.rot.column(2).into_owned();
        if let Some(secs) = secs {
            for i in 0..N_SECTIONS {
                let [f1, f2, ps] = bd.shape[i];
                let p = Vector3::new(bd.x[i] + ps * qs, f1 * qv1 + f2 * qv2, f1 * qw1 + f2 * qw2);
                let dw = root.rot * p;
                let mut tv = root.tv.sub_cross(&dw, &root.tw);
                tv.add_dir(o, &(e3 * f1), dir);
                tv.add_dir(o + 1, &(e3 * f2), dir);
                tv.add_dir(o + 2, &(e2 * f1), dir);
                tv.add_dir(o + 3, &(e2 * f2), dir);
                tv.add_dir(o + 4, &(e1 * ps), dir);
                let mut tw = root.tw;
                tw.add_dir(o + 5, &(e1 * ps), dir);
                secs[i] = Sec { n: e1, tv, tw };
            }
        }
        let [f1, f2, d1, d2] = bd.tip;
        let p = Vector3::new(bd.length_m + qs, f1 * qv1 + f2 * qv2, f1 * qw1 + f2 * qw2);
        let alpha = d1 * qv1 + d2 * qv2;
        let beta = -(d1 * qw1 + d2 * qw2);
        let rz = rot_z(alpha);
        let rzy = rz * rot_y(beta);
        let dw = root.rot * p;
        let mut tv = root.tv.sub_cross(&dw, &root.tw);
        tv.add_dir(o, &(e3 * f1), dir);
        tv.add_dir(o + 1, &(e3 * f2), dir);
        tv.add_dir(o + 2, &(e2 * f1), dir);
        tv.add_dir(o + 3, &(e2 * f2), dir);
        tv.add_dir(o + 4, &e1, dir);
        let mut tw = root.tw;
        let ay = root.rot * (rz * Vector3::y());
        let ax = root.rot * (rzy * Vector3::x());
        tw.add_dir(o, &(-ay * d1), dir);
        tw.add_dir(o + 1, &(-ay * d2), dir);
        tw.add_dir(o + 2, &(e3 * d1), dir);
        tw.add_dir(o + 3, &(e3 * d2), dir);
        tw.add_dir(o + 5, &ax, dir);
        Fr {
            rot: root.rot * rzy * rot_x(qt),
            r: root.r + dw,
            tv,
            tw,
        }
    }

    /// Propagates frames along the chain; `full` also fills the mass-carrying bodies and sections.
    fn propagate<T: Tangent>(&self, q: &VecQ, dir: &VecQ, out: &mut Kin<T>, full: bool) {
        let x = Vector3::x();
        let y = Vector3::y();
        let z = Vector3::z();
        let ls = &self.params.links;
        let f1 = Fr::<T>::base().revolute(&z, q[0], 0, dir);
        if full {
            out.bodies[0] = f1.offset_x(self.body_cm[0]);
        }
        let f2 = f1.offset_x(ls[0].length_m).revolute(&y, q[1], 1, dir);
        let t2 = self.boom(&f2, 0, q, dir, full.then_some(&mut out.sections[0]));
        let f3 = t2.revolute(&y, q[2], 2, dir);
        let t3 = self.boom(&f3, 1, q, dir, full.then_some(&mut out.sections[1]));
        let f4 = t3.revolute(&y, q[3], 3, dir);
        let f5 = f4.offset_x(ls[3].length_m).revolute(&z, q[4], 4, dir);
        let f6 = f5.offset_x(ls[4].length_m).revolute(&x, q[5], 5, dir);
        let ee = f6.offset_x(ls[5].length_m);
        if full {
            out.bodies[1] = f4.offset_x(self.body_cm[1]);
            out.bodies[2] = f5.offset_x(self.body_cm[2]);
            out.bodies[3] = f6.offset_x(self.body_cm[3]);
            out.bodies[4] = ee.offset_x(self.body_cm[4]);
        }
        out.ee = ee;
    }

    /// The end-effector frame alone (no mass-carrying bodies): the cheap path for kinematics.
    fn ee_frame<T: Tangent>(&self, q: &VecQ, dir: &VecQ) -> Fr<T> {
        let x = Vector3::x();
        let y = Vector3::y();
        let z = Vector3::z();
        let ls = &self.params.links;
        let f1 = Fr::<T>::base().revolute(&z, q[0], 0, dir);
        let f2 = f1.offset_x(ls[0].length_m).revolute(&y, q[1], 1, dir);
        let t2 = self.boom(&f2, 0, q, dir, None);
        let f3 = t2.revolute(&y, q[2], 2, dir);
        let t3 = self.boom(&f3, 1, q, dir, None);
        let f4 = t3.revolute(&y, q[3], 3, dir);
        let f5 = f4.offset_x(ls[3].length_m).revolute(&z, q[4], 4, dir);
        let f6 = f5.offset_x(ls[4].length_m).revolute(&x, q[5], 5, dir);
        f6.offset_x(ls[5].length_m)
    }

    fn kin_empty<T: Tangent>() -> Kin<T> {
        let s = Sec {
            n: Vector3::zeros(),
            tv: T::zero(),
            tw: T::zero(),
        };
        Kin {
            bodies: [Fr::base(); 5],
            sections: [[s; N_SECTIONS]; 2],
            ee: Fr::base(),
        }
    }

    /// The mass matrix `M(q)` (symmetric positive definite).
    pub fn mass_matrix(&self, q: &VecQ) -> MatQ {
        let mut kin = Self::kin_empty::<Mat3Q>();
        self.propagate(q, q, &mut kin, true);
        self.mass_from_kin(&kin)
    }

    fn mass_from_kin(&self, kin: &Kin<Mat3Q>) -> MatQ {
        let mut m = MatQ::zeros();
        for (bi, b) in kin.bodies.iter().enumerate() {
            let ji = b.rot * self.body_j[bi] * b.rot.transpose();
            m += b.tv.tr_mul(&b.tv) * self.body_mass[bi] + b.tw.tr_mul(&(ji * b.tw));
        }
        for (bd, secs) in self.booms.iter().zip(kin.sections.iter()) {
            for (i, s) in secs.iter().enumerate() {
                let g = s.n.transpose() * s.tw;
                m += s.tv.tr_mul(&s.tv) * bd.m[i] + g.tr_mul(&g) * bd.j[i];
            }
        }
        m
    }

    /// The velocity-product forces `c(q, q')` (`= -f_non`) of `M q'' + c + D q' + K q = B tau`,
    /// given the Jacobian kinematics at `q`.
    #[cfg(test)]
    fn bias_from_kin(&self, kin: &Kin<Mat3Q>, q: &VecQ, qd: &VecQ) -> VecQ {
        let vmax = qd.amax();
        let mut c = VecQ::zeros();
        if vmax == 0.0 || !vmax.is_finite() {
            return c;
        }
        let delta = 1e-5 / vmax;
        let mut kp = Self::kin_empty::<Vector3<f64>>();
        let mut km = Self::kin_empty::<Vector3<f64>>();
        self.propagate(&(q + qd * delta), qd, &mut kp, true);
        self.propagate(&(q - qd * delta), qd, &mut km, true);
        let inv = 0.5 / delta;
        for bi in 0..5 {
            let b = &kin.bodies[bi];
            let a = (kp.bodies[bi].tv - km.bodies[bi].tv) * inv;
            let al = (kp.bodies[bi].tw - km.bodies[bi].tw) * inv;
            let w = b.tw * qd;
            let ji = b.rot * self.body_j[bi] * b.rot.transpose();
            let f = a * self.body_mass[bi];
            let n = ji * al + w.cross(&(ji * w));
            c += b.tv.tr_mul(&f) + b.tw.tr_mul(&n);
        }
        for bb in 0..2 {
            let bd = &self.booms[bb];
            for i in 0..N_SECTIONS {
                let s = &kin.sections[bb][i];
                let a = (kp.sections[bb][i].tv - km.sections[bb][i].tv) * inv;
                let al = (kp.sections[bb][i].tw - km.sections[bb][i].tw) * inv;
                let w = s.tw * qd;
                let f = a * bd.m[i];
                let n = (s.n * s.n.dot(&al) + w.cross(&s.n) * s.n.dot(&w)) * bd.j[i];
                c += s.tv.tr_mul(&f) + s.tw.tr_mul(&n);
            }
        }
        c
    }

    /// The velocity-product forces `c(q, q')` (`= -f_non` of (1)): [`Srms::inverse_dynamics`]
    /// at `q'' = 0` (analytic).
    pub fn bias_forces(&self, q: &VecQ, qd: &VecQ) -> VecQ {
        self.inverse_dynamics(q, qd, &VecQ::zeros())
    }

    /// The velocity-product forces by central differences of the bodies' Jacobian velocities
    /// along `q'` (the original formulation): the reference the analytic pass is tested against.
    #[cfg(test)]
    fn bias_forces_fd(&self, q: &VecQ, qd: &VecQ) -> VecQ {
        let mut kin = Self::kin_empty::<Mat3Q>();
        self.propagate(q, q, &mut kin, true);
        self.bias_from_kin(&kin, q, qd)
    }

    /// `M(q)` and the generalised force `B tau - c - D q' - K q` at `(q, q')`.
    pub fn dynamics(&self, q: &VecQ, qd: &VecQ, tau: &[f64; 6]) -> (MatQ, VecQ) {
        let m = self.mass_matrix(q);
        let mut f = -self.bias_forces(q, qd) - self.d * qd - self.k * q;
        for i in 0..6 {
            f[i] += tau[i];
        }
        (m, f)
    }

    /// The accelerations `q''` at `(q, q', tau)`.
    pub fn acceleration(&self, q: &VecQ, qd: &VecQ, tau: &[f64; 6]) -> Result<VecQ, String> {
        let (m, f) = self.dynamics(q, qd, tau);
        m.cholesky()
            .map(|c| c.solve(&f))
            .ok_or_else(|| "mass matrix not positive definite".to_string())
    }

    /// The Hamiltonian `H0 = 1/2 q'^T M q' + 1/2 q_e^T K_ee q_e` of (2).
    pub fn hamiltonian(&self, q: &VecQ, qd: &VecQ) -> f64 {
        0.5 * (qd.dot(&(self.mass_matrix(q) * qd)) + q.dot(&(self.k * q)))
    }

    /// End-effector position (m) and 3-2-1 Euler angles (rad) at `q`.
    pub fn ee_pose(&self, q: &VecQ) -> Pose {
        let ee = self.ee_frame::<Vector3<f64>>(q, q);
        pose_of(&ee.rot, &ee.r)
    }

    /// End-effector pose, its Cartesian Jacobian `rho' = J q'` (6 x 18: `[J_theta, J_e]` of (3)),
    /// and the end-effector rotation matrix (body to inertial).
    pub fn ee_jacobian(&self, q: &VecQ) -> (Pose, Mat6Q, Matrix3<f64>) {
        let kin_ee = self.ee_frame::<Mat3Q>(q, q);
        let pose = pose_of(&kin_ee.rot, &kin_ee.r);
        let e = euler_rate_matrix(&[pose[3], pose[4], pose[5]]);
        let einv = e.try_inverse().unwrap_or_else(Matrix3::zeros);
        let mut j = Mat6Q::zeros();
        j.fixed_view_mut::<3, NQ>(0, 0).copy_from(&kin_ee.tv);
        j.fixed_view_mut::<3, NQ>(3, 0)
            .copy_from(&(einv * kin_ee.tw));
        (pose, j, kin_ee.rot)
    }

    /// End-effector pose and rates `(rho, rho')` at `(q, q')`.
    pub fn ee_state(&self, q: &VecQ, qd: &VecQ) -> (Pose, Pose) {
        let ee = self.ee_frame::<Vector3<f64>>(q, qd);
        let pose = pose_of(&ee.rot, &ee.r);
        let e = euler_rate_matrix(&[pose[3], pose[4], pose[5]]);
        let psid = e.try_inverse().unwrap_or_else(Matrix3::zeros) * ee.tw;
        let v = ee.tv;
        (pose, [v.x, v.y, v.z, psid.x, psid.y, psid.z])
    }

    /// End-effector pose, Cartesian Jacobian (as [`Srms::ee_jacobian`]) and body-frame Jacobian
    /// (as [`Srms::ee_body_jacobian`]) from one pass.
    pub fn ee_jacobians(&self, q: &VecQ) -> (Pose, Mat6Q, Mat6Q) {
        let kin_ee = self.ee_frame::<Mat3Q>(q, q);
        let pose = pose_of(&kin_ee.rot, &kin_ee.r);
        let e = euler_rate_matrix(&[pose[3], pose[4], pose[5]]);
        let einv = e.try_inverse().unwrap_or_else(Matrix3::zeros);
        let rt = kin_ee.rot.transpose();
        let mut j = Mat6Q::zeros();
        j.fixed_view_mut::<3, NQ>(0, 0).copy_from(&kin_ee.tv);
        j.fixed_view_mut::<3, NQ>(3, 0)
            .copy_from(&(einv * kin_ee.tw));
        let mut jb = Mat6Q::zeros();
        jb.fixed_view_mut::<3, NQ>(0, 0)
            .copy_from(&(rt * kin_ee.tv));
        jb.fixed_view_mut::<3, NQ>(3, 0)
            .copy_from(&(rt * kin_ee.tw));
        (pose, j, jb)
    }

    /// The end-effector's body-frame velocity Jacobian `[C Jv; C Jw]` (6 x 18, `C = R^T`):
    /// `v_t = J_hat q'` of (4).
    pub fn ee_body_jacobian(&self, q: &VecQ) -> (Pose, Mat6Q) {
        let kin_ee = self.ee_frame::<Mat3Q>(q, q);
        let pose = pose_of(&kin_ee.rot, &kin_ee.r);
        let rt = kin_ee.rot.transpose();
        let mut j = Mat6Q::zeros();
        j.fixed_view_mut::<3, NQ>(0, 0).copy_from(&(rt * kin_ee.tv));
        j.fixed_view_mut::<3, NQ>(3, 0).copy_from(&(rt * kin_ee.tw));
        (pose, j)
    }

    /// One implicit-midpoint step of length `h_s` from `(t, q, qd)`, updating `q`, `qd` in place.
    ///
    /// `torque(t, q, qd)` is evaluated at the midpoint (pass a closure returning a held value for a
    /// zero-order hold); it may be state feedback, whose stiffness and damping then enter the
    /// Newton matrix. The Newton matrix (a finite-difference Jacobian of the midpoint residual,
    /// including `torque`) lives in `ws` and is reused across steps, refreshed when the
    /// iteration converges slowly or every `ws.refresh_every` steps. Returns the number of model
    /// evaluations, or a one-line error if the iteration does not converge.
    pub fn step_midpoint<F>(
        &self,
        ws: &mut MidpointWorkspace,
        t: f64,
        h_s: f64,
        q: &mut VecQ,
        qd: &mut VecQ,
        mut torque: F,
    ) -> Result<usize, String>
    where
        F: FnMut(f64, &VecQ, &VecQ) -> [f64; 6],
    {
        if !(h_s.is_finite() && h_s > 0.0) {
            return Err(format!("step must be > 0, got {h_s}"));
        }
        // Failures inside are static messages: a step that recovers by splitting allocates
        // nothing (the plant process steps in real time).
        self.step_split(ws, t, h_s, q, qd, &mut torque, 0)
            .map_err(|e| e.to_string())
    }

    /// [`Srms::step_midpoint`] with the torque behind a trait object: not generic, so it is
    /// compiled (and optimised) in this crate whatever the caller's profile (the plant process
    /// integrates in real time, also in debug builds).
    #[allow(clippy::too_many_arguments)]
    pub fn step_midpoint_dyn(
        &self,
        ws: &mut MidpointWorkspace,
        t: f64,
        h_s: f64,
        q: &mut VecQ,
        qd: &mut VecQ,
        torque: &mut dyn FnMut(f64, &VecQ, &VecQ) -> [f64; 6],
    ) -> Result<usize, String> {
        self.step_midpoint(ws, t, h_s, q, qd, torque)
    }

    /// A step, split into two halves (recursively, at most 4 levels) where Newton fails.
    #[allow(clippy::too_many_arguments)]
    fn step_split<F>(
        &self,
        ws: &mut MidpointWorkspace,
        t: f64,
        h_s: f64,
        q: &mut VecQ,
        qd: &mut VecQ,
        torque: &mut F,
        depth: usize,
    ) -> Result<usize, &'static str>
    where
        F: FnMut(f64, &VecQ, &VecQ) -> [f64; 6],
    {
        let (q0, v0) = (*q, *qd);
        match self.step_once(ws, t, h_s, q, qd, &mut *torque) {
            Ok(n) => Ok(n),
            Err(e) if depth >= 4 => Err(e),
            Err(_) => {
                *q = q0;
                *qd = v0;
                ws.splits += 1;
                let a = self.step_split(ws, t, 0.5 * h_s, q, qd, torque, depth + 1)?;
                let b = self.step_split(ws, t + 0.5 * h_s, 0.5 * h_s, q, qd, torque, depth + 1)?;
                Ok(a + b)
            }
        }
    }

    fn step_once<F>(
        &self,
        ws: &mut MidpointWorkspace,
        t: f64,
        h_s: f64,
        q: &mut VecQ,
        qd: &mut VecQ,
        mut torque: F,
    ) -> Result<usize, &'static str>
    where
        F: FnMut(f64, &VecQ, &VecQ) -> [f64; 6],
    {
        if ws.last_h != h_s {
            ws.lu = None;
            ws.last_dv = VecQ::zeros();
            ws.last_h = h_s;
        }
        let tm = t + 0.5 * h_s;
        let v0 = *qd;
        let q0 = *q;
        // M (x - v0) - h/2 (B tau - c - D x - K q_m) = h/2 (M q'' + c + D x + K q_m - B tau) with
        // q'' = 2 (x - v0) / h: one inverse-dynamics pass, M never formed.
        let mut residual = |x: &VecQ| {
            let qm = q0 + x * (0.5 * h_s);
            let tau = torque(tm, &qm, x);
            let qdd = (x - v0) * (2.0 / h_s);
            let mut g = self.inverse_dynamics(&qm, x, &qdd);
            for i in BOOM_OFFSET..NQ {
                g[i] += self.k_diag[i] * qm[i] + self.d_diag[i] * x[i];
            }
            for i in 0..N_JOINTS {
                g[i] -= tau[i];
            }
            g * (0.5 * h_s)
        };
        // Predictor: the previous step's velocity change.
        let x_pred = v0 + ws.last_dv * 0.5;
        let mut x = x_pred;
        let mut evals = 0;
        let mut refreshed = false;
        let mut last_dx = f64::INFINITY;
        // The previous iterate's step and residual, for Broyden's update of the inverse.
        let mut prev: Option<(VecQ, VecQ)> = None;
        ws.steps_since_refresh += 1;
        let mut it = 0;
        while it < 40 {
            let r = residual(&x);
            evals += 1;
            if let (Some((s_prev, r_prev)), Some(hinv)) = (prev, ws.lu.as_mut()) {
                // "Good" Broyden update of the inverse Newton matrix: H += (s - H y) s^T H / s^T H y.
                let y = r - r_prev;
                let hy = *hinv * y;
                let denom = s_prev.dot(&hy);
                if denom.abs() > 1e-300 && denom.is_finite() {
                    let sth = s_prev.transpose() * *hinv;
                    *hinv += (s_prev - hy) * sth / denom;
                }
            }
            let stale = ws.steps_since_refresh > ws.refresh_every;
            if ws.lu.is_none() || (it == 0 && stale && !refreshed) {
                let mut jac = MatQ::zeros();
                let eps = 1e-7 * (1.0 + x.amax());
                for j in 0..NQ {
                    let mut xp = x;
                    xp[j] += eps;
                    let col = (residual(&xp) - r) / eps;
                    jac.set_column(j, &col);
                }
                evals += NQ;
                ws.lu = Some(jac.try_inverse().ok_or("singular Newton matrix")?);
                ws.refreshes += 1;
                ws.steps_since_refresh = 0;
                refreshed = true;
            }
            let hinv = ws.lu.as_ref().ok_or("no Newton matrix")?;
            let dx = hinv * r;
            let n_dx = dx.amax();
            let slow = !n_dx.is_finite() || (it > 1 && n_dx > 20.0 * last_dx) || it >= 12;
            if slow && !refreshed {
                // Slow or diverging with a stale matrix: restart from the predictor with a
                // matrix evaluated there.
                ws.lu = None;
                x = x_pred;
                last_dx = f64::INFINITY;
                prev = None;
                it = 0;
                continue;
            }
            if !n_dx.is_finite() {
                break;
            }
            let prev_dx = last_dx;
            last_dx = n_dx;
            x -= dx;
            prev = Some((-dx, r));
            it += 1;
            // Converged once the error left after this step, estimated from the observed
            // contraction rate (Hairer and Wanner's test: rate / (1 - rate) |dx|), is at
            // round-off level (relaxed after many iterations). A small step from a poor matrix
            // is not convergence: the rate must be seen, and below 1.
            let tol = if it > 12 { 1e-8 } else { 1e-10 };
            // (An exact zero step after an exact zero step is convergence too: a state at rest.)
            let rate = if prev_dx > 0.0 {
                n_dx / prev_dx
            } else if n_dx == 0.0 {
                0.0
            } else {
                f64::INFINITY
            };
            let converged =
                it >= 2 && rate < 1.0 && rate / (1.0 - rate) * n_dx <= tol * (1.0 + x.amax());
            if converged {
                *q = q0 + x * h_s;
                *qd = x * 2.0 - v0;
                ws.last_dv = *qd - v0;
                ws.evals += evals as u64;
                return Ok(evals);
            }
        }
        ws.lu = None;
        Err("implicit midpoint: Newton iteration did not converge")
    }

    /// Rigid kinematics (`q_e = 0`): end-effector pose `F(theta)`, Cartesian Jacobian
    /// `J_theta(theta, 0)` (6 x 6) and body-frame Jacobian `J_hat_theta(theta, 0)`.
    pub fn rigid_kinematics(&self, theta: &[f64; 6]) -> (Pose, Mat6, Mat6) {
        // The rigid chain's joint axes and points: column j is [a_j x (r_ee - p_j); a_j].
        let ls = &self.params.links;
        let b = &self.booms;
        let mut axes = [Vector3::zeros(); 6];
        let mut points = [Vector3::zeros(); 6];
        let mut rot = Matrix3::identity();
        let mut r = Vector3::zeros();
        // (local axis, offset along x before the joint)
        let chain = [
            (2, 0.0),
            (1, ls[0].length_m),
            (1, b[0].length_m),
            (1, b[1].length_m),
            (2, ls[3].length_m),
            (0, ls[4].length_m),
        ];
        for (j, &(axis, off)) in chain.iter().enumerate() {
            r += rot.column(0) * off;
            axes[j] = rot.column(axis).into_owned();
            points[j] = r;
            rot = rotate_about(&rot, axis, theta[j]);
        }
        r += rot.column(0) * ls[5].length_m;
        let pose = pose_of(&rot, &r);
        let e = euler_rate_matrix(&[pose[3], pose[4], pose[5]]);
        let einv = e.try_inverse().unwrap_or_else(Matrix3::zeros);
        let mut j = Mat6::zeros();
        let mut jh = Mat6::zeros();
        for c in 0..6 {
            let jv = axes[c].cross(&(r - points[c]));
            let jw = einv * axes[c];
            let bv = rot.tr_mul(&jv);
            let bw = rot.tr_mul(&axes[c]);
            for i in 0..3 {
                j[(i, c)] = jv[i];
                j[(i + 3, c)] = jw[i];
                jh[(i, c)] = bv[i];
                jh[(i + 3, c)] = bw[i];
            }
        }
        (pose, j, jh)
    }

    /// The end-effector frame's motion along `(q, q', q'')`: rotation, origin, angular velocity
    /// and acceleration, origin velocity and acceleration (inertial components).
    pub fn ee_motion(&self, q: &VecQ, qd: &VecQ, qdd: &VecQ) -> EeMotion {
        let ls = &self.params.links;
        let (f1, _) = Mot::base().revolute(2, q[0], qd[0], qdd[0]);
        let (f2, _) = f1.offset_x(ls[0].length_m).revolute(1, q[1], qd[1], qdd[1]);
        let t2 = self.boom_tip(&f2, 0, q, qd, qdd).0;
        let (f3, _) = t2.revolute(1, q[2], qd[2], qdd[2]);
        let t3 = self.boom_tip(&f3, 1, q, qd, qdd).0;
        let (f4, _) = t3.revolute(1, q[3], qd[3], qdd[3]);
        let (f5, _) = f4.offset_x(ls[3].length_m).revolute(2, q[4], qd[4], qdd[4]);
        let (f6, _) = f5.offset_x(ls[4].length_m).revolute(0, q[5], qd[5], qdd[5]);
        let ee = f6.offset_x(ls[5].length_m);
        EeMotion {
            rot: ee.rot,
            r: ee.r,
            w: ee.w,
            v: ee.v,
            al: ee.al,
            a: ee.a,
        }
    }
}

/// A frame's motion along a trajectory: rotation (body to inertial), origin, angular velocity and
/// acceleration, and the origin's velocity and acceleration (inertial components).
#[derive(Clone, Copy)]
struct Mot {
    rot: Matrix3<f64>,
    r: Vector3<f64>,
    w: Vector3<f64>,
    v: Vector3<f64>,
    al: Vector3<f64>,
    a: Vector3<f64>,
}

/// `R * rot_axis(angle)` for a local axis 0 (x), 1 (y), 2 (z): two columns mixed.
#[inline(always)]
fn rotate_about(rot: &Matrix3<f64>, axis: usize, angle: f64) -> Matrix3<f64> {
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

impl Mot {
    fn base() -> Self {
        Mot {
            rot: Matrix3::identity(),
            r: Vector3::zeros(),
            w: Vector3::zeros(),
            v: Vector3::zeros(),
            al: Vector3::zeros(),
            a: Vector3::zeros(),
        }
    }
    /// Rotation about the local `axis` by `angle` at `rate`, `acc`; returns the child and the
    /// rotation's inertial axis.
    #[inline(always)]
    fn revolute(&self, axis: usize, angle: f64, rate: f64, acc: f64) -> (Self, Vector3<f64>) {
        let ax = self.rot.column(axis).into_owned();
        (
            Mot {
                rot: rotate_about(&self.rot, axis, angle),
                r: self.r,
                w: self.w + ax * rate,
                v: self.v,
                al: self.al + ax * acc + self.w.cross(&ax) * rate,
                a: self.a,
            },
            ax,
        )
    }
    /// The frame moved by the local offset `p` (changing at `pd`, `pdd` in local components).
    #[inline(always)]
    fn offset(&self, p: &Vector3<f64>, pd: &Vector3<f64>, pdd: &Vector3<f64>) -> Self {
        let d = self.rot * p;
        let dd = self.rot * pd;
        let ddd = self.rot * pdd;
        let wd = self.w.cross(&d);
        Mot {
            rot: self.rot,
            r: self.r + d,
            w: self.w,
            v: self.v + wd + dd,
            al: self.al,
            a: self.a + self.al.cross(&d) + self.w.cross(&wd) + self.w.cross(&dd) * 2.0 + ddd,
        }
    }
    /// The frame moved by `d` along its local x (rigid).
    #[inline(always)]
    fn offset_x(&self, d: f64) -> Self {
        let dw = self.rot.column(0) * d;
        let wd = self.w.cross(&dw);
        Mot {
            rot: self.rot,
            r: self.r + dw,
            w: self.w,
            v: self.v + wd,
            al: self.al,
            a: self.a + self.al.cross(&dw) + self.w.cross(&wd),
        }
    }
}

/// The end-effector frame's motion (see [`Srms::ee_motion`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EeMotion {
    /// Rotation, body to inertial.
    pub rot: Matrix3<f64>,
    /// Origin (m).
    pub r: Vector3<f64>,
    /// Angular velocity (rad/s).
    pub w: Vector3<f64>,
    /// Origin velocity (m/s).
    pub v: Vector3<f64>,
    /// Angular acceleration (rad/s^2).
    pub al: Vector3<f64>,
    /// Origin acceleration (m/s^2).
    pub a: Vector3<f64>,
}

/// A force system: resultant and moment about the inertial origin.
#[derive(Clone, Copy)]
struct Wrench {
    f: Vector3<f64>,
    m: Vector3<f64>,
}

impl Wrench {
    fn zero() -> Self {
        Wrench {
            f: Vector3::zeros(),
            m: Vector3::zeros(),
        }
    }
    #[inline(always)]
    fn add(&mut self, r: &Vector3<f64>, f: &Vector3<f64>, n: &Vector3<f64>) {
        self.f += f;
        self.m += r.cross(f) + n;
    }
    #[inline(always)]
    fn add_w(&mut self, o: &Wrench) {
        self.f += o.f;
        self.m += o.m;
    }
    /// Moment about the point `p`.
    #[inline(always)]
    fn moment_about(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.m - p.cross(&self.f)
    }
}

/// What the backward pass needs of a boom: its root's axes, the tip's rotation axes and point,
/// and its sections' inertial forces.
#[derive(Clone, Copy)]
struct BoomPass {
    e: [Vector3<f64>; 3],
    ay: Vector3<f64>,
    ax: Vector3<f64>,
    tip: Vector3<f64>,
    sections: Wrench,
}

impl Srms {
    /// The inertial force (about the body's centre of mass) of rigid body `bi` in motion `m`.
    #[inline(always)]
    fn body_wrench(&self, bi: usize, m: &Mot, acc: &mut Wrench) {
        let j = &self.body_j[bi];
        // I = R J R^T with J diagonal: I x = R (J (R^T x)).
        let iw = |x: &Vector3<f64>| {
            let b = m.rot.tr_mul(x);
            m.rot * Vector3::new(j[(0, 0)] * b.x, j[(1, 1)] * b.y, j[(2, 2)] * b.z)
        };
        let n = iw(&m.al) + m.w.cross(&iw(&m.w));
        acc.add(&m.r, &(m.a * self.body_mass[bi]), &n);
    }

    /// Forward pass through boom `b` from its root motion; adds the sections' generalised forces
    /// along the boom's own elastic coordinates to `out`, returns the tip's motion and what the
    /// backward pass needs.
    #[inline(always)]
    fn boom_pass(
        &self,
        root: &Mot,
        b: usize,
        q: &VecQ,
        qd: &VecQ,
        qdd: &VecQ,
        out: &mut VecQ,
    ) -> (Mot, BoomPass) {
        let bd = &self.booms[b];
        let o = BOOM_OFFSET + 6 * b;
        let e1 = root.rot.column(0).into_owned();
        let e2 = root.rot.column(1).into_owned();
        let e3 = root.rot.column(2).into_owned();
        let mut sec = Wrench::zero();
        let (mut gw1, mut gw2, mut gv1, mut gv2, mut gs, mut gt) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let w_twist = root.w.cross(&e1);
        for i in 0..N_SECTIONS {
            let [f1, f2, ps] = bd.shape[i];
            let p = Vector3::new(
                bd.x[i] + ps * q[o + 4],
                f1 * q[o + 2] + f2 * q[o + 3],
                f1 * q[o] + f2 * q[o + 1],
            );
            let pd = Vector3::new(
                ps * qd[o + 4],
                f1 * qd[o + 2] + f2 * qd[o + 3],
                f1 * qd[o] + f2 * qd[o + 1],
            );
            let pdd = Vector3::new(
                ps * qdd[o + 4],
                f1 * qdd[o + 2] + f2 * qdd[o + 3],
                f1 * qdd[o] + f2 * qdd[o + 1],
            );
            let s = root.offset(&p, &pd, &pdd);
            let f = s.a * bd.m[i];
            // Torsional inertia of the cross-section about e1 (the root's axis).
            let w = root.w + e1 * (ps * qd[o + 5]);
            let al = root.al + e1 * (ps * qdd[o + 5]) + w_twist * (ps * qd[o + 5]);
            let n = (e1 * e1.dot(&al) + w.cross(&e1) * e1.dot(&w)) * bd.j[i];
            sec.add(&s.r, &f, &n);
            let (f3, f2d, f1d) = (e3.dot(&f), e2.dot(&f), e1.dot(&f));
            gw1 += f1 * f3;
            gw2 += f2 * f3;
            gv1 += f1 * f2d;
            gv2 += f2 * f2d;
            gs += ps * f1d;
            gt += ps * e1.dot(&n);
        }
        out[o] += gw1;
        out[o + 1] += gw2;
        out[o + 2] += gv1;
        out[o + 3] += gv2;
        out[o + 4] += gs;
        out[o + 5] += gt;
        let (m3, ay, ax, tip) = self.boom_tip(root, b, q, qd, qdd);
        (
            m3,
            BoomPass {
                e: [e1, e2, e3],
                ay,
                ax,
                tip,
                sections: sec,
            },
        )
    }

    /// The motion of boom `b`'s tip frame from its root's, with the tip's rotation axes (the
    /// slope about the intermediate y, the twist about the final x) and the tip point.
    #[inline(always)]
    fn boom_tip(
        &self,
        root: &Mot,
        b: usize,
        q: &VecQ,
        qd: &VecQ,
        qdd: &VecQ,
    ) -> (Mot, Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let bd = &self.booms[b];
        let o = BOOM_OFFSET + 6 * b;
        let [f1, f2, d1, d2] = bd.tip;
        let lin = |v: &VecQ| {
            (
                Vector3::new(
                    v[o + 4],
                    f1 * v[o + 2] + f2 * v[o + 3],
                    f1 * v[o] + f2 * v[o + 1],
                ),
                d1 * v[o + 2] + d2 * v[o + 3],
                -(d1 * v[o] + d2 * v[o + 1]),
                v[o + 5],
            )
        };
        let (mut p, alpha, beta, t) = lin(q);
        p.x += bd.length_m;
        let (pd, alphad, betad, td) = lin(qd);
        let (pdd, alphadd, betadd, tdd) = lin(qdd);
        let m0 = root.offset(&p, &pd, &pdd);
        let (m1, _) = m0.revolute(2, alpha, alphad, alphadd);
        let (m2, ay) = m1.revolute(1, beta, betad, betadd);
        let (m3, ax) = m2.revolute(0, t, td, tdd);
        (m3, ay, ax, m0.r)
    }

    /// The generalised forces of the boom's tip motion from the wrench `outboard` of everything
    /// beyond the tip.
    #[inline(always)]
    fn boom_tip_forces(&self, b: usize, bp: &BoomPass, outboard: &Wrench, out: &mut VecQ) {
        let bd = &self.booms[b];
        let o = BOOM_OFFSET + 6 * b;
        let [f1, f2, d1, d2] = bd.tip;
        let [e1, e2, e3] = bp.e;
        let f = &outboard.f;
        let mt = outboard.moment_about(&bp.tip);
        let (fz, fy) = (e3.dot(f), e2.dot(f));
        let (mz, my) = (e3.dot(&mt), bp.ay.dot(&mt));
        out[o] += f1 * fz - d1 * my;
        out[o + 1] += f2 * fz - d2 * my;
        out[o + 2] += f1 * fy + d1 * mz;
        out[o + 3] += f2 * fy + d2 * mz;
        out[o + 4] += e1.dot(f);
        out[o + 5] += bp.ax.dot(&mt);
    }

    /// Inverse dynamics `M(q) q'' + c(q, q')` by one forward pass of the motions (analytic
    /// velocities and accelerations) and one backward pass of the inertial forces: the
    /// generalised force of each coordinate is its axis against the wrench of everything it
    /// moves. About 20 times cheaper than forming `M(q)`.
    pub fn inverse_dynamics(&self, q: &VecQ, qd: &VecQ, qdd: &VecQ) -> VecQ {
        let ls = &self.params.links;
        let mut out = VecQ::zeros();
        let z0 = Vector3::zeros();
        let (f1, a1) = Mot::base().revolute(2, q[0], qd[0], qdd[0]);
        let mut w_body0 = Wrench::zero();
        self.body_wrench(0, &f1.offset_x(self.body_cm[0]), &mut w_body0);
        let (f2, a2) = f1.offset_x(ls[0].length_m).revolute(1, q[1], qd[1], qdd[1]);
        let (t2, bp2) = self.boom_pass(&f2, 0, q, qd, qdd, &mut out);
        let (f3, a3) = t2.revolute(1, q[2], qd[2], qdd[2]);
        let (t3, bp3) = self.boom_pass(&f3, 1, q, qd, qdd, &mut out);
        let (f4, a4) = t3.revolute(1, q[3], qd[3], qdd[3]);
        let (f5, a5) = f4.offset_x(ls[3].length_m).revolute(2, q[4], qd[4], qdd[4]);
        let (f6, a6) = f5.offset_x(ls[4].length_m).revolute(0, q[5], qd[5], qdd[5]);
        let ee = f6.offset_x(ls[5].length_m);
        // Backward: the wrench of everything outboard, growing towards the base.
        let mut acc = Wrench::zero();
        self.body_wrench(4, &ee.offset_x(self.body_cm[4]), &mut acc);
        self.body_wrench(3, &f6.offset_x(self.body_cm[3]), &mut acc);
        out[5] = a6.dot(&acc.moment_about(&f6.r));
        self.body_wrench(2, &f5.offset_x(self.body_cm[2]), &mut acc);
        out[4] = a5.dot(&acc.moment_about(&f5.r));
        self.body_wrench(1, &f4.offset_x(self.body_cm[1]), &mut acc);
        out[3] = a4.dot(&acc.moment_about(&f4.r));
        self.boom_tip_forces(1, &bp3, &acc, &mut out);
        acc.add_w(&bp3.sections);
        out[2] = a3.dot(&acc.moment_about(&f3.r));
        self.boom_tip_forces(0, &bp2, &acc, &mut out);
        acc.add_w(&bp2.sections);
        out[1] = a2.dot(&acc.moment_about(&f2.r));
        acc.add_w(&w_body0);
        out[0] = a1.dot(&acc.moment_about(&z0));
        out
    }
}

/// The implicit-midpoint integrator's reusable state: its Newton matrix and predictor.
#[derive(Clone, Debug)]
pub struct MidpointWorkspace {
    /// Inverse Newton matrix (finite-difference Jacobian, then Broyden updates).
    lu: Option<MatQ>,
    last_dv: VecQ,
    last_h: f64,
    steps_since_refresh: usize,
    /// Steps between refreshes of the Newton matrix (it is also refreshed on slow convergence).
    pub refresh_every: usize,
    /// Model evaluations so far.
    pub evals: u64,
    /// Newton-matrix refreshes so far.
    pub refreshes: u64,
    /// Steps split in halves because Newton failed.
    pub splits: u64,
}

impl Default for MidpointWorkspace {
    fn default() -> Self {
        MidpointWorkspace {
            lu: None,
            last_dv: VecQ::zeros(),
            last_h: 0.0,
            steps_since_refresh: 0,
            refresh_every: 20,
            evals: 0,
            refreshes: 0,
            splits: 0,
        }
    }
}

fn pose_of(rot: &Matrix3<f64>, r: &Vector3<f64>) -> Pose {
    let e = euler321(rot);
    [r.x, r.y, r.z, e[0], e[1], e[2]]
}

/// Joint angles of the trajectory (37) at `t` (rad), with rates (rad/s): from `theta0` to
/// `theta_t` over `t_final_s`, held at the ends.
pub fn trajectory37(theta0: f64, theta_t: f64, t_final_s: f64, t: f64) -> (f64, f64, f64) {
    let tau = (t / t_final_s).clamp(0.0, 1.0);
    let w = 2.0 * std::f64::consts::PI;
    let inside = t > 0.0 && t < t_final_s;
    let th = (theta_t - theta0) * (tau - (w * tau).sin() / w) + theta0;
    let thd = if inside {
        (theta_t - theta0) / t_final_s * (1.0 - (w * tau).cos())
    } else {
        0.0
    };
    let thdd = if inside {
        (theta_t - theta0) / (t_final_s * t_final_s) * w * (w * tau).sin()
    } else {
        0.0
    };
    (th, thd, thdd)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn model() -> Srms {
        Srms::new(SrmsParams::default()).unwrap()
    }

    fn random_q(rng: &mut ChaCha8Rng) -> VecQ {
        let mut q = VecQ::zeros();
        for i in 0..6 {
            q[i] = rng.random_range(-1.5..1.5);
        }
        for i in 6..18 {
            q[i] = rng.random_range(-0.05..0.05);
        }
        q
    }

    #[test]
    fn quadrature_integrates_mode_shapes() {
        let m = model();
        for bd in &m.booms {
            let mu = bd.m.iter().sum::<f64>() / bd.length_m;
            let mut int = [[0.0; 3]; 3];
            for i in 0..N_SECTIONS {
                for a in 0..3 {
                    for b in 0..3 {
                        int[a][b] += bd.m[i] * bd.shape[i][a] * bd.shape[i][b] / mu;
                    }
                }
            }
            let l = bd.length_m;
            assert!((int[0][0] / l - 1.0).abs() < 1e-9, "{:?}", int);
            assert!((int[1][1] / l - 1.0).abs() < 1e-6, "{:?}", int);
            assert!((int[0][1] / l).abs() < 1e-8, "{:?}", int);
            assert!((int[2][2] / l - 0.5).abs() < 1e-12, "{:?}", int);
            assert!((bd.tip[0].abs() - 2.0).abs() < 1e-9);
        }
    }

    #[test]
    fn mass_matrix_symmetric_positive_definite() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20 {
            let q = random_q(&mut rng);
            let mm = m.mass_matrix(&q);
            let asym = (mm - mm.transpose()).amax() / mm.amax();
            assert!(asym < 1e-12, "asymmetry {asym}");
            let eig = mm.symmetric_eigenvalues();
            assert!(eig.min() > 0.0, "min eigenvalue {}", eig.min());
        }
    }

    #[test]
    fn rigid_body_mass_totals() {
        // Kinetic energy of a pure translation is impossible (base fixed), but the rotation about
        // joint 1 at home has inertia sum of the bodies' second moments about the z axis.
        let m = model();
        let q = VecQ::zeros();
        let mm = m.mass_matrix(&q);
        let p = &m.params;
        let mut x0 = 0.0;
        let mut expect = 0.0;
        for (i, l) in p.links.iter().enumerate() {
            let yaw_about_own = if i == 1 || i == 2 {
                l.mass_kg * l.length_m * l.length_m / 3.0
            } else {
                l.j_yaw_kgm2
            };
            expect += yaw_about_own + l.mass_kg * x0 * x0 + l.mass_kg * x0 * l.length_m;
            x0 += l.length_m;
        }
        let pl = &p.payload;
        expect += pl.j_yaw_kgm2 + pl.mass_kg * x0 * x0 + 2.0 * pl.mass_kg * pl.cm_offset_m * x0;
        assert!(
            (mm[(0, 0)] / expect - 1.0).abs() < 1e-10,
            "{} vs {}",
            mm[(0, 0)],
            expect
        );
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..5 {
            let q = random_q(&mut rng);
            let (_, j, _) = m.ee_jacobian(&q);
            for c in 0..NQ {
                let h = 1e-6;
                let mut qp = q;
                let mut qm = q;
                qp[c] += h;
                qm[c] -= h;
                let (pp, pm) = (m.ee_pose(&qp), m.ee_pose(&qm));
                for r in 0..6 {
                    let fd = (pp[r] - pm[r]) / (2.0 * h);
                    assert!(
                        (fd - j[(r, c)]).abs() < 1e-6 * (1.0 + j[(r, c)].abs()),
                        "J[{r},{c}] = {} vs fd {fd}",
                        j[(r, c)]
                    );
                }
            }
            // ee_state rates agree with J q'.
            let mut qd = VecQ::zeros();
            for i in 0..NQ {
                qd[i] = rng.random_range(-0.1..0.1);
            }
            let (_, rd) = m.ee_state(&q, &qd);
            let jq = j * qd;
            for r in 0..6 {
                assert!((rd[r] - jq[r]).abs() < 1e-10 * (1.0 + jq[r].abs()));
            }
        }
    }

    #[test]
    fn rigid_kinematics_matches_full_model_at_zero_elastic() {
        let m = model();
        let th = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        let (p, j, _) = m.rigid_kinematics(&th);
        let mut q = VecQ::zeros();
        q.fixed_rows_mut::<6>(0).copy_from_slice(&th);
        let (pf, jf, _) = m.ee_jacobian(&q);
        for r in 0..6 {
            assert!((p[r] - pf[r]).abs() < 1e-12);
            for c in 0..6 {
                assert!((j[(r, c)] - jf[(r, c)]).abs() < 1e-12);
            }
        }
        // Home pose: straight along x, length 16.2 m.
        let (p0, j0, _) = m.rigid_kinematics(&[0.0; 6]);
        assert!((p0[0] - 16.2).abs() < 1e-12 && p0[1].abs() < 1e-12 && p0[2].abs() < 1e-12);
        assert!(
            j0.determinant().abs() < 1e-9,
            "rigid Jacobian singular at home"
        );
    }

    /// The bias forces satisfy Lagrange's equations: c = M' q' - 1/2 d/dq (q'^T M q'),
    /// checked with finite differences of M.
    #[test]
    fn bias_forces_match_lagrange() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let q = random_q(&mut rng);
        let mut qd = VecQ::zeros();
        for i in 0..NQ {
            qd[i] = rng.random_range(-0.5..0.5);
        }
        let h = 1e-6;
        let mdot = (m.mass_matrix(&(q + qd * h)) - m.mass_matrix(&(q - qd * h))) / (2.0 * h);
        let mut grad = VecQ::zeros();
        for i in 0..NQ {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            grad[i] = (qd.dot(&(m.mass_matrix(&qp) * qd)) - qd.dot(&(m.mass_matrix(&qm) * qd)))
                / (2.0 * h);
        }
        let expect = mdot * qd - grad * 0.5;
        let c = m.bias_forces(&q, &qd);
        let err = (c - expect).amax();
        assert!(err < 1e-5 * expect.amax(), "err {err} vs {}", expect.amax());
    }

    #[test]
    fn inverse_dynamics_matches_mass_matrix_and_bias() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        for _ in 0..10 {
            let q = random_q(&mut rng);
            let mut qd = VecQ::zeros();
            let mut qdd = VecQ::zeros();
            for i in 0..NQ {
                qd[i] = rng.random_range(-0.5..0.5);
                qdd[i] = rng.random_range(-2.0..2.0);
            }
            let expect = m.mass_matrix(&q) * qdd + m.bias_forces_fd(&q, &qd);
            let got = m.inverse_dynamics(&q, &qd, &qdd);
            let err = (got - expect).amax();
            assert!(err < 1e-9 * expect.amax(), "err {err} vs {}", expect.amax());
        }
    }

    #[test]
    fn rigid_body_jacobian_and_ee_motion_match_the_general_paths() {
        let m = model();
        let th = [0.3, -0.2, 0.5, 0.1, -0.4, 0.7];
        let (_, _, jh) = m.rigid_kinematics(&th);
        let mut q = VecQ::zeros();
        q.fixed_rows_mut::<6>(0).copy_from_slice(&th);
        let (_, jb) = m.ee_body_jacobian(&q);
        for r in 0..6 {
            for c in 0..6 {
                assert!((jh[(r, c)] - jb[(r, c)]).abs() < 1e-12);
            }
        }
        // ee_motion: velocities agree with ee_state, accelerations with a central difference of
        // the velocities along q(t) = q + t q' + t^2/2 q''.
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let q = random_q(&mut rng);
        let mut qd = VecQ::zeros();
        let mut qdd = VecQ::zeros();
        for i in 0..NQ {
            qd[i] = rng.random_range(-0.5..0.5);
            qdd[i] = rng.random_range(-2.0..2.0);
        }
        let em = m.ee_motion(&q, &qd, &qdd);
        let ee = m.ee_frame::<Vector3<f64>>(&q, &qd);
        assert!((em.v - ee.tv).amax() < 1e-12 && (em.w - ee.tw).amax() < 1e-12);
        assert!((em.r - ee.r).amax() < 1e-12 && (em.rot - ee.rot).amax() < 1e-12);
        let dt = 1e-5;
        let at = |t: f64| {
            let e =
                m.ee_frame::<Vector3<f64>>(&(q + qd * t + qdd * (0.5 * t * t)), &(qd + qdd * t));
            (e.tv, e.tw)
        };
        let (vp, wp) = at(dt);
        let (vm, wm) = at(-dt);
        let a_fd = (vp - vm) / (2.0 * dt);
        let al_fd = (wp - wm) / (2.0 * dt);
        assert!(
            (em.a - a_fd).amax() < 1e-6 * (1.0 + a_fd.amax()),
            "{} vs {}",
            em.a,
            a_fd
        );
        assert!(
            (em.al - al_fd).amax() < 1e-6 * (1.0 + al_fd.amax()),
            "{} vs {}",
            em.al,
            al_fd
        );
    }

    fn energy_drift(h: f64, t_end: f64, rate: f64) -> f64 {
        let m = model();
        let mut q = VecQ::zeros();
        for i in 0..6 {
            q[i] = 0.4;
        }
        let mut qd = VecQ::zeros();
        for i in 0..6 {
            qd[i] = rate * (1.0 + 0.1 * i as f64);
        }
        q[6] = 1e-4;
        q[14] = -1e-4;
        qd[12] = 2e-3;
        qd[16] = 1e-5;
        let h0 = m.hamiltonian(&q, &qd);
        let mut ws = MidpointWorkspace::default();
        let n = (t_end / h).round() as usize;
        let mut worst: f64 = 0.0;
        for k in 0..n {
            m.step_midpoint(&mut ws, k as f64 * h, h, &mut q, &mut qd, |_, _, _| {
                [0.0; 6]
            })
            .unwrap();
            worst = worst.max((m.hamiltonian(&q, &qd) - h0).abs() / h0);
        }
        worst
    }

    #[test]
    fn hamiltonian_conserved_and_error_second_order() {
        let e1 = energy_drift(4e-3, 1.0, 0.08);
        let e2 = energy_drift(2e-3, 1.0, 0.08);
        let ratio = e1 / e2;
        assert!(
            ratio > 3.0 && ratio < 5.5,
            "error ratio {ratio} ({e1} / {e2})"
        );
    }

    /// With tau = 0 at the Table II step (2 ms, `rtcd_repro::srms::STEP_S`) and at the daemon's
    /// (1 ms): 2 s here; the full 20 s is the ignored test below.
    #[test]
    fn hamiltonian_conserved_at_table_step() {
        let e = energy_drift(2e-3, 2.0, 0.04);
        assert!(e < 1e-4, "relative energy error {e} at 2 ms");
        let e = energy_drift(1e-3, 2.0, 0.04);
        assert!(e < 1e-4, "relative energy error {e}");
    }

    #[test]
    #[ignore]
    fn hamiltonian_conserved_over_20_s_at_table_step() {
        let e = energy_drift(2e-3, 20.0, 0.04);
        assert!(e < 1e-4, "relative energy error {e}");
    }

    #[test]
    fn work_balance_with_torque() {
        let m = model();
        let mut q = VecQ::zeros();
        let mut qd = VecQ::zeros();
        let h = 1e-3;
        let mut ws = MidpointWorkspace::default();
        let h0 = m.hamiltonian(&q, &qd);
        let mut work = 0.0;
        let tau_of = |t: f64| {
            let mut tau = [0.0; 6];
            for (i, v) in tau.iter_mut().enumerate() {
                *v = 2000.0 * (0.7 * t * (i as f64 + 1.0)).sin();
            }
            tau
        };
        for k in 0..1000 {
            let t = k as f64 * h;
            let tau = tau_of(t + 0.5 * h);
            let before = qd;
            m.step_midpoint(&mut ws, t, h, &mut q, &mut qd, |_, _, _| tau)
                .unwrap();
            // Midpoint rule for the work: tau(t+h/2) . (theta'_n + theta'_n+1)/2.
            for i in 0..6 {
                work += tau[i] * 0.5 * (before[i] + qd[i]) * h;
            }
        }
        let h1 = m.hamiltonian(&q, &qd);
        let err = ((h1 - h0) - work).abs() / work.abs();
        assert!(work.abs() > 1.0, "work {work}");
        assert!(
            err < 1e-4,
            "work balance error {err}: dH {} work {work}",
            h1 - h0
        );
    }

    /// Lemma 1 / (19) on the exact model: from rest (`H_mu(0) = 0`) the supplied energy
    /// `int_0^t tau_hat^T rho'_mu dt` never goes negative for mu < 1, under a random piecewise-
    /// constant torque history; for mu = 1 (true tip rates) it is allowed to.
    #[test]
    fn passivity_inequality_for_mu_below_one() {
        let m = model();
        let mut rng = ChaCha8Rng::seed_from_u64(19);
        let h = 1e-3;
        let mut taus = Vec::new();
        for _ in 0..10 {
            let mut tau = [0.0; 6];
            for v in tau.iter_mut() {
                *v = rng.random_range(-1e3..1e3);
            }
            taus.push(tau);
        }
        let mus = [0.0, 0.5, 0.99];
        let mut q = VecQ::zeros();
        for i in 0..6 {
            q[i] = 0.4;
        }
        let mut qd = VecQ::zeros();
        let mut ws = MidpointWorkspace::default();
        let supply = |q: &VecQ, qd: &VecQ, tau: &[f64; 6], mu: f64| {
            let (_, j, _) = m.ee_jacobian(q);
            let jt = j.fixed_columns::<6>(0).into_owned();
            let je = j.fixed_columns::<12>(6).into_owned();
            let rho_mu = jt * qd.fixed_rows::<6>(0) + je * qd.fixed_rows::<12>(6) * mu;
            let tau_hat = jt
                .transpose()
                .lu()
                .solve(&Vec6::from_column_slice(tau))
                .unwrap();
            tau_hat.dot(&rho_mu)
        };
        let mut integral = [0.0; 3];
        let mut scale = [0.0; 3];
        for k in 0..600 {
            let tau = taus[k / 60];
            let (q0, v0) = (q, qd);
            m.step_midpoint(&mut ws, k as f64 * h, h, &mut q, &mut qd, |_, _, _| tau)
                .unwrap();
            for (i, mu) in mus.iter().enumerate() {
                let p = 0.5 * (supply(&q0, &v0, &tau, *mu) + supply(&q, &qd, &tau, *mu)) * h;
                integral[i] += p;
                scale[i] += p.abs();
                assert!(
                    integral[i] >= -1e-6 * scale[i],
                    "mu = {mu}: supplied energy {} < 0 at t = {}",
                    integral[i],
                    (k + 1) as f64 * h
                );
            }
        }
        assert!(scale.iter().all(|s| *s > 1.0), "{scale:?}");
    }

    #[test]
    fn bad_params_rejected() {
        let p = SrmsParams {
            payload_scale: -1.0,
            ..Default::default()
        };
        assert!(Srms::new(p).is_err());
        let mut p = SrmsParams::default();
        p.links[1].mass_kg = f64::NAN;
        assert!(Srms::new(p).is_err());
        let m = model();
        let mut q = VecQ::zeros();
        let mut qd = VecQ::zeros();
        let mut ws = MidpointWorkspace::default();
        assert!(m
            .step_midpoint(&mut ws, 0.0, -1.0, &mut q, &mut qd, |_, _, _| [0.0; 6])
            .is_err());
    }

    #[test]
    fn trajectory_endpoints() {
        let (a, ad, _) = trajectory37(0.0, 0.4, 20.0, 0.0);
        let (b, bd, _) = trajectory37(0.0, 0.4, 20.0, 20.0);
        let (c, cd, _) = trajectory37(0.0, 0.4, 20.0, 10.0);
        assert!(a.abs() < 1e-15 && ad.abs() < 1e-15 && (b - 0.4).abs() < 1e-15 && bd == 0.0);
        assert!((c - 0.2).abs() < 1e-12 && (cd - 0.04).abs() < 1e-12);
    }
}
