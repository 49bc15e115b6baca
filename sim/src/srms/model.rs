//! The model itself: [`Srms`], built once from the parameters into lumped boom sections, the
//! bodies' inertias and the constant stiffness and damping matrices.

use crate::SimError;
use nalgebra::{Matrix3, Matrix5, Vector3};

use super::coords::{MatQ, VecQ, BOOM_OFFSET, N_SECTIONS};
use super::params::{LinkProps, SrmsParams};
use super::quadrature::gauss_legendre;
use super::shapes::{bending_mode, BETA_L};

#[derive(Clone, Copy, Debug)]
pub(super) struct BoomData {
    pub(super) length_m: f64,
    /// Per section: position along the boom, mass, torsional inertia, phi1, phi2, sin(pi x / 2L).
    pub(super) x: [f64; N_SECTIONS],
    pub(super) m: [f64; N_SECTIONS],
    pub(super) j: [f64; N_SECTIONS],
    pub(super) shape: [[f64; 3]; N_SECTIONS],
    /// phi1(L), phi2(L), phi1'(L), phi2'(L).
    pub(super) tip: [f64; 4],
    /// Rotary inertia carried by the boom frame's angular velocity (the boom's rigid-body
    /// rotation, not its elastic slopes: engineering beam theory), diagonal in that frame: about
    /// the transverse axes y (pitch) and z (yaw), what Table I's J_pitch and J_yaw hold beyond
    /// the sections' lumped masses; none about the roll axis x, which the sections carry with
    /// the twist.
    pub(super) frame_j_kgm2: Matrix3<f64>,
    /// The sections' inertia integrals, for the inverse dynamics.
    pub(super) integrals: BoomIntegrals,
}

/// A boom's inertia integrals over its sections. Every section point is linear in the elastic
/// coordinates with coefficients from the shape basis `s = (1, x, sin(pi x / 2L), phi1, phi2)`,
/// so the sums of the sections' inertial forces and moments reduce to these constants.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct BoomIntegrals {
    /// `sum m_i s_i s_i^T` (kg, kg m, kg m^2 by entry).
    pub(super) mass_ss: Matrix5<f64>,
    /// `sum j_i`, `sum j_i sin(..)`, `sum j_i sin(..)^2` of the torsional inertia (kg m^2).
    pub(super) roll_kgm2: [f64; 3],
}

impl BoomIntegrals {
    fn of(boom: &BoomData) -> Self {
        let mut out = BoomIntegrals::default();
        for i in 0..N_SECTIONS {
            let [f1, f2, ps] = boom.shape[i];
            let s = [1.0, boom.x[i], ps, f1, f2];
            for a in 0..5 {
                for b in 0..5 {
                    out.mass_ss[(a, b)] += boom.m[i] * s[a] * s[b];
                }
            }
            out.roll_kgm2[0] += boom.j[i];
            out.roll_kgm2[1] += boom.j[i] * ps;
            out.roll_kgm2[2] += boom.j[i] * ps * ps;
        }
        out
    }
}

/// The transverse rotary inertia a boom's frame carries beyond its lumped sections (see
/// [`BoomData::frame_j_kgm2`]): Table I's J_pitch and J_yaw are about the inboard joint, and the
/// sections' masses already hold `sum m_i x_i^2` of them (`m l^2 / 3` on the Gauss points, to
/// round-off), so the frame carries the difference (`J_roll / 2` for Table I's booms).
fn boom_frame_inertia(link: &LinkProps, boom: &BoomData) -> Matrix3<f64> {
    let sections_kgm2: f64 = boom.m.iter().zip(&boom.x).map(|(m, x)| m * x * x).sum();
    let beyond = |j_kgm2: f64| (j_kgm2 - sections_kgm2).max(0.0);
    Matrix3::from_diagonal(&Vector3::new(
        0.0,
        beyond(link.j_pitch_kgm2),
        beyond(link.j_yaw_kgm2),
    ))
}

/// The SRMS model. Construct once with [`Srms::new`]; every method afterwards is heap-free.
#[derive(Clone, Copy, Debug)]
pub struct Srms {
    pub(super) params: SrmsParams,
    pub(super) booms: [BoomData; 2],
    /// Centre-of-mass inertia of link 1, 4, 5, 6 and the payload, in their frames.
    pub(super) body_mass: [f64; 5],
    pub(super) body_j: [Matrix3<f64>; 5],
    pub(super) body_cm: [f64; 5],
    pub(super) k: MatQ,
    pub(super) d: MatQ,
    /// Diagonals of `K` and `D` (both diagonal).
    pub(super) k_diag: VecQ,
    pub(super) d_diag: VecQ,
}

const LINK_OF_BODY: [usize; 4] = [0, 3, 4, 5];

impl Srms {
    /// Builds the model; a one-line error on invalid parameters.
    pub fn new(params: SrmsParams) -> Result<Self, SimError> {
        params.validate()?;
        let (gx, gw) = gauss_legendre::<N_SECTIONS>();
        let mut booms = [BoomData {
            length_m: 0.0,
            x: [0.0; N_SECTIONS],
            m: [0.0; N_SECTIONS],
            j: [0.0; N_SECTIONS],
            shape: [[0.0; 3]; N_SECTIONS],
            tip: [0.0; 4],
            frame_j_kgm2: Matrix3::zeros(),
            integrals: BoomIntegrals::default(),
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
            boom.frame_j_kgm2 = boom_frame_inertia(link, boom);
            boom.integrals = BoomIntegrals::of(boom);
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::srms::test_support::model;

    /// The sections' lumped masses hold `m l^2 / 3` of a boom's J_pitch and J_yaw; its frame the
    /// rest, which for Table I is the cross-section's `J_roll / 2` to the table's two decimals.
    #[test]
    fn boom_frame_carries_what_sections_do_not() {
        let m = model();
        for (b, bd) in m.booms.iter().enumerate() {
            let link = &m.params.links[b + 1];
            let j = &bd.frame_j_kgm2;
            let pitch_kgm2 = link.j_pitch_kgm2 - link.rod_about_end_kgm2();
            let yaw_kgm2 = link.j_yaw_kgm2 - link.rod_about_end_kgm2();
            assert_eq!(j[(0, 0)], 0.0);
            assert!((j[(1, 1)] - pitch_kgm2).abs() < 1e-9, "{j}");
            assert!((j[(2, 2)] - yaw_kgm2).abs() < 1e-9, "{j}");
            let table_rounding_kgm2 = 0.005;
            for jt in [pitch_kgm2, yaw_kgm2] {
                assert!(
                    (jt - link.j_roll_kgm2 / 2.0).abs() <= table_rounding_kgm2,
                    "{jt}"
                );
            }
        }
        let mut p = SrmsParams::default();
        p.links[2].j_yaw_kgm2 = 0.99 * p.links[2].rod_about_end_kgm2();
        assert!(Srms::new(p).is_err(), "boom J_yaw below m l^2 / 3 accepted");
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
}
