//! One forwarded service, one thread: this host's iceoryx2 port on one side, a Zenoh publisher
//! or subscriber on the other. Every message is forwarded in order, header included; what cannot
//! be forwarded is counted, never hidden.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use rtcd_hal::bytes::{as_bytes, copy_from_bytes, AnyBits};
use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::ipc::IpcNode;
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{
    ActuatorCommand, ActuatorReport, ConveyorSensors, Header, SonarDetections, SonarFrame,
    SrmsSensors, Stamped,
};
use serde::Serialize;
use zenoh::bytes::Encoding;
use zenoh::handlers::RingChannel;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::{Session, Wait};

use crate::config::{Congestion, Direction, Route};
use crate::envelope::{self, Refusal};
use crate::error::BridgeError;
use crate::stamps::{arrival_stamp, StampMode};

/// How long a forwarding thread waits for a message before it looks at the stop flag.
const POLL: Duration = Duration::from_millis(50);

/// What one route has done so far; read by the progress log while the thread runs.
#[derive(Debug, Default)]
pub struct RouteCounters {
    pub forwarded: AtomicU64,
    /// Messages missing from the relayed sequence (lost anywhere on the path), seen from_zenoh.
    pub gaps: AtomicU64,
    pub refused_type_name: AtomicU64,
    pub refused_size: AtomicU64,
    pub refused_attachment: AtomicU64,
    /// Puts or local publishes that failed.
    pub send_errors: AtomicU64,
}

impl RouteCounters {
    fn refused(&self, r: Refusal) -> &AtomicU64 {
        match r {
            Refusal::TypeName => &self.refused_type_name,
            Refusal::Size => &self.refused_size,
            Refusal::Attachment => &self.refused_attachment,
        }
    }

    pub fn figures(&self, route: &Route) -> RouteFigures {
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        RouteFigures {
            service: route.service(),
            key: route.key.clone(),
            direction: route.direction.as_str(),
            forwarded: get(&self.forwarded),
            gaps: get(&self.gaps),
            refused_type_name: get(&self.refused_type_name),
            refused_size: get(&self.refused_size),
            refused_attachment: get(&self.refused_attachment),
            send_errors: get(&self.send_errors),
        }
    }
}

/// A route's counts, as the progress log and the closing figures give them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RouteFigures {
    pub service: String,
    pub key: String,
    pub direction: &'static str,
    pub forwarded: u64,
    pub gaps: u64,
    pub refused_type_name: u64,
    pub refused_size: u64,
    pub refused_attachment: u64,
    pub send_errors: u64,
}

impl RouteFigures {
    pub fn line(&self) -> String {
        format!(
            "{} {} {}: {} forwarded, {} missing from the sequence, refused {} (type) {} (size) {} (attachment), {} send errors",
            self.service,
            self.direction,
            self.key,
            self.forwarded,
            self.gaps,
            self.refused_type_name,
            self.refused_size,
            self.refused_attachment,
            self.send_errors
        )
    }
}

/// What a route thread needs besides its route.
#[derive(Clone)]
pub struct RouteContext {
    pub instance: String,
    pub session: Session,
    pub stamps: StampMode,
    pub stop: Arc<AtomicBool>,
}

/// Starts the thread of one route. It opens its own iceoryx2 node (iceoryx2's ports are not
/// `Send`) and its Zenoh side, reports on `ready` once both are open (or why not), and runs until
/// the stop flag is set.
pub fn spawn(
    route: Route,
    ctx: RouteContext,
    counters: Arc<RouteCounters>,
    ready: std::sync::mpsc::Sender<Result<(), BridgeError>>,
) -> std::io::Result<JoinHandle<Result<(), BridgeError>>> {
    let name = format!("bridge-{}-{}", route.plant, route.channel.as_str());
    std::thread::Builder::new()
        .name(name)
        .spawn(move || match (route.plant, route.channel) {
            (Plant::Conveyor, Channel::Sensors) => {
                run::<ConveyorSensors>(&route, &ctx, &counters, &ready)
            }
            (Plant::Srms, Channel::Sensors) => run::<SrmsSensors>(&route, &ctx, &counters, &ready),
            (_, Channel::Commands) => run::<ActuatorCommand>(&route, &ctx, &counters, &ready),
            (_, Channel::Reports) => run::<ActuatorReport>(&route, &ctx, &counters, &ready),
            (_, Channel::Frames) => run::<SonarFrame>(&route, &ctx, &counters, &ready),
            (_, Channel::Detections) => run::<SonarDetections>(&route, &ctx, &counters, &ready),
            (p, c) => Err(BridgeError::NoSuchService {
                service: format!("{p}/{}", c.as_str()),
            }),
        })
}

fn run<T: Stamped + AnyBits>(
    route: &Route,
    ctx: &RouteContext,
    counters: &RouteCounters,
    ready: &std::sync::mpsc::Sender<Result<(), BridgeError>>,
) -> Result<(), BridgeError> {
    let role = format!("bridge-{}-{}", route.plant, route.channel.as_str());
    let opened = IpcNode::open(&ctx.instance, &role).map_err(BridgeError::Ipc);
    let node = match opened {
        Ok(n) => n,
        Err(e) => {
            let _ = ready.send(Err(e.clone()));
            return Err(e);
        }
    };
    match route.direction {
        Direction::ToZenoh => to_zenoh::<T>(route, ctx, &node, counters, ready),
        Direction::FromZenoh => from_zenoh::<T>(route, ctx, &node, counters, ready),
    }
}

use rtcd_hal::wire::type_name;

/// Sends `result`'s error on `ready` as well as returning it: the main thread waits for each
/// route to open before it says the bridge is up.
fn opened<V>(
    result: Result<V, BridgeError>,
    ready: &std::sync::mpsc::Sender<Result<(), BridgeError>>,
) -> Result<V, BridgeError> {
    if let Err(e) = &result {
        let _ = ready.send(Err(e.clone()));
    }
    result
}

fn to_zenoh<T: Stamped + AnyBits>(
    route: &Route,
    ctx: &RouteContext,
    node: &IpcNode,
    counters: &RouteCounters,
    ready: &std::sync::mpsc::Sender<Result<(), BridgeError>>,
) -> Result<(), BridgeError> {
    let mut rx = opened(
        node.subscriber::<T>(route.plant, route.channel)
            .map_err(BridgeError::Ipc),
        ready,
    )?;
    let publisher = opened(
        ctx.session
            .declare_publisher(route.key.clone())
            .encoding(Encoding::APPLICATION_OCTET_STREAM.with_schema(type_name::<T>()))
            .congestion_control(match route.congestion {
                Congestion::Drop => CongestionControl::Drop,
                Congestion::Block => CongestionControl::Block,
            })
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| BridgeError::zenoh("declare a publisher on", &route.key, e)),
        ready,
    )?;
    let _ = ready.send(Ok(()));
    while !ctx.stop.load(Ordering::Relaxed) {
        rx.wait(POLL)
            .map_err(|e| BridgeError::Port(route.service(), e))?;
        // Everything that arrived, oldest first, read in place.
        while let Some(sent) = rx
            .with_oldest(|m| {
                let age_ns = monotonic_ns().saturating_sub(m.header().stamp_ns);
                publisher
                    .put(as_bytes(m))
                    .attachment(envelope::attachment(age_ns))
                    .wait()
            })
            .map_err(|e| BridgeError::Port(route.service(), e))?
        {
            match sent {
                Ok(()) => counters.forwarded.fetch_add(1, Ordering::Relaxed),
                Err(_) => counters.send_errors.fetch_add(1, Ordering::Relaxed),
            };
        }
    }
    Ok(())
}

fn from_zenoh<T: Stamped + AnyBits>(
    route: &Route,
    ctx: &RouteContext,
    node: &IpcNode,
    counters: &RouteCounters,
    ready: &std::sync::mpsc::Sender<Result<(), BridgeError>>,
) -> Result<(), BridgeError> {
    let mut tx = opened(
        node.publisher::<T>(route.plant, route.channel)
            .map_err(BridgeError::Ipc),
        ready,
    )?;
    // A bridge that falls behind keeps the newest messages, as an iceoryx2 subscriber does.
    let rx = opened(
        ctx.session
            .declare_subscriber(route.key.clone())
            .with(RingChannel::new(route.channel.subscriber_buffer()))
            .wait()
            .map_err(|e| BridgeError::zenoh("subscribe to", &route.key, e)),
        ready,
    )?;
    let _ = ready.send(Ok(()));
    let size = core::mem::size_of::<T>();
    let mut last_seq = 0u64;
    while !ctx.stop.load(Ordering::Relaxed) {
        let sample = match rx.recv_timeout(POLL) {
            Ok(Some(s)) => s,
            Ok(None) => continue,
            Err(e) => return Err(BridgeError::zenoh("receive from", &route.key, e)),
        };
        let arrival_ns = monotonic_ns();
        let payload = sample.payload().to_bytes();
        let attachment = sample.attachment().map(|a| a.to_bytes());
        let encoding = sample.encoding().to_string();
        let age_ns = match envelope::check(
            &encoding,
            type_name::<T>(),
            payload.len(),
            size,
            attachment.as_deref(),
        ) {
            Ok(age) => age,
            Err(r) => {
                if counters.refused(r).fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!(
                        "{}: refused a message on '{}': its {} is not that of {} ({} bytes); further refusals are counted",
                        route.service(),
                        route.key,
                        r.as_str(),
                        type_name::<T>(),
                        size
                    );
                }
                continue;
            }
        };
        let source: Header = header_of(&payload);
        if last_seq != 0 && source.seq > last_seq + 1 {
            counters
                .gaps
                .fetch_add(source.seq - last_seq - 1, Ordering::Relaxed);
        }
        last_seq = source.seq;
        let header = Header {
            seq: source.seq,
            stamp_ns: arrival_stamp(ctx.stamps, source.stamp_ns, age_ns, arrival_ns),
        };
        match tx.forward_in_place(header, |v| copy_from_bytes(v, &payload)) {
            Ok(_) => counters.forwarded.fetch_add(1, Ordering::Relaxed),
            Err(_) => counters.send_errors.fetch_add(1, Ordering::Relaxed),
        };
    }
    Ok(())
}

/// The header at the start of a wire message's bytes (every wire type begins with one).
fn header_of(bytes: &[u8]) -> Header {
    let word = |i: usize| {
        let mut w = [0u8; 8];
        if let Some(b) = bytes.get(i..i + 8) {
            w.copy_from_slice(b);
        }
        u64::from_le_bytes(w)
    };
    Header {
        seq: word(0),
        stamp_ns: word(8),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_is_read_from_the_bytes_of_any_wire_message() {
        let s = ConveyorSensors {
            header: Header {
                seq: 77,
                stamp_ns: 123_456_789,
            },
            belt_counts: -5,
            ..Default::default()
        };
        assert_eq!(header_of(as_bytes(&s)), s.header);
        let mut r = ActuatorReport::default();
        r.header.seq = 3;
        assert_eq!(header_of(as_bytes(&r)).seq, 3);
        assert_eq!(header_of(&[1, 0, 0]), Header::default());
    }
}
