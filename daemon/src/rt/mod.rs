//! Real-time set-up and the ticker.
//!
//! - [`setup`]: mlockall, SCHED_FIFO priority and CPU affinity (through thread-priority and
//!   sched_setaffinity), a pre-faulted stack; under policy `warn` whatever fails is reported and
//!   the daemon goes on, under `strict` it refuses to start.
//! - [`ticker`]: absolute deadlines on CLOCK_MONOTONIC with clock_nanosleep(TIMER_ABSTIME), or a
//!   virtual clock advanced in lockstep. Overruns are counted; a late cycle skips to the next period
//!   boundary and never bursts to catch up.

pub mod setup;
pub mod ticker;
