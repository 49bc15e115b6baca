//! Device traits: what a task needs from its hardware, not how the hardware is reached.
//!
//! A task reads the newest sensor sample and writes one command a cycle. The iceoryx2 backend
//! ([`crate::ipc`]) and the in-process backend ([`crate::inproc`]) implement the same traits, so
//! the control code is the same in both.

use crate::wire::{Header, Stamped, ZeroValid};

/// Why a port call failed. Carries no heap data: it is built on the cycle path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortError {
    /// The shared-memory pool had no free sample (the reader holds too many).
    Loan,
    /// The send failed (a connection broke).
    Send,
    /// The receive failed.
    Receive,
    /// The paired event could not be raised.
    Notify,
}

impl core::fmt::Display for PortError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            PortError::Loan => "no free sample to loan",
            PortError::Send => "send failed",
            PortError::Receive => "receive failed",
            PortError::Notify => "event notification failed",
        })
    }
}

impl std::error::Error for PortError {}

/// What a reader saw when it drained its port.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadStats {
    /// Samples taken off the port in this read (the newest is returned, older ones are dropped).
    pub taken: u32,
    /// Samples missing from the sequence since the previous read (lost or overwritten).
    pub gaps: u64,
}

/// Reads a stream: the newest sample (what a cycle wants), or every sample in order (what an
/// actuator applying each command wants), counting what was lost from the sequence numbers.
pub trait Source<T: Stamped> {
    /// Drains the port; returns the newest sample if any arrived since the last call.
    fn read_latest(&mut self) -> Result<(Option<T>, ReadStats), PortError>;

    /// Drains the port like [`Source::read_latest`] but hands the newest sample to `f` where it
    /// lies, without copying it out (a sonar frame is too large for the stack).
    fn read_latest_with<R>(
        &mut self,
        f: impl FnOnce(&T) -> R,
    ) -> Result<(Option<R>, ReadStats), PortError>;

    /// The oldest pending sample: called until `None`, every sample in send order.
    fn read_oldest(&mut self) -> Result<Option<T>, PortError>;

    /// Every sample taken off the port since it opened, and the sequence gaps among them.
    fn totals(&self) -> GapCounter;
}

/// Sends samples, stamping each with the next sequence number and the backend's clock.
pub trait Sink<T: Stamped> {
    /// Sends `value` with its header filled in; returns the header that was sent.
    fn send(&mut self, value: T) -> Result<Header, PortError>;

    /// Takes the port's next slot, lets `fill` write the sample in place, stamps and sends it:
    /// for payloads too large to build on the stack (a sonar frame). Nothing is copied. The slot
    /// holds zeros the first time the port uses it and, after that, either zeros or the sample
    /// this port last sent from it: `fill` writes every field the receiver reads.
    fn send_in_place(&mut self, fill: impl FnOnce(&mut T)) -> Result<Header, PortError>
    where
        T: ZeroValid;
}

/// A source that never delivers: a port that is not configured (the sonar of a plant without
/// one).
#[derive(Debug, Clone, Copy, Default)]
pub struct Absent;

impl<T: Stamped> Source<T> for Absent {
    fn read_latest(&mut self) -> Result<(Option<T>, ReadStats), PortError> {
        Ok((None, ReadStats::default()))
    }

    fn read_latest_with<R>(
        &mut self,
        _: impl FnOnce(&T) -> R,
    ) -> Result<(Option<R>, ReadStats), PortError> {
        Ok((None, ReadStats::default()))
    }

    fn read_oldest(&mut self) -> Result<Option<T>, PortError> {
        Ok(None)
    }

    fn totals(&self) -> GapCounter {
        GapCounter::default()
    }
}

/// Counts sequence gaps of one stream. Does not allocate.
#[derive(Debug, Clone, Copy, Default)]
pub struct GapCounter {
    last_seq: u64,
    pub gaps: u64,
    pub received: u64,
}

impl GapCounter {
    /// Records a received sequence number; returns the gap before it (0 when contiguous). A
    /// sequence that goes back (a restarted publisher) restarts the count without a gap.
    pub fn record(&mut self, seq: u64) -> u64 {
        self.received += 1;
        let gap = if self.last_seq != 0 && seq > self.last_seq + 1 {
            seq - self.last_seq - 1
        } else {
            0
        };
        self.gaps += gap;
        self.last_seq = seq;
        gap
    }

    pub fn last_seq(&self) -> u64 {
        self.last_seq
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gap_counter_counts_missing_sequence_numbers() {
        let mut g = GapCounter::default();
        assert_eq!(g.record(1), 0);
        assert_eq!(g.record(2), 0);
        assert_eq!(g.record(5), 2);
        assert_eq!(g.record(6), 0);
        // A restarted publisher starts again at 1: no gap is invented.
        assert_eq!(g.record(1), 0);
        assert_eq!(g.gaps, 2);
        assert_eq!(g.received, 5);
    }
}
