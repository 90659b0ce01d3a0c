//! A safety event, described once. The run's observer notes what happened
//! at a tick (new faults, a re-arm, vision lost, never started or restored,
//! the recording stopping, an operator's action); this is the one
//! description of it that `/safety`, its `/log` line and the run summary's
//! `safety_events` are all made of.

use super::LogLevel;
use crate::plugin::DeviceKind;
use exohal_core::control::{Fault, FaultKind, FaultSet, SafetyState};
use std::borrow::Cow;
use std::sync::Arc;

/// Something an operator did, for `/safety` (device `operator`) and the
/// summary's safety events, at the tick the run took it
/// (`crate::run::operator::Operator::note`).
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorNote {
    /// What (`parameter-set`, `parameter-refused`, `arm`, `arm-refused`,
    /// `stop`, `stop-refused`, `mark`, `bad-request`).
    pub kind: &'static str,
    /// What was asked, and what came of it.
    pub action: String,
    /// Who asked (`client 3 from 127.0.0.1:51234`), when a live client did.
    pub client: Option<String>,
    /// The `/log` line, when it is not made of the rest (a mark's label).
    pub log: Option<String>,
}

/// A safety event as the control loop notes it: copied or shared, never
/// allocated there.
#[derive(Clone, Debug, PartialEq)]
pub enum SafetyEvent {
    /// These faults appeared at this tick, leaving the supervisor in
    /// `state`; `before` is its state before them.
    Faults {
        /// Tick time, ns.
        t_ns: u64,
        /// The new faults.
        faults: FaultSet,
        /// The supervisor's state after them.
        state: SafetyState,
        /// Its state before them (None at the first tick).
        before: Option<SafetyState>,
    },
    /// The operator re-armed the controller at this tick.
    Rearmed(u64),
    /// Classifications stopped arriving: Vision Off gains from now on.
    VisionLost(u64),
    /// No classification arrived within the classifier timeout of the
    /// run's start (a camera or classifier dead from the start).
    VisionNeverStarted(u64),
    /// Classifications arrive again.
    VisionRestored(u64),
    /// The recording failed (a full disk); the run goes on.
    RecordingStopped(u64),
    /// The operator did something (set a parameter, called a service).
    Operator {
        /// Tick time, ns.
        t_ns: u64,
        /// What, and who asked.
        note: Arc<OperatorNote>,
    },
}

/// One line of a safety event's description: a set of new faults gives one
/// per fault, every other event one.
#[derive(Clone, Debug, PartialEq)]
pub struct SafetyEventLine<'a> {
    /// The device concerned: `imu.left`, `motor.right`, `vision`,
    /// `recorder`, `process` (a signal) or `operator`.
    pub device: &'a str,
    /// What happened: a fault's name (`imu-timeout`), `vision-lost`,
    /// `vision-restored`, `recording-stopped`, `re-armed`, or an
    /// operator's kind.
    pub kind: &'a str,
    /// The fault as the supervisor names it, leg included
    /// (`imu-timeout (left)`); for other events, the kind.
    pub fault: Cow<'a, str>,
    /// What the controller did (for an operator's event, what was asked
    /// and what came of it).
    pub action: &'a str,
    /// The supervisor's state after it (`unchanged` for events that do not
    /// move it).
    pub state: Cow<'a, str>,
    /// The live client that asked, for an operator's event.
    pub client: Option<&'a str>,
}

const VISION_LOST: &str = "vision-lost";

fn state_name(state: SafetyState) -> String {
    format!("{state:?}").to_lowercase()
}

impl SafetyEvent {
    /// When it happened: the tick's time, ns.
    pub fn t_ns(&self) -> u64 {
        match self {
            Self::Faults { t_ns, .. } | Self::Operator { t_ns, .. } => *t_ns,
            Self::Rearmed(t_ns)
            | Self::VisionLost(t_ns)
            | Self::VisionNeverStarted(t_ns)
            | Self::VisionRestored(t_ns)
            | Self::RecordingStopped(t_ns) => *t_ns,
        }
    }

    /// The event that is not a set of faults, as (device, kind, action,
    /// state after it).
    fn other(&self) -> Option<(&'static str, &'static str, &'static str, &'static str)> {
        Some(match self {
            Self::Rearmed(_) => ("operator", "re-armed", "assistance resumes", "active"),
            Self::VisionLost(_) => (
                "vision",
                VISION_LOST,
                "degraded to Vision Off gains; assistance goes on",
                "unchanged",
            ),
            Self::VisionNeverStarted(_) => (
                "vision",
                VISION_LOST,
                "no classification since the start: vision never started; Vision Off gains, assistance goes on",
                "unchanged",
            ),
            Self::VisionRestored(_) => (
                "vision",
                "vision-restored",
                "Vision On gains again from the next step",
                "unchanged",
            ),
            Self::RecordingStopped(_) => (
                "recorder",
                "recording-stopped",
                "recording stopped (the file is readable up to its last complete chunk); assistance goes on",
                "unchanged",
            ),
            Self::Faults { .. } | Self::Operator { .. } => return None,
        })
    }

    /// Its description, line by line: `each` gets the index of the fault
    /// (0 for events that are not faults) and the line.
    pub fn describe(&self, each: &mut dyn FnMut(usize, SafetyEventLine<'_>)) {
        match self {
            Self::Faults {
                faults,
                state,
                before,
                ..
            } => {
                let state = state_name(*state);
                for (i, fault) in faults.iter().enumerate() {
                    each(i, fault_line(fault, *before, &state));
                }
            }
            Self::Operator { note, .. } => each(
                0,
                SafetyEventLine {
                    device: "operator",
                    kind: note.kind,
                    fault: note.kind.into(),
                    action: &note.action,
                    state: "unchanged".into(),
                    client: note.client.as_deref(),
                },
            ),
            other => {
                if let Some((device, kind, action, state)) = other.other() {
                    each(
                        0,
                        SafetyEventLine {
                            device,
                            kind,
                            fault: kind.into(),
                            action,
                            state: state.into(),
                            client: None,
                        },
                    );
                }
            }
        }
    }

    /// Its `/log` line and level: a warning for faults and the run's own
    /// events, information for an operator's.
    pub fn log_line(&self) -> (LogLevel, String) {
        match self {
            Self::Faults { faults, state, .. } => (
                LogLevel::Warning,
                format!("safety: {faults} ({})", state_name(*state)),
            ),
            Self::Operator { note, .. } => {
                let (kind, action) = (note.kind, &note.action);
                let line = match (&note.log, &note.client) {
                    (Some(line), _) => line.clone(),
                    (None, Some(client)) => format!("operator ({client}): {kind}: {action}"),
                    (None, None) => format!("operator: {kind}: {action}"),
                };
                (LogLevel::Info, line)
            }
            other => {
                let (device, kind, action, _) = other.other().unwrap_or_default();
                (
                    LogLevel::Warning,
                    format!("safety: {device}: {kind}: {action}"),
                )
            }
        }
    }
}

/// The device a fault of the supervisor concerns: `imu.left`,
/// `motor.right`, or `process` for an external one (a signal).
pub fn fault_device(fault: Fault) -> &'static str {
    match (fault.kind, fault.leg) {
        (FaultKind::External, _) | (_, None) => "process",
        (k, leg) if k.is_imu() => DeviceKind::Imu.section(leg),
        (_, leg) => DeviceKind::Motor.section(leg),
    }
}

/// What the supervisor does about a new fault, given its state before:
/// trip (it was assisting), carry on ramping, or nothing (assistance was
/// already zero).
pub fn fault_action(before: Option<SafetyState>) -> &'static str {
    match before {
        Some(SafetyState::Active) => {
            "ramped both motors to zero assistance and released them; latched until re-armed"
        }
        Some(SafetyState::Ramping) => "already ramping to zero assistance",
        _ => "none needed: assistance was already zero",
    }
}

fn fault_line<'a>(
    fault: Fault,
    before: Option<SafetyState>,
    state: &'a str,
) -> SafetyEventLine<'a> {
    SafetyEventLine {
        device: fault_device(fault),
        kind: fault.kind.name(),
        fault: fault.to_string().into(),
        action: fault_action(before),
        state: state.into(),
        client: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exohal_core::Leg;

    fn lines(event: &SafetyEvent) -> Vec<(usize, String)> {
        let mut out = Vec::new();
        event.describe(&mut |i, l| {
            out.push((
                i,
                format!(
                    "{} | {} | {} | {} | {} | {:?}",
                    l.device, l.kind, l.fault, l.action, l.state, l.client
                ),
            ))
        });
        out
    }

    #[test]
    fn new_faults_give_a_line_each_and_one_log_line() {
        let mut faults = FaultSet::EMPTY;
        faults.insert(Fault {
            kind: FaultKind::ImuTimeout,
            leg: Some(Leg::Left),
        });
        faults.insert(Fault {
            kind: FaultKind::MotorOverspeed,
            leg: Some(Leg::Right),
        });
        let event = SafetyEvent::Faults {
            t_ns: 5,
            faults,
            state: SafetyState::Ramping,
            before: Some(SafetyState::Active),
        };
        let described = lines(&event);
        assert_eq!(described.len(), 2, "{described:?}");
        assert_eq!(described[0].0, 0);
        assert_eq!(described[1].0, 1);
        assert!(
            described[0].1.starts_with("imu.left | imu-timeout | imu-timeout (left) | ramped both motors to zero assistance"),
            "{described:?}"
        );
        assert!(
            described[1]
                .1
                .starts_with("motor.right | motor-overspeed | "),
            "{described:?}"
        );
        assert!(
            described
                .iter()
                .all(|(_, l)| l.contains(" | ramping | None"))
        );
        let (level, line) = event.log_line();
        assert_eq!(level, LogLevel::Warning);
        assert_eq!(line, format!("safety: {faults} (ramping)"));
    }

    #[test]
    fn other_events_and_an_operator_s_are_one_line() {
        assert_eq!(
            lines(&SafetyEvent::Rearmed(1)),
            [(
                0,
                "operator | re-armed | re-armed | assistance resumes | active | None".to_string()
            )]
        );
        assert_eq!(
            SafetyEvent::VisionLost(1).log_line().1,
            "safety: vision: vision-lost: degraded to Vision Off gains; assistance goes on"
        );
        let note = Arc::new(OperatorNote {
            kind: "mark",
            action: "label".into(),
            client: Some("client 3".into()),
            log: None,
        });
        let event = SafetyEvent::Operator { t_ns: 9, note };
        assert_eq!(event.t_ns(), 9);
        assert_eq!(
            lines(&event),
            [(
                0,
                "operator | mark | mark | label | unchanged | Some(\"client 3\")".to_string()
            )]
        );
        assert_eq!(
            event.log_line(),
            (
                LogLevel::Info,
                "operator (client 3): mark: label".to_string()
            )
        );
    }
}
