//! The run's clock: the trace's stamps are CLOCK_MONOTONIC, the MCAP's times are UTC, and
//! `run.json` (or `summary.json`) pairs the two at the run's start.

use std::path::Path;

use super::ExportError;

/// The wall clock of a run's start and where it came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunStart {
    /// The daemon's instance, when the run's files name it.
    pub instance: Option<String>,
    /// UTC at the start, ns since the Unix epoch.
    pub unix_ns: u64,
    /// CLOCK_MONOTONIC at the same moment; None when the start was assumed, which pins it to the
    /// first row of the traces.
    pub monotonic_ns: Option<u64>,
    /// The file (or option) the pair came from.
    pub source: String,
}

/// UTC ns of a monotonic stamp: `start_unix_ns + (t_ns - start_monotonic_ns)`, or None when the
/// result falls outside 1970..2554 (u64 ns).
pub fn wall_ns(start_unix_ns: u64, start_monotonic_ns: u64, t_ns: u64) -> Option<u64> {
    let v = i128::from(start_unix_ns) + i128::from(t_ns) - i128::from(start_monotonic_ns);
    u64::try_from(v).ok()
}

/// The run's start from `run.json`, else `summary.json`, else `assume_start_utc` (RFC 3339); an
/// `assume_start_utc` given always wins (the instance still comes from the files).
pub fn run_start(dir: &Path, assume_start_utc: Option<&str>) -> Result<RunStart, ExportError> {
    let mut instance = None;
    let mut found = None;
    let mut missing = Vec::new();
    for name in ["run.json", "summary.json"] {
        let file = dir.join(name);
        let text = match std::fs::read_to_string(&file) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                missing.push(format!("no {name}"));
                continue;
            }
            Err(e) => return Err(ExportError::Read { file, source: e }),
        };
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| ExportError::RunFile {
                file: file.clone(),
                reason: e.to_string(),
            })?;
        if instance.is_none() {
            instance = v["instance"].as_str().map(str::to_string);
        }
        match (
            v["start_unix_ns"].as_u64(),
            v["start_monotonic_ns"].as_u64(),
        ) {
            (Some(u), Some(m)) if found.is_none() => found = Some((u, m, file)),
            (Some(_), Some(_)) => {}
            _ => missing.push(format!(
                "{name} has no start_unix_ns and start_monotonic_ns"
            )),
        }
    }
    if let Some(text) = assume_start_utc {
        let unix_ns = parse_rfc3339_ns(text).map_err(|reason| ExportError::StartUtc {
            text: text.to_string(),
            reason,
        })?;
        return Ok(RunStart {
            instance,
            unix_ns,
            monotonic_ns: None,
            source: "--assume-start-utc (at the first row of the traces)".into(),
        });
    }
    match found {
        Some((unix_ns, m, file)) => Ok(RunStart {
            instance,
            unix_ns,
            monotonic_ns: Some(m),
            source: file_name(&file),
        }),
        None => Err(ExportError::NoStart {
            dir: dir.to_path_buf(),
            missing: missing.join(", "),
        }),
    }
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into())
}

/// ns since the Unix epoch of an RFC 3339 UTC time, `2026-12-18T10:30:52Z` or
/// `2026-12-18T10:30:52.250Z` (fractions to the ns; a space may stand for the `T`).
pub fn parse_rfc3339_ns(s: &str) -> Result<u64, &'static str> {
    let t = humantime::parse_rfc3339_weak(s.trim())
        .map_err(|_| "expected a UTC time YYYY-MM-DDTHH:MM:SS[.fraction]Z")?;
    t.duration_since(std::time::UNIX_EPOCH)
        .ok()
        .and_then(|d| u64::try_from(d.as_nanos()).ok())
        .ok_or("before 1970 or after 2554")
}

/// RFC 3339 UTC of ns since the Unix epoch, to the ns: `2026-12-18T10:30:52.000000001Z`.
pub fn format_rfc3339_ns(ns: u64) -> String {
    let t = std::time::UNIX_EPOCH + std::time::Duration::from_nanos(ns);
    humantime::format_rfc3339_nanos(t).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_monotonic_stamp_maps_to_utc_from_the_start_pair() {
        let unix = 1_700_000_000_000_000_000;
        let mono = 5_000_000_000;
        assert_eq!(
            wall_ns(unix, mono, 5_001_000_000),
            Some(1_700_000_000_001_000_000)
        );
        // A row before the start pair (the task woke before run.json was written).
        assert_eq!(wall_ns(unix, mono, 4_999_999_999), Some(unix - 1));
        assert_eq!(wall_ns(0, mono, 4_000_000_000), None);
        assert_eq!(wall_ns(u64::MAX, 0, 1), None);
    }

    #[test]
    fn rfc3339_times_parse_to_the_ns_and_print_back() {
        assert_eq!(parse_rfc3339_ns("1970-01-01T00:00:00Z"), Ok(0));
        assert_eq!(
            parse_rfc3339_ns("2023-11-14T22:13:20Z"),
            Ok(1_700_000_000_000_000_000)
        );
        assert_eq!(
            parse_rfc3339_ns("2023-11-14T22:13:20.5Z"),
            Ok(1_700_000_000_500_000_000)
        );
        assert_eq!(
            parse_rfc3339_ns("2024-02-29 00:00:00.000000001Z"),
            Ok(1_709_164_800_000_000_001)
        );
        assert_eq!(
            format_rfc3339_ns(1_700_000_000_000_000_123),
            "2023-11-14T22:13:20.000000123Z"
        );
        assert_eq!(
            format_rfc3339_ns(1_709_164_800_000_000_001),
            "2024-02-29T00:00:00.000000001Z"
        );
        assert!(parse_rfc3339_ns("2023-02-29T00:00:00Z").is_err());
        assert!(parse_rfc3339_ns("2023-11-14T23:13:20+01:00").is_err());
        // Without a zone the time is taken as UTC (the flag says UTC).
        assert_eq!(
            parse_rfc3339_ns("2023-11-14T22:13:20"),
            Ok(1_700_000_000_000_000_000)
        );
        assert!(parse_rfc3339_ns("1969-12-31T23:59:59Z").is_err());
        assert!(parse_rfc3339_ns("yesterday").is_err());
    }

    #[test]
    fn run_json_wins_then_summary_json_and_a_missing_pair_is_named() {
        let dir = std::env::temp_dir().join(format!("rtcd-mcap-clock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let err = run_start(&dir, None).unwrap_err().to_string();
        assert!(err.contains(&dir.display().to_string()), "{err}");
        assert!(err.contains("no run.json, no summary.json"), "{err}");
        assert!(err.contains("--assume-start-utc"), "{err}");
        std::fs::write(
            dir.join("summary.json"),
            r#"{"instance":"cell-2","start_unix_ns":7,"start_monotonic_ns":3}"#,
        )
        .unwrap();
        let s = run_start(&dir, None).unwrap();
        assert_eq!((s.unix_ns, s.monotonic_ns), (7, Some(3)));
        assert_eq!(s.source, "summary.json");
        std::fs::write(
            dir.join("run.json"),
            r#"{"instance":"cell-1","start_unix_ns":11,"start_monotonic_ns":5}"#,
        )
        .unwrap();
        let s = run_start(&dir, None).unwrap();
        assert_eq!(s.instance.as_deref(), Some("cell-1"));
        assert_eq!(
            (s.unix_ns, s.monotonic_ns, s.source.as_str()),
            (11, Some(5), "run.json")
        );
        let s = run_start(&dir, Some("1970-01-01T00:00:01Z")).unwrap();
        assert_eq!((s.unix_ns, s.monotonic_ns), (1_000_000_000, None));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
