//! A one-minute soak: the demo's three processes at 1 kHz in real time, then the soak verdict:
//! no command lost without being counted, no trace record lost, no resident-memory growth.
//! (`rtcd-lab soak --duration 1h` is the long run; this is its short form in the test suite.)

use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn a_minute_at_1_khz_loses_nothing_uncounted_and_does_not_grow() {
    let dir = std::env::temp_dir().join(format!("rtcd-soak-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut child = Command::new(rtcd_tests::bench_bin())
        .args(["demo", "--seconds", "60", "--json", "--dir"])
        .arg(&dir)
        // The shipped configuration: the conveyor and the sonar. The soak judges losses, gaps
        // and growth, not the demo's verdict (a SafeStop from a late wake-up on a shared
        // machine does not make it fail).
        .arg("--config")
        .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rtcd.toml"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Watchdog: the demo stops itself after 60 s; past 150 s it is hung.
    let out = {
        let deadline = std::time::Instant::now() + Duration::from_secs(150);
        loop {
            if child.try_wait().unwrap().is_some() {
                break child.wait_with_output().unwrap();
            }
            if std::time::Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the soak's demo did not finish in 150 s");
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    };
    let report: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("demo --json printed no report ({e}); see {}", dir.display()));
    let v = rtcd_bench::soak::verdict(&report);
    eprintln!(
        "soak: {} cycles, {} overruns, gaps counted: commands {} sensors {} reports {}; rss growth {:?}",
        v.cycles, v.overruns, v.command_gaps, v.sensor_gaps, v.report_gaps, v.rss_growth_kib
    );
    assert!(v.cycles > 30_000, "only {} cycles in 60 s", v.cycles);
    assert_eq!(v.rss_growth_kib.len(), 3, "{:?}", v.rss_growth_kib);
    assert!(v.passed(), "{:?} (files in {})", v.failures, dir.display());
    let _ = std::fs::remove_dir_all(&dir);
}
