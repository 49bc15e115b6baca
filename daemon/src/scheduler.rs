//! Runs one periodic task ([`Task`]) on its ticker, with its stop flag, reloads, telemetry and
//! health.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};

use crate::lifecycle::{State, StopCause};
use crate::ring::{Consumer, Producer};
use crate::rt::ticker::{Tick, Ticker};
use crate::telemetry::Record;

/// A periodic task: one time-critical method, [`Task::cycle`], and no-op defaults for the rest.
pub trait Task {
    /// Parameters that can change while running (SIGHUP): plain values, copied in.
    type Params: Copy + Send + 'static;

    /// One cycle. Must not allocate, lock, log or block outside the ports' calls.
    fn cycle(&mut self, tick: &Tick, rec: &mut Record);

    /// The lifecycle state after the last cycle.
    fn state(&self) -> State;

    /// A stop was requested (SIGTERM, SIGINT): go to SafeStop, then Shutdown.
    fn request_stop(&mut self) {}

    /// New parameters from a reload, applied at the start of the next cycle.
    fn set_params(&mut self, _p: Self::Params) {}

    /// When the plant's actuator process was last seen dead (0: never): its reports stamped
    /// before then are a dead process's, and the plant stops without waiting for the timeout.
    fn note_actuator_gone(&mut self, _gone_ns: u64) {}
}

/// What the supervisor (systemd watchdog, STATUS) reads of a running task. Atomics only.
#[derive(Debug, Default)]
pub struct Health {
    pub cycles: AtomicU64,
    pub overruns: AtomicU64,
    pub state: AtomicU8,
    /// The plant's own mode after the last cycle (conveyor: waiting, tracking, ...).
    pub mode: AtomicU8,
    pub last_wake_ns: AtomicU64,
    /// When the peer watcher ([`crate::peers`]) last found this plant's actuator process dead
    /// (CLOCK_MONOTONIC ns; 0: never).
    pub actuator_gone_ns: AtomicU64,
    /// Times the plant left Active for SafeStop on its own (a requested stop not counted), and
    /// the [`crate::lifecycle::StopCause`] of the last one.
    pub safe_stops: AtomicU64,
    pub last_stop_cause: AtomicU8,
    /// The [`crate::safety::Fault`] of the last SafeStop whose cause was a fault.
    pub last_fault: AtomicU8,
    /// Commands published (the sequence number of the newest), and the ones the actuator
    /// says it received.
    pub commands_sent: AtomicU64,
    pub commands_received: AtomicU64,
}

impl Health {
    pub fn state(&self) -> State {
        State::from_u8(self.state.load(Ordering::Relaxed)).unwrap_or(State::Init)
    }

    /// Takes a cycle's stop cause and command counts.
    fn note_record(&self, rec: &Record) {
        if rec.stop_cause != 0 && rec.stop_cause != StopCause::StopRequested as u8 {
            self.safe_stops.fetch_add(1, Ordering::Relaxed);
            self.last_stop_cause
                .store(rec.stop_cause, Ordering::Relaxed);
            self.last_fault.store(rec.fault, Ordering::Relaxed);
        }
        if rec.cmd_seq != 0 {
            self.commands_sent.store(rec.cmd_seq, Ordering::Relaxed);
        }
        self.commands_received
            .store(rec.report_commands_received, Ordering::Relaxed);
    }
}

/// Hooks around each cycle: the in-process backend steps the plant and the actuator here.
pub trait CycleHooks {
    fn before(&mut self, _now_ns: u64) {}
    fn after(&mut self, _now_ns: u64) {}
}

/// No hooks: the real-time IPC backend.
pub struct NoHooks;
impl CycleHooks for NoHooks {}

/// What connects a running task to the rest of the daemon.
pub struct Links<'a, P: Copy + Send> {
    /// Per-cycle records to the trace writer.
    pub telemetry: &'a mut Producer<Record>,
    /// Reloaded parameters from the supervisor.
    pub params: &'a mut Consumer<P>,
    /// Set by the supervisor on SIGTERM/SIGINT.
    pub stop: &'a AtomicBool,
    pub health: &'a Health,
}

/// Runs `task` until it reaches Shutdown (or `max_cycles`). The loop allocates nothing.
pub fn run<T: Task, K: Ticker, H: CycleHooks>(
    task: &mut T,
    ticker: &mut K,
    hooks: &mut H,
    links: Links<'_, T::Params>,
    max_cycles: Option<u64>,
) {
    let Links {
        telemetry,
        params,
        stop,
        health,
    } = links;
    let mut n = 0u64;
    loop {
        let tick = ticker.wait();
        if stop.load(Ordering::Relaxed) {
            task.request_stop();
        }
        while let Some(p) = params.pop() {
            task.set_params(p);
        }
        task.note_actuator_gone(health.actuator_gone_ns.load(Ordering::Relaxed));
        hooks.before(tick.wake_ns);
        let mut rec = Record {
            cycle: tick.cycle,
            deadline_ns: tick.deadline_ns,
            wake_ns: tick.wake_ns,
            skipped: tick.skipped,
            ..Default::default()
        };
        task.cycle(&tick, &mut rec);
        hooks.after(tick.wake_ns);
        rec.end_ns = ticker.now_ns();
        health.mode.store(rec.mode, Ordering::Relaxed);
        telemetry.push(rec);
        health.cycles.fetch_add(1, Ordering::Relaxed);
        health.overruns.store(ticker.overruns(), Ordering::Relaxed);
        health.state.store(task.state() as u8, Ordering::Relaxed);
        health.last_wake_ns.store(tick.wake_ns, Ordering::Relaxed);
        health.note_record(&rec);
        n += 1;
        if task.state() == State::Shutdown || max_cycles.is_some_and(|m| n >= m) {
            return;
        }
    }
}
