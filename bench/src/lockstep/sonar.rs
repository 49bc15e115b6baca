//! The sonar in lockstep: the simulated array renders a ping every few cycles and the daemon's
//! beam former locates its echoes, detections into the guarded task's mailbox.

use rtcd_hal::device::Sink;
use rtcd_hal::wire::SonarDetections;
use rtcd_sim::sonar::Reflector;

use rtcd::config::Config;
use rtcd::tasks::sonar::Locator;
use rtcd_hal::inproc::MailSender;

use crate::config::SonarScene;
use crate::error::BenchError;
use crate::hardware::sonar::SimulatedArray;

/// The array and the sonar task in lockstep: a ping every `every` cycles, rendered and located.
pub struct SonarLockstep {
    array: SimulatedArray,
    locator: Locator,
    frame: Vec<i16>,
    every: u64,
    cycle: u64,
    ping: u64,
    tx: MailSender<SonarDetections>,
}

impl SonarLockstep {
    /// The array of `scene` and the beam former (None when `cfg.sonar` is disabled), pinging
    /// every `1 / ping_rate_hz` of a task with period `period_ns`, detections into `tx`.
    pub fn new(
        cfg: &Config,
        scene: &SonarScene,
        period_ns: u64,
        tx: MailSender<SonarDetections>,
    ) -> Result<Option<Self>, BenchError> {
        if !cfg.sonar.enabled {
            return Ok(None);
        }
        let array = SimulatedArray::new(scene)?;
        let frame = vec![0i16; array.frame_len()];
        Ok(Some(SonarLockstep {
            array,
            locator: Locator::new().map_err(BenchError::Task)?,
            frame,
            every: ((1e9 / cfg.sonar.ping_rate_hz) as u64 / period_ns).max(1),
            cycle: 0,
            ping: 0,
            tx,
        }))
    }

    /// One cycle at `now_ns`: a ping rendered, located and published when one is due.
    pub fn tick(&mut self, now_ns: u64) {
        if self.cycle.is_multiple_of(self.every) {
            if let Ok(air_c) = self.array.render(self.ping, &mut self.frame) {
                let mut msg = SonarDetections::default();
                if self
                    .locator
                    .locate(self.ping, now_ns, air_c, &self.frame, &mut msg)
                    .is_ok()
                {
                    let _ = self.tx.send(msg);
                }
            }
            self.ping += 1;
        }
        self.cycle += 1;
    }

    /// Reflectors added to the fixed scene from the next ping on.
    pub fn set_intruders(&mut self, intruders: &[Reflector]) {
        self.array.set_intruders(intruders);
    }
}
