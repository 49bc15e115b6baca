//! The in-process backend: mailboxes instead of shared memory, stamped with a virtual clock.
//!
//! Single-threaded by construction (lockstep): a mailbox is a ring of slots behind an
//! `Rc<RefCell<..>>`, allocated when the mailbox is made, so a send or a read allocates nothing
//! and never waits. When the ring is full a send overwrites the oldest sample, and the reader
//! counts it as a gap from the sequence numbers.
//!
//! [`mailbox`] makes a connected pair of 8 samples; an [`InProcEndpoint`] opens the two ends of a
//! plant's channel apart, each holding what [`Channel::subscriber_buffer`] says as iceoryx2 does,
//! for [`InProcBackend`].

use core::mem::MaybeUninit;
use std::any::Any;
use std::cell::{Cell, RefCell};
use std::rc::Rc;

use crate::backend::{Backend, BackendError};
use crate::device::{GapCounter, PortError, ReadStats, Sink, Source};
use crate::services::{Channel, Plant};
use crate::wire::{Header, Stamped, ZeroValid};

/// Samples a [`mailbox`] holds before the oldest is overwritten (and counted as a gap by the
/// reader).
const CAPACITY: usize = 8;

/// A ring of samples: the `len` slots from `head` on (wrapping) hold the pending ones, oldest
/// first.
struct Ring<T> {
    slots: Box<[MaybeUninit<T>]>,
    head: usize,
    len: usize,
    /// Whether a sender, and a receiver, are attached: an endpoint hands out one of each.
    sender: bool,
    receiver: bool,
}

impl<T: Stamped> Ring<T> {
    /// A ring of `capacity` slots, left uninitialised (a sonar frame is never built to fill it).
    fn new(capacity: usize) -> Self {
        assert!(capacity > 0, "a mailbox holds at least one sample");
        Self {
            slots: Box::new_uninit_slice(capacity),
            head: 0,
            len: 0,
            sender: false,
            receiver: false,
        }
    }

    /// The slot of a new newest sample: the one after the newest, which is the oldest's when the
    /// ring is full (that sample is lost). The caller must initialise it before the next read.
    fn push_slot(&mut self) -> &mut MaybeUninit<T> {
        let capacity = self.slots.len();
        let tail = wrap(self.head + self.len, capacity);
        if self.len == capacity {
            self.head = wrap(self.head + 1, capacity);
        } else {
            self.len += 1;
        }
        &mut self.slots[tail]
    }

    /// Takes the oldest pending sample off the ring and returns its slot. The slot keeps the
    /// sample until the next push.
    fn pop(&mut self) -> Option<usize> {
        if self.len == 0 {
            return None;
        }
        let slot = self.head;
        self.head = wrap(slot + 1, self.slots.len());
        self.len -= 1;
        Some(slot)
    }

    /// The sample in `slot`.
    ///
    /// # Safety
    /// `slot` was returned by [`Ring::pop`] and nothing was pushed since.
    unsafe fn sample(&self, slot: usize) -> &T {
        // SAFETY: a popped slot was pending, so a push initialised it, and no push has reused it
        // since (the caller's promise).
        unsafe { self.slots[slot].assume_init_ref() }
    }
}

/// `i` modulo `capacity` for `i < 2 capacity` (a slot index plus at most the ring's length): a
/// compare instead of a division, on every send and read.
#[inline(always)]
fn wrap(i: usize, capacity: usize) -> usize {
    if i >= capacity {
        i - capacity
    } else {
        i
    }
}

/// The virtual clock the mailboxes stamp with.
pub type VirtualClock = Rc<Cell<u64>>;

type SharedRing<T> = Rc<RefCell<Ring<T>>>;

/// The sending end of a mailbox.
pub struct MailSender<T: Stamped> {
    ring: SharedRing<T>,
    clock: VirtualClock,
    seq: u64,
}

/// The receiving end.
pub struct MailReceiver<T: Stamped> {
    ring: SharedRing<T>,
    gaps: GapCounter,
}

impl<T: Stamped> MailSender<T> {
    fn attach(ring: SharedRing<T>, clock: &VirtualClock) -> Self {
        ring.borrow_mut().sender = true;
        Self {
            ring,
            clock: clock.clone(),
            seq: 0,
        }
    }
}

impl<T: Stamped> MailReceiver<T> {
    fn attach(ring: SharedRing<T>) -> Self {
        ring.borrow_mut().receiver = true;
        Self {
            ring,
            gaps: GapCounter::default(),
        }
    }
}

impl<T: Stamped> Drop for MailSender<T> {
    fn drop(&mut self) {
        self.ring.borrow_mut().sender = false;
    }
}

impl<T: Stamped> Drop for MailReceiver<T> {
    fn drop(&mut self) {
        self.ring.borrow_mut().receiver = false;
    }
}

/// A connected sender and receiver that stamp with `clock` and hold 8 samples.
pub fn mailbox<T: Stamped>(clock: &VirtualClock) -> (MailSender<T>, MailReceiver<T>) {
    let ring = Rc::new(RefCell::new(Ring::new(CAPACITY)));
    (
        MailSender::attach(ring.clone(), clock),
        MailReceiver::attach(ring),
    )
}

/// One plant's channel: its mailbox, of the message type it was first opened with.
struct Stream {
    plant: Plant,
    channel: Channel,
    ring: Rc<dyn Any>,
}

/// Opens the ends of in-process mailboxes by plant and channel, as an [`crate::ipc::IpcNode`]
/// opens iceoryx2 ports: the first open of a stream makes its mailbox, the other end connects
/// to it. A stream has one sender and one receiver; every sender stamps with the endpoint's
/// clock.
pub struct InProcEndpoint {
    clock: VirtualClock,
    streams: RefCell<Vec<Stream>>,
}

impl InProcEndpoint {
    pub fn new(clock: VirtualClock) -> Self {
        Self {
            clock,
            streams: RefCell::new(Vec::new()),
        }
    }

    /// The clock every sender of this endpoint stamps with; the caller moves it on.
    pub fn clock(&self) -> &VirtualClock {
        &self.clock
    }

    /// The mailbox of a plant's channel, made on first use with the channel's buffer size.
    fn ring<T: Stamped>(
        &self,
        plant: Plant,
        channel: Channel,
    ) -> Result<SharedRing<T>, BackendError> {
        let mut streams = self.streams.borrow_mut();
        match streams
            .iter()
            .find(|s| s.plant == plant && s.channel == channel)
        {
            Some(stream) => stream
                .ring
                .clone()
                .downcast::<RefCell<Ring<T>>>()
                .map_err(|_| BackendError::TypeMismatch { plant, channel }),
            None => {
                let ring = Rc::new(RefCell::new(Ring::new(channel.subscriber_buffer())));
                streams.push(Stream {
                    plant,
                    channel,
                    ring: ring.clone(),
                });
                Ok(ring)
            }
        }
    }
}

/// The in-process backend as one type: mailboxes opened on an [`InProcEndpoint`], stamped with
/// its virtual clock.
#[derive(Debug, Clone, Copy)]
pub struct InProcBackend;

impl Backend for InProcBackend {
    type Endpoint = InProcEndpoint;
    type Source<T: Stamped> = MailReceiver<T>;
    type Sink<T: Stamped> = MailSender<T>;

    fn now_ns(ep: &InProcEndpoint) -> u64 {
        ep.clock.get()
    }

    /// The receiver of a plant's channel; a second one while the first lives is refused.
    fn source<T: Stamped>(
        ep: &InProcEndpoint,
        plant: Plant,
        channel: Channel,
    ) -> Result<MailReceiver<T>, BackendError> {
        let ring = ep.ring::<T>(plant, channel)?;
        if ring.borrow().receiver {
            return Err(BackendError::SourceTaken { plant, channel });
        }
        Ok(MailReceiver::attach(ring))
    }

    /// The sender of a plant's channel; a second one while the first lives is refused.
    fn sink<T: Stamped>(
        ep: &InProcEndpoint,
        plant: Plant,
        channel: Channel,
    ) -> Result<MailSender<T>, BackendError> {
        let ring = ep.ring::<T>(plant, channel)?;
        if ring.borrow().sender {
            return Err(BackendError::SinkTaken { plant, channel });
        }
        Ok(MailSender::attach(ring, &ep.clock))
    }
}

impl<T: Stamped> MailSender<T> {
    /// Fault injection: the next send reuses the previous sequence number (a stuck publisher).
    pub fn repeat_last_seq(&mut self) {
        self.seq = self.seq.saturating_sub(1);
    }

    fn next_header(&mut self) -> Header {
        self.seq += 1;
        Header {
            seq: self.seq,
            stamp_ns: self.clock.get(),
        }
    }
}

impl<T: Stamped> Sink<T> for MailSender<T> {
    fn send(&mut self, mut value: T) -> Result<Header, PortError> {
        let header = self.next_header();
        *value.header_mut() = header;
        self.ring.borrow_mut().push_slot().write(value);
        Ok(header)
    }

    fn send_in_place(&mut self, fill: impl FnOnce(&mut T)) -> Result<Header, PortError>
    where
        T: ZeroValid,
    {
        let header = self.next_header();
        let mut ring = self.ring.borrow_mut();
        let slot = ring.push_slot();
        // SAFETY: all-zero bytes are a valid T (ZeroValid), so the slot is initialised once
        // zeroed; it is exclusively borrowed here.
        let value = unsafe {
            core::ptr::write_bytes(slot.as_mut_ptr(), 0, 1);
            slot.assume_init_mut()
        };
        fill(value);
        *value.header_mut() = header;
        Ok(header)
    }
}

impl<T: Stamped> MailReceiver<T> {
    /// The oldest pending sample.
    pub fn receive_one(&mut self) -> Option<T> {
        let mut ring = self.ring.borrow_mut();
        let slot = ring.pop()?;
        // SAFETY: popped just now.
        let v = *unsafe { ring.sample(slot) };
        self.gaps.record(v.header().seq);
        Some(v)
    }
}

impl<T: Stamped> Source<T> for MailReceiver<T> {
    fn read_latest(&mut self) -> Result<(Option<T>, ReadStats), PortError> {
        self.read_latest_with(|v| *v)
    }

    fn read_latest_with<R>(
        &mut self,
        f: impl FnOnce(&T) -> R,
    ) -> Result<(Option<R>, ReadStats), PortError> {
        let before = self.gaps.gaps;
        let mut stats = ReadStats::default();
        // Held while `f` reads the newest sample in its slot: a send from inside `f` would
        // overwrite it, and panics on the borrow instead.
        let mut ring = self.ring.borrow_mut();
        let mut newest = None;
        while let Some(slot) = ring.pop() {
            // SAFETY: popped just now.
            self.gaps.record(unsafe { ring.sample(slot) }.header().seq);
            stats.taken += 1;
            newest = Some(slot);
        }
        stats.gaps = self.gaps.gaps - before;
        // SAFETY: the last slot popped, with no push since (the ring is borrowed throughout).
        let out = newest.map(|slot| f(unsafe { ring.sample(slot) }));
        Ok((out, stats))
    }

    fn read_oldest(&mut self) -> Result<Option<T>, PortError> {
        Ok(self.receive_one())
    }

    fn totals(&self) -> GapCounter {
        self.gaps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::ActuatorCommand;

    #[test]
    fn stamps_with_the_virtual_clock_and_counts_overwritten_samples() {
        let clock: VirtualClock = Rc::new(Cell::new(42));
        let (mut tx, mut rx) = mailbox::<ActuatorCommand>(&clock);
        let h = tx.send(ActuatorCommand::default()).unwrap();
        assert_eq!((h.seq, h.stamp_ns), (1, 42));
        let (v, stats) = rx.read_latest().unwrap();
        assert_eq!(v.unwrap().header.seq, 1);
        assert_eq!(stats, ReadStats { taken: 1, gaps: 0 });
        for _ in 0..CAPACITY + 3 {
            tx.send(ActuatorCommand::default()).unwrap();
        }
        let (v, stats) = rx.read_latest().unwrap();
        assert_eq!(v.unwrap().header.seq, CAPACITY as u64 + 4);
        assert_eq!(stats.gaps, 3);
        assert_eq!(rx.read_latest().unwrap().0, None);
    }
}
