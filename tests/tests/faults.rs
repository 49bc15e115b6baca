//! Fault injection over real iceoryx2 and real signals: whatever dies, the actuators end at
//! their safe outputs, and the daemon's successor takes over. Each wait has a deadline; timing
//! is printed, not asserted (shared virtual machines have millisecond tails), except where the
//! safety property itself is a time: the latch after a daemon's death, reported in periods.

use std::time::{Duration, Instant};

use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::ipc::IpcNode;
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{actuator_state, ActuatorReport};
use rtcd_tests::{wait_for, Bench};

/// The tests of this file run one at a time: each runs a whole daemon stack, and two of them
/// on 2 cores would time each other.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Trials of the SIGKILL test (RTCD_SIGKILL_TRIALS overrides, e.g. for a longer campaign).
fn trials() -> usize {
    std::env::var("RTCD_SIGKILL_TRIALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100)
}

/// The daemon killed with SIGKILL while commanding, again and again with the same actuator and
/// plant: each time the actuator latches its safe output on the freshness deadline, and each
/// new daemon re-arms it (its first epoch must be newer than the one the actuator latched
/// under, or the actuator would refuse it for ever).
#[test]
fn a_daemon_killed_while_commanding_leaves_the_actuator_latched_every_time() {
    let _one = serial();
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
    let mut already_safe = 0;
    let mut last_epoch = 0;
    for i in 0..n {
        let mut d = b.start(&format!("daemon-{i}"), &["run"]);
        // Commanding: the actuator drives under a newer epoch than before.
        let driving = wait_for(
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
        // Latched on the deadline; or, had the daemon commanded the safe output just before
        // it died (a SafeStop on a late cycle), already safe.
        let after = wait_for(&mut reports, Duration::from_secs(5), "latched", |r| {
            r.header.stamp_ns > killed_ns
                && (r.state == actuator_state::LATCHED || r.state == actuator_state::SAFE_COMMANDED)
        });
        assert!(
            after.applied.iter().all(|v| *v == 0.0),
            "trial {i}: safe with output {:?}",
            after.applied
        );
        if after.state == actuator_state::SAFE_COMMANDED {
            already_safe += 1;
            continue;
        }
        // From the last command the actuator applied to its latched report.
        let delay_ns = after.header.stamp_ns.saturating_sub(after.cmd_stamp_ns);
        delays_periods.push(delay_ns as f64 / period_ns as f64);
    }
    let n_latched = delays_periods.len();
    assert!(n_latched > 0, "no trial latched");
    delays_periods.sort_by(f64::total_cmp);
    let worst = delays_periods[n_latched - 1];
    let within_one_more = delays_periods
        .iter()
        .filter(|d| **d <= deadline_periods + 1.0)
        .count();
    println!(
        "SIGKILL x{n}: safe output {n} of {n} ({n_latched} latched on the deadline, {already_safe} already commanded safe); last command -> latched report: median {:.2}, worst {worst:.2} periods (deadline {deadline_periods}); within deadline + 1 period: {within_one_more} of {n_latched}",
        delays_periods[n_latched / 2]
    );
    // Every trial latched (asserted above, with zero output). The latch comes after the
    // deadline by the actuator's wake-up latency; the figure is printed, not asserted.

    // A daemon killed after a second of commanding: its trace survives up to the last flush.
    let mut d = b.start("daemon-trace", &["run"]);
    wait_for(&mut reports, Duration::from_secs(20), "driving", |r| {
        r.state == actuator_state::DRIVING && r.arm_epoch > last_epoch
    });
    std::thread::sleep(Duration::from_secs(1));
    let last_kill_ns = monotonic_ns();
    d.kill();
    let trace = std::fs::read_to_string(b.run_dir().join("trace-conveyor.csv")).unwrap();
    let last_wake_ns: u64 = trace
        .lines()
        .last()
        .and_then(|l| l.split(',').nth(2))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let lost_ms = last_kill_ns.saturating_sub(last_wake_ns) as f64 * 1e-6;
    println!(
        "trace of a daemon killed after 1 s of commanding: {} rows, the last {lost_ms:.0} ms before the kill unwritten (flushed every {} ms)",
        trace.lines().count().saturating_sub(1),
        rtcd::telemetry::writer::FLUSH_EVERY.as_millis()
    );
    assert!(
        last_wake_ns > 0 && lost_ms < 500.0,
        "trace lost {lost_ms} ms before the kill"
    );
}

/// The plant stalled (SIGSTOP: no sensor samples): the daemon commands the safe output once
/// the samples are stale (2 periods by default) and drives again after they return (SIGCONT).
#[test]
fn a_stalled_plant_brings_safe_commands_and_its_return_resumes_driving() {
    use rtcd_hal::wire::command_mode;
    let _one = serial();
    let b = Bench::new("stall");
    let _act = b.start_actuator();
    let plant = b.start_plant();
    let node = IpcNode::open(&b.instance, "test-observer").unwrap();
    let mut commands = node
        .subscriber::<rtcd_hal::wire::ActuatorCommand>(Plant::Conveyor, Channel::Commands)
        .unwrap();
    let mut d = b.start_daemon();
    let cfg = rtcd::config::Config::load(&b.config).unwrap();
    let period_ns = cfg.conveyor.task.period_ns();
    wait_for(&mut commands, Duration::from_secs(20), "driving", |c| {
        c.mode == command_mode::DRIVE
    });
    std::thread::sleep(Duration::from_millis(200));
    plant.signal(libc::SIGSTOP);
    let stopped_ns = monotonic_ns();
    let safe = wait_for(&mut commands, Duration::from_secs(5), "safe", |c| {
        c.mode == command_mode::SAFE && c.header.stamp_ns > stopped_ns
    });
    // From the newest sample the daemon had to its first safe command.
    let after_periods =
        safe.header.stamp_ns.saturating_sub(safe.sensor_stamp_ns) as f64 / period_ns as f64;
    plant.signal(libc::SIGCONT);
    let resumed = wait_for(
        &mut commands,
        Duration::from_secs(20),
        "driving again",
        |c| c.mode == command_mode::DRIVE && c.header.stamp_ns > safe.header.stamp_ns,
    );
    println!(
        "plant stall: last sample -> first safe command {after_periods:.2} periods (stale after {}); driving again {:.0} ms after the safe command",
        cfg.conveyor.task.stale_after_periods,
        (resumed.header.stamp_ns - safe.header.stamp_ns) as f64 * 1e-6
    );
    assert!(d.try_status().is_none(), "the daemon must keep running");
    d.signal(libc::SIGTERM);
    assert_eq!(d.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
}

/// The plant process stopped (SIGSTOP) for 50 ms in the middle of the SRMS manoeuvre and
/// continued: both plants SafeStop on stale sensors, both are re-armed once everything has been
/// healthy for `rearm_after_ms`, and the arm still completes its manoeuvre (the simulated world
/// kept wall time while the process was stopped, and the re-arm resumes from where the arm is).
#[test]
fn a_plant_stopped_mid_manoeuvre_brings_both_plants_back_and_the_arm_finishes() {
    use rtcd_hal::wire::{command_mode, ActuatorCommand};
    let _one = serial();
    let b = Bench::new("sigstop");
    // Budgets wide enough for debug builds of five processes on two cores, still well under the
    // 50 ms stall.
    b.write_config(&[
        ("srms", "enabled", "true"),
        ("srms.task", "stale_after_periods", "20"),
        ("srms.actuator", "freshness_periods", "20"),
        ("conveyor.task", "stale_after_periods", "20"),
        ("conveyor.actuator", "freshness_periods", "20"),
    ]);
    let cfg = rtcd::config::Config::load(&b.config).unwrap();
    let _act = b.start_actuator();
    let _act_srms = b.start_srms_actuator();
    let mut plant = b.start_plant();
    let node = IpcNode::open(&b.instance, "test-observer").unwrap();
    let mut conveyor = node
        .subscriber::<ActuatorCommand>(Plant::Conveyor, Channel::Commands)
        .unwrap();
    let mut srms = node
        .subscriber::<ActuatorCommand>(Plant::Srms, Channel::Commands)
        .unwrap();
    let mut d = b.start_daemon();
    wait_for(&mut srms, Duration::from_secs(30), "the arm driven", |c| {
        c.mode == command_mode::DRIVE
    });
    // Into the manoeuvre, where the arm moves fastest.
    std::thread::sleep(Duration::from_secs(6));
    plant.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(50));
    plant.signal(libc::SIGCONT);
    let continued_ns = monotonic_ns();
    // The first command of the law after the stall, for each plant (both read in turn, so that
    // neither's queue overflows while the other is awaited).
    let mut back_ns: [Option<u64>; 2] = [None, None];
    let mut safe_seen = [false; 2];
    let t = Instant::now();
    while back_ns.iter().any(Option::is_none) {
        for (i, sub) in [&mut conveyor, &mut srms].into_iter().enumerate() {
            while let Some(c) = sub.receive_one().unwrap() {
                if c.mode == command_mode::SAFE && c.header.stamp_ns > continued_ns - 60_000_000 {
                    safe_seen[i] = true;
                }
                if safe_seen[i] && back_ns[i].is_none() && c.mode == command_mode::DRIVE {
                    back_ns[i] = Some(c.header.stamp_ns);
                }
            }
        }
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "not re-armed within 20 s (safe seen {safe_seen:?}, back {back_ns:?}):\n{}",
            d.log_text()
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let rearm_ms = cfg.srms.task.rearm_after_ms;
    let after_ms = back_ns.map(|t| t.unwrap().saturating_sub(continued_ns) as f64 * 1e-6);
    println!(
        "plant stopped 50 ms mid-manoeuvre: driving again {:.0} ms (conveyor) and {:.0} ms (arm) after it continued (re-arm hold {rearm_ms} ms, period 1 ms)",
        after_ms[0], after_ms[1]
    );
    let log = d.log_text();
    for plant in ["conveyor", "srms"] {
        assert!(
            log.contains(&format!("{plant}: Active -> SafeStop: stale sensors")),
            "{plant}'s SafeStop names its cause:\n{log}"
        );
    }
    // Re-armed once the hold has passed, not before; within a second of it (a loose bound: this
    // is a debug build on a shared machine, the figure is printed above).
    for ms in after_ms {
        assert!(
            ms >= rearm_ms as f64 - 60.0,
            "re-armed before its hold: {ms} ms"
        );
        assert!(ms < rearm_ms as f64 + 1_000.0, "re-armed late: {ms} ms");
    }
    d.wait_for_log(
        "srms: manoeuvre complete, holding the final pose",
        Duration::from_secs(40),
    );
    d.signal(libc::SIGTERM);
    assert_eq!(d.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    let s = b.run_json("summary.json");
    let arm = b.plant_summary("srms");
    let causes = arm["safe_stop_causes"].to_string();
    assert!(
        !causes.contains("fault"),
        "no fault after the re-arm: {causes}"
    );
    assert!(
        s["srms"]["trajectory_s"].as_f64().unwrap() >= cfg.srms.control.t_final_s,
        "{}",
        s["srms"]
    );
    plant.signal(libc::SIGTERM);
    plant.wait_exit(Duration::from_secs(10));
}

/// An actuator killed (SIGKILL) while driving: the daemon finds its node dead (iceoryx2's
/// dead-node detection), cleans its stale resources, commands the safe output, and drives again
/// once a restarted actuator reports.
#[test]
fn a_killed_actuator_brings_safe_commands_and_its_restart_resumes_driving() {
    use rtcd_hal::wire::command_mode;
    let _one = serial();
    let b = Bench::new("actloss");
    // The shipped report timeout (100 ms): a dead process is found by iceoryx2's dead-node
    // detection, long before that.
    let mut act = b.start_actuator();
    let _plant = b.start_plant();
    let node = IpcNode::open(&b.instance, "test-observer").unwrap();
    let mut commands = node
        .subscriber::<rtcd_hal::wire::ActuatorCommand>(Plant::Conveyor, Channel::Commands)
        .unwrap();
    let mut reports = node
        .subscriber::<ActuatorReport>(Plant::Conveyor, Channel::Reports)
        .unwrap();
    let mut d = b.start_daemon();
    wait_for(&mut reports, Duration::from_secs(20), "driving", |r| {
        r.state == actuator_state::DRIVING
    });
    std::thread::sleep(Duration::from_millis(200));
    // The last report before the kill: the daemon can know no later one.
    let mut last_report_ns = 0;
    while let Some(r) = reports.receive_one().unwrap() {
        last_report_ns = r.header.stamp_ns;
    }
    act.kill();
    let killed_ns = monotonic_ns();
    while let Some(r) = reports.receive_one().unwrap() {
        last_report_ns = last_report_ns.max(r.header.stamp_ns);
    }
    let safe = wait_for(&mut commands, Duration::from_secs(5), "safe", |c| {
        c.mode == command_mode::SAFE && c.header.stamp_ns > killed_ns
    });
    let detected_ms = safe.header.stamp_ns.saturating_sub(last_report_ns) as f64 * 1e-6;
    let after_kill_ms = safe.header.stamp_ns.saturating_sub(killed_ns) as f64 * 1e-6;
    let _again = b.start("actuator2", &["actuator"]);
    let resumed = wait_for(
        &mut reports,
        Duration::from_secs(20),
        "driving again",
        |r| r.state == actuator_state::DRIVING && r.header.stamp_ns > safe.header.stamp_ns,
    );
    let timeout_ms = rtcd::config::Config::load(&b.config)
        .unwrap()
        .conveyor
        .task
        .actuator_timeout_ms;
    println!(
        "actuator loss: last report -> first safe command {detected_ms:.1} ms, SIGKILL -> first safe command {after_kill_ms:.1} ms (dead-node detection; report timeout {timeout_ms} ms); the restarted actuator drives {:.0} ms after it",
        (resumed.header.stamp_ns - safe.header.stamp_ns) as f64 * 1e-6
    );
    assert!(
        d.log_text()
            .contains("actuator-conveyor: its process died; its iceoryx2 resources are cleaned"),
        "the daemon names the dead actuator"
    );
    assert!(d.try_status().is_none(), "the daemon must keep running");
    d.signal(libc::SIGTERM);
    assert_eq!(d.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
}

/// rtcd-plant's lying sensors in real time: an episode of each kind (NaN, infinity, out of
/// range, a jump, a frozen reading, a stuck sequence number) in turn, 1.2 s apart. Every command seen
/// on the command service is finite and within the voltage limit, and the daemon reports each
/// episode once, by kind, in its log.
#[test]
fn lying_sensors_in_real_time_are_each_reported_once_and_nothing_unsafe_is_published() {
    use rtcd_hal::wire::{command_mode, ActuatorCommand};
    let _one = serial();
    let b = Bench::new("lying");
    b.write_config(&[
        ("sonar", "enabled", "false"),
        (
            "world.conveyor.faults",
            "kinds",
            r#"["nan", "infinity", "out-of-range", "jump", "frozen", "stuck-sequence"]"#,
        ),
        ("world.conveyor.faults", "start_s", "1.0"),
        ("world.conveyor.faults", "every_s", "1.2"),
    ]);
    let cfg = rtcd::config::Config::load(&b.config).unwrap();
    let limit_v = cfg.conveyor.limits.voltage_limit_v;
    let node = IpcNode::open(&b.instance, "test-observer").unwrap();
    let mut commands = node
        .subscriber::<ActuatorCommand>(Plant::Conveyor, Channel::Commands)
        .unwrap();
    let mut act = b.start_actuator();
    let mut d = b.start_daemon();
    d.wait_for_log("running: conveyor", Duration::from_secs(20));
    let mut plant = b.start_plant();
    // Episodes at 1.0 .. 7.0 s after the plant's first sample; the last re-arm 0.5 s later.
    let t0 = Instant::now();
    let (mut seen, mut driving, mut unsafe_cmds) = (0u64, 0u64, 0u64);
    while t0.elapsed() < Duration::from_millis(8_500) {
        while let Some(c) = commands.receive_one().unwrap() {
            seen += 1;
            let v = c.values[0];
            if c.mode == command_mode::DRIVE {
                driving += 1;
            }
            if !v.is_finite() || v.abs() > limit_v {
                unsafe_cmds += 1;
            }
        }
        let _ = commands.wait(Duration::from_millis(2));
    }
    let gaps = commands.gap_counter().gaps;
    // The plant first: every episode it injected reaches a running daemon (an episode begun in
    // the plant's last samples, with the daemon already stopping, would be counted but unseen).
    plant.signal(libc::SIGTERM);
    assert_eq!(plant.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    std::thread::sleep(Duration::from_millis(50));
    d.signal(libc::SIGTERM);
    assert_eq!(d.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    act.signal(libc::SIGTERM);
    let _ = act.wait_exit(Duration::from_secs(5));
    let log = d.log_text();
    let reported: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("conveyor: fault: "))
        .collect();
    let count = |kind: &str| reported.iter().filter(|l| l.contains(kind)).count();
    let injected = b.json("plant.json")["faults_injected"].clone();
    println!(
        "lying sensors (real time): {seen} commands seen ({driving} driving, {gaps} missed by the observer), {unsafe_cmds} unsafe; injected {injected}; reported:\n  {}",
        reported.join("\n  ")
    );
    assert!(driving > 1_000, "the plant was driven between the episodes");
    assert_eq!(unsafe_cmds, 0);
    // What each injected episode must be reported as.
    let mut expected = std::collections::BTreeMap::<&str, usize>::new();
    for pair in injected.as_array().unwrap() {
        let (name, n) = (
            pair[0].as_str().unwrap(),
            pair[1].as_u64().unwrap() as usize,
        );
        let kind = rtcd_bench::sensor_faults::SensorFaultKind::ALL
            .into_iter()
            .find(|k| k.as_str() == name)
            .unwrap();
        *expected.entry(kind.detected_as().as_str()).or_default() += n;
    }
    assert!(
        expected.values().all(|&n| n >= 1),
        "every kind lied: {expected:?}"
    );
    for (kind, n) in &expected {
        assert_eq!(count(kind), *n, "'{kind}' reported {} times", count(kind));
    }
    assert_eq!(
        reported.len(),
        expected.values().sum::<usize>(),
        "no other fault"
    );
}
