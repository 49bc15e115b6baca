//! A synthetic run folder (the conveyor's trace in three parts, the SRMS's in one, a sonar
//! trace) exported and read back with the mcap crate's reader.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::columns::CYCLE_COLUMNS;
use super::*;

const START_UNIX_NS: u64 = 1_700_000_000_000_000_000;
const START_MONO_NS: u64 = 1_000_000_000;
const SIGNALS: [&str; 3] = ["e_meas_m", "u_cmd_v", "belt_v_m_per_s"];

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rtcd-mcap-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn header() -> String {
    let mut names: Vec<&str> = CYCLE_COLUMNS.iter().map(|(n, _)| *n).collect();
    names.extend(SIGNALS);
    names.join(",")
}

/// A cycle row: the given fixed columns set, the others 0, then the signals.
fn row(set: &[(&str, u64)], signals: [f64; 3]) -> String {
    let mut fields: Vec<String> = CYCLE_COLUMNS
        .iter()
        .map(|(n, _)| {
            set.iter()
                .find(|(k, _)| k == n)
                .map_or(0, |(_, v)| *v)
                .to_string()
        })
        .collect();
    fields.extend(signals.iter().map(|v| format!("{v:e}")));
    fields.join(",")
}

/// Conveyor row i (1..=9): wake 50 us after its 1 ms deadline (row 4: wake not measured);
/// Ready, Active, a SafeStop on stale sensors at row 6, re-armed at row 9.
fn conveyor_row(i: u64) -> String {
    let deadline = START_MONO_NS + i * 1_000_000;
    let wake = if i == 4 { 0 } else { deadline + 50_000 };
    let (state, cause, epoch) = match i {
        1 => (1, 0, 0),
        2..=5 => (2, 0, 1),
        6 => (3, 2, 1),
        7 | 8 => (3, 0, 1),
        _ => (2, 0, 2),
    };
    row(
        &[
            ("cycle", i),
            ("deadline_ns", deadline),
            ("wake_ns", wake),
            ("end_ns", wake + 20_000),
            ("state", state),
            ("stop_cause", cause),
            ("arm_epoch", epoch),
            ("mode", 1),
        ],
        [i as f64 * 1e-3, -2.5, 0.1],
    )
}

/// SRMS row j (1..=4), every 2 ms from 0.5 ms after the start; a fault stops it at row 3.
fn srms_row(j: u64) -> String {
    let deadline = START_MONO_NS + 500_000 + j * 2_000_000;
    let (state, cause, fault) = match j {
        1 | 2 => (2, 0, 0),
        3 => (3, 1, 6),
        _ => (3, 0, 0),
    };
    row(
        &[
            ("cycle", j),
            ("deadline_ns", deadline),
            ("wake_ns", deadline),
            ("state", state),
            ("stop_cause", cause),
            ("fault", fault),
        ],
        [0.0, f64::NAN, 1.0],
    )
}

fn write(dir: &Path, name: &str, header: &str, rows: &[String]) {
    let mut text = format!("{header}\n");
    for r in rows {
        text.push_str(r);
        text.push('\n');
    }
    std::fs::write(dir.join(name), text).unwrap();
}

/// The run folder: conveyor rows 1-3, 4-6, 7-9 in three parts, the SRMS, the sonar, run.json.
fn run_folder(name: &str, run_json: bool) -> PathBuf {
    let dir = scratch(name);
    let h = header();
    for (k, file) in [
        "trace-conveyor.csv",
        "trace-conveyor.1.csv",
        "trace-conveyor.2.csv",
    ]
    .iter()
    .enumerate()
    {
        let rows: Vec<String> = (1..=3).map(|i| conveyor_row(k as u64 * 3 + i)).collect();
        write(&dir, file, &h, &rows);
    }
    write(
        &dir,
        "trace-srms.csv",
        &h,
        &(1..=4).map(srms_row).collect::<Vec<_>>(),
    );
    write(
        &dir,
        "trace-sonar.csv",
        "ping,frame_stamp_ns,published_ns,processing_ns,n,k,range_m,bearing_rad,strength,\
         snr_db,bearing_std_rad",
        &[
            format!(
                "1,{},{},300000,0,-1,,,,,",
                START_MONO_NS,
                START_MONO_NS + 3_000_000
            ),
            format!(
                "2,{},{},310000,1,0,1.25e0,-2e-1,5e2,1.8e1,1e-2",
                START_MONO_NS + 5_000_000,
                START_MONO_NS + 7_000_000
            ),
        ],
    );
    if run_json {
        std::fs::write(
            dir.join("run.json"),
            format!(
                r#"{{"instance":"lab-7","start_unix_ns":{START_UNIX_NS},"start_monotonic_ns":{START_MONO_NS}}}"#
            ),
        )
        .unwrap();
    }
    dir
}

/// Every message of the file: (topic, log_time, publish_time, JSON), in file order.
fn messages(file: &Path) -> Vec<(String, u64, u64, serde_json::Value)> {
    let bytes = std::fs::read(file).unwrap();
    ::mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.channel.topic.clone(),
                m.log_time,
                m.publish_time,
                serde_json::from_slice(&m.data).unwrap(),
            )
        })
        .collect()
}

fn on<'a>(
    all: &'a [(String, u64, u64, serde_json::Value)],
    topic: &str,
) -> Vec<&'a (String, u64, u64, serde_json::Value)> {
    all.iter().filter(|m| m.0 == topic).collect()
}

#[test]
fn a_run_folder_becomes_named_channels_in_utc_and_time_order() {
    let dir = run_folder("export", true);
    let done = export(&dir, None, None).unwrap();
    assert_eq!(done.file, dir.join("run.mcap"));
    assert!(!dir.join("run.mcap.partial").exists());
    let counts: BTreeMap<&str, u64> = done
        .channels
        .iter()
        .map(|(t, n)| (t.as_str(), *n))
        .collect();
    let want = BTreeMap::from([
        ("/conveyor/cycle", 9),
        ("/conveyor/events", 4),
        ("/sonar/detections", 2),
        ("/srms/cycle", 4),
        ("/srms/events", 3),
    ]);
    assert_eq!(counts, want);
    // From the conveyor's row 1 (woken 1.05 ms after the start pair) to its row 9.
    assert_eq!(
        done.span_ns,
        Some((START_UNIX_NS + 1_050_000, START_UNIX_NS + 9_050_000))
    );
    assert!(done.to_string().contains("/srms/events 3"), "{done}");
    assert!(done.to_string().contains("0.008 s of data"), "{done}");

    let all = messages(&done.file);
    let mut read: BTreeMap<&str, u64> = BTreeMap::new();
    for m in &all {
        *read.entry(m.0.as_str()).or_default() += 1;
        assert_eq!(m.1, m.2, "publish_time is log_time");
    }
    assert_eq!(read, want);
    assert!(
        all.windows(2).all(|w| w[0].1 <= w[1].1),
        "written in time order"
    );

    let conveyor = on(&all, "/conveyor/cycle");
    let times: Vec<u64> = conveyor.iter().map(|m| m.1 - START_UNIX_NS).collect();
    assert_eq!(
        times,
        [
            1_050_000, 2_050_000, 3_050_000, 4_000_000, 5_050_000, 6_050_000, 7_050_000, 8_050_000,
            9_050_000
        ],
        "wake_ns, or deadline_ns when wake_ns is 0, from the start pair"
    );
    let stop = &conveyor[5].3;
    assert_eq!(stop["cycle"], 6);
    assert_eq!(stop["state"], 3);
    assert_eq!(stop["state_name"], "SafeStop");
    assert_eq!(stop["stop_cause_name"], "stale sensors");
    assert_eq!(stop["mode_name"], "Tracking");
    assert_eq!(stop["fault_name"], "none");
    assert_eq!(stop["e_meas_m"], 0.006);
    assert_eq!(stop["u_cmd_v"], -2.5);
    assert_eq!(stop["deadline_ns"], START_MONO_NS + 6_000_000);

    let srms = on(&all, "/srms/cycle");
    assert_eq!(srms[0].1, START_UNIX_NS + 2_500_000);
    assert_eq!(srms[0].3["u_cmd_v"], serde_json::Value::Null, "NaN is null");
    assert_eq!(srms[2].3["fault_name"], "sensor reading jumped");

    let log = |topic: &str| -> Vec<(u64, String, u64)> {
        on(&all, topic)
            .iter()
            .map(|m| {
                let j = &m.3;
                assert_eq!(
                    j["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                        + j["timestamp"]["nsec"].as_u64().unwrap(),
                    m.1
                );
                (
                    j["level"].as_u64().unwrap(),
                    j["message"].as_str().unwrap().to_string(),
                    j["line"].as_u64().unwrap(),
                )
            })
            .collect()
    };
    assert_eq!(
        log("/conveyor/events"),
        [
            (2, "Init -> Ready".to_string(), 2),
            (2, "Ready -> Active".to_string(), 3),
            (3, "Active -> SafeStop: stale sensors".to_string(), 4),
            (
                2,
                "SafeStop -> Active: re-armed (arming epoch 2)".to_string(),
                4
            ),
        ]
    );
    let conveyor_events = on(&all, "/conveyor/events");
    assert_eq!(conveyor_events[2].3["file"], "trace-conveyor.1.csv");
    assert_eq!(conveyor_events[3].3["file"], "trace-conveyor.2.csv");
    assert_eq!(conveyor_events[2].3["name"], "conveyor");
    assert_eq!(
        log("/srms/events"),
        [
            (2, "Init -> Active".to_string(), 2),
            (
                3,
                "Active -> SafeStop: fault: sensor reading jumped".to_string(),
                4
            ),
            (4, "fault: sensor reading jumped (cycle 3)".to_string(), 4),
        ]
    );

    let sonar = on(&all, "/sonar/detections");
    assert_eq!(sonar[0].1, START_UNIX_NS + 3_000_000);
    assert_eq!(sonar[0].3["k"], -1);
    assert_eq!(sonar[0].3["range_m"], serde_json::Value::Null);
    assert_eq!(sonar[1].3["range_m"], 1.25);
    assert_eq!(sonar[1].3["bearing_rad"], -0.2);

    // Schemas, channels and the run's metadata.
    let bytes = std::fs::read(&done.file).unwrap();
    let summary = ::mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut channels: Vec<(String, String, String, String)> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().unwrap();
            (
                c.topic.clone(),
                c.message_encoding.clone(),
                s.name.clone(),
                s.encoding.clone(),
            )
        })
        .collect();
    channels.sort();
    let row = |t: &str, s: &str| (t.into(), "json".into(), s.into(), "jsonschema".into());
    assert_eq!(
        channels,
        [
            row("/conveyor/cycle", "rtcd.conveyor.Cycle"),
            row("/conveyor/events", "foxglove.Log"),
            row("/sonar/detections", "rtcd.sonar.Detection"),
            row("/srms/cycle", "rtcd.srms.Cycle"),
            row("/srms/events", "foxglove.Log"),
        ]
    );
    let conveyor_channel = summary
        .channels
        .values()
        .find(|c| c.topic == "/conveyor/cycle")
        .unwrap();
    assert_eq!(
        conveyor_channel.metadata["files"],
        "trace-conveyor.csv,trace-conveyor.1.csv,trace-conveyor.2.csv"
    );
    let schema: serde_json::Value =
        serde_json::from_slice(&conveyor_channel.schema.as_ref().unwrap().data).unwrap();
    let props = &schema["properties"];
    assert_eq!(props["belt_v_m_per_s"]["unit"], "m/s");
    assert_eq!(
        props["belt_v_m_per_s"]["description"],
        "Conveyor: belt speed (null when not finite) [m/s]"
    );
    assert_eq!(props["belt_v_m_per_s"]["type"], "number");
    assert_eq!(props["wake_ns"]["unit"], "ns");
    assert_eq!(props["cycle"]["type"], "integer");
    assert_eq!(props["state_name"]["type"], "string");
    assert!(props["mode"]["description"]
        .as_str()
        .unwrap()
        .contains("3 ProtectiveStop"));
    assert_eq!(props.as_object().unwrap().len(), 22 + 3 + 4);

    assert_eq!(summary.metadata_indexes.len(), 1);
    let meta = ::mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
    assert_eq!(meta.name, "rtcd.run");
    assert_eq!(meta.metadata["instance"], "lab-7");
    assert_eq!(meta.metadata["start_utc"], "2023-11-14T22:13:20.000000000Z");
    assert_eq!(meta.metadata["start_from"], "run.json");
    assert!(meta.metadata["clock"].contains("CLOCK_MONOTONIC"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_assumed_start_puts_the_first_row_at_that_utc() {
    let dir = run_folder("assumed", false);
    let out = dir.join("elsewhere.mcap");
    let err = export(&dir, Some(&out), None).unwrap_err().to_string();
    assert!(
        err.starts_with(&format!("{}: no start of the run", dir.display())),
        "{err}"
    );
    assert!(!out.exists());
    let done = export(&dir, Some(&out), Some("2026-12-18T10:00:00Z")).unwrap();
    let t0 = parse_rfc3339_ns("2026-12-18T10:00:00Z").unwrap();
    // The earliest row of all traces: the conveyor's first wake-up.
    assert_eq!(done.span_ns, Some((t0, t0 + 8_000_000)));
    assert_eq!(messages(&out)[0].1, t0);
    let err = export(&dir, Some(&out), Some("10:00"))
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("--assume-start-utc '10:00': expected"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_cut_short_last_line_is_skipped_and_a_bad_row_elsewhere_named() {
    let dir = run_folder("bad", true);
    let last = dir.join("trace-conveyor.2.csv");
    let mut text = std::fs::read_to_string(&last).unwrap();
    text.push_str("10,1010000000,10100");
    std::fs::write(&last, &text).unwrap();
    let done = export(&dir, None, None).unwrap();
    assert_eq!(done.channels[0], ("/conveyor/cycle".to_string(), 9));
    assert_eq!(done.truncated, std::slice::from_ref(&last));
    assert!(
        done.to_string().contains("skipped the cut-short last line"),
        "{done}"
    );

    let middle = dir.join("trace-conveyor.1.csv");
    let mut lines: Vec<String> = std::fs::read_to_string(&middle)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    lines[2].push_str(",7");
    std::fs::write(&middle, lines.join("\n") + "\n").unwrap();
    let err = export(&dir, None, None).unwrap_err().to_string();
    assert_eq!(
        err,
        format!("{}: line 3: 26 fields, the header has 25", middle.display())
    );
    lines[2] = conveyor_row(5).replacen("5,", "five,", 1);
    std::fs::write(&middle, lines.join("\n") + "\n").unwrap();
    let err = export(&dir, None, None).unwrap_err().to_string();
    assert_eq!(
        err,
        format!(
            "{}: line 3: column cycle: 'five' is not an integer",
            middle.display()
        )
    );
    // No MCAP is left behind by a failed export.
    assert!(!dir.join("run.mcap.partial").exists());

    std::fs::write(&middle, "cycle,wake_ns\n").unwrap();
    let err = export(&dir, None, None).unwrap_err().to_string();
    assert!(
        err.starts_with(&format!("{}: header differs", middle.display())),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_missing_folder_or_one_without_traces_is_one_line() {
    let dir = scratch("empty");
    let err = export(&dir, None, None).unwrap_err().to_string();
    assert_eq!(
        err,
        format!(
            "{}: no trace-<plant>.csv in the folder (is this a run folder?)",
            dir.display()
        )
    );
    let gone = dir.join("gone");
    let err = export(&gone, None, None).unwrap_err().to_string();
    assert!(
        err.starts_with(&format!("{}: not a readable folder", gone.display())),
        "{err}"
    );
    std::fs::write(dir.join("trace-x.csv"), "a,b\n1,2\n").unwrap();
    std::fs::write(
        dir.join("run.json"),
        r#"{"start_unix_ns":1,"start_monotonic_ns":1}"#,
    )
    .unwrap();
    let err = export(&dir, None, None).unwrap_err().to_string();
    assert!(err.contains("trace-x.csv: neither a cycle trace"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
