//! Reading the daemon's CSV traces by column name, in one streaming pass, into what the charts
//! need: min/max envelopes of the time series (bounded in size however long the run) and log
//! histograms of the latencies (every sample counted, none clipped).

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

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
    pub fn need(&self, name: &str, file: &Path) -> Result<usize, String> {
        self.get(name).ok_or_else(|| {
            format!(
                "{}: no column '{name}' (is this an rtcd trace?)",
                file.display()
            )
        })
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }
}

/// The header of a CSV file.
pub fn header(file: &Path) -> Result<Columns, String> {
    let f = File::open(file).map_err(|e| format!("{}: {e}", file.display()))?;
    match BufReader::new(f).lines().next() {
        Some(Ok(h)) => Ok(Columns::parse(&h)),
        Some(Err(e)) => Err(format!("{}: {e}", file.display())),
        None => Err(format!("{}: empty file, no header", file.display())),
    }
}

/// Calls `row` with the parsed fields of every data row (empty or unparsable fields are NaN).
/// Returns the header. A row with the wrong number of fields is an error naming its line: a
/// truncated last line (a run killed mid-write) is skipped and counted instead.
pub fn for_each_row(
    file: &Path,
    mut row: impl FnMut(&[f64]),
) -> Result<(Columns, RowCounts), String> {
    let f = File::open(file).map_err(|e| format!("{}: {e}", file.display()))?;
    let mut lines = BufReader::with_capacity(1 << 20, f).lines();
    let header = match lines.next() {
        Some(Ok(h)) => h,
        Some(Err(e)) => return Err(format!("{}: {e}", file.display())),
        None => return Err(format!("{}: empty file, no header", file.display())),
    };
    let cols = Columns::parse(&header);
    let n = cols.names().len();
    let mut fields = Vec::with_capacity(n);
    let mut counts = RowCounts::default();
    let mut pending_bad: Option<usize> = None;
    for (i, line) in lines.enumerate() {
        let line = line.map_err(|e| format!("{}: line {}: {e}", file.display(), i + 2))?;
        if let Some(bad) = pending_bad.take() {
            return Err(format!(
                "{}: line {bad}: wrong number of fields (expected {n})",
                file.display()
            ));
        }
        fields.clear();
        fields.extend(
            line.split(',')
                .map(|s| s.trim().parse::<f64>().unwrap_or(f64::NAN)),
        );
        if fields.len() != n {
            // Only acceptable as the last line.
            pending_bad = Some(i + 2);
            continue;
        }
        counts.rows += 1;
        row(&fields);
    }
    if pending_bad.is_some() {
        counts.truncated_last_line = true;
    }
    Ok((cols, counts))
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
        assert!(cols.need("zz", &f).unwrap_err().contains("'zz'"));
        assert_eq!(counts.rows, 2);
        assert!(counts.truncated_last_line);
        assert!(rows[1][1].is_nan());
        std::fs::write(&f, "a,b\n1\n2,3\n").unwrap();
        let err = for_each_row(&f, |_| {}).unwrap_err();
        assert!(err.contains("line 2"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
