//! The daemon's configuration: one TOML file (default /etc/rtcd/rtcd.toml).
//!
//! Unknown keys are errors, every value is checked, and every error is one line naming the key and
//! the reason. The daemon exits with [`EXIT_CONFIG`] (EX_CONFIG, 78) on an invalid file; SIGHUP
//! reloads it, and an invalid new file is refused while the running one stays in force.
//!
//! `config/rtcd.toml` in the repository documents every key; `rtcd-bench demo` uses it.

use rtcd_control::catchup::CatchUpConfig;
use serde::Deserialize;

use std::path::{Path, PathBuf};

/// Where the daemon looks without `--config`.
pub const DEFAULT_PATH: &str = "/etc/rtcd/rtcd.toml";

/// The example configuration shipped in the repository, documented key by key.
pub const EXAMPLE: &str = include_str!("../../config/rtcd.toml");

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Keeps several daemons (or test runs) apart: part of every service name.
    #[serde(default = "default_instance")]
    pub instance: String,
    #[serde(default)]
    pub rt: RtConfig,
    #[serde(default)]
    pub telemetry: TelemetryConfig,
    #[serde(default)]
    pub conveyor: ConveyorConfig,
    #[serde(default)]
    pub sonar: SonarConfig,
    #[serde(default)]
    pub srms: SrmsConfig,
}

/// The SRMS arm's task: Damaren's mu-tip controller on the flexible 6-joint arm with its payload.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SrmsConfig {
    pub enabled: bool,
    pub task: TaskConfig,
    pub control: SrmsControl,
    pub limits: SrmsLimits,
    pub actuator: SrmsActuatorConfig,
    /// The sonar-guarded zone of the arm (`brake_v_s_per_m` is the conveyor's and not read
    /// here: the arm's stop takes `srms.control.stop_ramp_s`).
    pub protective_zone: ProtectiveZone,
}

impl Default for SrmsConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            // Below the conveyor's servo task: the arm's simulation is the heavy process on a
            // bench, and it must not delay the conveyor's loop.
            // Five periods of staleness: the simulated arm's implicit integrator takes several
            // milliseconds for an occasional period in the manoeuvre's transient.
            task: TaskConfig {
                priority: 70,
                stale_after_periods: 5,
                ..TaskConfig::default()
            },
            control: SrmsControl::default(),
            limits: SrmsLimits::default(),
            actuator: SrmsActuatorConfig::default(),
            protective_zone: ProtectiveZone::default(),
        }
    }
}

/// Table II's controller cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SrmsController {
    /// FB(2,3): feedback and feedforward, approximate Jacobian, known payload (the paper's).
    Fb23,
    /// FB(2,4): as FB(2,3) with the designer believing half the payload.
    Fb24,
    /// FF(1,3): feedforward only, full Jacobian (reads the elastic coordinates).
    Ff13,
    /// FF(2,3): feedforward only, approximate Jacobian.
    Ff23,
}

/// The mu-tip law and the manoeuvre.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SrmsControl {
    /// "fb23", "fb24", "ff13" or "ff23".
    pub controller: SrmsController,
    /// The payload scale the designer knows of (Table II's beta_t; a bench runs its sweep by
    /// scaling the simulated payload alike).
    pub beta_t: f64,
    pub mu: f64,
    /// Omega and zeta of the gains (34).
    pub omega_rad_s: f64,
    pub zeta: f64,
    /// Duration of the manoeuvre (37), s.
    pub t_final_s: f64,
    /// Where the manoeuvre ends, rad (it starts where the arm is when first armed).
    pub theta_final_rad: [f64; 6],
    /// The protective stop slows the trajectory's clock to a halt over this time, and a resume
    /// brings it back to speed over the same, s.
    pub stop_ramp_s: f64,
    /// The drives' joint loop about the planned joint motion (`rtcd_control::mutip::JointLoop`):
    /// its bandwidth on the links' own inertia, rad/s (0: off, the paper's law), and damping
    /// ratio. Off by default: at 2 rad/s, zeta 1, the loop linearised along the manoeuvre is
    /// stable but for the axial boom modes (`rtcd-lab srms stability`; the paper's law has
    /// eigenvalues up to +0.24 1/s near the start), but it costs the 15 t payload's tracking:
    /// the law drives the joints ahead of the rigid plan by the booms' deflection (2-4e-2 rad
    /// at t = 1 s, where the plan has moved 3e-4 rad) and the joint loop pulls them back, its
    /// damping most of all. The tip is then 14 mm off at t = 1 s (5 mm without) and 37 mm off
    /// the halted reference in a protective stop (14 mm without). With zeta 0.2 at 2 rad/s:
    /// 9 mm and 19 mm, and the loop along the manoeuvre at -0.050 1/s without the axial modes
    /// (-0.114 with zeta 1).
    pub joint_loop_omega_rad_s: f64,
    pub joint_loop_zeta: f64,
}

impl Default for SrmsControl {
    fn default() -> Self {
        let m = rtcd_control::mutip::MuTipConfig::default();
        Self {
            controller: SrmsController::Fb23,
            beta_t: m.beta_t,
            mu: m.mu,
            omega_rad_s: m.omega_rad_s,
            zeta: m.zeta,
            t_final_s: m.t_final_s,
            theta_final_rad: m.theta_final_rad,
            stop_ramp_s: 1.0,
            joint_loop_omega_rad_s: 0.0,
            joint_loop_zeta: 1.0,
        }
    }
}

impl SrmsControl {
    /// The controller's configuration (the start is set when the arm is armed).
    pub fn mutip(&self) -> rtcd_control::mutip::MuTipConfig {
        use rtcd_control::mutip::MuTipConfig;
        let base = match self.controller {
            SrmsController::Fb23 => MuTipConfig::default(),
            SrmsController::Fb24 => MuTipConfig::fb24(),
            SrmsController::Ff13 => MuTipConfig::ff13(),
            SrmsController::Ff23 => MuTipConfig::ff23(),
        };
        MuTipConfig {
            beta_t: self.beta_t,
            mu: self.mu,
            omega_rad_s: self.omega_rad_s,
            zeta: self.zeta,
            t_final_s: self.t_final_s,
            theta_final_rad: self.theta_final_rad,
            joint_loop: rtcd_control::mutip::JointLoop {
                omega_rad_s: self.joint_loop_omega_rad_s,
                zeta: self.joint_loop_zeta,
            },
            ..base
        }
    }
}

/// The arm's safety limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SrmsLimits {
    /// Largest joint torque the daemon commands, each joint, N m.
    pub torque_limit_nm: f64,
    /// |theta| beyond this is out of travel, rad.
    pub joint_limit_rad: f64,
    /// |theta'| beyond this is a fault, rad/s.
    pub joint_rate_limit_rad_s: f64,
    /// |elastic coordinate| beyond this is a fault (m, or rad for torsion).
    pub elastic_limit: f64,
}

impl Default for SrmsLimits {
    fn default() -> Self {
        Self {
            torque_limit_nm: 1_000_000.0,
            joint_limit_rad: std::f64::consts::PI,
            joint_rate_limit_rad_s: 5.0,
            elastic_limit: 1.0,
        }
    }
}

/// The SRMS joint drives (rtcd-actuator --plant srms).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SrmsActuatorConfig {
    /// No fresh command within this many of the task's periods: latch 0 N m.
    pub freshness_periods: u32,
    /// The drives' own torque limit, each joint, N m (applied after the daemon's).
    pub torque_limit_nm: f64,
    pub busy_poll: bool,
}

impl Default for SrmsActuatorConfig {
    fn default() -> Self {
        Self {
            freshness_periods: 3,
            torque_limit_nm: 1_200_000.0,
            busy_poll: false,
        }
    }
}

/// The ultrasonic array's task.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SonarConfig {
    pub enabled: bool,
    /// Pings per second (the task's rate).
    pub ping_rate_hz: f64,
    /// SCHED_FIFO priority: below the servo tasks'.
    pub priority: u8,
    pub cpu: Option<usize>,
}

impl Default for SonarConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            ping_rate_hz: 25.0,
            priority: 40,
            cpu: None,
        }
    }
}

/// The zone the sonar guards for the conveyor: an echo inside it brings the table to a
/// controlled stop; motion resumes once the zone has been clear for `clear_ms`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProtectiveZone {
    /// Guard the conveyor with the sonar's detections (needs [sonar] enabled).
    pub enabled: bool,
    pub range_min_m: f64,
    pub range_max_m: f64,
    pub bearing_min_deg: f64,
    pub bearing_max_deg: f64,
    pub clear_ms: u32,
    /// No detections message for this long counts as an occupied zone (a silent guard is no
    /// guard).
    pub sonar_timeout_ms: u32,
    /// Braking gain of the controlled stop, V per (m/s) of table speed.
    pub brake_v_s_per_m: f64,
}

impl Default for ProtectiveZone {
    fn default() -> Self {
        Self {
            enabled: true,
            range_min_m: 0.5,
            range_max_m: 2.0,
            bearing_min_deg: -20.0,
            bearing_max_deg: 20.0,
            clear_ms: 1000,
            sonar_timeout_ms: 500,
            brake_v_s_per_m: 60.0,
        }
    }
}

fn default_instance() -> String {
    "main".into()
}

/// What to do when a real-time setting cannot take effect.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RtPolicy {
    /// Log what took effect and what did not, and go on.
    Warn,
    /// Refuse to start unless every setting took effect.
    Strict,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    pub policy: RtPolicy,
    /// mlockall(MCL_CURRENT | MCL_FUTURE) at start-up.
    pub mlockall: bool,
    /// Stack of each real-time thread touched at start so its pages are resident, KiB.
    pub prefault_stack_kib: u32,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            policy: RtPolicy::Warn,
            mlockall: true,
            prefault_stack_kib: 256,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryConfig {
    /// Folder of the trace files (one CSV a plant) and the run summary.
    pub trace_dir: String,
    /// Records the ring between the cycle and the writer holds (rounded up to a power of two).
    pub ring_records: u32,
    /// Runs of this instance kept in `trace_dir` (this one included); older ones are removed
    /// when a run starts.
    pub keep_runs: u32,
    /// MiB the kept runs may hold together; a run's own traces stay within it too (the
    /// oldest parts of a long run's traces go first).
    pub keep_mib: u64,
    /// A trace continues in a new part once its current part holds this many MiB.
    pub rotate_mib: u64,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            trace_dir: "/var/lib/rtcd/trace".into(),
            ring_records: 65_536,
            keep_runs: 20,
            keep_mib: 4096,
            rotate_mib: 256,
        }
    }
}

/// The conveyor tracking cell's task.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConveyorConfig {
    pub enabled: bool,
    pub task: TaskConfig,
    pub control: ConveyorControl,
    pub limits: ConveyorLimits,
    pub actuator: ActuatorConfig,
    pub model: ConveyorModel,
    pub protective_zone: ProtectiveZone,
}

impl Default for ConveyorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            task: TaskConfig::default(),
            control: ConveyorControl::default(),
            limits: ConveyorLimits::default(),
            actuator: ActuatorConfig::default(),
            model: ConveyorModel::default(),
            protective_zone: ProtectiveZone::default(),
        }
    }
}

/// Scheduling and lifecycle of one plant's task.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    /// Cycle rate, Hz (1 Hz to 20 kHz).
    pub rate_hz: f64,
    /// SCHED_FIFO priority, 1 to 99.
    pub priority: u8,
    /// CPU to pin the task's thread to; none = any.
    pub cpu: Option<usize>,
    /// No new sensor sample for this many periods: the plant goes to SafeStop.
    pub stale_after_periods: u32,
    /// In SafeStop, everything must be healthy for this long before the plant is re-armed, ms.
    pub rearm_after_ms: u32,
    /// On a stop request, safe commands are published for this long before shutdown, ms.
    pub safe_stop_ms: u32,
    /// An actuator that has not reported for this long is missing, ms.
    pub actuator_timeout_ms: u32,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            priority: 80,
            cpu: None,
            stale_after_periods: 2,
            rearm_after_ms: 500,
            safe_stop_ms: 10,
            actuator_timeout_ms: 100,
        }
    }
}

impl TaskConfig {
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

/// The conveyor's tracking law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConveyorLaw {
    /// PD with belt-speed feed-forward.
    Pd,
    /// The H-infinity controller synthesised at start-up (mixed sensitivity, Tustin at the rate).
    Hinf,
    /// The proximate time-optimal servo: full voltage through the catch-up on the model's
    /// braking curve, a linear region with integral action near the workpiece.
    Ptos,
}

/// What the law is fed while the relative sensor is saturated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SaturationMode {
    /// The raw, clipped reading (the paper's baseline).
    Raw,
    /// The predictive estimate from the belt and table encoders (the paper's method).
    Predictive,
}

/// The H-infinity design's weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HinfWeights {
    /// shared/specs/conveyor.md's starting point.
    Reference,
    /// The reference with a second low-frequency factor on W1 and W2 = 0.1 (ramp tracking).
    Tuned,
}

/// The table axis's tracking law and the tracking cycle.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConveyorControl {
    /// "hinf" or "pd".
    pub law: ConveyorLaw,
    /// "predictive" or "raw".
    pub saturation: SaturationMode,
    /// "tuned" or "reference".
    pub hinf_weights: HinfWeights,
    /// PD: proportional gain on the tracking error, V/m (also the homing law of every law).
    pub kp_v_per_m: f64,
    /// Derivative gain, V s/m.
    pub kd_v_s_per_m: f64,
    /// Time constant of the derivative's low-pass filter, s.
    pub derivative_filter_s: f64,
    /// Belt-speed feed-forward (1 = the full inverse of the servo gain, 0 = none).
    pub feedforward: f64,
    /// How long the table follows each workpiece before it returns home, s.
    pub track_s: f64,
    /// Home is reached when the table is within this distance of it, m.
    pub home_tolerance_m: f64,
    /// Tracking is settled when |e| stays within this, m (the spec: 0.5 mm).
    pub settle_band_m: f64,
    /// The "ptos" law: share of the braking authority its switching curve plans with (0..1].
    pub catch_up_decel_fraction: f64,
    /// Its velocity loop's gain m = K k2 (above 2; the linear region's bandwidth is about
    /// m / (1.41 tau)).
    pub catch_up_loop_gain: f64,
    /// Its linear region's integral action, rad/s (0 = none).
    pub catch_up_integral_rad_s: f64,
    /// Its state observer's poles, rad/s (below twice the task rate).
    pub catch_up_observer_rad_s: f64,
    /// Cycles from a sample to its command's application that the law predicts over (0 or 1).
    pub catch_up_delay_cycles: u32,
}

impl Default for ConveyorControl {
    fn default() -> Self {
        Self {
            law: ConveyorLaw::Ptos,
            saturation: SaturationMode::Predictive,
            hinf_weights: HinfWeights::Tuned,
            kp_v_per_m: 450.0,
            kd_v_s_per_m: 17.0,
            derivative_filter_s: 0.003,
            feedforward: 1.0,
            track_s: 1.5,
            home_tolerance_m: 1e-3,
            settle_band_m: 0.5e-3,
            catch_up_decel_fraction: 0.6,
            catch_up_loop_gain: 12.0,
            catch_up_integral_rad_s: 15.0,
            catch_up_observer_rad_s: 400.0,
            catch_up_delay_cycles: 0,
        }
    }
}

impl ConveyorControl {
    /// The "ptos" law's configuration on the model, the voltage limit and the task's period.
    pub fn catch_up(
        &self,
        model: &ConveyorModel,
        limits: &ConveyorLimits,
        task: &TaskConfig,
    ) -> CatchUpConfig {
        CatchUpConfig {
            decel_fraction: self.catch_up_decel_fraction,
            loop_gain: self.catch_up_loop_gain,
            integral_rad_s: self.catch_up_integral_rad_s,
            observer_rad_s: self.catch_up_observer_rad_s,
            delay_cycles: self.catch_up_delay_cycles,
            ..CatchUpConfig::new(
                model.gain_m_per_v_s,
                model.tau_s,
                limits.voltage_limit_v,
                1.0 / task.rate_hz,
            )
        }
    }
}

/// The cell's safety limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConveyorLimits {
    /// Largest command, V.
    pub voltage_limit_v: f64,
    /// Table travel, m: outside it the plant is stopped.
    pub table_min_m: f64,
    pub table_max_m: f64,
    /// Relative sensor half-range, m; readings beyond it are faults.
    pub sensor_range_m: f64,
    /// Fastest the table can move, m/s: an encoder reading that moves further between two
    /// samples jumped (the servo's gain times the voltage limit is 1 m/s).
    pub table_speed_max_m_per_s: f64,
    /// Fastest the belt can run, m/s (the same check on the belt encoder).
    pub belt_speed_max_m_per_s: f64,
}

impl Default for ConveyorLimits {
    fn default() -> Self {
        Self {
            voltage_limit_v: 10.0,
            table_min_m: -0.05,
            table_max_m: 0.60,
            sensor_range_m: 2e-3,
            table_speed_max_m_per_s: 1.5,
            belt_speed_max_m_per_s: 1.0,
        }
    }
}

/// The actuator process of a plant (rtcd-actuator).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorConfig {
    /// No fresh command within this many of the task's periods: latch the safe output.
    pub freshness_periods: u32,
    /// The drive's own output limit (applied after the daemon's), in the group's unit.
    pub output_limit: f64,
    /// Spin on the command port instead of sleeping on its event (lower latency, a whole core).
    pub busy_poll: bool,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        Self {
            freshness_periods: 3,
            output_limit: 10.0,
            busy_poll: false,
        }
    }
}

/// What the controller knows of the conveyor cell: the servo model its H-infinity design and
/// feed-forward are built on, and the scales of its sensors. The hardware's data sheet, not the
/// world: a simulated cell has its own parameters in the bench's configuration.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConveyorModel {
    /// Servo gain K: table speed per volt at steady state, m/(V s).
    pub gain_m_per_v_s: f64,
    /// Servo time constant tau, s.
    pub tau_s: f64,
    /// Whether the relative sensor has a saturation output.
    pub sensor_has_flag: bool,
    /// Relative sensor resolution, m.
    pub sensor_resolution_m: f64,
    /// Belt encoder counts per pulley revolution and the pulley's diameter, m.
    pub belt_counts_per_rev: u32,
    pub belt_pulley_diameter_m: f64,
    /// Table encoder count, m.
    pub table_count_m: f64,
}

impl Default for ConveyorModel {
    fn default() -> Self {
        Self {
            gain_m_per_v_s: 0.10,
            tau_s: 0.05,
            sensor_has_flag: true,
            sensor_resolution_m: 1e-6,
            belt_counts_per_rev: 2048,
            belt_pulley_diameter_m: 0.05,
            table_count_m: 10e-6,
        }
    }
}

impl ConveyorModel {
    /// Belt travel per encoder count, m.
    pub fn belt_count_m(&self) -> f64 {
        core::f64::consts::PI * self.belt_pulley_diameter_m / self.belt_counts_per_rev as f64
    }
}

/// Why a configuration was refused. Its text is one line: where, and why.
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigError {
    /// The file could not be read.
    Read { path: PathBuf, reason: String },
    /// Not TOML, or a key or type the schema does not have (the line and the reason).
    Parse(String),
    /// A value out of its range or inconsistent with another (the key and the reason).
    Invalid(String),
    /// One of the above, in this file.
    InFile {
        path: PathBuf,
        error: Box<ConfigError>,
    },
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ConfigError::Read { path, reason } => {
                write!(f, "{}: cannot read: {reason}", path.display())
            }
            ConfigError::Parse(why) | ConfigError::Invalid(why) => f.write_str(why),
            ConfigError::InFile { path, error } => write!(f, "{}: {error}", path.display()),
        }
    }
}

impl std::error::Error for ConfigError {}

impl From<ConfigError> for String {
    fn from(e: ConfigError) -> Self {
        e.to_string()
    }
}

/// Reads the file at `path` and parses it with `parse`; errors name the file.
pub fn load_with<T>(
    path: &Path,
    parse: impl FnOnce(&str) -> Result<T, ConfigError>,
) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    parse(&text).map_err(|e| ConfigError::InFile {
        path: path.to_path_buf(),
        error: Box::new(e),
    })
}

/// A configuration text as a TOML table with its `instance` and `telemetry.trace_dir` replaced:
/// how the demo and the test benches run the example beside an installed daemon without meeting
/// it. The caller may change more keys before checking the result with [`Config::parse`].
pub fn retarget(text: &str, instance: &str, trace_dir: &Path) -> Result<toml::Table, ConfigError> {
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| ConfigError::Parse(one_line_toml_error(&e, text)))?;
    table.insert("instance".into(), toml::Value::String(instance.to_string()));
    let tele = table
        .entry("telemetry")
        .or_insert_with(|| toml::Value::Table(Default::default()));
    match tele.as_table_mut() {
        Some(t) => {
            t.insert(
                "trace_dir".into(),
                toml::Value::String(trace_dir.display().to_string()),
            );
            Ok(table)
        }
        None => Err(ConfigError::Invalid("telemetry: must be a table".into())),
    }
}

impl Config {
    /// Parses and checks a TOML text. The error is one line: the key and the reason.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text)
            .map_err(|e| ConfigError::Parse(with_world_hint(one_line_toml_error(&e, text))))?;
        cfg.validate().map_err(ConfigError::Invalid)?;
        Ok(cfg)
    }

    /// Reads, parses and checks a file; the error names the file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_with(path, Self::parse)
    }

    pub fn validate(&self) -> Result<(), String> {
        rtcd_hal::services::validate_instance(&self.instance)
            .map_err(|e| format!("instance: {e}"))?;
        if self.rt.prefault_stack_kib > 8192 {
            return Err(format!(
                "rt.prefault_stack_kib: {} is above 8192 (the threads' stacks are 8 MiB)",
                self.rt.prefault_stack_kib
            ));
        }
        if self.telemetry.trace_dir.is_empty() {
            return Err("telemetry.trace_dir: must not be empty".into());
        }
        let t = &self.telemetry;
        if t.keep_runs == 0 {
            return Err("telemetry.keep_runs: must be at least 1 (the run itself)".into());
        }
        if !(1..=1 << 30).contains(&t.rotate_mib) {
            return Err(format!(
                "telemetry.rotate_mib: {} is outside 1..=1073741824",
                t.rotate_mib
            ));
        }
        if t.keep_mib < 2 * t.rotate_mib {
            return Err(format!(
                "telemetry.keep_mib: {} must hold at least two parts of telemetry.rotate_mib ({})",
                t.keep_mib, t.rotate_mib
            ));
        }
        if !(64..=1 << 22).contains(&self.telemetry.ring_records) {
            return Err(format!(
                "telemetry.ring_records: {} is outside 64..=4194304",
                self.telemetry.ring_records
            ));
        }
        let c = &self.conveyor;
        validate_task("conveyor.task", &c.task)?;
        let k = &c.control;
        finite_in("conveyor.control.kp_v_per_m", k.kp_v_per_m, 0.0, 1e6)?;
        finite_in("conveyor.control.kd_v_s_per_m", k.kd_v_s_per_m, 0.0, 1e5)?;
        finite_in(
            "conveyor.control.derivative_filter_s",
            k.derivative_filter_s,
            0.0,
            1.0,
        )?;
        finite_in("conveyor.control.feedforward", k.feedforward, 0.0, 2.0)?;
        finite_in("conveyor.control.track_s", k.track_s, 0.01, 3600.0)?;
        finite_in(
            "conveyor.control.home_tolerance_m",
            k.home_tolerance_m,
            1e-6,
            0.1,
        )?;
        finite_in("conveyor.control.settle_band_m", k.settle_band_m, 1e-6, 0.1)?;
        let l = &c.limits;
        finite_in(
            "conveyor.limits.voltage_limit_v",
            l.voltage_limit_v,
            1e-3,
            1000.0,
        )?;
        finite_in("conveyor.limits.table_min_m", l.table_min_m, -10.0, 10.0)?;
        finite_in("conveyor.limits.table_max_m", l.table_max_m, -10.0, 10.0)?;
        if l.table_min_m >= l.table_max_m {
            return Err(format!(
                "conveyor.limits.table_min_m: {} must be below table_max_m {}",
                l.table_min_m, l.table_max_m
            ));
        }
        finite_in(
            "conveyor.limits.sensor_range_m",
            l.sensor_range_m,
            1e-6,
            1.0,
        )?;
        finite_in(
            "conveyor.limits.table_speed_max_m_per_s",
            l.table_speed_max_m_per_s,
            1e-3,
            100.0,
        )?;
        finite_in(
            "conveyor.limits.belt_speed_max_m_per_s",
            l.belt_speed_max_m_per_s,
            1e-3,
            100.0,
        )?;
        let a = &c.actuator;
        if !(1..=1000).contains(&a.freshness_periods) {
            return Err(format!(
                "conveyor.actuator.freshness_periods: {} is outside 1..=1000",
                a.freshness_periods
            ));
        }
        finite_in("conveyor.actuator.output_limit", a.output_limit, 1e-3, 1e4)?;
        let m = &c.model;
        finite_in("conveyor.model.gain_m_per_v_s", m.gain_m_per_v_s, 1e-6, 1e3)?;
        finite_in("conveyor.model.tau_s", m.tau_s, 1e-5, 10.0)?;
        finite_in(
            "conveyor.model.sensor_resolution_m",
            m.sensor_resolution_m,
            1e-12,
            1e-2,
        )?;
        if !(1..=1 << 24).contains(&m.belt_counts_per_rev) {
            return Err(format!(
                "conveyor.model.belt_counts_per_rev: {} is outside 1..=16777216",
                m.belt_counts_per_rev
            ));
        }
        finite_in(
            "conveyor.model.belt_pulley_diameter_m",
            m.belt_pulley_diameter_m,
            1e-4,
            10.0,
        )?;
        finite_in("conveyor.model.table_count_m", m.table_count_m, 1e-12, 1e-1)?;
        ConveyorControl::catch_up(k, m, l, &c.task)
            .validate()
            .map_err(|e| match e.name {
                // The observer's bound is set by the sampling period, so the rate is named too.
                "observer_rad_s" => format!(
                    "conveyor.control.catch_up_{e} at conveyor.task.rate_hz = {}",
                    c.task.rate_hz
                ),
                _ => format!("conveyor.control.catch_up_{e}"),
            })?;
        validate_zone("conveyor.protective_zone", &c.protective_zone)?;
        self.validate_srms()
    }

    fn validate_srms(&self) -> Result<(), String> {
        let s = &self.srms;
        validate_task("srms.task", &s.task)?;
        let c = &s.control;
        finite_in("srms.control.beta_t", c.beta_t, 1e-4, 100.0)?;
        finite_in("srms.control.mu", c.mu, 0.0, 1.0)?;
        finite_in("srms.control.omega_rad_s", c.omega_rad_s, 1e-3, 100.0)?;
        finite_in("srms.control.zeta", c.zeta, 1e-3, 10.0)?;
        finite_in("srms.control.t_final_s", c.t_final_s, 0.1, 3600.0)?;
        finite_in("srms.control.stop_ramp_s", c.stop_ramp_s, 0.01, 60.0)?;
        finite_in(
            "srms.control.joint_loop_omega_rad_s",
            c.joint_loop_omega_rad_s,
            0.0,
            20.0,
        )?;
        finite_in(
            "srms.control.joint_loop_zeta",
            c.joint_loop_zeta,
            1e-3,
            10.0,
        )?;
        for (i, v) in c.theta_final_rad.iter().enumerate() {
            finite_in(&format!("srms.control.theta_final_rad[{i}]"), *v, -3.0, 3.0)?;
        }
        let l = &s.limits;
        finite_in("srms.limits.torque_limit_nm", l.torque_limit_nm, 1.0, 1e8)?;
        finite_in("srms.limits.joint_limit_rad", l.joint_limit_rad, 0.01, 10.0)?;
        finite_in(
            "srms.limits.joint_rate_limit_rad_s",
            l.joint_rate_limit_rad_s,
            1e-3,
            100.0,
        )?;
        finite_in("srms.limits.elastic_limit", l.elastic_limit, 1e-6, 10.0)?;
        for (i, v) in c.theta_final_rad.iter().enumerate() {
            if v.abs() > l.joint_limit_rad {
                return Err(format!(
                    "srms.control.theta_final_rad[{i}]: {v} is beyond srms.limits.joint_limit_rad {}",
                    l.joint_limit_rad
                ));
            }
        }
        let a = &s.actuator;
        if !(1..=1000).contains(&a.freshness_periods) {
            return Err(format!(
                "srms.actuator.freshness_periods: {} is outside 1..=1000",
                a.freshness_periods
            ));
        }
        finite_in("srms.actuator.torque_limit_nm", a.torque_limit_nm, 1.0, 1e8)?;
        validate_zone("srms.protective_zone", &s.protective_zone)?;
        if s.protective_zone.brake_v_s_per_m != ProtectiveZone::default().brake_v_s_per_m {
            return Err(
                "srms.protective_zone.brake_v_s_per_m: the conveyor's braking gain; the arm's stop is set by srms.control.stop_ramp_s"
                    .into(),
            );
        }
        Ok(())
    }
}

fn validate_zone(key: &str, z: &ProtectiveZone) -> Result<(), String> {
    finite_in(&format!("{key}.range_min_m"), z.range_min_m, 0.0, 20.0)?;
    finite_in(&format!("{key}.range_max_m"), z.range_max_m, 0.0, 20.0)?;
    if z.range_min_m >= z.range_max_m {
        return Err(format!(
            "{key}.range_min_m: {} must be below range_max_m {}",
            z.range_min_m, z.range_max_m
        ));
    }
    finite_in(
        &format!("{key}.bearing_min_deg"),
        z.bearing_min_deg,
        -90.0,
        90.0,
    )?;
    finite_in(
        &format!("{key}.bearing_max_deg"),
        z.bearing_max_deg,
        -90.0,
        90.0,
    )?;
    if z.bearing_min_deg >= z.bearing_max_deg {
        return Err(format!(
            "{key}.bearing_min_deg: {} must be below bearing_max_deg {}",
            z.bearing_min_deg, z.bearing_max_deg
        ));
    }
    if z.sonar_timeout_ms == 0 {
        return Err(format!("{key}.sonar_timeout_ms: must be above 0"));
    }
    finite_in(
        &format!("{key}.brake_v_s_per_m"),
        z.brake_v_s_per_m,
        0.0,
        1e5,
    )
}

fn validate_task(key: &str, t: &TaskConfig) -> Result<(), String> {
    finite_in(&format!("{key}.rate_hz"), t.rate_hz, 1.0, 20_000.0)?;
    if !(1..=99).contains(&t.priority) {
        return Err(format!("{key}.priority: {} is outside 1..=99", t.priority));
    }
    if let Some(cpu) = t.cpu {
        // SAFETY: sysconf has no memory effects.
        let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
        if n > 0 && cpu >= n as usize {
            return Err(format!(
                "{key}.cpu: CPU {cpu} does not exist (this machine has {n})"
            ));
        }
    }
    if !(1..=10_000).contains(&t.stale_after_periods) {
        return Err(format!(
            "{key}.stale_after_periods: {} is outside 1..=10000",
            t.stale_after_periods
        ));
    }
    if t.rearm_after_ms > 3_600_000 {
        return Err(format!(
            "{key}.rearm_after_ms: {} is above one hour",
            t.rearm_after_ms
        ));
    }
    if !(1..=10_000).contains(&t.safe_stop_ms) {
        return Err(format!(
            "{key}.safe_stop_ms: {} is outside 1..=10000",
            t.safe_stop_ms
        ));
    }
    if !(1..=60_000).contains(&t.actuator_timeout_ms) {
        return Err(format!(
            "{key}.actuator_timeout_ms: {} is outside 1..=60000",
            t.actuator_timeout_ms
        ));
    }
    Ok(())
}

pub fn finite_in(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), String> {
    if !v.is_finite() {
        return Err(format!("{key}: {v} is not a finite number"));
    }
    if v < lo || v > hi {
        return Err(format!("{key}: {v} is outside {lo}..={hi}"));
    }
    Ok(())
}

/// Keys of the simulated world that older daemon configurations held: an error about one says
/// where it belongs now.
const WORLD_KEYS: [&str; 4] = ["plant", "reflectors", "intruder_file", "seed"];

fn with_world_hint(msg: String) -> String {
    if WORLD_KEYS
        .iter()
        .any(|k| msg.contains(&format!("unknown field `{k}`")))
    {
        format!("{msg}; the simulated world's settings belong in the bench's configuration (config/bench.toml)")
    } else {
        msg
    }
}

/// toml's errors span several lines with a source excerpt; rtcd prints one line: where and why.
pub fn one_line_toml_error(e: &toml::de::Error, text: &str) -> String {
    let msg = e.message().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            format!("line {line}: {msg}")
        }
        None => msg,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_is_valid_and_matches_the_defaults_where_it_says_so() {
        let cfg = Config::parse(EXAMPLE).expect("config/rtcd.toml must be valid");
        assert_eq!(cfg.conveyor.task.rate_hz, 1000.0);
        assert_eq!(cfg.conveyor.actuator.freshness_periods, 3);
        assert_eq!(
            cfg.srms,
            SrmsConfig::default(),
            "[srms] of the example shows the defaults"
        );
    }

    #[test]
    fn an_empty_file_gives_the_defaults() {
        let cfg = Config::parse("").unwrap();
        assert_eq!(cfg.instance, "main");
        assert_eq!(cfg.conveyor.task.period_ns(), 1_000_000);
    }

    fn err(text: &str) -> String {
        let e = Config::parse(text).unwrap_err().to_string();
        assert!(!e.contains('\n'), "not one line: {e}");
        e
    }

    #[test]
    fn the_simulated_worlds_keys_are_refused_with_where_they_belong() {
        for text in [
            "[conveyor.plant]\ntau_s = 0.05\n",
            "[[sonar.reflectors]]\nrange_m = 1.0\nbearing_deg = 0.0\nstrength = 1.0\n",
            "[srms.plant]\nsubsteps = 1\n",
        ] {
            let e = err(text);
            assert!(e.contains("config/bench.toml"), "{e}");
        }
        assert!(!err("[conveyor.task]\nbogus = 1\n").contains("bench"));
    }

    #[test]
    fn unknown_keys_are_errors_that_name_the_key() {
        let e = err("[conveyor.task]\nrate_hzz = 10\n");
        assert!(e.contains("rate_hzz") && e.contains("line 2"), "{e}");
        assert!(err("bogus = 1").contains("bogus"));
    }

    #[test]
    fn bad_values_name_the_key_and_the_reason() {
        let e = err("[conveyor.task]\nrate_hz = 0\n");
        assert!(
            e.contains("conveyor.task.rate_hz") && e.contains("outside"),
            "{e}"
        );
        let e = err("[conveyor.task]\npriority = 100\n");
        assert!(e.contains("conveyor.task.priority"), "{e}");
        let e = err("[conveyor.limits]\ntable_min_m = 1.0\ntable_max_m = 0.5\n");
        assert!(e.contains("table_min_m"), "{e}");
        let e = err("instance = \"a b\"");
        assert!(e.contains("instance"), "{e}");
        let e = err("[conveyor.task]\nrate_hz = \"fast\"\n");
        assert!(e.contains("line 2"), "{e}");
        let e = err("[conveyor.model]\ntau_s = -1.0\n");
        assert!(e.contains("conveyor.model.tau_s"), "{e}");
        let e = err("[conveyor.control]\ncatch_up_decel_fraction = 1.5\n");
        assert!(
            e.contains("conveyor.control.catch_up_decel_fraction") && e.contains("(0, 1]"),
            "{e}"
        );
        assert!(!e.contains('\n'), "{e}");
        let e = err("[conveyor.control]\ncatch_up_observer_rad_s = 5000.0\n");
        assert!(
            e.contains("conveyor.control.catch_up_observer_rad_s"),
            "{e}"
        );
        let e = err("[conveyor.control]\ncatch_up_delay_cycles = 2\n");
        assert!(e.contains("conveyor.control.catch_up_delay_cycles"), "{e}");
        let e = err("[rt]\npolicy = \"maybe\"\n");
        assert!(e.contains("maybe") || e.contains("variant"), "{e}");
    }

    #[test]
    fn srms_keys_are_checked_by_name() {
        let cfg = Config::parse("[srms]\nenabled = true\n[srms.control]\ncontroller = \"ff13\"\n")
            .unwrap();
        assert!(cfg.srms.enabled);
        assert!(!cfg.srms.control.mutip().feedback);
        assert!(err("[srms.control]\nmu = 1.5\n").contains("srms.control.mu"));
        assert!(err("[srms.control]\ncontroller = \"pid\"\n").contains("pid"));
        assert!(err("[srms.control]\ntheta_final_rad = [0.4, 0.4]\n").contains("line 2"));
        assert!(
            err("[srms.control]\ntheta_final_rad = [0.4, 0.4, 0.4, 0.4, 0.4, 3.5]\n")
                .contains("theta_final_rad[5]")
        );
        assert!(err("[srms.limits]\ntorque_limit_nm = -1.0\n").contains("torque_limit_nm"));
        let e = err("[srms.control]\njoint_loop_omega_rad_s = -2.0\n");
        assert!(
            e.contains("srms.control.joint_loop_omega_rad_s") && !e.contains('\n'),
            "{e}"
        );
        assert!(err("[srms.control]\njoint_loop_zeta = nan\n").contains("joint_loop_zeta"));
        let off = Config::parse("[srms]\nenabled = true\n").unwrap();
        assert_eq!(off.srms.control.mutip().joint_loop.omega_rad_s, 0.0);
        let on = Config::parse("[srms.control]\njoint_loop_omega_rad_s = 2.0\n").unwrap();
        let jl = on.srms.control.mutip().joint_loop;
        assert_eq!((jl.omega_rad_s, jl.zeta), (2.0, 1.0));
        assert!(err("[srms.protective_zone]\nbrake_v_s_per_m = 5.0\n").contains("stop_ramp_s"));
        assert!(err("[srms.protective_zone]\nrange_min_m = 3.0\n")
            .contains("srms.protective_zone.range_min_m"));
        assert!(err("[srms.actuator]\nbogus = 1\n").contains("bogus"));
    }

    #[test]
    fn a_rate_too_slow_for_the_catch_up_observer_names_the_rate() {
        let e = Config::parse("[conveyor.task]\nrate_hz = 10.86\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("catch_up_observer_rad_s") && e.contains("conveyor.task.rate_hz = 10.86"),
            "{e}"
        );
    }

    #[test]
    fn ten_kilohertz_is_accepted() {
        let cfg = Config::parse("[conveyor.task]\nrate_hz = 10000\n").unwrap();
        assert_eq!(cfg.conveyor.task.period_ns(), 100_000);
    }

    proptest::proptest! {
        #[test]
        fn no_input_panics_and_errors_are_one_line(text in "\\PC{0,200}") {
            if let Err(e) = Config::parse(&text) {
                proptest::prop_assert!(!e.to_string().contains('\n'));
            }
        }

        #[test]
        fn any_rate_gives_a_valid_config_or_a_named_error(rate in proptest::num::f64::ANY) {
            let text = format!("[conveyor.task]\nrate_hz = {rate:?}\n");
            match Config::parse(&text) {
                Ok(c) => proptest::prop_assert!(c.conveyor.task.rate_hz >= 1.0),
                Err(e) => {
                    let e = e.to_string();
                    proptest::prop_assert!(e.contains("rate_hz") || e.contains("line"))
                }
            }
        }
    }
}
