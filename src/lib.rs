//! safeturn: safe reinforcement learning with scene decomposition for an automated car
//! turning left at an urban T-intersection, on a SUMO-defined network.
//!
//! The pipeline (one decision every 0.1 s): a [`world::World`] (the mirror simulator or SUMO)
//! produces a ground-truth [`scene::Scene`]; the [`sensor::Sensor`] turns it into an
//! [`sensor::Observation`] (occlusion, misses, noise, phantoms), a [`belief::BeliefUpdater`]
//! folds the observations into a belief, and a [`policy::Policy`] picks one of the discrete ego
//! accelerations from the belief.

pub mod behavior;
pub mod belief;
pub mod bench;
pub mod checker;
pub mod env;
pub mod error;
pub mod eval;
pub mod fidelity;
pub mod geometry;
pub mod io;
pub mod map;
pub mod obstacles;
pub mod optim;
pub mod params;
pub mod policy;
pub mod render;
pub mod report;
pub mod rl;
pub mod rnn;
pub mod scenario;
pub mod scene;
pub mod seed;
pub mod sensor;
pub mod trace;
pub mod world;

pub use error::{Error, Result};
