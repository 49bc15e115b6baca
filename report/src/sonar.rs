//! The section of the sonar's trace (`trace-sonar.csv`, one row per echo).

use std::path::Path;

use crate::charts;
use crate::trace::{for_each_row, header, LogHistogram};
use crate::{Figure, ReportError, Section};

/// Echoes drawn at most; beyond, every k-th is drawn (the count printed is all of them).
const MAX_DRAWN: usize = 20_000;

pub fn section(file: &Path, out: &Path) -> Result<Section, ReportError> {
    let cols = header(file)?;
    let ping = cols.need("ping", file)?;
    let k = cols.need("k", file)?;
    let range = cols.need("range_m", file)?;
    let bearing = cols.need("bearing_rad", file)?;
    let snr = cols.need("snr_db", file)?;
    let processing = cols.need("processing_ns", file)?;
    let stamp = cols.need("frame_stamp_ns", file)?;
    let published = cols.need("published_ns", file)?;
    let mut echoes = Vec::new();
    let mut n_echoes = 0u64;
    let mut pings = 0u64;
    let mut last_ping = f64::NAN;
    let mut proc_hist = LogHistogram::default();
    let mut latency_hist = LogHistogram::default();
    let mut max_range: f64 = 0.0;
    let (_, counts) = for_each_row(file, |r| {
        if r[ping] != last_ping {
            last_ping = r[ping];
            pings += 1;
            proc_hist.record_us(r[processing] / 1e3);
            latency_hist.record_us((r[published] - r[stamp]) / 1e3);
        }
        if r[k] >= 0.0 && r[range].is_finite() && r[bearing].is_finite() {
            n_echoes += 1;
            max_range = max_range.max(r[range]);
            if echoes.len() < MAX_DRAWN || n_echoes.is_multiple_of(n_echoes / MAX_DRAWN as u64 + 1)
            {
                echoes.push((r[range], r[bearing], r[snr]));
            }
        }
    })?;
    let mut figures = Vec::new();
    let polar = "sonar_polar.png".to_string();
    charts::polar(
        &out.join(&polar),
        "sonar: echoes seen",
        &echoes,
        (max_range * 1.1).max(1.0),
    )?;
    figures.push(Figure {
        file: polar,
        caption: "sonar: every echo the beam former reported, by range and bearing (broadside up)"
            .into(),
    });
    let lat = "sonar_latency.png".to_string();
    charts::log_histograms(
        &out.join(&lat),
        "sonar: per ping",
        &[
            ("beam former".into(), &proc_hist),
            ("ping stamp -> detections published".into(), &latency_hist),
        ],
    )?;
    figures.push(Figure {
        file: lat,
        caption: "sonar: processing time and latency per ping (log-log)".into(),
    });
    let mut facts = vec![format!("{pings} pings, {n_echoes} echoes")];
    if counts.truncated_last_line {
        facts.push("the last line of the trace was cut short and is left out".into());
    }
    Ok(Section {
        heading: "sonar".into(),
        facts,
        figures,
    })
}
