//! The trace writer: a non-RT thread that drains the ring into `trace-<plant>.csv` and the
//! summary, and logs each new fault once.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::record::{Record, SIGNALS};
use super::summary::{PlantSummary, SummaryBuilder};
use crate::ring::Consumer;

/// How often the trace is handed to the kernel (a `write(2)` of ~25 kB at 1 kHz).
pub const FLUSH_EVERY: Duration = Duration::from_millis(100);

/// What the writer returns when it ends.
#[derive(Debug, Clone)]
pub struct WriterResult {
    pub summary: PlantSummary,
    pub trace_path: Option<PathBuf>,
    pub records_written: u64,
    /// Records the ring had to drop because the writer fell behind.
    pub records_dropped: u64,
}

/// Columns of the trace, in order.
pub fn header(signal_names: &[&str; SIGNALS]) -> String {
    let mut h = String::from(
        "cycle,deadline_ns,wake_ns,end_ns,skipped,state,fault,mode,sensor_fresh,sensor_seq,\
sensor_stamp_ns,sensor_gaps,cmd_seq,cmd_stamp_ns,report_stamp_ns,report_cmd_stamp_ns,\
report_sensor_stamp_ns,report_state,report_commands_received,report_command_gaps,arm_epoch,\
stop_cause",
    );
    for n in signal_names {
        h.push(',');
        h.push_str(n);
    }
    h
}

pub fn write_row(out: &mut impl Write, r: &Record) -> std::io::Result<()> {
    write!(
        out,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        r.cycle,
        r.deadline_ns,
        r.wake_ns,
        r.end_ns,
        r.skipped,
        r.state,
        r.fault,
        r.mode,
        r.sensor_fresh as u8,
        r.sensor_seq,
        r.sensor_stamp_ns,
        r.sensor_gaps,
        r.cmd_seq,
        r.cmd_stamp_ns,
        r.report_stamp_ns,
        r.report_cmd_stamp_ns,
        r.report_sensor_stamp_ns,
        r.report_state,
        r.report_commands_received,
        r.report_command_gaps,
        r.arm_epoch,
        r.stop_cause
    )?;
    for v in r.signals {
        write!(out, ",{v:e}")?;
    }
    writeln!(out)
}

/// Runs the writer until `done` is set and the ring is empty.
pub struct TraceWriter {
    pub consumer: Consumer<Record>,
    pub builder: SummaryBuilder,
    pub trace_path: Option<PathBuf>,
    pub signal_names: [&'static str; SIGNALS],
}

impl TraceWriter {
    /// The writer of the conveyor task's trace (`trace_dir/trace-conveyor.csv` when a folder is
    /// given), as the daemon and the lockstep run both use it.
    pub fn conveyor(
        consumer: Consumer<Record>,
        cfg: &crate::config::Config,
        trace_dir: Option<&Path>,
    ) -> Self {
        let plant = rtcd_hal::services::Plant::Conveyor.as_str();
        Self {
            consumer,
            builder: SummaryBuilder::new(
                plant,
                cfg.conveyor.task.period_ns(),
                cfg.conveyor.control.settle_band_m,
            ),
            trace_path: trace_dir.map(|d| trace_path(d, plant)),
            signal_names: crate::tasks::conveyor::SIGNAL_NAMES,
        }
    }

    /// The writer of the SRMS task's trace (`trace_dir/trace-srms.csv`).
    pub fn srms(
        consumer: Consumer<Record>,
        cfg: &crate::config::Config,
        trace_dir: Option<&Path>,
    ) -> Self {
        let plant = rtcd_hal::services::Plant::Srms.as_str();
        Self {
            consumer,
            builder: SummaryBuilder::new(plant, cfg.srms.task.period_ns(), 0.0),
            trace_path: trace_dir.map(|d| trace_path(d, plant)),
            signal_names: crate::tasks::srms::SIGNAL_NAMES,
        }
    }

    pub fn run(mut self, done: Arc<AtomicBool>) -> Result<WriterResult, String> {
        let mut out = match &self.trace_path {
            Some(p) => {
                let f = File::create(p)
                    .map_err(|e| format!("{}: cannot create trace: {e}", p.display()))?;
                let mut w = BufWriter::with_capacity(1 << 20, f);
                writeln!(w, "{}", header(&self.signal_names))
                    .map_err(|e| format!("{}: {e}", p.display()))?;
                Some(w)
            }
            None => None,
        };
        let mut written = 0u64;
        let mut flushed_at = std::time::Instant::now();
        loop {
            let finishing = done.load(Ordering::Acquire);
            let mut any = false;
            while let Some(r) = self.consumer.pop() {
                any = true;
                self.builder.add(&r);
                if let Some(f) = self.builder.take_new_fault() {
                    tracing::warn!(
                        "{}: fault: {} (cycle {}), plant in SafeStop",
                        self.builder.plant(),
                        f.as_str(),
                        r.cycle
                    );
                }
                if let Some(w) = out.as_mut() {
                    write_row(w, &r).map_err(|e| format!("trace write failed: {e}"))?;
                }
                written += 1;
            }
            if finishing && !any {
                break;
            }
            // Into the kernel's page cache at least every FLUSH_EVERY: a daemon killed with
            // SIGKILL loses at most that much of its trace, plus what the ring held.
            if let Some(w) = out.as_mut().filter(|_| flushed_at.elapsed() >= FLUSH_EVERY) {
                w.flush().map_err(|e| format!("trace flush failed: {e}"))?;
                flushed_at = std::time::Instant::now();
            }
            if !any {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        if let Some(mut w) = out {
            w.flush().map_err(|e| format!("trace flush failed: {e}"))?;
        }
        Ok(WriterResult {
            records_dropped: self.consumer.dropped(),
            summary: self.builder.finish(),
            trace_path: self.trace_path,
            records_written: written,
        })
    }
}

/// `dir/trace-<plant>.csv`.
pub fn trace_path(dir: &Path, plant: &str) -> PathBuf {
    dir.join(format!("trace-{plant}.csv"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ring::ring;

    #[test]
    fn every_record_becomes_one_row_with_the_header_columns() {
        let names = ["a", "b", "c", "d", "e", "f", "g", "h"];
        let dir = std::env::temp_dir().join(format!("rtcd-writer-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = trace_path(&dir, "conveyor");
        let (mut p, c) = ring::<Record>(8);
        for i in 1..=5 {
            assert!(p.push(Record {
                cycle: i,
                ..Default::default()
            }));
        }
        let done = Arc::new(AtomicBool::new(true));
        let w = TraceWriter {
            consumer: c,
            builder: SummaryBuilder::new("conveyor", 1_000_000, 5e-4),
            trace_path: Some(path.clone()),
            signal_names: names,
        };
        let res = w.run(done).unwrap();
        assert_eq!(res.records_written, 5);
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(lines.len(), 6);
        let cols = lines[0].split(',').count();
        assert!(lines.iter().all(|l| l.split(',').count() == cols));
        assert!(lines[5].starts_with("5,"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
