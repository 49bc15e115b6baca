//! `rtcd-bench cycle-cost`: where a plant's cycle spends its instructions, counted by valgrind's
//! callgrind (instruction counts, not time: the same on a loaded machine as on a quiet one).
//!
//! The tool starts itself again under `valgrind --tool=callgrind`, once per plant, as the
//! workload: the plant's task in lockstep (the daemon's own code on a virtual clock), warm-up
//! cycles uncounted, then the counted cycles inside `measured_cycles`, then the law alone,
//! evaluated as many times inside `law_alone_*`. Only those two functions are collected
//! (`--collect-atstart=no --toggle-collect`), so the simulated plant, the drive and the set-up
//! count for nothing outside the cycle. `callgrind_annotate --inclusive=yes` then gives the
//! cycle's inclusive count, divided by the counted cycles.
//!
//! As the daemon is shipped, the compiler inlines the cycle's phases into it: the count is the
//! daemon's cycle. Built with the `phase-split` feature the phases stay functions of their own,
//! and the tool gives each one's inclusive count too (the runner's `read_inputs`,
//! `check_inputs`, `run_law`, `limit`, `note_limited`, `step_lifecycle`, `publish`, `record`;
//! the SRMS arm's reference, `MuTip::reference`, taken out of its law); that cycle is larger by
//! the calls between the phases and what the compiler could not optimise across them.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

use rtcd::config::Config;
use rtcd::process::{EXIT_CONFIG, EXIT_SOFTWARE};
use rtcd::scheduler::CycleHooks;
use rtcd::tasks::conveyor::{ConveyorParams, ConveyorPlantLaw};
use rtcd::tasks::srms::build_law;
use rtcd::tasks::Task;
use rtcd_bench::config::World;
use rtcd_bench::lockstep::conveyor::ConveyorLockstep;
use rtcd_bench::lockstep::harness::Lockstep;
use rtcd_bench::lockstep::srms::SrmsLockstep;
use rtcd_control::mutip::{MuTip, Reference, SrmsMeasurement};

/// `rtcd-bench cycle-cost`.
#[derive(Debug, clap::Args)]
pub struct CycleCostArgs {
    /// Only this plant: "conveyor" or "srms" (default: both).
    #[arg(long)]
    plant: Option<String>,
    /// Cycles run before counting (default: 1000 for the conveyor, whose first workpiece is
    /// then tracked through the counted cycles; 3000 for the SRMS arm, its manoeuvre under
    /// way).
    #[arg(long)]
    warmup: Option<u64>,
    /// Cycles counted, and evaluations of the law alone.
    #[arg(long, default_value_t = 1000)]
    cycles: u64,
    /// Print the tables as JSON.
    #[arg(long)]
    json: bool,
    /// The daemon's configuration (default: the repository's config/rtcd.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The simulated world (default: the repository's config/bench.toml).
    #[arg(long)]
    world: Option<PathBuf>,
    /// Keep callgrind's files (callgrind-<plant>.out) in this folder (default: a temp folder,
    /// removed afterwards).
    #[arg(long)]
    keep: Option<PathBuf>,
    /// Run the counted workload of --plant and print its notes as JSON (what the tool runs
    /// under valgrind).
    #[arg(long, hide = true)]
    workload: bool,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Plant {
    Conveyor,
    Srms,
}

impl Plant {
    fn name(self) -> &'static str {
        match self {
            Plant::Conveyor => "conveyor",
            Plant::Srms => "srms",
        }
    }

    fn default_warmup(self) -> u64 {
        match self {
            Plant::Conveyor => 1000,
            Plant::Srms => 3000,
        }
    }
}

/// A row of the table: the phase and the functions whose inclusive counts make it (the first
/// name found of each group; `minus` taken off).
struct Phase {
    name: &'static str,
    plus: &'static [&'static str],
    minus: &'static [&'static str],
}

const RUNNER: &str = "rtcd::runner::Runner<L,S,C,R,D>::";
const CYCLE: &str = "<rtcd::runner::Runner<L,S,C,R,D> as rtcd::scheduler::Task>::cycle";
const REFERENCE: &str = "rtcd_control::mutip::MuTip::reference";

const PHASES: &[Phase] = &[
    Phase {
        name: "read",
        plus: &["read_inputs"],
        minus: &[],
    },
    Phase {
        name: "freshness and checks",
        plus: &["check_inputs"],
        minus: &[],
    },
    Phase {
        name: "law",
        plus: &["run_law"],
        minus: &[REFERENCE],
    },
    Phase {
        name: "reference trajectory",
        plus: &[REFERENCE],
        minus: &[],
    },
    Phase {
        name: "tracking measures",
        plus: &["note_limited"],
        minus: &[],
    },
    Phase {
        name: "safety (limit + lifecycle)",
        plus: &["limit", "step_lifecycle"],
        minus: &[],
    },
    Phase {
        name: "publish",
        plus: &["publish"],
        minus: &[],
    },
    Phase {
        name: "record",
        plus: &["record"],
        minus: &[],
    },
];

/// A function's full name: the runner's phases by their method name, the rest as given.
fn full_name(f: &str) -> String {
    if f.contains("::") {
        f.to_string()
    } else {
        format!("{RUNNER}{f}")
    }
}

/// One plant's counts, per cycle.
#[derive(Debug, serde::Serialize)]
struct PlantCost {
    plant: &'static str,
    warmup: u64,
    cycles: u64,
    /// The workload's notes: what the counted window held.
    window: serde_json::Value,
    /// (phase, instructions per cycle; None where its functions were not found).
    phases: Vec<(String, Option<f64>)>,
    /// The cycle's own code between the phases (the whole less the phases).
    between_phases: Option<f64>,
    cycle: f64,
    law: f64,
    law_what: String,
    ratio: f64,
    /// Whether this build keeps the phases apart (the `phase-split` feature).
    phase_split: bool,
}

pub fn run(a: &CycleCostArgs) -> i32 {
    let plants = match a.plant.as_deref() {
        None => vec![Plant::Conveyor, Plant::Srms],
        Some("conveyor") => vec![Plant::Conveyor],
        Some("srms") => vec![Plant::Srms],
        Some(other) => {
            eprintln!("rtcd-bench cycle-cost: --plant {other}: must be 'conveyor' or 'srms'");
            return EXIT_CONFIG;
        }
    };
    if a.cycles == 0 {
        eprintln!("rtcd-bench cycle-cost: --cycles must be at least 1");
        return EXIT_CONFIG;
    }
    if a.workload {
        if plants.len() != 1 {
            eprintln!("rtcd-bench cycle-cost --workload: needs --plant");
            return EXIT_CONFIG;
        }
        return workload(a, plants[0]);
    }
    let (dir, remove) = match &a.keep {
        Some(d) => (d.clone(), false),
        None => (
            std::env::temp_dir().join(format!("rtcd-cycle-cost-{}", std::process::id())),
            true,
        ),
    };
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("rtcd-bench cycle-cost: {}: {e}", dir.display());
        return rtcd::process::EXIT_CANTCREAT;
    }
    let mut costs = Vec::new();
    let mut code = 0;
    for p in plants {
        match count(a, p, &dir) {
            Ok(c) => costs.push(c),
            Err(e) => {
                eprintln!("rtcd-bench cycle-cost: {}: {e}", p.name());
                code = EXIT_SOFTWARE;
                break;
            }
        }
    }
    if remove {
        let _ = std::fs::remove_dir_all(&dir);
    }
    if a.json {
        let out = serde_json::json!({ "unit": "instructions (callgrind Ir)", "plants": costs });
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    } else {
        for c in &costs {
            print_table(c);
        }
    }
    code
}

fn print_table(c: &PlantCost) {
    println!(
        "{}: instructions per cycle (callgrind Ir), {} cycles counted after {} ({})",
        c.plant, c.cycles, c.warmup, c.window
    );
    if !c.phase_split {
        println!(
            "  the cycle as the daemon runs it, its phases inlined (built with --features \
             phase-split, the tool splits it by phase, at the cost of the calls between them)"
        );
    }
    println!("  {:<28} {:>12} {:>7}", "phase", "Ir/cycle", "share");
    let row = |name: &str, v: Option<f64>| match v {
        Some(v) => println!(
            "  {:<28} {:>12.0} {:>6.1}%",
            name,
            v,
            100.0 * v / c.cycle.max(1.0)
        ),
        None => println!("  {:<28} {:>12} {:>7}", name, "-", ""),
    };
    if c.phase_split {
        for (name, v) in &c.phases {
            row(name, *v);
        }
        row("between the phases", c.between_phases);
    }
    row("whole cycle", Some(c.cycle));
    println!(
        "  law alone ({}): {:.0} Ir per evaluation; cycle / law = {:.2}",
        c.law_what, c.law, c.ratio
    );
}

/// Runs the plant's workload under callgrind and reads the counts.
fn count(a: &CycleCostArgs, p: Plant, dir: &Path) -> Result<PlantCost, String> {
    let exe = std::env::current_exe().map_err(|e| format!("this program's path: {e}"))?;
    let out = dir.join(format!("callgrind-{}.out", p.name()));
    let warmup = a.warmup.unwrap_or(p.default_warmup());
    let mut cmd = Command::new("valgrind");
    cmd.arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out.display()))
        .args([
            "--collect-atstart=no",
            "--toggle-collect=rtcd_bench::cycle_cost::measured_cycles*",
            "--toggle-collect=rtcd_bench::cycle_cost::law_alone_*",
        ])
        .arg(&exe)
        .args(["cycle-cost", "--workload", "--plant", p.name()])
        .arg(format!("--warmup={warmup}"))
        .arg(format!("--cycles={}", a.cycles));
    if let Some(c) = &a.config {
        cmd.arg("--config").arg(c);
    }
    if let Some(w) = &a.world {
        cmd.arg("--world").arg(w);
    }
    let run = cmd
        .output()
        .map_err(|e| format!("valgrind: {e} (is valgrind installed?)"))?;
    if !run.status.success() {
        return Err(format!(
            "the workload under valgrind failed ({}):\n{}",
            run.status,
            String::from_utf8_lossy(&run.stderr)
        ));
    }
    let window: serde_json::Value =
        serde_json::from_slice(&run.stdout).map_err(|e| format!("the workload's notes: {e}"))?;
    let ann = Command::new("callgrind_annotate")
        .args(["--inclusive=yes", "--threshold=100"])
        .arg(&out)
        .output()
        .map_err(|e| format!("callgrind_annotate: {e}"))?;
    if !ann.status.success() {
        return Err(format!(
            "callgrind_annotate failed: {}",
            String::from_utf8_lossy(&ann.stderr)
        ));
    }
    let incl = inclusive_counts(&String::from_utf8_lossy(&ann.stdout));
    let n = a.cycles as f64;
    let get = |f: &str| incl.get(&full_name(f)).map(|v| *v as f64 / n);
    let cycle = get(CYCLE).ok_or("no count for the task's cycle (a build without symbols?)")?;
    let phases: Vec<(String, Option<f64>)> = PHASES
        .iter()
        .filter(|ph| p == Plant::Srms || !ph.plus.contains(&REFERENCE))
        .map(|ph| {
            let plus: Option<Vec<f64>> = ph.plus.iter().map(|f| get(f)).collect();
            let minus: f64 = ph.minus.iter().filter_map(|f| get(f)).sum();
            (
                ph.name.to_string(),
                plus.map(|v| v.iter().sum::<f64>() - minus),
            )
        })
        .collect();
    // A phase not found (an empty hook the linker folded away) counts in the cycle's own code.
    let split = cfg!(feature = "phase-split");
    let known: Option<f64> = split.then(|| phases.iter().filter_map(|(_, v)| *v).sum());
    // The workload names the law it evaluated alone (the conveyor's is the configured one).
    let law_what = window
        .get("law")
        .and_then(Value::as_str)
        .unwrap_or("the law")
        .to_string();
    let law_fn = match p {
        Plant::Conveyor => "rtcd_bench::cycle_cost::law_alone_conveyor",
        Plant::Srms => "rtcd_bench::cycle_cost::law_alone_srms",
    };
    let law = get(law_fn).ok_or("no count for the law alone")?;
    Ok(PlantCost {
        plant: p.name(),
        warmup,
        cycles: a.cycles,
        window,
        phases,
        between_phases: known.map(|k| cycle - k),
        cycle,
        law,
        law_what,
        ratio: cycle / law,
        phase_split: split,
    })
}

/// Inclusive counts by function name from `callgrind_annotate --inclusive=yes`: the lines that
/// name the function's object file (`[/path/exe]`), which count the whole function. The lines
/// without one list the parts of it inlined from other files again, already counted.
fn inclusive_counts(text: &str) -> std::collections::HashMap<String, u64> {
    let mut m = std::collections::HashMap::new();
    for line in text.lines() {
        let line = line.trim_start();
        let Some((num, rest)) = line.split_once(' ') else {
            continue;
        };
        let Ok(ir) = num.replace(',', "").parse::<u64>() else {
            continue;
        };
        // "(12.34%)  file:function [object]"
        let rest = rest.trim_start();
        let rest = match rest.strip_prefix('(') {
            Some(r) => r.split_once(')').map_or(r, |(_, after)| after).trim_start(),
            None => rest,
        };
        let Some((_file, func)) = rest.split_once(':') else {
            continue;
        };
        let Some(func) = func
            .strip_suffix(']')
            .and_then(|f| f.rfind(" [").map(|i| &f[..i]))
        else {
            continue;
        };
        *m.entry(without_hash(func.trim()).to_string()).or_insert(0) += ir;
    }
    m
}

/// A symbol's name without the hash of Rust's legacy mangling (`::h0123456789abcdef`).
fn without_hash(f: &str) -> &str {
    match f.rsplit_once("::h") {
        Some((name, h)) if h.len() == 16 && h.bytes().all(|b| b.is_ascii_hexdigit()) => name,
        _ => f,
    }
}

fn load(a: &CycleCostArgs) -> Result<(Config, World), String> {
    let cfg = match &a.config {
        Some(p) => Config::load(p),
        None => Config::parse(rtcd::config::EXAMPLE),
    }
    .map_err(|e| e.to_string())?;
    let world = World::load_or_example(a.world.as_deref()).map_err(|e| e.to_string())?;
    Ok((cfg, world))
}

/// The counted workload (under valgrind): prints what the window held, as JSON.
fn workload(a: &CycleCostArgs, p: Plant) -> i32 {
    let (cfg, world) = match load(a) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("rtcd-bench cycle-cost: {e}");
            return EXIT_CONFIG;
        }
    };
    let warmup = a.warmup.unwrap_or(p.default_warmup());
    let notes = match p {
        Plant::Conveyor => conveyor_workload(&cfg, &world, warmup, a.cycles),
        Plant::Srms => srms_workload(&cfg, &world, warmup, a.cycles),
    };
    match notes {
        Ok(n) => {
            println!("{n}");
            0
        }
        Err(e) => {
            eprintln!("rtcd-bench cycle-cost: {e}");
            EXIT_CONFIG
        }
    }
}

/// The counted cycles (callgrind collects inside this function only, with the law alone).
#[inline(never)]
fn measured_cycles<T: Task, H: CycleHooks>(ls: &mut Lockstep<T, H>, cycles: u64) {
    ls.run(cycles);
}

/// Runs `warmup` cycles, drains the telemetry, counts `cycles`; returns the lifecycle states
/// and plant modes of the counted cycles.
fn run_window<T: Task, H: CycleHooks>(
    ls: &mut Lockstep<T, H>,
    warmup: u64,
    cycles: u64,
) -> Result<serde_json::Value, String> {
    let mut rx = ls.take_telemetry().ok_or("the telemetry was taken")?;
    ls.run(warmup);
    while rx.pop().is_some() {}
    measured_cycles(ls, cycles);
    let mut states = std::collections::BTreeMap::<u8, u64>::new();
    let mut modes = std::collections::BTreeMap::<u8, u64>::new();
    while let Some(r) = rx.pop() {
        *states.entry(r.state).or_default() += 1;
        *modes.entry(r.mode).or_default() += 1;
    }
    let name =
        |s: &u8| rtcd::lifecycle::State::from_u8(*s).map_or(format!("{s}"), |s| format!("{s:?}"));
    Ok(serde_json::json!({
        "states": states.iter().map(|(s, n)| (name(s), *n)).collect::<std::collections::BTreeMap<_, _>>(),
        "modes": modes.iter().map(|(m, n)| (m.to_string(), *n)).collect::<std::collections::BTreeMap<_, _>>(),
    }))
}

/// Room in the telemetry ring for every record of the warm-up or of the counted cycles.
fn ring_for(warmup: u64, cycles: u64) -> usize {
    (warmup.max(cycles) + 16) as usize
}

fn conveyor_workload(cfg: &Config, w: &World, warmup: u64, cycles: u64) -> Result<Value, String> {
    let ls = ConveyorLockstep::new(cfg, w, ring_for(warmup, cycles));
    let mut ls = ls.map_err(|e| e.to_string())?;
    let window = run_window(&mut ls, warmup, cycles)?;
    // The law alone on a belt and table in motion, the sensor in range: the task's own
    // estimator update and tracking law, on a law built from the same parameters.
    let p = ConveyorParams::from_config(cfg).map_err(|e| e.to_string())?;
    let dt_s = p.period_ns as f64 * 1e-9;
    let range = p.limits.sensor_range_m;
    let inputs: Vec<(i64, i64, f64)> = (0..cycles as i64)
        .map(|k| {
            let belt = (k as f64 * 0.2 * dt_s / p.encoders.belt_count_m) as i64;
            let table = (k as f64 * 0.19 * dt_s / p.encoders.table_count_m) as i64;
            let e = range * 0.5 * ((k % 200) as f64 / 200.0 - 0.5);
            (belt, table, e)
        })
        .collect();
    let mut law = ConveyorPlantLaw::new(p).map_err(|e| e.to_string())?;
    let acc = law_alone_conveyor(&mut law, &inputs, dt_s);
    let what = format!("predictive estimator update + {}", law.tracking_law());
    Ok(serde_json::json!({ "window": window, "law": what, "law_checksum": acc }))
}

/// The conveyor's law alone, once per input: the estimator's update and the tracking law.
#[inline(never)]
fn law_alone_conveyor(law: &mut ConveyorPlantLaw, inputs: &[(i64, i64, f64)], dt_s: f64) -> f64 {
    let mut acc = 0.0;
    for &(belt, table, rel_e) in inputs {
        let (belt, table, rel_e) = std::hint::black_box((belt, table, rel_e));
        acc += law.law_alone(belt, table, rel_e, dt_s);
    }
    std::hint::black_box(acc)
}

fn srms_workload(cfg: &Config, w: &World, warmup: u64, cycles: u64) -> Result<Value, String> {
    let mut ls = SrmsLockstep::new(cfg, w, ring_for(warmup, cycles)).map_err(|e| e.to_string())?;
    let window = run_window(&mut ls, warmup, cycles)?;
    // The law alone where the window left the arm: its sample, the reference of its clock.
    let s = ls.sim.arm.sample(0);
    let m = SrmsMeasurement {
        theta_rad: s.theta_rad,
        theta_dot_rad_s: s.theta_dot_rad_s,
        rho: s.ee_pose_m_rad,
        rho_dot: s.ee_rate_m_s_rad_s,
        q_e: s.elastic_m_rad,
    };
    let law = build_law(cfg).map_err(|e| e.to_string())?;
    let r = law.reference(ls.task.clock().s, 1.0, 0.0);
    let acc = law_alone_srms(&law, &r, &m, cycles);
    Ok(serde_json::json!({
        "window": window,
        "trajectory_s": ls.task.clock().s,
        "law": "mu-tip law MuTip::outer_torque_to",
        "law_checksum": acc,
    }))
}

/// The SRMS law alone, `n` times: the mu-tip torque towards `r` for `m` (what the drives do
/// not run).
#[inline(never)]
fn law_alone_srms(law: &MuTip, r: &Reference, m: &SrmsMeasurement, n: u64) -> f64 {
    let mut acc = 0.0;
    for _ in 0..n {
        let tau = law.outer_torque_to(std::hint::black_box(r), std::hint::black_box(m));
        acc += std::hint::black_box(tau)[0];
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inclusive_counts_read_callgrind_annotate_and_skip_the_inlined_parts() {
        let text = "\
--------------------------------------------------------------------------------
Ir
--------------------------------------------------------------------------------
12,345 (100.0%)  PROGRAM TOTALS

--------------------------------------------------------------------------------
Ir                file:function
--------------------------------------------------------------------------------
10,000 (81.00%)  ???:rtcd_bench::cycle_cost::measured_cycles [/x/rtcd-bench]
 2,000 (16.20%)  daemon/src/runner/mod.rs:<rtcd::runner::Runner<L,S,C,R,D> as rtcd::scheduler::Task>::cycle [/x/rtcd-bench]
   500 ( 4.05%)  hal/src/inproc.rs:<rtcd::runner::Runner<L,S,C,R,D> as rtcd::scheduler::Task>::cycle
";
        let m = inclusive_counts(text);
        assert_eq!(m[CYCLE], 2000);
        assert_eq!(m["rtcd_bench::cycle_cost::measured_cycles"], 10_000);
        assert!(!m.contains_key("PROGRAM TOTALS"));
        assert_eq!(without_hash("a::b::h0123456789abcdef"), "a::b");
        assert_eq!(without_hash("a::hello"), "a::hello");
        assert_eq!(full_name("publish"), format!("{RUNNER}publish"));
        assert_eq!(full_name(REFERENCE), REFERENCE);
    }
}
