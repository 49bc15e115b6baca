//! The ticker: absolute deadlines, overruns counted, no bursts.

use rtcd_hal::clock::monotonic_ns;

/// One wake-up of the ticker.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tick {
    /// The cycle number, from 0 (skipped periods are counted too).
    pub cycle: u64,
    /// The deadline the ticker slept to, ns (CLOCK_MONOTONIC or virtual).
    pub deadline_ns: u64,
    /// When it woke, ns.
    pub wake_ns: u64,
    /// Whole periods skipped before this tick because the previous cycle ran late.
    pub skipped: u64,
}

impl Tick {
    /// How late the wake-up was, ns.
    pub fn latency_ns(&self) -> u64 {
        self.wake_ns.saturating_sub(self.deadline_ns)
    }
}

/// Sleeps (or advances) to the next period boundary.
pub trait Ticker {
    fn period_ns(&self) -> u64;
    /// Waits for the next deadline and returns it. A cycle that ran past one or more deadlines
    /// makes the next tick skip them (counted in `skipped`), never run them back to back.
    fn wait(&mut self) -> Tick;
    /// The ticker's notion of now, ns.
    fn now_ns(&self) -> u64;
    /// Overruns so far: ticks that had to skip at least one period.
    fn overruns(&self) -> u64;
}

/// The next deadline after `last_deadline` that lies in the future of `now`, and how many
/// period boundaries were passed over to reach it.
pub fn next_deadline(last_deadline_ns: u64, period_ns: u64, now_ns: u64) -> (u64, u64) {
    let next = last_deadline_ns + period_ns;
    if now_ns <= next {
        return (next, 0);
    }
    // Late: the first boundary after now.
    let behind = (now_ns - last_deadline_ns) / period_ns;
    let deadline = last_deadline_ns + (behind + 1) * period_ns;
    (deadline, behind)
}

/// Real time: clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME).
pub struct RealTicker {
    period_ns: u64,
    deadline_ns: u64,
    cycle: u64,
    overruns: u64,
    started: bool,
}

impl RealTicker {
    /// Ticks on the CLOCK_MONOTONIC grid `k * period + phase`, from the first grid point a
    /// period or more after now. Processes that tick at the same rate on one grid keep a fixed
    /// phase between them, whenever each started: a simulated plant sampling half a period
    /// before the daemon's deadline hands it a sample half a period old every cycle, where two
    /// free-running tickers that happened to start microseconds apart left the daemon without
    /// a fresh sample in a quarter of its cycles (the sample landing on either side of its read).
    pub fn on_grid(period_ns: u64, phase_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        let now = monotonic_ns();
        let phase = phase_ns % period_ns;
        // The first deadline: the first grid point at or after now + period.
        let first = {
            let t = now + period_ns;
            let k = t.saturating_sub(phase).div_ceil(period_ns);
            k * period_ns + phase
        };
        Self {
            period_ns,
            deadline_ns: first - period_ns,
            cycle: 0,
            overruns: 0,
            started: false,
        }
    }

    /// The first tick falls one period after now.
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            deadline_ns: monotonic_ns(),
            cycle: 0,
            overruns: 0,
            started: false,
        }
    }
}

/// Sleeps to an absolute CLOCK_MONOTONIC time; EINTR sleeps again.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: ts is valid; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

impl Ticker for RealTicker {
    fn period_ns(&self) -> u64 {
        self.period_ns
    }

    fn wait(&mut self) -> Tick {
        let (deadline, skipped) = if self.started {
            next_deadline(self.deadline_ns, self.period_ns, monotonic_ns())
        } else {
            (self.deadline_ns + self.period_ns, 0)
        };
        if self.started {
            self.cycle += skipped + 1;
        }
        self.started = true;
        if skipped > 0 {
            self.overruns += 1;
        }
        sleep_until_ns(deadline);
        self.deadline_ns = deadline;
        Tick {
            cycle: self.cycle,
            deadline_ns: deadline,
            wake_ns: monotonic_ns(),
            skipped,
        }
    }

    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn overruns(&self) -> u64 {
        self.overruns
    }
}

/// Virtual time for lockstep runs: every wait advances exactly one period and wakes on time.
pub struct VirtualTicker {
    period_ns: u64,
    now_ns: u64,
    cycle: u64,
}

impl VirtualTicker {
    pub fn new(period_ns: u64, start_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            now_ns: start_ns,
            cycle: 0,
        }
    }
}

impl Ticker for VirtualTicker {
    fn period_ns(&self) -> u64 {
        self.period_ns
    }

    fn wait(&mut self) -> Tick {
        self.now_ns += self.period_ns;
        self.cycle += 1;
        Tick {
            cycle: self.cycle,
            deadline_ns: self.now_ns,
            wake_ns: self.now_ns,
            skipped: 0,
        }
    }

    fn now_ns(&self) -> u64 {
        self.now_ns
    }

    fn overruns(&self) -> u64 {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_cycles_advance_one_period() {
        assert_eq!(next_deadline(1_000, 100, 1_050), (1_100, 0));
        assert_eq!(next_deadline(1_000, 100, 1_100), (1_100, 0));
    }

    #[test]
    fn a_late_cycle_skips_to_the_next_boundary_and_never_bursts() {
        // Woke at 1_350 after the deadline 1_000: boundaries 1_100..1_300 are gone.
        assert_eq!(next_deadline(1_000, 100, 1_350), (1_400, 3));
        // Exactly on a later boundary: that boundary is past; take the next one.
        assert_eq!(next_deadline(1_000, 100, 1_200), (1_300, 2));
        // Whatever the lateness, the next deadline is in the future and on the period grid.
        for now in 1_101..3_000u64 {
            let (d, skipped) = next_deadline(1_000, 100, now);
            assert!(d > now && (d - 1_000) % 100 == 0 && d - now <= 100);
            assert_eq!(d, 1_000 + (skipped + 1) * 100);
        }
    }

    #[test]
    fn virtual_ticker_is_exact() {
        let mut t = VirtualTicker::new(250, 0);
        for i in 1..=4 {
            let tick = t.wait();
            assert_eq!(tick.deadline_ns, 250 * i);
            assert_eq!(tick.latency_ns(), 0);
        }
        assert_eq!(t.overruns(), 0);
    }

    #[test]
    fn real_ticker_sleeps_to_absolute_deadlines_and_counts_overruns() {
        // Shape only, no timing asserted: deadlines on the period grid, never before the deadline.
        let mut t = RealTicker::new(1_000_000);
        let first = t.wait();
        assert!(first.wake_ns >= first.deadline_ns);
        std::thread::sleep(std::time::Duration::from_millis(5));
        let late = t.wait();
        assert!(late.skipped >= 4, "{late:?}");
        assert_eq!((late.deadline_ns - first.deadline_ns) % 1_000_000, 0);
        assert!(late.wake_ns >= late.deadline_ns);
        assert_eq!(t.overruns(), 1);
        assert_eq!(late.cycle, first.cycle + late.skipped + 1);
    }

    #[test]
    fn tickers_on_one_grid_keep_their_phase_whenever_they_start() {
        let (p, phase) = (1_000_000, 500_000);
        let mut a = RealTicker::on_grid(p, phase);
        std::thread::sleep(std::time::Duration::from_micros(1_337));
        let mut b = RealTicker::on_grid(p, phase);
        let mut c = RealTicker::on_grid(p, 0);
        let (ta, tb, tc) = (a.wait(), b.wait(), c.wait());
        for t in [ta, tb] {
            assert_eq!(t.deadline_ns % p, phase, "{t:?}");
        }
        assert_eq!(tc.deadline_ns % p, 0);
        assert!(tb.deadline_ns > ta.deadline_ns);
    }
}
