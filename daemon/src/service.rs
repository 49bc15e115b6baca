//! The daemon process: configuration, real-time set-up, the task threads, signals, reloads,
//! systemd, and the run summary.
//!
//! Threads: one real-time thread per plant task (SCHED_FIFO, pinned, pre-faulted, its own
//! iceoryx2 node and ports), one trace writer, and this supervisor, which handles signals
//! (signal-hook flags: SIGTERM/SIGINT stop, SIGHUP reloads), systemd notifications and logging.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use rtcd_hal::device::Sink;
use rtcd_hal::ipc::{
    clean_dead_nodes, live_node_exists, IpcError, IpcNode, IpcPublisher, IpcSubscriber,
};
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{
    ActuatorCommand, ActuatorReport, ConveyorSensors, SonarDetections, SonarFrame, SrmsSensors,
    Stamped,
};
use serde::Serialize;

use crate::config::{Config, ConfigError};
use crate::error::DaemonError;
use crate::lifecycle::State;
use crate::process::EXIT_CONFIG;
use crate::ring::{ring, Consumer, Producer};
use crate::rt::setup::{lock_memory, setup_current_thread, RtReport};
use crate::rt::ticker::RealTicker;
use crate::scheduler::{self, Health, NoHooks, Task};
use crate::status::{self, PlantStatus, Status};
use crate::systemd;
use crate::tasks::conveyor::{ConveyorParams, ConveyorTask};
use crate::tasks::sonar::Locator;
use crate::tasks::srms::SrmsRunFigures;
use crate::tasks::srms::{SrmsTask, SrmsTaskParams};
use crate::telemetry::run_dir::{self, Retention, RunStart};
use crate::telemetry::sonar_trace::{self, SonarRecord};
use crate::telemetry::summary::{
    conveyor_mode, srms_mode, LatencyHistogram, Percentiles, PlantSummary,
};
use crate::telemetry::writer::{TraceWriter, WriterResult};
use crate::telemetry::{Record, TraceError};

/// The role name of the daemon's iceoryx2 node.
pub const ROLE: &str = "daemon";

/// What `summary.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub instance: String,
    /// The run's start (as in run.json): UTC, and ns since the Unix epoch beside
    /// CLOCK_MONOTONIC, so the traces' stamps line up with the journal.
    pub start_utc: String,
    pub start_unix_ns: u64,
    pub start_monotonic_ns: u64,
    pub wall_s: f64,
    pub rt: Vec<(String, Option<String>)>,
    pub plants: Vec<PlantSummary>,
    pub trace_records_written: u64,
    pub trace_records_dropped: u64,
    pub stale_nodes_cleaned: u64,
    pub reloads_applied: u64,
    pub reloads_refused: u64,
    /// From the stop request to the end of the task, ms.
    pub stop_to_exit_ms: Option<f64>,
    pub sonar: Option<SonarSummary>,
    /// The SRMS task's tracking figures (38) (with [srms] enabled).
    pub srms: Option<SrmsRunFigures>,
}

/// The sonar task's figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SonarSummary {
    pub pings_processed: u64,
    /// Frames missing from the sequence (the task fell behind the array).
    pub frame_gaps: u64,
    pub detections: u64,
    pub errors: u64,
    /// Pings the trace ring dropped because its writer fell behind.
    pub trace_pings_dropped: u64,
    /// Beam former time per ping.
    pub processing: Percentiles,
    /// Frame stamp -> detections published.
    pub frame_to_detections: Percentiles,
}

/// Pings the sonar trace ring holds: 10 s at 25 Hz.
const SONAR_TRACE_PINGS: usize = 256;

/// Reads and checks a configuration the whole way: the file's keys and values, and what is
/// derived from them (the H-infinity synthesis). Start-up, SIGHUP and `check-config` all use it.
pub fn load_checked(path: &Path) -> Result<(Config, ConveyorParams, SrmsTaskParams), ConfigError> {
    let cfg = Config::load(path)?;
    let in_file = |error| ConfigError::InFile {
        path: path.to_path_buf(),
        error: Box::new(error),
    };
    let params = ConveyorParams::from_config(&cfg).map_err(in_file)?;
    let srms = SrmsTaskParams::from_config(&cfg).map_err(in_file)?;
    Ok((cfg, params, srms))
}

/// Runs the daemon until SIGTERM/SIGINT. Returns the process exit code.
pub fn run(config_path: &Path) -> i32 {
    let (cfg, params, srms) = match load_checked(config_path) {
        Ok(c) => c,
        Err(e) => {
            crate::cli::fatal("rtcd", &e);
            return EXIT_CONFIG;
        }
    };
    match run_with(cfg, params, srms, config_path) {
        Ok(()) => 0,
        Err(e) => {
            crate::cli::fatal("rtcd", &e);
            e.exit_code()
        }
    }
}

type Failure = DaemonError;

/// The flags the signal handlers set: SIGTERM and SIGINT `stop`, SIGHUP `reload`.
struct Signals {
    stop: Arc<AtomicBool>,
    reload: Arc<AtomicBool>,
}

/// A plant task's thread, its trace writer and what the supervisor watches of it; `F` is what
/// the task's thread returns at its end.
struct PlantRun<P: Copy + Send, F> {
    task: std::thread::JoinHandle<F>,
    writer: std::thread::JoinHandle<Result<WriterResult, TraceError>>,
    writer_done: Arc<AtomicBool>,
    health: Arc<Health>,
    params_tx: Producer<P>,
}

/// What a plant's threads are named, and what its start-up errors call them.
struct PlantThreads {
    task: &'static str,
    writer: &'static str,
    task_what: &'static str,
    writer_what: &'static str,
}

const CONVEYOR_THREADS: PlantThreads = PlantThreads {
    task: "rtcd-conveyor",
    writer: "rtcd-trace",
    task_what: "conveyor task",
    writer_what: "trace writer",
};

const SRMS_THREADS: PlantThreads = PlantThreads {
    task: "rtcd-srms",
    writer: "rtcd-trace-srms",
    task_what: "SRMS task",
    writer_what: "SRMS trace writer",
};

/// The channel on which a task's thread reports its start-up: its real-time set-up, or why it
/// could not start.
type Ready = mpsc::Receiver<Result<RtReport, Failure>>;

impl<P: Copy + Send + 'static, F: Send + 'static> PlantRun<P, F> {
    /// Starts the plant's trace writer (`writer` of the task's telemetry), then the task's
    /// thread (`thread` with the configuration and `params`), which reports on the returned
    /// channel once it runs.
    fn start(
        names: &PlantThreads,
        cfg: &Config,
        params: P,
        writer: impl FnOnce(Consumer<Record>) -> TraceWriter,
        stop: &Arc<AtomicBool>,
        thread: fn(Config, P, TaskLinks<P>) -> F,
    ) -> Result<(Self, Ready), Failure> {
        let (telemetry, consumer) = ring::<Record>(cfg.telemetry.ring_records as usize);
        let (params_tx, params_rx) = ring::<P>(4);
        let health = Arc::new(Health::default());
        let writer_done = Arc::new(AtomicBool::new(false));
        let writer = {
            let w = writer(consumer);
            let done = writer_done.clone();
            std::thread::Builder::new()
                .name(names.writer.into())
                .spawn(move || w.run(done))
                .map_err(|e| {
                    DaemonError::Internal(format!("cannot start the {}: {e}", names.writer_what))
                })?
        };
        let (ready, ready_rx) = mpsc::channel::<Result<RtReport, Failure>>();
        let task = {
            let (cfg, stop, health) = (cfg.clone(), stop.clone(), health.clone());
            std::thread::Builder::new()
                .name(names.task.into())
                .spawn(move || {
                    let links = TaskLinks {
                        ready,
                        telemetry,
                        params_rx,
                        stop,
                        health,
                    };
                    thread(cfg, params, links)
                })
                .map_err(|e| {
                    DaemonError::Internal(format!("cannot start the {}: {e}", names.task_what))
                })?
        };
        let run = Self {
            task,
            writer,
            writer_done,
            health,
            params_tx,
        };
        Ok((run, ready_rx))
    }

    /// A start-up that failed after the task and its writer were started: stops and joins both
    /// (the other tasks follow the same stop flag), and hands the failure on.
    fn abandon(self, stop: &AtomicBool, failure: Failure) -> Failure {
        stop.store(true, Ordering::Relaxed);
        let _ = self.task.join();
        self.writer_done.store(true, Ordering::Release);
        let _ = self.writer.join();
        failure
    }

    /// Waits for the task's end, then for its writer to drain the telemetry.
    fn finish(
        self,
    ) -> (
        std::thread::Result<F>,
        std::thread::Result<Result<WriterResult, TraceError>>,
    ) {
        let end = self.task.join();
        self.writer_done.store(true, Ordering::Release);
        (end, self.writer.join())
    }
}

/// The daemon's tasks, started: the conveyor's, the sonar's and the SRMS's (as configured), and
/// the flag that stops them.
struct Tasks {
    stop: Arc<AtomicBool>,
    conveyor: PlantRun<ConveyorParams, ()>,
    sonar: Option<std::thread::JoinHandle<SonarSummary>>,
    srms: Option<PlantRun<SrmsTaskParams, Option<SrmsRunFigures>>>,
}

impl Tasks {
    /// The actuated plants that run, with their health.
    fn plants(&self) -> impl Iterator<Item = (Plant, &Health)> {
        std::iter::once((Plant::Conveyor, &*self.conveyor.health))
            .chain(self.srms.as_ref().map(|r| (Plant::Srms, &*r.health)))
    }
}

/// What the supervision leaves for the summary.
struct Supervised {
    /// The configuration in force at the end (the last reload applied).
    cfg: Config,
    reloads_applied: u64,
    reloads_refused: u64,
    stop_at: Option<Instant>,
}

/// What the tasks leave at their end.
struct Ended {
    conveyor: WriterResult,
    srms: Option<WriterResult>,
    srms_figures: Option<SrmsRunFigures>,
    sonar: Option<SonarSummary>,
    stop_to_exit_ms: Option<f64>,
}

/// The daemon's run: signals, start-up hygiene, the trace folder, the tasks, their supervision
/// until the conveyor's task ends, the shutdown and the run's summary.
fn run_with(
    cfg: Config,
    params: ConveyorParams,
    srms_params: SrmsTaskParams,
    config_path: &Path,
) -> Result<(), Failure> {
    let started = Instant::now();
    // Signals first, so a SIGTERM during start-up is not lost.
    let signals = install_signal_flags()?;
    let mut rt = RtReport::default();
    if cfg.rt.mlockall {
        lock_memory(&mut rt);
    }
    let cleaned = clean_stale_and_check_instance(&cfg)?;
    if !cfg.conveyor.enabled {
        return Err(DaemonError::Config(ConfigError::Invalid(
            "no plant is enabled (conveyor.enabled = false)".into(),
        )));
    }
    let (trace_dir, run_start) = create_run_dir(&cfg, config_path)?;
    let mut tasks = start_tasks(&cfg, params, srms_params, &trace_dir, &mut rt)?;
    tracing::info!(
        "rtcd instance '{}' running: conveyor at {} Hz{} (config {})",
        cfg.instance,
        cfg.conveyor.task.rate_hz,
        if cfg.srms.enabled {
            format!(", srms at {} Hz", cfg.srms.task.rate_hz)
        } else {
            String::new()
        },
        config_path.display()
    );
    let peers_stop = Arc::new(AtomicBool::new(false));
    let peers = watch_peers(&cfg.instance, &tasks, &peers_stop);
    let mut reporter = Reporter {
        path: status::path(Path::new(&cfg.telemetry.trace_dir), &cfg.instance),
        start: run_start.clone(),
        run_dir: trace_dir.clone(),
        started,
        warned: false,
    };
    let supervised = supervise(&mut tasks, &signals, cfg, config_path, &mut reporter);
    reporter.publish(&tasks, false);
    let ended = shut_down(tasks, &peers_stop, peers, supervised.stop_at)?;
    let summary = RunSummary {
        instance: supervised.cfg.instance.clone(),
        start_utc: run_start.start_utc.clone(),
        start_unix_ns: run_start.start_unix_ns,
        start_monotonic_ns: run_start.start_monotonic_ns,
        wall_s: started.elapsed().as_secs_f64(),
        rt: rt
            .outcomes
            .iter()
            .map(|o| (o.what.clone(), o.failure.clone()))
            .collect(),
        plants: std::iter::once(ended.conveyor.summary)
            .chain(ended.srms.as_ref().map(|w| w.summary.clone()))
            .collect(),
        trace_records_written: ended.conveyor.records_written
            + ended.srms.as_ref().map_or(0, |w| w.records_written),
        trace_records_dropped: ended.conveyor.records_dropped
            + ended.srms.as_ref().map_or(0, |w| w.records_dropped),
        stale_nodes_cleaned: cleaned,
        reloads_applied: supervised.reloads_applied,
        reloads_refused: supervised.reloads_refused,
        stop_to_exit_ms: ended.stop_to_exit_ms,
        sonar: ended.sonar,
        srms: ended.srms_figures,
    };
    let path = write_summary(&summary, &trace_dir)?;
    tracing::info!(
        "stopped: {} cycles, {} overruns, trace {} ({} records, {} dropped), summary {}",
        summary.plants[0].cycles,
        summary.plants[0].overruns,
        ended
            .conveyor
            .trace_path
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default(),
        summary.trace_records_written,
        summary.trace_records_dropped,
        path.display()
    );
    Ok(())
}

/// Installs the handlers of SIGTERM, SIGINT (stop) and SIGHUP (reload).
fn install_signal_flags() -> Result<Signals, Failure> {
    let stop = Arc::new(AtomicBool::new(false));
    let reload = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, stop.clone()).map_err(|e| {
            DaemonError::Internal(format!("cannot install the handler of signal {sig}: {e}"))
        })?;
    }
    signal_hook::flag::register(signal_hook::consts::SIGHUP, reload.clone())
        .map_err(|e| DaemonError::Internal(format!("cannot install the SIGHUP handler: {e}")))?;
    Ok(Signals { stop, reload })
}

/// Start-up hygiene: cleans the iceoryx2 resources of killed processes, and refuses to start
/// beside a running daemon of the same instance. Returns the dead processes cleaned.
fn clean_stale_and_check_instance(cfg: &Config) -> Result<u64, Failure> {
    let (cleaned, failed) = clean_dead_nodes().map_err(DaemonError::Ipc)?;
    if cleaned > 0 || failed > 0 {
        tracing::warn!(
            "cleaned the stale iceoryx2 resources of {cleaned} dead process(es){}",
            if failed > 0 {
                format!(", {failed} could not be cleaned (permissions)")
            } else {
                String::new()
            }
        );
    }
    if live_node_exists(&cfg.instance, ROLE).map_err(DaemonError::Ipc)? {
        return Err(DaemonError::AnotherDaemon {
            instance: cfg.instance.clone(),
        });
    }
    Ok(cleaned)
}

/// The folder of the traces and the summary, created if missing.
/// This run's folder under `telemetry.trace_dir`, after the retention removed old runs.
fn create_run_dir(cfg: &Config, config_path: &Path) -> Result<(PathBuf, RunStart), Failure> {
    let parent = PathBuf::from(&cfg.telemetry.trace_dir);
    let plants = std::iter::once(Plant::Conveyor)
        .chain(cfg.srms.enabled.then_some(Plant::Srms))
        .chain(cfg.sonar.enabled.then_some(Plant::Sonar))
        .map(Plant::as_str)
        .collect();
    let start = RunStart::now(&cfg.instance, config_path, plants);
    let t = &cfg.telemetry;
    let retention = Retention {
        keep_runs: t.keep_runs as usize,
        keep_bytes: t.keep_mib.saturating_mul(1 << 20),
    };
    let (dir, removed) = run_dir::start_run(&parent, &start, retention)?;
    if !removed.is_empty() {
        tracing::info!(
            "retention (telemetry.keep_runs {}, keep_mib {}): removed {} old run(s), the newest {}",
            t.keep_runs,
            t.keep_mib,
            removed.len(),
            removed.last().map_or("", String::as_str)
        );
    }
    tracing::info!("this run's traces: {}", dir.display());
    Ok((dir, start))
}

/// Starts the tasks, each with its trace writer, and waits until every one runs: the sonar's
/// and the SRMS's (as configured), then the conveyor's. Their real-time set-up goes into `rt`,
/// which then has to meet the configured policy. A start-up that fails stops what was started.
fn start_tasks(
    cfg: &Config,
    params: ConveyorParams,
    srms_params: SrmsTaskParams,
    trace_dir: &Path,
    rt: &mut RtReport,
) -> Result<Tasks, Failure> {
    let stop = Arc::new(AtomicBool::new(false));
    let (conveyor, conveyor_ready) = PlantRun::start(
        &CONVEYOR_THREADS,
        cfg,
        params,
        |consumer| TraceWriter::conveyor(consumer, cfg, Some(trace_dir)),
        &stop,
        conveyor_thread,
    )?;
    let sonar = if cfg.sonar.enabled {
        let (tx, rx) = mpsc::channel::<Result<RtReport, Failure>>();
        let c = cfg.clone();
        let sonar_stop = stop.clone();
        let sonar_path = sonar_trace::path(trace_dir);
        let handle = std::thread::Builder::new()
            .name("rtcd-sonar".into())
            .spawn(move || sonar_thread(c, tx, sonar_stop, sonar_path))
            .map_err(|e| DaemonError::Internal(format!("cannot start the sonar task: {e}")))?;
        match rx.recv() {
            Ok(Ok(r)) => {
                rt.outcomes.extend(r.outcomes);
                Some(handle)
            }
            Ok(Err(failure)) => return Err(conveyor.abandon(&stop, failure)),
            Err(_) => {
                return Err(DaemonError::Internal(
                    "the sonar task ended during start-up".into(),
                ))
            }
        }
    } else {
        None
    };
    let srms = if cfg.srms.enabled {
        let (srms, ready) = PlantRun::start(
            &SRMS_THREADS,
            cfg,
            srms_params,
            |consumer| TraceWriter::srms(consumer, cfg, Some(trace_dir)),
            &stop,
            srms_thread,
        )?;
        match ready.recv() {
            Ok(Ok(r)) => rt.outcomes.extend(r.outcomes),
            Ok(Err(failure)) => {
                let failure = srms.abandon(&stop, failure);
                return Err(conveyor.abandon(&stop, failure));
            }
            Err(_) => {
                return Err(DaemonError::Internal(
                    "the SRMS task ended during start-up".into(),
                ))
            }
        }
        Some(srms)
    } else {
        None
    };
    match conveyor_ready.recv() {
        Ok(Ok(r)) => rt.outcomes.extend(r.outcomes),
        Ok(Err(failure)) => return Err(conveyor.abandon(&stop, failure)),
        Err(_) => {
            return Err(DaemonError::Internal(
                "the conveyor task ended during start-up".into(),
            ))
        }
    }
    rt.log();
    if let Err(e) = rt.enforce(cfg.rt.policy) {
        return Err(conveyor.abandon(&stop, DaemonError::RealTime(e)));
    }
    Ok(Tasks {
        stop,
        conveyor,
        sonar,
        srms,
    })
}

/// Watches the plants' actuator processes, so a dead one is seen at once (iceoryx2's dead-node
/// detection), not only at the report timeout. None if the watch cannot start.
fn watch_peers(
    instance: &str,
    tasks: &Tasks,
    stop: &Arc<AtomicBool>,
) -> Option<std::thread::JoinHandle<()>> {
    let mut watched: Vec<crate::peers::Watched> =
        vec![(crate::actuator::ROLE, tasks.conveyor.health.clone())];
    if let Some(r) = tasks.srms.as_ref() {
        watched.push((crate::actuator::ROLE_SRMS, r.health.clone()));
    }
    crate::peers::spawn(instance.to_string(), stop.clone(), watched)
        .map_err(|e| {
            tracing::warn!("cannot start the peer watch: {e} (the report timeout still applies)")
        })
        .ok()
}

/// Supervises the tasks until the conveyor's ends: passes a stop request on, applies reloads,
/// tells systemd (ready, watchdog, status) and logs what the operator must know of the plants'
/// modes.
/// What the supervisor says of the run: `rtcd status`'s file and systemd's STATUS= line.
struct Reporter {
    start: RunStart,
    run_dir: PathBuf,
    path: PathBuf,
    started: Instant,
    warned: bool,
}

impl Reporter {
    fn status(&self, tasks: &Tasks, running: bool) -> Status {
        Status {
            instance: self.start.instance.clone(),
            pid: self.start.pid,
            version: self.start.version.into(),
            config: self.start.config.clone(),
            start_utc: self.start.start_utc.clone(),
            start_unix_ns: self.start.start_unix_ns,
            updated_unix_ns: status::unix_ns(std::time::SystemTime::now()),
            uptime_s: self.started.elapsed().as_secs_f64(),
            run_dir: self.run_dir.display().to_string(),
            running,
            plants: tasks
                .plants()
                .map(|(plant, h)| PlantStatus::of(plant.as_str(), h))
                .collect(),
        }
    }

    /// Writes the status file (a failure is logged once: the daemon runs on without it).
    fn publish(&mut self, tasks: &Tasks, running: bool) -> Status {
        let st = self.status(tasks, running);
        if let Err(e) = st.write(&self.path) {
            if !self.warned {
                self.warned = true;
                tracing::warn!(
                    "{}: cannot write the status `rtcd status` reads: {e}",
                    self.path.display()
                );
            }
        }
        st
    }
}

/// Per plant, the cycles and overruns at the last watchdog check.
#[derive(Default, Clone, Copy)]
struct WatchdogMark {
    cycles: u64,
    overruns: u64,
}

/// Whether every plant met its deadlines over the `window` since `marks` (then moved to now);
/// the first plant that did not, and why.
fn all_meet_deadlines(
    tasks: &Tasks,
    cfg: &Config,
    window: Duration,
    marks: &mut [WatchdogMark],
) -> Result<(), (Plant, systemd::Missed)> {
    let mut verdict = Ok(());
    for ((plant, h), mark) in tasks.plants().zip(marks.iter_mut()) {
        let rate_hz = match plant {
            Plant::Srms => cfg.srms.task.rate_hz,
            _ => cfg.conveyor.task.rate_hz,
        };
        let (cycles, overruns) = (
            h.cycles.load(Ordering::Relaxed),
            h.overruns.load(Ordering::Relaxed),
        );
        let expected = (window.as_secs_f64() * rate_hz) as u64;
        let window_verdict =
            systemd::meets_deadlines(cycles - mark.cycles, overruns - mark.overruns, expected);
        if verdict.is_ok() {
            verdict = window_verdict.map_err(|m| (plant, m));
        }
        *mark = WatchdogMark { cycles, overruns };
    }
    verdict
}

fn supervise(
    tasks: &mut Tasks,
    signals: &Signals,
    cfg: Config,
    config_path: &Path,
    reporter: &mut Reporter,
) -> Supervised {
    let health = tasks.conveyor.health.clone();
    let mut s = Supervised {
        cfg,
        reloads_applied: 0,
        reloads_refused: 0,
        stop_at: None,
    };
    let mut ready_sent = false;
    let watchdog_every = systemd::watchdog_interval().map(|d| d / 2);
    let mut last_watchdog = Instant::now();
    let mut last_status = Instant::now();
    let mut marks = [WatchdogMark::default(); 2];
    let mut last_mode = 0u8;
    let mut srms_last_mode = 0u8;
    let mut init_warned = false;
    while !tasks.conveyor.task.is_finished() {
        std::thread::sleep(Duration::from_millis(2));
        if signals.stop.load(Ordering::Relaxed) && s.stop_at.is_none() {
            s.stop_at = Some(Instant::now());
            tracing::info!("stop requested: SafeStop, then shutdown");
            systemd::stopping();
            tasks.stop.store(true, Ordering::Relaxed);
        }
        if signals.reload.swap(false, Ordering::Relaxed) {
            reload(tasks, &mut s, config_path);
        }
        let cycles = health.cycles.load(Ordering::Relaxed);
        let state = health.state();
        if cycles > 0 && !ready_sent {
            ready_sent = true;
            systemd::ready();
        }
        // Changes of state are logged by the trace writer, from every cycle's record, each with
        // its cause: this loop samples the state only every few milliseconds.
        let mode = health.mode.load(Ordering::Relaxed);
        log_conveyor_mode(mode, last_mode);
        last_mode = mode;
        if let Some(r) = tasks.srms.as_ref() {
            let m = r.health.mode.load(Ordering::Relaxed);
            if m != srms_last_mode {
                log_srms_mode(m, srms_last_mode);
                srms_last_mode = m;
            }
        }
        if state == State::Init && !init_warned && cycles > 2000 {
            init_warned = true;
            tracing::warn!(
                "conveyor stays in Init: waiting for sensor samples on '{}' and actuator reports on '{}' (are rtcd-plant and rtcd-actuator running?)",
                rtcd_hal::services::service_name(&s.cfg.instance, Plant::Conveyor, Channel::Sensors),
                rtcd_hal::services::service_name(&s.cfg.instance, Plant::Conveyor, Channel::Reports),
            );
        }
        if let Some(every) = watchdog_every {
            let window = last_watchdog.elapsed();
            if window >= every {
                match all_meet_deadlines(tasks, &s.cfg, window, &mut marks) {
                    Ok(()) => systemd::watchdog(),
                    Err((plant, missed)) => tracing::warn!(
                        "watchdog ping withheld: {} {missed} in the last {:.2} s",
                        plant.as_str(),
                        window.as_secs_f64()
                    ),
                }
                last_watchdog = Instant::now();
            }
        }
        if last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            systemd::status(&reporter.publish(tasks, true).brief());
        }
    }
    s
}

/// A SIGHUP: reads and checks the configuration again and hands the new parameters to the
/// tasks; the running configuration stays in force when it does not check, or when a task has
/// not taken the previous reload yet.
fn reload(tasks: &mut Tasks, s: &mut Supervised, config_path: &Path) {
    match load_checked(config_path) {
        Ok((new, new_params, new_srms)) => {
            for note in restart_only_changes(&s.cfg, &new) {
                tracing::warn!("reload: {note} changed; it takes effect at the next start");
            }
            let srms_ok = tasks
                .srms
                .as_mut()
                .is_none_or(|r| r.params_tx.push(new_srms));
            if tasks.conveyor.params_tx.push(new_params) && srms_ok {
                s.reloads_applied += 1;
                tracing::info!("reload: {} applied", config_path.display());
                s.cfg = new;
            } else {
                s.reloads_refused += 1;
                tracing::warn!("reload: refused, the task has not taken the previous one yet");
            }
        }
        Err(e) => {
            s.reloads_refused += 1;
            tracing::error!("reload refused, the running configuration stays in force: {e}");
        }
    }
}

/// Logs the conveyor's entering and leaving the protective stop.
fn log_conveyor_mode(mode: u8, last: u8) {
    if (mode == conveyor_mode::PROTECTIVE_STOP) != (last == conveyor_mode::PROTECTIVE_STOP) {
        if mode == conveyor_mode::PROTECTIVE_STOP {
            tracing::warn!("conveyor: protective stop: an echo in the protective zone (or the sonar is silent)");
        } else {
            tracing::info!("conveyor: protective zone clear, motion resumes");
        }
    }
}

/// Logs the SRMS's new mode `mode` (it was `last`): the protective stop, the resumption after
/// it, the manoeuvre's end.
fn log_srms_mode(mode: u8, last: u8) {
    match mode {
        srms_mode::PROTECTIVE_STOP => tracing::warn!(
            "srms: protective stop: the arm decelerates and holds its pose (an echo in the protective zone, or the sonar is silent)"
        ),
        srms_mode::RESUMING if last == srms_mode::PROTECTIVE_STOP => {
            tracing::info!("srms: protective zone clear, the manoeuvre resumes")
        }
        srms_mode::HOLDING => {
            tracing::info!("srms: manoeuvre complete, holding the final pose")
        }
        _ => {}
    }
}

/// After the conveyor's task ended: stops and joins the other tasks and the peer watch, and
/// takes what the tasks and their trace writers leave.
fn shut_down(
    tasks: Tasks,
    peers_stop: &AtomicBool,
    peers: Option<std::thread::JoinHandle<()>>,
    stop_at: Option<Instant>,
) -> Result<Ended, Failure> {
    let Tasks {
        stop,
        conveyor,
        sonar,
        srms,
    } = tasks;
    let _ = conveyor.task.join();
    stop.store(true, Ordering::Relaxed);
    peers_stop.store(true, Ordering::Relaxed);
    if let Some(h) = peers {
        let _ = h.join();
    }
    let sonar = sonar.and_then(|h| h.join().ok());
    let mut srms_figures = None;
    let mut srms_summary = None;
    if let Some(r) = srms {
        let (end, writer) = r.finish();
        srms_figures = end.ok().flatten();
        match writer {
            Ok(Ok(w)) => srms_summary = Some(w),
            Ok(Err(e)) => return Err(DaemonError::Trace(e)),
            Err(_) => {
                return Err(DaemonError::Internal(
                    "the SRMS trace writer panicked".into(),
                ))
            }
        }
    }
    let stop_to_exit_ms = stop_at.map(|t| t.elapsed().as_secs_f64() * 1e3);
    conveyor.writer_done.store(true, Ordering::Release);
    let result = conveyor
        .writer
        .join()
        .map_err(|_| DaemonError::Internal("the trace writer panicked".to_string()))?
        .map_err(DaemonError::Trace)?;
    Ok(Ended {
        conveyor: result,
        srms: srms_summary,
        srms_figures,
        sonar,
        stop_to_exit_ms,
    })
}

/// Writes `summary.json` into the trace folder; returns its path.
fn write_summary(summary: &RunSummary, trace_dir: &Path) -> Result<PathBuf, Failure> {
    let path = trace_dir.join("summary.json");
    let json =
        serde_json::to_string_pretty(summary).map_err(|e| DaemonError::Internal(e.to_string()))?;
    std::fs::write(&path, json)
        .map_err(|e| DaemonError::Trace(TraceError::new(&path, "cannot write", e)))?;
    Ok(path)
}

/// Keys a reload cannot change in a running daemon.
fn restart_only_changes(old: &Config, new: &Config) -> Vec<&'static str> {
    let mut v = Vec::new();
    if old.instance != new.instance {
        v.push("instance");
    }
    if old.rt != new.rt {
        v.push("rt");
    }
    if old.telemetry != new.telemetry {
        v.push("telemetry");
    }
    let (a, b) = (&old.conveyor.task, &new.conveyor.task);
    if a.rate_hz != b.rate_hz || a.priority != b.priority || a.cpu != b.cpu {
        v.push("conveyor.task.rate_hz/priority/cpu");
    }
    if old.conveyor.actuator != new.conveyor.actuator {
        v.push("conveyor.actuator (read by the actuator process at its start)");
    }
    let (a, b) = (&old.srms, &new.srms);
    if a.enabled != b.enabled
        || a.task.rate_hz != b.task.rate_hz
        || a.task.priority != b.task.priority
        || a.task.cpu != b.task.cpu
    {
        v.push("srms.enabled/task.rate_hz/priority/cpu");
    }
    if a.actuator != b.actuator {
        v.push("srms.actuator (read by the actuator process at its start)");
    }
    v
}

/// What a plant task's thread is connected to.
struct TaskLinks<P: Copy + Send> {
    ready: mpsc::Sender<Result<RtReport, Failure>>,
    telemetry: Producer<Record>,
    params_rx: Consumer<P>,
    stop: Arc<AtomicBool>,
    health: Arc<Health>,
}

/// The ports of one plant's task: its sensors (of type `S`), commands, reports, and the
/// sonar's detections for the protective stop.
type TaskPorts<S> = (
    IpcSubscriber<S>,
    IpcPublisher<ActuatorCommand>,
    IpcSubscriber<ActuatorReport>,
    IpcSubscriber<SonarDetections>,
);

/// A plant task's thread, the same for every plant: real-time set-up (refused by the policy:
/// exit 77), the ports of `plant` under node `role` (exit 69), the task `build` makes of them
/// (exit 78), then the scheduler until Shutdown; returns what `finish` reads of the task.
fn task_thread<S: Stamped, T: Task, R>(
    cfg: &Config,
    t: &crate::config::TaskConfig,
    plant: Plant,
    role: &str,
    links: TaskLinks<T::Params>,
    build: impl FnOnce(TaskPorts<S>) -> Result<T, crate::tasks::TaskError>,
    finish: impl FnOnce(&T) -> R,
) -> Option<R> {
    let TaskLinks {
        ready,
        mut telemetry,
        mut params_rx,
        stop,
        health,
    } = links;
    let mut rt = RtReport::default();
    setup_current_thread(t.priority, t.cpu, cfg.rt.prefault_stack_kib, &mut rt);
    if let Err(e) = rt.enforce(cfg.rt.policy) {
        let _ = ready.send(Err(DaemonError::RealTime(e)));
        return None;
    }
    let ports = (|| {
        let node = IpcNode::open(&cfg.instance, role)?;
        let sensors = node.subscriber::<S>(plant, Channel::Sensors)?;
        let commands = node.publisher::<ActuatorCommand>(plant, Channel::Commands)?;
        let reports = node.subscriber::<ActuatorReport>(plant, Channel::Reports)?;
        let detections = node.subscriber::<SonarDetections>(Plant::Sonar, Channel::Detections)?;
        Ok::<_, IpcError>((node, (sensors, commands, reports, detections)))
    })();
    let (_node, ports) = match ports {
        Ok(p) => p,
        Err(e) => {
            let _ = ready.send(Err(DaemonError::Ipc(e)));
            return None;
        }
    };
    let mut task = match build(ports) {
        Ok(task) => task,
        Err(e) => {
            let _ = ready.send(Err(DaemonError::Config(ConfigError::Invalid(
                e.to_string(),
            ))));
            return None;
        }
    };
    let _ = ready.send(Ok(rt));
    // On the CLOCK_MONOTONIC grid of its period (phase 0): devices that tick on the same grid
    // keep a fixed phase to the daemon's cycle.
    let mut ticker = RealTicker::on_grid(t.period_ns(), 0);
    scheduler::run(
        &mut task,
        &mut ticker,
        &mut NoHooks,
        scheduler::Links {
            telemetry: &mut telemetry,
            params: &mut params_rx,
            stop: &stop,
            health: &health,
        },
        None,
    );
    Some(finish(&task))
}

fn conveyor_thread(cfg: Config, params: ConveyorParams, links: TaskLinks<ConveyorParams>) {
    task_thread::<ConveyorSensors, _, _>(
        &cfg,
        &cfg.conveyor.task,
        Plant::Conveyor,
        ROLE,
        links,
        |(sensors, commands, reports, detections)| {
            ConveyorTask::guarded(params, sensors, commands, reports, detections)
        },
        |_| (),
    );
}

/// The SRMS task's thread; returns the manoeuvre's figures at the end.
fn srms_thread(
    cfg: Config,
    params: SrmsTaskParams,
    links: TaskLinks<SrmsTaskParams>,
) -> Option<SrmsRunFigures> {
    task_thread::<SrmsSensors, _, _>(
        &cfg,
        &cfg.srms.task,
        Plant::Srms,
        "daemon-srms",
        links,
        |(sensors, commands, reports, detections)| {
            Ok(SrmsTask::guarded(
                params, sensors, commands, reports, detections,
            ))
        },
        |task| crate::tasks::srms::figures(task, &cfg),
    )
}

/// The sonar task: wakes on each frame's event, locates the echoes in place in shared memory,
/// publishes them. Below the servo tasks' priority.
fn sonar_thread(
    cfg: Config,
    ready: mpsc::Sender<Result<RtReport, Failure>>,
    stop: Arc<AtomicBool>,
    trace_path: PathBuf,
) -> SonarSummary {
    // The detections go to their trace through a ring and a writer thread of their own, started
    // before this thread takes its real-time priority (threads inherit it).
    let (mut records, consumer) = ring::<SonarRecord>(SONAR_TRACE_PINGS);
    let writer_done = Arc::new(AtomicBool::new(false));
    let writer = {
        let done = writer_done.clone();
        std::thread::Builder::new()
            .name("rtcd-sonar-trace".into())
            .spawn(move || sonar_trace::run(consumer, &trace_path, done))
    };
    let writer = match writer {
        Ok(w) => w,
        Err(e) => {
            let _ = ready.send(Err(DaemonError::Internal(format!(
                "cannot start the sonar trace writer: {e}"
            ))));
            return SonarSummary::default();
        }
    };
    let mut rt = RtReport::default();
    setup_current_thread(
        cfg.sonar.priority,
        cfg.sonar.cpu,
        cfg.rt.prefault_stack_kib,
        &mut rt,
    );
    let setup = (|| {
        let node = IpcNode::open(&cfg.instance, "daemon-sonar")?;
        let frames = node.subscriber::<SonarFrame>(Plant::Sonar, Channel::Frames)?;
        let detections = node.publisher::<SonarDetections>(Plant::Sonar, Channel::Detections)?;
        let locator = Locator::new().map_err(|e| DaemonError::Unavailable(e.to_string()))?;
        Ok::<_, DaemonError>((node, frames, detections, locator))
    })();
    let (_node, mut frames, mut detections, mut locator) = match setup {
        Ok(s) => s,
        Err(e) => {
            writer_done.store(true, Ordering::Release);
            let _ = writer.join();
            let _ = ready.send(Err(e));
            return SonarSummary::default();
        }
    };
    let _ = ready.send(Ok(rt));
    let mut summary = SonarSummary::default();
    let mut processing = LatencyHistogram::default();
    let mut latency = LatencyHistogram::default();
    let mut msg = SonarDetections::default();
    while !stop.load(Ordering::Relaxed) {
        let _ = frames.wait(Duration::from_millis(50));
        let t0 = rtcd_hal::clock::monotonic_ns();
        let located = frames.with_latest(|f| {
            // A frame whose shape does not fit its buffer is counted as an error, not located.
            if f.validate().is_err() {
                return Err(());
            }
            let n = (f.channels as usize * f.samples_per_channel as usize).min(f.samples.len());
            locator
                .locate(
                    f.ping,
                    f.header.stamp_ns,
                    f.air_temperature_c,
                    &f.samples[..n],
                    &mut msg,
                )
                .map_err(|_| ())
        });
        match located {
            Ok(Some(Ok(()))) => {
                let t1 = rtcd_hal::clock::monotonic_ns();
                processing.record_ns(t1 - t0);
                summary.pings_processed += 1;
                summary.detections += msg.n as u64;
                if let Ok(h) = detections.send(msg) {
                    latency.record_ns(
                        rtcd_hal::clock::monotonic_ns().saturating_sub(msg.frame_stamp_ns),
                    );
                    msg.header = h;
                    records.push(SonarRecord {
                        detections: msg,
                        processing_ns: t1 - t0,
                    });
                }
            }
            Ok(Some(Err(_))) | Err(_) => summary.errors += 1,
            Ok(None) => {}
        }
    }
    writer_done.store(true, Ordering::Release);
    match writer.join() {
        Ok(Ok((_, dropped))) => summary.trace_pings_dropped = dropped,
        Ok(Err(e)) => {
            tracing::warn!("sonar trace: {e}");
            summary.errors += 1;
        }
        Err(_) => tracing::warn!("the sonar trace writer panicked"),
    }
    summary.frame_gaps = frames.gap_counter().gaps;
    summary.processing = processing.percentiles();
    summary.frame_to_detections = latency.percentiles();
    summary
}
