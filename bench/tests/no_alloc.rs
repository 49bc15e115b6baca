//! The cycle path allocates nothing: a counting global allocator watches 10,000 lockstep cycles
//! of the conveyor task (read -> control -> safety -> publish, the drive and the plant, the
//! telemetry push, a reload and a stop on the way) after a warm-up, and must see zero. The
//! example configuration has the sonar on, so the window also holds 250 pings rendered by the
//! simulated array and located by the sonar task's beam former, with the protective-zone check.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use rtcd::config::Config;
use rtcd::lifecycle::State;
use rtcd::tasks::conveyor::ConveyorParams;
use rtcd::tasks::Task;
use rtcd_bench::config::World;
use rtcd_bench::lockstep::conveyor::ConveyorLockstep;

struct Counting;

thread_local! {
    // Per thread, so that tests running in parallel (and the harness) cannot disturb the figure.
    static WATCHING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    if WATCHING.with(|w| w.get()) {
        ALLOCS.with(|n| n.set(n.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        count();
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn watched<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = ALLOCS.with(|n| n.get());
    WATCHING.with(|w| w.set(true));
    let r = f();
    WATCHING.with(|w| w.set(false));
    (r, ALLOCS.with(|n| n.get()) - before)
}

#[test]
fn the_counter_sees_an_allocation() {
    // The instrument itself must be able to fail.
    let (_, n) = watched(|| std::hint::black_box(vec![1u8; 64]));
    assert!(n >= 1);
}

#[test]
fn ten_thousand_lockstep_cycles_allocate_nothing_after_warm_up() {
    let cfg = Config::parse(rtcd::config::EXAMPLE).unwrap();
    assert!(
        cfg.sonar.enabled,
        "the window is meant to include the sonar"
    );
    assert_eq!(
        cfg.conveyor.control.law,
        rtcd::config::ConveyorLaw::Ptos,
        "the window is meant to run the catch-up law"
    );
    let mut ls = ConveyorLockstep::new(&cfg, &World::default(), 1 << 15).unwrap();
    let mut telemetry = ls.take_telemetry().unwrap();
    // Warm-up: start-up, Init -> Ready -> Active, the first workpiece.
    ls.run(1_000);
    assert_eq!(ls.task.state(), State::Active);
    let mut reloaded = ConveyorParams::from_config(&cfg).unwrap();
    reloaded.control.kp_v_per_m *= 1.1;
    assert!(ls.reload(reloaded));
    let ((), n) = watched(|| {
        // 10,000 cycles through tracking, returning and waiting, with a reload applied on the way.
        ls.run(10_000);
    });
    assert_eq!(n, 0, "{n} allocations in 10,000 cycles");
    let ((), n) = watched(|| {
        ls.request_stop();
        ls.run(100);
    });
    assert_eq!(n, 0, "{n} allocations in SafeStop and Shutdown");
    assert_eq!(ls.task.state(), State::Shutdown);
    let mut records = 0;
    while telemetry.pop().is_some() {
        records += 1;
    }
    assert_eq!(records, 11_000 + 11);
    println!("allocations per cycle: 0 over 10,000 cycles");
}

#[test]
fn the_hinf_law_allocates_nothing_either() {
    let cfg = Config::parse("[conveyor.control]\nlaw = \"hinf\"\n").unwrap();
    let mut ls = ConveyorLockstep::new(&cfg, &World::default(), 1 << 13).unwrap();
    let mut telemetry = ls.take_telemetry().unwrap();
    ls.run(1_000);
    assert_eq!(ls.task.state(), State::Active);
    let ((), n) = watched(|| ls.run(4_000));
    assert_eq!(
        n, 0,
        "{n} allocations in 4,000 cycles of the H-infinity law"
    );
    while telemetry.pop().is_some() {}
}

#[test]
fn srms_lockstep_cycles_allocate_nothing_after_warm_up() {
    use rtcd::tasks::srms::{mode, SrmsTaskParams};
    use rtcd_bench::lockstep::srms::SrmsLockstep;
    use rtcd_sim::sonar::Reflector;
    let mut table: toml::Table = rtcd::config::EXAMPLE.parse().unwrap();
    table["srms"]
        .as_table_mut()
        .unwrap()
        .insert("enabled".into(), toml::Value::Boolean(true));
    let cfg = Config::parse(&toml::to_string(&table).unwrap()).unwrap();
    assert!(cfg.srms.enabled);
    assert!(cfg.sonar.enabled && cfg.srms.protective_zone.enabled);
    let mut ls = SrmsLockstep::new(&cfg, &World::default(), 1 << 13).unwrap();
    let mut telemetry = ls.take_telemetry().unwrap();
    ls.run(100);
    assert_eq!(ls.task.state(), State::Active);
    let mut reloaded = SrmsTaskParams::from_config(&cfg).unwrap();
    reloaded.limits.torque_limit_nm *= 0.9;
    assert!(ls.reload(reloaded));
    // The manoeuvre (mu-tip law, limits, the implicit-midpoint arm and its drives' rate loop,
    // pings located every 40 cycles) with a reload on the way.
    let ((), n) = watched(|| ls.run(1_000));
    assert_eq!(n, 0, "{n} allocations in 1,000 SRMS cycles");
    while telemetry.pop().is_some() {}
    // The protective stop and the resume.
    ls.sim.set_intruders(&[Reflector {
        range_m: 1.0,
        bearing_rad: 0.0,
        strength: 200.0,
    }]);
    let ((), n) = watched(|| ls.run(500));
    assert_eq!(n, 0, "{n} allocations in the protective stop");
    assert_eq!(ls.task.mode(), mode::PROTECTIVE_STOP);
    while telemetry.pop().is_some() {}
    ls.sim.set_intruders(&[]);
    let ((), n) = watched(|| {
        ls.run(1_500);
        ls.request_stop();
        ls.run(50);
    });
    assert_eq!(n, 0, "{n} allocations in the resume, SafeStop and Shutdown");
    assert_eq!(ls.task.state(), State::Shutdown);
    assert_eq!(ls.sim.step_errors, 0);
    println!("SRMS allocations per cycle: 0 over 3,050 cycles");
}

#[test]
fn lying_sensors_and_their_detection_allocate_nothing() {
    let text = "[conveyor.faults]\nkinds = [\"nan\", \"infinity\", \"out-of-range\", \"jump\", \"frozen\", \"stuck-sequence\"]\nstart_s = 1.0\nevery_s = 0.25\nduration_ms = 20.0\n";
    let cfg = Config::parse("").unwrap();
    let mut ls = ConveyorLockstep::new(&cfg, &World::parse(text).unwrap(), 1 << 14).unwrap();
    let mut telemetry = ls.take_telemetry().unwrap();
    ls.run(900);
    let ((), n) = watched(|| ls.run(6_000));
    assert_eq!(n, 0, "{n} allocations in 6,000 cycles with lying sensors");
    assert!(
        ls.sim.faults.injected().iter().all(|&k| k >= 3),
        "every kind lied in the window: {:?}",
        ls.sim.faults.injected()
    );
    let mut faulted = 0;
    while let Some(r) = telemetry.pop() {
        faulted += (r.fault != 0) as u64;
    }
    assert!(faulted > 0);
}

/// The sonar's per-ping path in a real channel allocates nothing: the simulated array over a
/// reflecting ground with a side wall, ambient noise and drifting air renders each ping (the
/// noise-free part again every ping, as the temperature moves), and the sonar task's beam
/// former locates it with that ping's measured temperature, multipath rule included.
#[test]
fn sonar_pings_over_ground_in_drifting_air_allocate_nothing() {
    use rtcd::tasks::sonar::Locator;
    use rtcd_hal::wire::SonarDetections;
    use rtcd_sim::sonar::{Reflector, Scene, SonarConfig, SonarSim, Surface};
    let mut sim = SonarSim::new(SonarConfig {
        surfaces: vec![Surface::ground(0.3, 0.5), Surface::side_wall(-1.5, 0.7)],
        ambient_noise_rms_lsb: 2.0,
        temperature_drift_c: 3.0,
        temperature_drift_period_s: 4.0,
        ..SonarConfig::default()
    })
    .unwrap();
    let scene = Scene {
        reflectors: vec![
            Reflector {
                range_m: 2.0,
                bearing_rad: 0.5,
                strength: 400.0,
            },
            Reflector {
                range_m: 3.1,
                bearing_rad: -0.3,
                strength: 900.0,
            },
        ],
    };
    let mut locator = Locator::new().unwrap();
    let mut frame = vec![0i16; sim.frame_len()];
    let mut msg = SonarDetections::default();
    let mut ping = |ping: u64, sim: &mut SonarSim, locator: &mut Locator| {
        let air_c = sim
            .render(&scene, ping, &mut frame)
            .unwrap()
            .measured_air_temperature_c;
        locator.locate(ping, ping, air_c, &frame, &mut msg).unwrap();
        (air_c, msg.n)
    };
    ping(0, &mut sim, &mut locator);
    let ((found, first_c, last_c), n) = watched(|| {
        let (mut found, mut first_c, mut last_c) = (0u32, f64::NAN, f64::NAN);
        for p in 1..=20 {
            let (air_c, k) = ping(p, &mut sim, &mut locator);
            found += k;
            if p == 1 {
                first_c = air_c;
            }
            last_c = air_c;
        }
        (found, first_c, last_c)
    });
    assert_eq!(n, 0, "{n} allocations in 20 pings");
    assert!(found > 0, "the pings must find their echoes");
    assert!(
        (last_c - first_c).abs() > 0.5,
        "the air must have moved: {first_c} -> {last_c} C"
    );
}
