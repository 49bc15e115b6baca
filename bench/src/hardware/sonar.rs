//! The simulated ultrasonic array: the scene's reflectors (and intruders) rendered into ADC
//! frames, for the plant process and the lockstep runs.

use rtcd_sim::sonar::{Reflector, Scene, SonarSim};

use crate::config::{validate_reflector, ReflectorConfig, SonarScene, SurfaceConfig};
use crate::error::BenchError;

/// The simulated array and its scene: the configured reflectors plus intruders.
pub struct SimulatedArray {
    sim: SonarSim,
    scene: Scene,
    fixed: usize,
}

impl SimulatedArray {
    pub fn new(scene: &SonarScene) -> Result<Self, BenchError> {
        let sim = SonarSim::new(rtcd_sim::sonar::SonarConfig {
            seed: scene.seed,
            surfaces: scene.surfaces.iter().map(SurfaceConfig::surface).collect(),
            ambient_noise_rms_lsb: scene.ambient_noise_rms_lsb,
            ..Default::default()
        })
        .map_err(|source| BenchError::Model {
            part: "sonar",
            source,
        })?;
        let mut reflectors: Vec<Reflector> = scene
            .reflectors
            .iter()
            .map(ReflectorConfig::reflector)
            .collect();
        // Each target's speckle is drawn once, from the scene's seed and its place in the list,
        // so that the scene is the same at every ping and in every run of one world.
        for (i, t) in scene.targets.iter().enumerate() {
            t.target(scene.seed.wrapping_add(1 + i as u64))
                .scatterers_into(&mut reflectors)
                .map_err(|source| BenchError::Model {
                    part: "sonar",
                    source,
                })?;
        }
        let fixed = reflectors.len();
        Ok(Self {
            sim,
            scene: Scene { reflectors },
            fixed,
        })
    }

    pub fn frame_len(&self) -> usize {
        self.sim.frame_len()
    }

    pub fn set_intruders(&mut self, intruders: &[Reflector]) {
        self.scene.reflectors.truncate(self.fixed);
        self.scene.reflectors.extend_from_slice(intruders);
    }

    /// Renders ping `ping` into `out`; the air temperature the array's sensor measured, C.
    pub fn render(&mut self, ping: u64, out: &mut [i16]) -> Result<f64, rtcd_sim::SimError> {
        self.sim
            .render(&self.scene, ping, out)
            .map(|s| s.measured_air_temperature_c)
    }
}

/// Reads an intruder file: `[[reflectors]]` tables with `range_m`, `bearing_deg`, `strength`.
/// A missing file is an empty list; a malformed one is an error naming the file.
pub fn read_intruders(path: &std::path::Path) -> Result<Vec<Reflector>, BenchError> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        #[serde(default)]
        reflectors: Vec<ReflectorConfig>,
    }
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(BenchError::io(path)(e)),
    };
    let f: File = toml::from_str(&text).map_err(|source| BenchError::Intruders {
        path: path.to_path_buf(),
        source,
    })?;
    f.reflectors
        .iter()
        .enumerate()
        .map(|(i, r)| {
            validate_reflector(&format!("{}: reflectors[{i}]", path.display()), r)?;
            Ok::<_, BenchError>(r.reflector())
        })
        .collect()
}
