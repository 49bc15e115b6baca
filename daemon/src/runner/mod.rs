//! The cycle every actuated plant runs: read -> check -> control -> limit -> lifecycle ->
//! publish -> record. The [`Runner`] owns what is the same for every plant; the plant supplies
//! what is its own through [`PlantLaw`].
//!
//! The runner owns the ports (sensor samples in, commands out, the actuator's reports in, the
//! sonar's detections in) and what it keeps of them (`ports`), the command's limit, the
//! lifecycle ([`Supervisor`]), the command it publishes and the record's common fields. It
//! implements [`Task`], so the scheduler, the daemon and the lockstep harness run it as any
//! task.

mod law;
mod ports;

pub use law::{Cycle, PlantLaw, RunnerParams};

use rtcd_hal::device::{Sink, Source};
use rtcd_hal::wire::{
    command_mode, ActuatorCommand, ActuatorReport, SonarDetections, Stamped, MAX_CHANNELS,
};

use crate::lifecycle::{Publish, Seen, State, Supervisor};
use crate::rt::ticker::Tick;
use crate::safety::{limit_command, Fault};
use crate::scheduler::Task;
use crate::telemetry::Record;
use ports::{DetectionPort, ReportPort, SensorPort};

/// One plant's periodic task: the cycle around the plant's [`PlantLaw`].
pub struct Runner<L: PlantLaw, S, C, R, D> {
    law: L,
    params: RunnerParams,
    sensors: SensorPort<L::Sensors, S>,
    commands: C,
    reports: ReportPort<R>,
    detections: DetectionPort<D>,
    life: Supervisor,
    stop_requested: bool,
    /// The law's command before limits, kept across cycles.
    raw: [f64; MAX_CHANNELS],
}

impl<L: PlantLaw, S, C, R, D> Runner<L, S, C, R, D> {
    /// `law` on these ports; the zone, limits and timing from `law`'s parameters.
    pub fn new(law: L, sensors: S, commands: C, reports: R, detections: D) -> Self {
        assert!(
            L::CHANNELS <= MAX_CHANNELS,
            "a command has at most {MAX_CHANNELS} channels"
        );
        let params = law.runner_params();
        Self {
            law,
            params,
            sensors: SensorPort::new(sensors),
            commands,
            reports: ReportPort::new(reports),
            detections: DetectionPort::new(detections, params.zone),
            life: Supervisor::default(),
            stop_requested: false,
            raw: [0.0; MAX_CHANNELS],
        }
    }

    /// The plant's part.
    pub fn law(&self) -> &L {
        &self.law
    }

    /// The arming epoch of the current (or last) Active period.
    pub fn epoch(&self) -> u32 {
        self.life.epoch()
    }

    /// The plant's operating mode after the last cycle.
    pub fn mode(&self) -> u8 {
        self.law.mode()
    }

    /// Clamps the law's command to the limit. A non-finite channel is a fault: then no channel
    /// is commanded, and the law's held command is dropped. (Safety: a phase of its own.)
    #[inline(never)]
    fn limit(&mut self, fault: &mut Fault) -> [f64; MAX_CHANNELS] {
        let mut cmd = [0.0; MAX_CHANNELS];
        for (out, raw) in cmd[..L::CHANNELS].iter_mut().zip(&self.raw) {
            match limit_command(*raw, self.params.command_limit) {
                Ok(v) => *out = v,
                Err(f) => *fault = f,
            }
        }
        if *fault == Fault::NonFiniteCommand {
            cmd = [0.0; MAX_CHANNELS];
            self.raw = cmd;
        }
        cmd
    }

    /// The command the state calls for: `values` to drive the plant, or the safe values;
    /// tagged with the arming epoch, the sample it answers and the cycle's timing.
    fn command(
        &self,
        tick: &Tick,
        publish: Publish,
        values: [f64; MAX_CHANNELS],
    ) -> ActuatorCommand {
        let sample = self.sensors.last.header();
        ActuatorCommand {
            mode: if publish == Publish::Drive {
                command_mode::DRIVE
            } else {
                command_mode::SAFE
            },
            arm_epoch: self.life.epoch(),
            n_channels: L::CHANNELS as u32,
            sensor_seq: sample.seq,
            sensor_stamp_ns: sample.stamp_ns,
            cycle_deadline_ns: tick.deadline_ns,
            cycle_wake_ns: tick.wake_ns,
            values,
            ..Default::default()
        }
    }
}

/// The cycle's phases, each its own function so that a profiler counts them apart
/// (`rtcd-bench cycle-cost`); a call each is all that costs.
impl<L: PlantLaw, S, C, R, D> Runner<L, S, C, R, D> {
    /// Read: the newest sensor sample and actuator report. Whether a new sample arrived, and
    /// the port's fault.
    #[inline(never)]
    fn read_inputs(&mut self, now_ns: u64) -> (bool, Fault)
    where
        S: Source<L::Sensors>,
        R: Source<ActuatorReport>,
    {
        let read = self.sensors.read(now_ns);
        self.reports.read(now_ns, L::CHANNELS as u32);
        read
    }

    /// Freshness and checks: the plant's checks of a fresh sample `s`, the sensors'
    /// freshness and the zone's verdict. Returns the fault so far, whether the sensors are
    /// fresh and whether the zone is occupied.
    #[inline(never)]
    fn check_inputs(
        &mut self,
        now_ns: u64,
        s: &L::Sensors,
        fresh: bool,
        mut fault: Fault,
    ) -> (Fault, bool, bool)
    where
        S: Source<L::Sensors>,
        D: Source<SonarDetections>,
    {
        if fresh && fault == Fault::None {
            fault = self.law.check(s, &self.sensors.last_good);
            if fault == Fault::None {
                self.sensors.last_good = *s;
            }
        }
        let sensors_fresh = self.sensors.fresh(now_ns, self.params.stale_after_ns);
        let zone_occupied = self.detections.must_stop(now_ns);
        (fault, sensors_fresh, zone_occupied)
    }

    /// The law: the command before limits.
    #[inline(never)]
    fn run_law(&mut self, cx: &Cycle<'_, L::Sensors>) {
        self.law.control(cx, &mut self.raw[..L::CHANNELS]);
    }

    /// The plant's look at the limited command (the SRMS arm's tracking measures).
    #[inline(never)]
    fn note_limited(&mut self, cx: &Cycle<'_, L::Sensors>, cmd: &[f64; MAX_CHANNELS]) {
        self.law.limited(cx, &cmd[..L::CHANNELS]);
    }

    /// The lifecycle's step and the plant's reactions to it.
    #[inline(never)]
    fn step_lifecycle(
        &mut self,
        cx: &Cycle<'_, L::Sensors>,
        sensors_fresh: bool,
        rec: &mut Record,
    ) {
        let step = self.life.step(
            cx.now_ns(),
            &Seen {
                sensors_fresh,
                report: cx.report,
                report_rx_ns: self.reports.rx_ns,
                actuator_timeout_ns: self.params.actuator_timeout_ns,
                fault: cx.fault != Fault::None,
                stop_requested: self.stop_requested,
            },
            &self.params.timing,
        );
        if let Some(cause) = step.stop_cause {
            rec.stop_cause = cause as u8;
            self.law.on_stopped(cx);
        }
        if step.armed() {
            self.law.on_armed(cx);
        }
    }

    /// Publish: the limited command `cmd`, shaped by the plant, when the state drives the
    /// plant; the safe command when it only publishes. Returns what drove the plant (0 where
    /// it was not driven).
    #[inline(never)]
    fn publish(
        &mut self,
        cx: &Cycle<'_, L::Sensors>,
        cmd: &mut [f64; MAX_CHANNELS],
        rec: &mut Record,
    ) -> [f64; MAX_CHANNELS]
    where
        C: Sink<ActuatorCommand>,
    {
        let publish = self.life.state().publishes();
        let mut commanded = [0.0; MAX_CHANNELS];
        if publish == Publish::Drive {
            self.law.drive(cx, &mut cmd[..L::CHANNELS]);
            commanded = *cmd;
        }
        if publish != Publish::Nothing {
            if let Ok(h) = self
                .commands
                .send(self.command(cx.tick, publish, commanded))
            {
                rec.cmd_seq = h.seq;
                rec.cmd_stamp_ns = h.stamp_ns;
            }
        }
        commanded
    }

    /// Record: the cycle's common fields and the plant's signals.
    #[inline(never)]
    fn record(
        &self,
        cx: &Cycle<'_, L::Sensors>,
        commanded: &[f64; MAX_CHANNELS],
        rec: &mut Record,
    ) {
        let header = cx.sample.header();
        rec.state = self.life.state() as u8;
        rec.fault = cx.fault as u8;
        rec.mode = self.law.mode();
        rec.sensor_fresh = cx.fresh;
        rec.sensor_seq = header.seq;
        rec.sensor_stamp_ns = header.stamp_ns;
        rec.sensor_gaps = self.sensors.gaps;
        rec.note_report(cx.report);
        rec.arm_epoch = self.life.epoch();
        self.law.record(cx, &commanded[..L::CHANNELS], rec);
    }
}

impl<L, S, C, R, D> Task for Runner<L, S, C, R, D>
where
    L: PlantLaw,
    S: Source<L::Sensors>,
    C: Sink<ActuatorCommand>,
    R: Source<ActuatorReport>,
    D: Source<SonarDetections>,
{
    type Params = L::Params;

    fn cycle(&mut self, tick: &Tick, rec: &mut Record) {
        let now = tick.wake_ns;
        let prev_stamp_ns = self.sensors.last.header().stamp_ns;
        let (fresh, fault) = self.read_inputs(now);
        let (s, report) = (self.sensors.last, self.reports.last);
        let (mut fault, sensors_fresh, zone_occupied) = self.check_inputs(now, &s, fresh, fault);

        // Control (in every state, so the trace shows what the law wants), then the limit.
        let mut cx = Cycle {
            tick,
            sample: &s,
            prev_stamp_ns,
            fresh,
            fault,
            zone_occupied,
            state: self.life.state(),
            report: &report,
        };
        self.run_law(&cx);
        let mut cmd = self.limit(&mut fault);
        cx.fault = fault;
        self.note_limited(&cx, &cmd);
        self.step_lifecycle(&cx, sensors_fresh, rec);
        let commanded = self.publish(&cx, &mut cmd, rec);
        self.record(&cx, &commanded, rec);
    }

    fn state(&self) -> State {
        self.life.state()
    }

    fn request_stop(&mut self) {
        self.stop_requested = true;
    }

    fn note_actuator_gone(&mut self, gone_ns: u64) {
        self.life.note_actuator_gone(gone_ns);
    }

    fn set_params(&mut self, p: L::Params) {
        self.law.set_params(p);
        self.params = self.law.runner_params();
        self.detections.set_zone(self.params.zone);
    }
}
