//! What crosses the transports: rtcd's own wire types where one has the size (ActuatorCommand,
//! SonarFrame), probes of the same shape (header first) for the other sizes.
//!
//! iceoryx2's ports are typed and rtcd's `IpcPublisher<T>` takes a sized `T`, so every size the
//! tool measures is a type compiled in: [`SIZES`] lists them, [`with_payload!`] dispatches a
//! size to its type.

use iceoryx2::prelude::ZeroCopySend;
use rtcd_hal::clock::monotonic_ns;
use rtcd_hal::device::{PortError, Sink};
use rtcd_hal::ipc::{IpcPublisher, IpcSubscriber};
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{ActuatorCommand, Header, SonarFrame, Stamped, ZeroValid};

/// Payloads larger than this go rtcd's sonar-frame way (loaned and written in place by
/// `send_in_place`, on the frame channel's QoS); smaller ones go its command way (built on the
/// stack, `Sink::send` copies it in, on the command channel's QoS). Both are read in place by
/// `with_oldest`: one message is in flight at a time, so the oldest is the newest, and the
/// frame reader's `with_latest` would add only the receive that finds nothing newer.
pub const IN_PLACE_ABOVE_BYTES: usize = 4096;

/// A probe: the header, the sequence number of the sample it answers, filler to the size.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
pub struct Probe<const N: usize> {
    pub header: Header,
    pub echo_of: u64,
    pub body: [u8; N],
}

/// The smallest probe: a header and the echo field.
pub const PROBE_MIN_BYTES: usize = 24;

impl<const N: usize> Stamped for Probe<N> {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

// SAFETY: integers and an integer array only.
unsafe impl<const N: usize> ZeroValid for Probe<N> {}

/// One received message, as the receiving side saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Msg {
    pub seq: u64,
    pub stamp_ns: u64,
    /// The sequence number of the message this one answers (0 for a ping).
    pub echo_of: u64,
    /// CLOCK_MONOTONIC when the receiver had it.
    pub recv_ns: u64,
}

/// A type the tool sends: where its echo field lives, which rtcd channel (QoS) carries it, and
/// how rtcd sends and receives it.
pub trait Payload: Stamped {
    /// "probe", "ActuatorCommand", "SonarFrame".
    const KIND: &'static str;
    const BYTES: usize = core::mem::size_of::<Self>();
    const IN_PLACE: bool = Self::BYTES > IN_PLACE_ABOVE_BYTES;

    fn channel() -> (Plant, Channel) {
        if Self::IN_PLACE {
            (Plant::Sonar, Channel::Frames)
        } else {
            (Plant::Conveyor, Channel::Commands)
        }
    }

    fn echo_of(&self) -> u64;

    /// Writes the echo field through a pointer to a loaned, possibly uninitialised slot.
    ///
    /// # Safety
    /// `slot` points to a writable, aligned `Self`.
    unsafe fn write_echo_of(slot: *mut Self, echo_of: u64);

    /// Sends through rtcd's publisher the way rtcd sends a type of this size; returns the
    /// header rtcd stamped.
    fn rtcd_send(p: &mut IpcPublisher<Self>, echo_of: u64) -> Result<Header, PortError>;
}

impl<const N: usize> Payload for Probe<N> {
    const KIND: &'static str = "probe";
    fn echo_of(&self) -> u64 {
        self.echo_of
    }
    unsafe fn write_echo_of(slot: *mut Self, echo_of: u64) {
        // SAFETY: the caller's promise.
        unsafe { core::ptr::addr_of_mut!((*slot).echo_of).write(echo_of) }
    }
    fn rtcd_send(p: &mut IpcPublisher<Self>, echo_of: u64) -> Result<Header, PortError> {
        if Self::IN_PLACE {
            rtcd_send_in_place(p, echo_of)
        } else {
            rtcd_send_by_value(p, echo_of, || Probe {
                header: Header::default(),
                echo_of: 0,
                body: [0; N],
            })
        }
    }
}

impl Payload for ActuatorCommand {
    const KIND: &'static str = "ActuatorCommand";
    /// The command's "computed from this sensor sample" field carries the ping's sequence.
    fn echo_of(&self) -> u64 {
        self.sensor_seq
    }
    unsafe fn write_echo_of(slot: *mut Self, echo_of: u64) {
        // SAFETY: the caller's promise.
        unsafe { core::ptr::addr_of_mut!((*slot).sensor_seq).write(echo_of) }
    }
    fn rtcd_send(p: &mut IpcPublisher<Self>, echo_of: u64) -> Result<Header, PortError> {
        rtcd_send_by_value(p, echo_of, ActuatorCommand::default)
    }
}

impl Payload for SonarFrame {
    const KIND: &'static str = "SonarFrame";
    /// The ping number carries the ping's sequence.
    fn echo_of(&self) -> u64 {
        self.ping
    }
    unsafe fn write_echo_of(slot: *mut Self, echo_of: u64) {
        // SAFETY: the caller's promise.
        unsafe { core::ptr::addr_of_mut!((*slot).ping).write(echo_of) }
    }
    fn rtcd_send(p: &mut IpcPublisher<Self>, echo_of: u64) -> Result<Header, PortError> {
        rtcd_send_in_place(p, echo_of)
    }
}

/// The sonar frame's way: loan, zero the whole payload, write, stamp, send, notify.
#[inline(never)]
fn rtcd_send_in_place<T: Payload + ZeroValid>(
    p: &mut IpcPublisher<T>,
    echo_of: u64,
) -> Result<Header, PortError> {
    // SAFETY: `v` is a valid, exclusively borrowed T.
    p.send_in_place(|v| unsafe { T::write_echo_of(v, echo_of) })
}

/// The command's way: build on the stack, stamp, loan, copy in, send, notify. In its own frame
/// so that large types never reserve their size on the stack.
#[inline(never)]
fn rtcd_send_by_value<T: Payload>(
    p: &mut IpcPublisher<T>,
    echo_of: u64,
    zeroed: impl FnOnce() -> T,
) -> Result<Header, PortError> {
    let mut v = zeroed();
    // SAFETY: `v` is a valid local T.
    unsafe { T::write_echo_of(&mut v, echo_of) };
    p.send(v)
}

/// Receives through rtcd's subscriber, in place.
#[inline(never)]
pub fn rtcd_receive<T: Payload>(s: &mut IpcSubscriber<T>) -> Result<Option<Msg>, PortError> {
    s.with_oldest(|v| msg(v, monotonic_ns()))
}

fn msg<T: Payload>(v: &T, recv_ns: u64) -> Msg {
    Msg {
        seq: v.header().seq,
        stamp_ns: v.header().stamp_ns,
        echo_of: v.echo_of(),
        recv_ns,
    }
}

// The commands go rtcd's command way, the frames its frame way; and every message starts with
// its Header (the bare path writes it through a pointer to the slot's start).
const _: () = assert!(!<ActuatorCommand as Payload>::IN_PLACE);
const _: () = assert!(<SonarFrame as Payload>::IN_PLACE);
const _: () = assert!(!<Probe<4072> as Payload>::IN_PLACE && <Probe<16360> as Payload>::IN_PLACE);
const _: () = assert!(
    core::mem::offset_of!(ActuatorCommand, header) == 0
        && core::mem::offset_of!(SonarFrame, header) == 0
        && core::mem::offset_of!(Probe<40>, header) == 0
);

/// One size the tool can measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SizeInfo {
    pub bytes: usize,
    pub kind: &'static str,
}

/// Every size compiled in, ascending.
pub const SIZES: &[SizeInfo] = &[
    info::<Probe<40>>(),
    info::<ActuatorCommand>(),
    info::<Probe<232>>(),
    info::<Probe<1000>>(),
    info::<Probe<4072>>(),
    info::<Probe<16360>>(),
    info::<Probe<65512>>(),
    info::<Probe<262120>>(),
    info::<SonarFrame>(),
    info::<Probe<524264>>(),
    info::<Probe<1048552>>(),
];

const fn info<T: Payload>() -> SizeInfo {
    SizeInfo {
        bytes: T::BYTES,
        kind: T::KIND,
    }
}

/// Calls `$f::<T>($args)` for the type of `$bytes` (one of [`SIZES`]); `$none` otherwise.
macro_rules! with_payload {
    ($bytes:expr, $none:expr, $f:ident ( $($arg:expr),* )) => {{
        use rtcd_hal::wire::{ActuatorCommand, SonarFrame};
        use $crate::ipc::payload::{Payload, Probe};
        match $bytes {
            b if b == <Probe<40>>::BYTES => $f::<Probe<40>>($($arg),*),
            b if b == <ActuatorCommand as Payload>::BYTES => $f::<ActuatorCommand>($($arg),*),
            b if b == <Probe<232>>::BYTES => $f::<Probe<232>>($($arg),*),
            b if b == <Probe<1000>>::BYTES => $f::<Probe<1000>>($($arg),*),
            b if b == <Probe<4072>>::BYTES => $f::<Probe<4072>>($($arg),*),
            b if b == <Probe<16360>>::BYTES => $f::<Probe<16360>>($($arg),*),
            b if b == <Probe<65512>>::BYTES => $f::<Probe<65512>>($($arg),*),
            b if b == <Probe<262120>>::BYTES => $f::<Probe<262120>>($($arg),*),
            b if b == <SonarFrame as Payload>::BYTES => $f::<SonarFrame>($($arg),*),
            b if b == <Probe<524264>>::BYTES => $f::<Probe<524264>>($($arg),*),
            b if b == <Probe<1048552>>::BYTES => $f::<Probe<1048552>>($($arg),*),
            _ => $none,
        }
    }};
}
pub(crate) use with_payload;

pub fn size_info(bytes: usize) -> Option<SizeInfo> {
    SIZES.iter().copied().find(|s| s.bytes == bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_the_advertised_ones_and_ascending() {
        let bytes: Vec<usize> = SIZES.iter().map(|s| s.bytes).collect();
        assert_eq!(
            bytes,
            vec![
                64,
                128,
                256,
                1024,
                4096,
                16384,
                65536,
                262144,
                core::mem::size_of::<SonarFrame>(),
                524288,
                1048576
            ]
        );
        assert!(bytes.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(size_info(128).unwrap().kind, "ActuatorCommand");
        assert_eq!(
            size_info(core::mem::size_of::<SonarFrame>()).unwrap().kind,
            "SonarFrame"
        );
    }

    #[test]
    fn every_size_dispatches_to_a_type_of_that_size() {
        fn size_of<T: Payload>() -> usize {
            core::mem::size_of::<T>()
        }
        for s in SIZES {
            assert_eq!(with_payload!(s.bytes, 0, size_of()), s.bytes);
        }
        assert_eq!(with_payload!(100, 0, size_of()), 0);
    }
}
