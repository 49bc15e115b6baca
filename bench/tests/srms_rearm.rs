//! A re-arm of the SRMS arm after a SafeStop, in lockstep: at t = 4.9 s the sensors go silent
//! for 10 ms, the plant stops, the brakes engage, and 0.5 s later the plant is re-armed. The
//! law's torque is blended in over `stop_ramp_s` (a step of the feedback torque at the re-arm
//! spun the wrist joints past their rate limit within milliseconds) and the rest of the
//! manoeuvre is planned from where the arm is and how fast it moves.

use rtcd::config::Config;
use rtcd::lifecycle::State;
use rtcd::tasks::Task;
use rtcd_bench::config::World;
use rtcd_bench::lockstep::srms::SrmsLockstep;

#[test]
fn a_re_arm_far_from_the_reference_resumes_without_a_fault() {
    let cfg = Config::parse("[srms]\nenabled = true\n[sonar]\nenabled = false\n").unwrap();
    let mut ls = SrmsLockstep::new(&cfg, &World::default(), 1 << 15).unwrap();
    let mut c = ls.take_telemetry().unwrap();
    ls.run(4_900);
    while c.pop().is_some() {}
    ls.sim.mute_sensors = true;
    ls.run(10);
    ls.sim.mute_sensors = false;
    let (mut faults, mut stops, mut rearms, mut last) = (0, 0, 0, State::Active as u8);
    let mut peak_rate = 0.0f64;
    for _ in 0..25 {
        ls.run(100);
        peak_rate = peak_rate.max(ls.sim.arm.joint_rate_max());
        while let Some(r) = c.pop() {
            faults += (r.fault != 0) as u32;
            stops += (r.state == State::SafeStop as u8 && last != r.state) as u32;
            rearms += (r.state == State::Active as u8 && last == State::SafeStop as u8) as u32;
            last = r.state;
        }
    }
    println!(
        "re-arm at 5.4 s: {stops} SafeStop(s), {rearms} re-arm(s), {faults} faulted cycles, peak joint rate {peak_rate:.2} rad/s over 2.5 s"
    );
    assert_eq!(
        (stops, rearms),
        (1, 1),
        "stopped once (the silence), re-armed once"
    );
    assert_eq!(faults, 0);
    assert_eq!(ls.task.state(), State::Active);
    assert!(ls.task.progress_s() > 5.5, "the manoeuvre goes on");
    assert_eq!(ls.sim.step_errors, 0);
}
