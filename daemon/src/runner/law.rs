//! What a plant supplies to the runner ([`PlantLaw`]), what it is told of each cycle
//! ([`Cycle`]), and the part of its parameters the runner uses ([`RunnerParams`]).

use rtcd_hal::wire::{ActuatorReport, Stamped};

use crate::config::{ProtectiveZone, TaskConfig};
use crate::lifecycle::{State, Timing};
use crate::rt::ticker::Tick;
use crate::safety::Fault;
use crate::telemetry::Record;

/// The runner's part of a plant's parameters (reloadable with them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunnerParams {
    /// A sample older than this (by its own stamp) is stale.
    pub stale_after_ns: u64,
    /// Without a valid report for this long the actuator is missing.
    pub actuator_timeout_ns: u64,
    pub timing: Timing,
    /// The sonar-guarded zone (enabled only when the sonar is).
    pub zone: ProtectiveZone,
    /// Every channel of the command is clamped to +-this.
    pub command_limit: f64,
}

impl RunnerParams {
    /// From a plant's task table, its protective zone (with `sonar_enabled`) and its command
    /// limit.
    pub fn of(
        task: &TaskConfig,
        zone: &ProtectiveZone,
        sonar_enabled: bool,
        command_limit: f64,
    ) -> Self {
        Self {
            stale_after_ns: task.period_ns() * task.stale_after_periods as u64,
            actuator_timeout_ns: task.actuator_timeout_ms as u64 * 1_000_000,
            timing: Timing {
                rearm_after_ns: task.rearm_after_ms as u64 * 1_000_000,
                safe_stop_ns: task.safe_stop_ms as u64 * 1_000_000,
            },
            zone: ProtectiveZone {
                enabled: zone.enabled && sonar_enabled,
                ..*zone
            },
            command_limit,
        }
    }
}

/// What one cycle saw, as the plant's hooks get it.
#[derive(Debug, Clone, Copy)]
pub struct Cycle<'a, S> {
    pub tick: &'a Tick,
    /// The newest sample, fresh this cycle or not.
    pub sample: &'a S,
    /// The stamp of the sample received before it (0: none).
    pub prev_stamp_ns: u64,
    /// Whether `sample` arrived this cycle.
    pub fresh: bool,
    /// The fault found so far: the sensors' up to the law, with the command's from the limit on.
    pub fault: Fault,
    /// The sonar's verdict: the plant must stop for the protective zone.
    pub zone_occupied: bool,
    /// The lifecycle state at the start of the cycle (before this cycle's step).
    pub state: State,
    /// The newest report of the plant's actuator that validated.
    pub report: &'a ActuatorReport,
}

impl<S> Cycle<'_, S> {
    pub fn now_ns(&self) -> u64 {
        self.tick.wake_ns
    }

    /// A new sample arrived and nothing is wrong so far: the law may act on it.
    pub fn sample_ok(&self) -> bool {
        self.fresh && self.fault == Fault::None
    }
}

/// What a plant supplies to the [`super::Runner`]: its law (the one required time-critical
/// method), its sensor checks, its reactions to the lifecycle and its record fields. Every hook
/// runs on the cycle path: it must not allocate, lock, log or block.
pub trait PlantLaw {
    /// The plant's sensor sample.
    type Sensors: Stamped + Default;
    /// The plant's parameters, copied in (reloadable).
    type Params: Copy + Send + 'static;
    /// Outputs of the plant's actuator group: the command's channels (at most `MAX_CHANNELS`).
    const CHANNELS: usize;

    /// The runner's part of the current parameters (at the start and after a reload).
    fn runner_params(&self) -> RunnerParams;

    /// The law, every cycle, after the sensor checks and the zone's verdict: writes the command
    /// before limits into `raw`. `raw` keeps the previous cycle's command until written (a law
    /// may hold it while no new sample arrives); a non-finite command is zeroed by the limit.
    fn control(&mut self, cx: &Cycle<'_, Self::Sensors>, raw: &mut [f64]);

    /// The plant's checks of a fresh sample against `last_good`, the newest sample that passed
    /// them. A sample that passes becomes `last_good`.
    fn check(&mut self, _s: &Self::Sensors, _last_good: &Self::Sensors) -> Fault {
        Fault::None
    }

    /// The command after the limit, before the lifecycle step (`cx.fault` has the limit's
    /// verdict).
    fn limited(&mut self, _cx: &Cycle<'_, Self::Sensors>, _cmd: &[f64]) {}

    /// This cycle's step moved the plant from Active to SafeStop.
    fn on_stopped(&mut self, _cx: &Cycle<'_, Self::Sensors>) {}

    /// This cycle's step entered Active: a new arming epoch.
    fn on_armed(&mut self, _cx: &Cycle<'_, Self::Sensors>) {}

    /// Shapes the limited command that is about to drive the plant (only when it does).
    fn drive(&mut self, _cx: &Cycle<'_, Self::Sensors>, _cmd: &mut [f64]) {}

    /// The plant's own record fields (its signals); `commanded` is what drove the plant this
    /// cycle (0 where it was not driven).
    fn record(&self, _cx: &Cycle<'_, Self::Sensors>, _commanded: &[f64], _rec: &mut Record) {}

    /// The plant's own operating mode, for the record and the supervisor.
    fn mode(&self) -> u8 {
        0
    }

    /// New parameters from a reload, at the start of a cycle.
    fn set_params(&mut self, _p: Self::Params) {}
}
