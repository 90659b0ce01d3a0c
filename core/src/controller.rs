//! Both legs composed into one control tick (docs/design.md §1).
//!
//! [`Controller::tick`] takes the time, the newest IMU sample and motor
//! feedback of each leg (or their absence) and the classifications that
//! arrived since the last tick, and returns the two motor commands with the
//! telemetry of every stage. It never allocates and never panics: every input
//! is checked by the safety supervisor before it reaches the math, and the
//! state is plain inline data.
//!
//! Per leg: IMU sample → oscillator (Eqs. 1-5) → phase and step starts
//! (Eqs. 6-8) → at a step start the decision stage decides (the filter, or
//! Eq. 10's vote: `assist.decision`) and the gain in
//! force changes → θr (Eq. 9) at the tick time, the phase carried forward at ω
//! from the sample time → spline → θref → PID → velocity × safety scale.
//!
//! The two legs run their own oscillators and votes over one shared stream of
//! classifications (the camera sees one terrain ahead). When vision is lost
//! the gain chosen at the next step start is `M_LG` (Vision Off behaviour);
//! the gain only ever changes at a step start.

use crate::angle::wrap_two_pi;
use crate::assist::{
    AssistGains, CausalSpline, DecisionRule, TerrainDecider, VoteConfig, reference_angle,
};
use crate::config::{ConfigError, check_range};
use crate::control::{
    Pid, PidConfig, PidTerms, SafetyConfig, SafetyState, SafetySupervisor, SafetyTelemetry,
};
use crate::gait::{AdaptiveOscillator, OscillatorConfig, PhaseConfig, PhaseEstimator};
use crate::types::{
    Classification, ImuSample, Leg, Mode, MotorCommand, MotorState, NS_PER_S, Terrain, TimeNs,
};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Everything the controller needs, validated once by [`Controller::new`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Exo Off, Vision Off or Vision On.
    pub mode: Mode,
    /// Adaptive oscillators.
    pub oscillator: OscillatorConfig,
    /// Step detection and ψ.
    pub phase: PhaseConfig,
    /// The rule each step's terrain is decided by (`assist.decision`).
    pub decision: DecisionRule,
    /// The ranked vote, and the filter rule's settings.
    pub vote: VoteConfig,
    /// `M_IS`, `M_LG`, `M_DS`.
    pub gains: AssistGains,
    /// Rate at which θr is sampled into the spline, Hz.
    pub reference_rate_hz: f64,
    /// The low-level PID.
    pub pid: PidConfig,
    /// The supervisor.
    pub safety: SafetyConfig,
}

/// The paper's settings with the default decision rule, the terrain
/// filter ([`crate::assist::decision`]).
impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            decision: DecisionRule::default(),
            ..Self::paper()
        }
    }
}

impl ControllerConfig {
    /// The paper's settings with `mode`.
    pub fn with_mode(mode: Mode) -> Self {
        Self {
            mode,
            ..Self::paper()
        }
    }

    /// The paper's settings (Vision On, 100 Hz reference, Eq. 10's vote).
    pub fn paper() -> Self {
        Self {
            mode: Mode::VisionOn,
            decision: DecisionRule::Paper,
            oscillator: OscillatorConfig::default(),
            phase: PhaseConfig::default(),
            vote: VoteConfig::default(),
            gains: AssistGains::default(),
            reference_rate_hz: 100.0,
            pid: PidConfig::default(),
            safety: SafetyConfig::default(),
        }
    }

    /// Checks every field, reporting keys as profile paths.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.oscillator.validate("oscillator")?;
        self.phase.validate("phase")?;
        self.vote.validate("vote")?;
        self.gains.validate("assist.gains")?;
        check_range(
            "assist.reference_rate_hz",
            self.reference_rate_hz,
            1.0,
            10_000.0,
        )?;
        self.pid.validate("pid")?;
        self.safety.validate("safety")
    }
}

/// The inputs of one tick.
#[derive(Clone, Copy, Debug)]
pub struct TickInput<'a> {
    /// The tick time.
    pub t_ns: TimeNs,
    /// The newest IMU sample per leg, if one arrived since the last tick.
    pub imu: [Option<ImuSample>; 2],
    /// The newest motor feedback per leg, if one arrived since the last tick.
    pub motor: [Option<MotorState>; 2],
    /// Classifications that arrived since the last tick.
    pub classifications: &'a [Classification],
}

/// The telemetry of one leg after a tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct LegTelemetry {
    /// Hip angle θ of the latest accepted sample, rad.
    pub theta_rad: f64,
    /// θ̂ of the oscillator, rad.
    pub theta_hat_rad: f64,
    /// ω, rad/s.
    pub omega_rad_s: f64,
    /// φ1′, rad.
    pub phase1_rad: f64,
    /// ψ, rad.
    pub psi_rad: f64,
    /// φ at the tick time, rad.
    pub phase_rad: f64,
    /// Whether a step started at this tick.
    pub step_start: bool,
    /// Whether that step start came from the maximum-extension fallback
    /// rather than from φ ([`crate::gait::PhaseUpdate::fallback_step`]).
    pub fallback_step: bool,
    /// Step starts so far.
    pub steps: u64,
    /// Running vote sums of the current step (Eq. 10), in [`Terrain::ALL`]
    /// order, whatever the rule in force.
    pub vote_sums: [f64; Terrain::COUNT],
    /// The class decided at the latest step start, by the rule in force.
    pub decided: Terrain,
    /// Under a rule other than `paper`: what the paper's vote decided at the
    /// latest step start, on the same classifications (absent under
    /// `paper`, where it is `decided`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_decided: Option<Terrain>,
    /// Under the `filter` rule: its belief, in [`Terrain::ALL`] order.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belief: Option<[f64; Terrain::COUNT]>,
    /// The gain in force, rad.
    pub gain_rad: f64,
    /// The class whose gain is in force (level ground in Vision Off).
    pub gain_class: Terrain,
    /// θr, Eq. (9), rad.
    pub theta_r_rad: f64,
    /// θref after the spline, rad.
    pub theta_ref_rad: f64,
    /// Slope of θref, rad/s.
    pub theta_ref_rate_rad_s: f64,
    /// Latest measured motor position, rad.
    pub motor_position_rad: f64,
    /// PID terms.
    pub pid: PidTerms,
}

/// The result of one tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TickOutput {
    /// The tick time.
    pub t_ns: TimeNs,
    /// One command per leg.
    pub commands: [MotorCommand; 2],
    /// Per-leg telemetry.
    pub legs: [LegTelemetry; 2],
    /// The supervisor's decision.
    pub safety: SafetyTelemetry,
    /// Classifications rejected by the vote during this tick.
    pub rejected_classifications: u32,
}

/// What an operator may change while a run goes on: the mode and the
/// gains. The controller takes a change at once ([`Controller::set_assist`])
/// and each leg applies it at its next step start, never mid-step
/// (docs/design.md §6).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct AssistSettings {
    /// Exo Off, Vision Off or Vision On.
    pub mode: Mode,
    /// `M_IS`, `M_LG`, `M_DS`, rad.
    pub gains: AssistGains,
}

/// A change of [`AssistSettings`] the controller refused: a gain out of
/// `[0, MAX_GAIN_RAD]` or not a number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "assist.gains: expected gains in [0, {}] rad",
    crate::assist::MAX_GAIN_RAD
)]
pub struct AssistRejected;

#[derive(Clone, Debug)]
struct LegController {
    oscillator: AdaptiveOscillator,
    phase: PhaseEstimator,
    vote: TerrainDecider,
    spline: CausalSpline,
    pid: Pid,
    gain: f64,
    gain_class: Terrain,
    /// The mode in force on this leg: the configuration's, taken at each
    /// step start (Exo Off releases the motor from then).
    mode: Mode,
    last_sample: Option<ImuSample>,
    theta_hat: f64,
    omega: f64,
    motor: Option<MotorState>,
}

/// The whole controller, see the module doc.
#[derive(Clone, Debug)]
pub struct Controller {
    config: ControllerConfig,
    legs: [LegController; 2],
    safety: SafetySupervisor,
    reference_period_ns: u64,
    next_knot_ns: Option<TimeNs>,
    vision_ok: bool,
}

impl Controller {
    /// A disarmed controller; `config` is validated.
    pub fn new(config: ControllerConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let leg = LegController {
            oscillator: AdaptiveOscillator::new(config.oscillator)?,
            phase: PhaseEstimator::new(config.phase)?,
            vote: TerrainDecider::new(config.decision, config.vote)?,
            spline: CausalSpline::new(1.0 / config.reference_rate_hz),
            pid: Pid::new(config.pid)?,
            gain: config.gains.for_mode(config.mode, config.vote.initial),
            gain_class: gain_class(config.mode, config.vote.initial),
            mode: config.mode,
            last_sample: None,
            theta_hat: 0.0,
            omega: config.oscillator.omega_init_rad_s,
            motor: None,
        };
        Ok(Self {
            config,
            legs: [leg.clone(), leg],
            safety: SafetySupervisor::new(config.safety)?,
            reference_period_ns: (NS_PER_S / config.reference_rate_hz) as u64,
            next_knot_ns: None,
            vision_ok: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The mode and gains the legs take at their next step starts.
    pub fn assist(&self) -> AssistSettings {
        AssistSettings {
            mode: self.config.mode,
            gains: self.config.gains,
        }
    }

    /// Changes the mode and gains: each leg applies them at its next step
    /// start, never mid-step. Refused, changing nothing, where a gain is out
    /// of range. Allocates nothing, so a runner may call it between ticks.
    pub fn set_assist(&mut self, settings: AssistSettings) -> Result<(), AssistRejected> {
        if !settings.gains.in_range() {
            return Err(AssistRejected);
        }
        self.config.mode = settings.mode;
        self.config.gains = settings.gains;
        Ok(())
    }

    /// The supervisor's state.
    pub fn safety_state(&self) -> SafetyState {
        self.safety.state()
    }

    /// Arms (or re-arms) the assistance; refused while a fault is present.
    pub fn arm(&mut self) -> Result<(), crate::control::FaultSet> {
        self.safety.arm()
    }

    /// Reports a fault from outside the control law (a signal, an operator
    /// stop): the next tick starts the ramp to zero.
    pub fn report_external_fault(&mut self) {
        self.safety.report_external();
    }

    /// Reports that `leg`'s IMU (`imu`) or motor driver failed: the next
    /// tick starts the ramp to zero on both legs.
    pub fn report_device_error(&mut self, leg: Leg, imu: bool) {
        self.safety.report_device_error(leg, imu);
    }

    /// One control tick, see the module doc.
    pub fn tick(&mut self, input: &TickInput<'_>) -> TickOutput {
        let t = input.t_ns;
        let mut rejected = 0u32;
        for c in input.classifications {
            let mut accepted = false;
            for leg in &mut self.legs {
                accepted |= leg.vote.push(c, t).is_ok();
            }
            if accepted {
                self.safety.note_classification(t);
            } else {
                rejected = rejected.saturating_add(1);
            }
        }

        let mut step_start = [(false, false); 2];
        for leg in Leg::BOTH {
            let i = leg.index();
            if let Some(sample) = input.imu[i] {
                let newer = self.legs[i]
                    .last_sample
                    .is_none_or(|s| sample.t_ns > s.t_ns);
                if newer && self.safety.check_imu(leg, &sample, t) {
                    step_start[i] = self.legs[i].take_sample(&sample, &self.config, self.vision_ok);
                }
            }
            if let Some(state) = input.motor[i]
                && self.safety.check_motor(leg, &state)
            {
                self.legs[i].motor = Some(state);
            }
        }

        let safety = self.safety.evaluate(t);
        self.vision_ok = safety.vision_ok;

        let knot_due = self.next_knot_ns.is_none_or(|next| t >= next);
        if knot_due {
            let next = self
                .next_knot_ns
                .map_or(t, |n| n.max(t.saturating_sub(self.reference_period_ns)));
            self.next_knot_ns = Some(next.saturating_add(self.reference_period_ns));
        }

        let mut commands = [MotorCommand::Release; 2];
        let mut legs = [LegTelemetry::default(); 2];
        for i in 0..2 {
            let leg = &mut self.legs[i];
            let assisting = leg.mode != Mode::ExoOff && safety.scale > 0.0;
            let phase = leg.phase_at(t);
            let theta_r = reference_angle(leg.gain, phase);
            if knot_due {
                leg.spline.push(t, theta_r);
            }
            let (theta_ref, theta_ref_rate) = leg.spline.eval(t);
            let mut terms = PidTerms::default();
            match (assisting, leg.motor) {
                (true, Some(motor)) => {
                    if !leg.pid.is_enabled() {
                        leg.pid.enable(
                            t,
                            theta_ref,
                            theta_ref_rate,
                            motor.position_rad,
                            motor.velocity_rad_s,
                        );
                    }
                    terms = leg
                        .pid
                        .update(t, theta_ref, theta_ref_rate, motor.position_rad);
                    commands[i] = MotorCommand::Velocity {
                        velocity_rad_s: terms.output_rad_s * safety.scale,
                    };
                }
                _ => leg.pid.disable(),
            }
            legs[i] = LegTelemetry {
                theta_rad: leg.last_sample.map_or(0.0, |s| s.hip_flexion_rad),
                theta_hat_rad: leg.theta_hat,
                omega_rad_s: leg.omega,
                phase1_rad: leg.phase1(),
                psi_rad: leg.phase.psi(),
                phase_rad: phase,
                step_start: step_start[i].0,
                fallback_step: step_start[i].1,
                steps: leg.phase.steps(),
                vote_sums: leg.vote.sums(),
                decided: leg.vote.decided(),
                paper_decided: (leg.vote.rule() != DecisionRule::Paper)
                    .then(|| leg.vote.paper_decided()),
                belief: (leg.vote.rule() == DecisionRule::Filter).then(|| leg.vote.belief()),
                gain_rad: leg.gain,
                gain_class: leg.gain_class,
                theta_r_rad: theta_r,
                theta_ref_rad: theta_ref,
                theta_ref_rate_rad_s: theta_ref_rate,
                motor_position_rad: leg.motor.map_or(0.0, |m| m.position_rad),
                pid: terms,
            };
        }
        for leg in Leg::BOTH {
            let velocity = match commands[leg.index()] {
                MotorCommand::Velocity { velocity_rad_s } => Some(velocity_rad_s),
                MotorCommand::Release => None,
            };
            self.safety.note_command(leg, t, velocity);
        }
        TickOutput {
            t_ns: t,
            commands,
            legs,
            safety,
            rejected_classifications: rejected,
        }
    }
}

impl LegController {
    /// Feeds one checked sample; returns whether a step started, and
    /// whether it came from the extension fallback.
    fn take_sample(
        &mut self,
        sample: &ImuSample,
        config: &ControllerConfig,
        vision_ok: bool,
    ) -> (bool, bool) {
        let Ok(update) = self.oscillator.update(sample.t_ns, sample.hip_flexion_rad) else {
            return (false, false);
        };
        let phase = self.phase.update(sample.t_ns, &update, &self.oscillator);
        self.last_sample = Some(*sample);
        self.theta_hat = update.theta_hat;
        self.omega = update.omega;
        if phase.step_start {
            let decision = self.vote.decide();
            self.mode = config.mode;
            let mode = match config.mode {
                Mode::VisionOn if !vision_ok => Mode::VisionOff,
                mode => mode,
            };
            self.gain = config.gains.for_mode(mode, decision.terrain);
            self.gain_class = gain_class(mode, decision.terrain);
        }
        (phase.step_start, phase.fallback_step)
    }

    fn phase1(&self) -> f64 {
        self.oscillator.state().phi[0]
    }

    /// φ at `t_ns`: the latest phase carried forward at ω from its sample
    /// time, by at most one period.
    fn phase_at(&self, t_ns: TimeNs) -> f64 {
        let Some(sample) = self.last_sample else {
            return self.phase.phase();
        };
        let ahead_s =
            (t_ns.saturating_sub(sample.t_ns) as f64 / NS_PER_S).min(TAU / self.omega.max(1e-3));
        wrap_two_pi(self.phase.phase() + self.omega * ahead_s)
    }
}

/// The class whose gain `mode` applies when the vote decided `terrain`.
fn gain_class(mode: Mode, terrain: Terrain) -> Terrain {
    match mode {
        Mode::VisionOn => terrain,
        Mode::VisionOff | Mode::ExoOff => Terrain::LevelGround,
    }
}

impl Default for LegTelemetry {
    fn default() -> Self {
        Self {
            theta_rad: 0.0,
            theta_hat_rad: 0.0,
            omega_rad_s: 0.0,
            phase1_rad: 0.0,
            psi_rad: 0.0,
            phase_rad: 0.0,
            step_start: false,
            fallback_step: false,
            steps: 0,
            vote_sums: [0.0; Terrain::COUNT],
            decided: Terrain::LevelGround,
            paper_decided: None,
            belief: None,
            gain_rad: 0.0,
            gain_class: Terrain::LevelGround,
            theta_r_rad: 0.0,
            theta_ref_rad: 0.0,
            theta_ref_rate_rad_s: 0.0,
            motor_position_rad: 0.0,
            pid: PidTerms::default(),
        }
    }
}
