//! safeturn: safe reinforcement learning with scene decomposition for an automated car
//! turning left at an urban T-intersection, on a SUMO-defined network.
//!
//! The pipeline (one decision every 0.1 s): a [`world::World`] (the mirror simulator or SUMO)
//! produces a ground-truth [`scene::Scene`]; the controller sees a perceived copy of it and a
//! [`policy::Policy`] picks one of the discrete ego accelerations.

pub mod behavior;
pub mod error;
pub mod eval;
pub mod geometry;
pub mod map;
pub mod params;
pub mod policy;
pub mod scenario;
pub mod scene;
pub mod seed;
pub mod world;

pub use error::{Error, Result};
