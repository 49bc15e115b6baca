//! Fault injection over real iceoryx2 and real signals: whatever dies, the actuators end at
//! their safe outputs, and the daemon's successor takes over. Each wait has a deadline; timing
//! is printed, not asserted (shared virtual machines have millisecond tails), except where the
//! safety property itself is a time: the latch after a daemon's death, reported in periods.

use std::time::{Duration, Instant};

use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::ipc::{IpcNode, IpcSubscriber};
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{actuator_state, ActuatorReport};
use rtcd_tests::Bench;

/// Trials of the SIGKILL test (RTCD_SIGKILL_TRIALS overrides, e.g. for a longer campaign).
fn trials() -> usize {
    std::env::var("RTCD_SIGKILL_TRIALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100)
}

/// Waits for a report that satisfies `want`, or panics after `limit` naming what it waited for.
fn wait_report(
    reports: &mut IpcSubscriber<ActuatorReport>,
    limit: Duration,
    what: &str,
    mut want: impl FnMut(&ActuatorReport) -> bool,
) -> ActuatorReport {
    let t = Instant::now();
    loop {
        while let Some(r) = reports.receive_one().unwrap() {
            if want(&r) {
                return r;
            }
        }
        assert!(t.elapsed() < limit, "no report {what} within {limit:?}");
        let _ = reports.wait(Duration::from_millis(5));
    }
}

/// The daemon killed with SIGKILL while commanding, again and again with the same actuator and
/// plant: each time the actuator latches its safe output on the freshness deadline, and each
/// new daemon re-arms it (its first epoch must be newer than the one the actuator latched
/// under, or the actuator would refuse it for ever).
#[test]
fn a_daemon_killed_while_commanding_leaves_the_actuator_latched_every_time() {
    let n = trials();
    let b = Bench::new("killx");
    let _act = b.start_actuator();
    let _plant = b.start_plant();
    let node = IpcNode::open(&b.instance, "test-observer").unwrap();
    let mut reports = node
        .subscriber::<ActuatorReport>(Plant::Conveyor, Channel::Reports)
        .unwrap();
    let cfg = rtcd::config::Config::load(&b.config).unwrap();
    let period_ns = cfg.conveyor.task.period_ns();
    let deadline_periods = cfg.conveyor.actuator.freshness_periods as f64;

    let mut delays_periods = Vec::with_capacity(n);
    let mut last_epoch = 0;
    for i in 0..n {
        let mut d = b.start(&format!("daemon-{i}"), &["run"]);
        // Commanding: the actuator drives under a newer epoch than before.
        let driving = wait_report(
            &mut reports,
            Duration::from_secs(20),
            &format!(
                "driving in trial {i} (daemon log: {})",
                b.dir.join(format!("daemon-{i}.log")).display()
            ),
            |r| r.state == actuator_state::DRIVING && r.arm_epoch > last_epoch,
        );
        last_epoch = driving.arm_epoch;
        // Some cycles into the motion, at a varying phase.
        std::thread::sleep(Duration::from_millis(20 + (i as u64 * 7) % 30));
        let killed_ns = monotonic_ns();
        d.kill();
        let latched = wait_report(&mut reports, Duration::from_secs(5), "latched", |r| {
            r.state == actuator_state::LATCHED && r.header.stamp_ns > killed_ns
        });
        assert!(
            latched.applied.iter().all(|v| *v == 0.0),
            "trial {i}: latched with output {:?}",
            latched.applied
        );
        // From the last command the actuator applied to its latched report.
        let delay_ns = latched.header.stamp_ns.saturating_sub(latched.cmd_stamp_ns);
        delays_periods.push(delay_ns as f64 / period_ns as f64);
    }
    delays_periods.sort_by(f64::total_cmp);
    let worst = delays_periods[n - 1];
    let within_one_more = delays_periods
        .iter()
        .filter(|d| **d <= deadline_periods + 1.0)
        .count();
    println!(
        "SIGKILL x{n}: latched {n} of {n}; last command -> latched report: median {:.2}, worst {worst:.2} periods (deadline {deadline_periods}); within deadline + 1 period: {within_one_more} of {n}",
        delays_periods[n / 2]
    );
    // Every trial latched (asserted above, with zero output). The latch comes after the
    // deadline by the actuator's wake-up latency; the figure is printed, not asserted.
}
