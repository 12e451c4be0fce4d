//! The random draws that populate a world: a scenario's initial scene and the births of each
//! step. The mirror and SUMO consume the same draws from their world stream through
//! [`Populate`], so an episode seed gives the same road users in both worlds.
//!
//! Buildings come from the scenario's [`ObstacleSpec`]:
//! - `None`: no building.
//! - `OnCarSide` (scenario b): the building stands on the side the single initial car comes
//!   from, with a width drawn from the scenario's widths. The paper generates the initial scene
//!   "such that the incoming car is always occluded": while the car is visible from the ego's
//!   front bumper, its initial position is redrawn (same distribution, same speed), up to
//!   [`OCCLUDED_START_TRIES`] times; if it is still visible, it is put where its route enters
//!   the window (the farthest start, occluded by any building of the scenario table).
//! - `Random` (scenario e): none, west or east with probability 1/3 each, random width.

use std::sync::Arc;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::geometry::Vec2;
use crate::map::{Map, RouteId};
use crate::obstacles::{Side, building, random_width};
use crate::params::Params;
use crate::scenario::{InitialCars, InitialPedestrians, ObstacleSpec, Scenario};
use crate::scene::{Obstacle, Scene};

/// How often scenario b redraws the initial car's position to start it occluded.
pub const OCCLUDED_START_TRIES: u32 = 100;

/// A pedestrian's drawn start: crossing, direction (±1 along the crossing's path), position
/// along and across the path, speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PedestrianDraw {
    pub crossing: usize,
    pub dir: f64,
    pub s: f64,
    pub t: f64,
    pub speed: f64,
}

/// What a world offers the shared draws.
pub trait Populate {
    fn rng(&mut self) -> &mut ChaCha8Rng;
    fn shared_map(&self) -> Arc<Map>;
    fn params(&self) -> &Params;
    fn scenario(&self) -> &Scenario;
    /// The ground truth so far (the ego, buildings and road users already placed).
    fn truth(&self) -> &Scene;
    /// Centres of the cars placed so far that [`Populate::truth`] does not show yet.
    fn pending_cars(&self) -> &[Vec2] {
        &[]
    }
    /// Places a car whose centre is at `s` along `route`; false if the world could not.
    fn add_car(&mut self, route: RouteId, s: f64, v: f64) -> Result<bool>;
    /// Places a pedestrian; `anywhere` is true for the initial scene (anywhere on the path),
    /// false for a birth at a kerb.
    fn add_pedestrian(&mut self, draw: PedestrianDraw, anywhere: bool) -> Result<()>;
    fn add_obstacle(&mut self, obstacle: Obstacle);
}

/// Whether a car may be placed at (route, s) without overlapping or crowding another vehicle.
pub fn has_room(w: &impl Populate, route: RouteId, s: f64) -> bool {
    let map = w.shared_map();
    let (p, _) = map.routes[route].pose(s);
    let clearance = map.vtypes.car.length + w.params().spawn_gap;
    let truth = w.truth();
    (truth.ego.pos - p).norm() > clearance
        && truth
            .cars
            .iter()
            .map(|c| c.pos)
            .chain(w.pending_cars().iter().copied())
            .all(|q| (q - p).norm() > clearance)
}

fn random_speed(w: &mut impl Populate, (lo, hi): (u32, u32)) -> f64 {
    f64::from(w.rng().random_range(lo..=hi))
}

/// A pedestrian on a random crossing: anywhere on it, or at the kerb it starts from.
pub fn spawn_pedestrian(w: &mut impl Populate, anywhere: bool) -> Result<()> {
    let map = w.shared_map();
    let v_max = w.params().pedestrian.v_spawn_max;
    let margin = w.params().pedestrian.lateral_margin;
    let rng = w.rng();
    let crossing = rng.random_range(0..map.crossings.len());
    let dir = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let c = &map.crossings[crossing];
    let len = c.path.length();
    let s = if anywhere {
        rng.random_range(0.0..=len)
    } else if dir > 0.0 {
        0.0
    } else {
        len
    };
    let speed = rng.random_range(0.0..=v_max);
    let half = (c.width / 2.0 - margin).max(0.0);
    let t = if half > 0.0 {
        rng.random_range(-half..=half)
    } else {
        0.0
    };
    w.add_pedestrian(
        PedestrianDraw {
            crossing,
            dir,
            s,
            t,
            speed,
        },
        anywhere,
    )
}

/// A car where a random route enters the window, if there is room.
pub fn spawn_car_at_entry(w: &mut impl Populate) -> Result<()> {
    let map = w.shared_map();
    let r = map.car_routes[w.rng().random_range(0..map.car_routes.len())];
    let v = random_speed(w, w.scenario().birth_speeds);
    let s = map.routes[r].window_entry_s;
    if has_room(w, r, s) {
        w.add_car(r, s, v)?;
    }
    Ok(())
}

/// The births of one step: at most one car and one pedestrian, each with the scenario's
/// probability while there is room for it.
pub fn births(w: &mut impl Populate) -> Result<()> {
    let sc = w.scenario();
    let (max_cars, max_peds) = (sc.max_cars, sc.max_pedestrians);
    let (car_birth, ped_birth) = (sc.car_birth, sc.pedestrian_birth);
    if w.truth().cars.len() < max_cars && w.rng().random_bool(car_birth) {
        spawn_car_at_entry(w)?;
    }
    if w.truth().pedestrians.len() < max_peds && w.rng().random_bool(ped_birth) {
        spawn_pedestrian(w, false)?;
    }
    Ok(())
}

fn place_building(w: &mut impl Populate, side: Side) -> Result<()> {
    let map = w.shared_map();
    let widths = w.scenario().obstacle_widths.clone();
    let width = random_width(w.rng(), &widths)?;
    w.add_obstacle(building(&map, side, width)?);
    Ok(())
}

/// The scenario's initial scene: cars, buildings, pedestrians, in this order of draws.
pub fn initial_scene(w: &mut impl Populate) -> Result<()> {
    let map = w.shared_map();
    let sc = w.scenario().clone();
    match sc.initial_cars {
        InitialCars::None => {}
        InitialCars::One { routes, speeds } => {
            let id = routes[w.rng().random_range(0..routes.len())];
            let r = map.route_by_id(id).ok_or_else(|| {
                Error::Other(format!("scenario route {id} is not in the route file"))
            })?;
            let route = &map.routes[r];
            let (entry, span) = (
                route.window_entry_s,
                (route.stop_line_s - route.window_entry_s).floor() as u32,
            );
            let mut s = entry + f64::from(w.rng().random_range(0..=span));
            let v = random_speed(w, speeds);
            if sc.obstacles == ObstacleSpec::OnCarSide {
                place_building(w, Side::of_route(&map, r)?)?;
                let visible = |w: &dyn Populate, s: f64| {
                    crate::sensor::visible(&map, w.truth(), map.routes[r].pose(s).0)
                };
                let mut tries = 0;
                while visible(w, s) && tries < OCCLUDED_START_TRIES {
                    s = entry + f64::from(w.rng().random_range(0..=span));
                    tries += 1;
                }
                if visible(w, s) {
                    s = entry;
                }
            }
            w.add_car(r, s, v)?;
        }
        InitialCars::Random => {
            for _ in 0..sc.max_cars {
                if !w.rng().random_bool(sc.car_birth) {
                    continue;
                }
                let r = map.car_routes[w.rng().random_range(0..map.car_routes.len())];
                let route = &map.routes[r];
                let steps = ((route.window_exit_s - route.window_entry_s) / 0.5).floor() as u32;
                let s = route.window_entry_s + 0.5 * f64::from(w.rng().random_range(0..=steps));
                let v = random_speed(w, sc.birth_speeds);
                if has_room(w, r, s) {
                    w.add_car(r, s, v)?;
                }
            }
        }
    }
    match sc.obstacles {
        ObstacleSpec::None => {}
        ObstacleSpec::OnCarSide => {
            if w.truth().obstacles.is_empty() {
                return Err(Error::InvalidArgument(format!(
                    "scenario {}: a building on the car's side needs exactly one initial car",
                    sc.name
                )));
            }
        }
        ObstacleSpec::Random => match w.rng().random_range(0..3u32) {
            0 => {}
            1 => place_building(w, Side::West)?,
            _ => place_building(w, Side::East)?,
        },
    }
    match sc.initial_pedestrians {
        InitialPedestrians::None => {}
        InitialPedestrians::One => spawn_pedestrian(w, true)?,
        InitialPedestrians::Random => {
            for _ in 0..sc.max_pedestrians {
                if w.rng().random_bool(sc.pedestrian_birth) {
                    spawn_pedestrian(w, true)?;
                }
            }
        }
    }
    Ok(())
}
