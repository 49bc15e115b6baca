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
    /// The cycle's command after the limit (and the plant's shaping when it drives); the
    /// channels beyond the plant's stay 0.
    cmd: [f64; MAX_CHANNELS],
}

/// What a command carries on the channels that do not drive.
const NOT_DRIVEN: [f64; MAX_CHANNELS] = [0.0; MAX_CHANNELS];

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
            cmd: [0.0; MAX_CHANNELS],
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

    /// Clamps the law's command `raw` to `command_limit` into `cmd`. A non-finite channel is a
    /// fault: then no channel is commanded, and the law's held command is dropped. (Safety: a
    /// phase of its own.)
    #[cfg_attr(feature = "phase-split", inline(never))]
    fn limit(
        raw: &mut [f64; MAX_CHANNELS],
        cmd: &mut [f64; MAX_CHANNELS],
        command_limit: f64,
        fault: &mut Fault,
    ) {
        for (out, raw) in cmd[..L::CHANNELS].iter_mut().zip(raw.iter()) {
            match limit_command(*raw, command_limit) {
                Ok(v) => *out = v,
                Err(f) => {
                    *out = 0.0;
                    *fault = f;
                }
            }
        }
        if *fault == Fault::NonFiniteCommand {
            cmd[..L::CHANNELS].fill(0.0);
            raw[..L::CHANNELS].fill(0.0);
        }
    }

    /// The command the state calls for: `values` to drive the plant, or the safe values;
    /// tagged with the arming epoch, the sample it answers and the cycle's timing.
    fn command(
        tick: &Tick,
        sample: &Header,
        arm_epoch: u32,
        publish: Publish,
        values: &[f64; MAX_CHANNELS],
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
            values: *values,
            ..Default::default()
        }
    }
}

/// The cycle's phases, each its own function. Built with the `phase-split` feature they are
/// never inlined, so that a profiler counts them apart (`rtcd-bench cycle-cost`); without it
/// (the daemon as shipped) the compiler inlines them into the cycle, and optimises across them:
/// the boundaries cost a third of the conveyor's cycle. From the law on they take the
/// runner's parts they use, so that the cycle's [`Cycle`] can borrow the sample and the report
/// where the ports keep them instead of a copy of each.
impl<L: PlantLaw, S, C, R, D> Runner<L, S, C, R, D> {
    /// Read: the newest sensor sample and actuator report. Whether a new sample arrived, and
    /// the port's fault.
    #[cfg_attr(feature = "phase-split", inline(never))]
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
    #[cfg_attr(feature = "phase-split", inline(never))]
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
    #[cfg_attr(feature = "phase-split", inline(never))]
    fn run_law(law: &mut L, raw: &mut [f64; MAX_CHANNELS], cx: &Cycle<'_, L::Sensors>) {
        law.control(cx, &mut raw[..L::CHANNELS]);
    }

    /// The plant's look at the limited command (the SRMS arm's tracking measures).
    #[cfg_attr(feature = "phase-split", inline(never))]
    fn note_limited(law: &mut L, cx: &Cycle<'_, L::Sensors>, cmd: &[f64; MAX_CHANNELS]) {
        law.limited(cx, &cmd[..L::CHANNELS]);
    }

    /// The lifecycle's step on what the cycle `seen`, and the plant's reactions to it.
    #[cfg_attr(feature = "phase-split", inline(never))]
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
    /// plant; the safe command when it only publishes. Returns what drove the plant: `cmd`, or
    /// zeros where it was not driven.
    #[cfg_attr(feature = "phase-split", inline(never))]
    fn publish<'c>(
        life: &Supervisor,
        law: &mut L,
        commands: &mut C,
        cx: &Cycle<'_, L::Sensors>,
        cmd: &'c mut [f64; MAX_CHANNELS],
        rec: &mut Record,
    ) -> &'c [f64; MAX_CHANNELS]
    where
        C: Sink<ActuatorCommand>,
    {
        let publish = life.state().publishes();
        let commanded: &[f64; MAX_CHANNELS] = if publish == Publish::Drive {
            law.drive(cx, &mut cmd[..L::CHANNELS]);
            cmd
        } else {
            &NOT_DRIVEN
        };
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
    #[cfg_attr(feature = "phase-split", inline(never))]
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

    /// Never inlined into the scheduler's loop, so that a profiler counts the whole cycle as
    /// one function in every build (one call a cycle).
    #[inline(never)]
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
            cmd,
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
        Self::limit(raw, cmd, params.command_limit, &mut fault);
        cx.fault = fault;
        Self::note_limited(law, &cx, cmd);
        let seen = Seen {
            sensors_fresh,
            report: cx.report,
            report_rx_ns: reports.rx_ns,
            actuator_timeout_ns: params.actuator_timeout_ns,
            fault: fault != Fault::None,
            stop_requested: *stop_requested,
        };
        Self::step_lifecycle(life, law, &cx, &seen, &params.timing, rec);
        let commanded = Self::publish(life, law, commands, &cx, cmd, rec);
        Self::record(life, law, sensors.gaps, &cx, commanded, rec);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ProtectiveZone;
    use rtcd_hal::device::Absent;
    use rtcd_hal::inproc::{mailbox, MailReceiver, MailSender, VirtualClock};
    use rtcd_hal::wire::{actuator_state, ConveyorSensors};
    use std::cell::Cell;
    use std::rc::Rc;

    const MS: u64 = 1_000_000;

    /// A two-channel law that commands what the test sets.
    struct Fixed {
        out: [f64; 2],
    }

    impl PlantLaw for Fixed {
        type Sensors = ConveyorSensors;
        type Params = ();
        const CHANNELS: usize = 2;

        fn runner_params(&self) -> RunnerParams {
            RunnerParams {
                stale_after_ns: 5 * MS,
                actuator_timeout_ns: 5 * MS,
                timing: Timing {
                    rearm_after_ns: 2 * MS,
                    safe_stop_ns: 3 * MS,
                },
                zone: ProtectiveZone {
                    enabled: false,
                    ..Default::default()
                },
                command_limit: 2.0,
            }
        }

        fn control(&mut self, _cx: &Cycle<'_, ConveyorSensors>, raw: &mut [f64]) {
            raw.copy_from_slice(&self.out);
        }
    }

    type FixedRunner = Runner<
        Fixed,
        MailReceiver<ConveyorSensors>,
        MailSender<ActuatorCommand>,
        MailReceiver<ActuatorReport>,
        Absent,
    >;

    struct Rig {
        clock: VirtualClock,
        runner: FixedRunner,
        sensors: MailSender<ConveyorSensors>,
        commands: MailReceiver<ActuatorCommand>,
        reports: MailSender<ActuatorReport>,
        cycle: u64,
    }

    impl Rig {
        fn new() -> Self {
            let clock: VirtualClock = Rc::new(Cell::new(0));
            let (sensors, sensors_rx) = mailbox(&clock);
            let (commands_tx, commands) = mailbox(&clock);
            let (reports, reports_rx) = mailbox(&clock);
            let law = Fixed { out: [0.0; 2] };
            Rig {
                clock,
                runner: Runner::new(law, sensors_rx, commands_tx, reports_rx, Absent),
                sensors,
                commands,
                reports,
                cycle: 0,
            }
        }

        /// One millisecond: a fresh sample and a valid report, then the runner's cycle. The
        /// command it published, if any, and its record.
        fn step(&mut self) -> (Option<ActuatorCommand>, Record) {
            self.cycle += 1;
            self.clock.set(self.cycle * MS);
            self.sensors.send(ConveyorSensors::default()).unwrap();
            let report = ActuatorReport {
                state: actuator_state::DRIVING,
                arm_epoch: self.runner.epoch(),
                n_channels: 2,
                ..Default::default()
            };
            self.reports.send(report).unwrap();
            let tick = Tick {
                cycle: self.cycle,
                deadline_ns: self.cycle * MS,
                wake_ns: self.cycle * MS,
                skipped: 0,
            };
            let mut rec = Record::default();
            self.runner.cycle(&tick, &mut rec);
            (self.commands.read_latest().unwrap().0, rec)
        }

        fn arm(&mut self) {
            for _ in 0..20 {
                self.step();
                if self.runner.state() == State::Active {
                    return;
                }
            }
            panic!("not armed: {:?}", self.runner.state());
        }
    }

    #[test]
    fn commands_are_clamped_to_the_limit_channel_by_channel() {
        let mut rig = Rig::new();
        rig.arm();
        rig.runner.law.out = [5.0, -1.5];
        let (cmd, rec) = rig.step();
        let cmd = cmd.expect("a command every Active cycle");
        assert_eq!(cmd.mode, command_mode::DRIVE);
        assert_eq!(cmd.n_channels, 2);
        assert_eq!(cmd.values[..3], [2.0, -1.5, 0.0]);
        assert_eq!(rec.fault, Fault::None as u8);
    }

    #[test]
    fn a_non_finite_channel_commands_no_channel_and_stops_the_plant() {
        let mut rig = Rig::new();
        rig.arm();
        rig.runner.law.out = [1.0, 1.5];
        let (cmd, _) = rig.step();
        assert_eq!(cmd.unwrap().values[..2], [1.0, 1.5]);
        rig.runner.law.out = [1.0, f64::NAN];
        let (cmd, rec) = rig.step();
        let cmd = cmd.expect("the safe command");
        assert_eq!(rec.fault, Fault::NonFiniteCommand as u8);
        assert_eq!(rig.runner.state(), State::SafeStop);
        assert_eq!(cmd.mode, command_mode::SAFE);
        assert_eq!(cmd.values, [0.0; MAX_CHANNELS], "no channel is commanded");
        assert_eq!(
            rig.runner.raw, [0.0; MAX_CHANNELS],
            "the held command is dropped"
        );
        assert_eq!(rig.runner.cmd, [0.0; MAX_CHANNELS]);
    }
}
