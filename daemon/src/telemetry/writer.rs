//! The trace writer: a non-RT thread that drains the ring into `trace-<plant>.csv` and the
//! summary, and logs each new fault once.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::record::{Record, SIGNALS};
use super::summary::{PlantSummary, SummaryBuilder};
use super::trace_file::{part_path, TraceFile, TraceLimits};
use super::TraceError;
use crate::lifecycle::{State, StopCause};
use crate::ring::Consumer;
use crate::safety::Fault;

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
pub fn header(signal_names: &[&str]) -> String {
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

/// One row: the fixed columns and the first `n_signals` signals.
pub fn write_row(out: &mut impl Write, r: &Record, n_signals: usize) -> std::io::Result<()> {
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
    for v in &r.signals[..n_signals.min(SIGNALS)] {
        write!(out, ",{v:e}")?;
    }
    writeln!(out)
}

/// The budgets a SafeStop's cause is measured against, for its log line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StopBudgets {
    /// Sensors are stale when the newest sample is older than this, ns.
    pub stale_after_ns: u64,
    /// An actuator is missing when its newest report is older than this, ns.
    pub actuator_timeout_ns: u64,
    /// The drive latches when no fresh command came within this, ns.
    pub drive_freshness_ns: u64,
}

fn ms(ns: u64) -> String {
    let v = ns as f64 * 1e-6;
    if v < 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.0}")
    }
}

/// Why the plant left Active, with the figures that show it, from the record of the cycle
/// that moved it to SafeStop.
pub fn stop_reason(r: &Record, b: &StopBudgets) -> String {
    match StopCause::from_u8(r.stop_cause) {
        StopCause::StaleSensors if r.sensor_stamp_ns == 0 => format!(
            "stale sensors (no sample yet, limit {} ms)",
            ms(b.stale_after_ns)
        ),
        StopCause::StaleSensors => format!(
            "stale sensors (newest sample {} ms old, limit {} ms)",
            ms(r.wake_ns.saturating_sub(r.sensor_stamp_ns)),
            ms(b.stale_after_ns)
        ),
        StopCause::ActuatorMissing if r.report_stamp_ns == 0 => {
            "actuator missing (no report yet)".into()
        }
        StopCause::ActuatorMissing => format!(
            "actuator missing (newest report {} ms old, limit {} ms, or its process ended)",
            ms(r.wake_ns.saturating_sub(r.report_stamp_ns)),
            ms(b.actuator_timeout_ns)
        ),
        StopCause::ActuatorLatched => format!(
            "actuator latched its safe output (no fresh command reached it within {} ms)",
            ms(b.drive_freshness_ns)
        ),
        StopCause::Fault => format!("fault: {}", Fault::from_u8(r.fault).as_str()),
        StopCause::StopRequested => "stop requested".into(),
        StopCause::None => "unknown cause".into(),
    }
}

/// The log line of a change of state seen in `r` (the state before was `from`), and whether it
/// is a warning: leaving Active for SafeStop is, with its cause; the other changes are news.
pub fn transition_line(
    plant: &str,
    from: u8,
    r: &Record,
    b: &StopBudgets,
) -> Option<(bool, String)> {
    if r.state == from {
        return None;
    }
    let name = |v: u8| State::from_u8(v).map_or("?", State::as_str);
    let (from_s, to_s) = (name(from), name(r.state));
    if r.stop_cause != 0 {
        let warn = StopCause::from_u8(r.stop_cause) != StopCause::StopRequested;
        return Some((
            warn,
            format!("{plant}: {from_s} -> {to_s}: {}", stop_reason(r, b)),
        ));
    }
    if r.state == State::Active as u8 && from == State::SafeStop as u8 {
        return Some((
            false,
            format!(
                "{plant}: {from_s} -> {to_s}: re-armed (arming epoch {})",
                r.arm_epoch
            ),
        ));
    }
    Some((false, format!("{plant}: {from_s} -> {to_s}")))
}

/// Runs the writer until `done` is set and the ring is empty.
pub struct TraceWriter {
    pub consumer: Consumer<Record>,
    pub builder: SummaryBuilder,
    /// The folder of the trace's parts (none: figures only).
    pub trace_dir: Option<PathBuf>,
    pub limits: TraceLimits,
    /// What a SafeStop's log line measures its cause against.
    pub budgets: StopBudgets,
    /// The plant's signals, in record order (at most [`SIGNALS`]).
    pub signal_names: &'static [&'static str],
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
        let c = &cfg.conveyor;
        Self {
            consumer,
            builder: SummaryBuilder::new(
                plant,
                cfg.conveyor.task.period_ns(),
                cfg.conveyor.control.settle_band_m,
            ),
            trace_dir: trace_dir.map(Path::to_path_buf),
            limits: trace_limits(cfg),
            budgets: StopBudgets {
                stale_after_ns: c.task.period_ns() * c.task.stale_after_periods as u64,
                actuator_timeout_ns: c.task.actuator_timeout_ms as u64 * 1_000_000,
                drive_freshness_ns: c.task.period_ns() * c.actuator.freshness_periods as u64,
            },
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
        let c = &cfg.srms;
        Self {
            consumer,
            builder: SummaryBuilder::new(plant, cfg.srms.task.period_ns(), 0.0),
            trace_dir: trace_dir.map(Path::to_path_buf),
            limits: trace_limits(cfg),
            budgets: StopBudgets {
                stale_after_ns: c.task.period_ns() * c.task.stale_after_periods as u64,
                actuator_timeout_ns: c.task.actuator_timeout_ms as u64 * 1_000_000,
                drive_freshness_ns: c.task.period_ns() * c.actuator.freshness_periods as u64,
            },
            signal_names: crate::tasks::srms::SIGNAL_NAMES,
        }
    }

    pub fn run(mut self, done: Arc<AtomicBool>) -> Result<WriterResult, TraceError> {
        let plant = self.builder.plant().to_string();
        let mut out = match &self.trace_dir {
            Some(d) => Some(TraceFile::create(
                d,
                &plant,
                header(self.signal_names),
                self.limits,
            )?),
            None => None,
        };
        let mut written = 0u64;
        let mut flushed_at = std::time::Instant::now();
        let mut last_state = State::Init as u8;
        loop {
            let finishing = done.load(Ordering::Acquire);
            let mut any = false;
            while let Some(r) = self.consumer.pop() {
                any = true;
                self.builder.add(&r);
                if let Some((warn, line)) =
                    transition_line(self.builder.plant(), last_state, &r, &self.budgets)
                {
                    log_transition(&plant, &r, warn, &line);
                }
                last_state = r.state;
                if let Some(f) = self.builder.take_new_fault() {
                    tracing::warn!(
                        plant,
                        cycle = r.cycle,
                        fault = f.as_str(),
                        "{}: fault: {} (cycle {}), plant in SafeStop",
                        self.builder.plant(),
                        f.as_str(),
                        r.cycle
                    );
                }
                if let Some(t) = out.as_mut() {
                    if let Err(e) = write_row(t.writer(), &r, self.signal_names.len()) {
                        return Err(TraceError::new(&t.current_path(), "trace write failed", e));
                    }
                }
                written += 1;
            }
            if finishing && !any {
                break;
            }
            // Into the kernel's page cache at least every FLUSH_EVERY: a daemon killed with
            // SIGKILL loses at most that much of its trace, plus what the ring held.
            if let Some(t) = out.as_mut().filter(|_| flushed_at.elapsed() >= FLUSH_EVERY) {
                if let Some(r) = t.flush()? {
                    log_rotation(&plant, &r);
                }
                flushed_at = std::time::Instant::now();
            }
            if !any {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        let trace_path = match out.as_mut() {
            Some(t) => {
                t.flush()?;
                Some(t.first_path())
            }
            None => None,
        };
        Ok(WriterResult {
            records_dropped: self.consumer.dropped(),
            summary: self.builder.finish(),
            trace_path,
            records_written: written,
        })
    }
}

/// `dir/trace-<plant>.csv`, the trace's first part.
pub fn trace_path(dir: &Path, plant: &str) -> PathBuf {
    part_path(dir, plant, 0)
}

/// Each plant's trace may hold an equal share of `telemetry.keep_mib`.
fn trace_limits(cfg: &crate::config::Config) -> TraceLimits {
    let t = &cfg.telemetry;
    let plants = 1 + u64::from(cfg.srms.enabled);
    TraceLimits {
        rotate_bytes: t.rotate_mib * MIB,
        keep_bytes: t.keep_mib * MIB / plants,
    }
}

const MIB: u64 = 1 << 20;

/// A change of state as a log line with the journal fields PLANT, STATE, CAUSE and CYCLE.
fn log_transition(plant: &str, r: &Record, warn: bool, line: &str) {
    let state = State::from_u8(r.state).map_or("?", State::as_str);
    let cause = match StopCause::from_u8(r.stop_cause) {
        StopCause::None => "",
        c => c.as_str(),
    };
    if warn {
        tracing::warn!(plant, state, cause, cycle = r.cycle, "{line}");
    } else {
        tracing::info!(plant, state, cause, cycle = r.cycle, "{line}");
    }
}

fn log_rotation(plant: &str, r: &super::trace_file::Rotated) {
    tracing::info!(
        plant,
        "{plant}: trace continues in {}",
        r.new_part.display()
    );
    for p in &r.removed {
        tracing::warn!(
            plant,
            "{plant}: trace over its share of telemetry.keep_mib: removed its oldest part {}",
            p.display()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ring::ring;

    #[test]
    fn every_record_becomes_one_row_with_the_header_columns() {
        const NAMES: &[&str] = &["a", "b", "c"];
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
            trace_dir: Some(dir.clone()),
            limits: TraceLimits::UNBOUNDED,
            budgets: StopBudgets::default(),
            signal_names: NAMES,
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

    #[test]
    fn each_safestop_names_its_cause_with_its_figures() {
        let b = StopBudgets {
            stale_after_ns: 5_000_000,
            actuator_timeout_ns: 100_000_000,
            drive_freshness_ns: 3_000_000,
        };
        let active = State::Active as u8;
        let mut r = Record {
            state: State::SafeStop as u8,
            stop_cause: StopCause::StaleSensors as u8,
            wake_ns: 1_000_000_000,
            sensor_stamp_ns: 1_000_000_000 - 92_000_000,
            report_stamp_ns: 1_000_000_000 - 150_000_000,
            ..Default::default()
        };
        let (warn, line) = transition_line("srms", active, &r, &b).unwrap();
        assert!(warn);
        assert_eq!(
            line,
            "srms: Active -> SafeStop: stale sensors (newest sample 92 ms old, limit 5.0 ms)"
        );
        r.stop_cause = StopCause::ActuatorMissing as u8;
        assert!(stop_reason(&r, &b).contains("newest report 150 ms old, limit 100 ms"));
        r.stop_cause = StopCause::ActuatorLatched as u8;
        assert!(stop_reason(&r, &b).contains("within 3.0 ms"));
        r.stop_cause = StopCause::Fault as u8;
        r.fault = Fault::SensorJump as u8;
        assert_eq!(
            stop_reason(&r, &b),
            format!("fault: {}", Fault::SensorJump.as_str())
        );
        // A requested stop is news, not a warning.
        r.stop_cause = StopCause::StopRequested as u8;
        let (warn, line) = transition_line("conveyor", active, &r, &b).unwrap();
        assert!(!warn && line.ends_with("stop requested"), "{line}");
        // No change, no line; a re-arm says its epoch.
        assert_eq!(transition_line("srms", State::SafeStop as u8, &r, &b), None);
        let back = Record {
            state: active,
            arm_epoch: 4,
            ..Default::default()
        };
        let (warn, line) = transition_line("srms", State::SafeStop as u8, &back, &b).unwrap();
        assert!(!warn);
        assert!(line.contains("re-armed (arming epoch 4)"), "{line}");
    }
}
