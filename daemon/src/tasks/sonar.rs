//! The ultrasonic array's task: per ping, the beam former turns one zero-copy ADC frame into the
//! echoes' range, bearing, strength and quality, published for the guarded tasks.
//!
//! It runs at the ping rate on its own thread, below the servo tasks' priority, woken by the
//! frame's event.

use rtcd_control::beamformer::{Beamformer, BeamformerConfig, BeamformerError, Detections};
use rtcd_hal::wire::{SonarDetection, SonarDetections, MAX_DETECTIONS};

/// The beam former and its output buffer, preallocated: `locate` does not allocate.
pub struct Locator {
    bf: Beamformer,
    dets: Detections,
}

impl Locator {
    /// The beam former for the 16-element, 2-lambda array.
    pub fn new() -> Result<Self, super::TaskError> {
        Ok(Self {
            bf: Beamformer::new(BeamformerConfig::default())
                .map_err(super::TaskError::Beamformer)?,
            dets: Detections::default(),
        })
    }

    /// Locates the echoes of one frame into the wire message, in air of the frame's measured
    /// temperature (the speed of sound the beam former focuses with).
    pub fn locate(
        &mut self,
        ping: u64,
        frame_stamp_ns: u64,
        air_temperature_c: f64,
        frame: &[i16],
        out: &mut SonarDetections,
    ) -> Result<(), BeamformerError> {
        self.bf.process(frame, air_temperature_c, &mut self.dets)?;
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
