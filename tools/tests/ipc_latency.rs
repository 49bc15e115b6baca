//! `rtcd-latency ipc` end to end with a few samples: every transport measured in both modes,
//! every sample counted, nothing lost. Timing is printed by the tool, never asserted here.

use std::process::Command;

#[test]
fn ipc_measures_every_transport_with_every_sample_and_no_loss() {
    let samples = 20;
    let two_cpus = std::thread::available_parallelism().map_or(1, |n| n.get()) >= 2;
    let mode = if two_cpus { "both" } else { "event" };
    let out = Command::new(env!("CARGO_BIN_EXE_rtcd-latency"))
        .args(["ipc", "--sizes", "64", "--warmup", "5", "--rate-hz", "0"])
        .args(["--samples", &samples.to_string(), "--mode", mode])
        .args(["--priority", "0", "--json"])
        .output()
        .expect("rtcd-latency runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}\n{stderr}", out.status);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    let runs = v["runs"].as_array().expect("runs");
    let modes: &[&str] = if two_cpus {
        &["poll", "event"]
    } else {
        &["event"]
    };
    assert_eq!(runs.len(), 3 * modes.len(), "{v}");
    for m in modes {
        for t in ["rtcd", "bare", "uds"] {
            let r = runs
                .iter()
                .find(|r| r["transport"] == t && r["mode"] == *m)
                .unwrap_or_else(|| panic!("no {t} {m} run in {v}"));
            assert_eq!(r["bytes"], 64);
            assert_eq!(r["one_way"]["count"], samples, "{t} {m}: {r}");
            assert_eq!(r["rtt"]["count"], samples, "{t} {m}: {r}");
            assert_eq!(r["lost"], 0, "{t} {m}: {r}");
            assert_eq!(r["unanswered"], 0, "{t} {m}: {r}");
            assert_eq!(r["sent"], samples + 5, "{t} {m}: {r}");
        }
    }
    assert!(v["ratios"].as_array().is_some_and(|r| !r.is_empty()));
}

#[test]
fn ipc_refuses_bad_arguments_in_one_line() {
    for (args, want) in [
        (&["--sizes", "8"][..], "below the 24 B"),
        (&["--sizes", "100"][..], "not compiled in"),
        (&["--transport", "tcp"][..], "unknown 'tcp'"),
        (&["--cpus", "0,4096"][..], "out of range"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_rtcd-latency"))
            .arg("ipc")
            .args(args)
            .output()
            .expect("rtcd-latency runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(64), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(want), "{args:?}: {stderr}");
    }
}
