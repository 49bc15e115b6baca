//! The demo's verdict on its run (`verdict.json`, in the run folder: the trace folder's parent,
//! or the trace folder itself): whether the run was clean, why not, and which time budgets the
//! demo widened for this machine.

use std::path::Path;

/// What the page says about the run's verdict.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// No verdict.json: not a demo run.
    Absent,
    /// verdict.json exists but says nothing the page can trust (not JSON, no boolean `clean`).
    Unreadable { file: String, why: String },
    /// The verdict: clean only when the file says `"clean": true`.
    Read {
        file: String,
        clean: bool,
        /// One line per reason, "plant: reason".
        reasons: Vec<String>,
        /// The time budgets widened for the run.
        widened: Vec<String>,
    },
}

/// The verdict of the run whose trace folder is `dir`: its verdict.json, else its parent's.
pub fn find(dir: &Path) -> Verdict {
    for file in [
        dir.join("verdict.json"),
        dir.join("..").join("verdict.json"),
    ] {
        if let Ok(text) = std::fs::read_to_string(&file) {
            return parse(&file.display().to_string(), &text);
        }
    }
    Verdict::Absent
}

/// The verdict in `text` (the contents of `file`).
pub fn parse(file: &str, text: &str) -> Verdict {
    let unreadable = |why: String| Verdict::Unreadable {
        file: file.to_string(),
        why,
    };
    let v: serde_json::Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(e) => return unreadable(format!("not JSON: {e}")),
    };
    let Some(clean) = v.get("clean").and_then(|c| c.as_bool()) else {
        return unreadable("no boolean \"clean\" in it".into());
    };
    let lines = |key: &str| -> Vec<String> {
        v.get(key)
            .and_then(|l| l.as_array())
            .map(|l| l.iter().map(line).collect())
            .unwrap_or_default()
    };
    Verdict::Read {
        file: file.to_string(),
        clean,
        reasons: lines("reasons"),
        widened: lines("widened"),
    }
}

/// One entry of a verdict list as a line: a string as it is, {plant, reason} as "plant: reason",
/// anything else as its JSON.
fn line(v: &serde_json::Value) -> String {
    if let Some(s) = v.as_str() {
        return s.to_string();
    }
    match (
        v.get("plant").and_then(|p| p.as_str()),
        v.get("reason").and_then(|r| r.as_str()),
    ) {
        (Some(p), Some(r)) => format!("{p}: {r}"),
        (None, Some(r)) => r.to_string(),
        _ => v.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_verdict_is_clean_only_when_the_file_says_so() {
        let v = parse(
            "v.json",
            r#"{"clean": false, "reasons": [{"plant": "srms", "reason": "manoeuvre unfinished"}, "x"],
                "widened": ["srms: stale_after_periods 5 -> 12"]}"#,
        );
        let Verdict::Read {
            clean,
            reasons,
            widened,
            ..
        } = v
        else {
            panic!("{v:?}")
        };
        assert!(!clean);
        assert_eq!(reasons, vec!["srms: manoeuvre unfinished", "x"]);
        assert_eq!(widened, vec!["srms: stale_after_periods 5 -> 12"]);
        assert!(matches!(
            parse("v.json", r#"{"clean": true}"#),
            Verdict::Read { clean: true, ref reasons, ref widened, .. } if reasons.is_empty() && widened.is_empty()
        ));
        assert!(matches!(
            parse("v.json", r#"{"clean": "yes"}"#),
            Verdict::Unreadable { .. }
        ));
        assert!(matches!(parse("v.json", "{"), Verdict::Unreadable { .. }));
        assert_eq!(find(Path::new("/nonexistent/trace")), Verdict::Absent);
    }
}
