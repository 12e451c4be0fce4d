//! The paper's five evaluation scenarios (a–e) as one table, used by the mirror simulator and
//! by the SUMO runner. How the original configured them: original-implementation.md §9.

use serde::Serialize;

use crate::error::{Error, Result};

/// The ego's sensor settings (the model is in [`crate::sensor`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SensorSpec {
    pub perfect: bool,
    /// Position noise standard deviation: `base + per_m * distance` (m), the distance being
    /// from the ego's front bumper centre to the target's centre.
    pub pos_sigma: (f64, f64),
    /// Speed noise standard deviation: `base + per_m * distance` (m/s).
    pub vel_sigma: (f64, f64),
    pub false_positive_rate: f64,
    pub false_negative_rate: f64,
}

impl SensorSpec {
    pub const PERFECT: SensorSpec = SensorSpec {
        perfect: true,
        pos_sigma: (0.0, 0.0),
        vel_sigma: (0.0, 0.0),
        false_positive_rate: 0.0,
        false_negative_rate: 0.0,
    };
    /// The sensor library's default (original-implementation.md §5): σ = 0.5 + 0.1·d for both
    /// position (m) and speed (m/s), rates 0.1.
    pub const DEFAULT: SensorSpec = SensorSpec {
        perfect: false,
        pos_sigma: (0.5, 0.1),
        vel_sigma: (0.5, 0.1),
        false_positive_rate: 0.1,
        false_negative_rate: 0.1,
    };
    /// The evaluation scenarios' noisy sensor (paper §IV-A: 0.5 m, 0.5 m/s, rates 0.1).
    pub const EVALUATION: SensorSpec = SensorSpec {
        perfect: false,
        pos_sigma: (0.5, 0.0),
        vel_sigma: (0.5, 0.0),
        false_positive_rate: 0.1,
        false_negative_rate: 0.1,
    };
}

/// Where the scenario puts an occluding building.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleSpec {
    None,
    /// On the side of the single approaching car, so that it starts occluded (scenario b).
    OnCarSide,
    /// None, west or east with probability 1/3 each, random width (scenario e).
    Random,
}

/// How the episode's first cars are placed.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialCars {
    None,
    /// One car on a route drawn uniformly from `routes`, at an integer number of metres from
    /// the window entry along its approach lane, with an integer speed in `speeds`.
    One {
        routes: Vec<&'static str>,
        speeds: (u32, u32),
    },
    /// For each of `max_cars`, with the birth probability, a car anywhere on a random route
    /// inside the window with a speed from the birth speeds.
    Random,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialPedestrians {
    None,
    /// One pedestrian on a random crossing and direction, uniform position on its path, speed
    /// uniform in [0, v_spawn_max].
    One,
    /// For each of `max_pedestrians`, with the birth probability, as `One`.
    Random,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    pub name: &'static str,
    pub description: &'static str,
    pub max_cars: usize,
    pub max_pedestrians: usize,
    /// Probability per step that a new car appears where a random route enters the window.
    pub car_birth: f64,
    /// Probability per step that a new pedestrian appears at a random end of a random crossing.
    pub pedestrian_birth: f64,
    /// Integer speeds (m/s) of appearing cars, uniform over the inclusive range.
    pub birth_speeds: (u32, u32),
    pub initial_cars: InitialCars,
    pub initial_pedestrians: InitialPedestrians,
    pub obstacles: ObstacleSpec,
    /// Widths (m) an obstacle is drawn from, uniformly.
    pub obstacle_widths: Vec<f64>,
    pub sensor: SensorSpec,
}

pub const SCENARIO_NAMES: [&str; 5] = ["a", "b", "c", "d", "e"];

impl Scenario {
    pub fn get(name: &str) -> Result<Scenario> {
        let straight = vec!["WE", "EW"];
        let base = Scenario {
            name: "a",
            description: "perception noise: one car going straight from the east or the west",
            max_cars: 1,
            max_pedestrians: 0,
            car_birth: 0.0,
            pedestrian_birth: 0.0,
            birth_speeds: (4, 7),
            initial_cars: InitialCars::One {
                routes: straight.clone(),
                speeds: (0, 8),
            },
            initial_pedestrians: InitialPedestrians::None,
            obstacles: ObstacleSpec::None,
            obstacle_widths: vec![18.75],
            sensor: SensorSpec::EVALUATION,
        };
        Ok(match name {
            "a" => base,
            "b" => Scenario {
                name: "b",
                description: "occlusion: as (a) with a building on the approaching car's side, car initially hidden",
                obstacles: ObstacleSpec::OnCarSide,
                ..base
            },
            "c" => Scenario {
                name: "c",
                description: "car-pedestrian interaction: one car on any route, one pedestrian, perfect sensing",
                max_pedestrians: 1,
                initial_cars: InitialCars::One {
                    routes: vec!["EW", "ES", "WE", "WS"],
                    speeds: (0, 8),
                },
                initial_pedestrians: InitialPedestrians::One,
                sensor: SensorSpec::PERFECT,
                ..base
            },
            "d" => Scenario {
                name: "d",
                description: "ego-car interaction: one car from the east turning left, perfect sensing",
                initial_cars: InitialCars::One {
                    routes: vec!["ES"],
                    speeds: (0, 8),
                },
                sensor: SensorSpec::PERFECT,
                ..base
            },
            "e" => Scenario {
                name: "e",
                description: "scalability: flows of cars and pedestrians (0.1 per step), random building, noisy sensing",
                max_cars: 3,
                max_pedestrians: 3,
                car_birth: 0.1,
                pedestrian_birth: 0.1,
                initial_cars: InitialCars::Random,
                initial_pedestrians: InitialPedestrians::Random,
                obstacles: ObstacleSpec::Random,
                obstacle_widths: vec![25.0, 12.5, 6.25, 18.75],
                ..base
            },
            _ => {
                return Err(Error::UnknownScenario {
                    name: name.to_string(),
                    valid: format!("{}, all", SCENARIO_NAMES.join(", ")),
                });
            }
        })
    }

    /// The Q-networks' training environment (paper §III-B): the canonical scenario with at most
    /// one car and one pedestrian, perfect observation, no building. Each episode starts with
    /// one car on any route (as scenario c) and one pedestrian; after one leaves, a new one
    /// appears with probability `birth` per 0.1 s step. Not part of `--scenario all`.
    pub fn canonical(birth: f64) -> Scenario {
        Scenario {
            name: "canonical",
            description: "training: ego, at most one car and one pedestrian, births, perfect sensing",
            max_cars: 1,
            max_pedestrians: 1,
            car_birth: birth,
            pedestrian_birth: birth,
            birth_speeds: (4, 7),
            initial_cars: InitialCars::One {
                routes: vec!["EW", "ES", "WE", "WS"],
                speeds: (0, 8),
            },
            initial_pedestrians: InitialPedestrians::One,
            obstacles: ObstacleSpec::None,
            obstacle_widths: vec![18.75],
            sensor: SensorSpec::PERFECT,
        }
    }

    /// Parses `a|b|c|d|e|all` (or a comma-separated list) into scenarios.
    pub fn parse_list(spec: &str) -> Result<Vec<Scenario>> {
        if spec == "all" {
            return SCENARIO_NAMES.iter().map(|n| Scenario::get(n)).collect();
        }
        let list: Vec<Scenario> = spec
            .split(',')
            .map(|n| Scenario::get(n.trim()))
            .collect::<Result<_>>()?;
        if list.is_empty() {
            return Err(Error::UnknownScenario {
                name: spec.into(),
                valid: "a, b, c, d, e, all".into(),
            });
        }
        Ok(list)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_has_five_scenarios() {
        let all = Scenario::parse_list("all").unwrap();
        assert_eq!(
            all.iter().map(|s| s.name).collect::<Vec<_>>(),
            SCENARIO_NAMES
        );
        assert!(all[2].sensor.perfect && all[3].sensor.perfect && !all[4].sensor.perfect);
        assert_eq!(all[4].max_cars, 3);
    }

    #[test]
    fn unknown_scenario_lists_valid_ones() {
        let e = Scenario::get("z").unwrap_err().to_string();
        assert!(e.contains("'z'") && e.contains("a, b, c, d, e, all"), "{e}");
    }
}
