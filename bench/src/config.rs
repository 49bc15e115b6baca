//! The bench's configuration: the simulated world (bench.toml). The daemon's own configuration
//! (rtcd.toml) says how the world is controlled; this one says what the world is.

use std::path::Path;

use rtcd::config::{finite_in, load_with, one_line_toml_error, ConfigError};
use rtcd_sim::sonar::{Reflector, Surface, MAX_SURFACES};
use rtcd_sim::sonar_target::{ExtendedTarget, MAX_HIGHLIGHTS};
use serde::Deserialize;

pub use crate::sensor_faults::SensorFaultConfig;

use crate::error::WorldError;

/// The repository's example, which is also every default.
pub const EXAMPLE: &str = include_str!("../../config/bench.toml");

#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct World {
    pub conveyor: ConveyorWorld,
    pub sonar: SonarScene,
    pub srms: SrmsWorld,
    pub placement: Placement,
}

/// Where the demo and the latency set run each process. A hardware-in-the-loop bench's plant is
/// other hardware: the simulated plant, the drives and the sonar's rendering run on
/// `bench_cpus`, away from the CPU of the daemon's real-time tasks, so that the daemon's figures
/// are its own.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Placement {
    /// Pin at all (on a machine with one CPU nothing is pinned).
    pub enabled: bool,
    /// The CPU of the daemon's real-time tasks (those its rtcd.toml leaves unpinned); none: the
    /// last CPU.
    pub daemon_cpu: Option<usize>,
    /// The CPUs of the bench's processes; empty: every CPU but the daemon's.
    pub bench_cpus: Vec<usize>,
}

impl Default for Placement {
    fn default() -> Self {
        Self {
            enabled: true,
            daemon_cpu: None,
            bench_cpus: Vec::new(),
        }
    }
}

/// The CPUs the placement resolves to on one machine.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Cpus {
    pub daemon: usize,
    pub bench: Vec<usize>,
}

impl Placement {
    /// The CPUs on a machine of `ncpu` CPUs; None when nothing is to be pinned.
    pub fn resolve(&self, ncpu: usize) -> Option<Cpus> {
        if !self.enabled || ncpu < 2 {
            return None;
        }
        let daemon = self.daemon_cpu.unwrap_or(ncpu - 1);
        let bench = if self.bench_cpus.is_empty() {
            (0..ncpu).filter(|&c| c != daemon).collect()
        } else {
            self.bench_cpus.clone()
        };
        Some(Cpus { daemon, bench })
    }

    /// Every CPU named exists on a machine of `ncpu` CPUs, and the bench's exclude the daemon's.
    pub fn validate(&self, ncpu: usize) -> Result<(), WorldError> {
        let check = |key: &'static str, cpu: usize| {
            if cpu >= ncpu {
                Err(WorldError::NoSuchCpu { key, cpu, ncpu })
            } else {
                Ok(())
            }
        };
        if let Some(d) = self.daemon_cpu {
            check("placement.daemon_cpu", d)?;
        }
        for &c in &self.bench_cpus {
            check("placement.bench_cpus", c)?;
        }
        match self.resolve(ncpu) {
            Some(c) if c.bench.contains(&c.daemon) => {
                Err(WorldError::BenchOnDaemonCpu { cpu: c.daemon })
            }
            _ => Ok(()),
        }
    }
}

/// The simulated conveyor cell's true parameters.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConveyorWorld {
    pub belt_speed_m_per_s: f64,
    pub gain_m_per_v_s: f64,
    pub tau_s: f64,
    pub sensor_has_flag: bool,
    pub workpiece_period_s: f64,
    pub seed: u64,
    /// The simulated sensors' lies (`[conveyor.faults]`; none by default).
    pub faults: SensorFaultConfig,
}

impl Default for ConveyorWorld {
    fn default() -> Self {
        let p = rtcd_sim::conveyor::ConveyorParams::default();
        Self {
            belt_speed_m_per_s: p.belt_speed_m_per_s,
            gain_m_per_v_s: p.gain_m_per_v_s,
            tau_s: p.tau_s,
            sensor_has_flag: p.sensor_has_flag,
            workpiece_period_s: p.workpiece_period_s,
            seed: p.seed,
            faults: SensorFaultConfig::default(),
        }
    }
}

impl ConveyorWorld {
    pub fn params(&self) -> rtcd_sim::conveyor::ConveyorParams {
        rtcd_sim::conveyor::ConveyorParams {
            belt_speed_m_per_s: self.belt_speed_m_per_s,
            gain_m_per_v_s: self.gain_m_per_v_s,
            tau_s: self.tau_s,
            sensor_has_flag: self.sensor_has_flag,
            workpiece_period_s: self.workpiece_period_s,
            seed: self.seed,
            ..Default::default()
        }
    }
}

/// The scene the simulated ultrasonic array renders.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SonarScene {
    /// The scene's fixed reflectors.
    pub reflectors: Vec<ReflectorConfig>,
    /// A TOML file of further reflectors (`[[reflectors]]` tables) that the plant re-reads at
    /// every ping: put a reflector into the protective zone, or take it out, while running.
    pub intruder_file: Option<String>,
    /// Extended targets (`[[sonar.targets]]`): segments whose echo is several highlights.
    pub targets: Vec<TargetConfig>,
    /// Reflecting planes of the room (`[[sonar.surfaces]]`): each echo also arrives by them,
    /// bounced once or twice. None: free field.
    pub surfaces: Vec<SurfaceConfig>,
    /// RMS of the band-limited ambient noise (a band about the carrier) at the ADC input, LSB;
    /// 0: white noise only.
    pub ambient_noise_rms_lsb: f64,
    pub seed: u64,
}

/// An extended target of the sonar scene: a straight segment centred at `range_m`,
/// `bearing_deg`, turned `orientation_deg` from the line of sight (0: along it, 90: across),
/// whose echo is `highlights` points with speckle of the target's expected `strength`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetConfig {
    pub range_m: f64,
    pub bearing_deg: f64,
    pub length_m: f64,
    pub orientation_deg: f64,
    pub highlights: usize,
    pub strength: f64,
}

impl TargetConfig {
    /// The target, its speckle drawn from `seed`.
    pub fn target(&self, seed: u64) -> ExtendedTarget {
        ExtendedTarget {
            range_m: self.range_m,
            bearing_rad: self.bearing_deg.to_radians(),
            length_m: self.length_m,
            orientation_rad: self.orientation_deg.to_radians(),
            highlights: self.highlights,
            strength: self.strength,
            seed,
        }
    }

    fn validate(&self, key: &str) -> Result<(), WorldError> {
        in_range(&format!("{key}.range_m"), self.range_m, 0.05, 20.0)?;
        in_range(&format!("{key}.bearing_deg"), self.bearing_deg, -89.0, 89.0)?;
        in_range(
            &format!("{key}.length_m"),
            self.length_m,
            0.0,
            0.9 * self.range_m,
        )?;
        in_range(
            &format!("{key}.orientation_deg"),
            self.orientation_deg,
            -180.0,
            180.0,
        )?;
        in_range(&format!("{key}.strength"), self.strength, 0.0, 1e6)?;
        if !(1..=MAX_HIGHLIGHTS).contains(&self.highlights) {
            return Err(WorldError::Range(format!(
                "{key}.highlights: must be 1 to {MAX_HIGHLIGHTS}, got {}",
                self.highlights
            )));
        }
        Ok(())
    }
}

/// Which plane a [`SurfaceConfig`] is, in the array's frame (x along the array, y broadside,
/// z up).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceKind {
    /// The ground, `distance_m` below the array.
    Ground,
    /// A wall along the broadside direction at x = `distance_m` (negative: on the -x side).
    SideWall,
    /// A wall across broadside at y = `distance_m`, behind the reflectors.
    BackWall,
}

/// One reflecting plane of the sonar's room.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceConfig {
    pub kind: SurfaceKind,
    /// The plane's distance from the array, m (see [`SurfaceKind`]).
    pub distance_m: f64,
    /// Amplitude reflection coefficient of one bounce, 0..=1 (1: hard and smooth).
    pub reflection: f64,
}

impl SurfaceConfig {
    pub fn surface(&self) -> Surface {
        match self.kind {
            SurfaceKind::Ground => Surface::ground(self.distance_m, self.reflection),
            SurfaceKind::SideWall => Surface::side_wall(self.distance_m, self.reflection),
            SurfaceKind::BackWall => Surface::back_wall(self.distance_m, self.reflection),
        }
    }

    fn validate(&self, key: &str) -> Result<(), WorldError> {
        in_range(&format!("{key}.reflection"), self.reflection, 0.0, 1.0)?;
        let d = format!("{key}.distance_m");
        match self.kind {
            SurfaceKind::SideWall => {
                in_range(&d, self.distance_m.abs(), 0.05, 50.0).map_err(|_| {
                    WorldError::Range(format!(
                        "{d}: must be finite, 0.05 to 50 m from the array on either side, got {}",
                        self.distance_m
                    ))
                })
            }
            _ => in_range(&d, self.distance_m, 0.05, 50.0),
        }
    }
}

impl Default for SonarScene {
    fn default() -> Self {
        Self {
            reflectors: vec![ReflectorConfig {
                range_m: 3.5,
                bearing_deg: -40.0,
                strength: 150.0,
            }],
            intruder_file: None,
            targets: Vec::new(),
            surfaces: Vec::new(),
            ambient_noise_rms_lsb: 0.0,
            seed: 1,
        }
    }
}

/// One point reflector of the sonar scene.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReflectorConfig {
    pub range_m: f64,
    pub bearing_deg: f64,
    pub strength: f64,
}

impl ReflectorConfig {
    pub fn reflector(&self) -> Reflector {
        Reflector {
            range_m: self.range_m,
            bearing_rad: self.bearing_deg.to_radians(),
            strength: self.strength,
        }
    }
}

/// The simulated SRMS arm.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SrmsWorld {
    /// The payload's mass and inertia times this (Table II's beta_t on the plant side).
    pub payload_scale: f64,
    /// Joint angles at power-up, rad (at rest, booms undeflected).
    pub theta_initial_rad: [f64; 6],
    /// Implicit-midpoint steps per task period.
    pub substeps: u32,
    /// The simulated sensors' lies (`[srms.faults]`; none by default).
    pub faults: SensorFaultConfig,
}

impl Default for SrmsWorld {
    fn default() -> Self {
        Self {
            payload_scale: 1.0,
            theta_initial_rad: [0.0; 6],
            substeps: 1,
            faults: SensorFaultConfig::default(),
        }
    }
}

impl World {
    /// Parses and checks a TOML text. The error is one line: the key and the reason.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let w: World =
            toml::from_str(text).map_err(|e| ConfigError::Parse(one_line_toml_error(&e, text)))?;
        w.validate()
            .map_err(|e| ConfigError::Invalid(e.to_string()))?;
        Ok(w)
    }

    /// Reads, parses and checks a file; the error names the file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_with(path, Self::parse)
    }

    /// The given file, or the repository's example when there is none.
    pub fn load_or_example(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            Some(p) => Self::load(p),
            None => Self::parse(EXAMPLE),
        }
    }

    pub fn validate(&self) -> Result<(), WorldError> {
        let c = &self.conveyor;
        c.params().validate().map_err(WorldError::Conveyor)?;
        in_range(
            "conveyor.belt_speed_m_per_s",
            c.belt_speed_m_per_s,
            0.0,
            2.0,
        )?;
        c.faults.validate("conveyor.faults")?;
        for (i, r) in self.sonar.reflectors.iter().enumerate() {
            validate_reflector(&format!("sonar.reflectors[{i}]"), r)?;
        }
        for (i, t) in self.sonar.targets.iter().enumerate() {
            t.validate(&format!("sonar.targets[{i}]"))?;
        }
        if self.sonar.surfaces.len() > MAX_SURFACES {
            return Err(WorldError::Range(format!(
                "sonar.surfaces: {} listed, at most {MAX_SURFACES}",
                self.sonar.surfaces.len()
            )));
        }
        for (i, sf) in self.sonar.surfaces.iter().enumerate() {
            sf.validate(&format!("sonar.surfaces[{i}]"))?;
        }
        in_range(
            "sonar.ambient_noise_rms_lsb",
            self.sonar.ambient_noise_rms_lsb,
            0.0,
            1000.0,
        )?;
        let s = &self.srms;
        in_range("srms.payload_scale", s.payload_scale, 1e-4, 100.0)?;
        for (i, v) in s.theta_initial_rad.iter().enumerate() {
            in_range(&format!("srms.theta_initial_rad[{i}]"), *v, -3.0, 3.0)?;
        }
        if !(1..=100).contains(&s.substeps) {
            return Err(WorldError::Substeps {
                substeps: s.substeps,
            });
        }
        s.faults.validate("srms.faults")?;
        let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
        self.placement.validate(ncpu)
    }
}

/// The daemon's range check, its text kept as the error's.
fn in_range(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), WorldError> {
    finite_in(key, v, lo, hi).map_err(WorldError::Range)
}

pub fn validate_reflector(key: &str, r: &ReflectorConfig) -> Result<(), WorldError> {
    in_range(&format!("{key}.range_m"), r.range_m, 0.05, 20.0)?;
    in_range(&format!("{key}.bearing_deg"), r.bearing_deg, -89.0, 89.0)?;
    in_range(&format!("{key}.strength"), r.strength, 0.0, 1e6)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        let e = World::parse(text).unwrap_err().to_string();
        assert!(!e.contains('\n'), "not one line: {e}");
        e
    }

    #[test]
    fn the_example_is_valid_and_is_the_defaults() {
        assert_eq!(World::parse(EXAMPLE).unwrap(), World::default());
        assert_eq!(World::parse("").unwrap(), World::default());
    }

    #[test]
    fn the_daemons_default_model_is_the_simulated_cells_truth() {
        // The demo's controller is designed on what the simulated cell really is.
        let m = rtcd::config::ConveyorModel::default();
        let p = rtcd_sim::conveyor::ConveyorParams::default();
        assert_eq!(m.gain_m_per_v_s, p.gain_m_per_v_s);
        assert_eq!(m.tau_s, p.tau_s);
        assert_eq!(m.sensor_has_flag, p.sensor_has_flag);
        assert_eq!(m.sensor_resolution_m, p.sensor_resolution_m);
        assert_eq!(m.belt_count_m(), p.belt_count_m());
        assert_eq!(m.table_count_m, p.table_count_m);
    }

    #[test]
    fn lying_sensor_schedules_are_checked() {
        let e = err("[conveyor.faults]\nkinds = [\"gremlins\"]\n");
        assert!(e.contains("line 2") && e.contains("gremlins"), "{e}");
        let e = err("[srms.faults]\nkinds = [\"nan\"]\nevery_s = 0.01\nduration_ms = 20.0\n");
        assert!(e.starts_with("srms.faults.duration_ms"), "{e}");
        let c = World::parse("[conveyor.faults]\nkinds = [\"frozen\", \"jump\"]\n").unwrap();
        assert_eq!(c.conveyor.faults.kinds.as_slice().len(), 2);
    }

    #[test]
    fn bad_values_name_the_key() {
        assert!(err("[conveyor]\ntau_s = -1.0\n").contains("conveyor.tau_s"));
        assert!(err("[srms]\nsubsteps = 0\n").contains("srms.substeps"));
        assert!(
            err("[[sonar.reflectors]]\nrange_m = 1.0\nbearing_deg = 95.0\nstrength = 1.0\n")
                .contains("sonar.reflectors[0].bearing_deg")
        );
        assert!(err("[conveyor]\nbogus = 1\n").contains("bogus"));
    }

    #[test]
    fn the_rooms_surfaces_and_ambient_noise_are_read_and_checked() {
        let w = World::parse(
            "[sonar]\nambient_noise_rms_lsb = 2.0\n\
             [[sonar.surfaces]]\nkind = \"ground\"\ndistance_m = 0.8\nreflection = 0.5\n\
             [[sonar.surfaces]]\nkind = \"side_wall\"\ndistance_m = -2.0\nreflection = 0.3\n",
        )
        .unwrap();
        assert_eq!(w.sonar.ambient_noise_rms_lsb, 2.0);
        assert_eq!(w.sonar.surfaces[0].surface(), Surface::ground(0.8, 0.5));
        assert_eq!(w.sonar.surfaces[1].surface(), Surface::side_wall(-2.0, 0.3));
        let ground = |d: &str, r: &str| {
            format!("[[sonar.surfaces]]\nkind = \"ground\"\ndistance_m = {d}\nreflection = {r}\n")
        };
        assert!(err(&ground("0.8", "1.5")).starts_with("sonar.surfaces[0].reflection"));
        assert!(err(&ground("-0.8", "0.5")).starts_with("sonar.surfaces[0].distance_m"));
        assert!(err(&ground("0.8", "0.5").replace("ground", "ceiling")).contains("ceiling"));
        assert!(err(&ground("0.8", "0.5").repeat(MAX_SURFACES + 1)).starts_with("sonar.surfaces"));
        let wall = "[[sonar.surfaces]]\nkind = \"side_wall\"\ndistance_m = 0.0\nreflection = 0.5\n";
        assert!(err(wall).starts_with("sonar.surfaces[0].distance_m"));
        assert!(err("[sonar]\nambient_noise_rms_lsb = -1.0\n")
            .starts_with("sonar.ambient_noise_rms_lsb"));
    }

    #[test]
    fn extended_targets_are_read_and_checked() {
        let t = |extra: &str| {
            format!(
                "[[sonar.targets]]\nrange_m = 2.0\nbearing_deg = 10.0\nlength_m = 0.4\n\
                 orientation_deg = 90.0\nhighlights = 5\nstrength = 100.0\n{extra}"
            )
        };
        let w = World::parse(&t("")).unwrap();
        let target = w.sonar.targets[0].target(4);
        assert_eq!((target.highlights, target.seed), (5, 4));
        assert!((target.orientation_rad - 90f64.to_radians()).abs() < 1e-15);
        assert!(target.validate().is_ok());
        assert!(err(&t("").replace("length_m = 0.4", "length_m = 1.9"))
            .starts_with("sonar.targets[0].length_m"));
        assert!(err(&t("").replace("highlights = 5", "highlights = 0"))
            .starts_with("sonar.targets[0].highlights"));
        assert!(
            err(&t("").replace("bearing_deg = 10.0", "bearing_deg = 100.0"))
                .starts_with("sonar.targets[0].bearing_deg")
        );
        assert!(err(&t("colour = 1\n")).contains("colour"));
    }

    #[test]
    fn the_bench_runs_beside_the_daemon_cpu() {
        let p = Placement::default();
        assert_eq!(p.resolve(1), None);
        assert_eq!(
            p.resolve(2),
            Some(Cpus {
                daemon: 1,
                bench: vec![0]
            })
        );
        let q = Placement {
            daemon_cpu: Some(0),
            ..Placement::default()
        };
        assert_eq!(q.resolve(4).unwrap().bench, vec![1, 2, 3]);
        let off = Placement {
            enabled: false,
            ..Placement::default()
        };
        assert_eq!(off.resolve(8), None);
        assert_eq!(
            Placement {
                daemon_cpu: Some(2),
                ..Placement::default()
            }
            .validate(2)
            .unwrap_err()
            .to_string(),
            "placement.daemon_cpu: CPU 2 does not exist (this machine has 2)"
        );
        assert_eq!(
            Placement {
                daemon_cpu: Some(1),
                bench_cpus: vec![0, 1],
                ..Placement::default()
            }
            .validate(2)
            .unwrap_err()
            .to_string(),
            "placement.bench_cpus: holds CPU 1, the daemon's (placement.daemon_cpu)"
        );
    }
}
