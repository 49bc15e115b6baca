//! The arm's and the payload's parameters (Table I of the paper as the default), their checks,
//! and the payload's mass matrix.

use crate::SimError;
use nalgebra::{Matrix3, Vector3};

use super::coords::Mat6;
use super::rotation::skew;

/// A link's Table I properties (inertia about the inboard joint; roll about the link axis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkProps {
    pub length_m: f64,
    pub mass_kg: f64,
    pub j_roll_kgm2: f64,
    pub j_pitch_kgm2: f64,
    pub j_yaw_kgm2: f64,
}

impl LinkProps {
    /// The second moment of the link's mass, spread uniformly along its axis, about a transverse
    /// axis through its inboard end: `m l^2 / 3`, the share of Table I's J_pitch and J_yaw that a
    /// boom's distributed mass holds (the rest, `J_roll / 2` for the SRMS booms, is the
    /// cross-section's own rotary inertia).
    pub fn rod_about_end_kgm2(&self) -> f64 {
        self.mass_kg * self.length_m * self.length_m / 3.0
    }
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

    pub(super) fn validate(&self) -> Result<(), SimError> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        for (i, l) in self.links.iter().enumerate() {
            if !(pos(l.length_m)
                && pos(l.mass_kg)
                && l.j_roll_kgm2.is_finite()
                && l.j_roll_kgm2 >= 0.0)
            {
                return Err(SimError::InvalidLink {
                    link: i + 1,
                    reason: "length, mass must be > 0 and J_roll >= 0",
                });
            }
            let is_boom = i == 1 || i == 2;
            if is_boom
                && (l.j_pitch_kgm2 < l.rod_about_end_kgm2()
                    || l.j_yaw_kgm2 < l.rod_about_end_kgm2())
            {
                return Err(SimError::InvalidLink {
                    link: i + 1,
                    reason: "a boom's J_pitch and J_yaw about the joint must be at least m l^2 / 3",
                });
            }
            let rod_cm = l.mass_kg * l.length_m * l.length_m / 4.0;
            if !is_boom && (l.j_pitch_kgm2 < rod_cm || l.j_yaw_kgm2 < rod_cm) {
                return Err(SimError::InvalidLink {
                    link: i + 1,
                    reason: "J_pitch and J_yaw about the joint must be at least m l^2 / 4",
                });
            }
        }
        let p = &self.payload;
        if !(pos(p.mass_kg) && p.cm_offset_m.is_finite() && pos(p.j_roll_kgm2)) {
            return Err(SimError::InvalidPayload {
                reason: "mass and J_roll must be > 0, offset finite",
            });
        }
        let md2 = p.mass_kg * p.cm_offset_m * p.cm_offset_m;
        if p.j_pitch_kgm2 <= md2 || p.j_yaw_kgm2 <= md2 {
            return Err(SimError::InvalidPayload {
                reason: "J_pitch and J_yaw about the end-effector must exceed m d^2",
            });
        }
        for (i, b) in self.booms.iter().enumerate() {
            if !(pos(b.ei_nm2) && pos(b.gj_nm2) && pos(b.ea_n)) {
                return Err(SimError::InvalidBoom {
                    boom: i + 2,
                    reason: "EI, GJ, EA must be > 0",
                });
            }
        }
        if !pos(self.payload_scale) {
            return Err(SimError::InvalidParameter {
                name: "payload_scale",
                value: self.payload_scale,
                requirement: "> 0",
            });
        }
        if !(self.stiffness_damping_s.is_finite() && self.stiffness_damping_s >= 0.0) {
            return Err(SimError::InvalidSetting {
                name: "stiffness_damping_s",
                requirement: ">= 0",
            });
        }
        Ok(())
    }
}
