//! `rtcd-latency wakeup`: how late the machine wakes a real-time thread, measured the way
//! cyclictest does (and, with --vs-cyclictest, beside cyclictest in the same run).

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use rtcd::rt::setup::{lock_memory, setup_current_thread, RtReport};
use rtcd::rt::ticker::{RealTicker, Ticker};
use rtcd::telemetry::summary::LatencyHistogram;
use rtcd_bench::cyclictest;
use rtcd_hal::clock::monotonic_ns;

use crate::error::LatencyError;

#[derive(Args)]
pub struct WakeupArgs {
    /// Interval, us.
    #[arg(short, long, default_value_t = 1000)]
    interval: u64,
    /// SCHED_FIFO priority.
    #[arg(short, long, default_value_t = 80)]
    priority: u8,
    /// CPU to pin to.
    #[arg(short, long)]
    affinity: Option<usize>,
    /// How long to measure: 10s, 5m, or seconds.
    #[arg(short = 'D', long, default_value = "10s", value_parser = rtcd::cli::parse_duration)]
    duration: std::time::Duration,
    /// Also print cyclictest's -h style histogram with this many us buckets.
    #[arg(short = 'H', long)]
    histogram: Option<u64>,
    /// Run cyclictest on another CPU at the same time and print both with their ratio.
    #[arg(long)]
    vs_cyclictest: bool,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: WakeupArgs) -> ExitCode {
    let done = wakeup(
        a.interval,
        a.priority,
        a.affinity,
        a.duration.as_secs().max(1),
        a.histogram,
        a.vs_cyclictest,
        a.json,
    );
    match done {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rtcd-latency: {e}");
            rtcd::cli::exit_code(e.exit_code())
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn wakeup(
    interval_us: u64,
    priority: u8,
    cpu: Option<usize>,
    seconds: u64,
    hist_us: Option<u64>,
    vs: bool,
    json: bool,
) -> Result<(), LatencyError> {
    if interval_us == 0 || seconds == 0 {
        return Err(LatencyError::ZeroIntervalOrDuration);
    }
    let baseline = if vs {
        if !cyclictest::installed() {
            return Err(LatencyError::NoCyclictest);
        }
        let out_path =
            std::env::temp_dir().join(format!("rtcd-latency-ct-{}.txt", std::process::id()));
        let f =
            std::fs::File::create(&out_path).map_err(|source| LatencyError::CyclictestOutput {
                path: out_path.clone(),
                source,
            })?;
        // Another CPU than ours: the last one when we are pinned to 0 or unpinned.
        let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
        let other = match cpu {
            Some(c) if c + 1 < ncpu => c + 1,
            Some(_) => 0,
            None => ncpu - 1,
        };
        let child = cyclictest::spawn(interval_us, priority, Some(other), seconds, f)
            .map_err(LatencyError::StartCyclictest)?;
        Some((child, out_path, other))
    } else {
        None
    };
    let handle = std::thread::spawn(move || {
        let mut rt = RtReport::default();
        lock_memory(&mut rt);
        setup_current_thread(priority, cpu, 256, &mut rt);
        let mut h = LatencyHistogram::default();
        let period_ns = interval_us * 1000;
        let mut ticker = RealTicker::new(period_ns);
        let end = monotonic_ns() + seconds * 1_000_000_000;
        let mut late_100us = 0u64;
        let mut min_ns = u64::MAX;
        while monotonic_ns() < end {
            let t = ticker.wait();
            let l = t.latency_ns();
            // Periods skipped by a late wake-up are wake-ups that came late too.
            for _ in 0..=t.skipped {
                h.record_ns(l);
            }
            if l > 100_000 {
                late_100us += 1 + t.skipped;
            }
            min_ns = min_ns.min(l);
        }
        (h, rt, late_100us, min_ns, ticker.overruns())
    });
    let (h, rt, late, min_ns, overruns) = handle.join().expect("the measuring thread panicked");
    let p = h.percentiles();
    let ct = baseline.map(|(mut child, path, other)| {
        let _ = child.wait();
        std::thread::sleep(Duration::from_millis(10));
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        let _ = std::fs::remove_file(&path);
        (cyclictest::parse_histogram(&text), other)
    });
    let failed: Vec<String> = rt
        .outcomes
        .iter()
        .filter_map(|o| o.failure.as_ref().map(|f| format!("{}: {f}", o.what)))
        .collect();
    if json {
        let mut v = serde_json::json!({
            "interval_us": interval_us,
            "priority": priority,
            "cpu": cpu,
            "seconds": seconds,
            "rtcd": p,
            "min_us": min_ns as f64 / 1e3,
            "later_than_100us": late,
            "overruns": overruns,
            "rt_failures": failed,
        });
        if let Some((res, other)) = &ct {
            match res {
                Ok(c) => {
                    v["cyclictest"] = serde_json::json!(c);
                    v["cyclictest_cpu"] = serde_json::json!(other);
                    v["ratio"] = serde_json::json!({
                        "p50": p.p50_us / c.p50_us.max(1e-9),
                        "p99": p.p99_us / c.p99_us.max(1e-9),
                        "p999": p.p999_us / c.p999_us.max(1e-9),
                        "max": p.max_us / c.max_us.max(1e-9),
                    });
                }
                Err(e) => v["cyclictest_error"] = serde_json::json!(e.to_string()),
            }
        }
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        for f in &failed {
            eprintln!("rtcd-latency: warning: {f}");
        }
        // cyclictest's summary line format.
        println!(
            "T: 0 ({:5}) P:{priority:2} I:{interval_us} C:{:7} Min:{:7} Act:{:5} Avg:{:5} Max:{:8}",
            std::process::id(),
            p.count,
            min_ns / 1000,
            (p.p50_us) as u64,
            (p.p50_us) as u64,
            p.max_us as u64
        );
        if let Some(buckets) = hist_us {
            let hist = h.histogram();
            let mut overflow = 0;
            for us in 0..buckets {
                let n = hist.count_between(us * 1000, us * 1000 + 999);
                println!("{us:06} {n:06}");
            }
            overflow += hist.count_between(buckets * 1000, u64::MAX);
            println!("# Min Latencies: {:05}", min_ns / 1000);
            println!("# Max Latencies: {:05}", p.max_us as u64);
            println!("# Histogram Overflows: {overflow:05}");
        }
        println!(
            "rtcd:       p50 {:8.1} us  p99 {:8.1} us  p99.9 {:8.1} us  max {:8.1} us  (>100 us: {late})",
            p.p50_us, p.p99_us, p.p999_us, p.max_us
        );
        if let Some((res, other)) = &ct {
            match res {
                Ok(c) => {
                    println!(
                        "cyclictest: p50 {:8.1} us  p99 {:8.1} us  p99.9 {:8.1} us  max {:8.1} us  (>100 us: {}, CPU {other})",
                        c.p50_us, c.p99_us, c.p999_us, c.max_us, c.later_than_100us
                    );
                    println!(
                        "ratio rtcd/cyclictest: p50 x{:.2}  p99 x{:.2}  p99.9 x{:.2}  max x{:.2}",
                        p.p50_us / c.p50_us.max(1e-9),
                        p.p99_us / c.p99_us.max(1e-9),
                        p.p999_us / c.p999_us.max(1e-9),
                        p.max_us / c.max_us.max(1e-9)
                    );
                }
                Err(e) => println!("cyclictest: {e}"),
            }
        }
    }
    Ok(())
}
