//! rtcd as separate processes over real iceoryx2: start-up, stop, freshness, hygiene, reload.
//! Timing is printed, never asserted (shared virtual machines have millisecond tails); each wait
//! has a deadline so no test can hang.

use std::time::Duration;

use rtcd_tests::{rtcd_bin, Bench};

const START: Duration = Duration::from_secs(20);
// The supervisor logs the state it sees; a one-cycle Ready may be skipped over in the log.
const ACTIVE: &str = "-> Active";

#[test]
fn sigterm_during_motion_stops_safely_exits_zero_and_leaves_nothing_in_shared_memory() {
    let b = Bench::new("sigterm");
    let mut act = b.start_actuator();
    let mut plant = b.start_plant();
    let mut d = b.start_daemon();
    d.wait_for_log(ACTIVE, START);
    std::thread::sleep(Duration::from_millis(700));
    let (nodes, services) = rtcd_hal::ipc::instance_resources(&b.instance).unwrap();
    assert!(
        nodes >= 3 && services >= 3,
        "running: {nodes} nodes, {services} services"
    );
    d.signal(libc::SIGTERM);
    let (st, took) = d.wait_exit(Duration::from_secs(5));
    println!(
        "daemon exit after SIGTERM: {:.1} ms",
        took.as_secs_f64() * 1e3
    );
    assert_eq!(st.code(), Some(0), "{}", d.log_text());
    act.signal(libc::SIGTERM);
    plant.signal(libc::SIGTERM);
    assert_eq!(act.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    assert_eq!(plant.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    // The last thing the actuator applied is the safe output the daemon commanded.
    let a = b.json("actuator.json");
    assert_eq!(a["final_output"].as_f64(), Some(0.0), "{a}");
    assert_eq!(a["command_gaps"].as_u64(), Some(0), "{a}");
    let s = b.run_json("summary.json");
    let p = &s["plants"][0];
    assert!(p["safe_commands_sent"].as_u64().unwrap() >= 1, "{p}");
    assert!(p["commands_sent"].as_u64().unwrap() > 100, "{p}");
    assert_eq!(s["trace_records_dropped"].as_u64(), Some(0));
    assert!(b.run_dir().join("trace-conveyor.csv").exists());
    // Nothing of the instance is left in shared memory: no node, alive or dead, no service.
    let (nodes, services) = rtcd_hal::ipc::instance_resources(&b.instance).unwrap();
    assert_eq!((nodes, services), (0, 0), "left in iceoryx2's registry");
}

#[test]
fn a_killed_daemon_leaves_the_actuator_latched_at_its_safe_output() {
    let b = Bench::new("sigkill");
    // Budgets wide enough that a loaded machine's late wake-ups do not SafeStop the daemon
    // before the kill: a daemon killed in SafeStop leaves the drive commanded safe, not latched.
    b.write_config(&[("conveyor.task", "stale_after_periods", "50")]);
    let mut act = b.start_actuator();
    let _plant = b.start_plant();
    let mut d = b.start_daemon();
    d.wait_for_log(ACTIVE, START);
    std::thread::sleep(Duration::from_millis(300));
    d.kill();
    act.wait_for_log("safe output latched", Duration::from_secs(5));
    act.signal(libc::SIGTERM);
    act.wait_exit(Duration::from_secs(5));
    let a = b.json("actuator.json");
    assert_eq!(a["final_output"].as_f64(), Some(0.0), "{a}");
    assert!(a["latches"].as_u64().unwrap() >= 1, "{a}");
}

#[test]
fn a_restart_after_a_crash_cleans_the_stale_resources_and_runs() {
    let b = Bench::new("restart");
    let _act = b.start_actuator();
    let _plant = b.start_plant();
    let mut d = b.start_daemon();
    d.wait_for_log(ACTIVE, START);
    std::thread::sleep(Duration::from_millis(300));
    d.kill(); // SIGKILL and reap: its node is now dead, its shared memory stale.
    let killed_run = b.run_dir();
    let killed_trace = killed_run.join("trace-conveyor.csv");
    let killed_rows = std::fs::read_to_string(&killed_trace)
        .unwrap()
        .lines()
        .count();
    assert!(
        killed_rows > 100,
        "{killed_rows} rows in {}",
        killed_trace.display()
    );
    let mut again = b.start("daemon2", &["run"]);
    again.wait_for_log("cleaned the stale iceoryx2 resources", START);
    again.wait_for_log(ACTIVE, START);
    again.signal(libc::SIGTERM);
    assert_eq!(again.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    // The new run wrote a folder of its own; the killed run's trace is as it was left.
    assert_ne!(b.run_dir(), killed_run);
    assert_eq!(
        std::fs::read_to_string(&killed_trace)
            .unwrap()
            .lines()
            .count(),
        killed_rows
    );
    assert!(killed_run.join("run.json").exists());
    assert!(!killed_run.join("summary.json").exists());
    assert!(b.run_dir().join("summary.json").exists());
}

#[test]
fn a_second_daemon_on_the_same_services_is_refused() {
    let b = Bench::new("second");
    let mut first = b.start_daemon();
    first.wait_for_log("running: conveyor", START);
    let mut second = b.start("daemon2", &["run"]);
    let (st, _) = second.wait_exit(START);
    assert_eq!(st.code(), Some(69), "{}", second.log_text());
    let log = second.log_text();
    assert!(log.contains("another rtcd daemon of instance"), "{log}");
    assert!(
        first.try_status().is_none(),
        "the first daemon must keep running"
    );
    first.signal(libc::SIGTERM);
    assert_eq!(first.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
}

#[test]
fn without_plant_and_actuator_the_daemon_waits_in_init_and_still_stops() {
    let b = Bench::new("alone");
    b.write_config(&[]);
    let mut d = b.start_daemon();
    d.wait_for_log("conveyor stays in Init: waiting for sensor samples", START);
    d.signal(libc::SIGINT);
    assert_eq!(d.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    let s = b.run_json("summary.json");
    assert_eq!(
        s["plants"][0]["commands_sent"].as_u64(),
        Some(0),
        "no command outside Active"
    );
    assert_eq!(s["plants"][0]["safe_commands_sent"].as_u64(), Some(0));
}

#[test]
fn sighup_refuses_an_invalid_config_and_applies_a_valid_one() {
    let b = Bench::new("reload");
    let mut d = b.start_daemon();
    d.wait_for_log("running: conveyor", START);
    std::fs::write(&b.config, "[conveyor.task]\nrate_hz = -5\n").unwrap();
    d.signal(libc::SIGHUP);
    d.wait_for_log(
        "reload refused, the running configuration stays in force",
        START,
    );
    assert!(d.log_text().contains("conveyor.task.rate_hz"));
    assert!(
        d.try_status().is_none(),
        "an invalid reload must not stop the daemon"
    );
    b.write_config(&[("conveyor.control", "kp_v_per_m", "500.0")]);
    d.signal(libc::SIGHUP);
    d.wait_for_log("applied", START);
    d.signal(libc::SIGTERM);
    assert_eq!(d.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    let s = b.run_json("summary.json");
    assert_eq!(s["reloads_applied"].as_u64(), Some(1));
    assert_eq!(s["reloads_refused"].as_u64(), Some(1));
}

#[test]
fn check_config_gives_one_line_and_exit_78_on_invalid_files() {
    let b = Bench::new("check");
    let ok = std::process::Command::new(rtcd_bin())
        .args(["check-config", b.config.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(ok.status.code(), Some(0));
    for (text, key) in [
        ("[conveyor.task]\nrate_hz = 0\n", "conveyor.task.rate_hz"),
        ("unknown_key = 1\n", "unknown_key"),
        ("[conveyor\n", "line 1"),
        (
            "[conveyor.actuator]\nfreshness_periods = 0\n",
            "freshness_periods",
        ),
    ] {
        std::fs::write(&b.config, text).unwrap();
        let out = std::process::Command::new(rtcd_bin())
            .args(["check-config", b.config.to_str().unwrap()])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(78), "{text}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(key), "{err}");
    }
    let missing = std::process::Command::new(rtcd_bin())
        .args(["run", "--config", "/nonexistent/rtcd.toml"])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/rtcd.toml"));
}

#[test]
fn a_reflector_in_the_protective_zone_stops_the_conveyor_and_its_removal_resumes_it() {
    let b = Bench::new("zone");
    let intruders = b.dir.join("intruders.toml");
    b.write_config(&[
        ("sonar", "enabled", "true"),
        (
            "world.sonar",
            "intruder_file",
            &format!("{:?}", intruders.display().to_string()),
        ),
    ]);
    let _act = b.start_actuator();
    let mut plant = b.start_plant();
    let mut d = b.start_daemon();
    d.wait_for_log(ACTIVE, START);
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        !d.log_text().contains("protective stop"),
        "{}",
        d.log_text()
    );
    std::fs::write(
        &intruders,
        "[[reflectors]]\nrange_m = 1.0\nbearing_deg = 3.0\nstrength = 200.0\n",
    )
    .unwrap();
    d.wait_for_log("protective stop", START);
    std::fs::remove_file(&intruders).unwrap();
    d.wait_for_log("protective zone clear, motion resumes", START);
    d.signal(libc::SIGTERM);
    assert_eq!(d.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    plant.signal(libc::SIGTERM);
    plant.wait_exit(Duration::from_secs(5));
    let s = b.run_json("summary.json");
    let sonar = &s["sonar"];
    assert!(sonar["pings_processed"].as_u64().unwrap() > 10, "{sonar}");
    assert!(
        s["plants"][0]["protective_stops"].as_u64().unwrap() >= 1,
        "{}",
        s["plants"][0]
    );
    let p = b.json("plant.json");
    assert!(p["sonar_frames"].as_u64().unwrap() > 10, "{p}");
    assert_eq!(p["sonar_errors"].as_u64(), Some(0), "{p}");
}

#[test]
fn an_intruder_stops_the_srms_arm_and_its_removal_resumes_the_manoeuvre() {
    let b = Bench::new("srms-zone");
    let intruders = b.dir.join("intruders.toml");
    // Generous freshness: this test is about the protective stop, and debug builds of four
    // processes on two cores have millisecond tails.
    b.write_config(&[
        ("srms", "enabled", "true"),
        ("srms.task", "stale_after_periods", "50"),
        ("srms.actuator", "freshness_periods", "50"),
        (
            "world.sonar",
            "intruder_file",
            &format!("{:?}", intruders.display().to_string()),
        ),
    ]);
    let _act = b.start_actuator();
    let mut act_srms = b.start_srms_actuator();
    let mut plant = b.start_plant();
    let mut d = b.start_daemon();
    // The supervisor logs the state it sees: Ready may be skipped over.
    let t0 = std::time::Instant::now();
    while !["srms: Init -> Active", "srms: Ready -> Active"]
        .iter()
        .any(|n| d.log_text().contains(n))
    {
        assert!(t0.elapsed() < START, "srms never Active:\n{}", d.log_text());
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        !d.log_text().contains("srms: protective stop"),
        "{}",
        d.log_text()
    );
    std::fs::write(
        &intruders,
        "[[reflectors]]\nrange_m = 1.0\nbearing_deg = 3.0\nstrength = 200.0\n",
    )
    .unwrap();
    d.wait_for_log("srms: protective stop", START);
    // Past the ramp (1 s): the reference has halted and the arm holds.
    std::thread::sleep(Duration::from_millis(1500));
    std::fs::remove_file(&intruders).unwrap();
    d.wait_for_log("srms: protective zone clear, the manoeuvre resumes", START);
    // The clock ramps back to speed over stop_ramp_s (1 s), then runs.
    std::thread::sleep(Duration::from_millis(1500));
    d.signal(libc::SIGTERM);
    assert_eq!(d.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    act_srms.signal(libc::SIGTERM);
    assert_eq!(act_srms.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    plant.signal(libc::SIGTERM);
    plant.wait_exit(Duration::from_secs(10));
    let p = b.plant_summary("srms");
    assert!(p["protective_stops"].as_u64().unwrap() >= 1, "{p}");
    // The trace: the reference's clock halted during the stop and ran again after it.
    let trace = std::fs::read_to_string(b.run_dir().join("trace-srms.csv")).unwrap();
    let rows: Vec<Vec<f64>> = trace
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let (mode, traj_s, rate) = (7, 22, 23);
    let stopped: Vec<&Vec<f64>> = rows
        .iter()
        .filter(|r| r[mode] == 3.0 && r[rate] == 0.0)
        .collect();
    assert!(stopped.len() > 100, "the reference must halt");
    let s_halt = stopped[0][traj_s];
    assert!(
        stopped.iter().all(|r| r[traj_s] == s_halt),
        "halted means halted"
    );
    let s_end = rows.last().unwrap()[traj_s];
    assert!(s_end > s_halt + 0.3, "resumed: {s_halt} -> {s_end}");
    // Every joint's angle and rate is in the trace, and the manoeuvre moved the joints.
    let header: Vec<&str> = trace.lines().next().unwrap().split(',').collect();
    for j in 1..=6 {
        for name in [format!("theta_{j}_rad"), format!("theta_dot_{j}_rad_s")] {
            let col = header
                .iter()
                .position(|h| *h == name)
                .unwrap_or_else(|| panic!("no column {name} in the SRMS trace: {header:?}"));
            assert!(
                rows.iter().all(|r| r[col].is_finite()),
                "{name}: not finite"
            );
        }
    }
    let theta_2 = header.iter().position(|h| *h == "theta_2_rad").unwrap();
    let moved = (rows.last().unwrap()[theta_2] - rows[0][theta_2]).abs();
    assert!(moved > 1e-4, "theta_2 moved {moved} rad over the run");
    let a = b.json("actuator-srms.json");
    assert_eq!(a["final_output"].as_f64(), Some(0.0), "{a}");
}
