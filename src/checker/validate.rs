//! Monte Carlo validation of P_S: from sampled canonical states, the mirror simulator follows
//! the safest policy (argmax P_S at every 0.1 s step) and the empirical success rate is set
//! against the predicted value.

use std::sync::Arc;

use rand::RngExt;
use rayon::prelude::*;
use serde::Serialize;

use super::grid::GridState;
use super::model::{CheckerParams, scene_of};
use super::{PsTable, safest_action};
use crate::error::Result;
use crate::map::Map;
use crate::params::Params;
use crate::scenario::{InitialCars, InitialPedestrians, ObstacleSpec, Scenario, SensorSpec};
use crate::scene::Outcome;
use crate::seed::{Stream, rng, splitmix64};
use crate::world::{MirrorWorld, World};

/// The canonical scenario in the mirror: at most one car and one pedestrian, appearing at the
/// model's rates converted to 0.1 s steps, perfect sensing, no building.
pub fn canonical_scenario(params: &Params, checker: &CheckerParams) -> Scenario {
    let per_step = |p: f64| 1.0 - (1.0 - p).powf(params.dt / checker.dt);
    Scenario {
        name: "canonical",
        description: "ego, at most one car and one pedestrian, model-checker birth rates",
        max_cars: 1,
        max_pedestrians: 1,
        car_birth: per_step(checker.car_birth),
        pedestrian_birth: per_step(checker.ped_birth),
        birth_speeds: checker.birth_speeds,
        initial_cars: InitialCars::None,
        initial_pedestrians: InitialPedestrians::None,
        obstacles: ObstacleSpec::None,
        obstacle_widths: vec![],
        sensor: SensorSpec::PERFECT,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    pub state: usize,
    pub predicted: f64,
    pub successes: u32,
    pub episodes: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CalibrationRow {
    pub lo: f64,
    pub hi: f64,
    pub states: usize,
    pub predicted_mean: f64,
    pub empirical: f64,
    /// Standard error of the empirical rate (episodes pooled).
    pub empirical_se: f64,
}

/// Runs `episodes` mirror episodes from each of `n_states` random non-terminal grid states.
pub fn validate(
    map: &Arc<Map>,
    params: &Params,
    table: &PsTable,
    n_states: usize,
    episodes: u32,
    max_steps: u32,
    seed: u64,
) -> Result<Vec<Sample>> {
    let g = &table.grid;
    let checker = table.meta.checker;
    let scenario = canonical_scenario(params, &checker);
    let world_params = Params {
        max_steps,
        ..*params
    };
    let mut pick = rng(seed, Stream::Policy);
    let mut states = Vec::with_capacity(n_states);
    while states.len() < n_states {
        let st = pick.random_range(0..g.n_states());
        let d: GridState = g.decode(st);
        let scene = scene_of(map, g, &d);
        let terminal = scene.ego_collides(map) || scene.ego.s >= map.ego().window_exit_s;
        if !terminal {
            states.push((st, scene));
        }
    }
    states
        .into_par_iter()
        .map(|(st, scene)| {
            let ps = table.ps_pair(map, &scene, scene.cars.first(), scene.pedestrians.first());
            let predicted = ps.iter().fold(0.0f64, |m, &x| m.max(x));
            let mut world = MirrorWorld::new(map.clone(), world_params, scenario.clone());
            let mut successes = 0;
            for k in 0..episodes {
                world.reset_to(
                    splitmix64(seed ^ (st as u64) << 8 ^ u64::from(k)),
                    scene.clone(),
                )?;
                while !world.outcome().is_terminal() {
                    let s = world.scene();
                    let ps = table.ps_pair(map, s, s.cars.first(), s.pedestrians.first());
                    world.step(params.ego_actions[safest_action(&ps)])?;
                }
                successes += u32::from(world.outcome() == Outcome::Goal);
            }
            Ok(Sample {
                state: st,
                predicted,
                successes,
                episodes,
            })
        })
        .collect()
}

/// Pools samples into bins of predicted P_S.
pub fn calibration(samples: &[Sample], edges: &[f64]) -> Vec<CalibrationRow> {
    edges
        .windows(2)
        .map(|w| {
            let inside: Vec<&Sample> = samples
                .iter()
                .filter(|s| {
                    s.predicted >= w[0]
                        && (s.predicted < w[1] || (w[1] >= 1.0 && s.predicted <= 1.0))
                })
                .collect();
            let n = inside.len().max(1) as f64;
            let eps: u32 = inside.iter().map(|s| s.episodes).sum();
            let succ: u32 = inside.iter().map(|s| s.successes).sum();
            let p = if eps > 0 {
                f64::from(succ) / f64::from(eps)
            } else {
                0.0
            };
            CalibrationRow {
                lo: w[0],
                hi: w[1],
                states: inside.len(),
                predicted_mean: inside.iter().map(|s| s.predicted).sum::<f64>() / n,
                empirical: p,
                empirical_se: if eps > 0 {
                    (p * (1.0 - p) / f64::from(eps)).sqrt()
                } else {
                    0.0
                },
            }
        })
        .collect()
}
