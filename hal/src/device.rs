//! Device traits: what a task needs from its hardware, not how the hardware is reached.
//!
//! A task reads the newest sensor sample and writes one command a cycle. The iceoryx2 backend
//! ([`crate::ipc`]) and the in-process backend ([`crate::inproc`]) implement the same traits, so
//! the control code is the same in both.

use crate::wire::Stamped;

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

/// What a reader saw when it drained its port.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadStats {
    /// Samples taken off the port in this read (the newest is returned, older ones are dropped).
    pub taken: u32,
    /// Samples missing from the sequence since the previous read (lost or overwritten).
    pub gaps: u64,
}

/// Reads the newest sample of a stream, counting what it skipped.
pub trait Source<T: Stamped> {
    /// Drains the port; returns the newest sample if any arrived since the last call.
    fn read_latest(&mut self) -> Result<(Option<T>, ReadStats), PortError>;
}

/// Sends samples, stamping each with the next sequence number and CLOCK_MONOTONIC.
pub trait Sink<T: Stamped> {
    /// Sends `value` with its header filled in; returns the header that was sent.
    fn send(&mut self, value: T) -> Result<crate::wire::Header, PortError>;
}

/// A source that never delivers: a port that is not configured (the sonar of a plant without
/// one).
#[derive(Debug, Clone, Copy, Default)]
pub struct Absent;

impl<T: Stamped> Source<T> for Absent {
    fn read_latest(&mut self) -> Result<(Option<T>, ReadStats), PortError> {
        Ok((None, ReadStats::default()))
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
