//! The soak run's verdict: the demo's processes for as long as asked, then whether anything
//! went missing without being counted, whether the trace lost records, and whether any
//! process's resident memory grew.

use serde::Serialize;
use serde_json::Value;

/// Resident memory may grow by at most this from the end of warm-up to the end, KiB.
pub const RSS_GROWTH_LIMIT_KIB: i64 = 1024;

#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Verdict {
    pub seconds: f64,
    pub cycles: u64,
    pub overruns: u64,
    /// Commands the daemon sent that the actuator neither received nor counted as a gap.
    pub unaccounted_commands: i64,
    /// Gaps counted from sequence numbers (accounted: each one is known).
    pub command_gaps: u64,
    pub sensor_gaps: u64,
    pub report_gaps: u64,
    pub sonar_frame_gaps: u64,
    pub trace_records_dropped: u64,
    /// Cycles the daemon ran that are not in the trace (neither written nor counted dropped).
    pub trace_records_missing: i64,
    /// (process, growth KiB) from the end of warm-up to the end of the run.
    pub rss_growth_kib: Vec<(String, i64)>,
    /// Every process exited 0 when stopped. (Whether the plants did their job, SafeStops from
    /// timing included, is the demo's verdict; a soak judges losses, gaps and growth.)
    pub clean_stop: bool,
    pub failures: Vec<String>,
}

impl Verdict {
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

/// Judges a demo report (what `rtcd-bench demo --json` prints).
pub fn verdict(r: &Value) -> Verdict {
    let u = |v: &Value| v.as_u64().unwrap_or(0);
    let c = &r["daemon"]["plants"][0];
    let mut v = Verdict {
        seconds: r["seconds"].as_f64().unwrap_or(0.0),
        cycles: u(&c["cycles"]),
        overruns: u(&c["overruns"]),
        command_gaps: u(&r["actuator"]["command_gaps"]),
        sensor_gaps: u(&c["sensor_gaps"]),
        report_gaps: u(&r["plant"]["report_gaps"]),
        sonar_frame_gaps: u(&r["daemon"]["sonar"]["frame_gaps"]),
        trace_records_dropped: u(&r["daemon"]["trace_records_dropped"]),
        clean_stop: r["exit_codes"]
            .as_object()
            .is_some_and(|m| !m.is_empty() && m.values().all(|c| c.as_i64() == Some(0))),
        ..Default::default()
    };
    v.unaccounted_commands = u(&r["commands"]["sent"]) as i64
        - u(&r["actuator"]["commands_received"]) as i64
        - v.command_gaps as i64;
    // Every plant's task writes its own rows into the one count of trace records.
    let all_cycles: u64 = r["daemon"]["plants"]
        .as_array()
        .map_or(v.cycles, |ps| ps.iter().map(|p| u(&p["cycles"])).sum());
    v.trace_records_missing = all_cycles as i64
        - u(&r["daemon"]["trace_records_written"]) as i64
        - v.trace_records_dropped as i64;
    // The SRMS arm's drives, when it runs: the same accounting.
    if r["srms"].is_object() {
        let s = &r["srms"];
        v.command_gaps += u(&s["actuator"]["command_gaps"]);
        v.unaccounted_commands += u(&s["commands"]["sent"]) as i64
            - u(&s["actuator"]["commands_received"]) as i64
            - u(&s["actuator"]["command_gaps"]) as i64;
    }
    if let Some(rss) = r["rss"].as_object() {
        for (name, m) in rss {
            match (m["start_kib"].as_i64(), m["end_kib"].as_i64()) {
                (Some(a), Some(b)) => v.rss_growth_kib.push((name.clone(), b - a)),
                _ => v.failures.push(format!(
                    "{name}: resident memory not sampled at start and end"
                )),
            }
        }
    } else {
        v.failures
            .push("no resident memory samples in the report".into());
    }
    if v.cycles == 0 {
        v.failures.push("the daemon ran no cycle".into());
    }
    if v.unaccounted_commands != 0 {
        v.failures.push(format!(
            "{} commands neither received nor counted as gaps",
            v.unaccounted_commands
        ));
    }
    if v.trace_records_dropped > 0 {
        v.failures
            .push(format!("{} trace records dropped", v.trace_records_dropped));
    }
    if v.trace_records_missing != 0 {
        v.failures.push(format!(
            "{} cycles neither in the trace nor counted as dropped",
            v.trace_records_missing
        ));
    }
    for (name, g) in &v.rss_growth_kib {
        if *g > RSS_GROWTH_LIMIT_KIB {
            v.failures.push(format!(
                "{name}: resident memory grew {g} KiB (limit {RSS_GROWTH_LIMIT_KIB})"
            ));
        }
    }
    if !v.clean_stop {
        v.failures
            .push(format!("a process did not exit 0: {}", r["exit_codes"]));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn report() -> Value {
        json!({
            "seconds": 60.0,
            "clean": false,
            "exit_codes": {"daemon": 0, "actuator": 0, "plant": 0},
            "commands": {"sent": 1000},
            "actuator": {"commands_received": 998, "command_gaps": 2},
            "plant": {"report_gaps": 0},
            "daemon": {
                "trace_records_written": 1001, "trace_records_dropped": 0,
                "sonar": {"frame_gaps": 0},
                "plants": [{"cycles": 1001, "overruns": 3, "sensor_gaps": 0}]
            },
            "rss": {"daemon": {"start_kib": 20000, "end_kib": 20100},
                    "plant": {"start_kib": 9000, "end_kib": 9000}}
        })
    }

    #[test]
    fn counted_gaps_pass_and_uncounted_losses_fail() {
        let v = verdict(&report());
        assert!(v.passed(), "{:?}", v.failures);
        assert_eq!(v.command_gaps, 2);
        assert_eq!(
            v.rss_growth_kib,
            vec![("daemon".into(), 100), ("plant".into(), 0)]
        );

        let mut r = report();
        r["actuator"]["commands_received"] = json!(990);
        r["daemon"]["trace_records_written"] = json!(1000);
        r["rss"]["plant"]["end_kib"] = json!(11000);
        let v = verdict(&r);
        assert_eq!(v.unaccounted_commands, 8);
        // A second plant's cycles are in the trace count too.
        let mut two = report();
        two["daemon"]["plants"] = json!([
            {"cycles": 1001, "overruns": 3, "sensor_gaps": 0},
            {"cycles": 500}
        ]);
        two["daemon"]["trace_records_written"] = json!(1501);
        two["srms"] = json!({"commands": {"sent": 500},
            "actuator": {"commands_received": 499, "command_gaps": 0}});
        let w = verdict(&two);
        assert_eq!(w.trace_records_missing, 0);
        assert_eq!(w.unaccounted_commands, 1, "{:?}", w.failures);
        assert_eq!(v.trace_records_missing, 1);
        assert_eq!(v.failures.len(), 3, "{:?}", v.failures);
        // A process that did not exit 0 fails the soak; a run that was not clean for its
        // SafeStops does not (that is the demo's verdict).
        let mut killed = report();
        killed["exit_codes"]["plant"] = Value::Null;
        let k = verdict(&killed);
        assert!(!k.clean_stop && k.failures.iter().any(|f| f.contains("did not exit 0")));
        assert!(verdict(&report()).clean_stop);
        assert!(v.failures[2].contains("plant") && v.failures[2].contains("2000 KiB"));
    }
}
