//! The backend contract, written once generic over [`Backend`] and run against each backend: the
//! iceoryx2 one (`ipc::<case>`) and the in-process one (`inproc::<case>`).
//!
//! Every case gets an endpoint of its own: for iceoryx2 a node of an instance named after the
//! process id and the case, so that cases running in parallel (and other test runs on the
//! machine) do not share services; once the case has dropped its ports and node, the instance must
//! have left no node or service behind.

use std::cell::Cell;
use std::rc::Rc;

use rtcd_hal::backend::{Backend, BackendError};
use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::device::{ReadStats, Sink, Source};
use rtcd_hal::inproc::{InProcBackend, InProcEndpoint};
use rtcd_hal::ipc::{instance_resources, IpcBackend, IpcNode};
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{
    ActuatorCommand, ActuatorReport, ConveyorSensors, Header, SonarFrame, Stamped, SONAR_CHANNELS,
    SONAR_FRAME_SAMPLES, SONAR_SAMPLES_PER_CHANNEL,
};

/// What a case needs of a backend beyond the trait: an endpoint of its own, a clock that moves,
/// and a check that nothing is left once the endpoint is gone.
trait Fixture: Backend {
    fn endpoint(case: &str) -> Self::Endpoint;
    /// Lets the backend's clock move on between two sends.
    fn tick(ep: &Self::Endpoint);
    /// Called after the case's endpoint has been dropped.
    fn check_released(case: &str);
}

fn instance(case: &str) -> String {
    format!("conf{}-{case}", std::process::id())
}

impl Fixture for IpcBackend {
    fn endpoint(case: &str) -> IpcNode {
        IpcNode::open(&instance(case), "conformance").unwrap()
    }

    fn tick(_: &IpcNode) {
        let t = monotonic_ns();
        while monotonic_ns() == t {}
    }

    fn check_released(case: &str) {
        assert_eq!(
            instance_resources(&instance(case)).unwrap(),
            (0, 0),
            "nodes and services of instance '{}' left behind",
            instance(case)
        );
    }
}

impl Fixture for InProcBackend {
    fn endpoint(_: &str) -> InProcEndpoint {
        InProcEndpoint::new(Rc::new(Cell::new(1_000_000)))
    }

    fn tick(ep: &InProcEndpoint) {
        ep.clock().set(ep.clock().get() + 1_000);
    }

    fn check_released(_: &str) {}
}

fn run<B: Fixture>(case: &str, body: impl FnOnce(&B::Endpoint)) {
    let ep = B::endpoint(case);
    body(&ep);
    drop(ep);
    B::check_released(case);
}

/// A stream each case opens: its source first, then its sink.
fn open<B: Backend, T: Stamped>(
    ep: &B::Endpoint,
    plant: Plant,
    channel: Channel,
) -> (B::Source<T>, B::Sink<T>) {
    let source = B::source::<T>(ep, plant, channel).unwrap();
    let sink = B::sink::<T>(ep, plant, channel).unwrap();
    (source, sink)
}

/// A command that carries its own number in the payload, to tell samples apart beyond the header.
fn command(n: u64) -> ActuatorCommand {
    ActuatorCommand {
        n_channels: 1,
        sensor_seq: n,
        ..ActuatorCommand::default()
    }
}

const COMMANDS: Channel = Channel::Commands;

/// Samples arrive in the order they were sent, each once, with consecutive sequence numbers,
/// also across the wrap of the backend's buffer (bursts are sent and read back several times
/// over its capacity).
fn ordering<B: Fixture>(ep: &B::Endpoint) {
    let (mut rx, mut tx) = open::<B, ActuatorCommand>(ep, Plant::Conveyor, COMMANDS);
    let total = 2 * COMMANDS.subscriber_buffer() as u64 + 5;
    let burst = 7;
    let mut sent = 0;
    let mut next = 1;
    while sent < total {
        for _ in 0..burst.min(total - sent) {
            sent += 1;
            assert_eq!(tx.send(command(sent)).unwrap().seq, sent);
        }
        while let Some(v) = rx.read_oldest().unwrap() {
            assert_eq!(
                (v.header.seq, v.sensor_seq),
                (next, next),
                "sample {next} out of order"
            );
            next += 1;
        }
        assert_eq!(
            next,
            sent + 1,
            "samples missing after the burst up to {sent}"
        );
    }
    let t = rx.totals();
    assert_eq!((t.received, t.gaps, t.last_seq()), (total, 0, total));
}

/// Stamps are the backend's clock at the send and increase; a latest read returns the newest
/// sample (copied or in place), and nothing once it has been read.
fn freshness<B: Fixture>(ep: &B::Endpoint) {
    let (mut rx, mut tx) = open::<B, ConveyorSensors>(ep, Plant::Conveyor, Channel::Sensors);
    let mut last = Header::default();
    for n in 1..=5 {
        B::tick(ep);
        let before = B::now_ns(ep);
        let h = tx.send(ConveyorSensors::default()).unwrap();
        let after = B::now_ns(ep);
        assert_eq!(h.seq, n);
        assert!(
            before <= h.stamp_ns && h.stamp_ns <= after,
            "stamp {} not taken at the send ({before}..={after})",
            h.stamp_ns
        );
        assert!(h.stamp_ns > last.stamp_ns, "stamps do not increase");
        last = h;
    }
    let (v, stats) = rx.read_latest().unwrap();
    assert_eq!(
        v.map(|v| v.header),
        Some(last),
        "the latest read is not the newest"
    );
    assert_eq!(stats, ReadStats { taken: 5, gaps: 0 });
    assert_eq!(rx.read_latest().unwrap(), (None, ReadStats::default()));

    B::tick(ep);
    tx.send(ConveyorSensors::default()).unwrap();
    B::tick(ep);
    let newest = tx.send(ConveyorSensors::default()).unwrap();
    let (h, stats) = rx.read_latest_with(|v| v.header).unwrap();
    assert_eq!(
        h,
        Some(newest),
        "the in-place latest read is not the newest"
    );
    assert_eq!(stats, ReadStats { taken: 2, gaps: 0 });
    assert!(newest.stamp_ns > last.stamp_ns);
}

/// A reader that takes only the newest sample counts the ones it skipped as taken, not lost; a
/// reader that falls behind by more than the buffer counts exactly the samples that were
/// overwritten, from the sequence numbers.
fn sequence_gaps<B: Fixture>(ep: &B::Endpoint) {
    let (mut rx, mut tx) = open::<B, ActuatorCommand>(ep, Plant::Conveyor, COMMANDS);
    let cap = COMMANDS.subscriber_buffer() as u64;
    let mut seq = 0;
    let mut send = |n: u64| {
        for _ in 0..n {
            seq += 1;
            tx.send(command(seq)).unwrap();
        }
        seq
    };

    let newest = send(3);
    let (v, stats) = rx.read_latest().unwrap();
    assert_eq!(v.map(|v| v.sensor_seq), Some(newest));
    assert_eq!(stats, ReadStats { taken: 3, gaps: 0 });

    let overrun = 5;
    let newest = send(cap + overrun);
    let (v, stats) = rx.read_latest().unwrap();
    assert_eq!(v.map(|v| v.sensor_seq), Some(newest));
    assert_eq!(
        stats,
        ReadStats {
            taken: cap as u32,
            gaps: overrun
        }
    );

    let newest = send(1);
    let (v, stats) = rx.read_latest().unwrap();
    assert_eq!(v.map(|v| v.sensor_seq), Some(newest));
    assert_eq!(stats, ReadStats { taken: 1, gaps: 0 });

    let t = rx.totals();
    assert_eq!(
        (t.received, t.gaps, t.last_seq()),
        (3 + cap + 1, overrun, newest)
    );
}

/// Within the buffer nothing is lost; a sender that outpaces it loses the oldest samples, and
/// the reader counts every one of them.
fn drops<B: Fixture>(ep: &B::Endpoint) {
    let (mut rx, mut tx) = open::<B, ActuatorCommand>(ep, Plant::Conveyor, COMMANDS);
    let cap = COMMANDS.subscriber_buffer() as u64;

    for n in 1..=cap {
        tx.send(command(n)).unwrap();
    }
    for n in 1..=cap {
        let v = rx.read_oldest().unwrap();
        assert_eq!(v.map(|v| v.sensor_seq), Some(n), "lost within capacity");
    }
    assert_eq!(rx.read_oldest().unwrap(), None);
    assert_eq!(rx.totals().gaps, 0);

    let lost = 9;
    for n in cap + 1..=2 * cap + lost {
        tx.send(command(n)).unwrap();
    }
    let first = rx.read_oldest().unwrap().map(|v| v.sensor_seq);
    assert_eq!(
        first,
        Some(cap + lost + 1),
        "the oldest were not the ones lost"
    );
    assert_eq!(rx.totals().gaps, lost, "the loss was not counted");
    for n in cap + lost + 2..=2 * cap + lost {
        assert_eq!(rx.read_oldest().unwrap().map(|v| v.sensor_seq), Some(n));
    }
    assert_eq!(rx.read_oldest().unwrap(), None);
    let t = rx.totals();
    assert_eq!((t.received, t.gaps), (2 * cap, lost));
}

/// The code of sample `i` of frame `ping`: signed 12-bit, different in every position nearby and
/// from one ping to the next.
fn pattern(ping: u64, i: usize) -> i16 {
    ((i as u64 * 31 + ping * 7) % 4093) as i16 - 2046
}

/// The first sample of `f` that is not its ping's pattern, if any.
fn first_mismatch(f: &SonarFrame) -> Option<usize> {
    f.samples
        .iter()
        .enumerate()
        .position(|(i, &s)| s != pattern(f.ping, i))
}

/// A frame too large for the stack is written in place and read in place, intact across its
/// whole payload; the slots are reused (more frames than the buffer holds), each holding zeros or
/// a whole frame sent before, never anything else; and the frame the reader could not keep is
/// counted.
fn zero_copy_frames<B: Fixture>(ep: &B::Endpoint) {
    let (mut rx, mut tx) = open::<B, SonarFrame>(ep, Plant::Sonar, Channel::Frames);
    let cap = Channel::Frames.subscriber_buffer() as u64;
    let mut send = |ping: u64| {
        let mut zeroed = false;
        let h = tx
            .send_in_place(|f| {
                let zeros = f.ping == 0
                    && f.header == Header::default()
                    && f.samples.iter().all(|&s| s == 0);
                let earlier_frame = f.ping > 0
                    && f.ping < ping
                    && f.header.seq == f.ping
                    && first_mismatch(f).is_none();
                zeroed = zeros || earlier_frame;
                f.ping = ping;
                f.channels = SONAR_CHANNELS as u32;
                f.samples_per_channel = SONAR_SAMPLES_PER_CHANNEL as u32;
                for (i, s) in f.samples.iter_mut().enumerate() {
                    *s = pattern(ping, i);
                }
            })
            .unwrap();
        assert!(
            zeroed,
            "frame {ping} was written into a slot holding neither zeros nor an earlier frame"
        );
        assert_eq!(h.seq, ping);
    };
    let read = |rx: &mut B::Source<SonarFrame>| {
        rx.read_latest_with(|f| (f.header.seq, f.ping, f.samples.len(), first_mismatch(f)))
            .unwrap()
    };

    for ping in 1..=2 * cap {
        send(ping);
        let (got, stats) = read(&mut rx);
        assert_eq!(got, Some((ping, ping, SONAR_FRAME_SAMPLES, None)));
        assert_eq!(stats, ReadStats { taken: 1, gaps: 0 });
    }
    let newest = 3 * cap + 1;
    for ping in 2 * cap + 1..=newest {
        send(ping);
    }
    let (got, stats) = read(&mut rx);
    assert_eq!(got, Some((newest, newest, SONAR_FRAME_SAMPLES, None)));
    assert_eq!(
        stats,
        ReadStats {
            taken: cap as u32,
            gaps: 1
        }
    );
}

/// A stream has one sink, and one message type.
fn one_sink_one_type<B: Fixture>(ep: &B::Endpoint) {
    let (_rx, _tx) = open::<B, ActuatorCommand>(ep, Plant::Srms, COMMANDS);
    let second = B::sink::<ActuatorCommand>(ep, Plant::Srms, COMMANDS).err();
    assert_eq!(
        second,
        Some(BackendError::SinkTaken {
            plant: Plant::Srms,
            channel: COMMANDS
        })
    );
    let other = B::source::<ActuatorReport>(ep, Plant::Srms, COMMANDS).err();
    assert_eq!(
        other,
        Some(BackendError::TypeMismatch {
            plant: Plant::Srms,
            channel: COMMANDS
        })
    );
}

macro_rules! conformance {
    ($($case:ident),* $(,)?) => {
        mod ipc {
            use super::*;
            $(#[test]
            fn $case() {
                run::<IpcBackend>(stringify!($case), super::$case::<IpcBackend>);
            })*
        }
        mod inproc {
            use super::*;
            $(#[test]
            fn $case() {
                run::<InProcBackend>(stringify!($case), super::$case::<InProcBackend>);
            })*
        }
    };
}

conformance!(
    ordering,
    freshness,
    sequence_gaps,
    drops,
    zero_copy_frames,
    one_sink_one_type
);
