//! Lying sensors: the fault modes of the simulated hardware (rtcd-plant and the lockstep
//! backend), for the fault-injection tests and for bench runs against the daemon.
//!
//! A schedule of episodes: the first starts `start_s` after the first sample, one every
//! `every_s`, each `duration_ms` long, taking the configured kinds in turn. During an episode
//! the sample is altered before it is sent; between episodes the sensors tell the truth. Pure,
//! allocation-free, deterministic (the time base is the caller's clock: real or virtual).

use rtcd_hal::wire::{ConveyorSensors, SrmsSensors};
use serde::{Deserialize, Serialize};

use crate::error::WorldError;

/// How a sensor lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorFaultKind {
    /// A value is NaN.
    #[default]
    Nan,
    /// A value is +-infinity.
    Infinity,
    /// A value far outside what the sensor can report.
    OutOfRange,
    /// An encoder reading jumps (lost counts, a flipped bit) and stays offset for the episode.
    Jump,
    /// Every value repeats the episode's first sample while the sequence number advances.
    Frozen,
    /// The sequence number stops advancing while the stamp and values do.
    StuckSequence,
}

impl SensorFaultKind {
    pub const ALL: [SensorFaultKind; 6] = [
        SensorFaultKind::Nan,
        SensorFaultKind::Infinity,
        SensorFaultKind::OutOfRange,
        SensorFaultKind::Jump,
        SensorFaultKind::Frozen,
        SensorFaultKind::StuckSequence,
    ];

    pub const fn as_str(self) -> &'static str {
        match self {
            SensorFaultKind::Nan => "nan",
            SensorFaultKind::Infinity => "infinity",
            SensorFaultKind::OutOfRange => "out-of-range",
            SensorFaultKind::Jump => "jump",
            SensorFaultKind::Frozen => "frozen",
            SensorFaultKind::StuckSequence => "stuck-sequence",
        }
    }

    /// The safety layer's name for what this lie must be detected as.
    pub const fn detected_as(self) -> rtcd::safety::Fault {
        use rtcd::safety::Fault;
        match self {
            SensorFaultKind::Nan | SensorFaultKind::Infinity => Fault::NonFiniteSensor,
            SensorFaultKind::OutOfRange => Fault::SensorOutOfRange,
            SensorFaultKind::Jump => Fault::SensorJump,
            SensorFaultKind::Frozen => Fault::FrozenSensor,
            SensorFaultKind::StuckSequence => Fault::StuckSequence,
        }
    }
}

/// Most kinds a schedule lists.
pub const MAX_KINDS: usize = 12;

/// The kinds a schedule takes in turn (a TOML array of names; kept fixed-size so that the
/// configuration stays `Copy` and the injector allocation-free).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(try_from = "Vec<SensorFaultKind>")]
pub struct FaultKinds {
    kinds: [SensorFaultKind; MAX_KINDS],
    n: usize,
}

impl TryFrom<Vec<SensorFaultKind>> for FaultKinds {
    type Error = WorldError;
    fn try_from(v: Vec<SensorFaultKind>) -> Result<Self, WorldError> {
        if v.len() > MAX_KINDS {
            return Err(WorldError::TooManyKinds { listed: v.len() });
        }
        let mut k = FaultKinds::default();
        k.kinds[..v.len()].copy_from_slice(&v);
        k.n = v.len();
        Ok(k)
    }
}

impl FaultKinds {
    pub fn as_slice(&self) -> &[SensorFaultKind] {
        &self.kinds[..self.n]
    }
}

/// The world's `[conveyor.faults]`, `[srms.faults]`: the simulated sensors' lies (none by default).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorFaultConfig {
    /// Kinds taken in turn, one an episode: "nan", "infinity", "out-of-range", "jump", "frozen",
    /// "stuck-sequence". Empty: the sensors never lie.
    pub kinds: FaultKinds,
    /// The first episode starts this long after the first sample, s.
    pub start_s: f64,
    /// An episode starts every this many seconds.
    pub every_s: f64,
    /// Each episode lasts this long, ms.
    pub duration_ms: f64,
}

impl Default for SensorFaultConfig {
    fn default() -> Self {
        Self {
            kinds: FaultKinds::default(),
            start_s: 1.0,
            every_s: 2.0,
            duration_ms: 20.0,
        }
    }
}

impl SensorFaultConfig {
    /// A one-line reason naming the key, if the schedule is unusable.
    pub fn validate(&self, key: &str) -> Result<(), WorldError> {
        let ok = |v: f64, lo: f64, hi: f64| v.is_finite() && v >= lo && v <= hi;
        if !ok(self.start_s, 0.0, 1e6) {
            return Err(WorldError::FaultStart {
                key: key.to_owned(),
                start_s: self.start_s,
            });
        }
        if !ok(self.every_s, 0.001, 1e6) {
            return Err(WorldError::FaultEvery {
                key: key.to_owned(),
                every_s: self.every_s,
            });
        }
        if !ok(self.duration_ms, 0.001, self.every_s * 1e3) {
            return Err(WorldError::FaultDuration {
                key: key.to_owned(),
                duration_ms: self.duration_ms,
                every_ms: self.every_s * 1e3,
            });
        }
        Ok(())
    }
}

/// A sample type the injector can make lie. `episode` varies which value lies and in which
/// direction, so that a long run exercises every channel.
pub trait Lie: Copy {
    fn set_nan(&mut self, episode: u64);
    fn set_infinite(&mut self, episode: u64);
    fn set_out_of_range(&mut self, episode: u64);
    /// Offsets an encoder reading by far more than one period's motion can explain.
    fn jump(&mut self, episode: u64);
    /// Copies every measured value of `frozen` (not the header nor the plant's bookkeeping).
    fn freeze_to(&mut self, frozen: &Self);
}

fn sign(episode: u64) -> f64 {
    if episode.is_multiple_of(2) {
        1.0
    } else {
        -1.0
    }
}

impl Lie for ConveyorSensors {
    fn set_nan(&mut self, _: u64) {
        self.rel_e_m = f64::NAN;
    }
    fn set_infinite(&mut self, episode: u64) {
        self.rel_e_m = sign(episode) * f64::INFINITY;
    }
    fn set_out_of_range(&mut self, episode: u64) {
        // 20 cm from a sensor whose range is a few millimetres.
        self.rel_e_m = sign(episode) * 0.2;
    }
    fn jump(&mut self, episode: u64) {
        // 2 cm of table encoder (10 um counts): twenty times what the table moves in 1 ms at
        // full voltage, yet inside its travel, so only the jump detector sees it.
        self.table_counts += sign(episode) as i64 * 2_000;
    }
    fn freeze_to(&mut self, f: &Self) {
        self.belt_counts = f.belt_counts;
        self.table_counts = f.table_counts;
        self.rel_e_m = f.rel_e_m;
        self.rel_flags = f.rel_flags;
        self.workpiece_count = f.workpiece_count;
    }
}

impl Lie for SrmsSensors {
    fn set_nan(&mut self, episode: u64) {
        self.theta_rad[(episode % 6) as usize] = f64::NAN;
    }
    fn set_infinite(&mut self, episode: u64) {
        self.theta_dot_rad_s[(episode % 6) as usize] = sign(episode) * f64::INFINITY;
    }
    fn set_out_of_range(&mut self, episode: u64) {
        // 100 rad/s from joints that move at a few mrad/s.
        self.theta_dot_rad_s[(episode % 6) as usize] = sign(episode) * 100.0;
    }
    fn jump(&mut self, episode: u64) {
        // 0.1 rad on one joint encoder.
        self.theta_rad[(episode % 6) as usize] += sign(episode) * 0.1;
    }
    fn freeze_to(&mut self, f: &Self) {
        self.theta_rad = f.theta_rad;
        self.theta_dot_rad_s = f.theta_dot_rad_s;
        self.ee_pose_m_rad = f.ee_pose_m_rad;
        self.ee_rate_m_s_rad_s = f.ee_rate_m_s_rad_s;
        self.elastic_m_rad = f.elastic_m_rad;
    }
}

/// What the sender must do with the altered sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Send it as usual.
    Normal,
    /// Send it with the previous sample's sequence number (a stuck publisher).
    RepeatSequence,
}

/// The schedule's state. One a sensor stream.
#[derive(Debug, Clone, Copy)]
pub struct SensorFaults<T: Lie> {
    kinds: FaultKinds,
    /// The schedule in whole nanoseconds, so that episode edges fall where it says.
    start_ns: u64,
    every_ns: u64,
    duration_ns: u64,
    t0_ns: Option<u64>,
    /// The episode under way: its index and its first sample (what a frozen sensor repeats).
    episode: Option<(u64, T)>,
    injected: [u64; SensorFaultKind::ALL.len()],
    lying_samples: u64,
}

impl<T: Lie> SensorFaults<T> {
    pub fn new(cfg: SensorFaultConfig) -> Self {
        Self {
            kinds: cfg.kinds,
            start_ns: (cfg.start_s * 1e9).round() as u64,
            every_ns: ((cfg.every_s * 1e9).round() as u64).max(1),
            duration_ns: (cfg.duration_ms * 1e6).round() as u64,
            t0_ns: None,
            episode: None,
            injected: [0; SensorFaultKind::ALL.len()],
            lying_samples: 0,
        }
    }

    pub fn enabled(&self) -> bool {
        !self.kinds.as_slice().is_empty()
    }

    /// Alters `sample` (taken at `now_ns`) when an episode is under way.
    pub fn apply(&mut self, now_ns: u64, sample: &mut T) -> Delivery {
        let kinds = self.kinds.as_slice();
        if kinds.is_empty() {
            return Delivery::Normal;
        }
        let t0 = *self.t0_ns.get_or_insert(now_ns);
        let episode = now_ns
            .saturating_sub(t0)
            .checked_sub(self.start_ns)
            .and_then(|t| (t % self.every_ns < self.duration_ns).then_some(t / self.every_ns));
        let Some(ep) = episode else {
            self.episode = None;
            return Delivery::Normal;
        };
        let kind = kinds[(ep % kinds.len() as u64) as usize];
        self.lying_samples += 1;
        let first = match self.episode {
            Some((e, first)) if e == ep => first,
            _ => {
                self.episode = Some((ep, *sample));
                self.injected[kind as usize] += 1;
                *sample
            }
        };
        match kind {
            SensorFaultKind::Nan => sample.set_nan(ep),
            SensorFaultKind::Infinity => sample.set_infinite(ep),
            SensorFaultKind::OutOfRange => sample.set_out_of_range(ep),
            SensorFaultKind::Jump => sample.jump(ep),
            SensorFaultKind::Frozen => sample.freeze_to(&first),
            SensorFaultKind::StuckSequence => return Delivery::RepeatSequence,
        }
        Delivery::Normal
    }

    /// Samples sent during episodes so far (a frozen episode's first sample included).
    pub fn lying_samples(&self) -> u64 {
        self.lying_samples
    }

    /// Episodes begun so far, by kind (in the order of [`SensorFaultKind::ALL`]).
    pub fn injected(&self) -> [u64; SensorFaultKind::ALL.len()] {
        self.injected
    }

    /// The same as (name, episodes) pairs, for a report.
    pub fn injected_named(&self) -> Vec<(String, u64)> {
        SensorFaultKind::ALL
            .iter()
            .map(|k| (k.as_str().to_string(), self.injected[*k as usize]))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn all_kinds() -> SensorFaultConfig {
        SensorFaultConfig {
            kinds: FaultKinds::try_from(SensorFaultKind::ALL.to_vec()).unwrap(),
            start_s: 0.1,
            every_s: 0.1,
            duration_ms: 5.0,
        }
    }

    fn sample() -> ConveyorSensors {
        ConveyorSensors {
            belt_counts: 100,
            table_counts: 50,
            rel_e_m: 1e-4,
            ..Default::default()
        }
    }

    #[test]
    fn episodes_take_the_kinds_in_turn_and_the_truth_returns_between() {
        let mut f = SensorFaults::<ConveyorSensors>::new(all_kinds());
        let mut seen = Vec::new();
        for ms in 0..800u64 {
            let mut s = sample();
            s.belt_counts += ms as i64;
            let send = f.apply(ms * MS, &mut s);
            let lied = s.rel_e_m != 1e-4
                || s.table_counts != 50
                || s.belt_counts != 100 + ms as i64
                || send == Delivery::RepeatSequence;
            // The frozen episode (at 500 ms) repeats its first sample: that one is still true.
            let in_episode = ms >= 100 && (ms % 100) < 5 && ms != 500;
            assert_eq!(lied, in_episode, "at {ms} ms");
            if ms >= 100 && ms % 100 == 0 {
                seen.push((s, send));
            }
        }
        assert_eq!(f.injected(), [2, 1, 1, 1, 1, 1]);
        assert_eq!(f.lying_samples(), 7 * 5);
        assert!(seen[0].0.rel_e_m.is_nan());
        assert!(seen[1].0.rel_e_m.is_infinite());
        assert!(seen[2].0.rel_e_m.abs() > 0.1);
        assert_eq!((seen[3].0.table_counts - 50).abs(), 2_000);
        assert_eq!(seen[5].1, Delivery::RepeatSequence);
    }

    #[test]
    fn a_frozen_sensor_repeats_the_episodes_first_sample() {
        let cfg = SensorFaultConfig {
            kinds: FaultKinds::try_from(vec![SensorFaultKind::Frozen]).unwrap(),
            start_s: 0.0,
            every_s: 1.0,
            duration_ms: 10.0,
        };
        let mut f = SensorFaults::<ConveyorSensors>::new(cfg);
        let mut out = Vec::new();
        for ms in 0..12u64 {
            let mut s = sample();
            s.belt_counts += ms as i64;
            f.apply(ms * MS, &mut s);
            out.push(s.belt_counts);
        }
        assert!(out[..10].iter().all(|&c| c == 100), "{out:?}");
        assert_eq!(out[10], 110, "the truth returns after the episode");
    }

    #[test]
    fn no_kinds_no_lies_and_bad_schedules_are_named() {
        let mut f = SensorFaults::<SrmsSensors>::new(SensorFaultConfig::default());
        let mut s = SrmsSensors::default();
        for ms in 0..5_000 {
            assert_eq!(f.apply(ms * MS, &mut s), Delivery::Normal);
        }
        assert_eq!(s, SrmsSensors::default());
        assert!(!f.enabled());
        let bad = SensorFaultConfig {
            duration_ms: 3_000.0,
            ..Default::default()
        };
        assert!(bad
            .validate("k")
            .unwrap_err()
            .to_string()
            .starts_with("k.duration_ms"));
        assert!(SensorFaultConfig::default().validate("k").is_ok());
    }

    #[test]
    fn every_kind_maps_to_a_distinct_detection_except_the_non_finite_pair() {
        let mut d: Vec<_> = SensorFaultKind::ALL
            .iter()
            .map(|k| k.detected_as() as u8)
            .collect();
        d.dedup();
        assert_eq!(d.len(), 5);
    }
}
