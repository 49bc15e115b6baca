//! The wake-up measurement: a thread at a task's SCHED_FIFO priority sleeps to absolute
//! deadlines at the task's rate (clock_nanosleep TIMER_ABSTIME, as the daemon's ticker does) and
//! records how late each wake-up came, optionally beside cyclictest.

use serde::Serialize;
use std::path::PathBuf;
use std::process::Child;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::cyclictest::{self, CyclictestFigures, UsHistogram};
use crate::error::BenchError;
use rtcd::rt::setup::{setup_current_thread, RtReport};
use rtcd::rt::ticker::{RealTicker, Ticker};
use rtcd::telemetry::summary::{LatencyHistogram, Percentiles};
use rtcd_hal::clock::monotonic_ns;

/// What to measure at one rate: the plants that run at it and the thread's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RatePlan {
    pub rate_hz: f64,
    pub period_ns: u64,
    /// The lowest priority of the plants at this rate: the figures then hold for each of them.
    pub priority: u8,
    /// The CPU that plant's task is pinned to, if any.
    pub cpu: Option<usize>,
    pub plants: Vec<String>,
}

/// The wake-up latency at one rate.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RateMeasurement {
    pub rate_hz: f64,
    pub period_ns: u64,
    pub plants: Vec<String>,
    pub priority: u8,
    pub cpu: Option<usize>,
    /// The thread ran under SCHED_FIFO at `priority`; if not, at normal priority.
    pub sched_fifo: bool,
    /// The settings that did not take effect, and why.
    pub setup_failures: Vec<String>,
    pub seconds: f64,
    /// Wake-ups measured (a period skipped by a late wake-up is counted in `skipped_periods`).
    pub wakeups: u64,
    /// Wake-up latency (actual wake-up minus deadline), us.
    pub latency: Percentiles,
    /// The same wake-ups read as cyclictest reads its own (whole microseconds): what the ratios
    /// beside cyclictest compare.
    pub as_cyclictest: Option<CyclictestFigures>,
    /// Those wake-ups' histogram, for adding runs together.
    #[serde(skip)]
    pub histogram_us: UsHistogram,
    pub min_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    /// Wake-ups later than one period.
    pub later_than_period: u64,
    /// Deadlines passed over because a wake-up came after the next one.
    pub skipped_periods: u64,
    /// cyclictest beside it (None: not run).
    pub cyclictest: Option<CyclictestRun>,
}

/// cyclictest at the same period and priority, in the same time.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct CyclictestRun {
    pub cpu: Option<usize>,
    pub figures: Option<CyclictestFigures>,
    pub error: Option<String>,
    /// Ours over cyclictest's, each figure.
    pub ratio: Option<Ratios>,
}

#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Ratios {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

/// Measures one rate on the calling thread (whose scheduling it changes) for `seconds`.
pub fn measure(plan: &RatePlan, seconds: f64, prefault_stack_kib: u32) -> RateMeasurement {
    let mut rt = RtReport::default();
    setup_current_thread(plan.priority, plan.cpu, prefault_stack_kib, &mut rt);
    let sched_fifo = rt
        .outcomes
        .first()
        .is_some_and(|o| o.failure.is_none() && o.what.starts_with("SCHED_FIFO"));
    let setup_failures = rt
        .outcomes
        .iter()
        .filter_map(|o| o.failure.as_ref().map(|f| format!("{}: {f}", o.what)))
        .collect();
    let mut h = LatencyHistogram::default();
    let mut us = UsHistogram::default();
    let (mut wakeups, mut late, mut skipped) = (0u64, 0u64, 0u64);
    let (mut min_ns, mut max_ns) = (u64::MAX, 0u64);
    let mut ticker = RealTicker::new(plan.period_ns);
    let end_ns = monotonic_ns() + (seconds.max(0.0) * 1e9) as u64;
    loop {
        let t = ticker.wait();
        if t.deadline_ns > end_ns {
            break;
        }
        let l = t.latency_ns();
        h.record_ns(l);
        us.record_ns(l);
        wakeups += 1;
        skipped += t.skipped;
        if l > plan.period_ns {
            late += 1;
        }
        min_ns = min_ns.min(l);
        max_ns = max_ns.max(l);
    }
    RateMeasurement {
        rate_hz: plan.rate_hz,
        period_ns: plan.period_ns,
        plants: plan.plants.clone(),
        priority: plan.priority,
        cpu: plan.cpu,
        sched_fifo,
        setup_failures,
        seconds,
        wakeups,
        latency: h.percentiles(),
        as_cyclictest: us.figures().ok(),
        histogram_us: us,
        min_ns: if wakeups == 0 { 0 } else { min_ns },
        p999_ns: if wakeups == 0 {
            0
        } else {
            h.histogram().value_at_quantile(0.999).min(max_ns)
        },
        max_ns,
        later_than_period: late,
        skipped_periods: skipped,
        cyclictest: None,
    }
}

/// Measures one rate on a thread of its own.
pub fn spawn(
    plan: RatePlan,
    seconds: f64,
    prefault_stack_kib: u32,
) -> std::io::Result<JoinHandle<RateMeasurement>> {
    std::thread::Builder::new()
        .name(format!("rtcd-check-{}hz", plan.rate_hz))
        .spawn(move || measure(&plan, seconds, prefault_stack_kib))
}

/// Measures one rate on a thread of its own and waits for it.
pub fn measure_on_thread(
    plan: &RatePlan,
    seconds: f64,
    prefault_stack_kib: u32,
) -> Result<RateMeasurement, BenchError> {
    let thread = |source| BenchError::Thread {
        what: "the measuring thread",
        source,
    };
    spawn(plan.clone(), seconds, prefault_stack_kib)
        .map_err(thread)?
        .join()
        .map_err(|_| thread(std::io::Error::other("it panicked")))
}

/// A cyclictest run under way.
pub struct Baseline {
    child: Child,
    out: PathBuf,
    cpu: Option<usize>,
    /// When its -D duration ends on its own.
    ends: Instant,
}

/// Another CPU than the task's: the next one after a pinned task's, the last one otherwise.
pub fn other_cpu(task_cpu: Option<usize>, ncpu: usize) -> Option<usize> {
    if ncpu < 2 {
        return None;
    }
    Some(match task_cpu {
        Some(c) if c + 1 < ncpu => c + 1,
        Some(_) => 0,
        None => ncpu - 1,
    })
}

/// Starts cyclictest at the plan's period and priority on `cpu` for (at most) `seconds`; it is
/// stopped with SIGINT when our measurement ends ([`finish`]), and prints its histogram then.
pub fn start_cyclictest(
    plan: &RatePlan,
    seconds: f64,
    cpu: Option<usize>,
    index: usize,
) -> Result<Baseline, BenchError> {
    let out = std::env::temp_dir().join(format!(
        "rtcd-check-machine-{}-{index}.txt",
        std::process::id()
    ));
    let file = std::fs::File::create(&out).map_err(BenchError::io(&out))?;
    // cyclictest's -D takes whole seconds: round up, and stop it at our end.
    let whole = seconds.ceil().max(1.0) as u64;
    let interval_us = (plan.period_ns / 1000).max(1);
    match cyclictest::spawn(interval_us, plan.priority, cpu, whole, file) {
        Ok(child) => Ok(Baseline {
            child,
            out,
            cpu,
            ends: Instant::now() + Duration::from_secs(whole),
        }),
        Err(e) => {
            let _ = std::fs::remove_file(&out);
            Err(BenchError::StartCyclictest(e))
        }
    }
}

/// Stops cyclictest (SIGINT: it prints its histogram and exits), reads its figures, and sets
/// them beside ours.
pub fn finish(b: Baseline, ours: &RateMeasurement) -> CyclictestRun {
    let cpu = b.cpu;
    match stop(b) {
        Ok(h) => beside(cpu, &ours.histogram_us, &h),
        Err(e) => CyclictestRun {
            cpu,
            figures: None,
            error: Some(format!(
                "{e} (it needs SCHED_FIFO and mlockall, as the measurement does)"
            )),
            ratio: None,
        },
    }
}

/// cyclictest's figures beside ours, with the ratios.
fn beside(cpu: Option<usize>, ours: &UsHistogram, theirs: &UsHistogram) -> CyclictestRun {
    match (ours.figures(), theirs.figures()) {
        (o, Ok(t)) => CyclictestRun {
            cpu,
            ratio: o.ok().map(|o| ratios(&o, &t)),
            figures: Some(t),
            error: None,
        },
        (_, Err(e)) => CyclictestRun {
            cpu,
            figures: None,
            error: Some(e.to_string()),
            ratio: None,
        },
    }
}

/// Stops cyclictest and reads its histogram.
fn stop(mut b: Baseline) -> Result<UsHistogram, BenchError> {
    if let Ok(None) = b.child.try_wait() {
        // SAFETY: kill on the pid of our own child, which has not been reaped yet.
        unsafe { libc::kill(b.child.id() as libc::pid_t, libc::SIGINT) };
    }
    // Should SIGINT not reach it, its own -D ends it; only a cyclictest hung beyond that is
    // killed.
    let deadline = b.ends.max(Instant::now()) + Duration::from_secs(1);
    loop {
        match b.child.try_wait() {
            Ok(Some(_)) | Err(_) => break,
            Ok(None) if Instant::now() >= deadline => {
                let _ = b.child.kill();
                let _ = b.child.wait();
                break;
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
    let text = std::fs::read_to_string(&b.out).unwrap_or_default();
    let _ = std::fs::remove_file(&b.out);
    cyclictest::parse_us_histogram(&text)
}

/// Ours and cyclictest measured at the same time, each on each of two CPUs for half the time,
/// swapping every second. Two CPUs of one virtual machine differ by whatever else runs on each
/// (one may carry a compiler, the other nothing), and the host's load changes by the minute:
/// with each tool held on one CPU a comparison measures the CPUs, and with one swap half-way it
/// measures the two halves.
#[derive(Debug, Clone, Serialize)]
pub struct Swapped {
    /// Each stretch between swaps; each holds ours, and cyclictest beside it (`cyclictest.cpu`).
    pub stretches: Vec<RateMeasurement>,
    /// Ours over the whole time, read as cyclictest reads its own, and its histogram.
    pub ours: CyclictestFigures,
    #[serde(skip)]
    pub ours_histogram_us: UsHistogram,
    pub cyclictest: CyclictestFigures,
    pub ratio: Ratios,
}

/// Measures `plan` beside cyclictest for `seconds` in an even number of stretches of about a
/// second: ours on `cpus[0]` and cyclictest on `cpus[1]`, then the other way round, and so on.
pub fn compare_swapped(
    plan: &RatePlan,
    seconds: f64,
    prefault_stack_kib: u32,
    cpus: [usize; 2],
) -> Result<Swapped, BenchError> {
    let stretches = ((seconds / 2.0).round().max(1.0) as usize) * 2;
    let stretch_s = seconds / stretches as f64;
    let (mut ours, mut theirs) = (UsHistogram::default(), UsHistogram::default());
    let mut runs = Vec::with_capacity(stretches);
    for i in 0..stretches {
        let (mine, other) = if i % 2 == 0 {
            (cpus[0], cpus[1])
        } else {
            (cpus[1], cpus[0])
        };
        let p = RatePlan {
            cpu: Some(mine),
            ..plan.clone()
        };
        let baseline = start_cyclictest(&p, stretch_s, Some(other), i)?;
        let mut m = measure_on_thread(&p, stretch_s, prefault_stack_kib)?;
        let h = stop(baseline)?;
        ours.add(&m.histogram_us);
        theirs.add(&h);
        m.cyclictest = Some(beside(Some(other), &m.histogram_us, &h));
        runs.push(m);
    }
    let (o, t) = (ours.figures()?, theirs.figures()?);
    Ok(Swapped {
        ratio: ratios(&o, &t),
        ours: o,
        ours_histogram_us: ours,
        cyclictest: t,
        stretches: runs,
    })
}

/// Ours over cyclictest's, both read in whole microseconds (a bucket read as at least 1 us).
pub fn ratios(ours: &CyclictestFigures, ct: &CyclictestFigures) -> Ratios {
    let r = |a: f64, b: f64| a / b.max(1.0);
    Ratios {
        p50: r(ours.p50_us, ct.p50_us),
        p99: r(ours.p99_us, ct.p99_us),
        p999: r(ours.p999_us, ct.p999_us),
        max: r(ours.max_us, ct.max_us),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_real_measurement_counts_plausibly() {
        // Counts only: the figures of a shared machine are whatever they are.
        let plan = RatePlan {
            rate_hz: 1000.0,
            period_ns: 1_000_000,
            priority: 10,
            cpu: None,
            plants: vec!["conveyor".into()],
        };
        let m = spawn(plan, 0.2, 64).unwrap().join().unwrap();
        let deadlines = m.wakeups + m.skipped_periods;
        assert!((150..=201).contains(&deadlines), "{m:?}");
        assert!(m.wakeups >= 1, "{m:?}");
        assert_eq!(m.latency.count, m.wakeups);
        assert!(m.min_ns <= m.p999_ns && m.p999_ns <= m.max_ns, "{m:?}");
        assert!(m.latency.p50_us >= 0.0 && m.latency.p50_us <= m.latency.max_us + 1e-3);
        assert!(m.later_than_period <= m.wakeups);
        if !m.sched_fifo {
            println!(
                "skip: SCHED_FIFO not permitted here: {:?}",
                m.setup_failures
            );
        }
    }

    #[test]
    fn cyclictest_goes_to_another_cpu() {
        assert_eq!(other_cpu(None, 1), None);
        assert_eq!(other_cpu(None, 2), Some(1));
        assert_eq!(other_cpu(Some(0), 4), Some(1));
        assert_eq!(other_cpu(Some(3), 4), Some(0));
    }

    #[test]
    fn ratios_are_ours_over_theirs() {
        let ours = CyclictestFigures {
            p50_us: 20.0,
            p99_us: 30.0,
            p999_us: 90.0,
            max_us: 500.0,
            ..Default::default()
        };
        let ct = CyclictestFigures {
            p50_us: 10.0,
            p99_us: 0.0,
            p999_us: 45.0,
            max_us: 1000.0,
            ..Default::default()
        };
        let r = ratios(&ours, &ct);
        assert_eq!((r.p50, r.p99, r.p999, r.max), (2.0, 30.0, 2.0, 0.5));
    }
}
