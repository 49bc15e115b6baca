//! `rtcd check-machine`: does this PC meet the configured plants' timing budgets?
//!
//! For each servo rate of the enabled plants a thread at the task's SCHED_FIFO priority sleeps to
//! absolute deadlines, as the daemon's ticker does, and its wake-up latency is recorded
//! ([`wakeup`]); cyclictest runs beside it when installed. What the kernel says about real-time
//! fitness is read from /proc and /sys ([`probe`]).
//!
//! The budgets come from the configuration: a sensor sample is stale after
//! `stale_after_periods` periods, the drive latches after `freshness_periods`, and a drive is
//! missing after `actuator_timeout_ms`. A sample is late when the plant's wake-up is late, and the
//! daemon looks at its own wake-up, so a budget covers the machine when
//! `budget > period + measured`: with the measured p99.9 it covers normal operation, with the
//! maximum the worst seen.

pub mod probe;
pub mod wakeup;
