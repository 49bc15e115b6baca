//! Least privilege: rtcd's shared memory is its user's alone. A process of another user (here
//! `nobody`, started by the root test) cannot open the command service of a running daemon, gets
//! a one-line error naming why, and does not disturb the daemon; every iceoryx2 shared-memory
//! file of the services is readable and writable by its owner only.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rtcd_tests::{bench_bin, Bench};

const NOBODY: u32 = 65534;

#[test]
fn a_process_of_another_user_cannot_open_the_command_service() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        println!("skip: starting a process as another user needs root");
        return;
    }
    let b = Bench::new("priv");
    let mut daemon = b.start_daemon();
    daemon.wait_for_log("running: conveyor", Duration::from_secs(10));

    // The other user must be able to run the binary and read the configuration, so that what
    // refuses it is the shared memory's ownership, nothing else.
    let dir = std::env::temp_dir().join(format!("rtcd-priv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let exe = dir.join("rtcd-bench");
    std::fs::copy(bench_bin(), &exe).unwrap();
    std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
    let cfg = dir.join("rtcd.toml");
    std::fs::copy(&b.config, &cfg).unwrap();
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();

    // std drops the supplementary groups (setgroups(0)) before setuid from root.
    let mut other = Command::new(&exe)
        .args(["actuator", "--plant", "conveyor", "--config"])
        .arg(&cfg)
        .uid(NOBODY)
        .gid(NOBODY)
        .current_dir(&dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(st) = other.try_wait().unwrap() {
            break st;
        }
        if Instant::now() > deadline {
            let _ = other.kill();
            let _ = other.wait();
            panic!("the other user's actuator neither failed nor ran within 20 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let out = other.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(status.code(), Some(69), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line: {err}");
    assert!(
        lines[0].contains("no access") || lines[0].contains("ermission"),
        "{err}"
    );
    assert!(
        daemon.try_status().is_none(),
        "the daemon must keep running"
    );

    // Every iceoryx2 shared-memory file is its owner's alone, but one: iceoryx2's global
    // management segment (16 bytes, a node counter every user's nodes increment) is world
    // read-write by design and holds no service data.
    let mut seen = 0;
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if name.starts_with("iox2_") && !name.ends_with(".global_mgmt") {
            let m = e.metadata().unwrap();
            assert_eq!(
                m.mode() & 0o077,
                0,
                "{} is mode {:o}",
                e.path().display(),
                m.mode() & 0o777
            );
            seen += 1;
        }
    }
    assert!(seen > 0, "the running daemon has shared memory");

    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(Duration::from_secs(5)).0.code(), Some(0));
    let _ = std::fs::remove_dir_all(&dir);
}
