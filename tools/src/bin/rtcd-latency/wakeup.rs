//! `rtcd-latency wakeup`: how late the machine wakes a real-time thread, measured the way
//! cyclictest does and, with --vs-cyclictest, beside cyclictest in the same run.
//!
//! The measurement is the machine check's (`rtcd_bench::machine::wakeup`): the daemon's ticker
//! at the given interval and priority, one latency per wake-up (a wake-up so late that it passes
//! over deadlines is one sample, the deadlines passed over are counted apart, as cyclictest does),
//! read in whole microseconds as cyclictest reads its own. Beside cyclictest the two swap CPUs
//! every second: each CPU of a shared machine carries different other work, and a comparison with
//! each tool held on one CPU compares the CPUs.

use std::process::ExitCode;

use clap::Args;
use rtcd::rt::setup::{lock_memory, RtReport};
use rtcd_bench::cyclictest::{self, CyclictestFigures, UsHistogram};
use rtcd_bench::machine::wakeup::{self, RateMeasurement, RatePlan, Ratios};
use serde_json::json;

use crate::error::LatencyError;

#[derive(Args)]
pub struct WakeupArgs {
    /// Interval, us.
    #[arg(short, long, default_value_t = 1000)]
    interval: u64,
    /// SCHED_FIFO priority.
    #[arg(short, long, default_value_t = 80)]
    priority: u8,
    /// CPU to pin to (with --vs-cyclictest: no swap, cyclictest on another CPU throughout).
    #[arg(short, long)]
    affinity: Option<usize>,
    /// How long to measure: 10s, 5m, or seconds.
    #[arg(short = 'D', long, default_value = "10s", value_parser = rtcd::cli::parse_duration)]
    duration: std::time::Duration,
    /// Also print cyclictest's -h style histogram with this many us buckets.
    #[arg(short = 'H', long)]
    histogram: Option<u64>,
    /// Run cyclictest at the same time and print both with their ratio; on two CPUs or more
    /// the two swap CPUs every second.
    #[arg(long)]
    vs_cyclictest: bool,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: WakeupArgs) -> ExitCode {
    match wakeup(&a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rtcd-latency: {e}");
            rtcd::cli::exit_code(e.exit_code())
        }
    }
}

/// What was measured: ours alone, or beside cyclictest in one or two halves.
struct Outcome {
    /// One measurement, or the two halves of a swapped comparison.
    runs: Vec<RateMeasurement>,
    ours: UsHistogram,
    /// cyclictest's figures and our ratio to them, over the whole time.
    baseline: Option<(CyclictestFigures, Ratios)>,
    swapped: bool,
}

fn wakeup(a: &WakeupArgs) -> Result<(), LatencyError> {
    let seconds = a.duration.as_secs_f64();
    if a.interval == 0 || seconds < 1e-3 {
        return Err(LatencyError::ZeroIntervalOrDuration);
    }
    if a.vs_cyclictest && !cyclictest::installed() {
        return Err(LatencyError::NoCyclictest);
    }
    // mlockall for the process, as cyclictest -m.
    let mut rt = RtReport::default();
    lock_memory(&mut rt);
    let plan = RatePlan {
        rate_hz: 1e6 / a.interval as f64,
        period_ns: a.interval * 1000,
        priority: a.priority,
        cpu: a.affinity,
        plants: Vec::new(),
    };
    let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
    let out = measure(&plan, seconds, a.vs_cyclictest, ncpu)?;
    // What did not take effect: the process' mlockall, each measuring thread's set-up.
    let mut failed: Vec<String> = rt
        .outcomes
        .iter()
        .filter_map(|o| o.failure.as_ref().map(|f| format!("{}: {f}", o.what)))
        .collect();
    for f in out.runs.iter().flat_map(|m| &m.setup_failures) {
        if !failed.contains(f) {
            failed.push(f.clone());
        }
    }
    let ours = out.ours.figures().map_err(LatencyError::Baseline)?;
    let skipped: u64 = out.runs.iter().map(|m| m.skipped_periods).sum();
    let min_ns = out.runs.iter().map(|m| m.min_ns).min().unwrap_or(0);
    if a.json {
        let mut v = json!({
            "interval_us": a.interval,
            "priority": a.priority,
            "cpu": a.affinity,
            "seconds": seconds,
            "method": if out.swapped { "swapped CPUs every second" } else { "one CPU" },
            "rtcd": ours,
            "min_us": min_ns as f64 / 1e3,
            "later_than_100us": ours.later_than_100us,
            "skipped_periods": skipped,
            "rt_failures": failed,
            "runs": out.runs,
        });
        if let Some((ct, ratio)) = &out.baseline {
            v["cyclictest"] = json!(ct);
            v["ratio"] = json!(ratio);
        }
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return Ok(());
    }
    for f in &failed {
        eprintln!("rtcd-latency: warning: {f}");
    }
    // cyclictest's summary line format.
    println!(
        "T: 0 ({:5}) P:{:2} I:{} C:{:7} Min:{:7} Act:{:5} Avg:{:5} Max:{:8}",
        std::process::id(),
        a.priority,
        a.interval,
        ours.samples,
        min_ns / 1000,
        ours.p50_us as u64,
        ours.p50_us as u64,
        ours.max_us as u64
    );
    if let Some(buckets) = a.histogram {
        let counts = out.ours.counts();
        for us in 0..buckets {
            println!(
                "{us:06} {:06}",
                counts.get(us as usize).copied().unwrap_or(0)
            );
        }
        let beyond: u64 = counts.iter().skip(buckets as usize).sum::<u64>() + out.ours.overflows();
        println!("# Min Latencies: {:05}", min_ns / 1000);
        println!("# Max Latencies: {:05}", ours.max_us as u64);
        println!("# Histogram Overflows: {beyond:05}");
    }
    line("rtcd", &ours, skipped);
    if let Some((ct, r)) = &out.baseline {
        line("cyclictest", ct, 0);
        println!(
            "ratio rtcd/cyclictest: p50 x{:.2}  p99 x{:.2}  p99.9 x{:.2}  max x{:.2}{}",
            r.p50,
            r.p99,
            r.p999,
            r.max,
            if out.swapped {
                " (each on each CPU half the time, swapped every second)"
            } else {
                " (each on its own CPU throughout)"
            }
        );
    }
    Ok(())
}

fn line(who: &str, f: &CyclictestFigures, skipped: u64) {
    println!(
        "{:<11} p50 {:6.0} us  p99 {:6.0} us  p99.9 {:6.0} us  max {:6.0} us  (>100 us: {}{})",
        format!("{who}:"),
        f.p50_us,
        f.p99_us,
        f.p999_us,
        f.max_us,
        f.later_than_100us,
        if skipped > 0 {
            format!(", deadlines passed over: {skipped}")
        } else {
            String::new()
        }
    );
}

fn measure(plan: &RatePlan, seconds: f64, vs: bool, ncpu: usize) -> Result<Outcome, LatencyError> {
    if vs && plan.cpu.is_none() && ncpu >= 2 {
        let s = wakeup::compare_swapped(plan, seconds, 256, [0, ncpu - 1])
            .map_err(LatencyError::Baseline)?;
        return Ok(Outcome {
            runs: s.stretches,
            ours: s.ours_histogram_us,
            baseline: Some((s.cyclictest, s.ratio)),
            swapped: true,
        });
    }
    let baseline = if vs {
        let other = wakeup::other_cpu(plan.cpu, ncpu);
        Some(wakeup::start_cyclictest(plan, seconds, other, 0).map_err(LatencyError::Baseline)?)
    } else {
        None
    };
    let mut m =
        wakeup::measure_on_thread(plan, seconds, 256).map_err(LatencyError::WakeupThread)?;
    let ours = m.histogram_us.clone();
    let baseline = match baseline {
        Some(b) => {
            let run = wakeup::finish(b, &m);
            let pair = match (&run.figures, run.ratio) {
                (Some(f), Some(r)) => Some((f.clone(), r)),
                _ => return Err(LatencyError::Baseline(rtcd_bench::BenchError::NoHistogram)),
            };
            m.cyclictest = Some(run);
            pair
        }
        None => None,
    };
    Ok(Outcome {
        runs: vec![m],
        ours,
        baseline,
        swapped: false,
    })
}
