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
}
