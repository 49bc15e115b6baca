//! Reading the daemon's CSV traces by column name, in one streaming pass, into what the charts
//! need: min/max envelopes of the time series (bounded in size however long the run) and log
//! histograms of the latencies (every sample counted, none clipped).

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Lines};
use std::path::{Path, PathBuf};

use crate::error::ReportError;

/// Points a time-series envelope keeps at most (a chart is about 1,400 pixels wide).
pub const ENVELOPE_POINTS: usize = 4000;

/// A CSV header: column name -> index.
#[derive(Debug, Clone)]
pub struct Columns {
    names: Vec<String>,
    index: HashMap<String, usize>,
}

impl Columns {
    pub fn parse(header: &str) -> Self {
        let names: Vec<String> = header.trim().split(',').map(|s| s.to_string()).collect();
        let index = names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), i))
            .collect();
        Self { names, index }
    }

    pub fn get(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    /// The column, or a one-line error naming it and the file.
    pub fn need(&self, name: &str, file: &Path) -> Result<usize, ReportError> {
        self.get(name).ok_or_else(|| ReportError::MissingColumn {
            path: file.to_path_buf(),
            column: name.to_owned(),
        })
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }
}

/// The lines of a file read through a buffer of `capacity` bytes.
fn open_lines(file: &Path, capacity: usize) -> Result<Lines<BufReader<File>>, ReportError> {
    let f = File::open(file).map_err(|source| io_error(file, source))?;
    Ok(BufReader::with_capacity(capacity, f).lines())
}

/// The first line of a CSV file, its header.
fn header_line(file: &Path, lines: &mut Lines<BufReader<File>>) -> Result<String, ReportError> {
    match lines.next() {
        Some(Ok(h)) => Ok(h),
        Some(Err(source)) => Err(io_error(file, source)),
        None => Err(ReportError::EmptyFile {
            path: file.to_path_buf(),
        }),
    }
}

fn io_error(file: &Path, source: std::io::Error) -> ReportError {
    ReportError::Io {
        path: file.to_path_buf(),
        source,
    }
}

/// The header of a CSV file.
pub fn header(file: &Path) -> Result<Columns, ReportError> {
    let mut lines = open_lines(file, 8 << 10)?;
    Ok(Columns::parse(&header_line(file, &mut lines)?))
}

/// The plant and part number of a trace file's name: `trace-conveyor.csv` is ("conveyor", 0),
/// `trace-conveyor.3.csv` ("conveyor", 3); anything else is None.
pub fn trace_part(name: &str) -> Option<(&str, u32)> {
    let stem = name.strip_prefix("trace-")?.strip_suffix(".csv")?;
    match stem.rsplit_once('.') {
        Some((plant, n)) if !plant.is_empty() => n.parse().ok().map(|n| (plant, n)),
        Some(_) => None,
        None => (!stem.is_empty()).then_some((stem, 0)),
    }
}

/// `file` and the parts of the same trace that follow it, in order (a long run's trace goes on
/// in `trace-<plant>.1.csv`, `.2.csv`, ...).
pub fn parts_from(file: &Path) -> Vec<PathBuf> {
    let mut parts = vec![file.to_path_buf()];
    let name = file
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    if let Some((plant, first)) = trace_part(name) {
        let dir = file.parent().unwrap_or(Path::new("."));
        for n in first + 1.. {
            let next = dir.join(format!("trace-{plant}.{n}.csv"));
            if !next.exists() {
                break;
            }
            parts.push(next);
        }
    }
    parts
}

/// Calls `row` with the parsed fields of every data row of `file` and of the parts that follow
/// it (empty or unparsable fields are NaN). Every part must have the first one's header; only
/// the last line of a part may be cut short (a run killed mid-write).
pub fn for_each_row(
    file: &Path,
    mut row: impl FnMut(&[f64]),
) -> Result<(Columns, RowCounts), ReportError> {
    let mut cols: Option<Columns> = None;
    let mut fields = Vec::new();
    let mut counts = RowCounts::default();
    for part in parts_from(file) {
        let mut lines = open_lines(&part, 1 << 20)?;
        let header = header_line(&part, &mut lines)?;
        let n = match &cols {
            None => {
                let c = Columns::parse(&header);
                let n = c.names().len();
                cols = Some(c);
                n
            }
            Some(c) if c.names().join(",") == header.trim() => c.names().len(),
            Some(_) => {
                return Err(ReportError::HeaderDiffers {
                    path: part,
                    first: file.to_path_buf(),
                })
            }
        };
        let mut pending_bad: Option<usize> = None;
        for (i, line) in lines.enumerate() {
            let line = line.map_err(|source| ReportError::ReadLine {
                path: part.clone(),
                line: i + 2,
                source,
            })?;
            if let Some(bad) = pending_bad.take() {
                return Err(ReportError::FieldCount {
                    path: part,
                    line: bad,
                    expected: n,
                });
            }
            fields.clear();
            fields.extend(
                line.split(',')
                    .map(|s| s.trim().parse::<f64>().unwrap_or(f64::NAN)),
            );
            if fields.len() != n {
                // Only acceptable as the last line of a part.
                pending_bad = Some(i + 2);
                continue;
            }
            counts.rows += 1;
            row(&fields);
        }
        if pending_bad.is_some() {
            counts.truncated_last_line = true;
        }
    }
    Ok((cols.unwrap_or_else(|| Columns::parse("")), counts))
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RowCounts {
    pub rows: u64,
    pub truncated_last_line: bool,
}

/// An envelope's points: (t, min, max).
pub type EnvelopePoints = Vec<(f64, f64, f64)>;

/// A time series reduced to at most [`ENVELOPE_POINTS`] (t, min, max) points: when full, pairs of
/// neighbours merge and the group doubles, so any run length gives an envelope that keeps every
/// extreme.
#[derive(Debug, Clone, Default)]
pub struct Envelope {
    pub points: EnvelopePoints,
    group: usize,
    acc: Option<(f64, f64, f64, usize)>,
}

impl Envelope {
    pub fn push(&mut self, t: f64, v: f64) {
        if !t.is_finite() || !v.is_finite() {
            return;
        }
        if self.group == 0 {
            self.group = 1;
        }
        let a = self.acc.get_or_insert((t, v, v, 0));
        a.1 = a.1.min(v);
        a.2 = a.2.max(v);
        a.3 += 1;
        if a.3 >= self.group {
            self.points.push((a.0, a.1, a.2));
            self.acc = None;
            if self.points.len() >= ENVELOPE_POINTS {
                self.points = self
                    .points
                    .chunks(2)
                    .map(|c| {
                        let lo = c.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
                        let hi = c.iter().map(|p| p.2).fold(f64::NEG_INFINITY, f64::max);
                        (c[0].0, lo, hi)
                    })
                    .collect();
                self.group *= 2;
            }
        }
    }

    /// The points, including a partly filled last group.
    pub fn finish(mut self) -> EnvelopePoints {
        if let Some(a) = self.acc.take() {
            self.points.push((a.0, a.1, a.2));
        }
        self.points
    }
}

/// The daemon's lifecycle states by their code in the trace's `state` column.
pub const STATE_NAMES: [&str; 5] = ["Init", "Ready", "Active", "SafeStop", "Shutdown"];
/// `state` of an active plant (commands of the control law).
pub const ACTIVE: u8 = 2;
/// `state` of a braked plant (safe commands).
pub const SAFE_STOP: u8 = 3;

/// A state's name, or its code when the daemon's list has none.
pub fn state_name(state: u8) -> String {
    STATE_NAMES
        .get(state as usize)
        .map_or_else(|| format!("state {state}"), |n| n.to_string())
}

/// How much a state must be seen when runs merge: a merged stretch shows its most severe
/// state, so a short SafeStop is never hidden by the Active time around it.
fn severity(state: u8) -> u8 {
    match state {
        2 => 0, // Active
        1 => 1, // Ready
        0 => 2, // Init
        4 => 3, // Shutdown
        3 => 4, // SafeStop
        _ => 5, // a code the report does not know
    }
}

/// One stretch of one lifecycle state, t0..t1 (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Run {
    pub t0: f64,
    pub t1: f64,
    pub state: u8,
}

/// The lifecycle state over time, run-length coded from the per-cycle rows and bounded: when
/// more than [`StateRuns::MAX_RUNS`] runs are held, the runs shorter than a small fraction of
/// the time seen so far merge (each merged stretch taking its most severe state), so an hour
/// of a state flickering every cycle costs no more than a few thousand runs. The time spent in
/// each state is summed exactly, row to row, whatever the merging.
#[derive(Debug, Clone, Default)]
pub struct StateRuns {
    runs: Vec<Run>,
    last: Option<(f64, u8)>,
    seconds: [f64; 6],
}

impl StateRuns {
    /// Runs held at most; a merge leaves at most half of them.
    pub const MAX_RUNS: usize = 8192;

    /// The row at time `t` (s, non-decreasing) was in `state`.
    pub fn push(&mut self, t: f64, state: u8) {
        if !t.is_finite() {
            return;
        }
        if let Some((tl, sl)) = self.last {
            self.seconds[(sl as usize).min(5)] += (t - tl).max(0.0);
        }
        self.last = Some((t, state));
        match self.runs.last_mut() {
            Some(r) if r.state == state => r.t1 = r.t1.max(t),
            Some(r) => {
                r.t1 = r.t1.max(t);
                let t0 = r.t1;
                self.runs.push(Run { t0, t1: t0, state });
            }
            None => self.runs.push(Run {
                t0: t,
                t1: t,
                state,
            }),
        }
        if self.runs.len() > Self::MAX_RUNS {
            let span = self.runs[self.runs.len() - 1].t1 - self.runs[0].t0;
            // Every merged stretch or kept run is at least this long, so at most
            // 2 * span / quantum + 1 = MAX_RUNS / 2 + 1 remain.
            let quantum = (4.0 * span / Self::MAX_RUNS as f64).max(f64::MIN_POSITIVE);
            self.runs = merge(&self.runs, quantum);
        }
    }

    /// The runs held (adjacent runs differ in state).
    pub fn runs(&self) -> &[Run] {
        &self.runs
    }

    /// The runs with those shorter than `quantum` (s; a chart's pixel) merged into stretches of
    /// at least `quantum`, each shown as the most severe state in it.
    pub fn merged(&self, quantum: f64) -> Vec<Run> {
        merge(&self.runs, quantum.max(f64::MIN_POSITIVE))
    }

    /// Seconds spent in `state`, summed from each row to the next (codes above 4 together).
    pub fn seconds_in(&self, state: u8) -> f64 {
        self.seconds[(state as usize).min(5)]
    }
}

/// The intervals of `runs` in `state`.
pub fn spans_of(runs: &[Run], state: u8) -> Vec<(f64, f64)> {
    runs.iter()
        .filter(|r| r.state == state)
        .map(|r| (r.t0, r.t1))
        .collect()
}

fn merge(runs: &[Run], quantum: f64) -> Vec<Run> {
    fn keep(out: &mut Vec<Run>, r: Run) {
        match out.last_mut() {
            Some(l) if l.state == r.state => l.t1 = r.t1,
            _ => out.push(r),
        }
    }
    let mut out = Vec::new();
    let mut cell: Option<Run> = None;
    for &r in runs {
        if r.t1 - r.t0 >= quantum {
            if let Some(c) = cell.take() {
                keep(&mut out, c);
            }
            keep(&mut out, r);
            continue;
        }
        let c = cell.get_or_insert(r);
        c.t1 = r.t1;
        if severity(r.state) > severity(c.state) {
            c.state = r.state;
        }
        if c.t1 - c.t0 >= quantum {
            keep(&mut out, *c);
            cell = None;
        }
    }
    if let Some(c) = cell {
        keep(&mut out, c);
    }
    out
}

/// Log-spaced histogram of latencies in microseconds: 20 bins a decade from 0.1 us to 100 s,
/// with every sample outside the range counted in the end bins (never dropped).
#[derive(Debug, Clone)]
pub struct LogHistogram {
    pub counts: Vec<u64>,
    pub total: u64,
    pub max_us: f64,
}

impl Default for LogHistogram {
    fn default() -> Self {
        Self {
            counts: vec![0; Self::BINS],
            total: 0,
            max_us: 0.0,
        }
    }
}

impl LogHistogram {
    pub const PER_DECADE: usize = 20;
    pub const LO_US: f64 = 0.1;
    pub const BINS: usize = 9 * Self::PER_DECADE;

    pub fn record_us(&mut self, us: f64) {
        if !us.is_finite() {
            return;
        }
        let k = ((us.max(Self::LO_US) / Self::LO_US).log10() * Self::PER_DECADE as f64).floor();
        let k = (k.max(0.0) as usize).min(Self::BINS - 1);
        self.counts[k] += 1;
        self.total += 1;
        self.max_us = self.max_us.max(us);
    }

    /// Records `n` samples of the same value (a bucket of another tool's histogram).
    pub fn record_us_n(&mut self, us: f64, n: u64) {
        if n == 0 || !us.is_finite() {
            return;
        }
        self.record_us(us);
        let bin = ((us.max(Self::LO_US) / Self::LO_US).log10() * Self::PER_DECADE as f64).floor();
        let bin = (bin.max(0.0) as usize).min(Self::BINS - 1);
        self.counts[bin] += n - 1;
        self.total += n - 1;
    }

    /// cyclictest's `-h` histogram (lines "USEC COUNT", 1 us buckets; overflows beyond the
    /// last bucket counted at its "# Max Latencies" value), or None when the text has none.
    pub fn from_cyclictest(text: &str) -> Option<Self> {
        let mut h = Self::default();
        let mut max_us = None;
        let mut overflows = 0u64;
        for line in text.lines() {
            if let Some(v) = line.strip_prefix("# Max Latencies:") {
                max_us = v
                    .split_whitespace()
                    .next()
                    .and_then(|x| x.parse::<f64>().ok());
            } else if let Some(v) = line.strip_prefix("# Histogram Overflows:") {
                overflows = v
                    .split_whitespace()
                    .next()
                    .and_then(|x| x.parse().ok())
                    .unwrap_or(0);
            } else if !line.starts_with('#') {
                let mut f = line.split_whitespace();
                if let (Some(us), Some(n)) = (f.next(), f.next()) {
                    if let (Ok(us), Ok(n)) = (us.parse::<f64>(), n.parse::<u64>()) {
                        // The bucket's middle: cyclictest's bucket k holds k..k+1 us.
                        h.record_us_n(us + 0.5, n);
                    }
                }
            }
        }
        if let Some(m) = max_us {
            h.record_us_n(m, overflows);
            h.max_us = h.max_us.max(m);
        }
        (h.total > 0).then_some(h)
    }

    /// The bin's edges, us.
    pub fn edges_us(k: usize) -> (f64, f64) {
        let e = |i: usize| Self::LO_US * 10f64.powf(i as f64 / Self::PER_DECADE as f64);
        (e(k), e(k + 1))
    }

    /// The non-empty bins' range, us (for the chart's axis).
    pub fn range_us(&self) -> Option<(f64, f64)> {
        let first = self.counts.iter().position(|&c| c > 0)?;
        let last = self.counts.iter().rposition(|&c| c > 0)?;
        Some((Self::edges_us(first).0, Self::edges_us(last).1))
    }

    /// The value below which `q` of the samples lie, at the bins' resolution (upper edge).
    pub fn quantile_us(&self, q: f64) -> f64 {
        let target = (q * self.total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (k, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= target {
                return Self::edges_us(k).1;
            }
        }
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_is_bounded_and_keeps_every_extreme() {
        let mut e = Envelope::default();
        let n = 1_000_003;
        for i in 0..n {
            let v = if i == 777_777 { 42.0 } else { (i % 10) as f64 };
            e.push(i as f64, v);
        }
        let p = e.finish();
        assert!(p.len() <= ENVELOPE_POINTS + 1, "{}", p.len());
        assert!(p.len() > ENVELOPE_POINTS / 4);
        assert_eq!(p.iter().map(|x| x.2).fold(0.0, f64::max), 42.0);
        assert_eq!(p.iter().map(|x| x.1).fold(f64::INFINITY, f64::min), 0.0);
        assert!(p.windows(2).all(|w| w[0].0 < w[1].0), "time increases");
    }

    #[test]
    fn state_runs_are_run_length_coded_and_stay_bounded() {
        let mut s = StateRuns::default();
        for i in 0..100 {
            let state = if (40..60).contains(&i) {
                SAFE_STOP
            } else {
                ACTIVE
            };
            s.push(i as f64 * 0.001, state);
        }
        let r = s.runs();
        assert_eq!(r.len(), 3, "{r:?}");
        assert_eq!((r[1].state, r[1].t0, r[1].t1), (SAFE_STOP, 0.040, 0.060));
        assert_eq!(spans_of(r, SAFE_STOP), vec![(0.040, 0.060)]);
        assert!((s.seconds_in(SAFE_STOP) - 0.020).abs() < 1e-12);
        assert!((s.seconds_in(ACTIVE) - 0.079).abs() < 1e-12);

        // A state flickering every cycle for an hour at 1 kHz.
        let mut f = StateRuns::default();
        let n = 3_600_000u64;
        for i in 0..n {
            let state = if i % 2 == 0 { ACTIVE } else { SAFE_STOP };
            f.push(i as f64 * 1e-3, if i > n - 1000 { ACTIVE } else { state });
        }
        assert!(f.runs().len() <= StateRuns::MAX_RUNS, "{}", f.runs().len());
        assert!(f
            .runs()
            .windows(2)
            .all(|w| w[0].t1 <= w[1].t0 + 1e-12 && w[0].state != w[1].state));
        // The flicker shows as SafeStop, never hidden as Active.
        assert!(f
            .runs()
            .iter()
            .any(|r| r.state == SAFE_STOP && r.t1 - r.t0 > 100.0));
        let px = f.merged(3600.0 / 1000.0);
        assert!(px.len() <= 2 * 1000 + 1, "{}", px.len());
        assert_eq!(px.first().map(|r| r.t0), Some(0.0));
        assert!((px.last().unwrap().t1 - (n - 1) as f64 * 1e-3).abs() < 1e-9);
        assert!(
            (f.seconds_in(SAFE_STOP) - 1799.5).abs() < 1.0,
            "{}",
            f.seconds_in(SAFE_STOP)
        );
    }

    #[test]
    fn the_log_histogram_counts_every_sample_and_finds_quantiles() {
        let mut h = LogHistogram::default();
        for _ in 0..99 {
            h.record_us(20.0);
        }
        h.record_us(5e9); // beyond 100 s: counted in the last bin
        h.record_us(0.0); // below 0.1 us: the first bin
        assert_eq!(h.total, 101);
        assert_eq!(h.counts.iter().sum::<u64>(), 101);
        assert_eq!(h.counts[0], 1);
        assert_eq!(h.counts[LogHistogram::BINS - 1], 1);
        let p50 = h.quantile_us(0.5);
        assert!((20.0..20.0 * 1.13).contains(&p50), "{p50}");
        assert_eq!(h.max_us, 5e9);
    }

    #[test]
    fn a_cyclictest_histogram_is_read_with_its_overflows() {
        let text = "# Histogram\n000019 000010\n000020 000005\n000021 000000\n# Total: 000000016\n\
# Min Latencies: 00019\n# Max Latencies: 04800\n# Histogram Overflows: 00001\n";
        let h = LogHistogram::from_cyclictest(text).unwrap();
        assert_eq!(h.total, 16);
        assert_eq!(h.max_us, 4800.0);
        assert!(
            (19.0..21.0).contains(&h.quantile_us(0.5)),
            "{}",
            h.quantile_us(0.5)
        );
        assert!(h.quantile_us(1.0) > 4000.0);
        assert!(LogHistogram::from_cyclictest("# Histogram\n").is_none());
    }

    #[test]
    fn rows_are_read_by_name_and_a_truncated_last_line_is_counted() {
        let dir = std::env::temp_dir().join(format!("rtcd-report-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("t.csv");
        std::fs::write(&f, "a,b,c\n1,2,3\n4,,6\n7,8").unwrap();
        let mut rows = Vec::new();
        let (cols, counts) = for_each_row(&f, |r| rows.push(r.to_vec())).unwrap();
        assert_eq!(cols.get("c"), Some(2));
        assert!(cols
            .need("zz", &f)
            .unwrap_err()
            .to_string()
            .contains("'zz'"));
        assert_eq!(counts.rows, 2);
        assert!(counts.truncated_last_line);
        assert!(rows[1][1].is_nan());
        std::fs::write(&f, "a,b\n1\n2,3\n").unwrap();
        let err = for_each_row(&f, |_| {}).unwrap_err().to_string();
        assert!(err.contains("line 2"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_rotated_trace_reads_on_through_its_parts() {
        assert_eq!(trace_part("trace-conveyor.csv"), Some(("conveyor", 0)));
        assert_eq!(trace_part("trace-conveyor.3.csv"), Some(("conveyor", 3)));
        assert_eq!(trace_part("trace-.csv"), None);
        assert_eq!(trace_part("summary.json"), None);
        let dir = std::env::temp_dir().join(format!("rtcd-report-parts-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let part = |n: u32, rows: &str| {
            let name = if n == 0 {
                "trace-x.csv".to_string()
            } else {
                format!("trace-x.{n}.csv")
            };
            std::fs::write(dir.join(name), format!("a,b\n{rows}")).unwrap();
        };
        // The oldest part was removed; reading starts at part 1 and goes on to 3.
        part(1, "1,2\n3,4\n");
        part(2, "5,6\n");
        part(3, "7,8\n9");
        let mut firsts = Vec::new();
        let (cols, counts) =
            for_each_row(&dir.join("trace-x.1.csv"), |r| firsts.push(r[0])).unwrap();
        assert_eq!(cols.names(), ["a", "b"]);
        assert_eq!(firsts, [1.0, 3.0, 5.0, 7.0]);
        assert!(counts.truncated_last_line);
        // A part with another header is refused, naming it.
        std::fs::write(dir.join("trace-x.2.csv"), "a,c\n5,6\n").unwrap();
        let e = for_each_row(&dir.join("trace-x.1.csv"), |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("trace-x.2.csv") && e.contains("header"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
