//! The three transports behind one trait: rtcd's IpcPublisher/IpcSubscriber, bare iceoryx2
//! ports of the same types and QoS, and a Unix domain socket carrying the same bytes.
//!
//! A link has a sending and a receiving direction: the pinger (the measuring process) sends on
//! "ping" and receives on "echo", the echo peer the other way round.

use core::time::Duration;
use std::os::fd::{AsRawFd, OwnedFd};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::device::{GapCounter, PortError};
use rtcd_hal::ipc::{IpcNode, IpcPublisher, IpcSubscriber};
use rtcd_hal::services::MAX_NODES;
use rtcd_hal::wire::Header;

use super::payload::{rtcd_receive, Msg, Payload};
use crate::error::LatencyError;

/// How the receiving side waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Spins on the port (iceoryx2's benchmark method; a non-blocking recv for the socket).
    Poll,
    /// Sleeps until woken: the paired iceoryx2 event, a blocking recv for the socket.
    Event,
}

impl Mode {
    pub const fn as_str(self) -> &'static str {
        match self {
            Mode::Poll => "poll",
            Mode::Event => "event",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "poll" => Some(Mode::Poll),
            "event" => Some(Mode::Event),
            _ => None,
        }
    }
}

/// What carries the messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// rtcd's own IpcNode / IpcPublisher / IpcSubscriber and service names.
    Rtcd,
    /// Raw iceoryx2 ports, same payload types and QoS, no rtcd wrapper.
    Bare,
    /// A Unix domain stream socket: the whole payload copied through the kernel.
    Uds,
}

impl Transport {
    pub const ALL: [Transport; 3] = [Transport::Rtcd, Transport::Bare, Transport::Uds];

    pub const fn as_str(self) -> &'static str {
        match self {
            Transport::Rtcd => "rtcd",
            Transport::Bare => "bare",
            Transport::Uds => "uds",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Transport::ALL.into_iter().find(|t| t.as_str() == s)
    }
}

/// One process's two directions.
pub trait Link {
    /// Sends one message answering `echo_of` (0 for a ping); returns the header it carried
    /// (the stamp taken as close before the send as the transport's path allows).
    fn send(&mut self, echo_of: u64) -> Result<Header, LatencyError>;
    /// The next message, or None once CLOCK_MONOTONIC passed `deadline_ns`.
    fn recv(&mut self, deadline_ns: u64) -> Result<Option<Msg>, LatencyError>;
    /// Messages missing from the sequence numbers received so far.
    fn gaps(&self) -> u64;
}

/// The rtcd instance (or bare service prefix) of one direction of one run.
pub fn direction_name(tag: &str, ping: bool) -> String {
    format!("{tag}-{}", if ping { "ping" } else { "echo" })
}

/// Spins on `try_recv` until it yields or the deadline passes (the clock is read every 256
/// tries, so that the spin is the port's, not the clock's).
#[inline(always)]
fn spin(
    deadline_ns: u64,
    mut try_recv: impl FnMut() -> Result<Option<Msg>, LatencyError>,
) -> Result<Option<Msg>, LatencyError> {
    let mut n = 0u32;
    loop {
        if let Some(m) = try_recv()? {
            return Ok(Some(m));
        }
        n = n.wrapping_add(1);
        if n.is_multiple_of(256) && monotonic_ns() >= deadline_ns {
            return Ok(None);
        }
    }
}

/// The time left until `deadline_ns`, None once it passed.
fn remaining(deadline_ns: u64) -> Option<Duration> {
    let now = monotonic_ns();
    (now < deadline_ns).then(|| Duration::from_nanos(deadline_ns - now))
}

// ---------------------------------------------------------------------------------------------
// rtcd

/// rtcd's path: each direction is its own instance (`<tag>-ping`, `<tag>-echo`) so that both
/// use the real channel of the type (commands or frames) with its QoS, and no running daemon's
/// services are touched.
pub struct RtcdLink<T: Payload> {
    tx: IpcPublisher<T>,
    rx: IpcSubscriber<T>,
    mode: Mode,
    _nodes: (IpcNode, IpcNode),
}

impl<T: Payload> RtcdLink<T> {
    pub fn open(tag: &str, pinger: bool, mode: Mode) -> Result<Self, LatencyError> {
        let role = if pinger {
            "latency-pinger"
        } else {
            "latency-echo"
        };
        let tx_node = IpcNode::open(&direction_name(tag, pinger), role)?;
        let rx_node = IpcNode::open(&direction_name(tag, !pinger), role)?;
        let (plant, channel) = T::channel();
        let tx = tx_node.publisher::<T>(plant, channel)?;
        let rx = rx_node.subscriber::<T>(plant, channel)?;
        Ok(Self {
            tx,
            rx,
            mode,
            _nodes: (tx_node, rx_node),
        })
    }
}

impl<T: Payload> Link for RtcdLink<T> {
    fn send(&mut self, echo_of: u64) -> Result<Header, LatencyError> {
        T::rtcd_send(&mut self.tx, echo_of).map_err(rtcd_port("send"))
    }

    fn recv(&mut self, deadline_ns: u64) -> Result<Option<Msg>, LatencyError> {
        let rx = &mut self.rx;
        match self.mode {
            Mode::Poll => spin(deadline_ns, || {
                rtcd_receive(rx).map_err(rtcd_port("receive"))
            }),
            Mode::Event => loop {
                if let Some(m) = rtcd_receive(rx).map_err(rtcd_port("receive"))? {
                    return Ok(Some(m));
                }
                let Some(left) = remaining(deadline_ns) else {
                    return Ok(None);
                };
                rx.wait(left).map_err(rtcd_port("wait"))?;
            },
        }
    }

    fn gaps(&self) -> u64 {
        self.rx.gap_counter().gaps
    }
}

/// An rtcd port's error, naming the operation ("send", "receive", "wait").
fn rtcd_port(op: &'static str) -> impl Fn(PortError) -> LatencyError {
    move |source| LatencyError::RtcdPort { op, source }
}

// ---------------------------------------------------------------------------------------------
// bare iceoryx2

type Ipc = ipc::Service;

/// iceoryx2 alone: the same payload types and the same QoS as rtcd's channel for the type
/// (publishers, subscribers, buffer, history, safe overflow), raw ports, the header written in
/// place right before the send; a notifier and listener only in event mode.
pub struct BareLink<T: Payload> {
    tx: Publisher<Ipc, T, ()>,
    rx: Subscriber<Ipc, T, ()>,
    notifier: Option<Notifier<Ipc>>,
    listener: Option<Listener<Ipc>>,
    seq: u64,
    gaps: GapCounter,
    _node: Node<Ipc>,
}

impl<T: Payload> BareLink<T> {
    pub fn open(tag: &str, pinger: bool, mode: Mode) -> Result<Self, LatencyError> {
        rtcd_hal::ipc::init().map_err(LatencyError::Open)?;
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(LatencyError::BareNode)?;
        let (_, channel) = T::channel();
        let service_name = |ping: bool| {
            let name = format!("rtcd-latency/bare/{}", direction_name(tag, ping));
            ServiceName::new(&name)
                .map(|n| (name.clone(), n))
                .map_err(|source| LatencyError::BareServiceName {
                    name: name.clone(),
                    source,
                })
        };
        let (tx_name, tx_sname) = service_name(pinger)?;
        let (rx_name, rx_sname) = service_name(!pinger)?;
        let pubsub = |sname: &ServiceName, name: &str| {
            node.service_builder(sname)
                .publish_subscribe::<T>()
                .max_publishers(channel.max_publishers())
                .max_subscribers(channel.max_subscribers())
                .subscriber_max_buffer_size(channel.subscriber_buffer())
                .history_size(0)
                .enable_safe_overflow(true)
                .max_nodes(MAX_NODES)
                .open_or_create()
                .map_err(|source| LatencyError::BareService {
                    name: name.to_string(),
                    source,
                })
        };
        let tx = pubsub(&tx_sname, &tx_name)?
            .publisher_builder()
            .create()
            .map_err(|source| LatencyError::BarePublisher {
                name: tx_name.clone(),
                source,
            })?;
        let rx = pubsub(&rx_sname, &rx_name)?
            .subscriber_builder()
            .create()
            .map_err(|source| LatencyError::BareSubscriber {
                name: rx_name.clone(),
                source,
            })?;
        let (notifier, listener) = if mode == Mode::Event {
            let event = |sname: &ServiceName, name: &str| {
                node.service_builder(sname)
                    .event()
                    .max_nodes(MAX_NODES)
                    .open_or_create()
                    .map_err(|source| LatencyError::BareEventService {
                        name: name.to_string(),
                        source,
                    })
            };
            let n = event(&tx_sname, &tx_name)?
                .notifier_builder()
                .create()
                .map_err(|source| LatencyError::BareNotifier {
                    name: tx_name.clone(),
                    source,
                })?;
            let l = event(&rx_sname, &rx_name)?
                .listener_builder()
                .create()
                .map_err(|source| LatencyError::BareListener {
                    name: rx_name.clone(),
                    source,
                })?;
            (Some(n), Some(l))
        } else {
            (None, None)
        };
        Ok(Self {
            tx,
            rx,
            notifier,
            listener,
            seq: 0,
            gaps: GapCounter::default(),
            _node: node,
        })
    }

    fn try_recv(&mut self) -> Result<Option<Msg>, LatencyError> {
        match self.rx.receive() {
            Ok(Some(sample)) => {
                let recv_ns = monotonic_ns();
                let v: &T = &sample;
                self.gaps.record(v.header().seq);
                Ok(Some(Msg {
                    seq: v.header().seq,
                    stamp_ns: v.header().stamp_ns,
                    echo_of: v.echo_of(),
                    recv_ns,
                }))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(LatencyError::BareReceive(e)),
        }
    }
}

impl<T: Payload> Link for BareLink<T> {
    fn send(&mut self, echo_of: u64) -> Result<Header, LatencyError> {
        let mut sample = self.tx.loan_uninit().map_err(LatencyError::BareLoan)?;
        let slot = sample.payload_mut().as_mut_ptr();
        self.seq += 1;
        // SAFETY: `slot` is the loaned, exclusively owned, aligned payload.
        unsafe { T::write_echo_of(slot, echo_of) };
        let header = Header {
            seq: self.seq,
            stamp_ns: monotonic_ns(),
        };
        // SAFETY: as above; every message starts with its Header (repr(C), first field).
        unsafe { slot.cast::<Header>().write(header) };
        // SAFETY: only the header and the echo field were written, as iceoryx2's own benchmark
        // sends loaned samples without filling them. The rest is shared memory the kernel
        // zero-filled when the segment was created and that only ever holds values these
        // processes wrote; every bit pattern is a valid value of these types (integers and
        // floats only), so it is initialised memory of a valid T.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(LatencyError::BareSend)?;
        if let Some(n) = &self.notifier {
            n.notify().map_err(LatencyError::BareNotify)?;
        }
        Ok(header)
    }

    fn recv(&mut self, deadline_ns: u64) -> Result<Option<Msg>, LatencyError> {
        if self.listener.is_none() {
            return spin(deadline_ns, || self.try_recv());
        }
        loop {
            if let Some(m) = self.try_recv()? {
                return Ok(Some(m));
            }
            let Some(left) = remaining(deadline_ns) else {
                return Ok(None);
            };
            if let Some(l) = &self.listener {
                l.timed_wait(|_| {}, left).map_err(LatencyError::BareWait)?;
            }
        }
    }

    fn gaps(&self) -> u64 {
        self.gaps.gaps
    }
}

// ---------------------------------------------------------------------------------------------
// Unix domain socket

/// A connected pair of Unix stream sockets; the second end goes to the peer process.
pub fn socket_pair() -> Result<(OwnedFd, OwnedFd), LatencyError> {
    let mut fds = [0; 2];
    // SAFETY: fds is a valid array of two ints for socketpair to fill.
    let rc = unsafe {
        libc::socketpair(
            libc::AF_UNIX,
            libc::SOCK_STREAM | libc::SOCK_CLOEXEC,
            0,
            fds.as_mut_ptr(),
        )
    };
    if rc != 0 {
        return Err(LatencyError::SocketPair(std::io::Error::last_os_error()));
    }
    // SAFETY: socketpair returned two fresh descriptors that nothing else owns.
    Ok(unsafe {
        use std::os::fd::FromRawFd;
        (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1]))
    })
}

/// The baseline: a stream socket carrying the same bytes (header, echo field, filler), each
/// message exactly the payload size, written and read whole, so the payload is copied into the
/// kernel and out again. Poll mode spins on a non-blocking recv, event mode blocks in recv.
pub struct UdsLink {
    fd: OwnedFd,
    tx_buf: Vec<u8>,
    rx_buf: Vec<u8>,
    mode: Mode,
    seq: u64,
    gaps: GapCounter,
}

impl UdsLink {
    /// `timeout` bounds each blocking recv in event mode (SO_RCVTIMEO, set once here).
    pub fn new(
        fd: OwnedFd,
        bytes: usize,
        mode: Mode,
        timeout: Duration,
    ) -> Result<Self, LatencyError> {
        if mode == Mode::Event {
            let tv = libc::timeval {
                tv_sec: timeout.as_secs() as libc::time_t,
                tv_usec: timeout.subsec_micros() as libc::suseconds_t,
            };
            // SAFETY: tv is a valid timeval for SO_RCVTIMEO on a socket we own.
            let rc = unsafe {
                libc::setsockopt(
                    fd.as_raw_fd(),
                    libc::SOL_SOCKET,
                    libc::SO_RCVTIMEO,
                    (&tv as *const libc::timeval).cast(),
                    core::mem::size_of::<libc::timeval>() as libc::socklen_t,
                )
            };
            if rc != 0 {
                return Err(LatencyError::UdsTimeout(std::io::Error::last_os_error()));
            }
        }
        Ok(Self {
            fd,
            tx_buf: vec![0x5a; bytes],
            rx_buf: vec![0; bytes],
            mode,
            seq: 0,
            gaps: GapCounter::default(),
        })
    }

    /// One recv into rx_buf[from..]: bytes read, 0 for nothing yet (non-blocking, or the
    /// blocking recv timed out).
    fn recv_some(&mut self, from: usize) -> Result<usize, LatencyError> {
        let fd = self.fd.as_raw_fd();
        let flags = match self.mode {
            Mode::Poll => libc::MSG_DONTWAIT,
            Mode::Event => 0,
        };
        let buf = &mut self.rx_buf[from..];
        // SAFETY: buf is valid for writes of buf.len() bytes.
        let n = unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), buf.len(), flags) };
        if n > 0 {
            return Ok(n as usize);
        }
        if n == 0 {
            return Err(LatencyError::UdsClosed);
        }
        let e = std::io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EAGAIN) | Some(libc::EINTR) => Ok(0),
            _ => Err(LatencyError::UdsRecv(e)),
        }
    }
}

impl Link for UdsLink {
    fn send(&mut self, echo_of: u64) -> Result<Header, LatencyError> {
        self.seq += 1;
        self.tx_buf[16..24].copy_from_slice(&echo_of.to_ne_bytes());
        let header = Header {
            seq: self.seq,
            stamp_ns: monotonic_ns(),
        };
        self.tx_buf[0..8].copy_from_slice(&header.seq.to_ne_bytes());
        self.tx_buf[8..16].copy_from_slice(&header.stamp_ns.to_ne_bytes());
        let mut off = 0;
        while off < self.tx_buf.len() {
            let buf = &self.tx_buf[off..];
            // SAFETY: buf is valid for reads of buf.len() bytes.
            let n = unsafe {
                libc::send(
                    self.fd.as_raw_fd(),
                    buf.as_ptr().cast(),
                    buf.len(),
                    libc::MSG_NOSIGNAL,
                )
            };
            if n < 0 {
                let e = std::io::Error::last_os_error();
                if e.raw_os_error() == Some(libc::EINTR) {
                    continue;
                }
                return Err(LatencyError::UdsSend(e));
            }
            off += n as usize;
        }
        Ok(header)
    }

    fn recv(&mut self, deadline_ns: u64) -> Result<Option<Msg>, LatencyError> {
        let total = self.rx_buf.len();
        let mut got = 0;
        let mut tries = 0u32;
        while got < total {
            let n = self.recv_some(got)?;
            got += n;
            if n == 0 {
                tries = tries.wrapping_add(1);
                let check = self.mode == Mode::Event || tries.is_multiple_of(256);
                if check && monotonic_ns() >= deadline_ns {
                    if got == 0 {
                        return Ok(None);
                    }
                    return Err(LatencyError::UdsStalled { got, total });
                }
            }
        }
        let recv_ns = monotonic_ns();
        let word = |i: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&self.rx_buf[i * 8..i * 8 + 8]);
            u64::from_ne_bytes(b)
        };
        let msg = Msg {
            seq: word(0),
            stamp_ns: word(1),
            echo_of: word(2),
            recv_ns,
        };
        self.gaps.record(msg.seq);
        Ok(Some(msg))
    }

    fn gaps(&self) -> u64 {
        self.gaps.gaps
    }
}
