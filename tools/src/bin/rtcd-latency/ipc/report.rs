//! The figures of one run, their ratios, the targets and the table: pure, no I/O.

use std::fmt::Write;

use rtcd::telemetry::summary::Percentiles;
use serde::Serialize;

/// One (transport, size, mode) measurement.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RunResult {
    pub transport: &'static str,
    pub bytes: usize,
    pub kind: &'static str,
    pub mode: &'static str,
    /// Peer's stamp just before its send of the echo -> the measuring side has it.
    pub one_way: Percentiles,
    /// The measuring side's stamp of the ping -> it has the echo.
    pub rtt: Percentiles,
    /// Pings sent, warm-up included.
    pub sent: u64,
    pub warmup: u64,
    /// Pings missing from the sequence numbers the peer received.
    pub lost_pings: u64,
    /// Echoes missing from the sequence numbers the measuring side received.
    pub lost_echoes: u64,
    pub lost: u64,
    /// Pings the peer never saw (sent minus its count), beyond the gaps.
    pub unanswered: u64,
    /// Pings whose echo did not come within the timeout.
    pub timeouts: u64,
    /// Echoes that came after their timeout (answers to an earlier ping).
    pub stale: u64,
    pub peer_rt_failures: Vec<String>,
}

/// Lost samples, from the sequence numbers on both sides.
pub fn lost(ping_gaps: u64, echo_gaps: u64) -> u64 {
    ping_gaps + echo_gaps
}

/// How an echo relates to the ping waited for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EchoMatch {
    /// Answers it.
    Current,
    /// Answers an earlier ping that timed out.
    Stale,
    /// Claims to answer a ping not yet sent: a protocol error.
    Future,
}

pub fn match_echo(ping_seq: u64, echo_of: u64) -> EchoMatch {
    match echo_of.cmp(&ping_seq) {
        std::cmp::Ordering::Equal => EchoMatch::Current,
        std::cmp::Ordering::Less => EchoMatch::Stale,
        std::cmp::Ordering::Greater => EchoMatch::Future,
    }
}

/// a / b, None when either is missing (no samples) or b is zero.
pub fn ratio(a: f64, b: f64) -> Option<f64> {
    (a > 0.0 && b > 0.0).then(|| a / b)
}

/// The ratios of one (size, mode) group.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct GroupRatios {
    pub bytes: usize,
    pub mode: &'static str,
    /// One-way, rtcd over bare iceoryx2 (target: [`RTCD_OVER_BARE_TARGET`]).
    pub rtcd_over_bare_p50: Option<f64>,
    pub rtcd_over_bare_p99: Option<f64>,
    /// One-way, the socket over rtcd (target >= 5 at 64 B).
    pub uds_over_rtcd_p50: Option<f64>,
    pub uds_over_rtcd_p99: Option<f64>,
    pub rtt_rtcd_over_bare_p50: Option<f64>,
}

fn find<'a>(runs: &'a [RunResult], t: &str, bytes: usize, mode: &str) -> Option<&'a RunResult> {
    runs.iter()
        .find(|r| r.transport == t && r.bytes == bytes && r.mode == mode)
}

pub fn group_ratios(runs: &[RunResult], bytes: usize, mode: &'static str) -> GroupRatios {
    let rtcd = find(runs, "rtcd", bytes, mode);
    let bare = find(runs, "bare", bytes, mode);
    let uds = find(runs, "uds", bytes, mode);
    let r = |a: Option<&RunResult>, b: Option<&RunResult>, f: fn(&RunResult) -> f64| {
        a.zip(b).and_then(|(a, b)| ratio(f(a), f(b)))
    };
    GroupRatios {
        bytes,
        mode,
        rtcd_over_bare_p50: r(rtcd, bare, |x| x.one_way.p50_us),
        rtcd_over_bare_p99: r(rtcd, bare, |x| x.one_way.p99_us),
        uds_over_rtcd_p50: r(uds, rtcd, |x| x.one_way.p50_us),
        uds_over_rtcd_p99: r(uds, rtcd, |x| x.one_way.p99_us),
        rtt_rtcd_over_bare_p50: r(rtcd, bare, |x| x.rtt.p50_us),
    }
}

/// One-way p50 at the largest size over the smallest, per transport and mode: 1.0 is flat.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Flatness {
    pub transport: &'static str,
    pub mode: &'static str,
    pub small_bytes: usize,
    pub large_bytes: usize,
    pub p50_large_over_small: Option<f64>,
}

/// Flatness from the smallest measured size to `large` (the sonar frame when measured,
/// otherwise the largest) for each transport and mode that has both.
pub fn flatness(runs: &[RunResult], large_pref: usize) -> Vec<Flatness> {
    let mut out = Vec::new();
    let mut keys: Vec<(&'static str, &'static str)> =
        runs.iter().map(|r| (r.transport, r.mode)).collect();
    keys.dedup();
    keys.sort();
    keys.dedup();
    for (t, m) in keys {
        let mine: Vec<&RunResult> = runs
            .iter()
            .filter(|r| r.transport == t && r.mode == m)
            .collect();
        let Some(small) = mine.iter().min_by_key(|r| r.bytes) else {
            continue;
        };
        let large = mine
            .iter()
            .find(|r| r.bytes == large_pref)
            .or_else(|| mine.iter().max_by_key(|r| r.bytes));
        let Some(large) = large else { continue };
        if large.bytes == small.bytes {
            continue;
        }
        out.push(Flatness {
            transport: t,
            mode: m,
            small_bytes: small.bytes,
            large_bytes: large.bytes,
            p50_large_over_small: ratio(large.one_way.p50_us, small.one_way.p50_us),
        });
    }
    out
}

fn x(r: Option<f64>) -> String {
    r.map_or("-".into(), |v| format!("x{v:.2}"))
}

/// The table of one (size, mode) group, figures in us.
pub fn table(runs: &[&RunResult], ratios: &GroupRatios) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} | {:>8} {:>8} | {:>5}",
        "us", "1way p50", "p90", "p99", "p99.9", "p99.99", "max", "RTT p50", "p99", "lost"
    );
    for r in runs {
        let p = &r.one_way;
        let _ = writeln!(
            s,
            "{:<9} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.1} | {:>8.2} {:>8.2} | {:>5}",
            r.transport,
            p.p50_us,
            p.p90_us,
            p.p99_us,
            p.p999_us,
            p.p9999_us,
            p.max_us,
            r.rtt.p50_us,
            r.rtt.p99_us,
            r.lost + r.unanswered
        );
    }
    let _ = writeln!(
        s,
        "one-way rtcd/bare p50 {} p99 {}   uds/rtcd p50 {} p99 {}   RTT rtcd/bare p50 {}",
        x(ratios.rtcd_over_bare_p50),
        x(ratios.rtcd_over_bare_p99),
        x(ratios.uds_over_rtcd_p50),
        x(ratios.uds_over_rtcd_p99),
        x(ratios.rtt_rtcd_over_bare_p50),
    );
    s
}

/// rtcd's typed ports' one-way latency over bare iceoryx2's, at p50 and p99, at most.
pub const RTCD_OVER_BARE_TARGET: f64 = 1.1;

/// The targets against the ratios, one line each.
pub fn targets(ratios: &[GroupRatios], flat: &[Flatness]) -> Vec<String> {
    let verdict = |ok: bool| if ok { "met" } else { "NOT met" };
    let mut out = Vec::new();
    for g in ratios {
        if let (Some(p50), Some(p99)) = (g.rtcd_over_bare_p50, g.rtcd_over_bare_p99) {
            out.push(format!(
                "rtcd one-way within {RTCD_OVER_BARE_TARGET}x bare, {} B {}: p50 x{p50:.2} p99 x{p99:.2} {}",
                g.bytes,
                g.mode,
                verdict(p50 <= RTCD_OVER_BARE_TARGET && p99 <= RTCD_OVER_BARE_TARGET)
            ));
        }
    }
    for g in ratios.iter().filter(|g| g.bytes == 64) {
        if let Some(r) = g.uds_over_rtcd_p50 {
            out.push(format!(
                "uds at least 5x rtcd one-way, 64 B {}: p50 x{r:.2} {}",
                g.mode,
                verdict(r >= 5.0)
            ));
        }
    }
    for f in flat.iter().filter(|f| f.transport != "uds") {
        if let Some(r) = f.p50_large_over_small {
            out.push(format!(
                "{} one-way flat in size, {} {} B / {} B: p50 x{r:.2}",
                f.transport, f.mode, f.large_bytes, f.small_bytes
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(t: &'static str, bytes: usize, mode: &'static str, p50: f64) -> RunResult {
        RunResult {
            transport: t,
            bytes,
            mode,
            one_way: Percentiles {
                count: 10,
                p50_us: p50,
                p99_us: p50 * 2.0,
                ..Default::default()
            },
            rtt: Percentiles {
                count: 10,
                p50_us: p50 * 3.0,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    #[test]
    fn echoes_are_matched_to_their_ping() {
        assert_eq!(match_echo(5, 5), EchoMatch::Current);
        assert_eq!(match_echo(5, 4), EchoMatch::Stale);
        assert_eq!(match_echo(5, 6), EchoMatch::Future);
        assert_eq!(lost(2, 3), 5);
    }

    #[test]
    fn ratios_pair_the_right_runs_and_refuse_empty_ones() {
        let runs = vec![
            run("rtcd", 64, "poll", 1.1),
            run("bare", 64, "poll", 1.0),
            run("uds", 64, "poll", 11.0),
            run("rtcd", 64, "event", 30.0),
            run("bare", 64, "event", 0.0),
        ];
        let g = group_ratios(&runs, 64, "poll");
        assert!((g.rtcd_over_bare_p50.unwrap() - 1.1).abs() < 1e-12);
        assert!((g.rtcd_over_bare_p99.unwrap() - 1.1).abs() < 1e-12);
        assert!((g.uds_over_rtcd_p50.unwrap() - 10.0).abs() < 1e-12);
        assert!((g.rtt_rtcd_over_bare_p50.unwrap() - 1.1).abs() < 1e-12);
        let e = group_ratios(&runs, 64, "event");
        assert_eq!(e.rtcd_over_bare_p50, None);
        assert_eq!(e.uds_over_rtcd_p50, None);
        let t = targets(&[g], &[]);
        assert!(t[0].contains("x1.10 met"), "{t:?}");
        assert!(t[1].contains("x10.00 met"), "{t:?}");
    }

    #[test]
    fn flatness_prefers_the_frame_size_and_skips_single_sizes() {
        let runs = vec![
            run("rtcd", 64, "poll", 1.0),
            run("rtcd", 467240, "poll", 1.5),
            run("rtcd", 1048576, "poll", 3.0),
            run("bare", 64, "poll", 1.0),
        ];
        let f = flatness(&runs, 467240);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].large_bytes, 467240);
        assert!((f[0].p50_large_over_small.unwrap() - 1.5).abs() < 1e-12);
        let f = flatness(&runs, 999);
        assert_eq!(f[0].large_bytes, 1048576);
    }

    #[test]
    fn the_table_has_a_row_per_transport_and_the_ratio_line() {
        let runs = [run("rtcd", 64, "poll", 1.0), run("bare", 64, "poll", 1.0)];
        let refs: Vec<&RunResult> = runs.iter().collect();
        let g = group_ratios(&runs, 64, "poll");
        let t = table(&refs, &g);
        assert_eq!(t.lines().count(), 4, "{t}");
        assert!(t.contains("rtcd/bare p50 x1.00"), "{t}");
        assert!(t.contains("uds/rtcd p50 -"), "{t}");
    }
}
