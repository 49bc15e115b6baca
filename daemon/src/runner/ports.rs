//! The runner's input ports, each with what the runner keeps of it: the newest sensor sample,
//! the newest valid actuator report, the protective zone's guard.

use rtcd_hal::device::Source;
use rtcd_hal::wire::{ActuatorReport, SonarDetections, Stamped};

use crate::config::ProtectiveZone;
use crate::safety::{Fault, ZoneGuard};

/// The plant's sensor samples: the newest received and when (0: never), the newest that passed
/// every check, and the samples missing from the sequence so far.
pub(super) struct SensorPort<T, S> {
    port: S,
    pub last: T,
    pub rx_ns: u64,
    pub last_good: T,
    pub gaps: u64,
}

impl<T: Default, S> SensorPort<T, S> {
    pub fn new(port: S) -> Self {
        Self {
            port,
            last: T::default(),
            rx_ns: 0,
            last_good: T::default(),
            gaps: 0,
        }
    }
}

impl<T: Stamped, S: Source<T>> SensorPort<T, S> {
    /// Reads the port: whether a new sample arrived, and the stuck-sequence fault (the stamp
    /// moved on while the sequence number did not). The sample is taken where it lies, and
    /// copied once, when it is new.
    pub fn read(&mut self, now_ns: u64) -> (bool, Fault) {
        let last = &mut self.last;
        if let Ok((Some(read), stats)) = self.port.read_latest_with(|s| {
            if s.header().seq != last.header().seq {
                // Advanced (or a restarted plant starting again from 1).
                *last = *s;
                (true, Fault::None)
            } else if s.header().stamp_ns != last.header().stamp_ns {
                (false, Fault::StuckSequence)
            } else {
                (false, Fault::None)
            }
        }) {
            self.gaps += stats.gaps;
            if read.0 {
                self.rx_ns = now_ns;
            }
            return read;
        }
        (false, Fault::None)
    }

    /// Fresh by the sample's own stamp: a daemon that woke late still finds the plant's recent
    /// samples fresh; a stalled plant's newest sample ages past the limit.
    pub fn fresh(&self, now_ns: u64, stale_after_ns: u64) -> bool {
        self.rx_ns != 0 && now_ns.saturating_sub(self.last.header().stamp_ns) <= stale_after_ns
    }
}

/// The actuator's reports: the newest that validated, and when it arrived (0: never).
pub(super) struct ReportPort<R> {
    port: R,
    pub last: ActuatorReport,
    pub rx_ns: u64,
}

impl<R> ReportPort<R> {
    pub fn new(port: R) -> Self {
        Self {
            port,
            last: ActuatorReport::default(),
            rx_ns: 0,
        }
    }
}

impl<R: Source<ActuatorReport>> ReportPort<R> {
    /// Reads the port. A report that does not validate (for `channels`) is not the actuator's
    /// word: it is ignored, and an actuator that only sends such reports goes missing after the
    /// timeout. The report is checked where it lies, and copied once, when it validates.
    pub fn read(&mut self, now_ns: u64, channels: u32) {
        let last = &mut self.last;
        let read = self.port.read_latest_with(|r| {
            let valid = r.validate(channels).is_ok();
            if valid {
                *last = *r;
            }
            valid
        });
        if let Ok((Some(true), _)) = read {
            self.rx_ns = now_ns;
        }
    }
}

/// The sonar's detections and the guard of the plant's protective zone.
pub(super) struct DetectionPort<D> {
    port: D,
    guard: ZoneGuard,
}

impl<D> DetectionPort<D> {
    pub fn new(port: D, zone: ProtectiveZone) -> Self {
        Self {
            port,
            guard: ZoneGuard::new(zone),
        }
    }

    pub fn set_zone(&mut self, zone: ProtectiveZone) {
        self.guard.set_zone(zone);
    }
}

impl<D: Source<SonarDetections>> DetectionPort<D> {
    /// Reads the port: the guard's verdict, whether the plant must stop now. New detections
    /// are judged where they lie, not copied out.
    pub fn must_stop(&mut self, now_ns: u64) -> bool {
        let guard = &mut self.guard;
        match self
            .port
            .read_latest_with(|d| guard.must_stop(now_ns, Some(d)))
        {
            Ok((Some(stop), _)) => stop,
            Ok((None, _)) | Err(_) => self.guard.must_stop(now_ns, None),
        }
    }
}
