//! The in-process backend: mailboxes instead of shared memory, stamped with a virtual clock.
//!
//! Single-threaded by construction (lockstep): the mailboxes are `Rc<RefCell<..>>` with a fixed
//! capacity, so a send or a read allocates nothing and never waits.

use std::cell::{Cell, RefCell};
use std::rc::Rc;

use crate::device::{GapCounter, PortError, ReadStats, Sink, Source};
use crate::wire::{Header, Stamped};

/// Samples a mailbox holds before the oldest is overwritten (and counted as a gap by the reader).
const CAPACITY: usize = 8;

struct Inner<T> {
    slots: [Option<T>; CAPACITY],
    head: usize,
    len: usize,
}

/// The virtual clock the mailboxes stamp with.
pub type VirtualClock = Rc<Cell<u64>>;

/// The sending end of a mailbox.
pub struct MailSender<T: Stamped> {
    inner: Rc<RefCell<Inner<T>>>,
    clock: VirtualClock,
    seq: u64,
}

/// The receiving end.
pub struct MailReceiver<T: Stamped> {
    inner: Rc<RefCell<Inner<T>>>,
    gaps: GapCounter,
}

pub fn mailbox<T: Stamped>(clock: &VirtualClock) -> (MailSender<T>, MailReceiver<T>) {
    let inner = Rc::new(RefCell::new(Inner {
        slots: [None; CAPACITY],
        head: 0,
        len: 0,
    }));
    (
        MailSender {
            inner: inner.clone(),
            clock: clock.clone(),
            seq: 0,
        },
        MailReceiver {
            inner,
            gaps: GapCounter::default(),
        },
    )
}

impl<T: Stamped> MailSender<T> {
    /// Fault injection: the next send reuses the previous sequence number (a stuck publisher).
    pub fn repeat_last_seq(&mut self) {
        self.seq = self.seq.saturating_sub(1);
    }
}

impl<T: Stamped> Sink<T> for MailSender<T> {
    fn send(&mut self, mut value: T) -> Result<Header, PortError> {
        self.seq += 1;
        let header = Header {
            seq: self.seq,
            stamp_ns: self.clock.get(),
        };
        *value.header_mut() = header;
        let mut q = self.inner.borrow_mut();
        let tail = (q.head + q.len) % CAPACITY;
        q.slots[tail] = Some(value);
        if q.len == CAPACITY {
            q.head = (q.head + 1) % CAPACITY;
        } else {
            q.len += 1;
        }
        Ok(header)
    }
}

impl<T: Stamped> MailReceiver<T> {
    /// The oldest pending sample.
    pub fn receive_one(&mut self) -> Option<T> {
        let mut q = self.inner.borrow_mut();
        if q.len == 0 {
            return None;
        }
        let head = q.head;
        let v = q.slots[head].take();
        q.head = (q.head + 1) % CAPACITY;
        q.len -= 1;
        if let Some(v) = &v {
            self.gaps.record(v.header().seq);
        }
        v
    }
}

impl<T: Stamped> Source<T> for MailReceiver<T> {
    fn read_latest(&mut self) -> Result<(Option<T>, ReadStats), PortError> {
        let before = self.gaps.gaps;
        let mut latest = None;
        let mut stats = ReadStats::default();
        while let Some(v) = self.receive_one() {
            stats.taken += 1;
            latest = Some(v);
        }
        stats.gaps = self.gaps.gaps - before;
        Ok((latest, stats))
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
