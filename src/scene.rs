//! Snapshots of the intersection: the ground truth a world produces, or what a controller
//! believes. Positions are in the map frame (metres), headings in radians from +x.

use serde::{Deserialize, Serialize};

use crate::geometry::{OrientedBox, Vec2};
use crate::map::{CrossingId, Map, RouteId};

pub type EntityId = u32;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoState {
    /// Arc length of the ego's centre along its route.
    pub s: f64,
    pub speed: f64,
    pub pos: Vec2,
    pub heading: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Car {
    pub id: EntityId,
    pub pos: Vec2,
    pub heading: f64,
    pub speed: f64,
    /// The car's route and arc length along it. Ground truth only: a perceived scene has
    /// `None`, and behaviour rules then match the pose to the compatible routes.
    pub route: Option<(RouteId, f64)>,
}

/// A pedestrian's place on a crossing path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnCrossing {
    pub crossing: CrossingId,
    /// Arc length along the crossing path.
    pub s: f64,
    /// Lateral offset from the path's centre line.
    pub t: f64,
    /// +1 walking along the path, -1 against it.
    pub dir: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pedestrian {
    pub id: EntityId,
    pub pos: Vec2,
    pub heading: f64,
    pub speed: f64,
    pub on: Option<OnCrossing>,
}

/// A fixed occluder (building), as a polygon in the map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    pub id: String,
    pub polygon: Vec<Vec2>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub step: u32,
    pub ego: EgoState,
    pub cars: Vec<Car>,
    pub pedestrians: Vec<Pedestrian>,
    pub obstacles: Vec<Obstacle>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    Running,
    Goal,
    Collision,
    Timeout,
}

impl Outcome {
    pub fn is_terminal(self) -> bool {
        self != Outcome::Running
    }
}

impl Scene {
    pub fn ego_box(&self, map: &Map) -> OrientedBox {
        let d = map.vtypes.ego;
        OrientedBox::new(self.ego.pos, self.ego.heading, d.length, d.width)
    }

    pub fn car_box(map: &Map, car: &Car) -> OrientedBox {
        let d = map.vtypes.car;
        OrientedBox::new(car.pos, car.heading, d.length, d.width)
    }

    pub fn pedestrian_box(map: &Map, p: &Pedestrian) -> OrientedBox {
        let d = map.vtypes.ped;
        OrientedBox::new(p.pos, p.heading, d.length, d.width)
    }

    /// Whether the ego's box overlaps any car's or pedestrian's box.
    pub fn ego_collides(&self, map: &Map) -> bool {
        let ego = self.ego_box(map);
        self.cars
            .iter()
            .any(|c| ego.overlaps(&Self::car_box(map, c)))
            || self
                .pedestrians
                .iter()
                .any(|p| ego.overlaps(&Self::pedestrian_box(map, p)))
    }

    /// The scene without privileged information: other cars' routes are removed.
    pub fn without_routes(&self) -> Scene {
        let mut s = self.clone();
        for c in &mut s.cars {
            c.route = None;
        }
        s
    }

    pub fn entity_count(&self) -> usize {
        1 + self.cars.len() + self.pedestrians.len()
    }
}
