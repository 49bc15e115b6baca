//! `rtcd-latency ipc`: one-way and round-trip latency between two processes over rtcd's own
//! iceoryx2 types and services, over bare iceoryx2 with the same types and QoS, and over a Unix
//! domain socket carrying the same bytes, in the same run, busy-polling and woken by events.
//!
//! Method: the measuring process (this one, pinned to the first CPU) sends a ping, the peer
//! (this executable again, `ipc-peer`, pinned to the second CPU) answers each ping with an echo
//! of the same type that names the ping's sequence number. Round trip: the ping's stamp to the
//! moment the echo is in. One-way: the echo's stamp, taken by the peer just before its send, to
//! that same moment (CLOCK_MONOTONIC is one clock for the whole machine). Every sample is
//! recorded (hdrhistogram, values saturated at 100 s, never dropped) after a stated warm-up;
//! lost samples are counted from the sequence numbers on both sides.

mod link;
pub(crate) mod payload;
pub mod peer;
mod report;

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use rtcd::rt::setup::RtReport;
use rtcd::rt::setup::{lock_memory, pin_to_cpu, prefault_stack, setup_current_thread, Outcome};
use rtcd::rt::ticker::{RealTicker, Ticker};
use rtcd::telemetry::summary::LatencyHistogram;
use rtcd_hal::wire::SonarFrame;

use link::{socket_pair, BareLink, Link, Mode, RtcdLink, Transport, UdsLink};
use payload::{size_info, with_payload, Payload, SizeInfo, PROBE_MIN_BYTES};
use peer::Peer;
use report::{match_echo, EchoMatch, RunResult};

use crate::error::LatencyError;

/// The sizes measured unless --sizes says otherwise: 64 B, the actuator command, 1 KiB,
/// 64 KiB, the sonar frame, 1 MiB.
pub const DEFAULT_SIZES: &str = "64,128,1024,65536,467240,1048576";

/// How long the measuring side waits for one echo before it counts a timeout.
const ECHO_TIMEOUT: Duration = Duration::from_secs(1);
/// Timeouts in a row after which the run is abandoned.
const MAX_TIMEOUTS_IN_A_ROW: u32 = 3;
/// How long a peer may take to open its ports and say so.
const PEER_START_TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Args, Debug)]
pub struct IpcArgs {
    /// Payload sizes in bytes, comma-separated, from the compiled-in list (64, 128 =
    /// ActuatorCommand, 256, 1024, 4096, 16384, 65536, 262144, 467240 = SonarFrame, 524288,
    /// 1048576).
    #[arg(long, default_value = DEFAULT_SIZES)]
    sizes: String,
    /// Round trips recorded per transport, size and mode.
    #[arg(long, default_value_t = 5000)]
    samples: u64,
    /// Round trips before those that are not recorded (counted for losses all the same), in
    /// each round.
    #[arg(long, default_value_t = 100)]
    warmup: u64,
    /// Split each row's round trips into this many rounds, the transports taking turns (their
    /// order rotated each round), and pool each transport's rounds: a load that changes during
    /// the run then weighs on every transport alike.
    #[arg(long, default_value_t = 1)]
    rounds: u64,
    /// Pings per second; 0 sends the next ping as soon as the echo is in.
    #[arg(long, default_value_t = 10000.0)]
    rate_hz: f64,
    /// poll, event or both.
    #[arg(long, default_value = "both")]
    mode: String,
    /// The measuring process's CPU and the echo process's, e.g. 0,1 (default 0,1).
    #[arg(long)]
    cpus: Option<String>,
    /// rtcd, bare, uds, comma-separated, or all.
    #[arg(long, default_value = "all")]
    transport: String,
    /// SCHED_FIFO priority of both processes; 0 leaves them SCHED_OTHER.
    #[arg(long, default_value_t = 80)]
    priority: u8,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

/// The validated arguments.
#[derive(Debug, Clone, PartialEq)]
struct Plan {
    sizes: Vec<SizeInfo>,
    modes: Vec<Mode>,
    transports: Vec<Transport>,
    cpus: Option<(usize, usize)>,
    samples: u64,
    warmup: u64,
    rounds: u64,
    /// 0: back to back.
    period_ns: u64,
    rate_hz: f64,
    priority: u8,
}

/// Parses a comma-separated size list against the compiled-in sizes.
fn parse_sizes(s: &str) -> Result<Vec<SizeInfo>, LatencyError> {
    let mut out: Vec<SizeInfo> = Vec::new();
    for item in s.split(',').map(str::trim) {
        let bytes: usize = item.parse().map_err(|_| LatencyError::SizeNotANumber {
            item: item.to_string(),
        })?;
        if bytes < PROBE_MIN_BYTES {
            return Err(LatencyError::SizeTooSmall { bytes });
        }
        let info = size_info(bytes).ok_or(LatencyError::SizeNotCompiledIn { bytes })?;
        if !out.contains(&info) {
            out.push(info);
        }
    }
    Ok(out)
}

/// Parses a comma-separated list of names, or `all_word` for all of them.
pub(crate) fn parse_names<T: Copy + PartialEq>(
    s: &str,
    flag: &'static str,
    all_word: &str,
    all: &[T],
    parse: fn(&str) -> Option<T>,
    names: &'static str,
) -> Result<Vec<T>, LatencyError> {
    if s.trim() == all_word {
        return Ok(all.to_vec());
    }
    let mut out = Vec::new();
    for item in s.split(',').map(str::trim) {
        let v = parse(item).ok_or_else(|| LatencyError::UnknownName {
            flag,
            item: item.to_string(),
            names,
        })?;
        if !out.contains(&v) {
            out.push(v);
        }
    }
    Ok(out)
}

fn parse_cpus(s: &str, ncpu: usize) -> Result<(usize, usize), LatencyError> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [a, b] = parts.as_slice() else {
        return Err(LatencyError::CpusNotTwo {
            given: s.to_string(),
        });
    };
    let cpu = |x: &str| -> Result<usize, LatencyError> {
        let c: usize = x.parse().map_err(|_| LatencyError::CpuNotANumber {
            item: x.to_string(),
        })?;
        if c >= ncpu {
            return Err(LatencyError::CpuOutOfRange { cpu: c, ncpu });
        }
        Ok(c)
    };
    Ok((cpu(a)?, cpu(b)?))
}

fn plan(a: &IpcArgs, ncpu: usize) -> Result<Plan, LatencyError> {
    let sizes = parse_sizes(&a.sizes)?;
    let modes = parse_names(
        &a.mode,
        "--mode",
        "both",
        &[Mode::Poll, Mode::Event],
        Mode::parse,
        "poll, event, both",
    )?;
    let transports = parse_names(
        &a.transport,
        "--transport",
        "all",
        &Transport::ALL,
        Transport::parse,
        "rtcd, bare, uds, all",
    )?;
    let cpus = match &a.cpus {
        Some(s) => Some(parse_cpus(s, ncpu)?),
        None if ncpu >= 2 => Some((0, 1)),
        None => None,
    };
    let shared = match cpus {
        Some((x, y)) => x == y,
        None => true,
    };
    if shared && modes.contains(&Mode::Poll) {
        return Err(LatencyError::PollNeedsTwoCpus);
    }
    if a.samples == 0 {
        return Err(LatencyError::NoSamples);
    }
    if a.rounds == 0 || a.rounds > a.samples {
        return Err(LatencyError::Rounds {
            rounds: a.rounds,
            samples: a.samples,
        });
    }
    if !(a.rate_hz >= 0.0 && a.rate_hz.is_finite()) {
        return Err(LatencyError::Rate { rate_hz: a.rate_hz });
    }
    if a.priority > 99 {
        return Err(LatencyError::Priority {
            priority: a.priority,
        });
    }
    Ok(Plan {
        sizes,
        modes,
        transports,
        cpus,
        samples: a.samples,
        warmup: a.warmup,
        rounds: a.rounds,
        period_ns: if a.rate_hz > 0.0 {
            (1e9 / a.rate_hz).round().max(1.0) as u64
        } else {
            0
        },
        rate_hz: a.rate_hz,
        priority: a.priority,
    })
}

/// SCHED_FIFO at `priority` (none for 0) and the CPU, for the calling thread.
pub(crate) fn setup_thread(priority: u8, cpu: Option<usize>, rt: &mut RtReport) {
    if priority > 0 {
        setup_current_thread(priority, cpu, 256, rt);
    } else {
        if let Some(c) = cpu {
            rt.outcomes.push(Outcome {
                what: format!("affinity to CPU {c}"),
                failure: pin_to_cpu(c).err(),
            });
        }
        prefault_stack(256 * 1024);
    }
}

pub fn run(a: IpcArgs) -> ExitCode {
    let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
    let plan = match plan(&a, ncpu) {
        Ok(p) => p,
        Err(e) => return fail(&e),
    };
    let p = plan.clone();
    let joined = std::thread::Builder::new()
        .name("ipc-measure".into())
        .spawn(move || measure(&p))
        .map(|h| h.join());
    let (runs, rt) = match joined {
        Ok(Ok(r)) => r,
        _ => return fail(&LatencyError::MeasuringThread),
    };
    let failed: Vec<String> = rt
        .outcomes
        .iter()
        .filter_map(|o| o.failure.as_ref().map(|f| format!("{}: {f}", o.what)))
        .collect();
    let runs = match runs {
        Ok(r) => r,
        Err(e) => return fail(&e),
    };
    let mut ratios = Vec::new();
    for s in &plan.sizes {
        for m in &plan.modes {
            ratios.push(report::group_ratios(&runs, s.bytes, m.as_str()));
        }
    }
    let flat = report::flatness(&runs, core::mem::size_of::<SonarFrame>());
    let targets = report::targets(&ratios, &flat);
    let mut peer_failed: Vec<String> = runs
        .iter()
        .flat_map(|r| r.peer_rt_failures.iter().map(|f| format!("peer: {f}")))
        .collect();
    peer_failed.sort();
    peer_failed.dedup();
    if a.json {
        let v = serde_json::json!({
            "samples": plan.samples,
            "warmup": plan.warmup,
            "rounds": plan.rounds,
            "rate_hz": plan.rate_hz,
            "cpus": plan.cpus.map(|(x, y)| [x, y]),
            "priority": plan.priority,
            "runs": runs,
            "ratios": ratios,
            "flatness": flat,
            "targets": targets,
            "rt_failures": failed,
            "peer_rt_failures": peer_failed,
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return ExitCode::SUCCESS;
    }
    for f in failed.iter().chain(&peer_failed) {
        eprintln!("rtcd-latency: warning: {f}");
    }
    let cpus = plan
        .cpus
        .map_or("unpinned".to_string(), |(x, y)| format!("CPUs {x} -> {y}"));
    let sched = if plan.priority > 0 {
        format!("SCHED_FIFO {}", plan.priority)
    } else {
        "SCHED_OTHER".into()
    };
    let rate = if plan.period_ns > 0 {
        format!("{} Hz", plan.rate_hz)
    } else {
        "back to back".into()
    };
    let rounds = if plan.rounds > 1 {
        format!(
            " in {} rounds (transports in turn, each after {} warm-up)",
            plan.rounds, plan.warmup
        )
    } else {
        format!(" after {} warm-up", plan.warmup)
    };
    println!(
        "rtcd-latency ipc: {} round trips per row{rounds}, {rate}, {cpus}, {sched}",
        plan.samples
    );
    println!("one-way: peer's stamp before its send -> the echo is in; RTT: ping stamp -> echo in");
    for s in &plan.sizes {
        for m in &plan.modes {
            let group: Vec<&RunResult> = runs
                .iter()
                .filter(|r| r.bytes == s.bytes && r.mode == m.as_str())
                .collect();
            let g = report::group_ratios(&runs, s.bytes, m.as_str());
            let how = match m {
                Mode::Poll => "busy-poll",
                Mode::Event => "event wake-up",
            };
            println!();
            println!("{} B {}, {how}", s.bytes, s.kind);
            print!("{}", report::table(&group, &g));
        }
    }
    println!();
    for t in &targets {
        println!("target: {t}");
    }
    if plan
        .sizes
        .iter()
        .any(|s| s.bytes > payload::IN_PLACE_ABOVE_BYTES)
        && plan.transports.contains(&Transport::Rtcd)
    {
        println!(
            "note: above {} B rtcd sends with send_in_place: the message is written in its shared-memory slot (zeroed on the slot's first use only); every size is read in place (with_oldest)",
            payload::IN_PLACE_ABOVE_BYTES
        );
    }
    ExitCode::SUCCESS
}

/// Prints `e` on one line and gives its exit status.
fn fail(e: &LatencyError) -> ExitCode {
    eprintln!("rtcd-latency: ipc: {e}");
    rtcd::cli::exit_code(e.exit_code())
}

type Measured = (Result<Vec<RunResult>, LatencyError>, RtReport);

fn measure(plan: &Plan) -> Measured {
    let mut rt = RtReport::default();
    lock_memory(&mut rt);
    setup_thread(plan.priority, plan.cpus.map(|c| c.0), &mut rt);
    let mut runs = Vec::new();
    let mut n = 0;
    let nt = plan.transports.len();
    for s in &plan.sizes {
        for &m in &plan.modes {
            let mut tallies: Vec<Tally> = plan.transports.iter().map(|_| Tally::new()).collect();
            for round in 0..plan.rounds {
                let samples = plan.round_samples(round);
                for k in 0..nt {
                    let i = (k + round as usize) % nt;
                    let t = plan.transports[i];
                    n += 1;
                    let tag = format!("latency-{}-{n}", std::process::id());
                    let r = with_payload!(
                        s.bytes,
                        Err(LatencyError::UnsupportedSize { bytes: s.bytes }),
                        run_one(plan, t, m, &tag, samples, &mut tallies[i])
                    );
                    if let Err(e) = r {
                        let e = LatencyError::Run {
                            transport: t.as_str(),
                            bytes: s.bytes,
                            mode: m.as_str(),
                            source: Box::new(e),
                        };
                        return (Err(e), rt);
                    }
                }
            }
            for (&t, tally) in plan.transports.iter().zip(tallies) {
                let r = tally.result(t, *s, m, plan.warmup * plan.rounds);
                eprintln!(
                    "rtcd-latency: ipc {:>7} B {:<5} {:<4}: one-way p50 {:8.2} us  p99 {:8.2} us  RTT p50 {:8.2} us  lost {}",
                    s.bytes,
                    m.as_str(),
                    t.as_str(),
                    r.one_way.p50_us,
                    r.one_way.p99_us,
                    r.rtt.p50_us,
                    r.lost + r.unanswered
                );
                runs.push(r);
            }
        }
    }
    (Ok(runs), rt)
}

impl Plan {
    /// The round trips recorded in round `round`: the samples shared out, the first rounds
    /// taking one more where they do not divide.
    fn round_samples(&self, round: u64) -> u64 {
        self.samples / self.rounds + u64::from(round < self.samples % self.rounds)
    }
}

/// One transport's rounds of one row, pooled.
struct Tally {
    one_way: LatencyHistogram,
    rtt: LatencyHistogram,
    sent: u64,
    lost_pings: u64,
    lost_echoes: u64,
    unanswered: u64,
    timeouts: u64,
    stale: u64,
    peer_rt_failures: Vec<String>,
}

impl Tally {
    fn new() -> Self {
        Self {
            one_way: LatencyHistogram::default(),
            rtt: LatencyHistogram::default(),
            sent: 0,
            lost_pings: 0,
            lost_echoes: 0,
            unanswered: 0,
            timeouts: 0,
            stale: 0,
            peer_rt_failures: Vec::new(),
        }
    }

    fn result(self, t: Transport, s: SizeInfo, m: Mode, warmup: u64) -> RunResult {
        let mut peer_rt_failures = self.peer_rt_failures;
        peer_rt_failures.sort();
        peer_rt_failures.dedup();
        RunResult {
            transport: t.as_str(),
            bytes: s.bytes,
            kind: s.kind,
            mode: m.as_str(),
            one_way: self.one_way.percentiles(),
            rtt: self.rtt.percentiles(),
            sent: self.sent,
            warmup,
            lost_pings: self.lost_pings,
            lost_echoes: self.lost_echoes,
            lost: report::lost(self.lost_pings, self.lost_echoes),
            unanswered: self.unanswered,
            timeouts: self.timeouts,
            stale: self.stale,
            peer_rt_failures,
        }
    }
}

fn run_one<T: Payload>(
    plan: &Plan,
    t: Transport,
    m: Mode,
    tag: &str,
    samples: u64,
    tally: &mut Tally,
) -> Result<(), LatencyError> {
    let total = plan.warmup + samples;
    let mut args: Vec<String> = [
        "--transport",
        t.as_str(),
        "--size",
        &T::BYTES.to_string(),
        "--mode",
        m.as_str(),
        "--tag",
        tag,
        "--priority",
        &plan.priority.to_string(),
        "--total",
        &total.to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    if let Some((_, b)) = plan.cpus {
        args.push("--cpu".into());
        args.push(b.to_string());
    }
    // Our ports exist before the peer starts, so its ports connect to them at once.
    match t {
        Transport::Rtcd => {
            let link = RtcdLink::<T>::open(tag, true, m)?;
            ping_pong(link, Peer::spawn(&args, None)?, plan, total, tally)
        }
        Transport::Bare => {
            let link = BareLink::<T>::open(tag, true, m)?;
            ping_pong(link, Peer::spawn(&args, None)?, plan, total, tally)
        }
        Transport::Uds => {
            let (mine, theirs) = socket_pair()?;
            let peer = Peer::spawn(&args, Some(&theirs))?;
            drop(theirs);
            let link = UdsLink::new(mine, T::BYTES, m, ECHO_TIMEOUT)?;
            ping_pong(link, peer, plan, total, tally)
        }
    }
}

/// One round: `total` pings, the plan's warm-up first and not recorded, into `tally`.
fn ping_pong(
    mut link: impl Link,
    mut peer: Peer,
    plan: &Plan,
    total: u64,
    tally: &mut Tally,
) -> Result<(), LatencyError> {
    let warmup = plan.warmup;
    let ready = peer.line(PEER_START_TIMEOUT)?;
    if ready != "ready" {
        return Err(LatencyError::NotReady { said: ready });
    }
    let mut ticker = (plan.period_ns > 0).then(|| RealTicker::new(plan.period_ns));
    let (mut timeouts, mut stale, mut in_a_row) = (0u64, 0u64, 0u32);
    for i in 0..total {
        if let Some(tk) = ticker.as_mut() {
            tk.wait();
        }
        let ping = link.send(0)?;
        let deadline = ping.stamp_ns + ECHO_TIMEOUT.as_nanos() as u64;
        loop {
            let Some(echo) = link.recv(deadline)? else {
                timeouts += 1;
                in_a_row += 1;
                peer.check_alive()?;
                if in_a_row >= MAX_TIMEOUTS_IN_A_ROW {
                    return Err(LatencyError::NoEcho {
                        in_a_row,
                        timeout_s: ECHO_TIMEOUT.as_secs(),
                    });
                }
                break;
            };
            match match_echo(ping.seq, echo.echo_of) {
                EchoMatch::Current => {
                    in_a_row = 0;
                    if i >= warmup {
                        tally
                            .one_way
                            .record_ns(echo.recv_ns.saturating_sub(echo.stamp_ns));
                        tally
                            .rtt
                            .record_ns(echo.recv_ns.saturating_sub(ping.stamp_ns));
                    }
                    break;
                }
                EchoMatch::Stale => stale += 1,
                EchoMatch::Future => {
                    return Err(LatencyError::FutureEcho {
                        echo_of: echo.echo_of,
                        newest: ping.seq,
                    })
                }
            }
        }
    }
    let stats = peer.finish(Duration::from_secs(5))?;
    tally.sent += total;
    tally.lost_pings += stats.ping_gaps;
    tally.lost_echoes += link.gaps();
    tally.unanswered += total.saturating_sub(stats.received + stats.ping_gaps);
    tally.timeouts += timeouts;
    tally.stale += stale;
    tally.peer_rt_failures.extend(stats.rt_failures);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(f: impl FnOnce(&mut IpcArgs)) -> IpcArgs {
        let mut a = IpcArgs {
            sizes: DEFAULT_SIZES.into(),
            samples: 10,
            warmup: 0,
            rounds: 1,
            rate_hz: 0.0,
            mode: "both".into(),
            cpus: None,
            transport: "all".into(),
            priority: 80,
            json: false,
        };
        f(&mut a);
        a
    }

    #[test]
    fn size_lists_parse_against_the_compiled_in_sizes() {
        let s = parse_sizes(DEFAULT_SIZES).unwrap();
        let bytes: Vec<usize> = s.iter().map(|s| s.bytes).collect();
        assert_eq!(bytes, vec![64, 128, 1024, 65536, 467240, 1048576]);
        assert_eq!(s[1].kind, "ActuatorCommand");
        assert_eq!(s[4].bytes, core::mem::size_of::<SonarFrame>());
        assert_eq!(s[4].kind, "SonarFrame");
        assert_eq!(parse_sizes(" 64, 64 ,128").unwrap().len(), 2);
        assert!(parse_sizes("8")
            .unwrap_err()
            .to_string()
            .contains("below the 24 B"));
        let e = parse_sizes("64,100").unwrap_err().to_string();
        assert!(
            e.contains("100 B is not compiled in") && e.contains("467240"),
            "{e}"
        );
        assert!(parse_sizes("64,x").unwrap_err().to_string().contains("'x'"));
        assert!(parse_sizes("").is_err());
    }

    #[test]
    fn rounds_share_out_the_samples() {
        for (samples, rounds) in [(10, 1), (10, 3), (10, 10), (20_000, 7)] {
            let p = plan(
                &args(|a| {
                    a.samples = samples;
                    a.rounds = rounds;
                }),
                2,
            )
            .unwrap();
            let each: Vec<u64> = (0..rounds).map(|r| p.round_samples(r)).collect();
            assert_eq!(each.iter().sum::<u64>(), samples, "{each:?}");
            let (lo, hi) = (each.iter().min().unwrap(), each.iter().max().unwrap());
            assert!(hi - lo <= 1, "{each:?}");
        }
    }

    #[test]
    fn arguments_are_checked_with_one_line_errors() {
        let p = plan(&args(|_| {}), 2).unwrap();
        assert_eq!(p.cpus, Some((0, 1)));
        assert_eq!(p.modes, vec![Mode::Poll, Mode::Event]);
        assert_eq!(p.transports.len(), 3);
        assert_eq!(p.period_ns, 0);
        let p = plan(&args(|a| a.rate_hz = 10_000.0), 2).unwrap();
        assert_eq!(p.period_ns, 100_000);
        let p = plan(&args(|a| a.transport = "uds,rtcd".into()), 2).unwrap();
        assert_eq!(p.transports, vec![Transport::Uds, Transport::Rtcd]);
        let err = |f: fn(&mut IpcArgs), ncpu| plan(&args(f), ncpu).unwrap_err().to_string();
        assert!(err(|a| a.transport = "tcp".into(), 2).contains("unknown 'tcp'"));
        assert!(err(|a| a.mode = "spin".into(), 2).contains("--mode: unknown 'spin'"));
        assert!(err(|a| a.cpus = Some("0,2".into()), 2).contains("CPU 2 is out of range"));
        assert!(err(|a| a.cpus = Some("0".into()), 2).contains("two CPUs"));
        assert!(err(|a| a.cpus = Some("1,1".into()), 2).contains("two different CPUs"));
        assert!(err(|_| {}, 1).contains("two different CPUs"));
        assert!(plan(&args(|a| a.mode = "event".into()), 1).is_ok());
        assert!(err(|a| a.samples = 0, 2).contains("--samples"));
        assert!(err(|a| a.rounds = 0, 2).contains("--rounds 0"));
        assert!(err(|a| a.rounds = 11, 2).contains("at most --samples (10)"));
        assert!(err(|a| a.rate_hz = -1.0, 2).contains("--rate-hz"));
        assert!(err(|a| a.priority = 120, 2).contains("--priority"));
        for e in [
            err(|a| a.sizes = "3".into(), 2),
            err(|a| a.transport = "x".into(), 2),
        ] {
            assert!(!e.contains('\n'), "{e}");
        }
    }
}
