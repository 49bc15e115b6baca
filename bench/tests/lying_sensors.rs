//! Lying sensors, in lockstep: the simulated sensors take every fault mode of
//! the world's `[*.faults]` in turn (NaN, infinity, out of range, a jump, a frozen reading, a stuck
//! sequence number), episode after episode, and
//!
//! - no command the drive receives is non-finite or beyond the limit (checked at the drive, by
//!   the simulation, not by the task that is under test);
//! - each episode is detected and reported exactly once, with the kind it is.
//!
//! The conveyor's sensors lie in 0.9 s episodes every 2 s over 2.4 million cycles: more than a
//! million lying samples (`RTCD_LYING_CYCLES` changes the length); the SRMS arm's once of each
//! kind while it holds its pose.

use rtcd::config::Config;
use rtcd::lifecycle::State;
use rtcd::ring::Consumer;
use rtcd::safety::Fault;
use rtcd::tasks::Task;
use rtcd::telemetry::summary::SummaryBuilder;
use rtcd::telemetry::Record;
use rtcd_bench::config::World;
use rtcd_bench::lockstep::conveyor::ConveyorLockstep;
use rtcd_bench::lockstep::srms::SrmsLockstep;
use rtcd_bench::sensor_faults::SensorFaultKind;

fn faulted(plant: &str, every_s: f64, duration_ms: f64, extra: &str) -> (Config, World) {
    let world = format!(
        "[{plant}.faults]\nkinds = [\"nan\", \"infinity\", \"out-of-range\", \"jump\", \"frozen\", \"stuck-sequence\"]\nstart_s = 1.0\nevery_s = {every_s}\nduration_ms = {duration_ms}\n"
    );
    (Config::parse(extra).unwrap(), World::parse(&world).unwrap())
}

/// What the run's faults should have been reported as: one episode per injected episode, by
/// the safety layer's kind.
fn expected(injected: [u64; 6]) -> Vec<(String, u64)> {
    let mut by_fault = [0u64; Fault::MAX_CODE + 1];
    for k in SensorFaultKind::ALL {
        by_fault[k.detected_as() as usize] += injected[k as usize];
    }
    Fault::ALL
        .iter()
        .map(|f| (f.as_str().to_string(), by_fault[*f as usize]))
        .filter(|(_, n)| *n > 0)
        .collect()
}

/// Drains the ring into the summary; counts the one-time fault reports and the Active cycles.
struct Watch {
    summary: SummaryBuilder,
    reports: u64,
    active: u64,
}

impl Watch {
    fn new(plant: &str, period_ns: u64) -> Self {
        Watch {
            summary: SummaryBuilder::new(plant, period_ns, 0.5e-3),
            reports: 0,
            active: 0,
        }
    }

    fn drain(&mut self, c: &mut Consumer<Record>) {
        while let Some(r) = c.pop() {
            self.summary.add(&r);
            if self.summary.take_new_fault().is_some() {
                self.reports += 1;
            }
            self.active += (r.state == State::Active as u8) as u64;
        }
    }
}

#[test]
fn a_million_lying_conveyor_samples_publish_nothing_unsafe_and_each_fault_is_reported_once() {
    let cycles: u64 = std::env::var("RTCD_LYING_CYCLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2_400_000);
    // The conveyor alone: the sonar's pings (a 467 KB frame rendered and located every 40
    // cycles) would make a million cycles take a minute instead of seconds.
    // Episodes of 0.9 s every 2 s: the 1.1 s between them is more than the 1 s that separates
    // two episodes of one kind in the report (NaN and infinity are both "non-finite").
    let (cfg, world) = faulted("conveyor", 2.0, 900.0, "[sonar]\nenabled = false\n");
    let mut ls = ConveyorLockstep::new(&cfg, &world, 1 << 15).unwrap();
    let mut c = ls.take_telemetry().unwrap();
    let mut w = Watch::new("conveyor", cfg.conveyor.task.period_ns());
    let t0 = std::time::Instant::now();
    let mut left = cycles;
    while left > 0 {
        let n = left.min(16_384);
        ls.run(n);
        left -= n;
        w.drain(&mut c);
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let injected = ls.sim.faults.injected();
    let audit = ls.sim.audit;
    let lying = ls.sim.faults.lying_samples();
    let s = w.summary.finish();
    println!(
        "conveyor: {cycles} cycles in {wall_s:.1} s; {lying} lying samples in episodes {:?}; reported {:?}; commands {} (unsafe {}, largest |u| {:.3} V); Active {:.1} % of cycles",
        ls.sim.faults.injected_named(),
        s.faults,
        audit.commands,
        audit.unsafe_commands(),
        audit.max_abs,
        100.0 * w.active as f64 / cycles as f64
    );
    assert_eq!(s.cycles, cycles, "every cycle was recorded");
    assert!(
        injected.iter().all(|&n| n > 0),
        "every kind was injected: {injected:?}"
    );
    if cycles >= 2_400_000 {
        assert!(lying >= 1_000_000, "{lying} lying samples");
    }
    assert!(audit.commands > cycles * 9 / 10, "{audit:?}");
    assert_eq!(audit.unsafe_commands(), 0, "{audit:?}");
    assert!(audit.max_abs <= cfg.conveyor.limits.voltage_limit_v);
    assert_eq!(s.faults, expected(injected), "each episode once, by kind");
    assert_eq!(
        w.reports,
        injected.iter().sum::<u64>(),
        "one report an episode"
    );
    // The plant recovers from each episode: it is driven between them (0.6 s of each 1.1 s
    // after the 0.5 s re-arm).
    assert!(
        w.active > cycles / 5,
        "Active {} of {cycles} cycles",
        w.active
    );
}

#[test]
fn the_srms_arm_detects_each_lie_once_and_its_brakes_hold_it() {
    // The arm holds its pose (no manoeuvre: the 1 kHz sampled law's transient is not
    // under test here). Frozen readings are left out: a frozen reading of an arm at rest is a
    // still arm; `FrozenWatch` flags one whose rates say it moves (its unit test).
    let text = "[srms]\nenabled = true\n[srms.control]\ntheta_final_rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n";
    let world = "[srms.faults]\nkinds = [\"nan\", \"infinity\", \"out-of-range\", \"jump\", \"stuck-sequence\"]\nstart_s = 1.0\nevery_s = 2.0\nduration_ms = 20.0\n";
    let cfg = Config::parse(text).unwrap();
    let mut ls = SrmsLockstep::new(&cfg, &World::parse(world).unwrap(), 1 << 15).unwrap();
    let mut c = ls.take_telemetry().unwrap();
    let mut w = Watch::new("srms", cfg.srms.task.period_ns());
    for _ in 0..11 {
        ls.run(1_000);
        w.drain(&mut c);
    }
    let injected = ls.sim.faults.injected();
    let audit = ls.sim.audit;
    let s = w.summary.finish();
    println!(
        "srms: episodes injected {:?}; reported {:?}; commands {} (unsafe {}); Active {} of 11000 cycles; joint rate now {:.2e} rad/s",
        ls.sim.faults.injected_named(),
        s.faults,
        audit.commands,
        audit.unsafe_commands(),
        w.active,
        ls.sim.arm.joint_rate_max()
    );
    assert_eq!(injected, [1, 1, 1, 1, 0, 1], "one episode of each kind");
    assert_eq!(audit.unsafe_commands(), 0, "{audit:?}");
    assert!(audit.commands > 10_000, "{audit:?}");
    assert_eq!(s.faults, expected(injected), "each episode once, by kind");
    assert_eq!(w.reports, 5);
    // Re-armed after each episode: the last one ended at 9.02 s, re-armed 0.5 s later.
    assert_eq!(ls.task.state(), State::Active);
    assert!(ls.sim.arm.joint_rate_max() < 1e-3, "the arm holds still");
    assert_eq!(ls.sim.step_errors, 0);
}
