//! `rtcd-bench check-machine`: does this PC meet the configured plants' timing budgets?
//!
//! For each servo rate of the enabled plants a thread at the task's SCHED_FIFO priority sleeps to
//! absolute deadlines, as the daemon's ticker does, and its wake-up latency is recorded
//! ([`wakeup`]); cyclictest runs beside it when installed. What the kernel says about real-time
//! fitness is read from /proc and /sys ([`probe`]).
//!
//! The budgets come from the configuration: a sensor sample is stale after
//! `stale_after_periods` periods, the drive latches after `freshness_periods`, and a drive is
//! missing after `actuator_timeout_ms`. Each budget spans two wake-ups that may both be late: a
//! sample's age at use is the plant's lateness in sending it plus the daemon's in reading it; the
//! gap between two commands at a drive is the daemon's lateness plus the drive's in taking them.
//! So a budget covers the machine when `budget > period + 2 measured`: with the measured p99.9
//! it covers normal operation, with the maximum the worst seen. The daemon never changes a budget itself; [`widen_to_cover`] is for
//! the demo, which runs on whatever machine it is given.

pub mod probe;
pub mod wakeup;

use std::fmt;
use std::io::{IsTerminal, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::cyclictest;
use probe::{format_cpu_list, KernelFacts};
use rtcd::config::{Config, ConfigError, TaskConfig, DEFAULT_PATH, EXAMPLE};
use rtcd::process::{EXIT_CONFIG, EXIT_SOFTWARE, EXIT_USAGE};
use wakeup::{RateMeasurement, RatePlan};

/// What [`check`] does.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckOptions {
    /// How long the measurement runs, s (all rates at once: the check takes this long).
    pub seconds: f64,
    /// Run cyclictest beside each rate when it is installed.
    pub with_cyclictest: bool,
    /// A progress line on stderr, when stderr is a terminal.
    pub progress: bool,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            seconds: 5.0,
            with_cyclictest: true,
            progress: false,
        }
    }
}

/// The margin the suggested and widened budgets keep over `period + 2 max`.
pub const MARGIN: f64 = 1.5;

/// Steal time above this share of the CPU time is the host's oversubscription, %.
pub const STEAL_ADVICE_PCT: f64 = 1.0;

/// Idle states with a longer exit latency than this are worth disabling, us.
pub const IDLE_ADVICE_US: u64 = 10;

/// The largest values `Config::validate` accepts for the widened keys.
const MAX_STALE_PERIODS: u64 = 10_000;
const MAX_FRESHNESS_PERIODS: u64 = 1_000;
const MAX_ACTUATOR_TIMEOUT_MS: u64 = 60_000;

/// The unit of a budget's configured value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BudgetUnit {
    /// Periods of the plant's task.
    Periods,
    /// Milliseconds.
    Ms,
}

/// One timing budget of a plant against the measured wake-up latency at its rate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Budget {
    /// The configuration key, e.g. "srms.task.stale_after_periods".
    pub key: String,
    pub value: u32,
    pub unit: BudgetUnit,
    pub budget_ns: u64,
    /// budget > period + 2 p99.9: covers normal operation.
    pub covers_p999: bool,
    /// budget > period + 2 max: covers the worst wake-up seen.
    pub covers_max: bool,
    /// The smallest value whose budget is at least MARGIN times (period + 2 max).
    pub needed: u32,
}

/// One plant's budgets and the measurement at its rate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantVerdict {
    pub plant: String,
    pub rate_hz: f64,
    pub period_ns: u64,
    /// Wake-ups measured at this rate (0: nothing measured, nothing covered).
    pub wakeups: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    pub budgets: Vec<Budget>,
}

impl PlantVerdict {
    /// Every budget covers the worst wake-up seen.
    pub fn covers_max(&self) -> bool {
        self.wakeups > 0 && self.budgets.iter().all(|b| b.covers_max)
    }
}

/// The whole check: the machine's facts, the measurements, the verdict per plant, the advice.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MachineReport {
    /// Which configuration was checked (set by the command line; None from [`check`]).
    pub config: Option<String>,
    pub seconds: f64,
    pub facts: KernelFacts,
    /// One a distinct servo rate.
    pub measurements: Vec<RateMeasurement>,
    /// Why cyclictest did not run beside the measurement (None: it did).
    pub cyclictest_note: Option<String>,
    pub plants: Vec<PlantVerdict>,
    /// Plants that were not measured, and why.
    pub not_measured: Vec<String>,
    /// What would make this machine better for real-time work, most important first.
    pub advice: Vec<String>,
    /// [`MachineReport::covers_all`] when the check ended.
    pub covered: bool,
}

impl MachineReport {
    /// Every plant's budgets cover the worst wake-up seen at its rate.
    pub fn covers_all(&self) -> bool {
        !self.plants.is_empty() && self.plants.iter().all(PlantVerdict::covers_max)
    }

    /// The text form on stdout.
    pub fn print(&self) {
        let mut out = std::io::stdout().lock();
        let _ = out.write_all(self.render().as_bytes());
    }

    /// The text form: a short table read in one screen.
    pub fn render(&self) -> String {
        let mut s = String::new();
        let w = &mut s;
        let f = &self.facts;
        let rates: Vec<String> = self
            .measurements
            .iter()
            .map(|m| format!("{} Hz", m.rate_hz))
            .collect();
        line(
            w,
            format!(
                "rtcd-bench check-machine: {:.1} s at {}; config: {}",
                self.seconds,
                rates.join(" and "),
                self.config.as_deref().unwrap_or("given by the caller")
            ),
        );
        line(
            w,
            format!(
                "machine   {} CPUs, {}",
                f.cpus_online.len(),
                f.virtualisation.describe()
            ),
        );
        line(
            w,
            format!(
                "kernel    {} ({}){}",
                f.kernel.release,
                f.kernel.preempt_model,
                if f.kernel.preempt_rt {
                    ""
                } else {
                    ": not PREEMPT_RT"
                }
            ),
        );
        line(
            w,
            match &f.cmdline {
                Some(c) => format!(
                    "cmdline   isolcpus {}, nohz_full {}, rcu_nocbs {}",
                    c.isolcpus.as_deref().unwrap_or("-"),
                    c.nohz_full.as_deref().unwrap_or("-"),
                    c.rcu_nocbs.as_deref().unwrap_or("-")
                ),
                None => "cmdline   not exposed".into(),
            },
        );
        let throttle = match (f.rt_throttle.on(), f.rt_throttle.runtime_us) {
            (Some(true), Some(r)) => format!(
                "RT throttling on ({r} of {} us)",
                f.rt_throttle.period_us.unwrap_or(0)
            ),
            (Some(false), _) => "RT throttling off".into(),
            _ => "RT throttling not exposed".into(),
        };
        line(w, format!("sched     {throttle}"));
        let l = &f.limits;
        line(
            w,
            format!(
                "limits    RLIMIT_RTPRIO {} (CAP_SYS_NICE {}), RLIMIT_MEMLOCK {} (CAP_IPC_LOCK {})",
                l.rtprio.map_or("unlimited".into(), |v| v.to_string()),
                yes_no(l.cap_sys_nice),
                l.memlock_bytes
                    .map_or("unlimited".into(), |v| format!("{} KiB", v / 1024)),
                yes_no(l.cap_ipc_lock)
            ),
        );
        line(w, format!("cpufreq   {}", governors_text(f)));
        let states: Vec<String> = f
            .idle_states
            .iter()
            .map(|st| {
                format!(
                    "{} {}{}",
                    st.name,
                    st.latency_us.map_or("?".into(), |v| format!("{v} us")),
                    if st.disabled == Some(true) {
                        " (disabled)"
                    } else {
                        ""
                    }
                )
            })
            .collect();
        line(
            w,
            format!(
                "idle      driver {}; states {}",
                f.idle_driver.as_deref().unwrap_or("not exposed"),
                if states.is_empty() {
                    "not exposed".into()
                } else {
                    states.join(", ")
                }
            ),
        );
        line(
            w,
            format!(
                "other     SMT {}; steal {}; IRQs {}",
                match f.smt_active {
                    Some(true) => "on",
                    Some(false) => "off",
                    None => "not exposed",
                },
                f.steal_pct
                    .map_or("not exposed".into(), |v| format!("{v:.1} %")),
                match &f.irq {
                    Some(i) => format!(
                        "{} of {} may interrupt every CPU, {} are kept off the tasks' CPUs",
                        i.all_cpus,
                        i.irqs,
                        i.irqs - i.on_task_cpus
                    ),
                    None => "not exposed".into(),
                }
            ),
        );
        line(w, String::new());
        line(w, "wake-up latency (wake-up - deadline):".into());
        line(
            w,
            format!(
                "  {:<9} {:<14} {:>4} {:>4} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9}",
                "rate",
                "plants",
                "prio",
                "fifo",
                "wake-ups",
                "p50",
                "p99",
                "p99.9",
                "max",
                ">1 period"
            ),
        );
        for m in &self.measurements {
            let p = &m.latency;
            line(
                w,
                format!(
                    "  {:<9} {:<14} {:>4} {:>4} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9}",
                    format!("{} Hz", m.rate_hz),
                    m.plants.join(","),
                    m.priority,
                    if m.sched_fifo { "yes" } else { "no" },
                    m.wakeups,
                    fmt_ns((p.p50_us * 1e3) as u64),
                    fmt_ns((p.p99_us * 1e3) as u64),
                    fmt_ns(m.p999_ns),
                    fmt_ns(m.max_ns),
                    m.later_than_period
                ),
            );
            if !m.sched_fifo {
                line(
                    w,
                    format!(
                        "    at normal priority: {}",
                        m.setup_failures.first().map_or("", String::as_str)
                    ),
                );
            }
            if let Some(ct) = &m.cyclictest {
                match (&ct.figures, &ct.ratio) {
                    (Some(c), Some(r)) => {
                        line(
                            w,
                            format!(
                                "  {:<24} {:>4} {:>4} {:>8} {:>8} {:>8} {:>8} {:>8}",
                                format!(
                                    "  cyclictest{}",
                                    ct.cpu.map_or(String::new(), |c| format!(", CPU {c}"))
                                ),
                                m.priority,
                                "",
                                c.samples,
                                fmt_ns((c.p50_us * 1e3) as u64),
                                fmt_ns((c.p99_us * 1e3) as u64),
                                fmt_ns((c.p999_us * 1e3) as u64),
                                fmt_ns((c.max_us * 1e3) as u64),
                            ),
                        );
                        line(
                            w,
                            format!(
                                "  {:<43} {:>8} {:>8} {:>8} {:>8}",
                                "  ours / cyclictest",
                                format!("x{:.2}", r.p50),
                                format!("x{:.2}", r.p99),
                                format!("x{:.2}", r.p999),
                                format!("x{:.2}", r.max),
                            ),
                        );
                    }
                    _ => line(
                        w,
                        format!(
                            "    cyclictest: {}",
                            ct.error.as_deref().unwrap_or("no figures")
                        ),
                    ),
                }
            }
        }
        if let Some(note) = &self.cyclictest_note {
            line(w, format!("  cyclictest: {note}"));
        }
        line(w, String::new());
        line(
            w,
            "budgets (covered when budget > period + 2 x wake-up latency: two processes wake for each):".into(),
        );
        line(
            w,
            format!(
                "  {:<9} {:<27} {:>12} {:>9}  {:<6} max",
                "plant", "key", "value", "budget", "p99.9"
            ),
        );
        for v in &self.plants {
            for b in &v.budgets {
                let key = b
                    .key
                    .strip_prefix(&format!("{}.", v.plant))
                    .unwrap_or(&b.key);
                let max = if b.covers_max {
                    "yes".to_string()
                } else {
                    format!("no: needs {}", b.needed)
                };
                line(
                    w,
                    format!(
                        "  {:<9} {:<27} {:>12} {:>9}  {:<6} {max}",
                        v.plant,
                        key,
                        format!("{} {}", b.value, unit_text(b.unit)),
                        fmt_ns(b.budget_ns),
                        if b.covers_p999 { "yes" } else { "no" },
                    ),
                );
            }
        }
        for n in &self.not_measured {
            line(w, format!("  {n}"));
        }
        line(w, String::new());
        if self.covers_all() {
            line(
                w,
                "verdict: covered: every budget covers the worst wake-up seen".into(),
            );
        } else {
            line(
                w,
                "verdict: NOT covered: a budget does not cover the worst wake-up seen".into(),
            );
            for v in self.plants.iter().filter(|v| !v.covers_max()) {
                if v.wakeups == 0 {
                    line(
                        w,
                        format!(
                            "  {}: no wake-up measured at {} Hz: run it longer (--seconds)",
                            v.plant, v.rate_hz
                        ),
                    );
                    continue;
                }
                let changes: Vec<String> = v
                    .budgets
                    .iter()
                    .filter(|b| !b.covers_max)
                    .map(|b| format!("{} = {}", b.key, b.needed))
                    .collect();
                line(
                    w,
                    format!(
                        "  {}: max wake-up {} at {} Hz; to cover it with margin {MARGIN}: {}",
                        v.plant,
                        fmt_ns(v.max_ns),
                        v.rate_hz,
                        changes.join(", ")
                    ),
                );
            }
        }
        if !self.advice.is_empty() {
            line(w, "machine side:".into());
            for a in &self.advice {
                line(w, format!("  - {a}"));
            }
        }
        s
    }
}

fn line(w: &mut String, text: String) {
    w.push_str(&text);
    w.push('\n');
}

fn yes_no(v: Option<bool>) -> &'static str {
    match v {
        Some(true) => "yes",
        Some(false) => "no",
        None => "not exposed",
    }
}

fn unit_text(u: BudgetUnit) -> &'static str {
    match u {
        BudgetUnit::Periods => "periods",
        BudgetUnit::Ms => "ms",
    }
}

fn governors_text(f: &KernelFacts) -> String {
    if f.governors.is_empty() {
        return "governor not exposed".into();
    }
    let mut by: Vec<(String, Vec<usize>)> = Vec::new();
    for g in &f.governors {
        match by.iter_mut().find(|(name, _)| *name == g.governor) {
            Some((_, cpus)) => cpus.push(g.cpu),
            None => by.push((g.governor.clone(), vec![g.cpu])),
        }
    }
    by.iter()
        .map(|(g, cpus)| format!("governor {g} on CPU {}", format_cpu_list(cpus)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A duration for people: "8.4 us", "230 us", "9.1 ms".
pub fn fmt_ns(ns: u64) -> String {
    if ns < 10_000 {
        format!("{:.1} us", ns as f64 / 1e3)
    } else if ns < 1_000_000 {
        format!("{:.0} us", ns as f64 / 1e3)
    } else {
        format!("{:.1} ms", ns as f64 / 1e6)
    }
}

/// The rule: a budget covers a wake-up latency when it exceeds one period plus that latency.
pub fn covers(budget_ns: u64, period_ns: u64, measured_ns: u64) -> bool {
    budget_ns > period_ns.saturating_add(measured_ns.saturating_mul(2))
}

/// The smallest number of periods whose span is at least MARGIN times (period + 2 max).
pub fn periods_to_cover(period_ns: u64, max_ns: u64) -> u64 {
    let period = period_ns.max(1) as u128;
    // n * period >= 1.5 * (period + 2 max), in integers: 2 n period >= 3 (period + 2 max).
    let need = 3 * (period + 2 * max_ns as u128);
    need.div_ceil(2 * period) as u64
}

/// The smallest number of milliseconds that is at least MARGIN times (period + 2 max).
pub fn ms_to_cover(period_ns: u64, max_ns: u64) -> u64 {
    let need = 3 * (period_ns as u128 + 2 * max_ns as u128);
    need.div_ceil(2_000_000) as u64
}

fn budget(
    key: String,
    value: u32,
    unit: BudgetUnit,
    period_ns: u64,
    m: &RateMeasurement,
) -> Budget {
    let budget_ns = match unit {
        BudgetUnit::Periods => value as u64 * period_ns,
        BudgetUnit::Ms => value as u64 * 1_000_000,
    };
    let needed = match unit {
        BudgetUnit::Periods => periods_to_cover(period_ns, m.max_ns),
        BudgetUnit::Ms => ms_to_cover(period_ns, m.max_ns),
    };
    let measured = m.wakeups > 0;
    Budget {
        key,
        value,
        unit,
        budget_ns,
        covers_p999: measured && covers(budget_ns, period_ns, m.p999_ns),
        covers_max: measured && covers(budget_ns, period_ns, m.max_ns),
        needed: needed.min(u32::MAX as u64) as u32,
    }
}

/// One plant's budgets against the measurement at its rate.
pub fn plant_verdict(
    plant: &str,
    task: &TaskConfig,
    freshness_periods: u32,
    m: &RateMeasurement,
) -> PlantVerdict {
    let period_ns = task.period_ns();
    PlantVerdict {
        plant: plant.into(),
        rate_hz: task.rate_hz,
        period_ns,
        wakeups: m.wakeups,
        p999_ns: m.p999_ns,
        max_ns: m.max_ns,
        budgets: vec![
            budget(
                format!("{plant}.task.stale_after_periods"),
                task.stale_after_periods,
                BudgetUnit::Periods,
                period_ns,
                m,
            ),
            budget(
                format!("{plant}.actuator.freshness_periods"),
                freshness_periods,
                BudgetUnit::Periods,
                period_ns,
                m,
            ),
            budget(
                format!("{plant}.task.actuator_timeout_ms"),
                task.actuator_timeout_ms,
                BudgetUnit::Ms,
                period_ns,
                m,
            ),
        ],
    }
}

/// The servo tasks to measure: the conveyor always (the daemon does not run without it), the
/// SRMS arm when enabled. The sonar's ping rate is not a servo rate.
fn servo_tasks(cfg: &Config) -> Vec<(&'static str, &TaskConfig, u32)> {
    let mut v = vec![(
        "conveyor",
        &cfg.conveyor.task,
        cfg.conveyor.actuator.freshness_periods,
    )];
    if cfg.srms.enabled {
        v.push(("srms", &cfg.srms.task, cfg.srms.actuator.freshness_periods));
    }
    v
}

/// One plan a distinct rate; plants sharing a rate are measured once, at the lowest of their
/// priorities (and that plant's CPU), so the figures hold for each of them.
pub fn plan_rates(cfg: &Config) -> Vec<RatePlan> {
    let mut plans: Vec<RatePlan> = Vec::new();
    for (plant, task, _) in servo_tasks(cfg) {
        let period_ns = task.period_ns();
        match plans.iter_mut().find(|p| p.period_ns == period_ns) {
            Some(p) => {
                p.plants.push(plant.into());
                if task.priority < p.priority {
                    p.priority = task.priority;
                    p.cpu = task.cpu;
                }
            }
            None => plans.push(RatePlan {
                rate_hz: task.rate_hz,
                period_ns,
                priority: task.priority,
                cpu: task.cpu,
                plants: vec![plant.into()],
            }),
        }
    }
    plans
}

/// The Debian package of a PREEMPT_RT kernel for this architecture.
fn rt_kernel_package() -> String {
    match std::env::consts::ARCH {
        "x86_64" => "linux-image-rt-amd64".into(),
        "aarch64" => "linux-image-rt-arm64".into(),
        other => format!("a PREEMPT_RT kernel for {other}"),
    }
}

/// What to change on the machine, most important first.
pub fn machine_advice(f: &KernelFacts, ms: &[RateMeasurement]) -> Vec<String> {
    let mut a = Vec::new();
    let refused = ms.iter().find(|m| !m.sched_fifo);
    if let Some(m) = refused {
        a.push(format!(
            "SCHED_FIFO was refused ({}): these figures are at normal priority; run with CAP_SYS_NICE or LimitRTPRIO=99, as rtcd.service does",
            m.setup_failures.first().map_or("no reason given", String::as_str)
        ));
    }
    let vm = f.virtualisation.is_vm();
    match f.steal_pct {
        Some(s) if s >= STEAL_ADVICE_PCT => a.push(format!(
            "steal time {s:.1} %: the host is oversubscribed{}: give it dedicated cores",
            if vm { " (a virtual machine)" } else { "" }
        )),
        _ if vm => a.push(format!(
            "{}: the host schedules its virtual CPUs, and their tails are the host's; for hard budgets pin them to dedicated host cores, or use bare metal",
            f.virtualisation.describe()
        )),
        _ => {}
    }
    if !f.kernel.preempt_rt {
        let dynamic = f.kernel.preempt_model == "PREEMPT_DYNAMIC"
            && f.cmdline
                .as_ref()
                .is_none_or(|c| c.preempt.as_deref() != Some("full"));
        a.push(format!(
            "not PREEMPT_RT ({}): install {}{}",
            f.kernel.preempt_model,
            rt_kernel_package(),
            if dynamic {
                "; until then boot with preempt=full"
            } else {
                ""
            }
        ));
    }
    if f.rt_throttle.on() == Some(true) {
        a.push(format!(
            "RT throttling on (sched_rt_runtime_us {} of {}): sched_rt_runtime_us=-1 lets a 100 % real-time task run (a busy-polling drive)",
            f.rt_throttle.runtime_us.unwrap_or(0),
            f.rt_throttle.period_us.unwrap_or(0)
        ));
    }
    let slow: Vec<&probe::CpuGovernor> = f
        .governors
        .iter()
        .filter(|g| g.governor != "performance")
        .collect();
    if let Some(first) = slow.first() {
        let cpus: Vec<usize> = slow.iter().map(|g| g.cpu).collect();
        a.push(format!(
            "governor {} on CPU {}: set performance (cpupower frequency-set -g performance)",
            first.governor,
            format_cpu_list(&cpus)
        ));
    }
    let ncpu = f.cpus_online.len();
    if let (Some(c), true) = (&f.cmdline, ncpu >= 2) {
        let iso = c.isolated_cpus();
        if iso.is_empty() {
            let core = f.cpus_online.last().copied().unwrap_or(1);
            a.push(format!(
                "no isolcpus: isolate a core for the daemon with isolcpus={core} nohz_full={core} rcu_nocbs={core} and pin the tasks to it (task.cpu = {core})"
            ));
        } else {
            let list = format_cpu_list(&iso);
            if c.nohz_full.is_none() || c.rcu_nocbs.is_none() {
                a.push(format!(
                    "isolcpus={list} without nohz_full or rcu_nocbs: add nohz_full={list} rcu_nocbs={list}"
                ));
            }
            for m in ms
                .iter()
                .filter(|m| m.cpu.is_none_or(|cpu| !iso.contains(&cpu)))
            {
                a.push(format!(
                    "CPU {list} is isolated but {} is not pinned to it: set task.cpu = {}",
                    m.plants.join(" and "),
                    iso[0]
                ));
            }
            let pinned: Vec<usize> = ms.iter().filter_map(|m| m.cpu).collect();
            if let Some(irq) = f.irq.filter(|i| i.on_task_cpus > 0) {
                if !pinned.is_empty() && pinned.len() == ms.len() {
                    let others: Vec<usize> = f
                        .cpus_online
                        .iter()
                        .copied()
                        .filter(|c| !iso.contains(c))
                        .collect();
                    a.push(format!(
                        "{} IRQs may interrupt the tasks' CPU {}: irqaffinity={} on the kernel line moves them off",
                        irq.on_task_cpus,
                        format_cpu_list(&pinned),
                        format_cpu_list(&others)
                    ));
                }
            }
        }
    }
    let deep: Vec<String> = f
        .idle_states
        .iter()
        .filter(|s| s.latency_us.is_some_and(|l| l > IDLE_ADVICE_US) && s.disabled != Some(true))
        .map(|s| format!("{} ({} us)", s.name, s.latency_us.unwrap_or(0)))
        .collect();
    if !deep.is_empty() {
        a.push(format!(
            "idle states {} are enabled: a wake-up from them takes that long; disable them (cpupower idle-set -D {IDLE_ADVICE_US}) or boot with processor.max_cstate=1",
            deep.join(", ")
        ));
    }
    if f.smt_active == Some(true) {
        a.push(
            "SMT on: the daemon's core shares its pipeline with a sibling; boot with nosmt or keep the sibling idle".into(),
        );
    }
    let l = &f.limits;
    if l.cap_ipc_lock != Some(true) {
        if let Some(why) = rtcd::rt::setup::memlock_refusal(l.euid == 0, l.memlock_bytes) {
            a.push(format!(
                "the daemon will not lock its memory (rt.mlockall): {why}"
            ));
        }
    }
    let top = ms.iter().map(|m| m.priority as u64).max().unwrap_or(0);
    if refused.is_none()
        && l.euid != 0
        && l.cap_sys_nice != Some(true)
        && l.rtprio.is_some_and(|r| r < top)
    {
        a.push(format!(
            "RLIMIT_RTPRIO {} is below the tasks' priority {top}: set LimitRTPRIO=99, as rtcd.service does",
            l.rtprio.unwrap_or(0)
        ));
    }
    a
}

/// Measures the wake-up latency at each servo rate of `cfg` for `opts.seconds` (all rates at
/// once), reads the kernel's facts, and judges each plant's budgets.
pub fn check(cfg: &Config, opts: &CheckOptions) -> MachineReport {
    let plans = plan_rates(cfg);
    let task_cpus: Vec<usize> = if plans.iter().all(|p| p.cpu.is_some()) {
        plans.iter().filter_map(|p| p.cpu).collect()
    } else {
        Vec::new()
    };
    let mut facts = probe::read_facts(&task_cpus);
    let ncpu = facts.cpus_online.len();
    let seconds = opts.seconds;

    let (mut baselines, cyclictest_note) = if !opts.with_cyclictest {
        (Vec::new(), Some("not asked for".to_string()))
    } else if !cyclictest::installed() {
        (
            Vec::new(),
            Some("not installed (apt-get install rt-tests): no baseline".to_string()),
        )
    } else {
        let b: Vec<Option<Result<wakeup::Baseline, crate::error::BenchError>>> = plans
            .iter()
            .enumerate()
            .map(|(i, p)| {
                Some(wakeup::start_cyclictest(
                    p,
                    seconds,
                    wakeup::other_cpu(p.cpu, ncpu),
                    i,
                ))
            })
            .collect();
        (b, None)
    };

    let stat_before = probe::read_cpu_times();
    let start = Instant::now();
    let handles: Vec<_> = plans
        .iter()
        .map(|p| wakeup::spawn(p.clone(), seconds, cfg.rt.prefault_stack_kib))
        .collect();
    let tty = opts.progress && std::io::stderr().is_terminal();
    if tty {
        let rates = plans
            .iter()
            .map(|p| format!("{} Hz", p.rate_hz))
            .collect::<Vec<_>>()
            .join(", ");
        while handles
            .iter()
            .any(|h| h.as_ref().is_ok_and(|h| !h.is_finished()))
        {
            let mut err = std::io::stderr().lock();
            let _ = write!(
                err,
                "\r  measuring wake-ups at {rates} {:>4.1} / {seconds:.1} s",
                start.elapsed().as_secs_f64().min(seconds)
            );
            let _ = err.flush();
            drop(err);
            std::thread::sleep(Duration::from_millis(100));
        }
        eprint!("\r{:70}\r", "");
    }
    let mut measurements: Vec<RateMeasurement> = handles
        .into_iter()
        .zip(&plans)
        .map(|(h, p)| {
            let failed = |why: String| RateMeasurement {
                rate_hz: p.rate_hz,
                period_ns: p.period_ns,
                plants: p.plants.clone(),
                priority: p.priority,
                cpu: p.cpu,
                seconds,
                setup_failures: vec![why],
                ..Default::default()
            };
            match h {
                Ok(h) => h
                    .join()
                    .unwrap_or_else(|_| failed("the measuring thread panicked".into())),
                Err(e) => failed(format!("cannot start the measuring thread: {e}")),
            }
        })
        .collect();
    facts.steal_pct = match (stat_before, probe::read_cpu_times()) {
        (Some(a), Some(b)) => probe::steal_share_pct(&a, &b),
        _ => None,
    };
    for (m, b) in measurements.iter_mut().zip(baselines.iter_mut()) {
        m.cyclictest = b.take().map(|b| match b {
            Ok(b) => wakeup::finish(b, m),
            Err(e) => wakeup::CyclictestRun {
                error: Some(e.to_string()),
                ..Default::default()
            },
        });
    }

    let plants: Vec<PlantVerdict> = servo_tasks(cfg)
        .into_iter()
        .filter_map(|(plant, task, fresh)| {
            let m = measurements
                .iter()
                .find(|m| m.plants.iter().any(|p| p == plant))?;
            Some(plant_verdict(plant, task, fresh, m))
        })
        .collect();
    let mut not_measured = Vec::new();
    if cfg.sonar.enabled {
        not_measured.push(format!(
            "sonar: {} Hz pings, not a servo rate: not measured",
            cfg.sonar.ping_rate_hz
        ));
    }
    let advice = machine_advice(&facts, &measurements);
    let mut report = MachineReport {
        config: None,
        seconds,
        facts,
        measurements,
        cyclictest_note,
        plants,
        not_measured,
        advice,
        covered: false,
    };
    report.covered = report.covers_all();
    report
}

/// One budget raised by [`widen_to_cover`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Widening {
    pub plant: String,
    /// The configuration key, e.g. "srms.task.stale_after_periods".
    pub key: String,
    pub old: u32,
    pub new: u32,
    pub unit: BudgetUnit,
    /// The measured maximum wake-up latency that asked for it, ns, and the rate it was seen at.
    pub measured_max_ns: u64,
    pub rate_hz: f64,
    /// The bound kept the budget below what the maximum needs: it still does not cover it.
    pub capped: bool,
    pub bound_ns: u64,
}

impl fmt::Display for Widening {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let key = self
            .key
            .strip_prefix(&format!("{}.", self.plant))
            .unwrap_or(&self.key);
        write!(
            f,
            "{}: {key} {} -> {} (measured max wake-up {} at {} Hz",
            self.plant,
            self.old,
            self.new,
            fmt_ns(self.measured_max_ns),
            self.rate_hz
        )?;
        if self.capped {
            write!(
                f,
                "; capped by the bound of {}: still does not cover it",
                fmt_ns(self.bound_ns)
            )?;
        }
        write!(f, ")")
    }
}

/// Raises each plant's budgets in `cfg` so they cover the report's worst wake-up with a margin
/// of 1.5: the smallest whole value with `budget >= 1.5 * (period + max)`, never below the
/// configured value, and never a budget above `bound_ns` (nor beyond what the configuration
/// accepts). The stale-sample, freshness and actuator-timeout budgets are raised by the same rule,
/// so they stay consistent with each other. For the demo only: the daemon never widens anything.
pub fn widen_to_cover(cfg: &mut Config, report: &MachineReport, bound_ns: u64) -> Vec<Widening> {
    let mut out = Vec::new();
    for v in report.plants.iter().filter(|v| v.wakeups > 0) {
        let (task, fresh) = match v.plant.as_str() {
            "conveyor" => (
                &mut cfg.conveyor.task,
                &mut cfg.conveyor.actuator.freshness_periods,
            ),
            "srms" => (&mut cfg.srms.task, &mut cfg.srms.actuator.freshness_periods),
            _ => continue,
        };
        let period_ns = task.period_ns();
        let cap_periods = bound_ns / period_ns.max(1);
        let need_periods = periods_to_cover(period_ns, v.max_ns);
        let mut raise = |key: &str, value: &mut u32, unit: BudgetUnit, need: u64, cap: u64| {
            let old = *value as u64;
            if need <= old {
                return;
            }
            let capped = need > cap;
            let new = need.min(cap).max(old);
            *value = new as u32;
            out.push(Widening {
                plant: v.plant.clone(),
                key: format!("{}.{key}", v.plant),
                old: old as u32,
                new: new as u32,
                unit,
                measured_max_ns: v.max_ns,
                rate_hz: v.rate_hz,
                capped,
                bound_ns,
            });
        };
        raise(
            "task.stale_after_periods",
            &mut task.stale_after_periods,
            BudgetUnit::Periods,
            need_periods,
            cap_periods.min(MAX_STALE_PERIODS),
        );
        raise(
            "actuator.freshness_periods",
            fresh,
            BudgetUnit::Periods,
            need_periods,
            cap_periods.min(MAX_FRESHNESS_PERIODS),
        );
        raise(
            "task.actuator_timeout_ms",
            &mut task.actuator_timeout_ms,
            BudgetUnit::Ms,
            ms_to_cover(period_ns, v.max_ns),
            (bound_ns / 1_000_000).min(MAX_ACTUATOR_TIMEOUT_MS),
        );
    }
    out
}

/// `rtcd-bench check-machine`: checks `config` (default: the installed file if there is one, else the
/// repository's example) against this machine for `seconds`, prints the report (JSON with
/// `json`), and returns the exit status: 0 when every budget covers the worst wake-up seen, 1 when
/// one does not, 78 for an invalid configuration, 64 for a bad --seconds.
pub fn cli(config: Option<&Path>, seconds: f64, json: bool) -> i32 {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0) {
        eprintln!(
            "rtcd-bench check-machine: --seconds {seconds}: must be above 0 and at most 3600"
        );
        return EXIT_USAGE;
    }
    let (loaded, source) = match config {
        Some(p) => (Config::load(p), p.display().to_string()),
        None if Path::new(DEFAULT_PATH).exists() => (
            Config::load(Path::new(DEFAULT_PATH)),
            DEFAULT_PATH.to_string(),
        ),
        None => (
            Config::parse(EXAMPLE)
                .map_err(|e| ConfigError::Invalid(format!("the built-in example: {e}"))),
            format!("the repository's example config/rtcd.toml ({DEFAULT_PATH} does not exist)"),
        ),
    };
    let cfg = match loaded {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rtcd-bench check-machine: {e}");
            return EXIT_CONFIG;
        }
    };
    let opts = CheckOptions {
        seconds,
        with_cyclictest: true,
        progress: !json,
    };
    let mut report = check(&cfg, &opts);
    report.config = Some(source);
    if json {
        match serde_json::to_string_pretty(&report) {
            Ok(text) => println!("{text}"),
            Err(e) => {
                eprintln!("rtcd-bench check-machine: cannot write the report: {e}");
                return EXIT_SOFTWARE;
            }
        }
    } else {
        report.print();
    }
    if report.covers_all() {
        0
    } else {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::probe::*;
    use super::*;

    fn measured(rate_hz: f64, p999_ns: u64, max_ns: u64) -> RateMeasurement {
        RateMeasurement {
            rate_hz,
            period_ns: (1e9 / rate_hz).round() as u64,
            plants: vec!["conveyor".into(), "srms".into()],
            priority: 70,
            sched_fifo: true,
            seconds: 3.0,
            wakeups: 3000,
            p999_ns,
            max_ns,
            ..Default::default()
        }
    }

    /// A stock kernel on a busy virtual machine: every piece of advice has a reason to appear.
    fn poor_machine() -> KernelFacts {
        KernelFacts {
            cpus_online: vec![0, 1],
            kernel: KernelInfo {
                release: "6.1.0-18-amd64".into(),
                version: "#1 SMP PREEMPT_DYNAMIC Debian 6.1.76-1".into(),
                preempt_model: "PREEMPT_DYNAMIC".into(),
                preempt_rt: false,
            },
            cmdline: Some(parse_cmdline("BOOT_IMAGE=/vmlinuz ro quiet")),
            rt_throttle: parse_rt_throttle(Some("950000"), Some("1000000")),
            governors: vec![
                CpuGovernor {
                    cpu: 0,
                    governor: "powersave".into(),
                },
                CpuGovernor {
                    cpu: 1,
                    governor: "powersave".into(),
                },
            ],
            idle_states: vec![parse_idle_state("C6", Some("133"), Some("0"))],
            smt_active: Some(true),
            steal_pct: Some(9.0),
            virtualisation: Virtualisation {
                detect_virt: true,
                vm: Some("kvm".into()),
                ..Default::default()
            },
            ..Default::default()
        }
    }

    fn report_for(cfg: &Config, facts: KernelFacts, m: RateMeasurement) -> MachineReport {
        let ms = vec![m];
        let plants = servo_tasks(cfg)
            .into_iter()
            .map(|(p, t, fresh)| plant_verdict(p, t, fresh, &ms[0]))
            .collect();
        let advice = machine_advice(&facts, &ms);
        let mut r = MachineReport {
            config: Some("test".into()),
            seconds: 3.0,
            facts,
            measurements: ms,
            cyclictest_note: None,
            plants,
            not_measured: vec![],
            advice,
            covered: false,
        };
        r.covered = r.covers_all();
        r
    }

    fn srms_config() -> Config {
        Config::parse("[srms]\nenabled = true\n").unwrap()
    }

    #[test]
    fn the_rule_is_budget_above_period_plus_two_wake_ups() {
        assert!(covers(3_000_001, 1_000_000, 1_000_000));
        assert!(!covers(3_000_000, 1_000_000, 1_000_000));
        // 1.5 * (1 ms + 2 x 9.1 ms) = 28.8 ms: 29 periods of 1 ms.
        assert_eq!(periods_to_cover(1_000_000, 9_100_000), 29);
        // 1.5 * (1 + 2 x 1) = 4.5: 5 periods.
        assert_eq!(periods_to_cover(1_000_000, 1_000_000), 5);
        assert_eq!(ms_to_cover(1_000_000, 9_100_000), 29);
        assert_eq!(ms_to_cover(1_000_000, 0), 2);
        // On a period boundary: 1.5 * (1 + 2 x 0.5) = 3 periods exactly.
        assert_eq!(periods_to_cover(1_000_000, 500_000), 3);
    }

    #[test]
    fn a_quiet_machine_is_covered() {
        let cfg = srms_config();
        // conveyor: stale 2, freshness 3; srms: stale 5, freshness 3, at 1 kHz.
        let r = report_for(
            &cfg,
            KernelFacts::default(),
            measured(1000.0, 60_000, 400_000),
        );
        assert!(r.covers_all(), "{}", r.render());
        assert!(r.covered);
        assert_eq!(r.plants.len(), 2);
        assert!(r.render().contains("verdict: covered"));
    }

    #[test]
    fn a_long_tail_is_not_covered_and_says_what_to_change() {
        let cfg = srms_config();
        // p99.9 0.4 ms: normal operation covered (1 + 2 x 0.4 < 2 ms); max 9.1 ms: not.
        let r = report_for(&cfg, poor_machine(), measured(1000.0, 400_000, 9_100_000));
        assert!(!r.covers_all());
        let conv = &r.plants[0];
        assert_eq!(conv.plant, "conveyor");
        let stale = &conv.budgets[0];
        assert_eq!(stale.key, "conveyor.task.stale_after_periods");
        assert_eq!(stale.budget_ns, 2_000_000);
        assert!(stale.covers_p999 && !stale.covers_max);
        assert_eq!(stale.needed, 29);
        // The actuator timeout (100 ms) covers it.
        assert!(conv.budgets[2].covers_max);
        let text = r.render();
        assert!(text.contains("NOT covered"), "{text}");
        assert!(
            text.contains("conveyor.task.stale_after_periods = 29"),
            "{text}"
        );
        assert!(
            text.contains("srms.actuator.freshness_periods = 29"),
            "{text}"
        );
        for advice in [
            "not PREEMPT_RT (PREEMPT_DYNAMIC): install linux-image-rt-",
            "preempt=full",
            "steal time 9.0 %: the host is oversubscribed (a virtual machine): give it dedicated cores",
            "governor powersave on CPU 0-1: set performance",
            "no isolcpus: isolate a core for the daemon with isolcpus=1 nohz_full=1 rcu_nocbs=1",
            "RT throttling on",
            "sched_rt_runtime_us=-1 lets a 100 % real-time task run",
            "C6 (133 us)",
            "SMT on",
        ] {
            assert!(
                r.advice.iter().any(|a| a.contains(advice)),
                "missing {advice:?} in {:#?}",
                r.advice
            );
            assert!(text.contains(advice), "{text}");
        }
        assert!(
            r.advice[0].starts_with("steal time"),
            "the host's steal comes first: {:#?}",
            r.advice
        );
    }

    #[test]
    fn an_isolated_and_tuned_machine_gets_no_isolation_advice() {
        let mut f = poor_machine();
        f.cmdline = Some(parse_cmdline("isolcpus=1 nohz_full=1 rcu_nocbs=1"));
        f.kernel.preempt_rt = true;
        f.kernel.preempt_model = "PREEMPT_RT".into();
        f.rt_throttle = parse_rt_throttle(Some("-1"), Some("1000000"));
        f.governors.clear();
        f.steal_pct = Some(0.0);
        let mut m = measured(1000.0, 10_000, 50_000);
        m.cpu = Some(1);
        let a = machine_advice(&f, &[m.clone()]);
        assert!(
            !a.iter()
                .any(|x| x.contains("isolcpus") || x.contains("PREEMPT_RT")),
            "{a:#?}"
        );
        assert!(
            !a.iter()
                .any(|x| x.contains("throttling") || x.contains("governor")),
            "{a:#?}"
        );
        assert!(
            a.iter().any(|x| x.contains("kvm virtual machine")),
            "{a:#?}"
        );
        // Not pinned to the isolated core: say so.
        m.cpu = None;
        let a = machine_advice(&f, &[m]);
        assert!(a.iter().any(|x| x.contains("not pinned")), "{a:#?}");
    }

    #[test]
    fn sched_fifo_refused_is_said() {
        let mut m = measured(1000.0, 10_000, 50_000);
        m.sched_fifo = false;
        m.setup_failures = vec!["SCHED_FIFO priority 70: EPERM".into()];
        let a = machine_advice(&KernelFacts::default(), &[m]);
        assert!(
            a[0].contains("normal priority") && a[0].contains("EPERM"),
            "{a:#?}"
        );
    }

    #[test]
    fn nothing_measured_covers_nothing() {
        let cfg = Config::parse("").unwrap();
        let mut m = measured(1000.0, 0, 0);
        m.wakeups = 0;
        let r = report_for(&cfg, KernelFacts::default(), m);
        assert!(!r.covers_all());
        assert!(r.render().contains("no wake-up measured"));
    }

    #[test]
    fn rates_are_planned_once_each_at_the_lowest_priority() {
        let cfg = srms_config();
        let plans = plan_rates(&cfg);
        assert_eq!(plans.len(), 1);
        assert_eq!(plans[0].plants, vec!["conveyor", "srms"]);
        assert_eq!(plans[0].priority, 70);
        let cfg =
            Config::parse("[srms]\nenabled = true\n[srms.task]\nrate_hz = 500.0\npriority = 70\n")
                .unwrap();
        let plans = plan_rates(&cfg);
        assert_eq!(plans.len(), 2);
        assert_eq!((plans[0].priority, plans[1].priority), (80, 70));
        assert_eq!(plan_rates(&Config::parse("").unwrap()).len(), 1);
    }

    #[test]
    fn widening_raises_respects_the_bound_never_lowers_and_stays_valid() {
        let mut cfg = srms_config();
        cfg.srms.task.stale_after_periods = 40;
        let r = report_for(&cfg, poor_machine(), measured(1000.0, 500_000, 9_100_000));
        let mut wide = cfg.clone();
        let w = widen_to_cover(&mut wide, &r, 1_000_000_000);
        wide.validate().expect("the widened configuration is valid");
        assert_eq!(wide.conveyor.task.stale_after_periods, 29);
        assert_eq!(wide.conveyor.actuator.freshness_periods, 29);
        assert_eq!(wide.srms.actuator.freshness_periods, 29);
        // Never lowered: 40 already covers it.
        assert_eq!(wide.srms.task.stale_after_periods, 40);
        assert!(!w.iter().any(|w| w.key == "srms.task.stale_after_periods"));
        // 100 ms of actuator timeout covers 9.1 ms.
        assert_eq!(wide.conveyor.task.actuator_timeout_ms, 100);
        assert!(w.iter().all(|w| !w.capped && w.new > w.old));
        let line = w
            .iter()
            .find(|w| w.key == "srms.actuator.freshness_periods")
            .unwrap()
            .to_string();
        assert_eq!(
            line,
            "srms: actuator.freshness_periods 3 -> 29 (measured max wake-up 9.1 ms at 1000 Hz)"
        );
        // The widened budgets cover the report's maximum.
        let again = report_for(&wide, poor_machine(), measured(1000.0, 500_000, 9_100_000));
        assert!(again.covers_all(), "{}", again.render());

        // A 10 ms bound: capped at 10 periods, and it says that it still does not cover.
        let mut capped = cfg.clone();
        let w = widen_to_cover(&mut capped, &r, 10_000_000);
        capped.validate().unwrap();
        assert_eq!(capped.conveyor.task.stale_after_periods, 10);
        assert_eq!(capped.srms.task.stale_after_periods, 40, "never lowered");
        let c = w
            .iter()
            .find(|w| w.key == "conveyor.task.stale_after_periods")
            .unwrap();
        assert!(c.capped);
        assert!(c.to_string().contains("still does not cover"), "{c}");
    }

    #[test]
    fn widening_a_huge_tail_stays_within_what_the_config_accepts() {
        let mut cfg = srms_config();
        let r = report_for(
            &cfg,
            poor_machine(),
            measured(1000.0, 1_000_000, 90_000_000_000),
        );
        let w = widen_to_cover(&mut cfg, &r, u64::MAX);
        cfg.validate().expect("within the accepted ranges");
        assert_eq!(cfg.conveyor.task.stale_after_periods, 10_000);
        assert_eq!(cfg.conveyor.actuator.freshness_periods, 1_000);
        assert_eq!(cfg.conveyor.task.actuator_timeout_ms, 60_000);
        assert!(w.iter().all(|w| w.capped));
    }

    #[test]
    fn a_covered_budget_is_raised_only_to_the_margin() {
        let mut cfg = srms_config();
        let before = cfg.clone();
        // Max 100 us: 1.5 * 1.1 ms needs 2 periods, which every budget has.
        let r = report_for(
            &cfg,
            KernelFacts::default(),
            measured(1000.0, 60_000, 100_000),
        );
        assert!(widen_to_cover(&mut cfg, &r, 1_000_000_000).is_empty());
        assert_eq!(cfg, before);
        // Max 400 us: covered (2 ms > 1.4 ms), but 1.5 * 1.4 ms needs 3 periods: only the
        // conveyor's two-period stale budget lacks the margin.
        let r = report_for(
            &cfg,
            KernelFacts::default(),
            measured(1000.0, 60_000, 400_000),
        );
        assert!(r.covers_all());
        let w = widen_to_cover(&mut cfg, &r, 1_000_000_000);
        assert_eq!(w.len(), 1, "{w:?}");
        assert_eq!(
            w[0].to_string(),
            "conveyor: task.stale_after_periods 2 -> 3 (measured max wake-up 400 us at 1000 Hz)"
        );
    }

    #[test]
    fn the_report_serialises() {
        let cfg = srms_config();
        let r = report_for(&cfg, poor_machine(), measured(1000.0, 500_000, 9_100_000));
        let v: serde_json::Value = serde_json::to_value(&r).unwrap();
        assert_eq!(
            v["plants"][1]["budgets"][0]["key"],
            "srms.task.stale_after_periods"
        );
        assert_eq!(v["covered"], false);
        assert_eq!(v["facts"]["rt_throttle"]["runtime_us"], 950000);
    }
}
