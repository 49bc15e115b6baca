//! Whether a simulated plant keeps up with wall time.
//!
//! A simulated plant integrates its physics to each wake-up however late the wake-up is: the
//! world a controller serves does not pause when a computer is late. What it cannot do is
//! integrate faster than its physics costs. [`KeepUp`] watches the cost of each stretch of
//! simulated time against the stretch itself, in windows of one simulated second; a window
//! whose cost is above its length is behind, and [`SUSTAINED_WINDOWS`] of them in a row mean the
//! simulation cannot keep up: the plant says so at once and its run is not valid.

/// A window of simulated time, ns.
pub const WINDOW_NS: u64 = 1_000_000_000;

/// Behind windows in a row that make a simulation unable to keep up.
pub const SUSTAINED_WINDOWS: u32 = 2;

/// Cost of the simulation against the simulated time it produced. Pure: the caller measures.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct KeepUp {
    window_sim_ns: u64,
    window_cost_ns: u64,
    behind_in_a_row: u32,
    /// Windows whose cost exceeded their simulated length.
    pub behind_windows: u64,
    /// Set once the simulation was behind for [`SUSTAINED_WINDOWS`] windows in a row.
    pub cannot_keep_up: bool,
    /// The worst window's cost per simulated second.
    pub worst_cost_ratio: f64,
}

/// What one [`KeepUp::add`] concluded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Still within its means, or not yet known.
    Keeping,
    /// This window made it sustained: the first time only (say so now).
    JustFellBehind { cost_ratio: f64 },
}

impl KeepUp {
    /// Adds `simulated_ns` of physics that took `cost_ns` of wall time.
    pub fn add(&mut self, simulated_ns: u64, cost_ns: u64) -> Verdict {
        self.window_sim_ns += simulated_ns;
        self.window_cost_ns += cost_ns;
        if self.window_sim_ns < WINDOW_NS {
            return Verdict::Keeping;
        }
        let ratio = self.window_cost_ns as f64 / self.window_sim_ns as f64;
        self.worst_cost_ratio = self.worst_cost_ratio.max(ratio);
        self.window_sim_ns = 0;
        self.window_cost_ns = 0;
        if ratio > 1.0 {
            self.behind_windows += 1;
            self.behind_in_a_row += 1;
        } else {
            self.behind_in_a_row = 0;
        }
        if self.behind_in_a_row >= SUSTAINED_WINDOWS && !self.cannot_keep_up {
            self.cannot_keep_up = true;
            return Verdict::JustFellBehind { cost_ratio: ratio };
        }
        Verdict::Keeping
    }
}

/// How far a plant whose physics advances in whole periods must integrate at a tick: from
/// `physics_ns` up to the tick's deadline `deadline_ns`, at most `max_periods` this tick (a
/// long stall is caught up over a few ticks, each of bounded cost). Returns the periods to
/// integrate now and those still owed after them.
pub fn periods_due(
    physics_ns: u64,
    deadline_ns: u64,
    period_ns: u64,
    max_periods: u64,
) -> (u64, u64) {
    let due = deadline_ns.saturating_sub(physics_ns) / period_ns.max(1);
    let now = due.min(max_periods);
    (now, due - now)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_cheap_simulation_keeps_up_and_a_dear_one_is_caught_after_two_windows() {
        let mut k = KeepUp::default();
        for _ in 0..5_000 {
            assert_eq!(k.add(MS, MS / 10), Verdict::Keeping);
        }
        assert!(!k.cannot_keep_up);
        assert!((k.worst_cost_ratio - 0.1).abs() < 1e-9);
        // Each millisecond now costs 1.5 ms: the first behind window is not yet sustained.
        let mut said = Vec::new();
        for i in 0..3_000 {
            if let Verdict::JustFellBehind { cost_ratio } = k.add(MS, 3 * MS / 2) {
                said.push((i, cost_ratio));
            }
        }
        assert_eq!(said.len(), 1, "said once: {said:?}");
        assert_eq!(said[0].0, 1_999, "at the end of the second behind window");
        assert!((said[0].1 - 1.5).abs() < 1e-9);
        assert!(k.cannot_keep_up);
        assert_eq!(k.behind_windows, 3);
    }

    #[test]
    fn one_slow_window_between_good_ones_is_not_sustained() {
        let mut k = KeepUp::default();
        for w in 0..6 {
            let cost = if w % 2 == 0 { 2 * MS } else { MS / 2 };
            for _ in 0..1_000 {
                k.add(MS, cost);
            }
        }
        assert!(!k.cannot_keep_up);
        assert_eq!(k.behind_windows, 3);
    }

    #[test]
    fn a_stall_is_integrated_to_the_deadline_in_bounded_pieces() {
        // On time: one period.
        assert_eq!(periods_due(10 * MS, 11 * MS, MS, 200), (1, 0));
        // Physics already at the deadline (the period was integrated ahead): nothing.
        assert_eq!(periods_due(11 * MS, 11 * MS, MS, 200), (0, 0));
        // After a 50 ms stall: all of it now.
        assert_eq!(periods_due(10 * MS, 60 * MS, MS, 200), (50, 0));
        // After a 1 s stall: 200 now, the rest owed.
        assert_eq!(periods_due(0, 1_000 * MS, MS, 200), (200, 800));
        // A clock that went backwards (it does not, but the sum must not wrap).
        assert_eq!(periods_due(5 * MS, MS, MS, 200), (0, 0));
    }
}
