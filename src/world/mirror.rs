//! The mirror simulator: a standalone model of the SUMO intersection, on the same map, with the
//! paper's behaviour models. Kinematics are SUMO's default Euler update: v' = v + a·dt clamped
//! to [0, speed limit], then s' = s + v'·dt.
//!
//! Buildings come from the scenario's [`ObstacleSpec`] and are drawn from the world's random
//! stream at the start of an episode:
//! - `None`: no building.
//! - `OnCarSide` (scenario b): the building stands on the side the single initial car comes
//!   from (west for a car from the west, east for one from the east), with a width drawn from
//!   the scenario's widths. The paper generates the initial scene "such that the incoming car is
//!   always occluded": while the car is visible from the ego's front bumper, its initial
//!   position is redrawn (same distribution, same speed), up to [`OCCLUDED_START_TRIES`] times;
//!   if it is still visible, it is put where its route enters the window (the farthest start,
//!   occluded by any building of the scenario table).
//! - `Random` (scenario e): none, west or east with probability 1/3 each, random width.

use std::sync::Arc;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::behavior::{Agent, SceneIndex, advance, driver_accel, noise_applies, pedestrian_speed};
use crate::error::Result;
use crate::map::{Map, RouteId};
use crate::obstacles::{Side, building, random_width};
use crate::params::Params;
use crate::scenario::{InitialCars, InitialPedestrians, ObstacleSpec, Scenario};
use crate::scene::{Car, EgoState, EntityId, OnCrossing, Outcome, Pedestrian, Scene};
use crate::seed::{Stream, rng};

use super::World;

/// How often scenario b redraws the initial car's position to start it occluded.
pub const OCCLUDED_START_TRIES: u32 = 100;

pub struct MirrorWorld {
    map: Arc<Map>,
    params: Params,
    scenario: Scenario,
    rng: ChaCha8Rng,
    scene: Scene,
    outcome: Outcome,
    next_id: EntityId,
    accel_noise: Normal<f64>,
}

impl MirrorWorld {
    pub fn new(map: Arc<Map>, params: Params, scenario: Scenario) -> Self {
        let ego = Self::ego_at(
            &map,
            map.ego().stop_line_s - map.vtypes.ego.length / 2.0,
            0.0,
        );
        let accel_noise = Normal::new(0.0, params.car_accel_noise.max(0.0)).expect("finite noise");
        MirrorWorld {
            map,
            params,
            scenario,
            rng: rng(0, Stream::World),
            scene: Scene {
                step: 0,
                ego,
                cars: vec![],
                pedestrians: vec![],
                obstacles: vec![],
            },
            outcome: Outcome::Running,
            next_id: 1,
            accel_noise,
        }
    }

    /// Starts an episode from a given ground-truth scene (cars must carry their routes);
    /// appearances and noise then follow the scenario with the seed's stream.
    pub fn reset_to(&mut self, seed: u64, scene: Scene) -> Result<()> {
        if scene.cars.iter().any(|c| c.route.is_none()) {
            return Err(crate::error::Error::InvalidArgument(
                "a mirror scene needs every car's route".into(),
            ));
        }
        self.rng = rng(seed, Stream::World);
        let max_id = scene
            .cars
            .iter()
            .map(|c| c.id)
            .chain(scene.pedestrians.iter().map(|p| p.id))
            .max();
        self.next_id = max_id.map_or(1, |m| m + 1);
        self.scene = scene;
        self.outcome = self.evaluate_outcome();
        Ok(())
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    fn ego_at(map: &Map, s: f64, speed: f64) -> EgoState {
        let (pos, heading) = map.ego().pose(s);
        EgoState {
            s,
            speed,
            pos,
            heading,
        }
    }

    fn car_on(&mut self, route: RouteId, s: f64, speed: f64) -> Car {
        let id = self.next_id;
        self.next_id += 1;
        self.car_at(id, route, s, speed)
    }

    fn car_at(&self, id: EntityId, route: RouteId, s: f64, speed: f64) -> Car {
        let (pos, heading) = self.map.routes[route].pose(s);
        Car {
            id,
            pos,
            heading,
            speed,
            route: Some((route, s)),
        }
    }

    /// Whether a car may be placed at (route, s) without overlapping or crowding another vehicle.
    fn has_room(&self, route: RouteId, s: f64) -> bool {
        let (p, _) = self.map.routes[route].pose(s);
        let clearance = self.map.vtypes.car.length + self.params.spawn_gap;
        (self.scene.ego.pos - p).norm() > clearance
            && self
                .scene
                .cars
                .iter()
                .all(|c| (c.pos - p).norm() > clearance)
    }

    fn pedestrian_on(&mut self, crossing: usize, s: f64, dir: f64, speed: f64) -> Pedestrian {
        let c = &self.map.crossings[crossing];
        let half = (c.width / 2.0 - self.params.pedestrian.lateral_margin).max(0.0);
        let t = if half > 0.0 {
            self.rng.random_range(-half..=half)
        } else {
            0.0
        };
        let on = OnCrossing {
            crossing,
            s,
            t,
            dir,
        };
        let (pos, heading) = Self::pedestrian_pose(&self.map, on);
        let id = self.next_id;
        self.next_id += 1;
        Pedestrian {
            id,
            pos,
            heading,
            speed,
            on: Some(on),
        }
    }

    fn pedestrian_pose(map: &Map, on: OnCrossing) -> (crate::geometry::Vec2, f64) {
        let (pos, h) = map.crossings[on.crossing].path.to_world(on.s, on.t);
        (
            pos,
            if on.dir >= 0.0 {
                h
            } else {
                crate::geometry::wrap_angle(h + std::f64::consts::PI)
            },
        )
    }

    fn random_speed(&mut self, (lo, hi): (u32, u32)) -> f64 {
        f64::from(self.rng.random_range(lo..=hi))
    }

    fn spawn_pedestrian(&mut self, anywhere: bool) {
        let k = self.rng.random_range(0..self.map.crossings.len());
        let dir = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let len = self.map.crossings[k].path.length();
        let s = if anywhere {
            self.rng.random_range(0.0..=len)
        } else if dir > 0.0 {
            0.0
        } else {
            len
        };
        let v = self
            .rng
            .random_range(0.0..=self.params.pedestrian.v_spawn_max);
        let p = self.pedestrian_on(k, s, dir, v);
        self.scene.pedestrians.push(p);
    }

    fn spawn_car_at_entry(&mut self) {
        let routes = &self.map.car_routes;
        let r = routes[self.rng.random_range(0..routes.len())];
        let v = self.random_speed(self.scenario.birth_speeds);
        let s = self.map.routes[r].window_entry_s;
        if self.has_room(r, s) {
            let car = self.car_on(r, s, v);
            self.scene.cars.push(car);
        }
    }

    fn place_building(&mut self, side: Side) -> Result<()> {
        let width = random_width(&mut self.rng, &self.scenario.obstacle_widths)?;
        let b = building(&self.map, side, width)?;
        self.scene.obstacles.push(b);
        Ok(())
    }

    fn car_visible(&self, car: &Car) -> bool {
        crate::sensor::visible(&self.map, &self.scene, car.pos)
    }

    fn initial_scene(&mut self) -> Result<()> {
        match self.scenario.initial_cars.clone() {
            InitialCars::None => {}
            InitialCars::One { routes, speeds } => {
                let id = routes[self.rng.random_range(0..routes.len())];
                let r = self
                    .map
                    .route_by_id(id)
                    .expect("scenario routes exist in the route file");
                let route = &self.map.routes[r];
                let (entry, span) = (
                    route.window_entry_s,
                    (route.stop_line_s - route.window_entry_s).floor() as u32,
                );
                let s = entry + f64::from(self.rng.random_range(0..=span));
                let v = self.random_speed(speeds);
                let mut car = self.car_on(r, s, v);
                if self.scenario.obstacles == ObstacleSpec::OnCarSide {
                    self.place_building(Side::of_route(&self.map, r)?)?;
                    let mut tries = 0;
                    while self.car_visible(&car) && tries < OCCLUDED_START_TRIES {
                        let s = entry + f64::from(self.rng.random_range(0..=span));
                        car = self.car_at(car.id, r, s, v);
                        tries += 1;
                    }
                    if self.car_visible(&car) {
                        car = self.car_at(car.id, r, entry, v);
                    }
                }
                self.scene.cars.push(car);
            }
            InitialCars::Random => {
                for _ in 0..self.scenario.max_cars {
                    if !self.rng.random_bool(self.scenario.car_birth) {
                        continue;
                    }
                    let routes = &self.map.car_routes;
                    let r = routes[self.rng.random_range(0..routes.len())];
                    let route = &self.map.routes[r];
                    let steps = ((route.window_exit_s - route.window_entry_s) / 0.5).floor() as u32;
                    let s =
                        route.window_entry_s + 0.5 * f64::from(self.rng.random_range(0..=steps));
                    let v = self.random_speed(self.scenario.birth_speeds);
                    if self.has_room(r, s) {
                        let car = self.car_on(r, s, v);
                        self.scene.cars.push(car);
                    }
                }
            }
        }
        match self.scenario.obstacles {
            ObstacleSpec::None => {}
            ObstacleSpec::OnCarSide => {
                if self.scene.obstacles.is_empty() {
                    return Err(crate::error::Error::InvalidArgument(format!(
                        "scenario {}: a building on the car's side needs exactly one initial car",
                        self.scenario.name
                    )));
                }
            }
            ObstacleSpec::Random => match self.rng.random_range(0..3u32) {
                0 => {}
                1 => self.place_building(Side::West)?,
                _ => self.place_building(Side::East)?,
            },
        }
        match self.scenario.initial_pedestrians {
            InitialPedestrians::None => {}
            InitialPedestrians::One => self.spawn_pedestrian(true),
            InitialPedestrians::Random => {
                for _ in 0..self.scenario.max_pedestrians {
                    if self.rng.random_bool(self.scenario.pedestrian_birth) {
                        self.spawn_pedestrian(true);
                    }
                }
            }
        }
        Ok(())
    }

    fn evaluate_outcome(&self) -> Outcome {
        if self.scene.ego_collides(&self.map) {
            Outcome::Collision
        } else if self.scene.ego.s >= self.map.ego().window_exit_s {
            Outcome::Goal
        } else if self.scene.step >= self.params.max_steps {
            Outcome::Timeout
        } else {
            Outcome::Running
        }
    }
}

impl World for MirrorWorld {
    fn reset(&mut self, seed: u64) -> Result<()> {
        self.rng = rng(seed, Stream::World);
        self.next_id = 1;
        self.scene = Scene {
            step: 0,
            ego: Self::ego_at(
                &self.map,
                self.map.ego().stop_line_s - self.map.vtypes.ego.length / 2.0,
                0.0,
            ),
            cars: vec![],
            pedestrians: vec![],
            obstacles: vec![],
        };
        self.initial_scene()?;
        self.outcome = self.evaluate_outcome();
        Ok(())
    }

    fn step(&mut self, ego_accel: f64) -> Result<Outcome> {
        if self.outcome.is_terminal() {
            return Ok(self.outcome);
        }
        let (map, p) = (&*self.map, &self.params);
        let dt = p.dt;
        let idx = SceneIndex::new(map, &self.scene);

        // Decisions on the current scene, then simultaneous moves.
        let car_accels: Vec<f64> = (0..self.scene.cars.len())
            .map(|i| driver_accel(map, p, &p.car, &self.scene, &idx, Agent::Car(i)))
            .collect();
        let ped_speeds: Vec<f64> = (0..self.scene.pedestrians.len())
            .map(|i| pedestrian_speed(map, p, &self.scene, &idx, i))
            .collect();

        let ego = &mut self.scene.ego;
        (ego.s, ego.speed) = advance(ego.s, ego.speed, ego_accel, dt, p.speed_limit);
        let (pos, heading) = map.ego().pose(ego.s);
        ego.pos = pos;
        ego.heading = heading;

        for (car, a) in self.scene.cars.iter_mut().zip(car_accels) {
            // A car holding its brake at standstill does not creep; otherwise the rule's
            // acceleration gets Gaussian noise (paper §III-A).
            let noise = self.accel_noise.sample(&mut self.rng);
            let a = if noise_applies(car.speed, a) {
                a + noise
            } else {
                a
            };
            let (route, s) = car.route.expect("mirror cars know their route");
            let (s, v) = advance(s, car.speed, a, dt, p.speed_limit);
            car.speed = v;
            car.route = Some((route, s));
            let (pos, heading) = map.routes[route].pose(s);
            car.pos = pos;
            car.heading = heading;
        }
        for (ped, v) in self.scene.pedestrians.iter_mut().zip(ped_speeds) {
            let Some(mut on) = ped.on else { continue };
            ped.speed = v;
            on.s += on.dir * v * dt;
            ped.on = Some(on);
            let (pos, heading) = Self::pedestrian_pose(map, on);
            ped.pos = pos;
            ped.heading = heading;
        }

        // Leave the window; then appear.
        let car_len = map.vtypes.car.length;
        self.scene.cars.retain(|c| {
            let (r, s) = c.route.unwrap();
            s - car_len / 2.0 <= map.routes[r].window_exit_s
        });
        self.scene.pedestrians.retain(|ped| {
            ped.on
                .is_some_and(|on| on.s >= 0.0 && on.s <= map.crossings[on.crossing].path.length())
        });
        if self.scene.cars.len() < self.scenario.max_cars
            && self.rng.random_bool(self.scenario.car_birth)
        {
            self.spawn_car_at_entry();
        }
        if self.scene.pedestrians.len() < self.scenario.max_pedestrians
            && self.rng.random_bool(self.scenario.pedestrian_birth)
        {
            self.spawn_pedestrian(false);
        }

        self.scene.step += 1;
        self.outcome = self.evaluate_outcome();
        Ok(self.outcome)
    }

    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn outcome(&self) -> Outcome {
        self.outcome
    }

    fn map(&self) -> &Map {
        &self.map
    }
}
