//! The simulated SRMS arm: the full nonlinear model (1) integrated by the implicit midpoint
//! rule, one or more steps a task period, with the joint drives modelled on it. Each drive
//! applies the torque its actuator process reports (held over the period) plus its own fast
//! joint-rate loop, the part `-(1 - mu) J^T K_d J theta'` of the mu-tip law that a 1 kHz sampled
//! loop cannot run (see [`rtcd::tasks::srms`]), and the joint loop's measured part
//! `-K_j theta - D_j theta'` when configured (`MuTip::drive_loop_torque`). That loop is evaluated inside the integrator, as
//! an analogue or drive-firmware velocity loop acts continuously; it runs only while the
//! actuator reports DRIVING (its safe output is 0 N m, loop included).

use rtcd::config::Config;

use crate::error::BenchError;
use rtcd::tasks::srms::{build_law, JOINTS};
use rtcd_control::mutip::MuTip;
use rtcd_hal::wire::SrmsSensors;
use rtcd_sim::srms::{MidpointWorkspace, Srms, SrmsParams, VecQ, N_ELASTIC};

use crate::config::SrmsWorld;

/// The arm, its state and the drives' rate loop. Stepping allocates nothing (an integrator
/// failure's message aside).
pub struct SimulatedArm {
    model: Srms,
    drive_loop: MuTip,
    /// The joints' brakes, engaged whenever the drives are not driving (safe output, latched, or
    /// no drive at all): each joint damped on its own, `-c_i theta'_i`, with `c_i` its locked
    /// inertia at the initial pose over [`BRAKE_TIME_S`]. A 15 t payload moving at up to 1 m/s
    /// is not stopped at once by any brake: it coasts on, and a re-armed task plans the rest
    /// of its manoeuvre from where the arm then is.
    brake_nm_s_per_rad: [f64; JOINTS],
    q: VecQ,
    qd: VecQ,
    ws: MidpointWorkspace,
    t_s: f64,
    h_s: f64,
    substeps: u32,
}

impl SimulatedArm {
    /// The arm of `world`, at rest at its initial joint angles, stepping the task period of
    /// `cfg` in `world.substeps` steps; its drives' rate loop is the configured law's.
    pub fn new(cfg: &Config, world: &SrmsWorld) -> Result<Self, BenchError> {
        let p = world;
        let model =
            Srms::new(SrmsParams::with_payload_scale(p.payload_scale)).map_err(|source| {
                BenchError::Model {
                    part: "srms",
                    source,
                }
            })?;
        let mut q = VecQ::zeros();
        for (i, th) in p.theta_initial_rad.iter().enumerate() {
            q[i] = *th;
        }
        let period_s = cfg.srms.task.period_ns() as f64 * 1e-9;
        let mut drive_loop = build_law(cfg)?;
        drive_loop.set_start(p.theta_initial_rad);
        let m = model.mass_matrix(&q);
        let mut brake_nm_s_per_rad = [0.0; JOINTS];
        for (i, c) in brake_nm_s_per_rad.iter_mut().enumerate() {
            *c = m[(i, i)] / BRAKE_TIME_S;
        }
        Ok(Self {
            model,
            drive_loop,
            brake_nm_s_per_rad,
            q,
            qd: VecQ::zeros(),
            ws: MidpointWorkspace::default(),
            t_s: 0.0,
            h_s: period_s / p.substeps as f64,
            substeps: p.substeps,
        })
    }

    /// The sensors' sample now (exact: the simulated sensors have no noise).
    pub fn sample(&self, applied_report_seq: u64) -> SrmsSensors {
        let (rho, rho_dot) = self.model.ee_state(&self.q, &self.qd);
        let mut s = SrmsSensors {
            ee_pose_m_rad: rho,
            ee_rate_m_s_rad_s: rho_dot,
            applied_report_seq,
            ..Default::default()
        };
        for i in 0..JOINTS {
            s.theta_rad[i] = self.q[i];
            s.theta_dot_rad_s[i] = self.qd[i];
        }
        for i in 0..N_ELASTIC {
            s.elastic_m_rad[i] = self.q[JOINTS + i];
        }
        s
    }

    /// Integrates `periods` task periods with the drives applying `outer_nm` held and, when
    /// `driving`, their rate loop; otherwise the brakes hold the joints (no outer torque). A
    /// free arm is not a safe one: with 0 N m the booms' strain energy spins the joints up to
    /// several rad/s within a second. A one-line error if the integrator fails (the state is
    /// then not to be trusted).
    pub fn step(
        &mut self,
        outer_nm: &[f64; JOINTS],
        driving: bool,
        periods: u64,
    ) -> Result<(), rtcd_sim::SimError> {
        let outer = if driving { *outer_nm } else { [0.0; JOINTS] };
        let brake = self.brake_nm_s_per_rad;
        let drive_loop = &self.drive_loop;
        for _ in 0..periods * self.substeps as u64 {
            self.model.step_midpoint_dyn(
                &mut self.ws,
                self.t_s,
                self.h_s,
                &mut self.q,
                &mut self.qd,
                &mut |_, q, qd| {
                    let mut tau = outer;
                    if driving {
                        let mut th = [0.0; JOINTS];
                        let mut thd = [0.0; JOINTS];
                        for i in 0..JOINTS {
                            th[i] = q[i];
                            thd[i] = qd[i];
                        }
                        let inner = drive_loop.drive_loop_torque(&th, &thd);
                        for i in 0..JOINTS {
                            tau[i] += inner[i];
                        }
                    } else {
                        for i in 0..JOINTS {
                            tau[i] = -brake[i] * qd[i];
                        }
                    }
                    tau
                },
            )?;
            self.t_s += self.h_s;
        }
        Ok(())
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Model evaluations so far (the integrator's cost).
    pub fn model_evals(&self) -> u64 {
        self.ws.evals
    }

    /// Largest |elastic coordinate| now.
    pub fn elastic_max(&self) -> f64 {
        self.q.rows(JOINTS, N_ELASTIC).amax()
    }

    /// Largest |joint rate| now, rad/s.
    pub fn joint_rate_max(&self) -> f64 {
        self.qd.rows(0, JOINTS).amax()
    }
}

/// The joint brakes' time constant on the locked inertia outboard of each joint, s. Much
/// shorter and the brake is stiffer than the implicit midpoint rule at 1 ms can damp: at 0.05 s
/// the joints between the heavy payload and the light boom tips rang at the step's Nyquist
/// rate (rates of 45 rad/s).
pub const BRAKE_TIME_S: f64 = 0.5;
