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

/// Reads cyclictest's `-h` output.
pub fn parse_histogram(text: &str) -> Result<CyclictestFigures, BenchError> {
    let mut buckets: Vec<(u64, u64)> = Vec::new();
    let mut overflows = 0;
    let mut max_line = None;
    for line in text.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            overflows = rest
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
                if let (Ok(us), Ok(n)) = (a.parse::<u64>(), b.parse::<u64>()) {
                    buckets.push((us, n));
                }
            }
        }
    }
    let in_range: u64 = buckets.iter().map(|b| b.1).sum();
    let total = in_range + overflows;
    if total == 0 {
        return Err(BenchError::NoHistogram);
    }
    let quantile = |q: f64| -> f64 {
        let want = (q * total as f64).ceil() as u64;
        let mut acc = 0;
        for (us, n) in &buckets {
            acc += n;
            if acc >= want {
                return *us as f64;
            }
        }
        // In the overflow: beyond the range.
        HIST_US as f64
    };
    let max_bucket = buckets
        .iter()
        .filter(|b| b.1 > 0)
        .map(|b| b.0)
        .max()
        .unwrap_or(0);
    Ok(CyclictestFigures {
        samples: total,
        p50_us: quantile(0.5),
        p99_us: quantile(0.99),
        p999_us: quantile(0.999),
        max_us: max_line.unwrap_or(max_bucket) as f64,
        overflows,
        later_than_100us: buckets
            .iter()
            .filter(|b| b.0 > 100)
            .map(|b| b.1)
            .sum::<u64>()
            + overflows,
    })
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
}
