//! The ego's sensor (paper §III-A, original-implementation.md §5): occlusion by ray tracing,
//! false negatives, distance-dependent Gaussian noise and false positives, with perfect data
//! association.
//!
//! For every other road user of the ground-truth scene, in scene order (cars, then pedestrians):
//! 1. **Occlusion.** The sight line is the segment from the centre of the ego's front bumper to
//!    the target's **centre** (the paper's "segment connecting the front of the ego vehicle and
//!    the target"; the original's checker also tests the centre only, though from the ego's
//!    centre). The target is occluded, and then not observed, when that segment touches an
//!    obstacle polygon (crosses an edge, touches it, or lies inside it). Only fixed obstacles
//!    occlude; other road users never do.
//! 2. **False negative.** A visible target is missed with probability `false_negative_rate`.
//! 3. **Noise.** Otherwise x and y each get Gaussian noise of standard deviation
//!    σ_pos(d) = base + per_m·d and the speed gets σ_vel(d), d being the distance from the ego's
//!    front bumper centre to the target's centre. The heading is not noised (as the original).
//!    Speeds are non-negative in every scene, so a measured speed below zero is reported as 0.
//!    An observed car's route is never read. The sensor sees its **turn signal**: turning
//!    cars show their blinker over the whole window, as SUMO's drivers do (measured: SUMO's
//!    ES and WS cars signal from insertion to the junction exit). The car's route is then
//!    known when its observed pose and signal leave one route ([`Map::route_from_signal`]:
//!    from each arm one route goes straight and one turns), otherwise `route: None`. An
//!    observed pedestrian's crossing is re-derived from the noisy pose with
//!    [`Map::match_crossing`].
//! 4. **False positives.** When no target is visible (none exists, or every one is occluded),
//!    a phantom car appears with probability `false_positive_rate`, and independently a
//!    phantom pedestrian with the same probability (as the original). A phantom car is on a
//!    random car route at a uniform arc length inside the window, a phantom pedestrian on a
//!    random crossing at a uniform position, both with a speed uniform in [0, 2] m/s. The
//!    original draws phantoms when nothing was *detected* (so also after false negatives);
//!    the paper and this project's specification say "if no targets are visible", which is
//!    what is implemented.
//!
//! Real entities keep their ids. Phantoms get fresh ids from [`PHANTOM_ID_BASE`] on, one per
//! phantom, never reused within an episode and disjoint from the worlds' ids.
//!
//! A perfect sensor returns every road user exactly (no occlusion, as the original's
//! `PerfectSensor`); the cars' routes only as their turn signals tell them. The sensor draws from its own random stream
//! ([`Stream::Sensor`]), so the world's episode does not depend on the sensor settings.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{Error, Result};
use crate::geometry::{Vec2, segment_hits_polygon, unit, wrap_angle};
use crate::map::Map;
use crate::scenario::SensorSpec;
use crate::scene::{Car, EgoState, EntityId, Obstacle, OnCrossing, Pedestrian, Scene};
use crate::seed::{Stream, rng};

/// The route an observed car is known to follow from its turn signal and observed pose (see
/// the module doc), or `None` when that leaves several. `truth` is the car as it is.
fn signalled_route(map: &Map, seen: &Car, truth: &Car) -> Option<(crate::map::RouteId, f64)> {
    let (route, _) = truth.route?;
    map.route_from_signal(seen.pos, seen.heading, map.turn_signal(route))
}

/// First id given to a phantom (false positive). Worlds number their road users from 1 and
/// never reach it.
pub const PHANTOM_ID_BASE: EntityId = 1_000_000;

/// Largest speed of a phantom (m/s), as the original.
pub const PHANTOM_MAX_SPEED: f64 = 2.0;

pub fn is_phantom(id: EntityId) -> bool {
    id >= PHANTOM_ID_BASE
}

/// The centre of the ego's front bumper: where sight lines start.
pub fn ego_front(map: &Map, ego: &EgoState) -> Vec2 {
    ego.pos + unit(ego.heading) * (map.vtypes.ego.length / 2.0)
}

/// Whether the segment `from`–`to` is clear of every obstacle.
pub fn line_of_sight(from: Vec2, to: Vec2, obstacles: &[Obstacle]) -> bool {
    !obstacles
        .iter()
        .any(|o| segment_hits_polygon(from, to, &o.polygon))
}

/// Whether the ego of `scene` can see the point `target` (the centre of a road user).
pub fn visible(map: &Map, scene: &Scene, target: Vec2) -> bool {
    line_of_sight(ego_front(map, &scene.ego), target, &scene.obstacles)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetKind {
    Car,
    Pedestrian,
}

/// The sight line from the ego to one real road user.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SightLine {
    pub id: EntityId,
    pub kind: TargetKind,
    pub from: Vec2,
    pub to: Vec2,
    pub visible: bool,
}

/// The sight lines to every road user of a ground-truth scene, cars first.
pub fn sight_lines(map: &Map, scene: &Scene) -> Vec<SightLine> {
    let from = ego_front(map, &scene.ego);
    let cars = scene.cars.iter().map(|c| (c.id, TargetKind::Car, c.pos));
    let peds = scene
        .pedestrians
        .iter()
        .map(|p| (p.id, TargetKind::Pedestrian, p.pos));
    cars.chain(peds)
        .map(|(id, kind, to)| SightLine {
            id,
            kind,
            from,
            to,
            visible: line_of_sight(from, to, &scene.obstacles),
        })
        .collect()
}

/// What the sensor returns at one step: a perceived scene. The ego's own state is exact and the
/// obstacles are known (map knowledge); the cars and pedestrians are the detections, phantoms
/// included, with their ids.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub scene: Scene,
}

impl Observation {
    /// Number of detections of real road users.
    pub fn real_count(&self) -> usize {
        self.ids().filter(|&id| !is_phantom(id)).count()
    }

    pub fn phantom_count(&self) -> usize {
        self.ids().filter(|&id| is_phantom(id)).count()
    }

    /// Ids of every detection, cars first.
    pub fn ids(&self) -> impl Iterator<Item = EntityId> + '_ {
        self.scene
            .cars
            .iter()
            .map(|c| c.id)
            .chain(self.scene.pedestrians.iter().map(|p| p.id))
    }
}

#[derive(Debug, Clone)]
pub struct Sensor {
    spec: SensorSpec,
    rng: ChaCha8Rng,
    next_phantom: EntityId,
}

/// How many standard deviations of the position noise a belief that believes its
/// observations puts either side of a pedestrian (`Belief::ped_margin`), and how far beyond a
/// crossing the sensor still matches a pedestrian to it.
pub const PED_MARGIN_SIGMAS: f64 = 2.0;

fn check_sigma(name: &str, (base, per_m): (f64, f64)) -> Result<()> {
    if base.is_finite() && per_m.is_finite() && base >= 0.0 && per_m >= 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "sensor {name} must have a finite, non-negative base and slope, got ({base}, {per_m})"
        )))
    }
}

fn check_rate(name: &str, p: f64) -> Result<()> {
    if (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "sensor {name} must be in [0, 1], got {p}"
        )))
    }
}

impl Sensor {
    /// A sensor with the given settings; rejects negative or non-finite σ and rates outside [0, 1].
    pub fn new(spec: SensorSpec) -> Result<Self> {
        check_sigma("pos_sigma", spec.pos_sigma)?;
        check_sigma("vel_sigma", spec.vel_sigma)?;
        check_rate("false_positive_rate", spec.false_positive_rate)?;
        check_rate("false_negative_rate", spec.false_negative_rate)?;
        Ok(Sensor {
            spec,
            rng: rng(0, Stream::Sensor),
            next_phantom: PHANTOM_ID_BASE,
        })
    }

    pub fn spec(&self) -> &SensorSpec {
        &self.spec
    }

    /// Starts an episode: the sensor's stream of the episode seed, phantom ids from the base.
    pub fn reset(&mut self, seed: u64) {
        self.rng = rng(seed, Stream::Sensor);
        self.next_phantom = PHANTOM_ID_BASE;
    }

    /// Position noise standard deviation at distance `d` (m).
    pub fn pos_sigma(&self, d: f64) -> f64 {
        self.spec.pos_sigma.0 + self.spec.pos_sigma.1 * d
    }

    /// Speed noise standard deviation at distance `d` (m/s).
    pub fn vel_sigma(&self, d: f64) -> f64 {
        self.spec.vel_sigma.0 + self.spec.vel_sigma.1 * d
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    fn phantom_id(&mut self) -> EntityId {
        let id = self.next_phantom;
        self.next_phantom = self.next_phantom.saturating_add(1);
        id
    }

    /// One measurement of the ground-truth scene `truth`.
    pub fn observe(&mut self, map: &Map, truth: &Scene) -> Observation {
        if self.spec.perfect {
            let mut scene = truth.without_routes();
            for (c, t) in scene.cars.iter_mut().zip(&truth.cars) {
                c.route = signalled_route(map, c, t);
            }
            return Observation { scene };
        }
        let front = ego_front(map, &truth.ego);
        let mut any_visible = false;
        let mut cars = Vec::with_capacity(truth.cars.len());
        for c in &truth.cars {
            if !line_of_sight(front, c.pos, &truth.obstacles) {
                continue;
            }
            any_visible = true;
            if self.rng.random_bool(self.spec.false_negative_rate) {
                continue;
            }
            let d = (c.pos - front).norm();
            let (sp, sv) = (self.pos_sigma(d), self.vel_sigma(d));
            let pos = c.pos + Vec2::new(sp * self.normal(), sp * self.normal());
            let speed = (c.speed + sv * self.normal()).max(0.0);
            let mut seen = Car {
                id: c.id,
                pos,
                heading: c.heading,
                speed,
                route: None,
            };
            seen.route = signalled_route(map, &seen, c);
            cars.push(seen);
        }
        let mut pedestrians = Vec::with_capacity(truth.pedestrians.len());
        for p in &truth.pedestrians {
            if !line_of_sight(front, p.pos, &truth.obstacles) {
                continue;
            }
            any_visible = true;
            if self.rng.random_bool(self.spec.false_negative_rate) {
                continue;
            }
            let d = (p.pos - front).norm();
            let (sp, sv) = (self.pos_sigma(d), self.vel_sigma(d));
            let pos = p.pos + Vec2::new(sp * self.normal(), sp * self.normal());
            let speed = (p.speed + sv * self.normal()).max(0.0);
            // Within the noise's reach of a crossing, the pedestrian is on it: dropped, it
            // would be no pedestrian at all to the shield.
            let slack = PED_MARGIN_SIGMAS * sp;
            let on = map
                .match_crossing_within(pos, p.heading, slack)
                .map(|m| OnCrossing {
                    crossing: m.crossing,
                    s: m.s.clamp(0.0, map.crossings[m.crossing].path.length()),
                    t: m.t,
                    dir: m.dir,
                });
            pedestrians.push(Pedestrian {
                id: p.id,
                pos,
                heading: p.heading,
                speed,
                on,
            });
        }
        if !any_visible {
            if self.rng.random_bool(self.spec.false_positive_rate) {
                let car = self.phantom_car(map);
                cars.push(car);
            }
            if self.rng.random_bool(self.spec.false_positive_rate) {
                let ped = self.phantom_pedestrian(map);
                pedestrians.push(ped);
            }
        }
        Observation {
            scene: Scene {
                step: truth.step,
                ego: truth.ego,
                cars,
                pedestrians,
                obstacles: truth.obstacles.clone(),
            },
        }
    }

    fn phantom_car(&mut self, map: &Map) -> Car {
        // A phantom shows the blinker of the route it was drawn on.
        let r = map.car_routes[self.rng.random_range(0..map.car_routes.len())];
        let route = &map.routes[r];
        let s = self
            .rng
            .random_range(route.window_entry_s..=route.window_exit_s);
        let (pos, heading) = route.pose(s);
        let speed = self.rng.random_range(0.0..=PHANTOM_MAX_SPEED);
        Car {
            id: self.phantom_id(),
            pos,
            heading,
            speed,
            route: map.route_from_signal(pos, heading, map.turn_signal(r)),
        }
    }

    fn phantom_pedestrian(&mut self, map: &Map) -> Pedestrian {
        let k = self.rng.random_range(0..map.crossings.len());
        let c = &map.crossings[k];
        let s = self.rng.random_range(0.0..=c.path.length());
        let half = c.width / 2.0;
        let t = self.rng.random_range(-half..=half);
        let dir = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let speed = self.rng.random_range(0.0..=PHANTOM_MAX_SPEED);
        let (pos, h) = c.path.to_world(s, t);
        let heading = if dir > 0.0 {
            h
        } else {
            wrap_angle(h + std::f64::consts::PI)
        };
        Pedestrian {
            id: self.phantom_id(),
            pos,
            heading,
            speed,
            on: Some(OnCrossing {
                crossing: k,
                s,
                t,
                dir,
            }),
        }
    }
}
