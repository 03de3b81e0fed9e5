//! The rig state machine: `IDLE → ARMED → RUNNING → STOPPING → IDLE`, with
//! `FAULT` reachable from every state and left only by `reset` once the
//! setpoints are back at neutral. Pure: commands and events in, state out.

/// Rig bridge states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RigState {
    #[default]
    Idle,
    Armed,
    Running,
    Stopping,
    Fault,
}

/// Operator commands (from CAN or zenoh).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigCommand {
    Arm,
    Start,
    Stop,
    Reset,
}

/// Why the rig went to FAULT.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultCause {
    /// `RIG_HEARTBEAT` missing for longer than `heartbeat_timeout_s`.
    HeartbeatLost,
    /// CRC, counter or length errors on one rig message, too many in a row.
    RigFrameErrors,
    /// Feedback older than `feedback_timeout_s` (by arrival or by the echoed setpoint tick).
    StaleFeedback,
    /// Feedback carrying "signal not available" (NaN), too many frames in a row.
    FeedbackInvalid,
    /// Measured stroke or force outside the actuator's limits, too many frames in a row.
    FeedbackOutOfRange,
    /// The ride model was quarantined (non-finite or exploding state).
    ModelFault,
    /// Loop overruns beyond `max_consecutive_overruns`, or the overrun policy stopped the loop.
    Overruns,
    /// The CAN interface went down or bus-off.
    InterfaceDown,
    /// The rig's heartbeat reports its own FAULT.
    RigReportedFault,
}

impl FaultCause {
    /// Every cause, for callers that list or match them by name.
    pub const ALL: [FaultCause; 9] = [
        FaultCause::HeartbeatLost,
        FaultCause::RigFrameErrors,
        FaultCause::StaleFeedback,
        FaultCause::FeedbackInvalid,
        FaultCause::FeedbackOutOfRange,
        FaultCause::ModelFault,
        FaultCause::Overruns,
        FaultCause::InterfaceDown,
        FaultCause::RigReportedFault,
    ];

    /// Causes of the link or the host's timing, which a fresh start may not
    /// meet again; the others are the rig's, the model's or the interface's.
    pub fn is_transient(self) -> bool {
        matches!(
            self,
            FaultCause::HeartbeatLost | FaultCause::RigFrameErrors | FaultCause::StaleFeedback | FaultCause::Overruns
        )
    }

    pub fn name(self) -> &'static str {
        match self {
            FaultCause::HeartbeatLost => "HEARTBEAT_LOST",
            FaultCause::RigFrameErrors => "RIG_FRAME_ERRORS",
            FaultCause::StaleFeedback => "STALE_FEEDBACK",
            FaultCause::FeedbackInvalid => "FEEDBACK_INVALID",
            FaultCause::FeedbackOutOfRange => "FEEDBACK_OUT_OF_RANGE",
            FaultCause::ModelFault => "MODEL_FAULT",
            FaultCause::Overruns => "OVERRUNS",
            FaultCause::InterfaceDown => "INTERFACE_DOWN",
            FaultCause::RigReportedFault => "RIG_REPORTED_FAULT",
        }
    }
}

impl RigState {
    pub fn name(self) -> &'static str {
        match self {
            RigState::Idle => "IDLE",
            RigState::Armed => "ARMED",
            RigState::Running => "RUNNING",
            RigState::Stopping => "STOPPING",
            RigState::Fault => "FAULT",
        }
    }
}

/// The answer to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ack {
    Accepted(RigState),
    /// Not valid in this state; nothing changed.
    Refused(RigState),
}

/// The machine.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Machine {
    pub state: RigState,
    pub cause: Option<FaultCause>,
}

impl Machine {
    /// Applies a command; invalid commands change nothing.
    pub fn command(&mut self, c: RigCommand, at_neutral: bool) -> Ack {
        use RigCommand::*;
        use RigState::*;
        let next = match (self.state, c) {
            (Idle, Arm) => Some(Armed),
            (Armed, Start) => Some(Running),
            (Armed, Stop) => Some(Idle),
            (Running, Stop) => Some(Stopping),
            (Fault, Reset) if at_neutral => Some(Idle),
            _ => None,
        };
        match next {
            Some(s) => {
                self.state = s;
                if s == Idle {
                    self.cause = None;
                }
                Ack::Accepted(s)
            }
            None => Ack::Refused(self.state),
        }
    }

    /// The fade-out has reached neutral.
    pub fn stopped(&mut self) {
        if self.state == RigState::Stopping {
            self.state = RigState::Idle;
        }
    }

    /// Any fault, from any state; the first cause is kept.
    pub fn fault(&mut self, cause: FaultCause) {
        if self.state != RigState::Fault {
            self.cause = Some(cause);
        }
        self.state = RigState::Fault;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use RigCommand::*;
    use RigState::*;

    #[test]
    fn the_normal_cycle_and_refusals() {
        let mut m = Machine::default();
        assert_eq!(m.command(Start, true), Ack::Refused(Idle), "no start before arm");
        assert_eq!(m.command(Arm, true), Ack::Accepted(Armed));
        assert_eq!(m.command(Arm, true), Ack::Refused(Armed));
        assert_eq!(m.command(Start, true), Ack::Accepted(Running));
        assert_eq!(m.command(Reset, true), Ack::Refused(Running));
        assert_eq!(m.command(Stop, true), Ack::Accepted(Stopping));
        m.stopped();
        assert_eq!(m.state, Idle);
    }

    #[test]
    fn every_cause_is_listed_once() {
        let names: std::collections::BTreeSet<_> = FaultCause::ALL.iter().map(|c| c.name()).collect();
        assert_eq!(names.len(), FaultCause::ALL.len());
        // A new variant fails to compile here until it is listed in ALL.
        for c in FaultCause::ALL {
            match c {
                FaultCause::HeartbeatLost
                | FaultCause::RigFrameErrors
                | FaultCause::StaleFeedback
                | FaultCause::FeedbackInvalid
                | FaultCause::FeedbackOutOfRange
                | FaultCause::ModelFault
                | FaultCause::Overruns
                | FaultCause::InterfaceDown
                | FaultCause::RigReportedFault => {}
            }
        }
    }

    #[test]
    fn fault_from_anywhere_and_reset_only_at_neutral() {
        for start in [Idle, Armed, Running, Stopping] {
            let mut m = Machine { state: start, cause: None };
            m.fault(FaultCause::HeartbeatLost);
            m.fault(FaultCause::Overruns);
            assert_eq!((m.state, m.cause), (Fault, Some(FaultCause::HeartbeatLost)), "first cause kept");
            assert_eq!(m.command(Start, true), Ack::Refused(Fault));
            assert_eq!(m.command(Reset, false), Ack::Refused(Fault), "not before neutral");
            assert_eq!(m.command(Reset, true), Ack::Accepted(Idle));
            assert_eq!(m.cause, None);
        }
    }
}
