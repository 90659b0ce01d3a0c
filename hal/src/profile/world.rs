//! The seam through which a run gets its world: a simulated walk, a
//! recording played back, or none (real hardware everywhere). The session
//! names no backend, and the profile no world: the plugins that make
//! worlds register a [`WorldPlugin`] beside their device plugins, each
//! declaring the profile tables it reads ([`WorldTable`]: `[world]`,
//! `[replay]`) with their parameters, held to the contract a device
//! section is ([`crate::plugin::params`]); the loader refuses a table no
//! world plugin declares, checks each against its schema, and the session
//! asks each plugin whether the profile is for it.

use crate::plugin::BodyMotion;
use crate::plugin::params::{ParamError, ParamSchema};
use crate::profile::Profile;
use exohal_core::{Leg, Terrain};
use std::any::Any;
use std::path::PathBuf;
use std::sync::Arc;

/// What the runner needs of the world besides the devices: to move it in
/// time, to know when it is over, and the truth for scoring.
pub trait World {
    /// Moves the world to `t_ns`.
    fn advance_to(&mut self, t_ns: u64);
    /// Whether the world has nothing more to give (the walk is over, the
    /// recording ended).
    fn finished(&self) -> bool;
    /// The true terrain under `leg` now, if the world knows it.
    fn truth(&self, leg: Leg) -> Option<Terrain>;
    /// How far the wearer has walked along the path, m, if the world knows
    /// it (for the cost of transport).
    fn distance_m(&self) -> Option<f64> {
        None
    }
}

/// Why a world did not open.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The profile has no table of this world (`world`, `replay`).
    #[error("the profile has no [{0}]")]
    NoTable(&'static str),
    /// A key of the world's tables whose value cannot work; the key is
    /// the profile's (`world.segments`, `replay.file`).
    #[error(transparent)]
    Param(#[from] ParamError),
    /// A recording to play back that cannot be read.
    #[error(transparent)]
    Recording(#[from] crate::record::reader::ReadError),
    /// A file that reads but holds no run to play back.
    #[error("{}: {why}", .path.display())]
    NoRun {
        /// The file.
        path: PathBuf,
        /// What it lacks.
        why: String,
    },
}

/// What device plugins downcast, from [`crate::BuildContext::world`], to
/// find the world they share.
pub type WorldHandle = Arc<dyn Any + Send + Sync>;

/// A world the session runs in.
pub struct RunWorld {
    /// What the runners advance and ask for the truth.
    pub world: Box<dyn World>,
    /// What the devices built for this run share with it.
    pub handle: WorldHandle,
    /// The simulated body, for wire-level emulators that follow it.
    pub body: Option<Arc<dyn BodyMotion>>,
    /// The share of the run done at a run time, 0-1 (the walk's distance,
    /// the recording's time).
    pub progress: Box<dyn Fn(u64) -> f64>,
    /// Why the world ended before its end, once the run is over (a
    /// recording cut short); `None` when it did not.
    pub stopped_early: Box<dyn Fn() -> Option<String>>,
}

/// A profile table a world plugin reads: its name, what it is for, and its
/// parameters, which the loader checks before the plugin sees the table.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldTable {
    /// The table's name in a profile (`world`, `course`, `replay`).
    pub name: &'static str,
    /// What it is for, a line (`exohal plugins list`).
    pub doc: &'static str,
    /// Its parameters.
    pub schema: ParamSchema,
    /// Whether a profile with this table asks for the plugin's world
    /// (`[world]` does; `[course]`, a real walk's path read by `eval`,
    /// does not).
    pub opens_world: bool,
}

/// A maker of worlds, registered with [`crate::Registry::register_world`].
pub trait WorldPlugin: Send + Sync {
    /// The plugin's name, for messages (`sim`, `replay`).
    fn name(&self) -> &'static str;

    /// The profile tables it reads. A name is meant to be one plugin's;
    /// where two declare it, the first registered checks it.
    fn tables(&self) -> Vec<WorldTable>;

    /// Whether `profile` asks for this plugin's world: it has one of the
    /// tables that open it.
    fn serves(&self, profile: &Profile) -> bool {
        self.tables()
            .iter()
            .any(|t| t.opens_world && profile.world_table(t.name).is_some())
    }

    /// The plugin's own checks of what it reads of `profile` (after each
    /// table passed its schema), before anything opens; an error's key is
    /// the profile's (`world.segments`, `course.path`), which the registry
    /// points at in the file. None by default: the schemas said it all.
    fn check(&self, _profile: &Profile) -> Result<(), ParamError> {
        Ok(())
    }

    /// Opens the world of `profile` (which it serves).
    fn open(&self, profile: &Profile) -> Result<RunWorld, WorldError>;
}
