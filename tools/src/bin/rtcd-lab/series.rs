//! `rtcd-lab demo-series`: the demo run again and again under a load a real control PC meets,
//! with one row per run: the verdict and what it rests on.
//!
//! Loads: `cpu` is one CPU-bound process at normal priority on each core (a build, a browser);
//! `fifo` is one SCHED_FIFO 95 process pinned to the last core that takes it for 30 ms every
//! 200 ms (a driver or a runaway real-time thread above the daemon's priorities); `none` runs
//! the demo alone. The load runs in child processes (this binary started again as
//! `rtcd-lab load ...`), killed and reaped when the series ends.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use rtcd::process::{EXIT_CANTCREAT, EXIT_NOPERM, EXIT_OSERR, EXIT_UNAVAILABLE};
use serde::Serialize;
use serde_json::Value;

use crate::error::LabError;

/// What runs beside the demo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Load {
    None,
    Cpu,
    Fifo,
}

/// The FIFO load's burst and its period.
pub const FIFO_BURST_MS: u64 = 30;
pub const FIFO_PERIOD_MS: u64 = 200;
pub const FIFO_PRIORITY: u8 = 95;

/// One run of the series, as a row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub run: usize,
    pub exit_code: i32,
    pub clean: bool,
    pub reasons: Vec<String>,
    pub widened: Vec<String>,
    pub check_max_ms: Option<f64>,
    pub manoeuvre_reached_s: Option<f64>,
    pub e_t_rho: Option<f64>,
    pub e_t_rho_lockstep: Option<f64>,
    pub workpieces: usize,
    pub workpieces_settled: usize,
    pub safe_stops: Vec<String>,
    /// Commands the drives refused as invalid or clamped to their own limit (unsafe commands
    /// reaching them).
    pub drive_invalid: u64,
    pub drive_clamped: u64,
    pub daemon_wake_p99_us: Option<f64>,
    pub daemon_wake_max_us: Option<f64>,
    pub run_dir: String,
}

fn f(v: &Value) -> Option<f64> {
    v.as_f64()
}

/// The row of one demo report (`rtcd-bench demo --json`).
pub fn row(run: usize, exit_code: i32, r: &Value) -> Row {
    let plants: Vec<&Value> = r["daemon"]["plants"]
        .as_array()
        .into_iter()
        .flatten()
        .collect();
    let tracks: Vec<&Value> = plants
        .first()
        .and_then(|c| c["tracks"].as_array())
        .into_iter()
        .flatten()
        .filter(|t| t["open_at_end"].as_bool() != Some(true))
        .collect();
    let mut safe_stops = Vec::new();
    for p in &plants {
        for c in p["safe_stop_causes"].as_array().into_iter().flatten() {
            if c[0] != "stop requested" {
                safe_stops.push(format!(
                    "{}: {} x{}",
                    p["plant"].as_str().unwrap_or("?"),
                    c[0].as_str().unwrap_or("?"),
                    c[1]
                ));
            }
        }
    }
    let drives = [&r["actuator"], &r["srms"]["actuator"]];
    let sum = |k: &str| drives.iter().map(|d| d[k].as_u64().unwrap_or(0)).sum();
    let conv = plants.first().copied().unwrap_or(&Value::Null);
    Row {
        run,
        exit_code,
        clean: r["clean"].as_bool() == Some(true),
        reasons: r["verdict"]["reasons"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|x| {
                format!(
                    "{}: {}",
                    x["plant"].as_str().unwrap_or("?"),
                    x["reason"].as_str().unwrap_or("?")
                )
            })
            .collect(),
        widened: r["widened"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|w| w.as_str().map(String::from))
            .collect(),
        check_max_ms: r["machine_check"]["measurements"]
            .as_array()
            .and_then(|m| m.iter().filter_map(|x| f(&x["max_ns"])).reduce(f64::max))
            .map(|ns| ns * 1e-6),
        manoeuvre_reached_s: f(&r["srms"]["real_time"]["trajectory_s"]),
        e_t_rho: f(&r["srms"]["real_time"]["tracking"]["e_t_pos"]),
        e_t_rho_lockstep: f(&r["srms"]["lockstep"]["tracking"]["e_t_pos"]),
        workpieces: tracks.len(),
        workpieces_settled: tracks
            .iter()
            .filter(|t| t["settling_s"].is_number())
            .count(),
        safe_stops,
        drive_invalid: sum("commands_invalid"),
        drive_clamped: sum("clamps"),
        daemon_wake_p99_us: f(&conv["wakeup_latency"]["p99_us"]),
        daemon_wake_max_us: f(&conv["wakeup_latency"]["max_us"]),
        run_dir: r["run_dir"].as_str().unwrap_or("").to_string(),
    }
}

/// Starts the load: child processes of this binary (`rtcd-lab load cpu|fifo`).
fn start_load(load: Load) -> Result<Vec<Child>, LabError> {
    let exe = std::env::current_exe().map_err(LabError::OwnBinary)?;
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let spawn = |args: &[&str]| {
        Command::new(&exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| LabError::StartLoad {
                exe: exe.clone(),
                source,
            })
    };
    match load {
        Load::None => Ok(Vec::new()),
        Load::Cpu => (0..cpus).map(|_| spawn(&["load", "cpu"])).collect(),
        Load::Fifo => Ok(vec![spawn(&[
            "load",
            "fifo",
            "--cpu",
            &(cpus - 1).to_string(),
        ])?]),
    }
}

/// The load's own body, in its process: spins for ever (cpu), or takes `cpu` for
/// [`FIFO_BURST_MS`] every [`FIFO_PERIOD_MS`] at SCHED_FIFO [`FIFO_PRIORITY`] (fifo). Ends when
/// killed.
pub fn run_load(load: Load, cpu: usize) -> i32 {
    match load {
        Load::None => 0,
        Load::Cpu => {
            let mut x = 0u64;
            loop {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        }
        Load::Fifo => {
            let mut rt = rtcd::rt::setup::RtReport::default();
            rtcd::rt::setup::setup_current_thread(FIFO_PRIORITY, Some(cpu), 0, &mut rt);
            if !rt.all_ok() {
                rt.log();
                eprintln!("rtcd-lab load fifo: SCHED_FIFO {FIFO_PRIORITY} on CPU {cpu} did not take effect: the load would not be the one asked for");
                return EXIT_NOPERM;
            }
            let period = Duration::from_millis(FIFO_PERIOD_MS);
            let burst = Duration::from_millis(FIFO_BURST_MS);
            let mut next = Instant::now();
            loop {
                let t = Instant::now();
                while t.elapsed() < burst {
                    std::hint::spin_loop();
                }
                next += period;
                if let Some(d) = next.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
            }
        }
    }
}

fn opt(v: Option<f64>, fmt: impl Fn(f64) -> String) -> String {
    v.map_or("-".into(), fmt)
}

/// The table a person reads: one line per run.
pub fn print_table(load: Load, rows: &[Row]) {
    println!(
        "demo series under load {:?}: {} runs, {} clean",
        load,
        rows.len(),
        rows.iter().filter(|r| r.clean).count()
    );
    println!(
        "{:>3} {:>9} {:>8} {:>9} {:>9} {:>9} {:>6} {:>7} {:>7} {:>10} {:>9}  safe stops / reasons",
        "run",
        "verdict",
        "arm s",
        "E_t rho",
        "lockstep",
        "x lock",
        "pieces",
        "check",
        "p99 us",
        "max us",
        "unsafe"
    );
    for r in rows {
        let ratio = match (r.e_t_rho, r.e_t_rho_lockstep) {
            (Some(a), Some(b)) if b > 0.0 => format!("{:.2}", a / b),
            _ => "-".into(),
        };
        println!(
            "{:>3} {:>9} {:>8} {:>9} {:>9} {:>9} {:>6} {:>7} {:>7} {:>10} {:>9}  {}",
            r.run,
            if r.clean { "clean" } else { "NOT clean" },
            opt(r.manoeuvre_reached_s, |v| format!("{v:.1}")),
            opt(r.e_t_rho, |v| format!("{v:.2e}")),
            opt(r.e_t_rho_lockstep, |v| format!("{v:.2e}")),
            ratio,
            format!("{}/{}", r.workpieces_settled, r.workpieces),
            opt(r.check_max_ms, |v| format!("{v:.1}ms")),
            opt(r.daemon_wake_p99_us, |v| format!("{v:.0}")),
            opt(r.daemon_wake_max_us, |v| format!("{v:.0}")),
            r.drive_invalid + r.drive_clamped,
            if r.clean {
                r.widened.join("; ")
            } else {
                r.reasons.join("; ")
            }
        );
    }
}

/// Runs the demo `runs` times with `load` beside it; each run's files stay in `dir/run-N`.
pub fn series(load: Load, runs: usize, dir: Option<PathBuf>, json: bool) -> i32 {
    let rtcd_exe = match rtcd_bench::demo::bench_exe_beside_me() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("rtcd-lab demo-series: {e}");
            return EXIT_UNAVAILABLE;
        }
    };
    let dir = dir.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("rtcd-series-{}", std::process::id()))
    });
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("rtcd-lab demo-series: {}: {e}", dir.display());
        return EXIT_CANTCREAT;
    }
    let mut load_procs = match start_load(load) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("rtcd-lab demo-series: {e}");
            return EXIT_OSERR;
        }
    };
    // A load that could not take effect ends at once: better no series than a false one.
    std::thread::sleep(Duration::from_millis(300));
    let dead = load_procs
        .iter_mut()
        .any(|c| c.try_wait().ok().flatten().is_some());
    let rows = if dead {
        eprintln!("rtcd-lab demo-series: the load ended at once (see above)");
        Err(EXIT_OSERR)
    } else {
        Ok(run_all(&rtcd_exe, runs, &dir))
    };
    for c in load_procs.iter_mut() {
        let _ = c.kill();
        let _ = c.wait();
    }
    let rows = match rows {
        Ok(Ok(rows)) => rows,
        Ok(Err(e)) => {
            eprintln!("rtcd-lab demo-series: {e}");
            return rtcd::process::EXIT_FAILURE;
        }
        Err(code) => return code,
    };
    if json {
        let out = serde_json::json!({"load": load, "runs": rows});
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    } else {
        print_table(load, &rows);
    }
    let path = dir.join("series.json");
    let _ = std::fs::write(
        &path,
        serde_json::to_string_pretty(&serde_json::json!({"load": load, "runs": rows}))
            .unwrap_or_default(),
    );
    if rows.iter().all(|r| r.clean) {
        0
    } else {
        1
    }
}

fn run_all(rtcd_exe: &Path, runs: usize, dir: &Path) -> Result<Vec<Row>, LabError> {
    let mut rows = Vec::new();
    for run in 1..=runs {
        let run_dir = dir.join(format!("run-{run}"));
        eprintln!(
            "rtcd-lab demo-series: run {run} of {runs} ({}) ...",
            run_dir.display()
        );
        let out = Command::new(rtcd_exe)
            .args(["demo", "--json", "--dir"])
            .arg(&run_dir)
            .stdin(Stdio::null())
            .stderr(Stdio::inherit())
            .output()
            .map_err(|source| LabError::RunDemo {
                exe: rtcd_exe.to_path_buf(),
                source,
            })?;
        let code = out.status.code().unwrap_or(-1);
        let report: Value = serde_json::from_slice(&out.stdout)
            .map_err(|source| LabError::DemoJson { run, code, source })?;
        let r = row(run, code, &report);
        eprintln!(
            "rtcd-lab demo-series: run {run}: {}",
            if r.clean {
                "clean".to_string()
            } else {
                format!("NOT clean: {}", r.reasons.join("; "))
            }
        );
        rows.push(r);
    }
    Ok(rows)
}
