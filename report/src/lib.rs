//! rtcd-report: a run's trace folder turned into a page a person looks at.
//!
//! [`render`] reads `trace-<plant>.csv` of every servo plant (the daemon's per-cycle rows),
//! `trace-sonar.csv` (the echoes of each ping), `summary.json` and the demo's `verdict.json`
//! (in the trace folder or its parent), and writes `index.html`: the verdict at the top, then
//! PNG charts: each plant's tracking errors (the conveyor's e(t) over its sensor's saturation),
//! setpoint beside actual, every command channel, sensor age and overruns over time with the
//! SafeStops shaded, the lifecycle state as a band on the same time axis with each SafeStop's
//! cause, wake-up, compute and IPC latency histograms on log scales, and the sonar's echoes on a
//! polar plot. The traces are streamed once; a long run costs no more memory than a short one.
//!
//! [`mcap::export`] writes the same folder as one MCAP file for Foxglove Studio and PlotJuggler
//! (`rtcd-lab export --mcap`; docs/trace.md).

pub mod charts;
pub mod error;
pub mod font;
pub mod html;
pub mod mcap;
pub mod servo;
pub mod sonar;
pub mod trace;
pub mod verdict;

use std::path::{Path, PathBuf};

pub use error::{FontError, ReportError};

/// What [`render`] wrote.
#[derive(Debug, Clone)]
pub struct Rendered {
    pub index: PathBuf,
    pub images: Vec<PathBuf>,
}

/// One figure of the page.
#[derive(Debug, Clone)]
pub struct Figure {
    pub file: String,
    pub caption: String,
}

/// A section of the page: a heading, a few lines of figures, and its charts.
#[derive(Debug, Clone, Default)]
pub struct Section {
    pub heading: String,
    pub facts: Vec<String>,
    pub figures: Vec<Figure>,
}

/// Renders the report of `trace` (a trace folder, or one trace CSV) into `out` (default: the
/// trace's folder). One-line errors name the file that is wrong.
pub fn render(trace: &Path, out: Option<&Path>) -> Result<Rendered, ReportError> {
    let (dir, files) = trace_files(trace)?;
    let out = out.map_or_else(|| dir.clone(), Path::to_path_buf);
    std::fs::create_dir_all(&out).map_err(|source| ReportError::CreateDir {
        path: out.clone(),
        source,
    })?;
    // cyclictest's histogram from the same run (the demo leaves it beside the trace folder).
    let baseline = [
        dir.join("cyclictest.txt"),
        dir.join("..").join("cyclictest.txt"),
    ]
    .iter()
    .find_map(|p| std::fs::read_to_string(p).ok())
    .and_then(|t| trace::LogHistogram::from_cyclictest(&t));
    let summary_path = dir.join("summary.json");
    let summary =
        match std::fs::read_to_string(&summary_path) {
            Ok(text) => Some(serde_json::from_str::<serde_json::Value>(&text).map_err(
                |source| ReportError::NotJson {
                    path: summary_path.clone(),
                    source,
                },
            )?),
            Err(_) => None,
        };
    let mut sections = Vec::new();
    for f in &files {
        let name = f.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let plant = trace::trace_part(name).map_or(name, |(plant, _)| plant);
        if plant == "sonar" {
            sections.push(sonar::section(f, &out)?);
        } else {
            let entry = summary
                .as_ref()
                .and_then(|s| s.get("plants"))
                .and_then(|p| p.as_array())
                .and_then(|p| {
                    p.iter()
                        .find(|e| e.get("plant").and_then(|n| n.as_str()) == Some(plant))
                });
            sections.push(servo::section(plant, f, &out, baseline.as_ref(), entry)?);
        }
    }
    let index = out.join("index.html");
    let verdict = verdict::find(&dir);
    let page = html::page(&dir, summary.as_ref(), &verdict, &sections);
    std::fs::write(&index, page).map_err(|source| ReportError::Io {
        path: index.clone(),
        source,
    })?;
    let images = sections
        .iter()
        .flat_map(|s| s.figures.iter().map(|f| out.join(&f.file)))
        .collect();
    Ok(Rendered { index, images })
}

/// The trace folder and its trace files (servo plants first, sonar last), or one file.
fn trace_files(trace: &Path) -> Result<(PathBuf, Vec<PathBuf>), ReportError> {
    if trace.is_file() {
        let dir = trace
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        return Ok((dir, vec![trace.to_path_buf()]));
    }
    let rd = std::fs::read_dir(trace).map_err(|source| ReportError::Io {
        path: trace.to_path_buf(),
        source,
    })?;
    let entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    // Each plant's trace by its first part on disk (a long run may have lost its oldest parts);
    // the reader goes on through the parts that follow.
    let mut first: std::collections::BTreeMap<String, (u32, PathBuf)> = Default::default();
    for p in &entries {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if let Some((plant, part)) = trace::trace_part(name) {
            let e = first.entry(plant.to_string()).or_insert((part, p.clone()));
            if part < e.0 {
                *e = (part, p.clone());
            }
        }
    }
    let mut files: Vec<PathBuf> = first.into_values().map(|(_, p)| p).collect();
    files.sort_by_key(|p| {
        let sonar = p
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(trace::trace_part)
            .is_some_and(|(plant, _)| plant == "sonar");
        (sonar, p.clone())
    });
    if files.is_empty() {
        // The daemon's telemetry.trace_dir: its instance's newest run (`<instance>-latest`).
        let mut latest: Vec<String> = entries
            .iter()
            .filter_map(|p| p.file_name()?.to_str().map(str::to_string))
            .filter(|n| n.ends_with("-latest"))
            .collect();
        latest.sort();
        return match latest.as_slice() {
            [one] => trace_files(&trace.join(one)),
            [] => Err(ReportError::NoTraces {
                dir: trace.to_path_buf(),
            }),
            _ => Err(ReportError::SeveralInstances {
                dir: trace.to_path_buf(),
                latest,
            }),
        };
    }
    Ok((trace.to_path_buf(), files))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trace_dir_resolves_to_its_instances_newest_run_and_each_plants_first_part() {
        let dir = std::env::temp_dir().join(format!("rtcd-report-dir-{}", std::process::id()));
        let run = dir.join("main-20261218T100000Z");
        std::fs::create_dir_all(&run).unwrap();
        for f in [
            "trace-conveyor.2.csv",
            "trace-conveyor.3.csv",
            "trace-sonar.csv",
            "trace-srms.csv",
            "run.json",
        ] {
            std::fs::write(run.join(f), "a\n").unwrap();
        }
        std::os::unix::fs::symlink("main-20261218T100000Z", dir.join("main-latest")).unwrap();
        let (found, files) = trace_files(&dir).unwrap();
        assert_eq!(found, dir.join("main-latest"));
        let names: Vec<_> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            ["trace-conveyor.2.csv", "trace-srms.csv", "trace-sonar.csv"]
        );
        std::os::unix::fs::symlink("main-20261218T100000Z", dir.join("other-latest")).unwrap();
        let e = trace_files(&dir).unwrap_err().to_string();
        assert!(
            e.contains("several instances") && e.contains("other-latest"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
