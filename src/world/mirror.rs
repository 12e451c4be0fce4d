//! The mirror simulator: a standalone model of the SUMO intersection, on the same map, with the
//! paper's behaviour models. Kinematics are SUMO's default Euler update: v' = v + a·dt clamped
//! to [0, speed limit], then s' = s + v'·dt.
//!
//! The initial scene and the births come from [`super::spawn`], shared with SUMO.

use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::behavior::{Agent, SceneIndex, advance, driver_accel, noise_applies, pedestrian_speed};
use crate::error::Result;
use crate::map::{Map, RouteId};
use crate::params::Params;
use crate::scenario::Scenario;
use crate::scene::{Car, EgoState, EntityId, Obstacle, OnCrossing, Outcome, Pedestrian, Scene};
use crate::seed::{Stream, rng};

use super::World;
use super::spawn::{self, PedestrianDraw, Populate};

pub use super::spawn::OCCLUDED_START_TRIES;

/// ChaCha stream of the cars' acceleration noise, apart from the world stream's draws (scene,
/// births) so that both worlds see the same births whatever their cars do. Not one of
/// [`Stream`]'s values.
const CAR_NOISE_STREAM: u64 = 16;

/// The generator of an episode's car acceleration noise (the mirror's and SUMO's).
pub fn car_noise_rng(seed: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(CAR_NOISE_STREAM);
    r
}

pub struct MirrorWorld {
    map: Arc<Map>,
    params: Params,
    scenario: Scenario,
    rng: ChaCha8Rng,
    noise_rng: ChaCha8Rng,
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
            noise_rng: car_noise_rng(0),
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
        self.noise_rng = car_noise_rng(seed);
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
        self.noise_rng = car_noise_rng(seed);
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
        spawn::initial_scene(self)?;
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
            let noise = self.accel_noise.sample(&mut self.noise_rng);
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
        let ego_step = self.params.ego_step();
        self.scene.cars.retain(|c| {
            let (r, s) = c.route.unwrap();
            s <= map.car_exit_s(r, ego_step)
        });
        self.scene.pedestrians.retain(|ped| {
            ped.on
                .is_some_and(|on| on.s >= 0.0 && on.s <= map.crossings[on.crossing].path.length())
        });
        spawn::births(self)?;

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

impl Populate for MirrorWorld {
    fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }

    fn shared_map(&self) -> Arc<Map> {
        self.map.clone()
    }

    fn params(&self) -> &Params {
        &self.params
    }

    fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    fn truth(&self) -> &Scene {
        &self.scene
    }

    fn add_car(&mut self, route: RouteId, s: f64, v: f64) -> Result<bool> {
        let car = self.car_on(route, s, v);
        self.scene.cars.push(car);
        Ok(true)
    }

    fn add_pedestrian(&mut self, d: PedestrianDraw, _anywhere: bool) -> Result<()> {
        let on = OnCrossing {
            crossing: d.crossing,
            s: d.s,
            t: d.t,
            dir: d.dir,
        };
        let (pos, heading) = Self::pedestrian_pose(&self.map, on);
        let id = self.next_id;
        self.next_id += 1;
        self.scene.pedestrians.push(Pedestrian {
            id,
            pos,
            heading,
            speed: d.speed,
            on: Some(on),
        });
        Ok(())
    }

    fn add_obstacle(&mut self, obstacle: Obstacle) {
        self.scene.obstacles.push(obstacle);
    }
}
