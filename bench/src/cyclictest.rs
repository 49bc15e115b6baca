//! cyclictest as the baseline: run it beside rtcd in the same run and read its histogram.
//!
//! `cyclictest -h N` prints one line a microsecond bucket ("000012 000345": 345 wake-ups of
//! 12 us) and "# Histogram Overflows: K" for those beyond N us; percentiles are read off that.

use serde::Serialize;

use crate::error::BenchError;
use std::process::{Child, Command, Stdio};

/// Wake-up latency percentiles of a cyclictest run, microseconds.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct CyclictestFigures {
    pub samples: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// Wake-ups beyond the histogram's range (counted, never dropped).
    pub overflows: u64,
    /// Wake-ups later than 100 us (the 10 kHz comparison).
    pub later_than_100us: u64,
}

/// The histogram's range, us.
pub const HIST_US: u64 = 50_000;

/// Whether cyclictest is on PATH.
pub fn installed() -> bool {
    Command::new("cyclictest")
        .arg("--help")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok()
}

/// Starts cyclictest: one SCHED_FIFO thread at `priority`, `interval_us`, for `seconds`, pinned to
/// `cpu`, with mlockall and the histogram; its output goes to `out`.
pub fn spawn(
    interval_us: u64,
    priority: u8,
    cpu: Option<usize>,
    seconds: u64,
    out: std::fs::File,
) -> std::io::Result<Child> {
    let mut c = Command::new("cyclictest");
    c.args(["-m", "-q", "-t1"])
        .arg(format!("-p{priority}"))
        .arg(format!("-i{interval_us}"))
        .arg(format!("-D{seconds}"))
        .arg(format!("-h{HIST_US}"));
    if let Some(cpu) = cpu {
        c.arg(format!("-a{cpu}"));
    }
    c.stdout(out)
        .stderr(Stdio::null())
        .stdin(Stdio::null())
        .spawn()
}

/// Wake-up latencies kept the way cyclictest keeps them with `-h`: whole microseconds,
/// truncated, one bucket each below [`HIST_US`], the rest counted as overflows. Ours are kept so
/// too, so that both read alike (a 4.3 us wake-up is cyclictest's 4).
#[derive(Debug, Clone, PartialEq)]
pub struct UsHistogram {
    buckets: Vec<u64>,
    overflows: u64,
    max_us: u64,
}

impl Default for UsHistogram {
    fn default() -> Self {
        Self {
            buckets: vec![0; HIST_US as usize],
            overflows: 0,
            max_us: 0,
        }
    }
}

impl UsHistogram {
    /// Counts one wake-up `ns` late. Never allocates.
    pub fn record_ns(&mut self, ns: u64) {
        let us = ns / 1000;
        match self.buckets.get_mut(us as usize) {
            Some(n) => *n += 1,
            None => self.overflows += 1,
        }
        self.max_us = self.max_us.max(us);
    }

    /// Wake-ups a bucket, index = whole microseconds late.
    pub fn counts(&self) -> &[u64] {
        &self.buckets
    }

    /// Wake-ups later than `us` microseconds (those beyond the range included).
    pub fn later_than_us(&self, us: u64) -> u64 {
        self.buckets.iter().skip(us as usize + 1).sum::<u64>() + self.overflows
    }

    /// Wake-ups later than the histogram's range.
    pub fn overflows(&self) -> u64 {
        self.overflows
    }

    /// Adds another histogram's counts to this one.
    pub fn add(&mut self, other: &UsHistogram) {
        for (a, b) in self.buckets.iter_mut().zip(&other.buckets) {
            *a += b;
        }
        self.overflows += other.overflows;
        self.max_us = self.max_us.max(other.max_us);
    }

    /// The percentiles, read as cyclictest's are: the bucket in which the quantile falls.
    pub fn figures(&self) -> Result<CyclictestFigures, BenchError> {
        let in_range: u64 = self.buckets.iter().sum();
        let total = in_range + self.overflows;
        if total == 0 {
            return Err(BenchError::NoHistogram);
        }
        let quantile = |q: f64| -> f64 {
            let want = (q * total as f64).ceil() as u64;
            let mut acc = 0;
            for (us, n) in self.buckets.iter().enumerate() {
                acc += n;
                if acc >= want {
                    return us as f64;
                }
            }
            // In the overflow: beyond the range.
            HIST_US as f64
        };
        Ok(CyclictestFigures {
            samples: total,
            p50_us: quantile(0.5),
            p99_us: quantile(0.99),
            p999_us: quantile(0.999),
            max_us: self.max_us as f64,
            overflows: self.overflows,
            later_than_100us: self.later_than_us(100),
        })
    }
}

/// Reads cyclictest's `-h` output into its histogram.
pub fn parse_us_histogram(text: &str) -> Result<UsHistogram, BenchError> {
    let mut h = UsHistogram::default();
    let mut max_line = None;
    let mut lines = 0;
    for line in text.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            h.overflows = rest
                .split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
        } else if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max_line = rest
                .split_whitespace()
                .next()
                .and_then(|v| v.parse::<u64>().ok());
        } else if !line.starts_with('#') {
            let mut it = line.split_whitespace();
            if let (Some(a), Some(b), None) = (it.next(), it.next(), it.next()) {
                if let (Ok(us), Ok(n)) = (a.parse::<usize>(), b.parse::<u64>()) {
                    lines += 1;
                    match h.buckets.get_mut(us) {
                        Some(slot) => *slot += n,
                        None => h.overflows += n,
                    }
                    if n > 0 {
                        h.max_us = h.max_us.max(us as u64);
                    }
                }
            }
        }
    }
    if lines == 0 && h.overflows == 0 {
        return Err(BenchError::NoHistogram);
    }
    if let Some(m) = max_line {
        h.max_us = m;
    }
    Ok(h)
}

/// Reads cyclictest's `-h` output.
pub fn parse_histogram(text: &str) -> Result<CyclictestFigures, BenchError> {
    parse_us_histogram(text)?.figures()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_from_the_histogram_with_overflows_counted() {
        let mut text = String::from("# /dev/cpu_dma_latency set to 0us\n");
        // 90 wake-ups at 40 us, 9 at 200 us, 1 overflow.
        text.push_str("000040 000090\n000200 000009\n");
        text.push_str("# Total: 000000099\n# Min Latencies: 00040\n# Max Latencies: 60000\n");
        text.push_str("# Histogram Overflows: 00001\n");
        let f = parse_histogram(&text).unwrap();
        assert_eq!(f.samples, 100);
        assert_eq!(f.p50_us, 40.0);
        assert_eq!(f.p99_us, 200.0);
        assert_eq!(f.p999_us, HIST_US as f64);
        assert_eq!(f.max_us, 60000.0);
        assert_eq!(f.later_than_100us, 10);
    }

    #[test]
    fn no_histogram_is_an_error() {
        assert!(parse_histogram("T: 0 ( 12) P:80 I:1000 C: 10 Min: 4\n").is_err());
    }

    #[test]
    fn ours_read_as_cyclictest_reads_its_own() {
        let mut ours = UsHistogram::default();
        // 4.3 us is cyclictest's 4; 100.9 us is not later than 100 us, 101.0 is.
        for ns in [4_300, 4_999, 5_000, 100_900, 101_000, 60_000_000] {
            ours.record_ns(ns);
        }
        let text = "000004 000002\n000005 000001\n000100 000001\n000101 000001\n# Max Latencies: 60000\n# Histogram Overflows: 00001\n";
        let theirs = parse_us_histogram(text).unwrap();
        assert_eq!(ours, theirs);
        let f = ours.figures().unwrap();
        assert_eq!((f.samples, f.p50_us, f.later_than_100us), (6, 5.0, 2));
        assert_eq!((ours.later_than_us(4), ours.later_than_us(100_000)), (4, 1));
        let mut both = ours.clone();
        both.add(&theirs);
        assert_eq!(both.figures().unwrap().samples, 12);
        assert_eq!(both.figures().unwrap().p50_us, 5.0);
    }
}
