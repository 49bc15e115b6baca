//! The page: the run's verdict, the headline figures from summary.json, then each section's
//! charts. A small
//! script writes how many images loaded, which the report's test reads in headless Chromium.

use std::path::Path;

use crate::verdict::Verdict;
use crate::Section;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A row of the latency table from a percentiles object of summary.json.
fn latency_row(name: &str, p: &serde_json::Value) -> String {
    let f = |k: &str| {
        p.get(k)
            .and_then(|v| v.as_f64())
            .map_or("-".into(), |v| format!("{v:.1}"))
    };
    format!(
        "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
        esc(name),
        p.get("count").and_then(|v| v.as_u64()).unwrap_or(0),
        f("p50_us"),
        f("p90_us"),
        f("p99_us"),
        f("p999_us"),
        f("p9999_us"),
        f("max_us")
    )
}

fn summary_html(s: &serde_json::Value) -> String {
    let mut h = String::new();
    if let Some(plants) = s.get("plants").and_then(|p| p.as_array()) {
        for p in plants {
            let name = p.get("plant").and_then(|v| v.as_str()).unwrap_or("?");
            let n = |k: &str| p.get(k).and_then(|v| v.as_u64()).unwrap_or(0);
            h += &format!(
                "<h3>{}</h3><p>{} cycles, {} overruns, {} SafeStops; law commands {}, safe commands {}, received by the actuator {}, lost {}; sensor gaps {}</p>",
                esc(name),
                n("cycles"),
                n("overruns"),
                n("safe_stops"),
                n("commands_sent"),
                n("safe_commands_sent"),
                n("commands_received_by_actuator"),
                n("commands_lost"),
                n("sensor_gaps")
            );
            h += "<table><tr><th>us</th><th>count</th><th>p50</th><th>p90</th><th>p99</th><th>p99.9</th><th>p99.99</th><th>max</th></tr>";
            for (key, label) in [
                ("wakeup_latency", "wake-up latency"),
                ("compute", "compute per cycle"),
                ("sensor_age", "sensor age at use"),
                ("command_to_actuator", "publish -> actuator applied"),
                ("closed_loop", "closed loop"),
            ] {
                if let Some(v) = p.get(key) {
                    h += &latency_row(label, v);
                }
            }
            h += "</table>";
        }
    }
    h
}

/// The verdict, first on the page: "clean run" only when verdict.json says `"clean": true`.
fn verdict_html(v: &Verdict) -> String {
    match v {
        Verdict::Absent => "<p class=\"verdict none\">no verdict (not a demo run)</p>\n".into(),
        Verdict::Unreadable { file, why } => format!(
            "<p class=\"verdict none\">no verdict: <code>{}</code> is unreadable ({})</p>\n",
            esc(file),
            esc(why)
        ),
        Verdict::Read {
            file,
            clean,
            reasons,
            widened,
        } => {
            let mut h = if *clean {
                "<p class=\"verdict ok\">clean run</p>\n".to_string()
            } else {
                "<p class=\"verdict bad\">NOT a clean run</p>\n".to_string()
            };
            if !reasons.is_empty() {
                h += "<ul class=\"reasons\">";
                for r in reasons {
                    h += &format!("<li>{}</li>", esc(r));
                }
                h += "</ul>\n";
            }
            if !widened.is_empty() {
                h += "<p>time budgets widened for this machine:</p><ul class=\"widened\">";
                for w in widened {
                    h += &format!("<li>{}</li>", esc(w));
                }
                h += "</ul>\n";
            }
            h += &format!(
                "<p class=\"source\">verdict from <code>{}</code></p>\n",
                esc(file)
            );
            h
        }
    }
}

pub fn page(
    dir: &Path,
    summary: Option<&serde_json::Value>,
    verdict: &Verdict,
    sections: &[Section],
) -> String {
    let mut h = String::from(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>rtcd run report</title>\n<style>\
body{font-family:sans-serif;max-width:1250px;margin:1em auto;color:#222}\
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}\
td:first-child{text-align:left}figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}\
figcaption{color:#555}.verdict{font-size:1.8em;font-weight:bold;padding:.3em .6em;margin:.3em 0}\
.verdict.ok{background:#d8f5d8;color:#145214}.verdict.bad{background:#fbd5d5;color:#8b0000}\
.verdict.none{background:#eee;color:#444;font-size:1.2em}.reasons li{color:#8b0000;font-weight:bold}\
.source{color:#777;font-size:.9em}</style></head><body>\n",
    );
    h += "<h1>rtcd run report</h1>\n";
    h += &verdict_html(verdict);
    h += &format!(
        "<p>trace folder: <code>{}</code></p>\n",
        esc(&dir.display().to_string())
    );
    if let Some(s) = summary {
        let inst = s.get("instance").and_then(|v| v.as_str()).unwrap_or("?");
        let wall = s.get("wall_s").and_then(|v| v.as_f64()).unwrap_or(0.0);
        h += &format!(
            "<h2>Summary</h2><p>instance <code>{}</code>, {wall:.1} s</p>{}",
            esc(inst),
            summary_html(s)
        );
    }
    for s in sections {
        h += &format!("<h2>{}</h2><ul>", esc(&s.heading));
        for f in &s.facts {
            h += &format!("<li>{}</li>", esc(f));
        }
        h += "</ul>\n";
        for f in &s.figures {
            h += &format!(
                "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>\n",
                esc(&f.file),
                esc(&f.caption),
                esc(&f.caption)
            );
        }
    }
    h += "<p id=\"images-status\">images: not checked (scripts off)</p>\n<script>\
window.addEventListener('load',function(){var im=Array.prototype.slice.call(document.images);\
var ok=im.filter(function(i){return i.complete&&i.naturalWidth>0;}).length;\
document.getElementById('images-status').textContent='images loaded: '+ok+' of '+im.length;});\
</script>\n</body></html>\n";
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Figure, Section};

    #[test]
    fn the_page_lists_every_figure_and_escapes_text() {
        let s = Section {
            heading: "a<b".into(),
            facts: vec!["x & y".into()],
            figures: vec![Figure {
                file: "f.png".into(),
                caption: "c".into(),
            }],
        };
        let summary = serde_json::json!({"instance": "i", "wall_s": 1.0, "plants": [
            {"plant": "conveyor", "cycles": 10, "closed_loop": {"count": 3, "p50_us": 1.5}}]});
        let p = page(
            Path::new("/t"),
            Some(&summary),
            &Verdict::Absent,
            std::slice::from_ref(&s),
        );
        assert!(p.contains("<img src=\"f.png\""));
        assert!(p.contains("no verdict (not a demo run)") && !p.contains("clean"));
        assert!(p.contains("a&lt;b") && p.contains("x &amp; y"));
        assert!(p.contains("<td>closed loop</td><td>3</td><td>1.5</td>"));
        assert!(p.contains("images-status"));

        let dirty = Verdict::Read {
            file: "v.json".into(),
            clean: false,
            reasons: vec!["srms: manoeuvre unfinished".into()],
            widened: vec!["srms: stale_after_periods 5 -> 12".into()],
        };
        let p = page(Path::new("/t"), None, &dirty, &[s]);
        let top = p.find("NOT a clean run").unwrap();
        assert!(
            top < p.find("trace folder").unwrap(),
            "the verdict comes first"
        );
        assert!(p.contains("<li>srms: manoeuvre unfinished</li>"));
        assert!(p.contains("stale_after_periods 5 -&gt; 12"));
    }

    #[test]
    fn the_summary_counts_law_and_safe_commands_apart() {
        let summary = serde_json::json!({"plants": [
            {"plant": "srms", "commands_sent": 70, "safe_commands_sent": 30}]});
        let p = page(Path::new("/t"), Some(&summary), &Verdict::Absent, &[]);
        assert!(p.contains("law commands 70, safe commands 30"), "{p}");
        assert!(!p.contains("commands sent"));
    }
}
