//! The report of synthetic trace folders: the verdict at the top, the state band, setpoint and
//! per-channel command charts, and the facts counted from the trace (commands of the law and
//! safe commands apart, SafeStops by cause).

use std::io::Read;
use std::path::{Path, PathBuf};

const FIXED: &str = "cycle,deadline_ns,wake_ns,end_ns,skipped,state,fault,mode,sensor_fresh,\
sensor_seq,sensor_stamp_ns,sensor_gaps,cmd_seq,cmd_stamp_ns,report_stamp_ns,report_cmd_stamp_ns,\
report_sensor_stamp_ns,report_state,report_commands_received,report_command_gaps,arm_epoch,\
stop_cause";

const SRMS_OLD: &str = "traj_s,traj_rate,e_pos_m,e_att_rad,joint_rate_max_rad_s,tau_cmd_max_nm,\
elastic_max,tau_applied_max_nm";
const SRMS_NEW: &str = ",tau_cmd_1_nm,tau_cmd_2_nm,tau_cmd_3_nm,tau_cmd_4_nm,tau_cmd_5_nm,\
tau_cmd_6_nm,path_d_m,path_m";
const CONVEYOR: &str =
    "e_meas_m,e_used_m,u_cmd_v,table_x_m,belt_v_m_per_s,u_applied_v,saturated,in_mode_s";

/// Rows of the synthetic run, 1 ms apart.
const ROWS: u64 = 3000;
/// Ready, then Active; sensor samples stop at STALE_FROM, the plant goes to SafeStop (stale
/// sensors) at STOP, samples come back and it is re-armed (Active) at REARM.
const ACTIVE_FROM: u64 = 50;
const STALE_FROM: u64 = 1190;
const STOP: u64 = 1200;
const REARM: u64 = 1700;
/// Commands of the law: every Active cycle. Safe commands: every other SafeStop cycle.
const LAW_COMMANDS: u64 = (STOP - ACTIVE_FROM) + (ROWS - REARM);
const SAFE_COMMANDS: u64 = (REARM - STOP) / 2;

/// The fixed columns of cycle `i`: (state, stop_cause, fault) given, commands and sensor stamps
/// as the sequence above makes them.
fn fixed(i: u64, state: u8, stop_cause: u8, fault: u8, seq: &mut u64) -> String {
    let deadline = 1_000_000_000 + i * 1_000_000;
    let wake = deadline + 20_000;
    let end = wake + 50_000;
    let stale = (STALE_FROM..REARM).contains(&i);
    let stamp = if stale {
        1_000_000_000 + STALE_FROM * 1_000_000 - 200_000
    } else {
        wake - 200_000
    };
    let publish = match state {
        2 => true,
        3 => i.is_multiple_of(2),
        _ => false,
    };
    let cmd = if publish {
        *seq += 1;
        *seq
    } else {
        0
    };
    let cmd_stamp = if publish { end } else { 0 };
    format!(
        "{i},{deadline},{wake},{end},0,{state},{fault},1,{},{i},{stamp},0,{cmd},{cmd_stamp},{},{},{},2,{},0,1,{stop_cause}",
        u8::from(!stale),
        wake - 300_000,
        wake - 900_000,
        wake - 1_200_000,
        *seq
    )
}

fn state_of(i: u64) -> (u8, u8) {
    if i < ACTIVE_FROM {
        (1, 0)
    } else if i < STOP {
        (2, 0)
    } else if i == STOP {
        (3, 2)
    } else if i < REARM {
        (3, 0)
    } else {
        (2, 0)
    }
}

/// The SRMS trace, with the per-joint torques and the path columns when `new`, in the states
/// (state, stop_cause) of `states` cycle by cycle.
fn srms_trace_in(file: &Path, new: bool, states: fn(u64) -> (u8, u8)) {
    let mut s = format!("{FIXED},{SRMS_OLD}{}\n", if new { SRMS_NEW } else { "" });
    let mut seq = 0;
    for i in 0..ROWS {
        let (state, cause) = states(i);
        let t = i as f64 * 1e-3;
        s += &fixed(i, state, cause, 0, &mut seq);
        s += &format!(
            ",{t},1,{},{},0.01,{},0.1,{}",
            1e-4 * (t * 3.0).sin(),
            2e-4 * (t * 2.0).cos(),
            50.0 + t,
            49.0 + t
        );
        if new {
            let braked = state != 2;
            for k in 1..=6 {
                let tau = if braked {
                    0.0
                } else {
                    10.0 * k as f64 * (t + k as f64).sin()
                };
                s += &format!(",{tau}");
            }
            s += &format!(",{},{}", 0.1 * t, 0.1 * t - 1e-3);
        }
        s += "\n";
    }
    std::fs::write(file, s).unwrap();
}

fn srms_trace(file: &Path, new: bool) {
    srms_trace_in(file, new, state_of);
}

/// The conveyor trace: an axis-out-of-travel fault stops it at the same cycle.
fn conveyor_trace(file: &Path) {
    let mut s = format!("{FIXED},{CONVEYOR}\n");
    let mut seq = 0;
    for i in 0..ROWS {
        let (state, cause) = state_of(i);
        let (cause, fault) = if cause != 0 { (1, 3) } else { (0, 0) };
        let t = i as f64 * 1e-3;
        s += &fixed(i, state, cause, fault, &mut seq);
        let u = if state == 2 {
            3.0 * (t * 4.0).sin()
        } else {
            0.0
        };
        s += &format!(
            ",{},{},{u},{},0.05,{u},{},{t}\n",
            1e-3 * (t * 5.0).sin(),
            1e-3 * (t * 5.0).sin(),
            0.02 * t,
            u8::from((300..320).contains(&i))
        );
    }
    std::fs::write(file, s).unwrap();
}

/// A fresh run folder `<tmp>/rtcd-report-render-<pid>-<name>/` with its trace/ folder.
fn run_dir(name: &str) -> (PathBuf, PathBuf) {
    let run =
        std::env::temp_dir().join(format!("rtcd-report-render-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&run);
    let trace = run.join("trace");
    std::fs::create_dir_all(&trace).unwrap();
    (run, trace)
}

/// The summary.json the daemon writes for this run (its own counts, as the report shows them).
fn summary(trace: &Path) {
    let s = serde_json::json!({"instance": "synthetic", "wall_s": 3.0, "plants": [
        {"plant": "conveyor", "cycles": ROWS, "commands_sent": LAW_COMMANDS,
         "safe_commands_sent": SAFE_COMMANDS, "safe_stops": 1,
         "safe_stop_causes": [["fault", 1]], "faults": [["axis out of travel", 1]]},
        {"plant": "srms", "cycles": ROWS, "commands_sent": LAW_COMMANDS,
         "safe_commands_sent": SAFE_COMMANDS, "safe_stops": 1,
         "safe_stop_causes": [["stale sensors", 1]], "faults": []}]});
    std::fs::write(trace.join("summary.json"), s.to_string()).unwrap();
}

/// Renders, or None (printing why) when the machine has no font for plots.
fn render(trace: &Path) -> Option<(rtcd_report::Rendered, String)> {
    match rtcd_report::render(trace, None) {
        Ok(r) => {
            let html = std::fs::read_to_string(&r.index).unwrap();
            Some((r, html))
        }
        Err(e) if e.to_string().contains("no font for plots") => {
            eprintln!("SKIPPED: {e}");
            None
        }
        Err(e) => panic!("{e}"),
    }
}

/// A PNG's width and height from its header, or None when the file is not a PNG.
fn png_size(p: &Path) -> Option<(u32, u32)> {
    let mut head = [0u8; 24];
    std::fs::File::open(p).ok()?.read_exact(&mut head).ok()?;
    if head[..8] != *b"\x89PNG\r\n\x1a\n" || head[12..16] != *b"IHDR" {
        return None;
    }
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    Some((be(&head[16..20]), be(&head[20..24])))
}

/// The page's facts line that starts with `start` (a list item of the plant's section).
fn fact<'a>(html: &'a str, section: &str, start: &str) -> &'a str {
    let from = html
        .find(&format!("<h2>{section}</h2>"))
        .unwrap_or_else(|| panic!("no section {section}"));
    let rest = &html[from..];
    let at = rest
        .find(&format!("<li>{start}"))
        .unwrap_or_else(|| panic!("no fact '{start}' in {section}: {rest}"));
    let line = &rest[at + 4..];
    &line[..line.find("</li>").unwrap()]
}

#[test]
fn a_run_that_is_not_clean_says_so_first_and_shows_how_the_plant_stopped() {
    let (run, trace) = run_dir("bad");
    srms_trace(&trace.join("trace-srms.csv"), true);
    conveyor_trace(&trace.join("trace-conveyor.csv"));
    summary(&trace);
    std::fs::write(
        run.join("verdict.json"),
        r#"{"clean": false,
            "reasons": [{"plant": "srms", "reason": "manoeuvre unfinished: reached 4.7 of 20.0 s"}],
            "widened": ["srms: stale_after_periods 5 -> 12 (measured max wake-up 9.1 ms)"]}"#,
    )
    .unwrap();
    let Some((r, html)) = render(&trace) else {
        return;
    };

    // The verdict, before anything else.
    let verdict = html
        .find("NOT a clean run")
        .expect("no verdict on the page");
    assert!(verdict < html.find("trace folder").unwrap());
    assert!(html.contains("srms: manoeuvre unfinished: reached 4.7 of 20.0 s"));
    assert!(html.contains("stale_after_periods 5 -&gt; 12 (measured max wake-up 9.1 ms)"));

    // Every chart a PNG on the page.
    for img in &r.images {
        assert!(png_size(img).is_some(), "{} is not a PNG", img.display());
        let name = img.file_name().unwrap().to_str().unwrap();
        assert!(html.contains(&format!("src=\"{name}\"")), "{name}");
    }
    for want in [
        "srms_state.png",
        "srms_commands.png",
        "srms_setpoint.png",
        "srms_sensor_age.png",
        "conveyor_state.png",
        "conveyor_commands.png",
        "conveyor_setpoint.png",
    ] {
        assert!(
            r.images.iter().any(|p| p.ends_with(want)),
            "no {want}: {:?}",
            r.images
        );
        // No larger than a histogram chart (1200 x 480), the report's one-panel size.
        let (w, h) = png_size(&trace.join(want)).unwrap_or_else(|| panic!("{want} not a PNG"));
        assert!(w <= 1200 && h <= 480, "{want} is {w}x{h}");
    }

    // Commands of the law and safe commands counted apart from the trace.
    let law_safe = format!("law commands {LAW_COMMANDS}, safe commands {SAFE_COMMANDS}");
    assert_eq!(LAW_COMMANDS, 2450);
    assert_eq!(SAFE_COMMANDS, 250);
    for plant in ["srms", "conveyor"] {
        let f = fact(&html, plant, "law commands");
        assert!(f.starts_with(&law_safe), "{plant}: {f}");
        assert!(f.contains(&format!("(summary.json: {law_safe})")), "{f}");
    }
    assert!(!html.contains("commands sent"));

    // SafeStops by their cause.
    let stops = fact(&html, "srms", "SafeStops");
    assert!(
        stops.starts_with("SafeStops: 1, by cause: stale sensors 1; 0.50 s in SafeStop"),
        "{stops}"
    );
    let stops = fact(&html, "conveyor", "SafeStops");
    assert!(
        stops.starts_with("SafeStops: 1, by cause: fault 1"),
        "{stops}"
    );
    let faults = fact(&html, "conveyor", "faults");
    assert_eq!(faults, "faults: axis out of travel (code 3) on 1 cycles");
    assert!(html.contains("1 SafeStop onsets, each marked and labelled with its cause"));
    let _ = std::fs::remove_dir_all(&run);
}

#[test]
fn a_clean_run_says_clean_and_nothing_else() {
    let (run, trace) = run_dir("good");
    srms_trace(&trace.join("trace-srms.csv"), true);
    std::fs::write(
        run.join("verdict.json"),
        r#"{"clean": true, "reasons": []}"#,
    )
    .unwrap();
    let Some((_, html)) = render(&trace) else {
        return;
    };
    assert!(html.contains("clean run"));
    assert!(!html.contains("NOT"), "{html}");
    assert!(!html.contains("widened"));

    // Without the file there is no verdict, and never the word clean.
    std::fs::remove_file(run.join("verdict.json")).unwrap();
    let (_, html) = render(&trace).unwrap();
    assert!(html.contains("no verdict (not a demo run)"));
    assert!(!html.contains("clean"));
    let _ = std::fs::remove_dir_all(&run);
}

#[test]
fn an_older_trace_without_joint_torques_or_paths_still_renders() {
    let (run, trace) = run_dir("old");
    srms_trace(&trace.join("trace-srms.csv"), false);
    let Some((r, html)) = render(&trace) else {
        return;
    };
    let names: Vec<&str> = r
        .images
        .iter()
        .map(|p| p.file_name().unwrap().to_str().unwrap())
        .collect();
    assert!(!names.contains(&"srms_commands.png"), "{names:?}");
    assert!(!names.contains(&"srms_setpoint.png"), "{names:?}");
    for want in ["srms_state.png", "srms_tracking.png", "srms_sensor_age.png"] {
        assert!(names.contains(&want), "no {want}: {names:?}");
    }
    assert!(fact(&html, "srms", "law commands").starts_with("law commands 2450, safe commands 250"));
    assert!(html.contains("stale sensors"));
    let _ = std::fs::remove_dir_all(&run);
}

#[test]
fn many_safe_stops_are_all_marked_and_the_unlabelled_ones_counted() {
    let (run, trace) = run_dir("many");
    // 40 SafeStops of 20 cycles each, every 70 cycles; a stop requested for the first ten.
    srms_trace_in(&trace.join("trace-srms.csv"), true, |i| match i % 70 {
        _ if i < 70 => (1, 0),
        0 if i < 770 => (3, 5),
        0 => (3, 2),
        1..20 => (3, 0),
        _ => (2, 0),
    });
    let Some((_, html)) = render(&trace) else {
        return;
    };
    let stops = fact(&html, "srms", "SafeStops");
    assert!(
        stops.starts_with("SafeStops: 42, by cause: stale sensors 32, stop requested 10"),
        "{stops}"
    );
    let caption = html
        .split("<figcaption>")
        .find(|c| c.starts_with("srms: the lifecycle state"))
        .unwrap();
    let labelled: u64 = caption
        .split("one a pixel at most); ")
        .nth(1)
        .and_then(|c| c.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{caption}"));
    assert!((1..=12).contains(&labelled), "{caption}");
    assert!(
        caption.contains(&format!("{} more not labelled", 42 - labelled)),
        "{caption}"
    );
    let _ = std::fs::remove_dir_all(&run);
}
