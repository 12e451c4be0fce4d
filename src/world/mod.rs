//! Worlds the ego drives in: the standalone mirror simulator and Eclipse SUMO (libsumo). The
//! controller code is the same for all of them.

pub mod mirror;
pub mod spawn;
pub mod sumo;

use crate::error::{Error, Result};
use crate::map::Map;
use crate::scene::{Outcome, Scene};

pub use mirror::MirrorWorld;
pub use sumo::SumoWorld;

pub trait World {
    /// Starts a new episode whose randomness is fully determined by `seed`.
    fn reset(&mut self, seed: u64) -> Result<()>;
    /// Advances one step with the given ego acceleration (m/s²) and returns the outcome.
    fn step(&mut self, ego_accel: f64) -> Result<Outcome>;
    /// The ground-truth scene.
    fn scene(&self) -> &Scene;
    fn outcome(&self) -> Outcome;
    fn map(&self) -> &Map;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WorldKind {
    Mirror,
    Sumo,
}

impl WorldKind {
    pub const VALID: &'static str = "mirror, sumo";

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "mirror" => Ok(WorldKind::Mirror),
            "sumo" => Ok(WorldKind::Sumo),
            _ => Err(Error::UnknownWorld {
                name: s.into(),
                valid: Self::VALID.into(),
            }),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            WorldKind::Mirror => "mirror",
            WorldKind::Sumo => "sumo",
        }
    }
}
