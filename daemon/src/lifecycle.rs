//! The managed lifecycle of one plant: Init -> Ready -> Active -> SafeStop -> Shutdown.
//!
//! | state    | commands published        | leaves for                                              |
//! |----------|---------------------------|---------------------------------------------------------|
//! | Init     | none                      | Ready when the backend is open, the plant's sensors are fresh and every actuator reports; Shutdown on a stop request |
//! | Ready    | none                      | Active at once (the daemon is there to control); Shutdown on a stop request |
//! | Active   | the control law's         | SafeStop on a fault, stale sensors, a missing or latched actuator, or a stop request |
//! | SafeStop | safe values (0 V, 0 N m)  | Active (re-armed, a new arming epoch) once all is healthy for `rearm_after_ms` and no stop is requested; Shutdown once a stop request has had `safe_stop_ms` of safe commands |
//! | Shutdown | none                      | - (the task ends)                                       |
//!
//! The decision is a pure function of the state and what the task observed, so it is tested
//! alone and the cycle stays a straight line.

/// The states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum State {
    #[default]
    Init = 0,
    Ready = 1,
    Active = 2,
    SafeStop = 3,
    Shutdown = 4,
}

impl State {
    pub const fn as_str(self) -> &'static str {
        match self {
            State::Init => "Init",
            State::Ready => "Ready",
            State::Active => "Active",
            State::SafeStop => "SafeStop",
            State::Shutdown => "Shutdown",
        }
    }

    pub fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            0 => State::Init,
            1 => State::Ready,
            2 => State::Active,
            3 => State::SafeStop,
            4 => State::Shutdown,
            _ => return None,
        })
    }

    /// Whether the task publishes commands in this state, and which.
    pub const fn publishes(self) -> Publish {
        match self {
            State::Active => Publish::Drive,
            State::SafeStop => Publish::Safe,
            _ => Publish::Nothing,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Publish {
    Nothing,
    Safe,
    Drive,
}

/// What the task saw this cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Observed {
    /// Ports open (always true once the task runs).
    pub backend_open: bool,
    /// A sensor sample arrived within the staleness limit.
    pub sensors_fresh: bool,
    /// Every actuator of the plant reported within its timeout.
    pub actuators_present: bool,
    /// An actuator reports that it latched its safe output.
    pub actuator_latched: bool,
    /// The safety layer found a fault this cycle.
    pub fault: bool,
    /// SIGTERM/SIGINT or a stop from the daemon.
    pub stop_requested: bool,
    /// Time in the current state, ns.
    pub in_state_ns: u64,
    /// Time everything has been healthy without interruption, ns.
    pub healthy_for_ns: u64,
}

/// Why a plant left Active, first cause first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum StopCause {
    #[default]
    None = 0,
    Fault = 1,
    StaleSensors = 2,
    ActuatorMissing = 3,
    ActuatorLatched = 4,
    StopRequested = 5,
}

impl StopCause {
    pub const ALL: [StopCause; 5] = [
        StopCause::Fault,
        StopCause::StaleSensors,
        StopCause::ActuatorMissing,
        StopCause::ActuatorLatched,
        StopCause::StopRequested,
    ];

    /// The cause of a trace's `stop_cause` code (an unknown code is `None`).
    pub fn from_u8(v: u8) -> Self {
        Self::ALL
            .into_iter()
            .find(|c| *c as u8 == v)
            .unwrap_or(StopCause::None)
    }

    pub const fn as_str(self) -> &'static str {
        match self {
            StopCause::None => "none",
            StopCause::Fault => "fault",
            StopCause::StaleSensors => "stale sensors",
            StopCause::ActuatorMissing => "actuator missing",
            StopCause::ActuatorLatched => "actuator latched (commands were late)",
            StopCause::StopRequested => "stop requested",
        }
    }
}

impl Observed {
    /// The first reason this observation would stop an active plant.
    pub fn stop_cause(&self) -> StopCause {
        if self.stop_requested {
            StopCause::StopRequested
        } else if self.fault {
            StopCause::Fault
        } else if !self.sensors_fresh {
            StopCause::StaleSensors
        } else if !self.actuators_present {
            StopCause::ActuatorMissing
        } else if self.actuator_latched {
            StopCause::ActuatorLatched
        } else {
            StopCause::None
        }
    }

    fn healthy(&self) -> bool {
        self.backend_open
            && self.sensors_fresh
            && self.actuators_present
            && !self.fault
            && !self.actuator_latched
    }
}

/// Timing parameters of the transitions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    pub rearm_after_ns: u64,
    pub safe_stop_ns: u64,
}

/// The next state.
pub fn next(state: State, o: &Observed, t: &Timing) -> State {
    match state {
        State::Init | State::Ready if o.stop_requested => State::Shutdown,
        State::Init => {
            if o.backend_open && o.sensors_fresh && o.actuators_present {
                State::Ready
            } else {
                State::Init
            }
        }
        State::Ready => {
            if o.healthy() {
                State::Active
            } else if !o.actuators_present || !o.sensors_fresh {
                State::Init
            } else {
                State::Ready
            }
        }
        State::Active => {
            if o.healthy() && !o.stop_requested {
                State::Active
            } else {
                State::SafeStop
            }
        }
        State::SafeStop => {
            if o.stop_requested {
                if o.in_state_ns >= t.safe_stop_ns {
                    State::Shutdown
                } else {
                    State::SafeStop
                }
            } else if o.healthy() && o.healthy_for_ns >= t.rearm_after_ns {
                State::Active
            } else {
                State::SafeStop
            }
        }
        State::Shutdown => State::Shutdown,
    }
}

/// What a task saw of its plant this cycle, for [`Supervisor::step`].
#[derive(Debug, Clone, Copy)]
pub struct Seen<'a> {
    pub sensors_fresh: bool,
    /// The newest valid report of the plant's drives, and when it arrived (0: never).
    pub report: &'a rtcd_hal::wire::ActuatorReport,
    pub report_rx_ns: u64,
    pub actuator_timeout_ns: u64,
    pub fault: bool,
    pub stop_requested: bool,
}

/// One cycle's step: the state before and after, and why Active was left.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    pub from: State,
    pub to: State,
    /// Set when this step moved the plant from Active to SafeStop.
    pub stop_cause: Option<StopCause>,
}

impl Step {
    /// This step entered Active: a new arming epoch began.
    pub fn armed(&self) -> bool {
        self.to == State::Active && self.from != State::Active
    }
}

/// One plant's lifecycle as its task keeps it, the same for every plant: the state and since
/// when, how long everything has been healthy, and the arming epoch. Allocation-free.
#[derive(Debug, Clone, Copy, Default)]
pub struct Supervisor {
    state: State,
    state_since_ns: u64,
    healthy_since_ns: Option<u64>,
    epoch: u32,
    /// When the actuator process was last found dead (0: never): a report stamped before then
    /// is a dead process's, and the actuator is missing at once.
    actuator_gone_ns: u64,
}

impl Supervisor {
    pub fn state(&self) -> State {
        self.state
    }

    /// The arming epoch of the current (or last) Active period.
    pub fn epoch(&self) -> u32 {
        self.epoch
    }

    /// When the plant's actuator process was last found dead ([`crate::peers`]; 0: never).
    pub fn note_actuator_gone(&mut self, gone_ns: u64) {
        self.actuator_gone_ns = gone_ns;
    }

    /// Observes what the task saw at `now_ns` and moves the state by [`next`]. Every entry into
    /// Active is a new arming epoch, newer than any the drives report: a daemon restarted after
    /// a crash starts from 0 while its drives latched under its predecessor's epoch, and a drive
    /// arms only on a newer one.
    pub fn step(&mut self, now_ns: u64, seen: &Seen<'_>, timing: &Timing) -> Step {
        use rtcd_hal::wire::actuator_state;
        if self.state_since_ns == 0 {
            self.state_since_ns = now_ns;
        }
        let actuators_present = seen.report_rx_ns != 0
            && now_ns.saturating_sub(seen.report_rx_ns) <= seen.actuator_timeout_ns
            && (self.actuator_gone_ns == 0 || seen.report.header.stamp_ns > self.actuator_gone_ns);
        let actuator_latched =
            seen.report.state == actuator_state::LATCHED && seen.report.arm_epoch == self.epoch;
        let healthy = seen.sensors_fresh && actuators_present && !actuator_latched && !seen.fault;
        if healthy {
            self.healthy_since_ns.get_or_insert(now_ns);
        } else {
            self.healthy_since_ns = None;
        }
        let observed = Observed {
            backend_open: true,
            sensors_fresh: seen.sensors_fresh,
            actuators_present,
            actuator_latched,
            fault: seen.fault,
            stop_requested: seen.stop_requested,
            in_state_ns: now_ns.saturating_sub(self.state_since_ns),
            healthy_for_ns: self
                .healthy_since_ns
                .map_or(0, |t| now_ns.saturating_sub(t)),
        };
        let from = self.state;
        let to = next(from, &observed, timing);
        let stop_cause =
            (from == State::Active && to == State::SafeStop).then(|| observed.stop_cause());
        if to != from {
            if to == State::Active {
                self.epoch = self.epoch.max(seen.report.arm_epoch).wrapping_add(1);
            }
            self.state = to;
            self.state_since_ns = now_ns;
        }
        Step {
            from,
            to,
            stop_cause,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Timing = Timing {
        rearm_after_ns: 500,
        safe_stop_ns: 10,
    };

    fn healthy() -> Observed {
        Observed {
            backend_open: true,
            sensors_fresh: true,
            actuators_present: true,
            healthy_for_ns: 1_000,
            ..Default::default()
        }
    }

    #[test]
    fn start_up_goes_init_ready_active() {
        let o = healthy();
        assert_eq!(next(State::Init, &Observed::default(), &T), State::Init);
        assert_eq!(next(State::Init, &o, &T), State::Ready);
        assert_eq!(next(State::Ready, &o, &T), State::Active);
        assert_eq!(next(State::Active, &o, &T), State::Active);
    }

    #[test]
    fn ready_needs_every_actuator() {
        let o = Observed {
            actuators_present: false,
            ..healthy()
        };
        assert_eq!(next(State::Init, &o, &T), State::Init);
        assert_eq!(next(State::Ready, &o, &T), State::Init);
    }

    #[test]
    fn each_trouble_stops_an_active_plant() {
        let troubles = [
            Observed {
                fault: true,
                ..healthy()
            },
            Observed {
                sensors_fresh: false,
                ..healthy()
            },
            Observed {
                actuators_present: false,
                ..healthy()
            },
            Observed {
                actuator_latched: true,
                ..healthy()
            },
            Observed {
                stop_requested: true,
                ..healthy()
            },
        ];
        let causes = [
            StopCause::Fault,
            StopCause::StaleSensors,
            StopCause::ActuatorMissing,
            StopCause::ActuatorLatched,
            StopCause::StopRequested,
        ];
        for (o, cause) in troubles.iter().zip(causes) {
            assert_eq!(next(State::Active, o, &T), State::SafeStop, "{o:?}");
            assert_eq!(o.stop_cause(), cause);
        }
        assert_eq!(healthy().stop_cause(), StopCause::None);
    }

    #[test]
    fn safestop_rearms_only_after_the_hold() {
        let o = Observed {
            healthy_for_ns: 499,
            ..healthy()
        };
        assert_eq!(next(State::SafeStop, &o, &T), State::SafeStop);
        let o = Observed {
            healthy_for_ns: 500,
            ..healthy()
        };
        assert_eq!(next(State::SafeStop, &o, &T), State::Active);
        let o = Observed {
            fault: true,
            ..healthy()
        };
        assert_eq!(next(State::SafeStop, &o, &T), State::SafeStop);
    }

    #[test]
    fn a_stop_request_publishes_safe_values_before_shutdown() {
        let o = Observed {
            stop_requested: true,
            in_state_ns: 5,
            ..healthy()
        };
        assert_eq!(next(State::SafeStop, &o, &T), State::SafeStop);
        let o = Observed {
            stop_requested: true,
            in_state_ns: 10,
            ..healthy()
        };
        assert_eq!(next(State::SafeStop, &o, &T), State::Shutdown);
        let o = Observed {
            stop_requested: true,
            ..healthy()
        };
        assert_eq!(next(State::Init, &o, &T), State::Shutdown);
        assert_eq!(next(State::Ready, &o, &T), State::Shutdown);
        assert_eq!(next(State::Shutdown, &healthy(), &T), State::Shutdown);
    }

    #[test]
    fn commands_leave_only_in_active_and_safestop_is_safe() {
        for s in [State::Init, State::Ready, State::Shutdown] {
            assert_eq!(s.publishes(), Publish::Nothing);
        }
        assert_eq!(State::Active.publishes(), Publish::Drive);
        assert_eq!(State::SafeStop.publishes(), Publish::Safe);
        for v in 0..5 {
            assert_eq!(State::from_u8(v).unwrap() as u8, v);
        }
        assert_eq!(State::from_u8(9), None);
    }

    #[test]
    fn a_new_supervisor_arms_with_an_epoch_newer_than_the_drive_latched_under() {
        use rtcd_hal::wire::{actuator_state, ActuatorReport};
        let timing = T;
        let mut sup = Supervisor::default();
        // The drive latched under a crashed predecessor's epoch 7.
        let latched = ActuatorReport {
            state: actuator_state::LATCHED,
            arm_epoch: 7,
            ..Default::default()
        };
        let seen = |r| Seen {
            sensors_fresh: true,
            report: r,
            report_rx_ns: 1,
            actuator_timeout_ns: u64::MAX,
            fault: false,
            stop_requested: false,
        };
        let mut armed = None;
        for ms in 1..5_000u64 {
            let step = sup.step(ms * 1_000_000, &seen(&latched), &timing);
            if step.armed() {
                armed = Some(sup.epoch());
                break;
            }
        }
        assert_eq!(armed, Some(8), "state {:?}", sup.state());
        // Driving under 8, then latched under 8: the plant leaves Active, and says why.
        let mut latched8 = latched;
        latched8.arm_epoch = 8;
        let step = sup.step(6_000_000_000, &seen(&latched8), &timing);
        assert_eq!((step.from, step.to), (State::Active, State::SafeStop));
        assert!(step.stop_cause.is_some());
    }

    #[test]
    fn an_actuator_found_dead_is_missing_at_once_and_its_successor_present() {
        use rtcd_hal::wire::actuator_state;
        let timing = Timing {
            rearm_after_ns: 0,
            safe_stop_ns: 0,
        };
        let mut sup = Supervisor::default();
        let mut report = rtcd_hal::wire::ActuatorReport {
            state: actuator_state::DRIVING,
            ..Default::default()
        };
        report.header.stamp_ns = 1_000;
        fn seen(r: &rtcd_hal::wire::ActuatorReport) -> Seen<'_> {
            Seen {
                sensors_fresh: true,
                report: r,
                report_rx_ns: 1_000,
                actuator_timeout_ns: u64::MAX,
                fault: false,
                stop_requested: false,
            }
        }
        for ms in 1..4 {
            sup.step(ms * 1_000_000, &seen(&report), &timing);
        }
        assert_eq!(sup.state(), State::Active);
        // Found dead after its last report: missing now, not after the timeout.
        sup.note_actuator_gone(2_000);
        let step = sup.step(5_000_000, &seen(&report), &timing);
        assert_eq!(step.stop_cause, Some(StopCause::ActuatorMissing));
        // A report of the restarted actuator, stamped after the death, is its successor's.
        report.header.stamp_ns = 3_000;
        sup.step(6_000_000, &seen(&report), &timing);
        sup.step(7_000_000, &seen(&report), &timing);
        assert_eq!(sup.state(), State::Active);
    }
}
