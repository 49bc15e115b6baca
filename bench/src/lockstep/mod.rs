//! Lockstep runs: a daemon task against its simulated plant and drive in one thread, on a
//! virtual clock, through the in-process mailboxes (`rtcd_hal::inproc`) instead of shared memory:
//! deterministic, no sleeping, faster than real time. The task code is the daemon's own; only
//! the ports and the clock differ. One [`harness::Lockstep`] for every plant ([`conveyor`]: the
//! cell, [`srms`]: the arm); [`sonar`] renders and locates pings for the guarded tasks; [`audit`]
//! checks every command a simulated drive received.

pub mod audit;
pub mod conveyor;
pub mod harness;

pub mod sonar;
pub mod srms;

use rtcd::config::Config;

use crate::config::World;

/// `rtcd-bench lockstep`: runs `seconds` of virtual time of each plant asked for (`plant`:
/// "conveyor" or "srms"; none: the conveyor, then the SRMS when it is enabled), prints each
/// summary and the speed. Without `seconds`: 10 s of the conveyor, the whole SRMS manoeuvre and
/// 2 s of holding.
pub fn cli(
    seconds: Option<f64>,
    json: bool,
    config: Option<&std::path::Path>,
    world: Option<&std::path::Path>,
    trace_dir: Option<&std::path::Path>,
    plant: Option<&str>,
) -> i32 {
    use rtcd::process::{EXIT_CANTCREAT, EXIT_CONFIG};

    let cfg = match config {
        Some(p) => Config::load(p),
        None => Config::parse(rtcd::config::EXAMPLE),
    };
    let (cfg, world) = match cfg.and_then(|c| Ok((c, World::load_or_example(world)?))) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rtcd-bench lockstep: {e}");
            return EXIT_CONFIG;
        }
    };
    if let Some(seconds) = seconds {
        if !(seconds.is_finite() && seconds > 0.0 && seconds <= 1e6) {
            eprintln!("rtcd-bench lockstep: --seconds {seconds}: must be above 0 and at most 1e6");
            return EXIT_CONFIG;
        }
    }
    if let Some(d) = trace_dir {
        if let Err(e) = std::fs::create_dir_all(d) {
            eprintln!("rtcd-bench lockstep: {}: {e}", d.display());
            return EXIT_CANTCREAT;
        }
    }
    let (conveyor, srms) = match plant {
        None => (true, cfg.srms.enabled),
        Some("conveyor") => (true, false),
        Some("srms") => (false, true),
        Some(other) => {
            eprintln!("rtcd-bench lockstep: --plant {other}: must be 'conveyor' or 'srms'");
            return EXIT_CONFIG;
        }
    };
    if conveyor {
        let code = conveyor::cli(&cfg, &world, seconds.unwrap_or(10.0), json, trace_dir);
        if code != 0 {
            return code;
        }
    }
    if srms {
        let s = seconds.unwrap_or(cfg.srms.control.t_final_s + 2.0);
        return srms::cli(&cfg, &world, s, json, trace_dir);
    }
    0
}
