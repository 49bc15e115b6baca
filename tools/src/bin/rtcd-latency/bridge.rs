//! `rtcd-latency bridge`: the round trip of rtcd's conveyor command and drive report between two
//! hosts through rtcd-bridge, beside the same round trip on this host's iceoryx2 and beside
//! Zenoh's own ping-pong on the same link, in one run, as ratios.
//!
//! Method: this side publishes an `ActuatorCommand` on the instance's conveyor command service
//! with its own CLOCK_MONOTONIC in `sensor_stamp_ns` (a payload field, which no bridge restamps);
//! the echo (`rtcd-latency bridge-echo`, a drive that answers at once) publishes an
//! `ActuatorReport` naming the command's sequence number and carrying that stamp back; the round
//! trip is this host's clock when the report is in, less the stamp. `bridged`: the services go
//! through the bridges of both hosts (host A's routes conveyor/commands to Zenoh and
//! conveyor/reports from it, host B's the other way), the echo runs on host B. `local`: the same
//! on this host's iceoryx2 alone, with an echo this tool starts on this host. `zenoh`: the
//! command's 128 bytes put on a Zenoh key and put back by the echo on host B, on the same link.

use std::process::{Command, ExitCode, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::Args;
use rtcd::telemetry::summary::{LatencyHistogram, Percentiles};
use rtcd_hal::bytes::as_bytes;
use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::ipc::{IpcNode, IpcPublisher, IpcSubscriber};
use rtcd_hal::services::{validate_instance, Channel, Plant};
use rtcd_hal::wire::{actuator_state, command_mode, ActuatorCommand, ActuatorReport};
use serde::Serialize;
use zenoh::Wait;

use crate::error::LatencyError;

/// How long one echo may take before the ping counts as lost.
const ECHO_TIMEOUT: Duration = Duration::from_millis(500);

/// The Zenoh keys of the bare ping-pong.
fn zenoh_keys(instance: &str) -> (String, String) {
    (
        format!("rtcd-latency/{instance}/ping"),
        format!("rtcd-latency/{instance}/pong"),
    )
}

#[derive(Args, Debug)]
pub struct BridgeArgs {
    /// The instance whose conveyor command and report services carry the pings, on both hosts
    /// (the bridges route them; no daemon of it may run).
    #[arg(long, default_value = "latency")]
    instance: String,
    /// The Zenoh endpoint this side listens on for Zenoh's own ping-pong (the echo's --connect),
    /// e.g. tcp/10.0.0.1:7448.
    #[arg(long)]
    listen: Option<String>,
    /// local, bridged, zenoh, comma-separated, or all.
    #[arg(long, default_value = "all")]
    transport: String,
    /// Round trips recorded per transport.
    #[arg(long, default_value_t = 2000)]
    samples: u64,
    /// Round trips before those, not recorded.
    #[arg(long, default_value_t = 100)]
    warmup: u64,
    /// Pings per second (the daemon's rate; the next ping waits for its time).
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// How long to wait for the echo's first answer on each transport (e.g. 10s).
    #[arg(long, default_value = "10s", value_parser = rtcd::cli::parse_duration)]
    wait: Duration,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
pub struct EchoArgs {
    /// The instance whose conveyor commands this echo answers with reports.
    #[arg(long, default_value = "latency")]
    instance: String,
    /// The measuring side's Zenoh endpoint (its --listen); without it only the iceoryx2 echo runs.
    #[arg(long)]
    connect: Option<String>,
    /// End after this long (or at SIGTERM / SIGINT), e.g. 10m.
    #[arg(long, default_value = "10m", value_parser = rtcd::cli::parse_duration)]
    duration: Duration,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Transport {
    Local,
    Bridged,
    Zenoh,
}

impl Transport {
    const ALL: [Transport; 3] = [Transport::Local, Transport::Bridged, Transport::Zenoh];

    fn as_str(self) -> &'static str {
        match self {
            Transport::Local => "local",
            Transport::Bridged => "bridged",
            Transport::Zenoh => "zenoh",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.as_str() == s)
    }
}

/// One transport's figures.
#[derive(Debug, Clone, Serialize)]
struct TransportResult {
    transport: Transport,
    round_trip: Percentiles,
    /// Pings without an echo within the timeout.
    lost: u64,
}

#[derive(Debug, Clone, Serialize)]
struct Ratio {
    of: &'static str,
    to: &'static str,
    p50: f64,
    p99: f64,
}

#[derive(Debug, Clone, Serialize)]
struct BridgeResult {
    instance: String,
    bytes: usize,
    rate_hz: f64,
    samples: u64,
    results: Vec<TransportResult>,
    ratios: Vec<Ratio>,
}

pub fn run(a: BridgeArgs) -> ExitCode {
    match measure(&a) {
        Ok(r) => {
            if a.json {
                println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
            } else {
                print!("{}", render(&r));
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("rtcd-latency bridge: {e}");
            rtcd::cli::exit_code(e.exit_code())
        }
    }
}

fn measure(a: &BridgeArgs) -> Result<BridgeResult, LatencyError> {
    validate_instance(&a.instance)?;
    if !(a.rate_hz.is_finite() && a.rate_hz > 0.0) {
        return Err(LatencyError::Rate { rate_hz: a.rate_hz });
    }
    if a.samples == 0 {
        return Err(LatencyError::NoSamples);
    }
    let transports = crate::ipc::parse_names(
        &a.transport,
        "--transport",
        "all",
        &Transport::ALL,
        Transport::parse,
        "local, bridged, zenoh or all",
    )?;
    let period_ns = (1e9 / a.rate_hz) as u64;
    let mut results = Vec::new();
    for t in transports {
        let (round_trip, lost) = match t {
            Transport::Local => {
                let instance = format!("{}-local", a.instance);
                let _echo = start_local_echo(&instance)?;
                over_rtcd(&instance, a, period_ns)?
            }
            Transport::Bridged => over_rtcd(&a.instance, a, period_ns)?,
            Transport::Zenoh => {
                let listen = a.listen.as_deref().ok_or(LatencyError::ZenohNeedsListen)?;
                over_zenoh(&a.instance, listen, a, period_ns)?
            }
        };
        results.push(TransportResult {
            transport: t,
            round_trip: round_trip.percentiles(),
            lost,
        });
    }
    let find = |t: Transport| results.iter().find(|r| r.transport == t);
    let mut ratios = Vec::new();
    if let Some(b) = find(Transport::Bridged) {
        for base in [Transport::Zenoh, Transport::Local] {
            if let Some(o) = find(base) {
                ratios.push(Ratio {
                    of: "bridged",
                    to: base.as_str(),
                    p50: b.round_trip.p50_us / o.round_trip.p50_us,
                    p99: b.round_trip.p99_us / o.round_trip.p99_us,
                });
            }
        }
    }
    Ok(BridgeResult {
        instance: a.instance.clone(),
        bytes: core::mem::size_of::<ActuatorCommand>(),
        rate_hz: a.rate_hz,
        samples: a.samples,
        results,
        ratios,
    })
}

fn render(r: &BridgeResult) -> String {
    let mut out = format!(
        "round trip of a {} B command and its report at {} Hz, {} samples each\n",
        r.bytes, r.rate_hz, r.samples
    );
    out += "  transport   p50 us   p90 us   p99 us  p99.9 us   max us   lost\n";
    for t in &r.results {
        let p = &t.round_trip;
        out += &format!(
            "  {:<9} {:>8.1} {:>8.1} {:>8.1} {:>9.1} {:>8.1} {:>6}\n",
            t.transport.as_str(),
            p.p50_us,
            p.p90_us,
            p.p99_us,
            p.p999_us,
            p.max_us,
            t.lost
        );
    }
    for q in &r.ratios {
        out += &format!(
            "  {} / {}: x{:.2} at p50, x{:.2} at p99\n",
            q.of, q.to, q.p50, q.p99
        );
    }
    out
}

/// The echo of the `local` transport: this executable's `bridge-echo` on this host.
struct LocalEcho(std::process::Child);

impl Drop for LocalEcho {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_local_echo(instance: &str) -> Result<LocalEcho, LatencyError> {
    let exe = std::env::current_exe().map_err(LatencyError::OwnExecutable)?;
    let child = Command::new(exe)
        .args(["bridge-echo", "--instance", instance, "--duration", "10m"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .map_err(LatencyError::StartPeer)?;
    Ok(LocalEcho(child))
}

/// Paces pings at `period_ns` on an absolute grid.
struct Pace {
    next_ns: u64,
    period_ns: u64,
}

impl Pace {
    fn wait(&mut self) {
        let now = monotonic_ns();
        if self.next_ns > now {
            std::thread::sleep(Duration::from_nanos(self.next_ns - now));
        }
        self.next_ns = self.next_ns.max(now) + self.period_ns;
    }
}

/// Command out, report back, over this host's rtcd services of `instance`.
fn over_rtcd(
    instance: &str,
    a: &BridgeArgs,
    period_ns: u64,
) -> Result<(LatencyHistogram, u64), LatencyError> {
    let node = IpcNode::open(instance, "latency-bridge").map_err(LatencyError::Open)?;
    let mut tx: IpcPublisher<ActuatorCommand> = node
        .publisher(Plant::Conveyor, Channel::Commands)
        .map_err(LatencyError::Open)?;
    let mut rx: IpcSubscriber<ActuatorReport> = node
        .subscriber(Plant::Conveyor, Channel::Reports)
        .map_err(LatencyError::Open)?;
    let port = |op: &'static str| move |source| LatencyError::RtcdPort { op, source };
    let ping = || {
        let c = ActuatorCommand {
            mode: command_mode::SAFE,
            n_channels: 1,
            sensor_stamp_ns: monotonic_ns(),
            ..Default::default()
        };
        rtcd_hal::device::Sink::send(&mut tx, c)
            .map(|h| h.seq)
            .map_err(port("send"))
    };
    let pong = |seq, timeout| echo_of(&mut rx, seq, timeout).map_err(port("receive"));
    let transport = if instance.ends_with("-local") {
        "local"
    } else {
        "bridged"
    };
    ping_pong(transport, a, period_ns, ping, pong)
}

/// The first answer within --wait (the echo and the bridges are up), then `warmup + samples`
/// pings paced at `period_ns`, each waiting for its echo: the round trips recorded after the
/// warm-up, and the pings that had none. `ping` sends one and gives its sequence number;
/// `pong` waits for the echo of one and gives the stamp it carries back.
fn ping_pong(
    transport: &'static str,
    a: &BridgeArgs,
    period_ns: u64,
    mut ping: impl FnMut() -> Result<u64, LatencyError>,
    mut pong: impl FnMut(u64, Duration) -> Result<Option<u64>, LatencyError>,
) -> Result<(LatencyHistogram, u64), LatencyError> {
    let t = Instant::now();
    loop {
        let seq = ping()?;
        if pong(seq, Duration::from_millis(100))?.is_some() {
            break;
        }
        if t.elapsed() > a.wait {
            return Err(LatencyError::EchoSilent {
                transport,
                wait_s: a.wait.as_secs_f64(),
            });
        }
    }
    let mut hist = LatencyHistogram::default();
    let mut lost = 0;
    let mut pace = Pace {
        next_ns: monotonic_ns(),
        period_ns,
    };
    for i in 0..a.warmup + a.samples {
        pace.wait();
        let seq = ping()?;
        match pong(seq, ECHO_TIMEOUT)? {
            Some(stamp_ns) if i >= a.warmup => {
                hist.record_ns(monotonic_ns().saturating_sub(stamp_ns))
            }
            Some(_) => {}
            None => lost += 1,
        }
    }
    Ok((hist, lost))
}

/// Waits for the report of command `seq`; returns the stamp it carries back.
fn echo_of(
    rx: &mut IpcSubscriber<ActuatorReport>,
    seq: u64,
    timeout: Duration,
) -> Result<Option<u64>, rtcd_hal::device::PortError> {
    let deadline = Instant::now() + timeout;
    loop {
        while let Some((cmd_seq, stamp)) = rx.with_oldest(|r| (r.cmd_seq, r.sensor_stamp_ns))? {
            if cmd_seq == seq {
                return Ok(Some(stamp));
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        rx.wait(left.min(Duration::from_millis(10)))?;
    }
}

/// The command's bytes on a Zenoh key and back, with the echo on the other host.
fn over_zenoh(
    instance: &str,
    listen: &str,
    a: &BridgeArgs,
    period_ns: u64,
) -> Result<(LatencyHistogram, u64), LatencyError> {
    let session =
        rtcd_bridge::session::open(&[listen.to_string()], &[]).map_err(LatencyError::Zenoh)?;
    let (ping_key, pong_key) = zenoh_keys(instance);
    let zenoh = |what: &'static str, key: &str| {
        let key = key.to_string();
        move |e: zenoh::Error| {
            LatencyError::Zenoh(rtcd_bridge::error::BridgeError::zenoh(what, &key, e))
        }
    };
    let publisher = session
        .declare_publisher(ping_key.clone())
        .priority(zenoh::qos::Priority::RealTime)
        .express(true)
        .wait()
        .map_err(zenoh("declare a publisher on", &ping_key))?;
    let rx = session
        .declare_subscriber(pong_key.clone())
        .with(zenoh::handlers::RingChannel::new(128))
        .wait()
        .map_err(zenoh("subscribe to", &pong_key))?;
    let mut seq = 0u64;
    let ping = || {
        seq += 1;
        let mut c = ActuatorCommand {
            n_channels: 1,
            sensor_stamp_ns: monotonic_ns(),
            ..Default::default()
        };
        c.header.seq = seq;
        publisher
            .put(as_bytes(&c))
            .wait()
            .map(|_| seq)
            .map_err(zenoh("put on", &ping_key))
    };
    let pong = |seq: u64, timeout: Duration| -> Result<Option<u64>, LatencyError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            if let Some(s) = rx
                .recv_timeout(left)
                .map_err(zenoh("receive from", &pong_key))?
            {
                let c: ActuatorCommand = rtcd_hal::bytes::from_bytes(&s.payload().to_bytes());
                if c.header.seq == seq {
                    return Ok(Some(c.sensor_stamp_ns));
                }
            }
        }
    };
    let result = ping_pong("zenoh", a, period_ns, ping, pong);
    drop(rx);
    let _ = session.close().wait();
    result
}

/// `rtcd-latency bridge-echo`: answers every conveyor command of the instance with a report
/// naming it and carrying its `sensor_stamp_ns` back, and with --connect every Zenoh ping with
/// the same bytes on the pong key.
pub fn echo(a: EchoArgs) -> ExitCode {
    match run_echo(&a) {
        Ok(n) => {
            println!("echoed {n} commands");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("rtcd-latency bridge-echo: {e}");
            rtcd::cli::exit_code(e.exit_code())
        }
    }
}

fn run_echo(a: &EchoArgs) -> Result<u64, LatencyError> {
    validate_instance(&a.instance)?;
    let stop = rtcd::process::stop_flag().map_err(|e| LatencyError::Signal(e.to_string()))?;
    let node = IpcNode::open(&a.instance, "latency-echo").map_err(LatencyError::Open)?;
    let mut rx: IpcSubscriber<ActuatorCommand> = node
        .subscriber(Plant::Conveyor, Channel::Commands)
        .map_err(LatencyError::Open)?;
    let mut tx: IpcPublisher<ActuatorReport> = node
        .publisher(Plant::Conveyor, Channel::Reports)
        .map_err(LatencyError::Open)?;
    // Zenoh's own echo answers from Zenoh's receiving thread, as a subscriber callback.
    let session = match &a.connect {
        Some(c) => {
            let s = rtcd_bridge::session::open(&[], std::slice::from_ref(c))
                .map_err(LatencyError::Zenoh)?;
            let (ping_key, pong_key) = zenoh_keys(&a.instance);
            let zenoh = |what: &'static str, key: &str| {
                let key = key.to_string();
                move |e: zenoh::Error| {
                    LatencyError::Zenoh(rtcd_bridge::error::BridgeError::zenoh(what, &key, e))
                }
            };
            let publisher = s
                .declare_publisher(pong_key.clone())
                .priority(zenoh::qos::Priority::RealTime)
                .express(true)
                .wait()
                .map_err(zenoh("declare a publisher on", &pong_key))?;
            s.declare_subscriber(ping_key.clone())
                .callback(move |sample| {
                    let _ = publisher.put(sample.payload().clone()).wait();
                })
                .background()
                .wait()
                .map_err(zenoh("subscribe to", &ping_key))?;
            Some(s)
        }
        None => None,
    };
    println!("ready");
    let port = |op: &'static str| move |source| LatencyError::RtcdPort { op, source };
    let t = Instant::now();
    let mut n = 0;
    while !stop.load(Ordering::Relaxed) && t.elapsed() < a.duration {
        // A wait that SIGTERM interrupted is the end, not a failure.
        if let Err(e) = rx.wait(Duration::from_millis(50)) {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            return Err(port("wait")(e));
        }
        while let Some(c) = rx.receive_one().map_err(port("receive"))? {
            let r = ActuatorReport {
                state: actuator_state::SAFE_COMMANDED,
                n_channels: c.n_channels,
                cmd_seq: c.header.seq,
                cmd_stamp_ns: c.header.stamp_ns,
                sensor_stamp_ns: c.sensor_stamp_ns,
                ..Default::default()
            };
            rtcd_hal::device::Sink::send(&mut tx, r).map_err(port("send"))?;
            n += 1;
        }
    }
    if let Some(s) = session {
        let _ = s.close().wait();
    }
    Ok(n)
}
