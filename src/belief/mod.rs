//! Belief updaters: what the controller believes about the scene, updated from the sensor's
//! observations. Policies act on the belief, never on the ground truth.
//!
//! The first updater passes the latest observation through (the original's
//! `PreviousObservationUpdater`, the paper's "no updater" rows); later ones (trackers, the
//! ensemble of RNNs) implement the same trait.

use crate::error::{Error, Result};
use crate::geometry::v2;
use crate::map::Map;
use crate::scene::{EgoState, Scene};
use crate::sensor::Observation;

/// The controller's belief. For now its most likely scene only; ensembles and probabilities of
/// presence come with later updaters.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    scene: Scene,
}

impl Belief {
    pub fn new(scene: Scene) -> Self {
        Belief { scene }
    }

    /// A belief with no road user and the ego at the origin (before the first update).
    pub fn empty() -> Self {
        Belief {
            scene: Scene {
                step: 0,
                ego: EgoState {
                    s: 0.0,
                    speed: 0.0,
                    pos: v2(0.0, 0.0),
                    heading: 0.0,
                },
                cars: vec![],
                pedestrians: vec![],
                obstacles: vec![],
            },
        }
    }

    /// The most likely scene: what a scene-based policy acts on.
    pub fn most_likely(&self) -> &Scene {
        &self.scene
    }
}

pub trait BeliefUpdater: Send {
    fn name(&self) -> &'static str;
    /// Called at the start of every episode.
    fn reset(&mut self, seed: u64);
    /// Incorporates the observation of the current step.
    fn update(&mut self, map: &Map, observation: &Observation);
    fn belief(&self) -> &Belief;
}

/// Believes the latest observation: noise, misses, phantoms and occlusions included.
#[derive(Debug, Clone)]
pub struct PreviousObservation {
    belief: Belief,
}

impl Default for PreviousObservation {
    fn default() -> Self {
        PreviousObservation {
            belief: Belief::empty(),
        }
    }
}

impl BeliefUpdater for PreviousObservation {
    fn name(&self) -> &'static str {
        "previous"
    }

    fn reset(&mut self, _seed: u64) {
        self.belief = Belief::empty();
    }

    fn update(&mut self, _map: &Map, observation: &Observation) {
        self.belief.scene.clone_from(&observation.scene);
    }

    fn belief(&self) -> &Belief {
        &self.belief
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpdaterKind {
    Previous,
}

impl UpdaterKind {
    pub const VALID: &'static str = "previous";

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "previous" => Ok(UpdaterKind::Previous),
            _ => Err(Error::UnknownUpdater {
                name: s.into(),
                valid: Self::VALID.into(),
            }),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            UpdaterKind::Previous => "previous",
        }
    }

    pub fn build(self) -> Box<dyn BeliefUpdater> {
        match self {
            UpdaterKind::Previous => Box::new(PreviousObservation::default()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_updater_lists_valid_ones() {
        let e = UpdaterKind::parse("rnn").unwrap_err().to_string();
        assert!(e.contains("'rnn'") && e.contains("previous"), "{e}");
        assert_eq!(UpdaterKind::parse("previous").unwrap().name(), "previous");
    }
}
