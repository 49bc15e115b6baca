//! Damaren's mu-tip controller for a flexible manipulator carrying a massive payload: the
//! combined feedforward/feedback law (32) of "Approximate Inverse Dynamics and Passive Feedback
//! for Flexible Manipulators with Large Payloads", with the simplifications of the last paragraph
//! of its Section V:
//!
//! ```text
//! tau = J_hat_theta^T [M_t v_d' + v_d^(x) M_t v_t] - J_theta^T(theta, 0) [K_d rho~'_mu + K_p rho~_mu]
//! rho~'_mu = mu rho' + (1 - mu) J_theta(theta, 0) theta' - rho_d'             (35)
//! rho~_mu  = mu rho  + (1 - mu) F(theta)                 - rho_d              (36)
//! v_d = P_t(rho_d) rho_d',  v_t = P_t(rho) rho'
//! K_p = Omega^2 P_t^T M_t P_t,  K_d = 2 zeta Omega P_t^T M_t P_t                        (34)
//! ```
//!
//! Where `P_t` of the gains (34) is evaluated is a reading of the paper ([`GainPose`]). Its
//! overbar (the terminal pose) belongs to the linearisation about a setpoint; read that way in
//! the simulation too, the law is unstable along the manoeuvre on the exact model (the
//! terminal-frame gains couple the singular start's unactuated direction into the rest) and
//! FB(2,3) tracks 4x worse than Table II. Evaluated at the arm's rigid pose `F(theta)` it
//! reproduces Table II's FB rows (`rtcd-lab reproduce damaren` prints both readings); at the
//! terminal pose the two are the same, so Table III does not tell them apart.
//!
//! The desired motion is the rigid forward kinematics of the joint trajectory (37). The
//! feedforward Jacobian is `J_hat_theta(theta, q_e)` from measured elastic coordinates in the
//! paper's case "1" (full Jacobian) and `J_hat_theta(theta, 0)` in case "2" (approximate);
//! the designer's payload mass matrix is `M_t` (case "3") or `0.5 M_t` (case "4").
//!
//! [`MuTip::new`] precomputes everything; [`MuTip::torque`] allocates nothing.
//! Units: SI, angles in rad, torques in N m.

// Index loops over fixed-size coordinates read closer to the equations.
#![allow(clippy::needless_range_loop)]

use rtcd_sim::srms::{
    euler321, euler_rate_inverse, p_t, rigid_q, trajectory37, v_cross, Mat6, Pose, Srms,
    SrmsParams, Vec6, VecQ, NQ,
};

/// Which Jacobian the law uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JacobianMode {
    /// "1": `J_theta(theta, q_e)` with the measured elastic coordinates.
    Full,
    /// "2": `J_theta(theta, 0)`.
    Approx,
}

/// Where `P_t` of the gains (34) `K = P_t^T M_t P_t (Omega^2, 2 zeta Omega)` is evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GainPose {
    /// At the arm's rigid pose `F(theta)` from the measured joint angles, each evaluation: the
    /// reading that reproduces Table II (and the one a drive loop can evaluate from `theta`).
    Rigid,
    /// Once, at the manoeuvre's terminal pose (the overbar of (34) read literally).
    Terminal,
}

/// The controller's configuration; `Default` is the paper's FB(2,3) with `beta_t = 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MuTipConfig {
    pub jacobian: JacobianMode,
    /// Feedback on (FB) or feedforward only (FF).
    pub feedback: bool,
    /// Factor on the designer's payload mass matrix: 1 ("3", known) or 0.5 ("4", uncertain).
    pub designer_payload_factor: f64,
    /// The plant's payload scale `beta_t` the designer knows of (Table II's sweep).
    pub beta_t: f64,
    pub mu: f64,
    pub omega_rad_s: f64,
    pub zeta: f64,
    pub t_final_s: f64,
    pub theta0_rad: [f64; 6],
    pub theta_final_rad: [f64; 6],
    pub gain_pose: GainPose,
    /// The drives' joint loop about the planned joint motion ([`JointLoop`]); off in the
    /// paper's law.
    pub joint_loop: JointLoop,
}

/// A joint-space PD in the drives' loop, `-K_j (theta - theta_d) - D_j (theta' - theta_d')`,
/// added to (32) when the law has feedback: `K_j = omega^2 m_j`, `D_j = 2 zeta omega m_j` with
/// `m_j` the diagonal of the arm's own joint-space inertia (the links, payload removed) at the
/// terminal pose. The drives run `-K_j theta - D_j theta'` continuously with the joint-rate part
/// of (32) ([`MuTip::drive_loop_torque`]); the sampled outer loop feeds `K_j theta_d + D_j
/// theta_d'` forward ([`MuTip::outer_torque_to`]).
///
/// Why: near the straight, singular start the Cartesian gains of (34) reach neither the
/// elbow's null direction (no stiffness, no damping there) nor, through it, the boom modes it
/// couples: linearised at rest the loop has eigenvalues up to +0.15 1/s. Scaled by the links'
/// inertia the loop gives the arm's own motion a bandwidth `omega` whatever the payload, and
/// takes a negligible share of the 15 t payload's (the links' inertia is ~0.3 % of it).
/// `omega_rad_s = 0` turns it off.
///
/// What it costs: `theta_d` is the rigid plan, and the law drives the joints ahead of it by the
/// booms' deflection (the joints lead, the booms bend, the payload follows). Near the start the
/// lead is far larger than the plan's own motion (2-4e-2 rad and 4e-2 rad/s at t = 1 s, where
/// the plan has moved 3e-4 rad), so the joint loop's torque there is spent pulling the joints
/// back towards the rigid plan and the Cartesian feedback answers it with a tip error; the
/// damping `D_j` carries most of it (the joint rates lead by more, relatively, than the angles).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLoop {
    pub omega_rad_s: f64,
    pub zeta: f64,
}

impl JointLoop {
    /// No joint loop: the paper's law.
    pub const OFF: JointLoop = JointLoop {
        omega_rad_s: 0.0,
        zeta: 1.0,
    };
}

impl Default for MuTipConfig {
    fn default() -> Self {
        MuTipConfig {
            jacobian: JacobianMode::Approx,
            feedback: true,
            designer_payload_factor: 1.0,
            beta_t: 1.0,
            mu: 0.99,
            omega_rad_s: 2.0,
            zeta: 1.0,
            t_final_s: 20.0,
            theta0_rad: [0.0; 6],
            theta_final_rad: [0.4; 6],
            gain_pose: GainPose::Rigid,
            joint_loop: JointLoop::OFF,
        }
    }
}

impl MuTipConfig {
    /// FF(1,3): feedforward only, full Jacobian, known payload.
    pub fn ff13() -> Self {
        MuTipConfig {
            jacobian: JacobianMode::Full,
            feedback: false,
            ..Default::default()
        }
    }
    /// FF(2,3): feedforward only, approximate Jacobian, known payload.
    pub fn ff23() -> Self {
        MuTipConfig {
            feedback: false,
            ..Default::default()
        }
    }
    /// FB(2,3) with payload scale `beta_t` (plant and design).
    pub fn fb23(beta_t: f64) -> Self {
        MuTipConfig {
            beta_t,
            ..Default::default()
        }
    }
    /// FB(2,4): the designer believes `0.5 M_t`.
    pub fn fb24() -> Self {
        MuTipConfig {
            designer_payload_factor: 0.5,
            ..Default::default()
        }
    }
}

/// What the controller measures: joint angles and rates, end-effector pose and rates
/// (`[x, y, z, psi1, psi2, psi3]`, 3-2-1 Euler angles), and the elastic coordinates (read only
/// with [`JacobianMode::Full`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SrmsMeasurement {
    pub theta_rad: [f64; 6],
    pub theta_dot_rad_s: [f64; 6],
    pub rho: Pose,
    pub rho_dot: Pose,
    pub q_e: [f64; 12],
}

/// The desired motion at one instant: `rho_d`, `rho_d'`, `v_d = P_t(rho_d) rho_d'` and `v_d'`,
/// and the planned joint motion `theta_d`, `theta_d'` it is the rigid kinematics of (what the
/// joint loop follows, [`JointLoop`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reference {
    pub rho_d: Pose,
    pub rho_d_dot: Pose,
    pub v_d: Vec6,
    pub v_d_dot: Vec6,
    pub theta_d_rad: [f64; 6],
    pub theta_d_dot_rad_s: [f64; 6],
}

/// The mu-tip controller. `Copy`, so a reloaded design travels through a ring by value.
#[derive(Clone, Copy, Debug)]
pub struct MuTip {
    cfg: MuTipConfig,
    model: Srms,
    mt: Mat6,
    /// `P_t^T M_t P_t` at the terminal pose.
    g_terminal: Mat6,
    /// The joint rates the manoeuvre starts with, rad/s: zero for (37) itself, the arm's own for
    /// a plan made while it moves ([`MuTip::replan`]).
    start_rate_rad_s: [f64; 6],
    /// The joint loop's stiffness and damping per joint, N m/rad and N m s/rad (zero when off).
    joint_k_nm_per_rad: [f64; 6],
    joint_d_nm_s_per_rad: [f64; 6],
}

/// An angle wrapped into [-pi, pi) (rad).
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    a - two_pi * ((a + std::f64::consts::PI) / two_pi).floor()
}

impl MuTip {
    /// Builds the controller for the Table I arm; a one-line error on a bad configuration.
    pub fn new(cfg: MuTipConfig) -> Result<Self, MuTipError> {
        Self::with_params(cfg, SrmsParams::default())
    }

    /// Builds the controller with the designer's model `params` (its payload scale is replaced by
    /// `beta_t * designer_payload_factor`).
    pub fn with_params(cfg: MuTipConfig, params: SrmsParams) -> Result<Self, MuTipError> {
        let fin = |x: f64| x.is_finite();
        if !(fin(cfg.mu) && cfg.mu <= 1.0) {
            return Err(MuTipError::InvalidParameter {
                name: "mu",
                value: cfg.mu,
                requirement: "finite and <= 1",
            });
        }
        if !(fin(cfg.omega_rad_s) && cfg.omega_rad_s > 0.0 && fin(cfg.zeta) && cfg.zeta > 0.0) {
            return Err(MuTipError::NotPositive {
                names: "Omega and zeta",
            });
        }
        if !(fin(cfg.t_final_s) && cfg.t_final_s > 0.0) {
            return Err(MuTipError::InvalidParameter {
                name: "T",
                value: cfg.t_final_s,
                requirement: "> 0",
            });
        }
        let scale = cfg.beta_t * cfg.designer_payload_factor;
        if !(fin(scale) && scale > 0.0) {
            return Err(MuTipError::NotPositive {
                names: "beta_t and designer_payload_factor",
            });
        }
        if !cfg
            .theta0_rad
            .iter()
            .chain(cfg.theta_final_rad.iter())
            .all(|v| v.is_finite())
        {
            return Err(MuTipError::NonFinite {
                what: "trajectory end points must be finite",
            });
        }
        let jl = cfg.joint_loop;
        if !(fin(jl.omega_rad_s) && jl.omega_rad_s >= 0.0) {
            return Err(MuTipError::InvalidParameter {
                name: "joint_loop_omega_rad_s",
                value: jl.omega_rad_s,
                requirement: "finite and >= 0",
            });
        }
        if !(fin(jl.zeta) && jl.zeta > 0.0) {
            return Err(MuTipError::InvalidParameter {
                name: "joint_loop_zeta",
                value: jl.zeta,
                requirement: "finite and > 0",
            });
        }
        let params = SrmsParams {
            payload_scale: scale,
            ..params
        };
        let model = Srms::new(params)?;
        let (joint_k_nm_per_rad, joint_d_nm_s_per_rad) = if cfg.feedback && jl.omega_rad_s > 0.0 {
            let m = links_inertia_diagonal(&params, &cfg.theta_final_rad)?;
            let (mut k, mut d) = ([0.0; 6], [0.0; 6]);
            for i in 0..6 {
                k[i] = jl.omega_rad_s * jl.omega_rad_s * m[i];
                d[i] = 2.0 * jl.zeta * jl.omega_rad_s * m[i];
            }
            (k, d)
        } else {
            ([0.0; 6], [0.0; 6])
        };
        let mt = params.payload_mass_matrix();
        let (pose_t, _, _) = model.rigid_kinematics(&cfg.theta_final_rad);
        let pbar = p_t(&pose_t);
        let g_terminal = pbar.transpose() * mt * pbar;
        Ok(MuTip {
            cfg,
            model,
            mt,
            g_terminal,
            start_rate_rad_s: [0.0; 6],
            joint_k_nm_per_rad,
            joint_d_nm_s_per_rad,
        })
    }

    /// The joint loop's `(K_j, D_j)` per joint, N m/rad and N m s/rad ([`JointLoop`]).
    pub fn joint_loop_gains(&self) -> ([f64; 6], [f64; 6]) {
        (self.joint_k_nm_per_rad, self.joint_d_nm_s_per_rad)
    }

    /// The configuration.
    pub fn config(&self) -> &MuTipConfig {
        &self.cfg
    }

    /// Starts the trajectory (37) from `theta0_rad` (where the arm is when it is armed).
    pub fn set_start(&mut self, theta0_rad: [f64; 6]) {
        self.cfg.theta0_rad = theta0_rad;
        self.start_rate_rad_s = [0.0; 6];
    }

    /// Where a manoeuvre planned while the arm moves must start for a bumpless transfer: the
    /// joint angles whose rigid pose `F(theta)` is the law's own output `rho_mu` (36) of the
    /// measurement `m`, `mu rho + (1 - mu) F(theta)`, and the joint rates whose rigid motion is
    /// its rate `rho_mu'` (35). A plan from there starts with no error in the law's coordinates,
    /// however far the booms are bent and however fast the payload coasts. Damped least
    /// squares on the rigid kinematics from the measured joints: where the output is out of the
    /// rigid arm's reach, the joints whose pose comes nearest. None only if the iteration breaks
    /// down (a non-finite step).
    pub fn bumpless_start(&self, m: &SrmsMeasurement) -> Option<([f64; 6], [f64; 6])> {
        let mu = self.cfg.mu;
        // The pose's difference, angles wrapped.
        let diff = |a: &Pose, b: &Pose| {
            let mut d = Vec6::zeros();
            for i in 0..6 {
                d[i] = if i < 3 {
                    a[i] - b[i]
                } else {
                    wrap_angle(a[i] - b[i])
                };
            }
            d
        };
        // d F / d theta by central differences (F's angles are Euler angles, which the
        // geometric Jacobian of the chain is not).
        let jacobian = |th: &[f64; 6]| {
            let mut j = Mat6::zeros();
            for c in 0..6 {
                let (mut a, mut b) = (*th, *th);
                a[c] += 1e-6;
                b[c] -= 1e-6;
                let col = diff(
                    &self.model.rigid_kinematics(&a).0,
                    &self.model.rigid_kinematics(&b).0,
                ) / 2e-6;
                j.set_column(c, &col);
            }
            j
        };
        // Damped least squares: near its straight, singular pose the arm has directions it
        // cannot move in, and a plain Newton step there overshoots back and forth.
        let dls = |j: &Mat6, e: &Vec6| {
            let jt = j.transpose();
            (jt * j + Mat6::identity() * 1e-4).lu().solve(&(jt * e))
        };
        let (f_now, _, _) = self.model.rigid_kinematics(&m.theta_rad);
        let mut target = [0.0; 6];
        let d = diff(&m.rho, &f_now);
        for i in 0..6 {
            target[i] = f_now[i] + mu * d[i];
        }
        let mut th = m.theta_rad;
        for _ in 0..30 {
            let e = diff(&target, &self.model.rigid_kinematics(&th).0);
            if e.amax() < 1e-9 {
                break;
            }
            let step = dls(&jacobian(&th), &e)?;
            let n = step.amax();
            let step = if n > 0.1 { step * (0.1 / n) } else { step };
            let mut next = th;
            for i in 0..6 {
                next[i] += step[i];
            }
            if !next.iter().all(|v| v.is_finite()) {
                return None;
            }
            if diff(&target, &self.model.rigid_kinematics(&next).0).amax() >= e.amax() {
                // No better: the nearest the rigid arm comes.
                break;
            }
            th = next;
        }
        let thd_now = Vec6::from_column_slice(&m.theta_dot_rad_s);
        let rate = Vec6::from_column_slice(&m.rho_dot) * mu
            + jacobian(&m.theta_rad) * thd_now * (1.0 - mu);
        let thd = dls(&jacobian(&th), &rate)?;
        let thd = [thd[0], thd[1], thd[2], thd[3], thd[4], thd[5]];
        thd.iter().all(|v| v.is_finite()).then_some((th, thd))
    }

    /// Plans the manoeuvre anew: from `theta0_rad` moving at `theta0_rate_rad_s` to the same
    /// final pose, at rest, in `t_final_s`: (37) from there plus a term that starts at the
    /// given rate and vanishes, with its rate and acceleration, at both ends. What a re-armed
    /// plant follows: the braked arm has left the path it was on, and still moves.
    pub fn replan(
        &mut self,
        theta0_rad: [f64; 6],
        theta0_rate_rad_s: [f64; 6],
        t_final_s: f64,
    ) -> Result<(), MuTipError> {
        if !(t_final_s.is_finite() && t_final_s > 0.0) {
            return Err(MuTipError::InvalidParameter {
                name: "T",
                value: t_final_s,
                requirement: "> 0",
            });
        }
        if !theta0_rate_rad_s
            .iter()
            .chain(&theta0_rad)
            .all(|v| v.is_finite())
        {
            return Err(MuTipError::NonFinite {
                what: "a non-finite start",
            });
        }
        self.cfg.theta0_rad = theta0_rad;
        self.start_rate_rad_s = theta0_rate_rad_s;
        self.cfg.t_final_s = t_final_s;
        Ok(())
    }

    /// Gains `(K_p, K_d)` of (34) at the terminal pose (where both readings agree).
    pub fn gains(&self) -> (Mat6, Mat6) {
        self.gains_from(&self.g_terminal)
    }

    /// Gains `(K_p, K_d)` of (34) as the law evaluates them for joint angles `theta_rad`.
    pub fn gains_at(&self, theta_rad: &[f64; 6]) -> (Mat6, Mat6) {
        let (f_theta, _, _) = self.model.rigid_kinematics(theta_rad);
        self.gains_from(&self.gain_matrix(&f_theta))
    }

    /// `P_t^T M_t P_t` of (34) for the rigid pose `f_theta` under the configured reading.
    fn gain_matrix(&self, f_theta: &Pose) -> Mat6 {
        match self.cfg.gain_pose {
            GainPose::Terminal => self.g_terminal,
            GainPose::Rigid => {
                let p = p_t(f_theta);
                p.transpose() * self.mt * p
            }
        }
    }

    /// `P_t^T M_t P_t w` for the rigid pose `f_theta`: three matrix-vector products (the law's
    /// per-cycle path), equal to `gain_matrix(f_theta) * w`.
    #[cfg(test)]
    fn apply_gain_matrix(&self, f_theta: &Pose, w: &Vec6) -> Vec6 {
        self.apply_gain(&self.gain_p_t(f_theta), w)
    }

    /// `P_t(f_theta)` of the gains (34) under the configured reading, once for every product
    /// of a cycle (None: the terminal pose's matrix, precomputed).
    fn gain_p_t(&self, f_theta: &Pose) -> Option<Mat6> {
        match self.cfg.gain_pose {
            GainPose::Terminal => None,
            GainPose::Rigid => Some(p_t(f_theta)),
        }
    }

    /// `P_t^T M_t P_t w` with `p` from [`MuTip::gain_p_t`].
    fn apply_gain(&self, p: &Option<Mat6>, w: &Vec6) -> Vec6 {
        match p {
            None => self.g_terminal * w,
            Some(p) => p.tr_mul(&(self.mt * (p * w))),
        }
    }

    fn gains_from(&self, g: &Mat6) -> (Mat6, Mat6) {
        let w = self.cfg.omega_rad_s;
        (g * (w * w), g * (2.0 * self.cfg.zeta * w))
    }

    /// The designer's payload mass matrix.
    pub fn payload_mass_matrix(&self) -> Mat6 {
        self.mt
    }

    /// Desired joint angles, rates and accelerations of (37) at `t` (every joint shares the
    /// trajectory's shape, so its trigonometry is evaluated once).
    fn desired_joint_motion(&self, t: f64) -> ([f64; 6], [f64; 6], [f64; 6]) {
        // trajectory37 for a unit move from 0; each joint scales it by its own travel.
        let (g, gd, gdd) = trajectory37(0.0, 1.0, self.cfg.t_final_s, t);
        let mut th = [0.0; 6];
        let mut thd = [0.0; 6];
        let mut thdd = [0.0; 6];
        for i in 0..6 {
            let d = self.cfg.theta_final_rad[i] - self.cfg.theta0_rad[i];
            th[i] = d * g + self.cfg.theta0_rad[i];
            thd[i] = d * gd;
            thdd[i] = d * gdd;
        }
        if self.start_rate_rad_s.iter().any(|v| *v != 0.0) {
            // b(tau) = tau - 6 tau^3 + 8 tau^4 - 3 tau^5: b'(0) = 1, b(0) = b''(0) = 0, and b,
            // b', b'' all 0 at tau = 1.
            let t_final = self.cfg.t_final_s;
            let tau = (t / t_final).clamp(0.0, 1.0);
            let (t2, t3, t4) = (tau * tau, tau * tau * tau, tau * tau * tau * tau);
            let b = tau - 6.0 * t3 + 8.0 * t4 - 3.0 * t4 * tau;
            let bd = 1.0 - 18.0 * t2 + 32.0 * t3 - 15.0 * t4;
            let bdd = -36.0 * tau + 96.0 * t2 - 60.0 * t3;
            for i in 0..6 {
                let v0 = self.start_rate_rad_s[i];
                th[i] += v0 * t_final * b;
                thd[i] += v0 * bd;
                thdd[i] += v0 * bdd / t_final;
            }
        }
        (th, thd, thdd)
    }

    /// Desired joint angles and rates of (37) at `t`.
    pub fn desired_joints(&self, t: f64) -> ([f64; 6], [f64; 6]) {
        let (th, thd, _) = self.desired_joint_motion(t);
        (th, thd)
    }

    /// One pass of the rigid chain (q_e = 0) along the desired joint motion `(th, thd, thdd)`:
    /// `rho_d`, `rho_d'`, `v_d = P_t(rho_d) rho_d'` and `v_d'`.
    fn desired_motion(
        &self,
        (th, thd, thdd): &([f64; 6], [f64; 6], [f64; 6]),
    ) -> (Pose, Pose, Vec6, Vec6) {
        let em = self.model.rigid_ee_motion(th, thd, thdd);
        let psi = euler321(&em.rot);
        let pose = [em.r.x, em.r.y, em.r.z, psi[0], psi[1], psi[2]];
        let psid = euler_rate_inverse(&em.rot) * em.w;
        let rd = [em.v.x, em.v.y, em.v.z, psid.x, psid.y, psid.z];
        // Body-frame twist [R^T v; R^T w] (= P_t rho_d') and its rate
        // [R^T (a - w x v); R^T alpha].
        let bv = em.rot.tr_mul(&em.v);
        let bw = em.rot.tr_mul(&em.w);
        let bdv = em.rot.tr_mul(&(em.a - em.w.cross(&em.v)));
        let bdw = em.rot.tr_mul(&em.al);
        let v_d = Vec6::new(bv.x, bv.y, bv.z, bw.x, bw.y, bw.z);
        let v_d_dot = Vec6::new(bdv.x, bdv.y, bdv.z, bdw.x, bdw.y, bdw.z);
        (pose, rd, v_d, v_d_dot)
    }

    /// Desired end-effector pose and rates `(rho_d, rho_d')` and body-frame velocity `v_d`.
    pub fn desired(&self, t: f64) -> (Pose, Pose, Vec6) {
        let (pose, rd, v_d, _) = self.desired_motion(&self.desired_joint_motion(t));
        (pose, rd, v_d)
    }

    /// The desired motion of (37) on a time-scaled clock: the trajectory's time is `s` (s), and
    /// it advances at `rate = ds/dt` (1: as planned, 0: paused) changing at `rate_dot` (1/s).
    /// `rho_d' = rate drho_d/ds`, `v_d' = rate^2 dv_d/ds + rate_dot v_d(s)`: a reference slowed
    /// to a stop this way decelerates smoothly and never jumps.
    pub fn reference(&self, s: f64, rate: f64, rate_dot: f64) -> Reference {
        let joints = self.desired_joint_motion(s);
        let (rho_d, rd, v, dv) = self.desired_motion(&joints);
        let mut rho_d_dot = rd;
        for r in rho_d_dot.iter_mut() {
            *r *= rate;
        }
        let (theta_d_rad, mut theta_d_dot_rad_s, _) = joints;
        for r in theta_d_dot_rad_s.iter_mut() {
            *r *= rate;
        }
        Reference {
            rho_d,
            rho_d_dot,
            v_d: v * rate,
            v_d_dot: dv * (rate * rate) + v * rate_dot,
            theta_d_rad,
            theta_d_dot_rad_s,
        }
    }

    /// The joint torques (N m) of (32) at time `t` (s) for measurement `m`.
    pub fn torque(&self, t: f64, m: &SrmsMeasurement) -> [f64; 6] {
        self.torque_to(&self.reference(t, 1.0, 0.0), m)
    }

    /// The joint torques (N m) of (32) towards the reference `r` for measurement `m`.
    pub fn torque_to(&self, r: &Reference, m: &SrmsMeasurement) -> [f64; 6] {
        self.law(r, m, false)
    }

    /// (32) and the joint loop towards `r` for `m`; less the drives' part
    /// ([`MuTip::drive_loop_torque`]) when `drives_run_rate_part`, from the same rigid
    /// kinematics and gains.
    fn law(&self, r: &Reference, m: &SrmsMeasurement, drives_run_rate_part: bool) -> [f64; 6] {
        let Reference {
            rho_d,
            rho_d_dot,
            v_d,
            v_d_dot,
            ..
        } = *r;
        let rho_dot = Vec6::from_column_slice(&m.rho_dot);
        let v_t = p_t(&m.rho) * rho_dot;
        // The feedforward's Jacobian; with feedback also F(theta), J_theta(theta, 0) and the
        // feedback's Jacobian. The rigid kinematics are computed only where they are used.
        let (jh_ff, fb) = match self.cfg.jacobian {
            JacobianMode::Approx => {
                let (f_theta, j0, jh0) = self.model.rigid_kinematics(&m.theta_rad);
                (jh0, self.cfg.feedback.then_some((f_theta, j0, j0)))
            }
            JacobianMode::Full => {
                let mut q = VecQ::zeros();
                q.fixed_rows_mut::<6>(0).copy_from_slice(&m.theta_rad);
                q.fixed_rows_mut::<12>(6).copy_from_slice(&m.q_e);
                let (jc, jb) = self.model.ee_joint_jacobians(&q);
                let fb = self.cfg.feedback.then(|| {
                    let (f_theta, j0, _) = self.model.rigid_kinematics(&m.theta_rad);
                    (f_theta, j0, jc)
                });
                (jb, fb)
            }
        };
        let wrench = self.mt * v_d_dot + v_cross(&v_d) * (self.mt * v_t);
        let mut tau = jh_ff.transpose() * wrench;
        if let Some((f_theta, j0, j_fb)) = fb {
            let mu = self.cfg.mu;
            let thd = Vec6::from_column_slice(&m.theta_dot_rad_s);
            let jthd = j0 * thd;
            let mut e = Vec6::zeros();
            let mut ed = Vec6::zeros();
            for i in 0..6 {
                let mut d = mu * m.rho[i] + (1.0 - mu) * f_theta[i] - rho_d[i];
                if i >= 3 {
                    d = mu * wrap_angle(m.rho[i] - rho_d[i])
                        + (1.0 - mu) * wrap_angle(f_theta[i] - rho_d[i]);
                }
                e[i] = d;
                ed[i] = mu * m.rho_dot[i] + (1.0 - mu) * jthd[i] - rho_d_dot[i];
            }
            // K_d ed + K_p e = P_t^T M_t P_t (2 zeta Omega ed + Omega^2 e), (34).
            let w = self.cfg.omega_rad_s;
            let v = ed * (2.0 * self.cfg.zeta * w) + e * (w * w);
            // One P_t(F(theta)) for both products: its trigonometry is the law's dearest part.
            let p = self.gain_p_t(&f_theta);
            tau -= j_fb.transpose() * self.apply_gain(&p, &v);
            if drives_run_rate_part {
                tau -= self.inner_rate(&p, &j0, &thd);
            }
            // The joint loop: its planned-motion part here, its measured part here or in the
            // drives.
            let ff = self.joint_loop_feedforward(r);
            let (k, d) = (&self.joint_k_nm_per_rad, &self.joint_d_nm_s_per_rad);
            for i in 0..6 {
                tau[i] += ff[i];
                if !drives_run_rate_part {
                    tau[i] -= k[i] * m.theta_rad[i] + d[i] * m.theta_dot_rad_s[i];
                }
            }
        }
        [tau[0], tau[1], tau[2], tau[3], tau[4], tau[5]]
    }

    /// `-(1 - mu) J_theta^T K_d J_theta theta'` from the rigid kinematics `j0` and the gains'
    /// `p` ([`MuTip::gain_p_t`]).
    fn inner_rate(&self, p: &Option<Mat6>, j0: &Mat6, thd: &Vec6) -> Vec6 {
        let kd_jthd =
            self.apply_gain(p, &(j0 * thd)) * (2.0 * self.cfg.zeta * self.cfg.omega_rad_s);
        -(j0.transpose() * kd_jthd) * (1.0 - self.cfg.mu)
    }
}

impl MuTip {
    /// The high-gain joint-rate part of the feedback in (32) with (35),
    /// `-(1 - mu) J_theta^T(theta, 0) K_d J_theta(theta, 0) theta'` (N m): the part that gives the
    /// closed loop its fast real poles (about -3.2e3 and -3.9e4 rad/s for mu = 0.99). A drive
    /// loop fast enough for them can run it, and the sampled controller then sends
    /// `torque - inner_rate_torque` (see [`MuTip::outer_torque`]). Zero without feedback.
    pub fn inner_rate_torque(&self, theta_rad: &[f64; 6], theta_dot_rad_s: &[f64; 6]) -> [f64; 6] {
        if !self.cfg.feedback {
            return [0.0; 6];
        }
        let (f_theta, j0, _) = self.model.rigid_kinematics(theta_rad);
        let tau = self.inner_rate(
            &self.gain_p_t(&f_theta),
            &j0,
            &Vec6::from_column_slice(theta_dot_rad_s),
        );
        [tau[0], tau[1], tau[2], tau[3], tau[4], tau[5]]
    }

    /// What the drives run continuously: [`MuTip::inner_rate_torque`] and the joint loop's
    /// measured part `-K_j theta - D_j theta'` ([`JointLoop`]), N m. Equal to
    /// `inner_rate_torque` with the joint loop off.
    pub fn drive_loop_torque(&self, theta_rad: &[f64; 6], theta_dot_rad_s: &[f64; 6]) -> [f64; 6] {
        let mut tau = self.inner_rate_torque(theta_rad, theta_dot_rad_s);
        let (k, d) = (&self.joint_k_nm_per_rad, &self.joint_d_nm_s_per_rad);
        for i in 0..6 {
            tau[i] -= k[i] * theta_rad[i] + d[i] * theta_dot_rad_s[i];
        }
        tau
    }

    /// The joint loop's planned-motion part `K_j theta_d + D_j theta_d'` of `r`, N m: what the
    /// outer loop feeds forward for the drives' `-K_j theta - D_j theta'` (zero when off).
    pub fn joint_loop_feedforward(&self, r: &Reference) -> [f64; 6] {
        let (k, d) = (&self.joint_k_nm_per_rad, &self.joint_d_nm_s_per_rad);
        let mut tau = [0.0; 6];
        for i in 0..6 {
            tau[i] = k[i] * r.theta_d_rad[i] + d[i] * r.theta_d_dot_rad_s[i];
        }
        tau
    }

    /// `torque - drive_loop_torque`: what a sampled outer loop sends when the drive loop runs
    /// the joint-rate part and the joint loop's measured part.
    pub fn outer_torque(&self, t: f64, m: &SrmsMeasurement) -> [f64; 6] {
        self.outer_torque_to(&self.reference(t, 1.0, 0.0), m)
    }

    /// As [`MuTip::outer_torque`] towards the reference `r` (one pass of the rigid kinematics
    /// for both parts: the daemon's per-cycle path).
    pub fn outer_torque_to(&self, r: &Reference, m: &SrmsMeasurement) -> [f64; 6] {
        self.law(r, m, true)
    }
}

/// The tracking measures (38): `E_t` and `E_b` are the L2 norms over the manoeuvre of the
/// translational and rotational errors of the end-effector pose (and of its rates), each
/// normalised by the L2 norm of the desired signal; plus the L2 norm of the joint torques.
/// Accumulated sample by sample with quadrature weights, allocation-free: the lab's Table II and
/// the daemon's runs use this one definition.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackingErrors {
    /// Integrals of |e_t|^2, |e_b|^2, |e_t'|^2, |e_b'|^2.
    err: [f64; 4],
    /// The same of the desired signal.
    des: [f64; 4],
    tau_sq: f64,
    duration_s: f64,
    samples: u64,
}

/// What [`TrackingErrors`] reports: (38)'s ratios (NaN before any sample), `||tau||_2` in kN m s^0.5
/// as Table II prints it (kN m), and how much was integrated.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct TrackingFigures {
    pub e_t_pos: f64,
    pub e_b_pos: f64,
    pub e_t_rate: f64,
    pub e_b_rate: f64,
    pub tau_norm_knm: f64,
    pub duration_s: f64,
    pub samples: u64,
}

impl TrackingErrors {
    /// Adds one sample of weight `w_s` (s): measured pose and rates `rho`, `rho_dot`, desired
    /// `rho_d`, `rho_d_dot` (Euler-angle errors wrapped), joint torques `tau` (N m).
    pub fn add(
        &mut self,
        w_s: f64,
        rho: &Pose,
        rho_dot: &Pose,
        rho_d: &Pose,
        rho_d_dot: &Pose,
        tau: &[f64; 6],
    ) {
        let sq3 = |a: [f64; 3]| a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
        let mut e = [0.0; 6];
        let mut ed = [0.0; 6];
        for i in 0..6 {
            e[i] = if i < 3 {
                rho[i] - rho_d[i]
            } else {
                wrap_angle(rho[i] - rho_d[i])
            };
            ed[i] = rho_dot[i] - rho_d_dot[i];
        }
        let parts = |v: &[f64; 6]| ([v[0], v[1], v[2]], [v[3], v[4], v[5]]);
        let (et, eb) = parts(&e);
        let (edt, edb) = parts(&ed);
        let (dt, db) = parts(rho_d);
        let (ddt, ddb) = parts(rho_d_dot);
        self.err[0] += w_s * sq3(et);
        self.err[1] += w_s * sq3(eb);
        self.err[2] += w_s * sq3(edt);
        self.err[3] += w_s * sq3(edb);
        self.des[0] += w_s * sq3(dt);
        self.des[1] += w_s * sq3(db);
        self.des[2] += w_s * sq3(ddt);
        self.des[3] += w_s * sq3(ddb);
        self.tau_sq += w_s * tau.iter().map(|x| x * x).sum::<f64>();
        self.duration_s += w_s;
        self.samples += 1;
    }

    pub fn figures(&self) -> TrackingFigures {
        let ratio = |a: f64, b: f64| if b > 0.0 { (a / b).sqrt() } else { f64::NAN };
        TrackingFigures {
            e_t_pos: ratio(self.err[0], self.des[0]),
            e_b_pos: ratio(self.err[1], self.des[1]),
            e_t_rate: ratio(self.err[2], self.des[2]),
            e_b_rate: ratio(self.err[3], self.des[3]),
            tau_norm_knm: self.tau_sq.sqrt() / 1000.0,
            duration_s: self.duration_s,
            samples: self.samples,
        }
    }
}

/// Builds the measurement the controller needs from a plant state `(q, q')` with the plant
/// model's kinematics (what the sensors would report).
pub fn measure(plant: &Srms, q: &VecQ, qd: &VecQ) -> SrmsMeasurement {
    let (rho, rho_dot) = plant.ee_state(q, qd);
    let mut m = SrmsMeasurement {
        rho,
        rho_dot,
        ..Default::default()
    };
    for i in 0..6 {
        m.theta_rad[i] = q[i];
        m.theta_dot_rad_s[i] = qd[i];
    }
    for i in 0..NQ - 6 {
        m.q_e[i] = q[6 + i];
    }
    m
}

/// The diagonal of the joint-space inertia of the arm's links alone (payload removed) at
/// `theta_rad`, kg m^2. The mass matrix is affine in the payload's scale, so the links' part is
/// `2 M(s) - M(2 s)` for any scale `s` of the model (no model with a zero payload is needed).
pub fn links_inertia_diagonal(
    params: &SrmsParams,
    theta_rad: &[f64; 6],
) -> Result<[f64; 6], MuTipError> {
    let q = rigid_q(theta_rad);
    let m1 = Srms::new(*params)?.mass_matrix(&q);
    let m2 = Srms::new(SrmsParams {
        payload_scale: 2.0 * params.payload_scale,
        ..*params
    })?
    .mass_matrix(&q);
    let mut d = [0.0; 6];
    for i in 0..6 {
        d[i] = 2.0 * m1[(i, i)] - m2[(i, i)];
    }
    Ok(d)
}

/// The share of the move from `theta0` to `theta_final` that `theta_rad` has made: the
/// least-squares projection of its joints onto the move (0 at the start, 1 at the end; not
/// clamped). 0 for a move of no length.
pub fn share_of_move(theta0: &[f64; 6], theta_final: &[f64; 6], theta_rad: &[f64; 6]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..6 {
        let d = theta_final[i] - theta0[i];
        num += d * (theta_rad[i] - theta0[i]);
        den += d * d;
    }
    if den > 0.0 && num.is_finite() {
        num / den
    } else {
        0.0
    }
}

/// The time along (37) from `theta0` to `theta_final` in `t_final_s`, s in `[0, T]`, whose
/// joint angles are nearest `theta_rad`: its [`share_of_move`] mapped back through (37)'s
/// monotone profile.
pub fn time_along(
    theta0: &[f64; 6],
    theta_final: &[f64; 6],
    t_final_s: f64,
    theta_rad: &[f64; 6],
) -> f64 {
    let share = share_of_move(theta0, theta_final, theta_rad);
    if share <= 0.0 {
        return 0.0;
    }
    if share >= 1.0 {
        return t_final_s;
    }
    // (37)'s share of the move at t rises monotonically from 0 to 1 over [0, T].
    let (mut lo, mut hi) = (0.0, t_final_s);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if trajectory37(0.0, 1.0, t_final_s, mid).0 < share {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Why the tip controller refused a configuration or a plan.
#[derive(Debug, Clone, PartialEq)]
pub enum MuTipError {
    /// A named parameter outside its domain: `"{name} must be {requirement}, got {value}"`.
    InvalidParameter {
        name: &'static str,
        value: f64,
        requirement: &'static str,
    },
    /// Parameters that must be positive together: `"{names} must be > 0"`.
    NotPositive { names: &'static str },
    /// Trajectory end points or a start state that are not finite; the text names which.
    NonFinite { what: &'static str },
    /// The designer's model refused its parameters.
    Model(rtcd_sim::SimError),
}

impl std::fmt::Display for MuTipError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MuTipError::InvalidParameter {
                name,
                value,
                requirement,
            } => write!(f, "{name} must be {requirement}, got {value}"),
            MuTipError::NotPositive { names } => write!(f, "{names} must be > 0"),
            MuTipError::NonFinite { what } => f.write_str(what),
            MuTipError::Model(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for MuTipError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            MuTipError::Model(e) => Some(e),
            _ => None,
        }
    }
}

impl From<rtcd_sim::SimError> for MuTipError {
    fn from(e: rtcd_sim::SimError) -> Self {
        MuTipError::Model(e)
    }
}

/// Callers that report errors as text keep using `?` into `String`.
impl From<MuTipError> for String {
    fn from(e: MuTipError) -> String {
        e.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_nearest_a_pose_on_the_manoeuvre_is_its_own_time() {
        let c = MuTip::new(MuTipConfig::default()).unwrap();
        let cfg = c.config();
        let t_final = cfg.t_final_s;
        let time_nearest =
            |th: &[f64; 6]| time_along(&cfg.theta0_rad, &cfg.theta_final_rad, t_final, th);
        for t in [0.0, 0.7, 5.0, 10.0, 13.3, 19.9, t_final] {
            let th = c.desired_joints(t).0;
            let back = time_nearest(&th);
            // (37) is flat at its ends: the inverse is ill-conditioned there, to about 1e-4 s.
            assert!((back - t).abs() < 1e-3, "t {t}: {back}");
        }
        // Off the path, beyond its ends: clamped to them.
        assert_eq!(time_nearest(&[-1.0; 6]), 0.0);
        assert_eq!(time_nearest(&[2.0; 6]), t_final);
        // One joint off the line: the least-squares share, between its neighbours' times.
        let mut th = c.desired_joints(10.0).0;
        th[0] += 0.01;
        let t = time_nearest(&th);
        assert!(t > 10.0 && t < 10.5, "{t}");
        // A plan from elsewhere ends at the same pose, at its own T.
        let mut r = MuTip::new(MuTipConfig::default()).unwrap();
        let start = [0.1, 0.3, 0.2, 0.2, 0.25, 0.3];
        let rate = [0.02, -0.01, 0.03, 0.0, 0.01, -0.02];
        r.replan(start, rate, 4.0).unwrap();
        let (end, end_rate) = r.desired_joints(4.0);
        let (at0, rate0) = r.desired_joints(0.0);
        for i in 0..6 {
            assert!((end[i] - 0.4).abs() < 1e-12 && end_rate[i].abs() < 1e-12);
            assert!((at0[i] - start[i]).abs() < 1e-12, "{at0:?}");
        }
        // The plan starts at the arm's rate (just inside, where (37)'s own rate is ~0).
        let (_, rate_in) = r.desired_joints(1e-6);
        for i in 0..6 {
            assert!(
                (rate_in[i] - rate[i]).abs() < 1e-6,
                "{rate_in:?} vs {rate:?}"
            );
        }
        let _ = rate0;
        assert!(r.replan([0.0; 6], [0.0; 6], 0.0).is_err());
    }

    /// The joints found for a bent arm's output have that output as their rigid pose.
    #[test]
    fn a_bumpless_start_comes_near_the_law_output_of_a_bent_arm() {
        let c = MuTip::new(MuTipConfig::default()).unwrap();
        let plant = Srms::new(SrmsParams::default()).unwrap();
        let mut q = VecQ::zeros();
        let theta = [0.2, 0.25, 0.15, 0.2, 0.3, 0.18];
        for i in 0..6 {
            q[i] = theta[i];
        }
        // Booms bent: the tip away from F(theta).
        for i in 6..18 {
            q[i] = 0.01 * (i as f64 - 11.0);
        }
        let m = measure(&plant, &q, &VecQ::zeros());
        let (th0, _) = c.bumpless_start(&m).expect("a finite answer");
        let (f0, _, _) = plant.rigid_kinematics(&th0);
        let (f_now, _, _) = plant.rigid_kinematics(&theta);
        let mu = c.config().mu;
        let (mut before, mut after) = (0.0f64, 0.0f64);
        for i in 0..6 {
            let want = mu * m.rho[i] + (1.0 - mu) * f_now[i];
            before = before.max(wrap_angle(f_now[i] - want).abs());
            after = after.max(wrap_angle(f0[i] - want).abs());
        }
        eprintln!("output from F(theta): {before:.3e}, from F(found): {after:.3e}");
        // Far nearer the output than the measured joints' pose.
        assert!(after < 0.2 * before, "{after} vs {before}");
    }

    #[test]
    fn gains_are_symmetric_positive_definite() {
        let c = MuTip::new(MuTipConfig::default()).unwrap();
        let (kp, kd) = c.gains();
        assert!((kp - kp.transpose()).amax() < 1e-9 * kp.amax());
        assert!(kp.symmetric_eigenvalues().min() > 0.0);
        assert!(
            (kd - kp * (2.0 / 2.0)).amax() < 1e-9 * kd.amax(),
            "Kd = 2 zeta / Omega Kp"
        );
    }

    /// The two readings of (34) agree at the terminal pose and differ elsewhere; the own-pose
    /// gains stay symmetric positive definite along the manoeuvre.
    #[test]
    fn gain_readings_agree_at_the_terminal_pose_only() {
        let own = MuTip::new(MuTipConfig::default()).unwrap();
        let term = MuTip::new(MuTipConfig {
            gain_pose: GainPose::Terminal,
            ..Default::default()
        })
        .unwrap();
        let (kp_t, _) = term.gains();
        let (kp_end, _) = own.gains_at(&[0.4; 6]);
        assert!((kp_end - kp_t).amax() < 1e-9 * kp_t.amax());
        assert!((term.gains_at(&[0.0; 6]).0 - kp_t).amax() < 1e-9 * kp_t.amax());
        for th in [0.0, 0.1, 0.2, 0.3] {
            let (kp, kd) = own.gains_at(&[th; 6]);
            // The law's matrix-vector path is the same matrix.
            let (f, _, _) = own.model.rigid_kinematics(&[th; 6]);
            let w = Vec6::new(0.3, -1.0, 2.0, 0.01, -0.2, 0.5);
            let a = own.apply_gain_matrix(&f, &w) * own.cfg.omega_rad_s.powi(2);
            assert!((a - kp * w).amax() < 1e-9 * (kp * w).amax(), "theta {th}");
            assert!((kp - kp_t).amax() > 1e-3 * kp_t.amax(), "theta {th}");
            assert!((kp - kp.transpose()).amax() < 1e-9 * kp.amax());
            assert!(kd.symmetric_eigenvalues().min() > 0.0, "theta {th}");
        }
    }

    #[test]
    fn zero_torque_at_rest_on_target() {
        // At rest on the terminal pose after T, with no elastic deflection: no torque.
        let c = MuTip::new(MuTipConfig::default()).unwrap();
        let plant = Srms::new(SrmsParams::default()).unwrap();
        let mut q = VecQ::zeros();
        for i in 0..6 {
            q[i] = 0.4;
        }
        let m = measure(&plant, &q, &VecQ::zeros());
        let tau = c.torque(25.0, &m);
        assert!(tau.iter().all(|t| t.abs() < 1e-6), "{tau:?}");
        // Off target: restoring torque opposes the error (positive work against it).
        let mut q2 = q;
        q2[1] += 0.01;
        let tau2 = c.torque(25.0, &measure(&plant, &q2, &VecQ::zeros()));
        assert!(tau2[1] < 0.0, "{tau2:?}");
    }

    #[test]
    fn feedforward_matches_rigid_payload_dynamics() {
        // Rigid arm (q_e = 0) following the desired joints exactly: the FF torque equals
        // J_hat^T (M_t v_d' + v_d x M_t v_d), checked against finite differences of the
        // payload momentum.
        let c = MuTip::new(MuTipConfig::ff23()).unwrap();
        let plant = Srms::new(SrmsParams::default()).unwrap();
        let t = 7.0;
        let (th, thd) = c.desired_joints(t);
        let mut q = VecQ::zeros();
        let mut qd = VecQ::zeros();
        for i in 0..6 {
            q[i] = th[i];
            qd[i] = thd[i];
        }
        let tau = c.torque(t, &measure(&plant, &q, &qd));
        let (_, _, jh) = plant.rigid_kinematics(&th);
        let mt = plant.params().payload_mass_matrix();
        let (_, _, v0) = c.desired(t);
        let dv = (c.desired(t + 1e-3).2 - c.desired(t - 1e-3).2) / 2e-3;
        let w = mt * dv + v_cross(&v0) * (mt * v0);
        let expect = jh.transpose() * w;
        for i in 0..6 {
            assert!(
                (tau[i] - expect[i]).abs() < 1e-4 * expect.amax(),
                "{tau:?} {expect:?}"
            );
        }
        assert!(expect.amax() > 1.0);
    }

    #[test]
    fn inner_plus_outer_is_the_whole_law() {
        let c = MuTip::new(MuTipConfig::default()).unwrap();
        let plant = Srms::new(SrmsParams::default()).unwrap();
        let mut q = VecQ::zeros();
        let mut qd = VecQ::zeros();
        for i in 0..NQ {
            q[i] = 0.1 + 0.01 * i as f64;
            qd[i] = 0.02 - 0.001 * i as f64;
        }
        let m = measure(&plant, &q, &qd);
        let (a, b, c2) = (
            c.torque(3.0, &m),
            c.inner_rate_torque(&m.theta_rad, &m.theta_dot_rad_s),
            c.outer_torque(3.0, &m),
        );
        for i in 0..6 {
            assert!((a[i] - b[i] - c2[i]).abs() <= 1e-9 * a[i].abs().max(1.0));
        }
        assert!(b.iter().any(|v| v.abs() > 1.0), "{b:?}");
    }

    /// The analytic `v_d'` (one acceleration pass of the rigid chain) against the central
    /// difference of `v_d` it replaced, and `v_d = P_t(rho_d) rho_d'`.
    #[test]
    fn reference_rate_matches_finite_differences() {
        let c = MuTip::new(MuTipConfig::default()).unwrap();
        for t in [0.5, 3.0, 7.0, 13.0, 19.5] {
            let r = c.reference(t, 1.0, 0.0);
            let dt = 1e-4;
            let fd = (c.desired(t + dt).2 - c.desired(t - dt).2) / (2.0 * dt);
            assert!(
                (r.v_d_dot - fd).amax() < 1e-7 * fd.amax().max(1e-3),
                "t = {t}: {} vs {fd}",
                r.v_d_dot
            );
            let pv = p_t(&r.rho_d) * Vec6::from_column_slice(&r.rho_d_dot);
            assert!((pv - r.v_d).amax() < 1e-12 * r.v_d.amax().max(1e-9));
        }
    }

    /// Wall time of one evaluation (run in release: `cargo test --release -p rtcd-control --lib
    /// mutip::tests::time_torque -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn time_torque() {
        let c = MuTip::new(MuTipConfig::default()).unwrap();
        let plant = Srms::new(SrmsParams::default()).unwrap();
        let mut q = VecQ::zeros();
        for i in 0..6 {
            q[i] = 0.2;
        }
        let m = measure(&plant, &q, &(q * 0.1));
        let n = 100_000;
        let t0 = std::time::Instant::now();
        let mut acc = 0.0;
        for k in 0..n {
            acc += c.torque(1e-4 * k as f64, &m)[0];
        }
        let us = t0.elapsed().as_secs_f64() / n as f64 * 1e6;
        eprintln!("MuTip::torque: {us:.3} us per call ({acc:.3e})");
    }

    /// With the joint loop on, the whole law is (32) plus `-K_j (theta - theta_d) - D_j
    /// (theta' - theta_d')`, and the drives' part plus the outer loop's is the whole law.
    #[test]
    fn the_joint_loop_adds_a_joint_pd_about_the_plan_split_between_drive_and_outer() {
        let on = MuTipConfig {
            joint_loop: JointLoop {
                omega_rad_s: 2.0,
                zeta: 1.0,
            },
            ..Default::default()
        };
        let paper = MuTip::new(MuTipConfig::default()).unwrap();
        let c = MuTip::new(on).unwrap();
        let plant = Srms::new(SrmsParams::default()).unwrap();
        let (k, d) = c.joint_loop_gains();
        let full = plant.mass_matrix(&{
            let mut q = VecQ::zeros();
            q.fixed_rows_mut::<6>(0).fill(0.4);
            q
        });
        for i in 0..6 {
            // The links' own inertia: positive, and far below the payload-laden one.
            let m = k[i] / 4.0;
            assert!(m > 0.0 && m < 0.05 * full[(i, i)], "joint {i}: {m}");
            assert!((d[i] - 4.0 * m).abs() <= 1e-9 * d[i], "2 zeta omega m");
        }
        assert_eq!(paper.joint_loop_gains().0, [0.0; 6]);
        let mut q = VecQ::zeros();
        let mut qd = VecQ::zeros();
        for i in 0..NQ {
            q[i] = 0.1 + 0.01 * i as f64;
            qd[i] = 0.02 - 0.001 * i as f64;
        }
        let m = measure(&plant, &q, &qd);
        let t = 3.0;
        let r = c.reference(t, 1.0, 0.0);
        let (th_d, thd_d) = c.desired_joints(t);
        assert_eq!((r.theta_d_rad, r.theta_d_dot_rad_s), (th_d, thd_d));
        let (a, b) = (c.torque(t, &m), paper.torque(t, &m));
        let (drive, outer) = (
            c.drive_loop_torque(&m.theta_rad, &m.theta_dot_rad_s),
            c.outer_torque(t, &m),
        );
        for i in 0..6 {
            let pd = -k[i] * (m.theta_rad[i] - th_d[i]) - d[i] * (m.theta_dot_rad_s[i] - thd_d[i]);
            assert!(
                (a[i] - b[i] - pd).abs() <= 1e-9 * a[i].abs().max(1.0),
                "joint {i}"
            );
            assert!((drive[i] + outer[i] - a[i]).abs() <= 1e-9 * a[i].abs().max(1.0));
        }
        // Off, the drives' part is the joint-rate part of (32) alone.
        assert_eq!(
            paper.drive_loop_torque(&m.theta_rad, &m.theta_dot_rad_s),
            paper.inner_rate_torque(&m.theta_rad, &m.theta_dot_rad_s)
        );
        // Feedforward only: no joint loop either.
        let ff = MuTip::new(MuTipConfig {
            feedback: false,
            ..on
        })
        .unwrap();
        assert_eq!(ff.joint_loop_gains().1, [0.0; 6]);
    }

    /// The joint loop's planned part is taken from the reference the law tracks: `theta_d` is
    /// the plan at the clock's time, `rho_d` its rigid pose, and `theta_d'` moves with the
    /// clock's rate, so that nothing of the rate part is left once the clock halts.
    #[test]
    fn the_joint_loop_feedforward_follows_the_clock_and_halts_with_it() {
        let c = MuTip::new(MuTipConfig {
            joint_loop: JointLoop {
                omega_rad_s: 2.0,
                zeta: 1.0,
            },
            ..Default::default()
        })
        .unwrap();
        let (k, d) = c.joint_loop_gains();
        let s = 7.0;
        let (th, thd) = c.desired_joints(s);
        assert!(thd.iter().all(|v| v.abs() > 1e-3), "moving at {s} s");
        for rate in [1.0, 0.5, 0.0] {
            let r = c.reference(s, rate, -0.3);
            assert_eq!(r.theta_d_rad, th);
            let (pose, _, _) = c.model.rigid_kinematics(&r.theta_d_rad);
            for i in 0..6 {
                assert!(wrap_angle(pose[i] - r.rho_d[i]).abs() < 1e-9, "rho_d[{i}]");
            }
            let ff = c.joint_loop_feedforward(&r);
            for i in 0..6 {
                let want = k[i] * th[i] + d[i] * rate * thd[i];
                assert!(
                    (ff[i] - want).abs() <= 1e-12 * want.abs().max(1.0),
                    "rate {rate}, joint {i}: {} against {want}",
                    ff[i]
                );
            }
        }
        let halted = c.joint_loop_feedforward(&c.reference(s, 0.0, 0.0));
        for i in 0..6 {
            assert_eq!(halted[i], k[i] * th[i], "joint {i}: no rate part at a halt");
        }
    }

    #[test]
    fn bad_config_rejected() {
        for cfg in [
            MuTipConfig {
                joint_loop: JointLoop {
                    omega_rad_s: -1.0,
                    zeta: 1.0,
                },
                ..Default::default()
            },
            MuTipConfig {
                joint_loop: JointLoop {
                    omega_rad_s: 2.0,
                    zeta: f64::NAN,
                },
                ..Default::default()
            },
            MuTipConfig {
                mu: 1.5,
                ..Default::default()
            },
            MuTipConfig {
                beta_t: 0.0,
                ..Default::default()
            },
            MuTipConfig {
                t_final_s: f64::NAN,
                ..Default::default()
            },
        ] {
            assert!(MuTip::new(cfg).is_err());
        }
    }
}
