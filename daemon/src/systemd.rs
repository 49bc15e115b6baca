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

/// The least share of a window's periods the loop must have run: fewer means it stalled or
/// runs at half its rate or less. A virtual machine's host stalls it for a hundred milliseconds
/// and more now and then, which a restart does not cure.
pub const WATCHDOG_MIN_CYCLES_PERCENT: u64 = 50;
/// The most overruns a window may hold, as a share of the cycles run. A virtual machine's
/// millisecond stalls give a few overruns a second; a restart does not cure those, so only a
/// loop that overruns persistently loses its watchdog.
pub const WATCHDOG_MAX_OVERRUN_PERCENT: u64 = 5;

/// Why a window did not meet its deadlines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Missed {
    /// Ran `cycles` of the `expected` periods.
    Behind { cycles: u64, expected: u64 },
    /// Overran `overruns` times in `cycles` cycles.
    Overran { overruns: u64, cycles: u64 },
}

impl std::fmt::Display for Missed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Missed::Behind { cycles, expected } => write!(
                f,
                "ran {cycles} of {expected} cycles (at least {WATCHDOG_MIN_CYCLES_PERCENT} % needed)"
            ),
            Missed::Overran { overruns, cycles } => write!(
                f,
                "{overruns} overruns in {cycles} cycles (at most {WATCHDOG_MAX_OVERRUN_PERCENT} % allowed)"
            ),
        }
    }
}

/// Whether the loop met its deadlines over the last window: it ran at least
/// [`WATCHDOG_MIN_CYCLES_PERCENT`] of the periods the window held, and overran in at most
/// [`WATCHDOG_MAX_OVERRUN_PERCENT`] of them.
pub fn meets_deadlines(
    cycles_in_window: u64,
    overruns_in_window: u64,
    expected: u64,
) -> Result<(), Missed> {
    if cycles_in_window * 100 < expected * WATCHDOG_MIN_CYCLES_PERCENT {
        return Err(Missed::Behind {
            cycles: cycles_in_window,
            expected,
        });
    }
    if overruns_in_window * 100 > cycles_in_window * WATCHDOG_MAX_OVERRUN_PERCENT {
        return Err(Missed::Overran {
            overruns: overruns_in_window,
            cycles: cycles_in_window,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watchdog_only_while_the_loop_meets_its_deadlines() {
        assert_eq!(meets_deadlines(1000, 0, 1000), Ok(()));
        // A few stalls of a busy machine keep the watchdog.
        assert_eq!(meets_deadlines(1000, 50, 1000), Ok(()));
        assert_eq!(meets_deadlines(950, 40, 1000), Ok(()));
        assert_eq!(
            meets_deadlines(1000, 51, 1000),
            Err(Missed::Overran {
                overruns: 51,
                cycles: 1000
            })
        );
        // A stalled loop, or one behind its rate, gets no watchdog ping.
        assert_eq!(
            meets_deadlines(0, 0, 1000),
            Err(Missed::Behind {
                cycles: 0,
                expected: 1000
            })
        );
        assert!(meets_deadlines(499, 0, 1000).is_err());
        assert!(meets_deadlines(500, 0, 1000).is_ok());
        assert!(meets_deadlines(872, 1, 1001).is_ok());
    }

    #[test]
    fn a_missed_window_says_what_it_missed() {
        let m = meets_deadlines(400, 0, 1000).unwrap_err();
        assert_eq!(
            m.to_string(),
            "ran 400 of 1000 cycles (at least 50 % needed)"
        );
        let m = meets_deadlines(1000, 80, 1000).unwrap_err();
        assert_eq!(
            m.to_string(),
            "80 overruns in 1000 cycles (at most 5 % allowed)"
        );
    }
}
