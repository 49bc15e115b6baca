//! rtcd-bridge: rtcd's services between one host's iceoryx2 and Zenoh, for a hardware-in-the-loop
//! bench whose plant runs on another box and for a supervisor that watches a cell from another
//! host. The daemon does not link Zenoh; the bridge is a process of its own beside it.
//!
//! - [`config`]: the routes (which service, which way, which key), endpoints, stamping.
//! - [`envelope`]: what travels with each message and how an arrival is checked.
//! - [`stamps`]: the clock domain of a relayed stamp.
//! - [`route`]: one forwarding thread per route.
//! - [`status`]: the daemon's status to and from another host.
//! - [`session`]: the Zenoh session (peer, explicit endpoints, no scouting).
//! - [`bridge`]: the running bridge.

pub mod bridge;
pub mod config;
pub mod envelope;
pub mod error;
pub mod route;
pub mod session;
pub mod stamps;
pub mod status;
