//! Training and held-out data for the belief updaters, from the mirror simulator (issue 7 §1;
//! original-implementation.md §7.4): trajectories of up to 400 steps of 0.1 s with the ego
//! driving a random held-action policy (a uniformly random action held for 5 steps), at most
//! one car and one pedestrian appearing at random (0.05 per step), a random building and the
//! sensor on. Inputs are the observations, targets the true states and presence.
//!
//! Each trajectory draws one of three initial distributions (uniformly, from its own seed), so
//! that the data covers the evaluation scenarios' starts as well as the original's flow:
//! - *flow* (the original's `UrbanPOMDP` set-up): initial car and pedestrian each with the birth
//!   probability, building none/west/east;
//! - *occluded start* (scenario b's): one car on any route, hidden behind a building on its
//!   side, pedestrians appearing;
//! - *one car, one pedestrian* (scenarios a/c's): one car on any route, one pedestrian, random
//!   building.
//!
//! An episode ends early at the goal or a collision; its sequences are then shorter (no
//! padding). Trajectory i is seeded with `episode_seed(seed, "belief-data", i)`, so the data do
//! not depend on the number of threads.

use std::sync::Arc;

use rand::RngExt;
use rayon::prelude::*;

use super::encode::{Encoder, Kin, inputs_for, outputs_for};
use crate::error::Result;
use crate::map::Map;
use crate::params::Params;
use crate::rnn::Sequence;
use crate::scenario::{InitialCars, InitialPedestrians, ObstacleSpec, Scenario, SensorSpec};
use crate::scene::{Car, Pedestrian, Scene};
use crate::seed::{Stream, episode_seed, rng};
use crate::sensor::{Observation, Sensor};
use crate::world::{MirrorWorld, World};

/// How many steps the random ego policy holds an action.
pub const HOLD_STEPS: u32 = 5;

/// The original's training sensor: σ = 0.5 + 0.05·d (position and speed), false positives 0.05,
/// false negatives 0.1.
pub const ORIGINAL_TRAINING_SENSOR: SensorSpec = SensorSpec {
    perfect: false,
    pos_sigma: (0.5, 0.05),
    vel_sigma: (0.5, 0.05),
    false_positive_rate: 0.05,
    false_negative_rate: 0.1,
};

/// Parses a sensor name: evaluation (the scenarios' sensor, default), original (the original's
/// training sensor), default (the sensor library's default) or perfect.
pub fn parse_sensor(name: &str) -> Result<SensorSpec> {
    match name {
        "evaluation" => Ok(SensorSpec::EVALUATION),
        "original" => Ok(ORIGINAL_TRAINING_SENSOR),
        "default" => Ok(SensorSpec::DEFAULT),
        "perfect" => Ok(SensorSpec::PERFECT),
        _ => Err(crate::error::Error::InvalidArgument(format!(
            "unknown sensor '{name}'; valid: evaluation, original, default, perfect"
        ))),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DataConfig {
    pub trajectories: usize,
    pub steps: u32,
    pub seed: u64,
    pub birth: f64,
    #[serde(skip, default = "default_sensor")]
    pub sensor: SensorSpec,
}

fn default_sensor() -> SensorSpec {
    SensorSpec::EVALUATION
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig {
            trajectories: 300,
            steps: 400,
            seed: 1,
            birth: 0.05,
            sensor: SensorSpec::EVALUATION,
        }
    }
}

/// The scenario of trajectory variant `v` (0 flow, 1 occluded start, 2 one car + one pedestrian).
pub fn training_scenario(v: u32, birth: f64, sensor: SensorSpec) -> Scenario {
    let e = Scenario::get("e").expect("scenario e exists");
    let all = vec!["EW", "ES", "WE", "WS"];
    let base = Scenario {
        name: "belief-data",
        description: "belief training data: at most one car and one pedestrian",
        max_cars: 1,
        max_pedestrians: 1,
        car_birth: birth,
        pedestrian_birth: birth,
        sensor,
        ..e
    };
    match v {
        0 => base,
        1 => Scenario {
            initial_cars: InitialCars::One {
                routes: all,
                speeds: (0, 8),
            },
            obstacles: ObstacleSpec::OnCarSide,
            ..base
        },
        _ => Scenario {
            initial_cars: InitialCars::One {
                routes: all,
                speeds: (0, 8),
            },
            initial_pedestrians: InitialPedestrians::One,
            ..base
        },
    }
}

/// One simulated trajectory: the ground truth and the observation of every step.
#[derive(Debug, Clone)]
pub struct Episode {
    pub variant: u32,
    pub truths: Vec<Scene>,
    pub observations: Vec<Observation>,
}

/// Simulates trajectory `index` of the data set `cfg`.
pub fn simulate(map: &Arc<Map>, params: &Params, cfg: &DataConfig, index: u64) -> Result<Episode> {
    let seed = episode_seed(cfg.seed, "belief-data", index);
    let mut pr = rng(seed, Stream::Policy);
    let variant = pr.random_range(0..3u32);
    let sc = training_scenario(variant, cfg.birth, cfg.sensor);
    let mut params = *params;
    params.max_steps = params.max_steps.max(cfg.steps);
    let mut world = MirrorWorld::new(map.clone(), params, sc);
    let mut sensor = Sensor::new(cfg.sensor)?;
    world.reset(seed)?;
    sensor.reset(seed);
    let mut truths = Vec::new();
    let mut observations = Vec::new();
    let mut action = 0;
    for t in 0..cfg.steps {
        if world.outcome().is_terminal() {
            break;
        }
        observations.push(sensor.observe(map, world.scene()));
        truths.push(world.scene().clone());
        if t % HOLD_STEPS == 0 {
            action = pr.random_range(0..params.ego_actions.len());
        }
        world.step(params.ego_actions[action])?;
    }
    Ok(Episode {
        variant,
        truths,
        observations,
    })
}

/// Simulates trajectories `range` in parallel (identical for any thread count).
pub fn simulate_many(
    map: &Arc<Map>,
    params: &Params,
    cfg: &DataConfig,
    range: std::ops::Range<u64>,
) -> Result<Vec<Episode>> {
    range
        .into_par_iter()
        .map(|i| simulate(map, params, cfg, i))
        .collect()
}

pub fn car_kin(c: &Car) -> Kin {
    Kin {
        pos: c.pos,
        heading: c.heading,
        speed: c.speed,
    }
}

pub fn ped_kin(p: &Pedestrian) -> Kin {
    Kin {
        pos: p.pos,
        heading: p.heading,
        speed: p.speed,
    }
}

/// The entity kinds, each with its own ensemble.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Car,
    Pedestrian,
}

/// The training sequence of one entity slot of an episode: the slot's detection (the true
/// entity or a phantom of that kind) as input, the true entity as target.
pub fn sequence(enc: &Encoder, ep: &Episode, kind: Kind) -> Sequence<f32> {
    sequence_slots(enc, ep, &[kind])
}

/// The training sequence of a network with one entity slot per entry of `slots` (the joint
/// model: `[Car, Pedestrian]`): per slot, the first detection of that kind (the true entity
/// or a phantom) as input and the first true entity of that kind as target, masked per slot.
pub fn sequence_slots(enc: &Encoder, ep: &Episode, slots: &[Kind]) -> Sequence<f32> {
    let n = ep.truths.len();
    let (ni, no, ns) = (
        inputs_for(slots.len()),
        outputs_for(slots.len()),
        slots.len(),
    );
    let mut s = Sequence {
        inputs: vec![0.0; n * ni],
        targets: vec![0.0; n * no],
        present: Vec::with_capacity(n * ns),
        slots: ns,
    };
    let mut seen = Vec::with_capacity(ns);
    let mut real = Vec::with_capacity(ns);
    for (t, (truth, obs)) in ep.truths.iter().zip(&ep.observations).enumerate() {
        seen.clear();
        real.clear();
        for kind in slots {
            match kind {
                Kind::Car => {
                    seen.push(obs.scene.cars.first().map(car_kin));
                    real.push(truth.cars.first().map(car_kin));
                }
                Kind::Pedestrian => {
                    seen.push(obs.scene.pedestrians.first().map(ped_kin));
                    real.push(truth.pedestrians.first().map(ped_kin));
                }
            }
        }
        enc.input_slots(
            &truth.ego,
            &seen,
            truth.obstacles.first(),
            &mut s.inputs[t * ni..(t + 1) * ni],
        );
        enc.target_slots(&real, &mut s.targets[t * no..(t + 1) * no]);
        s.present.extend(real.iter().map(Option::is_some));
    }
    s
}
