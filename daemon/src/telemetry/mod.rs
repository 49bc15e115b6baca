//! Telemetry: one fixed-size [`Record`] a cycle into a preallocated lock-free ring; a non-RT
//! thread ([`writer`]) turns them into a CSV trace and the run's figures, and counts what the ring
//! had to drop.
//!
//! CSV rather than MCAP: one flat row a cycle with fixed columns is read by every tool at hand
//! (a spreadsheet, pandas, gnuplot, `rtcd-lab report`) and needs no schema registry or extra
//! dependency; the trace is written off the cycle path, so its cost does not touch the loop.

pub mod error;
pub mod record;
pub mod run_dir;
pub mod sonar_trace;
pub mod summary;
pub mod trace_file;
pub mod writer;

pub use error::TraceError;
pub use record::Record;
