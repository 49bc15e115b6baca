//! `rtcd-lab export --mcap` on a lockstep run's traces (the conveyor's split into two parts, as
//! a rotated trace is) and a sonar trace, read back by the Python `mcap` package
//! (tests/python/read_mcap.py), a reader independent of the Rust writer: channels, schemas,
//! message counts against the CSV rows, and the first and last UTC times against the start pair.
//!
//! Without python3 or its `mcap` package the Python half is skipped with the reason printed
//! (`python3 -m pip install mcap`; .ci/run installs it).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use rtcd::ring::ring;
use rtcd::telemetry::sonar_trace::{self, SonarRecord};

const START_UNIX_NS: u64 = 1_750_000_000_123_456_789;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Three pings, the second without echoes, through the daemon's own sonar trace writer.
fn sonar_pings(dir: &Path, first_ns: u64) {
    let (mut tx, rx) = ring::<SonarRecord>(8);
    for ping in 0..3u64 {
        let mut r = SonarRecord::default();
        r.detections.ping = ping;
        r.detections.frame_stamp_ns = first_ns + ping * 50_000_000;
        r.detections.header.stamp_ns = r.detections.frame_stamp_ns + 700_000;
        if ping != 1 {
            r.detections.n = 2;
            r.detections.items[0].range_m = 1.5;
            r.detections.items[1].range_m = 2.5;
        }
        assert!(tx.push(r));
    }
    let done = Arc::new(AtomicBool::new(true));
    sonar_trace::run(rx, &sonar_trace::path(dir), done).unwrap();
}

/// A trace's rows as text fields (every part, headers dropped).
fn rows(files: &[PathBuf]) -> (Vec<String>, Vec<Vec<String>>) {
    let mut header = Vec::new();
    let mut out = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(f).unwrap();
        let mut lines = text.lines();
        header = lines
            .next()
            .unwrap()
            .split(',')
            .map(str::to_string)
            .collect();
        out.extend(lines.map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>()));
    }
    (header, out)
}

/// What the export must give for one cycle trace: rows, first and last UTC, state changes.
struct Expected {
    rows: u64,
    first: u64,
    last: u64,
    changes: u64,
}

fn expected(files: &[PathBuf], start_mono: u64) -> Expected {
    let (header, rows) = rows(files);
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    let (wake, deadline, state) = (col("wake_ns"), col("deadline_ns"), col("state"));
    let utc = |r: &Vec<String>| {
        let w: u64 = r[wake].parse().unwrap();
        let t = if w == 0 {
            r[deadline].parse().unwrap()
        } else {
            w
        };
        START_UNIX_NS + t - start_mono
    };
    let mut prev = "0";
    let mut changes = 0;
    for r in &rows {
        if r[state] != prev {
            changes += 1;
            prev = &r[state];
        }
    }
    Expected {
        rows: rows.len() as u64,
        first: utc(&rows[0]),
        last: utc(rows.last().unwrap()),
        changes,
    }
}

/// Splits `file` after its first half of rows into `file` and `second`, each with the header.
fn split(file: &Path, second: &Path) {
    let text = std::fs::read_to_string(file).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let half = 1 + (lines.len() - 1) / 2;
    std::fs::write(file, lines[..half].join("\n") + "\n").unwrap();
    let rest = [&lines[..1], &lines[half..]].concat();
    std::fs::write(second, rest.join("\n") + "\n").unwrap();
}

/// python3 with the `mcap` package, or the reason it cannot be used.
fn python_mcap() -> Result<(), String> {
    match Command::new("python3")
        .args(["-c", "import mcap.reader"])
        .output()
    {
        Ok(o) if o.status.success() => Ok(()),
        Ok(_) => Err("python3 has no `mcap` package (python3 -m pip install mcap)".into()),
        Err(e) => Err(format!("python3 cannot be run: {e}")),
    }
}

#[test]
fn a_lockstep_run_exported_as_mcap_reads_back_in_python_with_every_row_in_utc() {
    let dir = std::env::temp_dir().join(format!("rtcd-mcap-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Each plant alone (the example configuration leaves the SRMS disabled), same folder.
    for (plant, seconds) in [("conveyor", "2"), ("srms", "1")] {
        let st = Command::new(rtcd_tests::lab_bin())
            .args(["lockstep", "--plant", plant, "--seconds", seconds, "--json"])
            .arg("--trace")
            .arg(&dir)
            .stdout(Stdio::null())
            .status()
            .unwrap();
        assert!(
            st.success(),
            "rtcd-lab lockstep --plant {plant} failed: {st}"
        );
    }
    let conveyor = [
        dir.join("trace-conveyor.csv"),
        dir.join("trace-conveyor.1.csv"),
    ];
    let srms = [dir.join("trace-srms.csv")];
    assert!(srms[0].exists(), "lockstep wrote no SRMS trace");
    split(&conveyor[0], &conveyor[1]);

    // The start pair: the run started 1 ms of the task's clock before the conveyor's first row.
    let (h, first_rows) = rows(&conveyor[..1]);
    let d = h.iter().position(|c| c == "deadline_ns").unwrap();
    let start_mono = first_rows[0][d].parse::<u64>().unwrap() - 1_000_000;
    sonar_pings(&dir, start_mono + 200_000_000);
    std::fs::write(
        dir.join("run.json"),
        format!(
            r#"{{"instance":"mcap-test","start_unix_ns":{START_UNIX_NS},"start_monotonic_ns":{start_mono}}}"#
        ),
    )
    .unwrap();

    let out_file = dir.join("lockstep.mcap");
    let out = Command::new(rtcd_tests::lab_bin())
        .args(["export", "--mcap"])
        .arg(&dir)
        .arg("--out")
        .arg(&out_file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "export failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let want_conveyor = expected(&conveyor, start_mono);
    let want_srms = expected(&srms, start_mono);
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(
        stdout.contains(&format!("/conveyor/cycle {}", want_conveyor.rows)),
        "{stdout}"
    );
    assert!(stdout.contains("/sonar/detections 5"), "{stdout}");

    // A folder without a start pair, and one without traces: one line each, exit 66.
    let bare = dir.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    let run = |args: &[&str], d: &Path| {
        Command::new(rtcd_tests::lab_bin())
            .args(args)
            .arg(d)
            .output()
            .unwrap()
    };
    let o = run(&["export", "--mcap"], &bare);
    assert_eq!(o.status.code(), Some(66));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("no trace-<plant>.csv"), "{err}");
    std::fs::copy(&srms[0], bare.join("trace-srms.csv")).unwrap();
    let o = run(&["export", "--mcap"], &bare);
    assert_eq!(o.status.code(), Some(66));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--assume-start-utc"), "{err}");

    if let Err(why) = python_mcap() {
        eprintln!("SKIPPED the Python reader: {why}");
        std::fs::remove_dir_all(&dir).unwrap();
        return;
    }
    let py = Command::new("python3")
        .arg(repo().join("tests/python/read_mcap.py"))
        .arg(&out_file)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "read_mcap.py failed: {}",
        String::from_utf8_lossy(&py.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let ch = &got["channels"];
    let mut topics: Vec<&str> = ch.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    topics.sort();
    assert_eq!(
        topics,
        [
            "/conveyor/cycle",
            "/conveyor/events",
            "/sonar/detections",
            "/srms/cycle",
            "/srms/events"
        ]
    );
    for (plant, want) in [("conveyor", &want_conveyor), ("srms", &want_srms)] {
        let c = &ch[format!("/{plant}/cycle")];
        assert_eq!(c["message_encoding"], "json");
        assert_eq!(c["schema_name"], format!("rtcd.{plant}.Cycle"));
        assert_eq!(c["schema_encoding"], "jsonschema");
        assert_eq!(c["count"], want.rows, "{plant}: a message per CSV row");
        assert_eq!(c["first_log_time"], want.first, "{plant}");
        assert_eq!(c["last_log_time"], want.last, "{plant}");
        assert_eq!(c["publish_time_differs"], 0);
        assert_eq!(c["schema"]["properties"]["wake_ns"]["unit"], "ns");
        assert_eq!(c["first_message"]["cycle"], 1);
        let e = &ch[format!("/{plant}/events")];
        assert_eq!(e["schema_name"], "foxglove.Log");
        assert_eq!(
            e["count"], want.changes,
            "{plant}: a log line per change of state"
        );
        assert!(want.changes >= 1);
        assert!(e["log"][0][1].as_str().unwrap().starts_with("Init -> "));
    }
    assert_eq!(
        ch["/conveyor/cycle"]["schema"]["properties"]["belt_v_m_per_s"]["unit"],
        "m/s"
    );
    assert_eq!(
        ch["/srms/cycle"]["schema"]["properties"]["tau_cmd_1_nm"]["unit"],
        "N·m"
    );
    let sonar = &ch["/sonar/detections"];
    assert_eq!(sonar["count"], 5, "2 + 1 (no echo) + 2 detections");
    assert_eq!(
        sonar["first_log_time"],
        START_UNIX_NS + 200_000_000 + 700_000
    );
    assert_eq!(sonar["first_message"]["range_m"], 1.5);
    assert_eq!(got["in_time_order"], true);
    let meta = &got["metadata"]["rtcd.run"];
    assert_eq!(meta["instance"], "mcap-test");
    assert_eq!(meta["start_unix_ns"], START_UNIX_NS.to_string());
    assert_eq!(meta["start_utc"], "2025-06-15T15:06:40.123456789Z");
    std::fs::remove_dir_all(&dir).unwrap();
}
