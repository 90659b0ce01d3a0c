//! One control tick, the same in both runners, and who watches it.
//!
//! A tick is: the operator's stop and change of assistance, the world moved
//! to the tick time ([`ControlStep::begin`]); then, once the runner has
//! gathered the classifications due (its own business: a modelled latency
//! in virtual time, the vision thread in real time), the legs read, the
//! controller ticked, the commands written, the arming, and the tick shown
//! to the run's [`TickObserver`] ([`ControlStep::finish`]). A runner adds
//! only its pacing and its vision; what a tick does, and in which order, is
//! written here once, so that virtual and real time record alike.

use crate::profile::world::World;
use crate::record::{TickEvents, TickView};
use crate::run::devices::{DeviceFailures, LegDevices, read_legs, write_legs};
use crate::run::operator::{Operator, apply_assist, arm_after_tick, take_stops};
use exohal_core::{Classification, Controller, Leg, TickInput};

/// What watches a run, tick by tick: the session's scoring, safety events
/// and tracking ([`crate::run::session`]), or a test's closure. Called from
/// the control loop: it must not block, and should not allocate.
pub trait TickObserver {
    /// Sees one tick: its input, its output, the truth under each leg,
    /// what the runner told the controller and what was sent.
    fn observe(&mut self, view: &TickView<'_>);
}

impl<F: FnMut(&TickView<'_>)> TickObserver for F {
    fn observe(&mut self, view: &TickView<'_>) {
        self(view)
    }
}

/// A tick begun: its time and what the runner told the controller so far.
#[must_use = "a begun tick is finished with ControlStep::finish"]
pub(crate) struct BegunTick {
    t_ns: u64,
    events: TickEvents,
}

/// The state one control tick carries to the next, in either runner.
pub(crate) struct ControlStep<'r> {
    controller: &'r mut Controller,
    operator: &'r Operator,
    observer: &'r mut dyn TickObserver,
    /// Whether the first arming has been made.
    armed: bool,
    /// Device errors met writing the last tick's commands, recorded with
    /// this tick's events.
    next_device_errors: u8,
    /// Whether the operator asked the run to stop.
    interrupted: bool,
}

impl<'r> ControlStep<'r> {
    /// A run's first tick is next; `observer` will see every tick.
    pub(crate) fn new(
        controller: &'r mut Controller,
        operator: &'r Operator,
        observer: &'r mut dyn TickObserver,
    ) -> Self {
        Self {
            controller,
            operator,
            observer,
            armed: false,
            next_device_errors: 0,
            interrupted: false,
        }
    }

    /// Whether the operator asked the run to stop (Ctrl-C, SIGTERM, a
    /// live client): the run then goes on until the motors are released.
    pub(crate) fn interrupted(&self) -> bool {
        self.interrupted
    }

    /// The tick's first half: the operator's stop (an external fault) and
    /// change of assistance go to the controller, and the world moves to
    /// `t_ns`.
    pub(crate) fn begin(&mut self, t_ns: u64, world: Option<&mut (dyn World + '_)>) -> BegunTick {
        let mut events = TickEvents::default();
        take_stops(
            self.operator,
            self.controller,
            &mut self.interrupted,
            &mut events,
        );
        apply_assist(self.operator, self.controller, &mut events);
        if let Some(world) = world {
            world.advance_to(t_ns);
        }
        BegunTick { t_ns, events }
    }

    /// The tick's second half, with the classifications `delivered` to it:
    /// the legs read, the controller ticked, its commands written (a device
    /// that fails is left alone from then on, in `failures`), the arming or
    /// an operator's re-arm, and the tick shown to the observer. Returns
    /// whether the run is over: a stop was asked for and every motor is
    /// released.
    pub(crate) fn finish(
        &mut self,
        tick: BegunTick,
        (imu, motor): LegDevices<'_>,
        failures: &mut DeviceFailures,
        delivered: &[Classification],
        world: Option<&(dyn World + '_)>,
    ) -> bool {
        let BegunTick { t_ns, mut events } = tick;
        events.device_errors |= std::mem::take(&mut self.next_device_errors);
        let (imu_samples, motor_states) =
            read_legs((imu, motor), t_ns, failures, self.controller, &mut events);
        let input = TickInput {
            t_ns,
            imu: imu_samples,
            motor: motor_states,
            classifications: delivered,
        };
        let out = self.controller.tick(&input);
        let sent = write_legs(
            motor,
            out.commands,
            t_ns,
            failures,
            self.controller,
            &mut self.next_device_errors,
        );
        arm_after_tick(
            self.operator,
            self.controller,
            &mut self.armed,
            self.interrupted,
            &mut events,
        );
        let truth = world.map_or([None, None], |w| [w.truth(Leg::Left), w.truth(Leg::Right)]);
        self.observer.observe(&TickView {
            input: &input,
            output: &out,
            truth,
            distance_m: world.and_then(|w| w.distance_m()),
            events,
            sent,
        });
        self.interrupted && out.commands.iter().all(|c| c.is_release())
    }
}
