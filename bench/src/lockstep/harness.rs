//! The lockstep harness every plant shares: a task, its simulated side (plant and drives, as
//! [`CycleHooks`]), a virtual ticker, the telemetry ring, the reload channel, and the CLI's run
//! of a whole trace through a writer thread.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use crate::error::BenchError;
use rtcd::ring::{ring, Consumer, Producer};
use rtcd::rt::ticker::VirtualTicker;
use rtcd::scheduler::{self, CycleHooks, Health};
use rtcd::tasks::Task;
use rtcd::telemetry::writer::{TraceWriter, WriterResult};
use rtcd::telemetry::Record;

/// A task and its simulated hardware in one thread, cycle by cycle on a virtual clock.
pub struct Lockstep<T: Task, H: CycleHooks> {
    pub task: T,
    pub sim: H,
    ticker: VirtualTicker,
    telemetry: Producer<Record>,
    consumer: Option<Consumer<Record>>,
    params_rx: Consumer<T::Params>,
    params_tx: Producer<T::Params>,
    stop: AtomicBool,
    health: Health,
}

impl<T: Task, H: CycleHooks> Lockstep<T, H> {
    /// The task at `period_ns` against `sim`; `ring_records` bounds the telemetry kept between
    /// drains.
    pub fn from_parts(task: T, sim: H, period_ns: u64, ring_records: usize) -> Self {
        let (telemetry, consumer) = ring::<Record>(ring_records);
        let (params_tx, params_rx) = ring::<T::Params>(4);
        Self {
            task,
            sim,
            ticker: VirtualTicker::new(period_ns, 0),
            telemetry,
            consumer: Some(consumer),
            params_rx,
            params_tx,
            stop: AtomicBool::new(false),
            health: Health::default(),
        }
    }

    /// The reading end of the telemetry ring (once).
    pub fn take_telemetry(&mut self) -> Option<Consumer<Record>> {
        self.consumer.take()
    }

    /// Queues new parameters for the next cycle (as a SIGHUP reload would).
    pub fn reload(&mut self, p: T::Params) -> bool {
        self.params_tx.push(p)
    }

    pub fn request_stop(&mut self) {
        self.task.request_stop();
    }

    /// Runs `cycles` cycles, or fewer if the task shuts down. Allocation-free.
    pub fn run(&mut self, cycles: u64) {
        scheduler::run(
            &mut self.task,
            &mut self.ticker,
            &mut self.sim,
            scheduler::Links {
                telemetry: &mut self.telemetry,
                params: &mut self.params_rx,
                stop: &self.stop,
                health: &self.health,
            },
            Some(cycles),
        );
    }

    /// Records pushed and not yet taken by the writer.
    pub fn telemetry_pending(&self) -> usize {
        self.telemetry.pending()
    }

    pub fn health(&self) -> &Health {
        &self.health
    }

    /// Runs `cycles` cycles in slices of `slice` with `writer` draining the ring on a thread of
    /// its own (it runs at its own pace; each slice waits for it to catch up, so the ring's
    /// bound holds). Returns the writer's result and the wall time, or a one-line error.
    pub fn run_traced(
        &mut self,
        cycles: u64,
        slice: u64,
        writer: impl FnOnce(Consumer<Record>) -> TraceWriter,
    ) -> Result<(WriterResult, f64), BenchError> {
        let consumer = self.take_telemetry().ok_or(BenchError::TelemetryTaken)?;
        let done = Arc::new(AtomicBool::new(false));
        let thread = {
            let w = writer(consumer);
            let done = done.clone();
            std::thread::spawn(move || w.run(done))
        };
        let t0 = std::time::Instant::now();
        let mut left = cycles;
        while left > 0 {
            let n = left.min(slice);
            self.run(n);
            left -= n;
            while self.telemetry_pending() > 1 << 15 && !thread.is_finished() {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        }
        let wall_s = t0.elapsed().as_secs_f64();
        done.store(true, std::sync::atomic::Ordering::Release);
        match thread.join() {
            Ok(r) => r.map(|r| (r, wall_s)).map_err(BenchError::Trace),
            Err(_) => Err(BenchError::WriterPanicked),
        }
    }
}

/// Everything in the ring now (the backends' tests).
#[cfg(test)]
pub(crate) fn drain(c: &mut Consumer<Record>) -> Vec<Record> {
    std::iter::from_fn(|| c.pop()).collect()
}
