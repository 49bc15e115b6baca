//! The clock domain of a relayed message's stamp.
//!
//! rtcd stamps a message with CLOCK_MONOTONIC of the host that sent it, and the daemon's
//! freshness check compares that stamp with its own CLOCK_MONOTONIC. Two hosts' monotonic clocks
//! share no epoch: a sensor stamp from another host read as this host's would be stale forever,
//! or fresh forever when the other clock runs ahead, which would hide a stalled plant. So the
//! receiving bridge restamps what arrives in this host's clock: its arrival time less the age the
//! message already had when the sending bridge took it (measured there in that host's clock).
//! The freshness check then sees the message's age on both hosts; the transit over the link is
//! not in it, since no shared clock can measure it: it is at most the link's round trip, which
//! `rtcd-latency bridge` measures, and a freshness budget for a bridged sensor leaves room for it.

use serde::Deserialize;

/// How the receiving bridge stamps a relayed message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StampMode {
    /// This host's arrival time less the age at departure (any two hosts).
    #[default]
    Translate,
    /// The sender's stamp unchanged: only where both ends read one CLOCK_MONOTONIC (network
    /// namespaces of one machine, or containers of one kernel).
    Preserve,
}

impl StampMode {
    pub const fn as_str(self) -> &'static str {
        match self {
            StampMode::Translate => "translate",
            StampMode::Preserve => "preserve",
        }
    }
}

/// The stamp a relayed message carries on this host. `source_stamp_ns` is in the sending host's
/// clock, `age_at_departure_ns` the sending bridge's clock less it, `arrival_ns` this host's
/// clock when the message arrived.
pub fn arrival_stamp(
    mode: StampMode,
    source_stamp_ns: u64,
    age_at_departure_ns: u64,
    arrival_ns: u64,
) -> u64 {
    match mode {
        StampMode::Translate => arrival_ns.saturating_sub(age_at_departure_ns),
        StampMode::Preserve => source_stamp_ns,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_translated_stamp_keeps_the_age_and_ignores_the_other_clock() {
        // The same message, the sending host's clock 3 h ahead or at its epoch.
        for offset_ns in [0u64, 10_800_000_000_000] {
            let sampled = 5_000_000 + offset_ns;
            let departed = sampled + 120_000;
            let s = arrival_stamp(StampMode::Translate, sampled, departed - sampled, 7_000_000);
            assert_eq!(s, 7_000_000 - 120_000);
        }
        // An age beyond this host's clock saturates at 0 (reads as very old, never as fresh).
        assert_eq!(arrival_stamp(StampMode::Translate, 1, 9_000, 5_000), 0);
    }

    #[test]
    fn a_preserved_stamp_is_the_senders() {
        assert_eq!(arrival_stamp(StampMode::Preserve, 123, 45, 999), 123);
    }
}
