//! systemd integration: READY=1 once the loop runs, WATCHDOG=1 only while it meets its
//! deadlines, STATUS= with the state and the overrun count. Everything here runs on the
//! supervisor (non-RT) thread; without NOTIFY_SOCKET every call is a no-op.

use sd_notify::NotifyState;
use std::time::Duration;

pub fn ready() {
    let _ = sd_notify::notify(false, &[NotifyState::Ready]);
}

pub fn stopping() {
    let _ = sd_notify::notify(false, &[NotifyState::Stopping]);
}

pub fn watchdog() {
    let _ = sd_notify::notify(false, &[NotifyState::Watchdog]);
}

pub fn status(text: &str) {
    let _ = sd_notify::notify(false, &[NotifyState::Status(text)]);
}

/// The watchdog interval systemd asked for (WatchdogSec=), if any.
pub fn watchdog_interval() -> Option<Duration> {
    let mut usec = 0u64;
    sd_notify::watchdog_enabled(false, &mut usec).then(|| Duration::from_micros(usec))
}

/// Whether the loop met its deadlines over the last window: it advanced by at least half the
/// cycles the window should hold, and overran in at most 1 % of them.
pub fn meets_deadlines(cycles_in_window: u64, overruns_in_window: u64, expected: u64) -> bool {
    cycles_in_window * 2 >= expected && overruns_in_window * 100 <= cycles_in_window
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watchdog_only_while_the_loop_meets_its_deadlines() {
        assert!(meets_deadlines(1000, 0, 1000));
        assert!(meets_deadlines(1000, 10, 1000));
        assert!(!meets_deadlines(1000, 11, 1000));
        // A stalled loop gets no watchdog ping.
        assert!(!meets_deadlines(0, 0, 1000));
        assert!(!meets_deadlines(400, 0, 1000));
    }
}
