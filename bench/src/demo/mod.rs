//! `rtcd-bench demo`: the plant, the actuator and the daemon as separate processes in real time on
//! simulated hardware, stopped cleanly, with a summary (and cyclictest beside it when installed).

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::cyclictest;
use crate::error::BenchError;
use rtcd::config::{Config, EXAMPLE};

pub mod verdict;

use verdict::{judge, timing_stops, Manoeuvre, PlantFacts, TimingBudgets, TimingStop};

pub use rtcd::process::{EXIT_DEMO_FAILED, EXIT_NOT_CLEAN};

/// The rtcd-bench binary beside the running one (a tool of rtcd-tools starting the demo's
/// processes), or a one-line error saying how to build it.
pub fn bench_exe_beside_me() -> Result<PathBuf, BenchError> {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(|d| d.join("rtcd-bench")))
        .filter(|p| p.exists())
        .ok_or(BenchError::NoBenchBinary)
}

pub struct DemoOptions {
    /// None: 10 s, or with the SRMS the whole manoeuvre and 3 s more.
    pub seconds: Option<f64>,
    pub json: bool,
    pub config: Option<PathBuf>,
    /// The simulated world (bench.toml); None: the repository's example.
    pub world: Option<PathBuf>,
    pub run_dir: Option<PathBuf>,
    /// The rtcd-bench binary that runs the processes (`rtcd-bench daemon|plant|actuator`);
    /// None: this one.
    pub exe: Option<PathBuf>,
    /// Run with the configuration's time budgets as they are (the machine check still runs and
    /// is reported; nothing is widened).
    pub strict_budgets: bool,
}

struct Proc {
    name: &'static str,
    child: Child,
    log: PathBuf,
}

impl Proc {
    fn spawn(
        name: &'static str,
        exe: &Path,
        args: &[&str],
        dir: &Path,
        cpus: Option<&[usize]>,
    ) -> Result<Self, BenchError> {
        let log = dir.join(format!("{name}.log"));
        let f = std::fs::File::create(&log).map_err(BenchError::io(&log))?;
        let mut cmd = Command::new(exe);
        if let Some(cpus) = cpus {
            crate::placement::restrict(&mut cmd, cpus);
        }
        let child = cmd
            .args(args)
            .env(
                "RUST_LOG",
                std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into()),
            )
            .stdin(Stdio::null())
            .stdout(f.try_clone()?)
            .stderr(f)
            .spawn()
            .map_err(|source| BenchError::Start {
                name,
                exe: exe.to_path_buf(),
                source,
            })?;
        Ok(Self { name, child, log })
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill has no memory effects; the pid is our own child, not yet reaped.
        unsafe { libc::kill(self.child.id() as i32, sig) };
    }

    /// Waits up to `limit` for the exit; kills it past that. Returns (exit code, time taken).
    fn stop(&mut self, limit: Duration) -> (Option<i32>, Duration) {
        let t = Instant::now();
        self.signal(libc::SIGTERM);
        loop {
            if let Ok(Some(st)) = self.child.try_wait() {
                return (st.code(), t.elapsed());
            }
            if t.elapsed() > limit {
                let _ = self.child.kill();
                let _ = self.child.wait();
                return (None, t.elapsed());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Resident memory now, KiB (VmRSS of /proc/<pid>/status); None once it has exited.
    fn rss_kib(&self) -> Option<u64> {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).ok()?;
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
    }

    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(5)..].join("\n")
    }
}

/// A process still running when its `Proc` goes (an early return on an error) is stopped as at
/// the end of a run, so that no simulated plant, drive or daemon outlives the demo.
impl Drop for Proc {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.stop(Duration::from_secs(2));
        }
    }
}

/// The demo daemon's instance: its own, so that it never meets an installed daemon.
fn demo_instance() -> String {
    format!("demo-{}", std::process::id())
}

/// The folder of the demo daemon's run (under `dir/trace`, the demo's `telemetry.trace_dir`).
fn demo_run_dir(dir: &Path) -> Result<PathBuf, BenchError> {
    let parent = dir.join("trace");
    rtcd::telemetry::run_dir::latest(&parent, &demo_instance()).ok_or(BenchError::NoRun { parent })
}

/// Builds the demo's configuration: the given file (or the repository's example, with the SRMS
/// arm switched on: the demo shows every plant) with its own instance and trace folder, so that
/// it never meets an installed daemon.
fn demo_config(base: Option<&Path>, dir: &Path) -> Result<(toml::Table, Config), BenchError> {
    let text = match base {
        Some(p) => std::fs::read_to_string(p).map_err(BenchError::io(p))?,
        None => EXAMPLE.to_string(),
    };
    let mut table = rtcd::config::retarget(&text, &demo_instance(), &dir.join("trace"))?;
    if base.is_none() {
        if let Some(t) = table
            .entry("srms")
            .or_insert_with(|| toml::Value::Table(Default::default()))
            .as_table_mut()
        {
            t.insert("enabled".into(), toml::Value::Boolean(true));
        }
    }
    let out = toml::to_string(&table)?;
    let cfg = Config::parse(&out)?;
    Ok((table, cfg))
}

/// The most the demo widens a time budget to, ns: beyond it a machine's tails are not a
/// simulated plant's to hide.
pub const WIDEN_BOUND_NS: u64 = 50_000_000;

/// How long the demo's machine check measures, s.
pub const CHECK_SECONDS: f64 = 3.0;

/// Sets `key` (dotted, "srms.task.stale_after_periods") in a configuration table.
fn set_key(table: &mut toml::Table, key: &str, value: u32) -> Result<(), BenchError> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().ok_or_else(|| BenchError::EmptyKey {
        key: key.to_owned(),
    })?;
    let mut t = table;
    for part in parts {
        t = t
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()))
            .as_table_mut()
            .ok_or_else(|| BenchError::NotATable {
                key: key.to_owned(),
                part: part.to_owned(),
            })?;
    }
    t.insert(last.to_string(), toml::Value::Integer(value.into()));
    Ok(())
}

/// The machine check before the run and, unless `strict`, the budgets of this run widened to
/// cover what it measured (within [`WIDEN_BOUND_NS`]): the configuration table and the parsed
/// configuration the processes get, the check's report, and one line per widening.
fn fit_to_machine(
    mut table: toml::Table,
    cfg: Config,
    strict: bool,
    progress: bool,
) -> Result<(String, Config, Value, Vec<String>), BenchError> {
    let report = crate::machine::check(
        &cfg,
        &crate::machine::CheckOptions {
            seconds: CHECK_SECONDS,
            with_cyclictest: false,
            progress,
        },
    );
    let mut widened = Vec::new();
    let mut cfg = cfg;
    if !strict {
        for w in crate::machine::widen_to_cover(&mut cfg, &report, WIDEN_BOUND_NS) {
            set_key(&mut table, &w.key, w.new)?;
            widened.push(w.to_string());
        }
    }
    let text = toml::to_string(&table)?;
    let parsed = Config::parse(&text)?;
    let report = serde_json::to_value(&report).unwrap_or(Value::Null);
    Ok((text, parsed, report, widened))
}

pub fn run(opts: &DemoOptions) -> i32 {
    match collect(opts) {
        Ok(report) => {
            if opts.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&report).unwrap_or_default()
                );
            } else {
                print_summary(&report);
            }
            if report["clean"].as_bool() == Some(true) {
                0
            } else {
                EXIT_NOT_CLEAN
            }
        }
        Err(e) => {
            eprintln!("rtcd-bench demo: {e}");
            EXIT_DEMO_FAILED
        }
    }
}

/// When the first resident-memory sample is taken: after start-up has touched what it will
/// (mlockall, the rings, the first trace buffers), so that start -> end shows growth only.
fn rss_warmup_s(seconds: f64) -> f64 {
    (seconds * 0.1).clamp(0.5, 5.0)
}

/// Runs the demo and returns its report (what `--json` prints).
pub fn collect(opts: &DemoOptions) -> Result<Value, BenchError> {
    if let Some(s) = opts.seconds {
        if !(s.is_finite() && s > 0.0 && s <= 86_400.0) {
            return Err(BenchError::Seconds { seconds: s });
        }
    }
    let dir = opts
        .run_dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("rtcd-demo-{}", std::process::id())));
    std::fs::create_dir_all(&dir).map_err(BenchError::io(&dir))?;
    let (mut table, cfg) = demo_config(opts.config.as_deref(), &dir)?;
    // The world the plant runs is a copy in the run's folder, checked before anything starts.
    let world_text = match &opts.world {
        Some(p) => rtcd::config::load_with(p, |t| {
            crate::config::World::parse(t)?;
            Ok(t.to_string())
        })?,
        None => crate::config::EXAMPLE.to_string(),
    };
    let world = crate::config::World::parse(&world_text)?;
    let world_path = dir.join("bench.toml");
    std::fs::write(&world_path, &world_text).map_err(BenchError::io(&world_path))?;
    // The bench's processes away from the daemon's real-time tasks' CPU.
    let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cpus = world.placement.resolve(ncpu);
    let pinned: Vec<&str> = match &cpus {
        Some(c) => {
            let keys = crate::placement::unpinned_tasks(&cfg);
            for k in &keys {
                set_key(&mut table, k, c.daemon as u32)?;
            }
            keys
        }
        None => Vec::new(),
    };
    let cfg = Config::parse(&toml::to_string(&table)?)?;
    if !opts.json {
        eprintln!(
            "rtcd-bench demo: measuring this machine's wake-up latency for {CHECK_SECONDS} s first ..."
        );
    }
    let tty = std::io::stderr().is_terminal() && !opts.json;
    let (text, cfg, machine_check, widened) = fit_to_machine(table, cfg, opts.strict_budgets, tty)?;
    if !opts.json {
        for w in &widened {
            eprintln!("rtcd-bench demo: widened for this run: {w}");
        }
    }
    // The tracking measures (38) are defined over the whole manoeuvre: with the arm, the demo
    // runs it through (and a little holding) unless told otherwise.
    let seconds_run = opts.seconds.unwrap_or(if cfg.srms.enabled {
        cfg.srms.control.t_final_s + 3.0
    } else {
        10.0
    });
    let opts = &DemoOptions {
        seconds: Some(seconds_run),
        json: opts.json,
        config: opts.config.clone(),
        world: opts.world.clone(),
        run_dir: opts.run_dir.clone(),
        exe: opts.exe.clone(),
        strict_budgets: opts.strict_budgets,
    };
    let opt_seconds = seconds_run;
    let cfg_path = dir.join("rtcd.toml");
    std::fs::write(&cfg_path, text).map_err(BenchError::io(&cfg_path))?;
    let worlds = world_path.display().to_string();
    let bench_cpus = cpus.as_ref().map(|c| c.bench.as_slice());
    let exe = match &opts.exe {
        Some(p) => p.clone(),
        None => std::env::current_exe().map_err(BenchError::OwnBinary)?,
    };
    let cfgs = cfg_path.display().to_string();
    let actuator_stats = dir.join("actuator.json");
    let srms_actuator_stats = dir.join("actuator-srms.json");
    let sa_stats = srms_actuator_stats.display().to_string();
    let plant_stats = dir.join("plant.json");
    let a_stats = actuator_stats.display().to_string();
    let p_stats = plant_stats.display().to_string();

    let say = |s: &str| {
        if !opts.json {
            eprintln!("{s}");
        }
    };
    say(&format!(
        "rtcd-bench demo: conveyor cell at {} Hz{} for {} s, instance '{}', files in {}",
        cfg.conveyor.task.rate_hz,
        if cfg.srms.enabled {
            format!(" and the SRMS arm at {} Hz", cfg.srms.task.rate_hz)
        } else {
            String::new()
        },
        opt_seconds,
        cfg.instance,
        dir.display()
    ));
    let mut procs = vec![
        Proc::spawn(
            "actuator",
            &exe,
            &[
                "actuator", "--config", &cfgs, "--plant", "conveyor", "--stats", &a_stats,
            ],
            &dir,
            bench_cpus,
        )?,
        Proc::spawn(
            "plant",
            &exe,
            &[
                "plant", "--config", &cfgs, "--world", &worlds, "--stats", &p_stats,
            ],
            &dir,
            bench_cpus,
        )?,
    ];
    if cfg.srms.enabled {
        procs.push(Proc::spawn(
            "actuator-srms",
            &exe,
            &[
                "actuator", "--config", &cfgs, "--plant", "srms", "--stats", &sa_stats,
            ],
            &dir,
            bench_cpus,
        )?);
    }
    std::thread::sleep(Duration::from_millis(200));
    procs.push(Proc::spawn(
        "daemon",
        &exe,
        &["daemon", "--config", &cfgs],
        &dir,
        None,
    )?);
    let daemon_ix = procs.len() - 1;

    let seconds = opt_seconds.ceil() as u64;
    // The conveyor's period: the cyclictests' interval and what an overrun is measured against.
    let period_us = (1e6 / cfg.conveyor.task.rate_hz).round() as u64;
    let mut cyclictest_at = None;
    let cyclic = if cyclictest::installed() {
        let out = std::fs::File::create(dir.join("cyclictest.txt"))?;
        let (cpu, priority) = cyclictest_place(&cfg, cpus.as_ref(), ncpu);
        cyclictest_at = Some((cpu, priority));
        Some(cyclictest::spawn(period_us, priority, cpu, seconds, out)?)
    } else {
        say("rtcd-bench demo: cyclictest is not installed (apt-get install rt-tests): no baseline in this run");
        None
    };
    // The simulated hardware's CPUs have their own tails, which explain its late samples: one
    // cyclictest on each, one priority above the plant.
    let mut hardware_cyclic = Vec::new();
    if let (Some(c), true) = (cpus.as_ref(), cyclic.is_some()) {
        let priority = (crate::procs::plant::priority_above(daemon_top_priority(&cfg)) + 1).min(99);
        for &cpu in &c.bench {
            let path = dir.join(format!("cyclictest-cpu{cpu}.txt"));
            let started = std::fs::File::create(&path)
                .and_then(|out| cyclictest::spawn(period_us, priority, Some(cpu), seconds, out));
            match started {
                Ok(child) => hardware_cyclic.push((cpu, priority, path, child)),
                // A baseline less, not a failed run.
                Err(e) => say(&format!(
                    "rtcd-bench demo: cyclictest on CPU {cpu} did not start ({e}): the bench's CPUs go unmeasured"
                )),
            }
        }
    }

    // Run, with progress on a terminal.
    let start = Instant::now();
    let mut early_exit = None;
    let mut rss_start: Option<Vec<Option<u64>>> = None;
    let mut places: Option<Value> = None;
    let mut last_line = Instant::now();
    while start.elapsed().as_secs_f64() < opt_seconds {
        std::thread::sleep(Duration::from_millis(100));
        if rss_start.is_none() && start.elapsed().as_secs_f64() >= rss_warmup_s(opt_seconds) {
            rss_start = Some(procs.iter().map(Proc::rss_kib).collect());
            places = Some(where_they_run(&procs));
        }
        // Off a terminal (a long soak under a supervisor), a progress line every minute.
        if !tty && !opts.json && last_line.elapsed() >= Duration::from_secs(60) {
            last_line = Instant::now();
            eprintln!(
                "rtcd-bench demo: {:.0} / {} s",
                start.elapsed().as_secs_f64(),
                opt_seconds
            );
        }
        for p in procs.iter_mut() {
            if let Ok(Some(st)) = p.child.try_wait() {
                early_exit = Some(BenchError::EarlyExit {
                    name: p.name,
                    status: st,
                    log_tail: p.log_tail(),
                });
            }
        }
        if early_exit.is_some() {
            break;
        }
        if tty {
            eprint!(
                "\r  running {:>5.1} / {} s",
                start.elapsed().as_secs_f64(),
                opt_seconds
            );
            let _ = std::io::stderr().flush();
        }
    }
    if tty {
        eprintln!();
    }

    let rss_end: Vec<Option<u64>> = procs.iter().map(Proc::rss_kib).collect();
    let rss: serde_json::Map<String, Value> = procs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let start = rss_start.as_ref().and_then(|v| v[i]);
            (
                p.name.to_string(),
                json!({"start_kib": start, "end_kib": rss_end[i]}),
            )
        })
        .collect();

    // Stop: the daemon first (its SafeStop sends the safe commands), then the hardware.
    let (daemon_code, daemon_exit) = procs[daemon_ix].stop(Duration::from_secs(5));
    let (act_code, _) = procs[0].stop(Duration::from_secs(2));
    let srms_act_code = if cfg.srms.enabled {
        Some(procs[2].stop(Duration::from_secs(2)).0)
    } else {
        None
    };
    let (plant_code, _) = procs[1].stop(Duration::from_secs(2));
    let cyclic_hist = match cyclic {
        Some(mut c) => {
            let _ = c.wait();
            let text = std::fs::read_to_string(dir.join("cyclictest.txt")).unwrap_or_default();
            cyclictest::parse_us_histogram(&text).ok()
        }
        None => None,
    };
    let cyclic_figures = cyclic_hist.as_ref().and_then(|h| h.figures().ok());
    let mut hardware_at = Vec::new();
    let mut hardware_max_us: Option<f64> = None;
    for (cpu, priority, path, mut child) in hardware_cyclic {
        let _ = child.wait();
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        let figures = cyclictest::parse_us_histogram(&text)
            .ok()
            .and_then(|h| h.figures().ok());
        if let Some(f) = &figures {
            hardware_max_us = Some(hardware_max_us.map_or(f.max_us, |m| m.max(f.max_us)));
        }
        hardware_at.push(json!({"cpu": cpu, "priority": priority, "figures": figures}));
    }
    if let Some(e) = early_exit {
        return Err(e);
    }

    let read = |p: &Path| -> Result<Value, BenchError> {
        let text = std::fs::read_to_string(p).map_err(BenchError::io(p))?;
        serde_json::from_str(&text).map_err(|source| BenchError::Json {
            path: p.to_path_buf(),
            source,
        })
    };
    let run_dir = demo_run_dir(&dir)?;
    let daemon = read(&run_dir.join("summary.json"))?;
    let actuator = read(&actuator_stats)?;
    let plant = read(&plant_stats)?;
    let conv = &daemon["plants"][0];
    let ratio = |ours: &Value, theirs: f64| -> Value {
        match ours.as_f64() {
            Some(o) if theirs > 0.0 => json!(o / theirs),
            _ => Value::Null,
        }
    };
    // An overrun is a cycle that woke and computed past its period; cyclictest's wake-ups later
    // than a period are the machine's own share of those.
    let versus = cyclic_figures.as_ref().map(|c| {
        let late = cyclic_hist.as_ref().map_or(0, |h| h.later_than_us(period_us));
        json!({
            "cyclictest": c,
            "cyclictest_at": cyclictest_at.map(|(cpu, priority)| json!({"cpu": cpu, "priority": priority})),
            "ratio_p50": ratio(&conv["wakeup_latency"]["p50_us"], c.p50_us),
            "ratio_p99": ratio(&conv["wakeup_latency"]["p99_us"], c.p99_us),
            "period_us": period_us,
            "cyclictest_later_than_period": late,
            "cyclictest_share_later_than_period": late as f64 / c.samples.max(1) as f64,
            "daemon_overrun_share": conv["overruns"].as_f64().unwrap_or(0.0) / conv["cycles"].as_f64().unwrap_or(1.0).max(1.0),
            "hardware_cyclictest": hardware_at,
        })
    });
    let sent = conv["commands_sent"].as_u64().unwrap_or(0)
        + conv["safe_commands_sent"].as_u64().unwrap_or(0);
    let received = actuator["commands_received"].as_u64().unwrap_or(0);
    let lost = actuator["command_gaps"].as_u64().unwrap_or(0);
    // The SRMS: its actuator's counts, and the same manoeuvre in lockstep for comparison.
    let srms = if cfg.srms.enabled {
        let sa = read(&srms_actuator_stats)?;
        let sp = daemon["plants"]
            .as_array()
            .and_then(|a| a.iter().find(|p| p["plant"] == "srms"))
            .cloned()
            .unwrap_or(Value::Null);
        let s_sent = sp["commands_sent"].as_u64().unwrap_or(0)
            + sp["safe_commands_sent"].as_u64().unwrap_or(0);
        let s_received = sa["commands_received"].as_u64().unwrap_or(0);
        let s_lost = sa["command_gaps"].as_u64().unwrap_or(0);
        // As far along the trajectory as the real-time run got (the lockstep arms within a
        // few cycles, as the daemon does).
        let rt_traj = daemon["srms"]["trajectory_s"].as_f64().unwrap_or(0.0);
        let t_final = cfg.srms.control.t_final_s;
        let virtual_s = if rt_traj >= t_final {
            t_final + 1.0
        } else {
            rt_traj.max(0.01) + 0.003
        };
        say("rtcd-bench demo: the same manoeuvre in lockstep for comparison ...");
        let (lock, wall, failures) = crate::lockstep::srms::run_for(&cfg, &world, virtual_s)?;
        json!({
            "real_time": daemon["srms"],
            "lockstep": lock,
            "lockstep_wall_s": wall,
            "lockstep_integrator_failures": failures,
            "task": sp,
            "actuator": sa,
            "plant": plant["srms"],
            "commands": {"sent": s_sent, "received": s_received, "lost": s_lost},
        })
    } else {
        Value::Null
    };
    let u = |v: &Value| v.as_u64().unwrap_or(0);
    let dropped = u(&daemon["trace_records_dropped"]);
    let causes = |p: &Value| -> Vec<(String, u64)> {
        p["safe_stop_causes"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|c| (c[0].as_str().unwrap_or("?").to_string(), u(&c[1])))
                    .collect()
            })
            .unwrap_or_default()
    };
    let mut facts = vec![PlantFacts {
        plant: "conveyor".into(),
        safe_stop_causes: causes(conv),
        commands_sent: sent,
        commands_received: received,
        commands_lost: lost,
        drive_invalid: u(&actuator["commands_invalid"]),
        drive_clamped: u(&actuator["clamps"]),
        kept_up: plant["keep_up"]["cannot_keep_up"].as_bool() != Some(true),
        tracks: conv["tracks"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|t| {
                        (
                            t["settling_s"].as_f64(),
                            t["open_at_end"].as_bool() == Some(true),
                        )
                    })
                    .collect()
            })
            .unwrap_or_default(),
        manoeuvre: None,
    }];
    if srms.is_object() {
        let rt = &srms["real_time"];
        facts.push(PlantFacts {
            plant: "srms".into(),
            safe_stop_causes: causes(&srms["task"]),
            commands_sent: u(&srms["commands"]["sent"]),
            commands_received: u(&srms["commands"]["received"]),
            commands_lost: u(&srms["commands"]["lost"]),
            drive_invalid: u(&srms["actuator"]["commands_invalid"]),
            drive_clamped: u(&srms["actuator"]["clamps"]),
            kept_up: srms["plant"]["keep_up"]["cannot_keep_up"].as_bool() != Some(true),
            tracks: Vec::new(),
            manoeuvre: Some(Manoeuvre {
                reached_s: rt["trajectory_s"].as_f64().unwrap_or(0.0),
                t_final_s: cfg.srms.control.t_final_s,
                e_t_rho: rt["tracking"]["e_t_pos"].as_f64(),
                e_t_rho_lockstep: srms["lockstep"]["tracking"]["e_t_pos"].as_f64(),
            }),
        });
    }
    // SafeStops from timing beside cyclictest's worst wake-ups on the daemon's CPU and the
    // hardware's.
    let timing: Vec<TimingStop> = match cyclic_figures.as_ref().map(|c| c.max_us) {
        Some(max_us) => facts
            .iter()
            .flat_map(|f| {
                let (task, freshness_periods) = if f.plant == "srms" {
                    (&cfg.srms.task, cfg.srms.actuator.freshness_periods)
                } else {
                    (&cfg.conveyor.task, cfg.conveyor.actuator.freshness_periods)
                };
                let budgets = TimingBudgets {
                    period_us: 1e6 / task.rate_hz,
                    stale_after_periods: task.stale_after_periods,
                    freshness_periods,
                    actuator_timeout_ms: task.actuator_timeout_ms,
                };
                timing_stops(
                    &f.plant,
                    &f.safe_stop_causes,
                    &budgets,
                    max_us,
                    hardware_max_us,
                )
            })
            .collect(),
        None => Vec::new(),
    };
    let mut exits = vec![
        ("daemon", daemon_code),
        ("actuator", act_code),
        ("plant", plant_code),
    ];
    if let Some(code) = srms_act_code {
        exits.push(("actuator-srms", code));
    }
    let verdict = judge(&facts, &exits, dropped);
    let clean = verdict.clean;
    let verdict_json = serde_json::to_value(&verdict).unwrap_or(Value::Null);
    let mut verdict_file = verdict_json.clone();
    verdict_file["widened"] = json!(widened);
    let verdict_path = dir.join("verdict.json");
    std::fs::write(
        &verdict_path,
        serde_json::to_string_pretty(&verdict_file).unwrap_or_default(),
    )
    .map_err(BenchError::io(&verdict_path))?;
    let run_report = render_report(&run_dir, &dir.join("report"));
    let report = json!({
        "run_report": run_report,
        "rss": rss,
        "rss_warmup_s": rss_warmup_s(opt_seconds),
        "seconds": opts.seconds,
        "run_dir": dir.display().to_string(),
        "trace_dir": run_dir.display().to_string(),
        "exit_codes": {"daemon": daemon_code, "actuator": act_code, "plant": plant_code},
        "daemon_stop_ms": daemon_exit.as_secs_f64() * 1e3,
        "commands": {"sent": sent, "received": received, "lost": lost},
        "daemon": daemon,
        "actuator": actuator,
        "plant": plant,
        "baseline": versus,
        "srms": srms,
        "verdict": verdict_json,
        "machine_check": machine_check,
        "widened": widened,
        "timing_safe_stops": timing,
        "placement": {
            "cpus": cpus,
            "tasks_pinned_to_the_daemon_cpu": pinned,
            "summary": cpus.as_ref().map(|c| crate::placement::describe(c, &pinned)),
            "cyclictest": cyclictest_at.map(|(cpu, priority)| json!({"cpu": cpu, "priority": priority})),
            "processes": places,
        },
        "clean": clean,
    });
    Ok(report)
}

/// The highest priority of the daemon's tasks; the simulated plant runs
/// [`crate::procs::plant::priority_above`] it.
fn daemon_top_priority(cfg: &Config) -> u8 {
    let srms = if cfg.srms.enabled {
        cfg.srms.task.priority
    } else {
        0
    };
    cfg.conveyor.task.priority.max(srms)
}

/// Where cyclictest runs beside the demo, and at what priority. With the daemon's tasks on a
/// CPU of their own it runs there one priority above them: it then sees that CPU's own tails,
/// and the daemon's cycles cannot delay it (its wake-ups cost the daemon a few microseconds a
/// period, which count against the daemon, not for it). Without, on the last CPU at the
/// conveyor's priority.
fn cyclictest_place(
    cfg: &Config,
    cpus: Option<&crate::config::Cpus>,
    ncpu: usize,
) -> (Option<usize>, u8) {
    match cpus {
        Some(c) => (Some(c.daemon), (daemon_top_priority(cfg) + 1).min(99)),
        None => ((ncpu >= 2).then_some(ncpu - 1), cfg.conveyor.task.priority),
    }
}

/// Each process' allowed CPUs, and the daemon's threads one by one.
fn where_they_run(procs: &[Proc]) -> Value {
    procs
        .iter()
        .map(|p| {
            let pid = p.child.id();
            let v = if p.name == "daemon" {
                json!({
                    "allowed": crate::placement::allowed(pid),
                    "threads": crate::placement::threads(pid),
                })
            } else {
                json!({ "allowed": crate::placement::allowed(pid) })
            };
            (p.name.to_string(), v)
        })
        .collect::<serde_json::Map<String, Value>>()
        .into()
}

/// The run report (HTML and PNG plots of the trace), or why there is none.
#[cfg(feature = "report")]
fn render_report(trace: &Path, out: &Path) -> Value {
    match rtcd_report::render(trace, Some(out)) {
        Ok(r) => json!({"index": r.index.display().to_string(), "images": r.images.len()}),
        Err(e) => json!({"error": e.to_string()}),
    }
}

#[cfg(not(feature = "report"))]
fn render_report(_trace: &Path, _out: &Path) -> Value {
    json!({"error": "built without the `report` feature: run `rtcd-lab report` on the trace folder"})
}

fn fig_line(f: &Value) -> String {
    let t = &f["tracking"];
    let e = |k: &str| t[k].as_f64().map_or("-".into(), |v| format!("{v:.2e}"));
    format!(
        "E_t rho {}  E_b rho {}  E_t rho' {}  E_b rho' {}  ||tau_cmd||_2 {} kN m  (manoeuvre {} of {} s)",
        e("e_t_pos"),
        e("e_b_pos"),
        e("e_t_rate"),
        e("e_b_rate"),
        t["tau_norm_knm"].as_f64().map_or("-".into(), |v| format!("{v:.1}")),
        f["trajectory_s"]
            .as_f64()
            .zip(f["t_final_s"].as_f64())
            .map_or("-".into(), |(s, t)| format!("{:.1}", s.min(t))),
        f["t_final_s"].as_f64().map_or("-".into(), |v| format!("{v:.1}")),
    )
}

fn print_srms(s: &Value) {
    if !s.is_object() {
        return;
    }
    println!("SRMS arm (mu-tip FB(2,3) at 1 kHz, joint-rate loop in the drives), tracking (38):");
    println!("  real time (processes): {}", fig_line(&s["real_time"]));
    println!(
        "  lockstep (in process):  {}   [{:.1} s wall]",
        fig_line(&s["lockstep"]),
        s["lockstep_wall_s"].as_f64().unwrap_or(0.0)
    );
    let t = &s["task"];
    println!(
        "  {} cycles, {} overruns, {} SafeStops, {} protective stops; commands of the law {}, safe {}; received {}, lost {}",
        t["cycles"], t["overruns"], t["safe_stops"], t["protective_stops"],
        t["commands_sent"], t["safe_commands_sent"], s["commands"]["received"], s["commands"]["lost"]
    );
    if let Some(line) = causes_line(t) {
        println!("  SafeStops by cause: {line}");
    }
    let p = &s["plant"];
    println!(
        "  simulated arm: {} periods caught up after late ticks; physics age at send p99 {} us, max {} us; cost per simulated second, worst window {:.2}{}",
        p["periods_caught_up"],
        us(&p["physics_lag_at_send"]["p99_us"]),
        us(&p["physics_lag_at_send"]["max_us"]),
        p["keep_up"]["worst_cost_ratio"].as_f64().unwrap_or(0.0),
        if p["keep_up"]["cannot_keep_up"].as_bool() == Some(true) {
            ": COULD NOT KEEP UP"
        } else {
            ""
        }
    );
    let p = &s["plant"]["step_cost"];
    println!(
        "  plant: one period integrated in p50 {} us, p99 {} us ({:.1} model evaluations a period); daemon compute per cycle p50 {} us, p99 {} us",
        us(&p["p50_us"]),
        us(&p["p99_us"]),
        s["plant"]["model_evals_per_period"].as_f64().unwrap_or(0.0),
        us(&t["compute"]["p50_us"]),
        us(&t["compute"]["p99_us"])
    );
}

fn us(v: &Value) -> String {
    v.as_f64().map_or("-".into(), |x| format!("{x:.1}"))
}

/// Prints a demo report for a person.
pub fn print_summary(r: &Value) {
    let c = &r["daemon"]["plants"][0];
    println!(
        "rtcd-bench demo summary ({} s, files in {})",
        r["seconds"],
        r["run_dir"].as_str().unwrap_or("")
    );
    if let Some(p) = r["placement"]["summary"].as_str() {
        let ct = &r["placement"]["cyclictest"];
        let hardware: Vec<String> = r["baseline"]["hardware_cyclictest"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|h| format!("{} at priority {}", h["cpu"], h["priority"]))
            .collect();
        println!(
            "placement: {p}{}{}",
            if ct.is_object() {
                format!(
                    "; cyclictest on CPU {} at priority {}",
                    ct["cpu"], ct["priority"]
                )
            } else {
                String::new()
            },
            if hardware.is_empty() {
                String::new()
            } else {
                format!(" and on the hardware's CPU {}", hardware.join(", "))
            }
        );
    }
    println!("conveyor tracking:");
    let tracks = c["tracks"].as_array().cloned().unwrap_or_default();
    for (i, t) in tracks.iter().enumerate() {
        println!(
            "  workpiece {}: settling {}, peak |e| {} mm (sensor clips at 2 mm), rms e after settling {} um",
            i + 1,
            t["settling_s"].as_f64().map_or("never (interrupted or unsettled)".into(), |s| format!("{s:.3} s")),
            t["peak_abs_e_m"].as_f64().map_or("-".into(), |e| format!("{:.3}", e * 1e3)),
            t["rms_e_settled_m"].as_f64().map_or("-".into(), |e| format!("{:.1}", e * 1e6)),
        );
    }
    if tracks.is_empty() {
        println!("  no workpiece tracked (run longer than 0.6 s)");
    }
    println!(
        "loop ({} cycles, {} overruns, {} periods skipped, {} SafeStops):",
        c["cycles"], c["overruns"], c["skipped_periods"], c["safe_stops"]
    );
    let row = |name: &str, p: &Value| {
        println!(
            "  {name:<34} p50 {:>8} us  p99 {:>8} us  p99.9 {:>8} us  max {:>8} us",
            us(&p["p50_us"]),
            us(&p["p99_us"]),
            us(&p["p999_us"]),
            us(&p["max_us"])
        );
    };
    if let Some(line) = causes_line(c) {
        println!("  SafeStops by cause: {line}");
    }
    for t in r["timing_safe_stops"].as_array().into_iter().flatten() {
        let hardware = t["hardware_cyclictest_max_us"]
            .as_f64()
            .map_or(String::new(), |h| format!(", on the hardware's {h:.0} us"));
        println!(
            "  {} SafeStop \"{}\" x{}: budget {:.0} us; cyclictest's worst wake-up on the daemon's CPU {:.0} us{}: {}",
            t["plant"].as_str().unwrap_or(""),
            t["cause"].as_str().unwrap_or(""),
            t["count"],
            t["budget_us"].as_f64().unwrap_or(0.0),
            t["cyclictest_max_us"].as_f64().unwrap_or(0.0),
            hardware,
            if t["explained_by_the_machine"].as_bool() == Some(true) {
                "the machine's own tail"
            } else {
                "not explained by the machine's tails"
            }
        );
    }
    row("wake-up latency (daemon)", &c["wakeup_latency"]);
    if let Some(b) = r["baseline"].as_object() {
        let ct = &b["cyclictest"];
        row("wake-up latency (cyclictest)", ct);
        println!(
            "  daemon / cyclictest: p50 x{}  p99 x{}",
            b["ratio_p50"]
                .as_f64()
                .map_or("-".into(), |v| format!("{v:.2}")),
            b["ratio_p99"]
                .as_f64()
                .map_or("-".into(), |v| format!("{v:.2}"))
        );
        let (d, m) = (
            b["daemon_overrun_share"].as_f64().unwrap_or(0.0),
            b["cyclictest_share_later_than_period"]
                .as_f64()
                .unwrap_or(0.0),
        );
        println!(
            "  overruns {:.3} % of cycles; cyclictest later than a period ({} us) {:.3} % of wake-ups{}",
            d * 100.0,
            b["period_us"],
            m * 100.0,
            if m > 0.0 {
                format!(" (x{:.1})", d / m)
            } else {
                String::new()
            }
        );
    } else {
        println!("  cyclictest: not installed, no baseline (apt-get install rt-tests)");
    }
    row("compute per cycle", &c["compute"]);
    println!("IPC:");
    row("sensor age at use (plant->daemon)", &c["sensor_age"]);
    row(
        "daemon publish -> actuator applied",
        &c["command_to_actuator"],
    );
    row("sensor stamp -> actuator applied", &c["closed_loop"]);
    let so = &r["daemon"]["sonar"];
    if so.is_object() {
        println!(
            "sonar: {} pings located ({} frames missed, {} errors), {} echoes; {} protective stops",
            so["pings_processed"],
            so["frame_gaps"],
            so["errors"],
            so["detections"],
            c["protective_stops"]
        );
        row("beam former per ping", &so["processing"]);
        row(
            "ping stamp -> detections published",
            &so["frame_to_detections"],
        );
    }
    print_srms(&r["srms"]);
    println!(
        "conveyor commands: of the law {}, safe {}; received {}, lost {}; sensor gaps {}; trace records {} written, {} dropped",
        c["commands_sent"], c["safe_commands_sent"], r["commands"]["received"], r["commands"]["lost"],
        c["sensor_gaps"], r["daemon"]["trace_records_written"], r["daemon"]["trace_records_dropped"]
    );
    if let Some(rss) = r["rss"].as_object() {
        let parts: Vec<String> = rss
            .iter()
            .map(|(name, v)| {
                let kib = |k: &str| v[k].as_u64().map_or("-".into(), |x| x.to_string());
                format!("{name} {} -> {}", kib("start_kib"), kib("end_kib"))
            })
            .collect();
        println!(
            "resident memory, KiB, from {:.1} s to the end: {}",
            r["rss_warmup_s"].as_f64().unwrap_or(0.0),
            parts.join(", ")
        );
    }
    println!(
        "stop: daemon exited {} in {:.1} ms; actuator output at the end {} V",
        r["exit_codes"]["daemon"],
        r["daemon_stop_ms"].as_f64().unwrap_or(0.0),
        r["actuator"]["final_output"]
    );
    println!(
        "trace: {}/trace-conveyor.csv",
        r["trace_dir"].as_str().unwrap_or("")
    );
    match (
        r["run_report"]["index"].as_str(),
        r["run_report"]["error"].as_str(),
    ) {
        (Some(index), _) => println!("report: {index}"),
        (None, Some(e)) => println!("report: none: {e}"),
        (None, None) => {}
    }
    print_verdict(r);
}

/// The causes of a plant's SafeStops, as one line ("stale sensors x2, stop requested x1").
fn causes_line(p: &Value) -> Option<String> {
    let causes = p["safe_stop_causes"].as_array().filter(|a| !a.is_empty())?;
    let list: Vec<String> = causes
        .iter()
        .map(|c| format!("{} x{}", c[0].as_str().unwrap_or("?"), c[1]))
        .collect();
    Some(list.join(", "))
}

/// The verdict, last: "clean run", or "NOT a clean run" and why, plant by plant.
fn print_verdict(r: &Value) {
    for m in r["machine_check"]["measurements"]
        .as_array()
        .into_iter()
        .flatten()
    {
        let ms = |k: &str| {
            m[k].as_f64()
                .map_or("-".into(), |v| format!("{:.2}", v * 1e-6))
        };
        println!(
            "machine check before the run ({:.0} s at {} Hz{}): wake-up p99.9 {} ms, max {} ms",
            m["seconds"].as_f64().unwrap_or(0.0),
            m["rate_hz"],
            if m["sched_fifo"].as_bool() == Some(true) {
                ", SCHED_FIFO"
            } else {
                ", normal priority"
            },
            ms("p999_ns"),
            ms("max_ns")
        );
    }
    if let Some(w) = r["widened"].as_array().filter(|w| !w.is_empty()) {
        println!("budgets widened for this run by the machine check (the shipped configuration is unchanged):");
        for line in w {
            println!("  {}", line.as_str().unwrap_or(""));
        }
    }
    if r["clean"].as_bool() == Some(true) {
        println!("clean run");
        return;
    }
    println!("NOT a clean run:");
    for reason in r["verdict"]["reasons"].as_array().into_iter().flatten() {
        println!(
            "  {}: {}",
            reason["plant"].as_str().unwrap_or("?"),
            reason["reason"].as_str().unwrap_or("?")
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_process_still_running_is_stopped_when_its_proc_goes() {
        let dir = std::env::temp_dir().join(format!("rtcd-demo-proc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = Proc::spawn("sleeper", Path::new("sleep"), &["30"], &dir, None).unwrap();
        let pid = p.child.id() as i32;
        // SAFETY: signal 0 only checks that the process exists.
        assert_eq!(unsafe { libc::kill(pid, 0) }, 0, "it runs");
        let t = Instant::now();
        drop(p);
        assert!(
            t.elapsed() < Duration::from_secs(3),
            "SIGTERM ends sleep at once"
        );
        // Stopped and reaped: the pid no longer names our child.
        assert_ne!(
            unsafe { libc::kill(pid, 0) },
            0,
            "still running after the drop"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
