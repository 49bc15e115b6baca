//! Whether a demo run did its job: the verdict its summary, `--json` and exit status give.
//!
//! A run is clean only if every enabled plant did what it was there for and nothing was lost:
//! the SRMS arm completed its manoeuvre and tracked it within [`TRACKING_TOLERANCE`] of the
//! same manoeuvre in lockstep; every conveyor workpiece settled; no plant left Active but for
//! the final stop request; no command went missing and no trace record was dropped; every
//! simulated plant kept up with wall time; every process exited 0. Anything else is not clean,
//! with one line per plant saying why.

use serde::Serialize;

/// The real-time run's E_t rho may be at most this many times the lockstep run's.
pub const TRACKING_TOLERANCE: f64 = 1.5;

/// What one plant's run came to, as the demo read it from the processes' files.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlantFacts {
    pub plant: String,
    /// SafeStops by cause (the summary's `safe_stop_causes`).
    pub safe_stop_causes: Vec<(String, u64)>,
    /// Commands the daemon sent (law and safe), the drive received, and saw missing.
    pub commands_sent: u64,
    pub commands_received: u64,
    pub commands_lost: u64,
    /// Commands the drive refused as invalid or clamped to its own limit: unsafe commands that
    /// reached it (not those of an old arming epoch, which the latch protocol refuses).
    pub drive_invalid: u64,
    pub drive_clamped: u64,
    /// The simulated plant kept up with wall time.
    pub kept_up: bool,
    /// Conveyor: each workpiece's settling (None: never), and whether the run ended on it.
    pub tracks: Vec<(Option<f64>, bool)>,
    /// SRMS: how far the manoeuvre got, its length, E_t rho in real time and in lockstep.
    pub manoeuvre: Option<Manoeuvre>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Manoeuvre {
    pub reached_s: f64,
    pub t_final_s: f64,
    pub e_t_rho: Option<f64>,
    pub e_t_rho_lockstep: Option<f64>,
}

/// One reason a run was not clean.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Reason {
    /// The plant, or "run" for what concerns the whole run (a process's exit).
    pub plant: String,
    pub reason: String,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    pub clean: bool,
    pub reasons: Vec<Reason>,
}

/// The SafeStop cause of the demo's own stop at the end.
const FINAL_STOP: &str = "stop requested";

/// Judges a run from its plants, its processes' exit codes (None: killed or never exited) and
/// the trace records the daemon had to drop (one count for all its plants' traces).
pub fn judge(
    plants: &[PlantFacts],
    exits: &[(&str, Option<i32>)],
    trace_records_dropped: u64,
) -> Verdict {
    let mut reasons = Vec::new();
    let mut say = |plant: &str, reason: String| {
        reasons.push(Reason {
            plant: plant.to_string(),
            reason,
        })
    };
    for p in plants {
        let name = p.plant.as_str();
        let stops: Vec<String> = p
            .safe_stop_causes
            .iter()
            .filter(|(cause, n)| cause != FINAL_STOP && *n > 0)
            .map(|(cause, n)| format!("{cause} x{n}"))
            .collect();
        if !stops.is_empty() {
            say(
                name,
                format!("SafeStops during the run: {}", stops.join(", ")),
            );
        }
        if p.commands_lost > 0 || p.commands_sent != p.commands_received {
            say(
                name,
                format!(
                    "commands lost: sent {}, the drive received {}, saw {} missing",
                    p.commands_sent, p.commands_received, p.commands_lost
                ),
            );
        }
        if p.drive_invalid > 0 || p.drive_clamped > 0 {
            say(
                name,
                format!(
                    "unsafe commands at the drive: {} invalid, {} clamped to its limit",
                    p.drive_invalid, p.drive_clamped
                ),
            );
        }
        if !p.kept_up {
            say(
                name,
                "the simulated plant could not keep up with wall time: its physics fell behind"
                    .into(),
            );
        }
        let unsettled: Vec<String> = p
            .tracks
            .iter()
            .enumerate()
            .filter(|(_, (settling, open_at_end))| settling.is_none() && !open_at_end)
            .map(|(i, _)| (i + 1).to_string())
            .collect();
        if !unsettled.is_empty() {
            say(
                name,
                format!("workpiece {} never settled", unsettled.join(", ")),
            );
        }
        if let Some(m) = p.manoeuvre {
            if m.reached_s < m.t_final_s {
                say(
                    name,
                    format!(
                        "manoeuvre unfinished: reached {:.1} of {:.1} s",
                        m.reached_s, m.t_final_s
                    ),
                );
            } else {
                match (m.e_t_rho, m.e_t_rho_lockstep) {
                    (Some(rt), Some(lock)) if rt.is_finite() && lock > 0.0 => {
                        if rt > TRACKING_TOLERANCE * lock {
                            say(
                                name,
                                format!(
                                    "tracking: E_t rho {rt:.2e} is x{:.2} of lockstep's {lock:.2e} (at most x{TRACKING_TOLERANCE})",
                                    rt / lock
                                ),
                            );
                        }
                    }
                    _ => say(name, "tracking: E_t rho not measured".into()),
                }
            }
        }
    }
    if trace_records_dropped > 0 {
        say(
            "run",
            format!("{trace_records_dropped} trace records dropped"),
        );
    }
    for (process, code) in exits {
        match code {
            Some(0) => {}
            Some(c) => say("run", format!("{process} exited {c}")),
            None => say("run", format!("{process} did not exit by itself (killed)")),
        }
    }
    Verdict {
        clean: reasons.is_empty(),
        reasons,
    }
}

/// A plant's SafeStops from one timing cause, beside the machine's own worst wake-ups in the same
/// run (cyclictest on the daemon's CPU and on the simulated hardware's): a SafeStop whose budget
/// the worst wake-up on its path exceeds is one the machine's tails explain. The path of stale
/// sensors is the plant's (a daemon that wakes late still reads the newest sample); that of a
/// latched or missing drive crosses the daemon's CPU and the drive's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimingStop {
    pub plant: String,
    pub cause: String,
    pub count: u64,
    /// How late the cause's message may be before the SafeStop, us.
    pub budget_us: f64,
    /// cyclictest's worst wake-up on the daemon's CPU, us.
    pub cyclictest_max_us: f64,
    /// cyclictest's worst wake-up on the CPUs of the simulated plant and drives, us; None when
    /// they were not apart from the daemon's or not measured.
    pub hardware_cyclictest_max_us: Option<f64>,
    pub explained_by_the_machine: bool,
}

impl TimingStop {
    /// The worst wake-up measured on the cause's path, us.
    pub fn path_max_us(&self) -> f64 {
        use rtcd::lifecycle::StopCause as C;
        match self.hardware_cyclictest_max_us {
            Some(h) if self.cause == C::StaleSensors.as_str() => h,
            Some(h) => h.max(self.cyclictest_max_us),
            None => self.cyclictest_max_us,
        }
    }
}

/// A plant's timing budgets: its period and the periods or time each timing cause allows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingBudgets {
    pub period_us: f64,
    pub stale_after_periods: u32,
    pub freshness_periods: u32,
    pub actuator_timeout_ms: u32,
}

impl TimingBudgets {
    /// The budget of a SafeStop cause, us (None: not a timing cause).
    pub fn of(&self, cause: &str) -> Option<f64> {
        use rtcd::lifecycle::StopCause as C;
        if cause == C::StaleSensors.as_str() {
            Some(self.stale_after_periods as f64 * self.period_us)
        } else if cause == C::ActuatorLatched.as_str() {
            Some(self.freshness_periods as f64 * self.period_us)
        } else if cause == C::ActuatorMissing.as_str() {
            Some(self.actuator_timeout_ms as f64 * 1e3)
        } else {
            None
        }
    }
}

/// Each timing cause among `causes`, with whether the machine's worst wake-up on its path
/// explains it: `daemon_max_us` on the daemon's CPU, `hardware_max_us` on the simulated
/// hardware's when it runs apart.
pub fn timing_stops(
    plant: &str,
    causes: &[(String, u64)],
    budgets: &TimingBudgets,
    daemon_max_us: f64,
    hardware_max_us: Option<f64>,
) -> Vec<TimingStop> {
    causes
        .iter()
        .filter_map(|(cause, count)| {
            let budget_us = budgets.of(cause)?;
            let mut stop = TimingStop {
                plant: plant.to_string(),
                cause: cause.clone(),
                count: *count,
                budget_us,
                cyclictest_max_us: daemon_max_us,
                hardware_cyclictest_max_us: hardware_max_us,
                explained_by_the_machine: false,
            };
            stop.explained_by_the_machine = stop.path_max_us() > budget_us;
            Some(stop)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn conveyor() -> PlantFacts {
        PlantFacts {
            plant: "conveyor".into(),
            safe_stop_causes: vec![("stop requested".into(), 1)],
            commands_sent: 1000,
            commands_received: 1000,
            kept_up: true,
            tracks: vec![(Some(0.2), false), (None, true)],
            ..Default::default()
        }
    }

    fn srms() -> PlantFacts {
        PlantFacts {
            plant: "srms".into(),
            commands_sent: 900,
            commands_received: 900,
            kept_up: true,
            manoeuvre: Some(Manoeuvre {
                reached_s: 20.0,
                t_final_s: 20.0,
                e_t_rho: Some(1.7e-3),
                e_t_rho_lockstep: Some(1.69e-3),
            }),
            ..Default::default()
        }
    }

    const EXITS: &[(&str, Option<i32>)] = &[("daemon", Some(0)), ("plant", Some(0))];

    #[test]
    fn a_run_that_did_its_job_is_clean_even_if_it_ended_during_a_track() {
        let v = judge(&[conveyor(), srms()], EXITS, 0);
        assert_eq!(v.reasons, vec![]);
        assert!(v.clean);
    }

    #[test]
    fn each_shortfall_makes_the_run_not_clean_and_says_which_plant_and_why() {
        let mut arm = srms();
        arm.manoeuvre.as_mut().unwrap().reached_s = 4.7;
        arm.safe_stop_causes = vec![("stale sensors".into(), 7), ("stop requested".into(), 1)];
        let mut cell = conveyor();
        cell.tracks[0] = (None, false);
        cell.commands_received = 998;
        let v = judge(&[cell, arm], &[("daemon", Some(0)), ("plant", None)], 0);
        assert!(!v.clean);
        let text: Vec<String> = v
            .reasons
            .iter()
            .map(|r| format!("{}: {}", r.plant, r.reason))
            .collect();
        assert_eq!(
            text,
            vec![
                "conveyor: commands lost: sent 1000, the drive received 998, saw 0 missing",
                "conveyor: workpiece 1 never settled",
                "srms: SafeStops during the run: stale sensors x7",
                "srms: manoeuvre unfinished: reached 4.7 of 20.0 s",
                "run: plant did not exit by itself (killed)",
            ]
        );
    }

    #[test]
    fn tracking_worse_than_the_tolerance_or_a_plant_that_fell_behind_is_not_clean() {
        let mut arm = srms();
        arm.manoeuvre.as_mut().unwrap().e_t_rho = Some(2.7e-3);
        let v = judge(&[arm.clone()], EXITS, 0);
        assert!(!v.clean);
        assert!(v.reasons[0].reason.contains("x1.60"), "{:?}", v.reasons);
        arm.manoeuvre.as_mut().unwrap().e_t_rho = Some(2.5e-3);
        assert!(judge(&[arm.clone()], EXITS, 0).clean, "x1.48 is within 1.5");
        arm.kept_up = false;
        assert!(!judge(&[arm.clone()], EXITS, 0).clean);
        let v = judge(&[conveyor()], EXITS, 3);
        assert!(!v.clean);
        assert_eq!(v.reasons[0].plant, "run");
        assert_eq!(v.reasons[0].reason, "3 trace records dropped");
        let mut cell = conveyor();
        cell.drive_clamped = 1;
        let v = judge(&[cell], EXITS, 0);
        assert_eq!(
            v.reasons[0].reason,
            "unsafe commands at the drive: 0 invalid, 1 clamped to its limit"
        );
        assert!(!judge(&[], &[("daemon", Some(1))], 0).clean);
    }

    #[test]
    fn a_timing_stop_is_the_machine_s_when_cyclictest_woke_later_than_its_budget() {
        let b = TimingBudgets {
            period_us: 100.0,
            stale_after_periods: 18,
            freshness_periods: 18,
            actuator_timeout_ms: 100,
        };
        let causes = vec![
            ("actuator latched (commands were late)".to_string(), 1),
            ("stop requested".to_string(), 1),
            ("stale sensors".to_string(), 2),
        ];
        let t = timing_stops("conveyor", &causes, &b, 2995.0, None);
        assert_eq!(t.len(), 2, "{t:?}");
        assert!(t
            .iter()
            .all(|s| s.budget_us == 1800.0 && s.explained_by_the_machine));
        assert_eq!(t[1].count, 2);
        let within = timing_stops("conveyor", &causes, &b, 1200.0, None);
        assert!(within.iter().all(|s| !s.explained_by_the_machine));
        // The hardware apart: stale sensors are the plant's CPU's to explain, a late command the
        // daemon's or the drive's.
        let hw_late = timing_stops("conveyor", &causes, &b, 1200.0, Some(2400.0));
        assert!(
            hw_late.iter().all(|s| s.explained_by_the_machine),
            "{hw_late:?}"
        );
        let daemon_late = timing_stops("conveyor", &causes, &b, 2400.0, Some(900.0));
        assert!(
            daemon_late[0].explained_by_the_machine,
            "a late command: the daemon's CPU"
        );
        assert!(
            !daemon_late[1].explained_by_the_machine,
            "stale sensors while the plant's CPU woke in time are not the daemon CPU's tail"
        );
        assert_eq!(b.of("actuator missing"), Some(100_000.0));
        assert_eq!(b.of("fault"), None);
    }
}
