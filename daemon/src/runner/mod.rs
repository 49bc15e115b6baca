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
    command_mode, ActuatorCommand, ActuatorReport, Header, SonarDetections, Stamped, MAX_CHANNELS,
};

use crate::lifecycle::{Publish, Seen, State, Supervisor, Timing};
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

    /// Clamps the law's command `raw` to `command_limit`. A non-finite channel is a fault:
    /// then no channel is commanded, and the law's held command is dropped. (Safety: a phase of
    /// its own.)
    #[inline(never)]
    fn limit(
        raw: &mut [f64; MAX_CHANNELS],
        command_limit: f64,
        fault: &mut Fault,
    ) -> [f64; MAX_CHANNELS] {
        let mut cmd = [0.0; MAX_CHANNELS];
        for (out, raw) in cmd[..L::CHANNELS].iter_mut().zip(raw.iter()) {
            match limit_command(*raw, command_limit) {
                Ok(v) => *out = v,
                Err(f) => *fault = f,
            }
        }
        if *fault == Fault::NonFiniteCommand {
            cmd = [0.0; MAX_CHANNELS];
            *raw = cmd;
        }
        cmd
    }

    /// The command the state calls for: `values` to drive the plant, or the safe values;
    /// tagged with the arming epoch, the sample it answers and the cycle's timing.
    fn command(
        tick: &Tick,
        sample: &Header,
        arm_epoch: u32,
        publish: Publish,
        values: [f64; MAX_CHANNELS],
    ) -> ActuatorCommand {
        ActuatorCommand {
            mode: if publish == Publish::Drive {
                command_mode::DRIVE
            } else {
                command_mode::SAFE
            },
            arm_epoch,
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
/// (`rtcd-bench cycle-cost`); a call each is all that costs. From the law on they take the
/// runner's parts they use, so that the cycle's [`Cycle`] can borrow the sample and the report
/// where the ports keep them instead of a copy of each.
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

    /// Freshness and checks: the plant's checks of the newest sample when it is fresh, the
    /// sensors' freshness and the zone's verdict. Returns the fault so far, whether the sensors
    /// are fresh and whether the zone is occupied.
    #[inline(never)]
    fn check_inputs(&mut self, now_ns: u64, fresh: bool, mut fault: Fault) -> (Fault, bool, bool)
    where
        S: Source<L::Sensors>,
        D: Source<SonarDetections>,
    {
        if fresh && fault == Fault::None {
            let port = &mut self.sensors;
            fault = self.law.check(&port.last, &port.last_good);
            if fault == Fault::None {
                port.last_good = port.last;
            }
        }
        let sensors_fresh = self.sensors.fresh(now_ns, self.params.stale_after_ns);
        let zone_occupied = self.detections.must_stop(now_ns);
        (fault, sensors_fresh, zone_occupied)
    }

    /// The law: the command before limits.
    #[inline(never)]
    fn run_law(law: &mut L, raw: &mut [f64; MAX_CHANNELS], cx: &Cycle<'_, L::Sensors>) {
        law.control(cx, &mut raw[..L::CHANNELS]);
    }

    /// The plant's look at the limited command (the SRMS arm's tracking measures).
    #[inline(never)]
    fn note_limited(law: &mut L, cx: &Cycle<'_, L::Sensors>, cmd: &[f64; MAX_CHANNELS]) {
        law.limited(cx, &cmd[..L::CHANNELS]);
    }

    /// The lifecycle's step on what the cycle `seen`, and the plant's reactions to it.
    #[inline(never)]
    fn step_lifecycle(
        life: &mut Supervisor,
        law: &mut L,
        cx: &Cycle<'_, L::Sensors>,
        seen: &Seen<'_>,
        timing: &Timing,
        rec: &mut Record,
    ) {
        let step = life.step(cx.now_ns(), seen, timing);
        if let Some(cause) = step.stop_cause {
            rec.stop_cause = cause as u8;
            law.on_stopped(cx);
        }
        if step.armed() {
            law.on_armed(cx);
        }
    }

    /// Publish: the limited command `cmd`, shaped by the plant, when the state drives the
    /// plant; the safe command when it only publishes. Returns what drove the plant (0 where
    /// it was not driven).
    #[inline(never)]
    fn publish(
        life: &Supervisor,
        law: &mut L,
        commands: &mut C,
        cx: &Cycle<'_, L::Sensors>,
        cmd: &mut [f64; MAX_CHANNELS],
        rec: &mut Record,
    ) -> [f64; MAX_CHANNELS]
    where
        C: Sink<ActuatorCommand>,
    {
        let publish = life.state().publishes();
        let mut commanded = [0.0; MAX_CHANNELS];
        if publish == Publish::Drive {
            law.drive(cx, &mut cmd[..L::CHANNELS]);
            commanded = *cmd;
        }
        if publish != Publish::Nothing {
            let command = Self::command(
                cx.tick,
                cx.sample.header(),
                life.epoch(),
                publish,
                commanded,
            );
            if let Ok(h) = commands.send(command) {
                rec.cmd_seq = h.seq;
                rec.cmd_stamp_ns = h.stamp_ns;
            }
        }
        commanded
    }

    /// Record: the cycle's common fields, the sensor gaps so far and the plant's signals.
    #[inline(never)]
    fn record(
        life: &Supervisor,
        law: &L,
        sensor_gaps: u64,
        cx: &Cycle<'_, L::Sensors>,
        commanded: &[f64; MAX_CHANNELS],
        rec: &mut Record,
    ) {
        let header = cx.sample.header();
        rec.state = life.state() as u8;
        rec.fault = cx.fault as u8;
        rec.mode = law.mode();
        rec.sensor_fresh = cx.fresh;
        rec.sensor_seq = header.seq;
        rec.sensor_stamp_ns = header.stamp_ns;
        rec.sensor_gaps = sensor_gaps;
        rec.note_report(cx.report);
        rec.arm_epoch = life.epoch();
        law.record(cx, &commanded[..L::CHANNELS], rec);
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
        let (mut fault, sensors_fresh, zone_occupied) = self.check_inputs(now, fresh, fault);
        let Self {
            law,
            params,
            sensors,
            commands,
            reports,
            life,
            stop_requested,
            raw,
            ..
        } = self;

        // Control (in every state, so the trace shows what the law wants), then the limit.
        let mut cx = Cycle {
            tick,
            sample: &sensors.last,
            prev_stamp_ns,
            fresh,
            fault,
            zone_occupied,
            state: life.state(),
            report: &reports.last,
        };
        Self::run_law(law, raw, &cx);
        let mut cmd = Self::limit(raw, params.command_limit, &mut fault);
        cx.fault = fault;
        Self::note_limited(law, &cx, &cmd);
        let seen = Seen {
            sensors_fresh,
            report: cx.report,
            report_rx_ns: reports.rx_ns,
            actuator_timeout_ns: params.actuator_timeout_ns,
            fault: fault != Fault::None,
            stop_requested: *stop_requested,
        };
        Self::step_lifecycle(life, law, &cx, &seen, &params.timing, rec);
        let commanded = Self::publish(life, law, commands, &cx, &mut cmd, rec);
        Self::record(life, law, sensors.gaps, &cx, &commanded, rec);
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
