//! The systemd units pass `systemd-analyze verify` (skipped, with the reason printed, where
//! systemd-analyze is not installed). The units' ExecStart paths point at the installed
//! /usr/local/bin; the test points them at this build's binaries.

use std::path::Path;
use std::process::Command;

use rtcd_tests::{bench_bin, bridge_bin, rtcd_bin};

const UNITS: [&str; 4] = [
    "rtcd.service",
    "rtcd-plant.service",
    "rtcd-actuator@.service",
    "rtcd-bridge.service",
];

fn analyze_available() -> bool {
    Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

fn verify(dir: &Path, units: &[&str]) -> (bool, String) {
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .args(units.iter().map(|u| dir.join(u)))
        .output()
        .expect("systemd-analyze");
    let text =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    // verify exits 0 with warnings on stderr for some problems; any output is a finding.
    (out.status.success() && text.trim().is_empty(), text)
}

#[test]
fn units_pass_systemd_analyze_verify() {
    if !analyze_available() {
        println!("skip: systemd-analyze is not installed (apt-get install systemd)");
        return;
    }
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../packaging/systemd");
    let dir = std::env::temp_dir().join(format!("rtcd-units-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bin_dir = rtcd_bin().parent().unwrap();
    // The tools' binaries are built by `cargo test --workspace`; fall back to rtcd-bench's
    // subcommands of the same name.
    for unit in UNITS {
        let text = std::fs::read_to_string(src.join(unit)).unwrap();
        let mut fixed = text.clone();
        for (tool, fallback) in [
            ("rtcd-plant", "plant"),
            ("rtcd-actuator", "actuator"),
            ("rtcd", "daemon"),
        ] {
            let built = bin_dir.join(tool);
            let target = if built.exists() {
                built.display().to_string()
            } else {
                format!("{} {fallback}", bench_bin().display())
            };
            fixed = fixed.replace(&format!("/usr/local/bin/{tool} "), &format!("{target} "));
        }
        fixed = fixed.replace(
            "/usr/local/bin/rtcd-bridge ",
            &format!("{} ", bridge_bin().display()),
        );
        assert_ne!(fixed, text, "{unit}: no ExecStart path replaced");
        std::fs::write(dir.join(unit), fixed).unwrap();
    }
    let (ok, text) = verify(
        &dir,
        &[
            "rtcd.service",
            "rtcd-plant.service",
            "rtcd-actuator@conveyor.service",
            "rtcd-bridge.service",
        ],
    );
    assert!(ok, "systemd-analyze verify found:\n{text}");

    // The check can fail: a unit with an unknown key and a missing binary is reported.
    std::fs::write(
        dir.join("broken.service"),
        "[Service]\nExecStart=/nonexistent/rtcd\nTypo=1\n",
    )
    .unwrap();
    let (ok, text) = verify(&dir, &["broken.service"]);
    assert!(!ok && text.contains("Typo"), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_daemon_unit_declares_what_the_service_needs() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../packaging/systemd/rtcd.service"),
    )
    .unwrap();
    for needed in [
        "Type=notify",
        "WatchdogSec=",
        "RemoveIPC=no",
        "User=rtcd",
        "AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK",
        "LimitRTPRIO=",
        "LimitMEMLOCK=",
        "NoNewPrivileges=yes",
        "ExecReload=/bin/kill -HUP $MAINPID",
        "RestartPreventExitStatus=78",
    ] {
        assert!(
            text.lines().any(|l| l.starts_with(needed)),
            "rtcd.service lacks {needed}"
        );
    }
}

/// The exposure `systemd-analyze security` gives a unit (0 = locked down, 10 = exposed).
fn exposure(unit: &Path) -> Result<f64, String> {
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=true", "--no-pager"])
        .arg(unit)
        .output()
        .map_err(|e| e.to_string())?;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    text.lines()
        .find_map(|l| l.split("Overall exposure level for ").nth(1))
        .and_then(|rest| rest.split(": ").nth(1))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| {
            format!(
                "no exposure level in:\n{text}{}",
                String::from_utf8_lossy(&out.stderr)
            )
        })
}

/// The units' hardening keeps `systemd-analyze security` at "OK" (at most 2.0 of 10); removing
/// it would show here.
#[test]
fn the_units_hardening_keeps_their_exposure_low() {
    if !analyze_available() {
        println!("skip: systemd-analyze is not installed (apt-get install systemd)");
        return;
    }
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../packaging/systemd");
    for unit in UNITS {
        let e = match exposure(&src.join(unit)) {
            Ok(e) => e,
            Err(e) if e.contains("--offline") || e.contains("unrecognized") => {
                println!("skip: this systemd-analyze has no offline security check: {e}");
                return;
            }
            Err(e) => panic!("{unit}: {e}"),
        };
        println!("{unit}: exposure {e}");
        assert!(e <= 2.0, "{unit}: exposure {e} above 2.0");
    }
    // The check can fail: a unit without hardening is exposed.
    let dir = std::env::temp_dir().join(format!("rtcd-exposure-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bare = dir.join("bare.service");
    std::fs::write(&bare, "[Service]\nExecStart=/bin/true\n").unwrap();
    let e = exposure(&bare).unwrap();
    assert!(e > 5.0, "an unhardened unit scored {e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
