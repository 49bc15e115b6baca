//! The run's figures, accumulated from records off the cycle path.

use hdrhistogram::Histogram;
use serde::Serialize;

use super::record::Record;
use crate::lifecycle::{State, StopCause};
use crate::safety::Fault;

/// Percentiles of one latency, microseconds.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Percentiles {
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub p9999_us: f64,
    pub max_us: f64,
}

/// A latency histogram in ns, 1 ns to 100 s at 3 significant digits; values out of range are
/// saturated, never dropped.
pub struct LatencyHistogram(Histogram<u64>);

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self(Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid static bounds"))
    }
}

impl LatencyHistogram {
    pub fn record_ns(&mut self, ns: u64) {
        self.0.saturating_record(ns.max(1));
    }

    pub fn percentiles(&self) -> Percentiles {
        let h = &self.0;
        if h.is_empty() {
            return Percentiles::default();
        }
        let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
        Percentiles {
            count: h.len(),
            p50_us: us(0.5),
            p90_us: us(0.9),
            p99_us: us(0.99),
            p999_us: us(0.999),
            p9999_us: us(0.9999),
            max_us: h.max() as f64 / 1e3,
        }
    }

    pub fn histogram(&self) -> &Histogram<u64> {
        &self.0
    }

    /// Samples above `threshold_ns`: the outliers, counted rather than clipped.
    pub fn count_above_ns(&self, threshold_ns: u64) -> u64 {
        self.0
            .count_between(threshold_ns.saturating_add(1), u64::MAX)
    }
}

/// One tracked workpiece of the conveyor.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct TrackFigures {
    /// From the start of tracking until |e| stays within the band, s; None if it never settled.
    pub settling_s: Option<f64>,
    /// Largest |e| the sensor read while tracking, m (the sensor clips at its range).
    pub peak_abs_e_m: f64,
    /// RMS of e after settling, m.
    pub rms_e_settled_m: f64,
    /// Cycles the sensor was saturated during the track.
    pub saturated_cycles: u64,
    /// The run ended while this workpiece was still being tracked: unsettled is then no
    /// verdict on the controller.
    pub open_at_end: bool,
}

/// Figures of one plant's task.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct PlantSummary {
    pub plant: String,
    pub period_ns: u64,
    pub cycles: u64,
    pub overruns: u64,
    pub skipped_periods: u64,
    pub wakeup_latency: Percentiles,
    pub compute: Percentiles,
    /// Age of the sensor sample when the cycle used it (transport plus the phase between the
    /// plant's clock and the daemon's).
    pub sensor_age: Percentiles,
    /// Daemon publish -> actuator report of what it applied.
    pub command_to_actuator: Percentiles,
    /// Plant's sensor stamp -> actuator report of the command computed from it.
    pub closed_loop: Percentiles,
    pub commands_sent: u64,
    pub safe_commands_sent: u64,
    /// From the newest actuator report: commands received, and missing from the sequence.
    pub commands_received_by_actuator: u64,
    pub commands_lost: u64,
    pub sensor_gaps: u64,
    pub safe_stops: u64,
    /// Controlled stops for an occupied protective zone.
    pub protective_stops: u64,
    /// Why the plant left Active, counted by cause.
    pub safe_stop_causes: Vec<(String, u64)>,
    pub cycles_in_state: Vec<(String, u64)>,
    pub faults: Vec<(String, u64)>,
    pub tracks: Vec<TrackFigures>,
}

/// A fault of the same kind seen again within this time of its last sighting belongs to the same
/// episode (is not reported or counted again), ns. Longer than the re-arm delay, so that a fault
/// that recurs at each re-arm is one episode.
pub const FAULT_EPISODE_GAP_NS: u64 = 1_000_000_000;

/// Accumulates [`PlantSummary`] from records.
pub struct SummaryBuilder {
    s: PlantSummary,
    wake: LatencyHistogram,
    compute: LatencyHistogram,
    age: LatencyHistogram,
    cmd: LatencyHistogram,
    closed: LatencyHistogram,
    state_cycles: [u64; 5],
    /// Fault episodes by code, and when each code was last seen (a record's wake-up, ns).
    fault_counts: [u64; Fault::MAX_CODE + 1],
    fault_seen_ns: [Option<u64>; Fault::MAX_CODE + 1],
    cause_counts: [u64; 8],
    last_state: u8,
    last_mode: u8,
    last_report_stamp: u64,
    settle_band_m: f64,
    track: Option<TrackAcc>,
    /// Workpiece tracks are the conveyor's.
    conveyor_tracks: bool,
    newly_faulted: Option<Fault>,
}

struct TrackAcc {
    start_ns: u64,
    last_outside_ns: u64,
    peak: f64,
    sum_sq_after: f64,
    n_after: u64,
    saturated: u64,
}

/// Conveyor modes as the task records them.
pub mod conveyor_mode {
    pub const WAITING: u8 = 0;
    pub const TRACKING: u8 = 1;
    pub const RETURNING: u8 = 2;
    /// Stopped under control: an echo in the protective zone (or a silent sonar).
    pub const PROTECTIVE_STOP: u8 = 3;
}

/// SRMS modes as the task records them.
pub mod srms_mode {
    /// Not yet armed: the manoeuvre has not started.
    pub const WAITING: u8 = 0;
    /// Following the trajectory (37).
    pub const MANOEUVRE: u8 = 1;
    /// After T: holding the final pose.
    pub const HOLDING: u8 = 2;
    /// The trajectory's clock slowing to a halt, or halted, for an occupied protective zone (or a
    /// silent sonar): the arm decelerates and holds its pose. Same code as the conveyor's.
    pub const PROTECTIVE_STOP: u8 = super::conveyor_mode::PROTECTIVE_STOP;
    /// The clock ramping back to speed after a protective stop or a re-arm.
    pub const RESUMING: u8 = 4;
}

impl SummaryBuilder {
    pub fn new(plant: &str, period_ns: u64, settle_band_m: f64) -> Self {
        Self {
            s: PlantSummary {
                plant: plant.into(),
                period_ns,
                ..Default::default()
            },
            wake: LatencyHistogram::default(),
            compute: LatencyHistogram::default(),
            age: LatencyHistogram::default(),
            cmd: LatencyHistogram::default(),
            closed: LatencyHistogram::default(),
            state_cycles: [0; 5],
            fault_counts: [0; Fault::MAX_CODE + 1],
            fault_seen_ns: [None; Fault::MAX_CODE + 1],
            cause_counts: [0; 8],
            last_state: State::Init as u8,
            last_mode: 0,
            last_report_stamp: 0,
            settle_band_m,
            track: None,
            conveyor_tracks: plant == rtcd_hal::services::Plant::Conveyor.as_str(),
            newly_faulted: None,
        }
    }

    pub fn plant(&self) -> &str {
        &self.s.plant
    }

    /// A fault that began with the record just added (for a one-time log line).
    pub fn take_new_fault(&mut self) -> Option<Fault> {
        self.newly_faulted.take()
    }

    pub fn add(&mut self, r: &Record) {
        let s = &mut self.s;
        s.cycles += 1;
        if r.skipped > 0 {
            s.overruns += 1;
            s.skipped_periods += r.skipped;
        }
        self.wake.record_ns(r.wake_ns.saturating_sub(r.deadline_ns));
        self.compute.record_ns(r.end_ns.saturating_sub(r.wake_ns));
        if r.sensor_fresh && r.sensor_stamp_ns > 0 {
            self.age
                .record_ns(r.wake_ns.saturating_sub(r.sensor_stamp_ns));
        }
        if r.report_stamp_ns > 0 && r.report_stamp_ns != self.last_report_stamp {
            self.last_report_stamp = r.report_stamp_ns;
            if r.report_cmd_stamp_ns > 0 {
                self.cmd
                    .record_ns(r.report_stamp_ns.saturating_sub(r.report_cmd_stamp_ns));
            }
            if r.report_sensor_stamp_ns > 0 {
                self.closed
                    .record_ns(r.report_stamp_ns.saturating_sub(r.report_sensor_stamp_ns));
            }
        }
        if r.cmd_seq > 0 {
            if State::from_u8(r.state) == Some(State::SafeStop) {
                s.safe_commands_sent += 1;
            } else {
                s.commands_sent += 1;
            }
        }
        s.commands_received_by_actuator = s
            .commands_received_by_actuator
            .max(r.report_commands_received);
        s.commands_lost = s.commands_lost.max(r.report_command_gaps);
        s.sensor_gaps = s.sensor_gaps.max(r.sensor_gaps);
        if r.state == State::SafeStop as u8 && self.last_state != State::SafeStop as u8 {
            s.safe_stops += 1;
        }
        if r.mode == conveyor_mode::PROTECTIVE_STOP && self.last_mode != r.mode {
            s.protective_stops += 1;
        }
        self.last_mode = r.mode;
        if r.stop_cause != 0 {
            self.cause_counts[(r.stop_cause as usize).min(7)] += 1;
        }
        self.last_state = r.state;
        if let Some(n) = self.state_cycles.get_mut(r.state as usize) {
            *n += 1;
        }
        // One episode of a kind lasts while it recurs within FAULT_EPISODE_GAP_NS: a sensor that
        // lies on and off, or a plant that faults again at each re-arm, is reported once.
        if let Some(seen) = self
            .fault_seen_ns
            .get_mut(r.fault as usize)
            .filter(|_| r.fault != 0)
        {
            if seen.is_none_or(|t| r.wake_ns.saturating_sub(t) > FAULT_EPISODE_GAP_NS) {
                self.fault_counts[r.fault as usize] += 1;
                self.newly_faulted = Some(Fault::from_u8(r.fault));
            }
            *seen = Some(r.wake_ns);
        }
        self.track_conveyor(r);
    }

    fn track_conveyor(&mut self, r: &Record) {
        if !self.conveyor_tracks {
            return;
        }
        if r.mode == conveyor_mode::TRACKING && r.state == State::Active as u8 {
            let e = r.signals[0];
            let saturated = r.signals[6] != 0.0;
            let t = r.wake_ns;
            let acc = self.track.get_or_insert(TrackAcc {
                start_ns: t,
                last_outside_ns: t,
                peak: 0.0,
                sum_sq_after: 0.0,
                n_after: 0,
                saturated: 0,
            });
            acc.peak = acc.peak.max(e.abs());
            if saturated {
                acc.saturated += 1;
            }
            if e.abs() > self.settle_band_m || saturated {
                acc.last_outside_ns = t;
                acc.sum_sq_after = 0.0;
                acc.n_after = 0;
            } else {
                acc.sum_sq_after += e * e;
                acc.n_after += 1;
            }
        } else if let Some(acc) = self.track.take() {
            self.close_track(acc, false);
        }
    }

    fn close_track(&mut self, acc: TrackAcc, open_at_end: bool) {
        let settled = acc.n_after > 0;
        self.s.tracks.push(TrackFigures {
            settling_s: settled
                .then(|| (acc.last_outside_ns.saturating_sub(acc.start_ns)) as f64 * 1e-9),
            peak_abs_e_m: acc.peak,
            rms_e_settled_m: if settled {
                (acc.sum_sq_after / acc.n_after as f64).sqrt()
            } else {
                0.0
            },
            saturated_cycles: acc.saturated,
            open_at_end,
        });
    }

    pub fn finish(mut self) -> PlantSummary {
        // A track still open at the end is closed as it stands, marked so.
        if let Some(acc) = self.track.take() {
            self.close_track(acc, true);
        }
        let mut s = self.s;
        s.wakeup_latency = self.wake.percentiles();
        s.compute = self.compute.percentiles();
        s.sensor_age = self.age.percentiles();
        s.command_to_actuator = self.cmd.percentiles();
        s.closed_loop = self.closed.percentiles();
        s.cycles_in_state = (0..5u8)
            .filter_map(|i| {
                State::from_u8(i).map(|st| (st.as_str().to_string(), self.state_cycles[i as usize]))
            })
            .collect();
        s.safe_stop_causes = StopCause::ALL
            .iter()
            .map(|c| (c.as_str().to_string(), self.cause_counts[*c as usize]))
            .filter(|(_, n)| *n > 0)
            .collect();
        s.faults = Fault::ALL
            .iter()
            .map(|f| (f.as_str().to_string(), self.fault_counts[*f as usize]))
            .filter(|(_, n)| *n > 0)
            .collect();
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(t_ms: u64, mode: u8, e_m: f64) -> Record {
        let mut r = Record {
            cycle: t_ms,
            deadline_ns: t_ms * 1_000_000,
            wake_ns: t_ms * 1_000_000 + 10_000,
            end_ns: t_ms * 1_000_000 + 30_000,
            state: State::Active as u8,
            mode,
            ..Default::default()
        };
        r.signals[0] = e_m;
        r
    }

    #[test]
    fn settling_time_is_the_last_excursion_outside_the_band() {
        let mut b = SummaryBuilder::new("conveyor", 1_000_000, 0.5e-3);
        // Track starts at 100 ms, error outside the band until 350 ms, inside after.
        for t in 100..1000 {
            let e = if t < 350 { 1e-3 } else { 1e-4 };
            b.add(&rec(t, conveyor_mode::TRACKING, e));
        }
        b.add(&rec(1000, conveyor_mode::RETURNING, 0.0));
        // A second workpiece the run ends on.
        for t in 1100..1200 {
            b.add(&rec(t, conveyor_mode::TRACKING, 1e-3));
        }
        let s = b.finish();
        assert_eq!(s.tracks.len(), 2);
        assert!(s.tracks[1].open_at_end && s.tracks[1].settling_s.is_none());
        let tr = &s.tracks[0];
        assert!(!tr.open_at_end);
        assert!((tr.settling_s.unwrap() - 0.249).abs() < 1e-9, "{tr:?}");
        assert!((tr.peak_abs_e_m - 1e-3).abs() < 1e-15);
        assert!((tr.rms_e_settled_m - 1e-4).abs() < 1e-12);
        assert_eq!(s.wakeup_latency.count, 1001);
        assert!((s.wakeup_latency.p50_us - 10.0).abs() < 0.1);
        assert!((s.compute.max_us - 20.0).abs() < 0.1);
    }

    #[test]
    fn overruns_safe_stops_and_faults_are_counted_once_per_onset() {
        let mut b = SummaryBuilder::new("conveyor", 1_000_000, 0.5e-3);
        let mut r = rec(1, conveyor_mode::WAITING, 0.0);
        r.skipped = 3;
        b.add(&r);
        for _ in 0..3 {
            let mut r = rec(2, conveyor_mode::WAITING, 0.0);
            r.state = State::SafeStop as u8;
            r.fault = Fault::NonFiniteSensor as u8;
            b.add(&r);
        }
        let mut r = rec(3, conveyor_mode::WAITING, 0.0);
        r.state = State::SafeStop as u8;
        r.stop_cause = StopCause::StaleSensors as u8;
        b.add(&r);
        assert_eq!(b.take_new_fault(), Some(Fault::NonFiniteSensor));
        assert_eq!(b.take_new_fault(), None);
        let s = b.finish();
        assert_eq!((s.overruns, s.skipped_periods, s.safe_stops), (1, 3, 1));
        assert_eq!(s.faults, vec![("non-finite sensor value".to_string(), 1)]);
        assert_eq!(s.safe_stop_causes, vec![("stale sensors".to_string(), 1)]);
    }

    #[test]
    fn a_fault_recurring_within_the_episode_gap_is_one_episode() {
        let mut b = SummaryBuilder::new("srms", 1_000_000, 0.5e-3);
        let mut at = |t_ms: u64, f: Fault| {
            let mut r = rec(t_ms, 0, 0.0);
            r.fault = f as u8;
            b.add(&r);
            b.take_new_fault()
        };
        assert_eq!(
            at(10, Fault::SensorOutOfRange),
            Some(Fault::SensorOutOfRange)
        );
        assert_eq!(at(11, Fault::None), None);
        // Back at each re-arm, every 600 ms: the same episode.
        assert_eq!(at(600, Fault::SensorOutOfRange), None);
        assert_eq!(at(1200, Fault::SensorOutOfRange), None);
        // Another kind is its own episode; after more than the gap, the first is new again.
        assert_eq!(at(1300, Fault::SensorJump), Some(Fault::SensorJump));
        assert_eq!(
            at(2300, Fault::SensorOutOfRange),
            Some(Fault::SensorOutOfRange)
        );
        let s = b.finish();
        let count = |name: &str| s.faults.iter().find(|(n, _)| n == name).unwrap().1;
        assert_eq!(count("sensor value out of range"), 2);
        assert_eq!(count("sensor reading jumped"), 1);
    }
}
