//! The ultrasonic array's task: per ping, the beam former turns one zero-copy ADC frame into the
//! echoes' range, bearing, strength and quality, published for the guarded tasks.
//!
//! It runs at the ping rate on its own thread, below the servo tasks' priority, woken by the
//! frame's event. [`SimulatedArray`] is what rtcd-plant (and the lockstep backend) renders the
//! frames with.

use rtcd_control::beamformer::{Beamformer, BeamformerConfig, Detections};
use rtcd_hal::wire::{SonarDetection, SonarDetections, MAX_DETECTIONS};
use rtcd_sim::sonar::{Reflector, Scene, SonarSim};

use crate::config::SonarConfig;

/// The beam former and its output buffer, preallocated: `locate` does not allocate.
pub struct Locator {
    bf: Beamformer,
    dets: Detections,
}

impl Locator {
    /// The beam former for the default 16-element, 2-lambda array the simulation renders.
    pub fn new() -> Result<Self, String> {
        Ok(Self {
            bf: Beamformer::new(BeamformerConfig::default())
                .map_err(|e| format!("sonar: beam former: {e}"))?,
            dets: Detections::default(),
        })
    }

    /// Locates the echoes of one frame into the wire message.
    pub fn locate(
        &mut self,
        ping: u64,
        frame_stamp_ns: u64,
        frame: &[i16],
        out: &mut SonarDetections,
    ) -> Result<(), String> {
        self.bf.process(frame, &mut self.dets)?;
        out.ping = ping;
        out.frame_stamp_ns = frame_stamp_ns;
        out.overflowed = self.dets.overflowed as u32;
        let found = self.dets.as_slice();
        out.n = found.len().min(MAX_DETECTIONS) as u32;
        for (slot, d) in out.items.iter_mut().zip(found) {
            *slot = SonarDetection {
                range_m: d.range_m,
                bearing_rad: d.bearing_rad,
                strength: d.strength,
                snr_db: d.snr_db,
                bearing_std_rad: d.bearing_std_rad,
            };
        }
        Ok(())
    }
}

/// The simulated array and its scene: the configured reflectors plus intruders.
pub struct SimulatedArray {
    sim: SonarSim,
    scene: Scene,
    fixed: usize,
}

impl SimulatedArray {
    pub fn new(cfg: &SonarConfig) -> Result<Self, String> {
        let sim = SonarSim::new(rtcd_sim::sonar::SonarConfig {
            seed: cfg.seed,
            ..Default::default()
        })
        .map_err(|e| format!("sonar: {e}"))?;
        let reflectors: Vec<Reflector> = cfg
            .reflectors
            .iter()
            .map(|r| Reflector {
                range_m: r.range_m,
                bearing_rad: r.bearing_deg.to_radians(),
                strength: r.strength,
            })
            .collect();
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

    pub fn render(&mut self, ping: u64, out: &mut [i16]) -> Result<(), String> {
        self.sim.render(&self.scene, ping, out).map(|_| ())
    }
}

/// Reads an intruder file: `[[reflectors]]` tables with `range_m`, `bearing_deg`, `strength`.
/// A missing file is an empty list; a malformed one is an error naming the file.
pub fn read_intruders(path: &std::path::Path) -> Result<Vec<Reflector>, String> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        #[serde(default)]
        reflectors: Vec<crate::config::ReflectorConfig>,
    }
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let f: File =
        toml::from_str(&text).map_err(|e| format!("{}: {}", path.display(), e.message()))?;
    f.reflectors
        .iter()
        .enumerate()
        .map(|(i, r)| {
            crate::config::validate_reflector(&format!("{}: reflectors[{i}]", path.display()), r)?;
            Ok(Reflector {
                range_m: r.range_m,
                bearing_rad: r.bearing_deg.to_radians(),
                strength: r.strength,
            })
        })
        .collect()
}
