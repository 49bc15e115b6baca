//! The Python drive (drives/python/rtcd_drive.py) where the Rust actuator stands: the real daemon
//! and the simulated conveyor plant as processes over iceoryx2, held to what processes.rs holds
//! the Rust actuator to: armed, applying and reporting; latched at its safe output when the daemon
//! is killed; re-armed by a new daemon. Timing is printed, never asserted; every wait has a
//! deadline.
//!
//! Needs python3 (3.11 or newer, for tomllib) with iceoryx2's Python package at the version
//! Cargo.lock builds; without them each test fails with one line that says what to install.

use std::path::PathBuf;
use std::process::Command;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::device::{Sink, Source};
use rtcd_hal::ipc::{live_node_exists, IpcNode, IpcSubscriber};
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{actuator_state, command_mode, ActuatorCommand, ActuatorReport, Header};
use rtcd_tests::{wait_for, Bench, Child};

const START: Duration = Duration::from_secs(20);
// The supervisor logs the state it sees; a one-cycle Ready may be skipped over in the log.
const ACTIVE: &str = "-> Active";
/// The role the daemon's death watch looks for (daemon/src/peers.rs).
const ROLE: &str = "actuator-conveyor";

/// One bench at a time. iceoryx2 removes every dead node's resources whenever a node is created
/// (its `cleanup_dead_nodes_on_creation`), so another test's processes starting between a kill
/// and the next daemon's start would clean the killed daemon's node before that daemon can.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A bench whose budgets are generous: these tests are about the drive's protocol, and debug
/// builds of several processes on two shared cores have tails of several milliseconds (the
/// shipped 2 ms sensor and 3 ms drive budgets would send the plant to SafeStop now and then).
fn bench(name: &str) -> Bench {
    let b = Bench::new(name);
    b.write_config(&[
        ("conveyor.task", "stale_after_periods", "50"),
        ("conveyor.actuator", "freshness_periods", "50"),
    ]);
    b
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The iceoryx2 release the workspace builds, from Cargo.lock.
fn iceoryx2_version() -> String {
    let lock = std::fs::read_to_string(repo().join("Cargo.lock")).unwrap();
    let mut lines = lock.lines();
    while let Some(line) = lines.next() {
        if line == "name = \"iceoryx2\"" {
            let v = lines.next().unwrap_or_default();
            return v
                .strip_prefix("version = \"")
                .and_then(|v| v.strip_suffix('"'))
                .unwrap_or_else(|| panic!("Cargo.lock: {v:?} after iceoryx2's name"))
                .to_string();
        }
    }
    panic!("Cargo.lock has no iceoryx2");
}

/// python3 with iceoryx2's package at the workspace's release, or one line saying what to install.
fn require_python() {
    let want = iceoryx2_version();
    let install = format!("python3 -m pip install iceoryx2=={want}");
    let probe = "import sys, importlib.metadata as m; \
                 print(sys.version_info >= (3, 11), sys.version.split()[0], m.version('iceoryx2'))";
    let out = match Command::new("python3").args(["-c", probe]).output() {
        Ok(out) => out,
        Err(e) => {
            panic!("python3 cannot be run ({e}): install Python 3.11 or newer, then `{install}`")
        }
    };
    let text = String::from_utf8_lossy(&out.stdout);
    let words: Vec<&str> = text.split_whitespace().collect();
    match (out.status.success(), words.as_slice()) {
        (true, ["True", _, found]) if *found == want => {}
        (true, ["True", _, found]) => {
            panic!("python3 has iceoryx2 {found}, the workspace builds {want}: `{install}`")
        }
        (true, [_, version, _]) => {
            panic!("python3 is {version}: the drive needs Python 3.11 or newer (tomllib)")
        }
        _ => panic!("python3 has no iceoryx2 package: `{install}`"),
    }
}

/// The Python drive with this bench's configuration: log `python-drive.log`, stats in
/// `actuator.json` (where the Rust actuator writes them in processes.rs).
fn start_python_drive(b: &Bench) -> Child {
    require_python();
    let stats = b.dir.join("actuator.json");
    let mut cmd = Command::new("python3");
    cmd.arg(repo().join("drives/python/rtcd_drive.py"))
        .args(["--config", b.config.to_str().unwrap()])
        .args(["--plant", "conveyor", "--stats", stats.to_str().unwrap()])
        .env("PYTHONUNBUFFERED", "1");
    b.spawn("python-drive", cmd)
}

/// A subscriber of the drive's reports, beside the daemon's and the plant's.
fn watch_reports(b: &Bench) -> (IpcNode, IpcSubscriber<ActuatorReport>) {
    let node = IpcNode::open(&b.instance, "test-watch").unwrap();
    let sub = node
        .subscriber::<ActuatorReport>(Plant::Conveyor, Channel::Reports)
        .unwrap();
    (node, sub)
}

/// Waits until the newest report says the drive is driving (not a SafeStop's safe output, after
/// which no latch would follow a kill), and returns it.
fn newest_report_driving(reports: &mut IpcSubscriber<ActuatorReport>) -> ActuatorReport {
    let t = Instant::now();
    loop {
        if let (Some(r), _) = reports.read_latest().unwrap() {
            if r.state == actuator_state::DRIVING {
                return r;
            }
        }
        assert!(t.elapsed() < START, "the drive never reported driving");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn the_python_drive_s_wire_types_have_rust_s_layout_and_names() {
    require_python();
    let out = Command::new("python3")
        .arg(repo().join("drives/python/rtcd_drive.py"))
        .arg("--layout")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let python: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    macro_rules! rust {
        ($t:ty { $($f:ident),* $(,)? }) => {
            serde_json::json!({
                "size": core::mem::size_of::<$t>(),
                "align": core::mem::align_of::<$t>(),
                "fields": { $(stringify!($f): core::mem::offset_of!($t, $f)),* },
            })
        };
    }
    let rust = [
        ("Header", rust!(Header { seq, stamp_ns })),
        (
            "ActuatorCommand",
            rust!(ActuatorCommand {
                header,
                mode,
                arm_epoch,
                n_channels,
                _pad,
                values,
                sensor_seq,
                sensor_stamp_ns,
                cycle_deadline_ns,
                cycle_wake_ns,
            }),
        ),
        (
            "ActuatorReport",
            rust!(ActuatorReport {
                header,
                state,
                arm_epoch,
                n_channels,
                _pad,
                applied,
                cmd_seq,
                cmd_stamp_ns,
                sensor_stamp_ns,
                commands_received,
                command_gaps,
                commands_refused,
                clamps,
                latches,
            }),
        ),
    ];
    // The type names as hal's test generated them into the C header from `type_name()`.
    let header = std::fs::read_to_string(repo().join("hal/include/rtcd_wire.h")).unwrap();
    for (name, want) in rust {
        let mut py = python[name].clone();
        let type_name = py
            .as_object_mut()
            .and_then(|o| o.remove("type_name"))
            .unwrap_or_else(|| panic!("the Python drive has no {name}: {python}"));
        assert_eq!(py, want, "{name}: Python's layout (left) is not Rust's");
        let define = format!("{} {type_name}\n", c_type_name_macro(name));
        assert!(
            header.contains(&define),
            "{name}: the Python type name {type_name} is not the Rust one (no `#define {define}` in hal/include/rtcd_wire.h)"
        );
    }
}

/// `RTCD_TYPE_NAME_ACTUATOR_COMMAND` for `ActuatorCommand`, as hal/include/rtcd_wire.h has it.
fn c_type_name_macro(rust: &str) -> String {
    let mut out = String::from("#define RTCD_TYPE_NAME");
    for c in rust.chars() {
        if c.is_ascii_uppercase() {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

#[test]
fn sigterm_during_motion_with_the_python_drive_stops_safely_exits_zero_and_leaves_nothing() {
    let _serial = serial();
    let b = bench("py-sigterm");
    let mut act = start_python_drive(&b);
    let mut plant = b.start_plant();
    let mut d = b.start_daemon();
    d.wait_for_log(ACTIVE, START);
    std::thread::sleep(Duration::from_millis(700));
    assert!(
        live_node_exists(&b.instance, ROLE).unwrap(),
        "no live node rtcd.{}.{ROLE}: the daemon's death watch would not see the drive",
        b.instance
    );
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
    assert_eq!(
        act.wait_exit(Duration::from_secs(5)).0.code(),
        Some(0),
        "{}",
        act.log_text()
    );
    assert_eq!(plant.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    // The last thing the drive applied is the safe output the daemon commanded.
    let a = b.json("actuator.json");
    assert_eq!(a["final_output"].as_f64(), Some(0.0), "{a}");
    assert_eq!(a["command_gaps"].as_u64(), Some(0), "{a}");
    assert_eq!(a["commands_invalid"].as_u64(), Some(0), "{a}");
    assert!(a["commands_received"].as_u64().unwrap() > 100, "{a}");
    assert!(a["reports_published"].as_u64().unwrap() > 100, "{a}");
    let s = b.run_json("summary.json");
    let p = &s["plants"][0];
    assert!(p["safe_commands_sent"].as_u64().unwrap() >= 1, "{p}");
    assert!(p["commands_sent"].as_u64().unwrap() > 100, "{p}");
    assert_eq!(p["commands_lost"].as_u64(), Some(0), "{p}");
    assert!(
        p["commands_received_by_actuator"].as_u64().unwrap() > 100,
        "{p}"
    );
    assert_eq!(s["trace_records_dropped"].as_u64(), Some(0));
    assert!(b.run_dir().join("trace-conveyor.csv").exists());
    // Nothing of the instance is left in shared memory: no node, alive or dead, no service.
    let (nodes, services) = rtcd_hal::ipc::instance_resources(&b.instance).unwrap();
    assert_eq!((nodes, services), (0, 0), "left in iceoryx2's registry");
}

#[test]
fn a_killed_daemon_leaves_the_python_drive_latched_at_its_safe_output() {
    let _serial = serial();
    let b = bench("py-sigkill");
    let mut act = start_python_drive(&b);
    let _plant = b.start_plant();
    let mut d = b.start_daemon();
    d.wait_for_log(ACTIVE, START);
    std::thread::sleep(Duration::from_millis(300));
    // Killed while the drive drives: a daemon killed in SafeStop leaves it holding the commanded
    // safe output, which it does not latch (the stale-sensor SafeStops of a loaded machine).
    let (_node, mut reports) = watch_reports(&b);
    newest_report_driving(&mut reports);
    d.kill();
    act.wait_for_log("safe output latched", Duration::from_secs(5));
    act.signal(libc::SIGTERM);
    let (st, _) = act.wait_exit(Duration::from_secs(5));
    assert_eq!(st.code(), Some(0), "{}", act.log_text());
    let a = b.json("actuator.json");
    assert_eq!(a["final_output"].as_f64(), Some(0.0), "{a}");
    assert!(a["latches"].as_u64().unwrap() >= 1, "{a}");
}

#[test]
fn a_daemon_restarted_after_a_crash_cleans_up_and_re_arms_the_python_drive() {
    let _serial = serial();
    let b = bench("py-restart");
    let mut act = start_python_drive(&b);
    let _plant = b.start_plant();
    let mut d = b.start_daemon();
    d.wait_for_log(ACTIVE, START);
    let (_node, mut reports) = watch_reports(&b);
    let driving = newest_report_driving(&mut reports);
    d.kill(); // SIGKILL and reap: its node is now dead, its shared memory stale.
    let killed_ns = monotonic_ns();
    // Latched after the kill: the freshness deadline passed with no daemon.
    let latched = wait_for(&mut reports, START, "from the drive latched", |r| {
        r.state == actuator_state::LATCHED && r.header.stamp_ns > killed_ns
    });
    act.wait_for_log("safe output latched", Duration::from_secs(5));
    assert!(latched.arm_epoch >= driving.arm_epoch, "{latched:?}");
    assert!(latched.latches >= 1, "{latched:?}");
    let mut again = b.start("daemon2", &["run"]);
    again.wait_for_log("cleaned the stale iceoryx2 resources", START);
    again.wait_for_log(ACTIVE, START);
    // Armed anew: driving under an epoch newer than the one it latched under, on new commands.
    let rearmed = wait_for(&mut reports, START, "from the drive re-armed", |r| {
        r.state == actuator_state::DRIVING && r.arm_epoch > latched.arm_epoch
    });
    assert!(
        rearmed.commands_received > latched.commands_received,
        "{rearmed:?}"
    );
    act.wait_for_log(&format!("armed under epoch {}", rearmed.arm_epoch), START);
    again.signal(libc::SIGTERM);
    assert_eq!(again.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    act.signal(libc::SIGINT);
    let (st, _) = act.wait_exit(Duration::from_secs(5));
    assert_eq!(st.code(), Some(0), "{}", act.log_text());
    let a = b.json("actuator.json");
    assert_eq!(a["final_output"].as_f64(), Some(0.0), "{a}");
    assert!(a["latches"].as_u64().unwrap() >= 1, "{a}");
    assert_eq!(a["commands_invalid"].as_u64(), Some(0), "{a}");
}

#[test]
fn the_python_drive_refuses_invalid_commands_clamps_and_follows_the_arming_epoch() {
    // The test stands in for the daemon: it publishes the commands and reads the reports.
    let _serial = serial();
    let b = bench("py-contract");
    let mut act = start_python_drive(&b);
    let node = IpcNode::open(&b.instance, "test-daemon").unwrap();
    let mut commands = node
        .publisher::<ActuatorCommand>(Plant::Conveyor, Channel::Commands)
        .unwrap();
    let mut reports = node
        .subscriber::<ActuatorReport>(Plant::Conveyor, Channel::Reports)
        .unwrap();
    let unarmed = wait_for(&mut reports, START, "from the drive", |_| true);
    assert_eq!(unarmed.state, actuator_state::UNARMED, "{unarmed:?}");
    assert_eq!(unarmed.n_channels, 1, "{unarmed:?}");
    let command = |mode: u32, epoch: u32, values: &[f64]| {
        let mut c = ActuatorCommand {
            mode,
            arm_epoch: epoch,
            n_channels: values.len() as u32,
            ..Default::default()
        };
        c.values[..values.len()].copy_from_slice(values);
        c
    };
    let drive = command_mode::DRIVE;
    // Epoch 0 does not arm; a non-finite value, two channels and an unknown mode are invalid.
    for c in [
        command(drive, 0, &[1.0]),
        command(drive, 1, &[f64::NAN]),
        command(drive, 1, &[1.0, 1.0]),
        command(7, 1, &[1.0]),
    ] {
        commands.send(c).unwrap();
    }
    let refused = wait_for(&mut reports, START, "counting 4 refused", |r| {
        r.commands_refused == 4
    });
    assert_eq!(refused.state, actuator_state::UNARMED, "{refused:?}");
    assert_eq!(refused.applied[0], 0.0, "{refused:?}");
    // Epoch 1 arms it; 50 V is clamped to the 10 V limit.
    commands.send(command(drive, 1, &[50.0])).unwrap();
    let driving = wait_for(&mut reports, START, "driving", |r| {
        r.state == actuator_state::DRIVING
    });
    assert_eq!(
        (driving.applied[0], driving.clamps),
        (10.0, 1),
        "{driving:?}"
    );
    assert_eq!((driving.arm_epoch, driving.cmd_seq), (1, 5), "{driving:?}");
    // No command within the deadline: latched at 0 V under epoch 1.
    let latched = wait_for(&mut reports, START, "latched", |r| {
        r.state == actuator_state::LATCHED
    });
    assert_eq!(latched.applied[0], 0.0, "{latched:?}");
    assert_eq!((latched.arm_epoch, latched.latches), (1, 1), "{latched:?}");
    act.wait_for_log("safe output latched", START);
    // Epoch 1 again is refused; epoch 2 re-arms it.
    commands.send(command(drive, 1, &[2.0])).unwrap();
    let still = wait_for(&mut reports, START, "counting a 5th refusal", |r| {
        r.commands_refused == 5
    });
    assert_eq!(still.state, actuator_state::LATCHED, "{still:?}");
    commands.send(command(drive, 2, &[-3.0])).unwrap();
    let rearmed = wait_for(&mut reports, START, "re-armed", |r| {
        r.state == actuator_state::DRIVING
    });
    assert_eq!(
        (rearmed.applied[0], rearmed.arm_epoch),
        (-3.0, 2),
        "{rearmed:?}"
    );
    // A safe command gives 0 V at once, whatever its values.
    commands
        .send(command(command_mode::SAFE, 2, &[4.0]))
        .unwrap();
    let safe = wait_for(&mut reports, START, "safe commanded", |r| {
        r.state == actuator_state::SAFE_COMMANDED
    });
    assert_eq!(safe.applied[0], 0.0, "{safe:?}");
    assert_eq!(safe.commands_received, 8, "{safe:?}");
    assert_eq!(safe.command_gaps, 0, "{safe:?}");
    act.signal(libc::SIGTERM);
    let (st, _) = act.wait_exit(Duration::from_secs(5));
    assert_eq!(st.code(), Some(0), "{}", act.log_text());
    let a = b.json("actuator.json");
    assert_eq!(a["commands_received"].as_u64(), Some(8), "{a}");
    assert_eq!(a["commands_invalid"].as_u64(), Some(3), "{a}");
    assert_eq!(a["commands_refused"].as_u64(), Some(5), "{a}");
    assert_eq!(a["clamps"].as_u64(), Some(1), "{a}");
    assert!(a["latches"].as_u64().unwrap() >= 1, "{a}");
    assert_eq!(a["final_output"].as_f64(), Some(0.0), "{a}");
}
