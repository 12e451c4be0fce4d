//! Behaviour samples extracted from the per-step ground-truth scenes of a world: car speed
//! profiles, gap acceptance at the junction, ego–car encounters and pedestrians' crossings.
//! Only [`Scene`] fields are read (routes and arc lengths of cars, crossings and positions of
//! pedestrians), so the same code measures the mirror and SUMO.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::map::{Conflict, Map, RouteId};
use crate::scene::{EntityId, Outcome, Scene};

/// Speed-profile bins: front bumper relative to the stop line (m), from `PROFILE_MIN` in steps
/// of `PROFILE_BIN`.
pub const PROFILE_MIN: f64 = -24.0;
pub const PROFILE_BIN: f64 = 2.0;
pub const PROFILE_BINS: usize = 32;
/// A car follows when a vehicle is ahead on its path within this bumper-to-bumper gap (m).
pub const FOLLOW_GAP: f64 = 30.0;
/// The far approach: front between these distances before the stop line (m), where the
/// junction does not yet act on a free car.
pub const FAR_APPROACH: (f64, f64) = (-21.0, -8.0);
/// A yielding vehicle decides once its front is within this distance of the stop line (m).
pub const DECISION_ZONE: f64 = 5.0;
/// Times to the conflict zone at or above this are no gap (a foe far away or standing) (s).
pub const GAP_CAP: f64 = 20.0;
/// Below this speed a road user stands (m/s).
pub const STANDING: f64 = 0.1;

/// What one vehicle yields to at the junction (a gap event).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GapEvent {
    /// "ego" or "car", and the yielding vehicle's id (0 for the ego) and the foe's id.
    pub who: String,
    pub id: EntityId,
    pub foe_id: EntityId,
    /// The step the foe was first seen (with the ids, what identifies the event across
    /// worlds).
    pub foe_first_step: u32,
    /// The yielding vehicle's route and the priority foe's route.
    pub route: String,
    pub foe_route: String,
    /// True: the vehicle entered the conflict zone with this gap; false: it let the foe pass.
    pub accepted: bool,
    /// Time the foe needed to reach the conflict zone at its speed then (s; 0 if inside).
    pub gap: f64,
}

/// The ego and one car on a conflicting route, both before their conflict zone.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Encounter {
    /// The car, the step it was first seen, and its route.
    pub id: EntityId,
    pub first_step: u32,
    pub route: String,
    /// Whether the car entered the conflict zone first; `None` when neither did.
    pub car_first: Option<bool>,
    /// Time the ego stood while the encounter was open (s).
    pub ego_wait_s: f64,
}

/// One pedestrian's crossing.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PedestrianRecord {
    pub id: EntityId,
    pub first_step: u32,
    pub crossing: usize,
    /// First seen on the road part of its crossing.
    pub started_on_road: bool,
    /// Mean speed over its steps on the road part (m/s).
    pub road_speed: Option<f64>,
    /// Time on the road part, for a crossing seen from kerb to kerb (s).
    pub road_time_s: Option<f64>,
    /// Time it stood before stepping onto the road, for one first seen before it (s).
    pub kerb_wait_s: Option<f64>,
}

/// One car's approach: per-bin mean speeds (free and following) and summary speeds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CarRecord {
    pub id: EntityId,
    pub first_step: u32,
    pub route: String,
    /// Mean speed per profile bin while free / following (`None`: no step there).
    pub free_bins: Vec<Option<f64>>,
    pub follow_bins: Vec<Option<f64>>,
    /// Mean speed over the far approach while free / following.
    pub far_free: Option<f64>,
    pub far_follow: Option<f64>,
    /// Speed when its front crossed the stop line.
    pub line_speed: Option<f64>,
    /// It stood before its stop line (front within the decision zone).
    pub stopped_at_line: Option<bool>,
}

/// Everything measured in one episode.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpisodeData {
    pub episode: u64,
    pub seed: u64,
    pub outcome: Outcome,
    pub steps: u32,
    pub cars: Vec<CarRecord>,
    pub gaps: Vec<GapEvent>,
    pub encounters: Vec<Encounter>,
    pub pedestrians: Vec<PedestrianRecord>,
}

#[derive(Debug, Default, Clone, Copy)]
struct Acc {
    sum: f64,
    n: u32,
}

impl Acc {
    fn add(&mut self, x: f64) {
        self.sum += x;
        self.n += 1;
    }
    fn mean(self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / f64::from(self.n))
    }
}

struct CarTrack {
    route: RouteId,
    free: Vec<Acc>,
    follow: Vec<Acc>,
    far_free: Acc,
    far_follow: Acc,
    line_speed: Option<f64>,
    /// Seen within the decision zone before the line (then whether it stood there).
    at_line: Option<bool>,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Phase {
    Before,
    OnRoad,
    After,
}

struct PedTrack {
    crossing: usize,
    phase: Phase,
    started_on_road: bool,
    seen_before: bool,
    /// The side of the road it was last seen off the road on (true: beyond `road_end`).
    side: bool,
    wait: f64,
    road: Acc,
}

/// A yielding vehicle of a scene: the ego (`None`) or a car.
type Vid = Option<EntityId>;

/// Per (yielding vehicle, conflict index, foe): the largest gap the foe offered while the
/// vehicle was deciding.
type Offered = BTreeMap<(Vid, usize, EntityId), f64>;

/// Consumes the scenes of one episode in order.
pub struct Collector<'m> {
    map: &'m Map,
    dt: f64,
    prev: Option<Scene>,
    cars: BTreeMap<EntityId, CarTrack>,
    peds: BTreeMap<EntityId, PedTrack>,
    offered: Offered,
    /// Open encounters: car id → (its route, ego wait so far).
    open: BTreeMap<EntityId, (String, f64)>,
    /// Cars whose encounter was already settled or never started.
    settled: std::collections::BTreeSet<EntityId>,
    /// The step each road user was first seen.
    first_seen: BTreeMap<EntityId, u32>,
    out_cars: Vec<CarRecord>,
    gaps: Vec<GapEvent>,
    encounters: Vec<Encounter>,
    out_peds: Vec<PedestrianRecord>,
}

fn car_route(c: &crate::scene::Car) -> Option<(RouteId, f64)> {
    c.route
}

impl<'m> Collector<'m> {
    pub fn new(map: &'m Map, dt: f64) -> Self {
        Collector {
            map,
            dt,
            prev: None,
            cars: BTreeMap::new(),
            peds: BTreeMap::new(),
            offered: BTreeMap::new(),
            open: BTreeMap::new(),
            settled: Default::default(),
            first_seen: BTreeMap::new(),
            out_cars: vec![],
            gaps: vec![],
            encounters: vec![],
            out_peds: vec![],
        }
    }

    /// Takes the next scene of the episode.
    pub fn observe(&mut self, scene: &Scene) {
        for id in scene
            .cars
            .iter()
            .map(|c| c.id)
            .chain(scene.pedestrians.iter().map(|p| p.id))
        {
            self.first_seen.entry(id).or_insert(scene.step);
        }
        self.cars_step(scene);
        self.peds_step(scene);
        if let Some(prev) = self.prev.take() {
            self.gaps_step(&prev, scene);
            self.encounters_step(&prev, scene);
        } else {
            self.encounters_start(scene);
        }
        self.prev = Some(scene.clone());
    }

    /// Ends the episode: open tracks are closed as they stand.
    pub fn finish(mut self, episode: u64, seed: u64, outcome: Outcome, steps: u32) -> EpisodeData {
        let ids: Vec<EntityId> = self.cars.keys().copied().collect();
        for id in ids {
            self.close_car(id);
        }
        let ids: Vec<EntityId> = self.peds.keys().copied().collect();
        for id in ids {
            self.close_ped(id);
        }
        for (id, (route, wait)) in std::mem::take(&mut self.open) {
            self.encounters.push(Encounter {
                id,
                first_step: self.first(id),
                route,
                car_first: None,
                ego_wait_s: wait,
            });
        }
        EpisodeData {
            episode,
            seed,
            outcome,
            steps,
            cars: self.out_cars,
            gaps: self.gaps,
            encounters: self.encounters,
            pedestrians: self.out_peds,
        }
    }

    fn first(&self, id: EntityId) -> u32 {
        self.first_seen.get(&id).copied().unwrap_or(0)
    }

    /// Bumper-to-bumper gap to the nearest vehicle ahead on the car's path (the ego included).
    fn leader_gap(&self, scene: &Scene, idx: usize) -> Option<f64> {
        let map = self.map;
        let car = &scene.cars[idx];
        let (r, s) = car_route(car)?;
        let path = &map.routes[r].path;
        let (len, wid) = (map.vtypes.car.length, map.vtypes.car.width);
        let others = scene
            .cars
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != idx)
            .map(|(_, c)| (c.pos, c.heading, len))
            .chain(std::iter::once((
                scene.ego.pos,
                scene.ego.heading,
                map.vtypes.ego.length,
            )));
        let mut best: Option<f64> = None;
        for (pos, heading, olen) in others {
            let f = path.project(pos);
            if f.s <= s || f.t.abs() > wid {
                continue;
            }
            let aligned = crate::geometry::wrap_angle(heading - path.heading_at(f.s)).abs()
                < std::f64::consts::FRAC_PI_4;
            if !aligned {
                continue;
            }
            let gap = f.s - olen / 2.0 - (s + len / 2.0);
            best = Some(best.map_or(gap, |b: f64| b.min(gap)));
        }
        best
    }

    fn cars_step(&mut self, scene: &Scene) {
        let map = self.map;
        let half = map.vtypes.car.length / 2.0;
        let gaps: Vec<Option<f64>> = (0..scene.cars.len())
            .map(|i| self.leader_gap(scene, i))
            .collect();
        let prev_front: BTreeMap<EntityId, f64> = self
            .prev
            .iter()
            .flat_map(|p| p.cars.iter())
            .filter_map(|c| car_route(c).map(|(r, s)| (c.id, s + half - map.routes[r].stop_line_s)))
            .collect();
        for (car, gap) in scene.cars.iter().zip(gaps) {
            let Some((r, s)) = car_route(car) else {
                continue;
            };
            let t = self.cars.entry(car.id).or_insert_with(|| CarTrack {
                route: r,
                free: vec![Acc::default(); PROFILE_BINS],
                follow: vec![Acc::default(); PROFILE_BINS],
                far_free: Acc::default(),
                far_follow: Acc::default(),
                line_speed: None,
                at_line: None,
            });
            let x = s + half - map.routes[r].stop_line_s;
            let following = gap.is_some_and(|g| g < FOLLOW_GAP);
            let b = ((x - PROFILE_MIN) / PROFILE_BIN).floor();
            if b >= 0.0 && (b as usize) < PROFILE_BINS {
                let bins = if following {
                    &mut t.follow
                } else {
                    &mut t.free
                };
                bins[b as usize].add(car.speed);
            }
            if (FAR_APPROACH.0..FAR_APPROACH.1).contains(&x) {
                if following {
                    t.far_follow.add(car.speed);
                } else {
                    t.far_free.add(car.speed);
                }
            }
            if (-DECISION_ZONE..0.0).contains(&x) {
                let stood = car.speed < STANDING;
                t.at_line = Some(t.at_line.unwrap_or(false) || stood);
            }
            if let Some(&px) = prev_front.get(&car.id)
                && px < 0.0
                && x >= 0.0
            {
                t.line_speed = Some(car.speed);
            }
        }
        let gone: Vec<EntityId> = self
            .cars
            .keys()
            .filter(|id| !scene.cars.iter().any(|c| c.id == **id))
            .copied()
            .collect();
        for id in gone {
            self.close_car(id);
        }
    }

    fn close_car(&mut self, id: EntityId) {
        let Some(t) = self.cars.remove(&id) else {
            return;
        };
        self.out_cars.push(CarRecord {
            id,
            first_step: self.first(id),
            route: self.map.routes[t.route].id.clone(),
            free_bins: t.free.iter().map(|a| a.mean()).collect(),
            follow_bins: t.follow.iter().map(|a| a.mean()).collect(),
            far_free: t.far_free.mean(),
            far_follow: t.far_follow.mean(),
            line_speed: t.line_speed,
            stopped_at_line: t.at_line,
        });
    }

    fn peds_step(&mut self, scene: &Scene) {
        let map = self.map;
        for p in &scene.pedestrians {
            let Some(on) = p.on else { continue };
            let c = &map.crossings[on.crossing];
            let on_road = on.s >= c.road_start && on.s <= c.road_end;
            let side = on.s > c.road_end;
            let t = self.peds.entry(p.id).or_insert(PedTrack {
                crossing: on.crossing,
                phase: if on_road {
                    Phase::OnRoad
                } else {
                    Phase::Before
                },
                started_on_road: on_road,
                seen_before: !on_road,
                side,
                wait: 0.0,
                road: Acc::default(),
            });
            match (t.phase, on_road) {
                (Phase::Before, false) => {
                    t.side = side;
                    if p.speed < STANDING {
                        t.wait += self.dt;
                    }
                }
                (Phase::Before, true) | (Phase::OnRoad, true) => {
                    t.phase = Phase::OnRoad;
                    t.road.add(p.speed);
                }
                // Off the road on the far side: crossed. Back on the side it came from (a
                // step along the kerb): not yet.
                (Phase::OnRoad, false) if !t.seen_before || side != t.side => {
                    t.phase = Phase::After;
                }
                (Phase::OnRoad, false) => {
                    t.phase = Phase::Before;
                    t.road = Acc::default();
                }
                (Phase::After, _) => {}
            }
        }
        let gone: Vec<EntityId> = self
            .peds
            .keys()
            .filter(|id| !scene.pedestrians.iter().any(|p| p.id == **id))
            .copied()
            .collect();
        for id in gone {
            self.close_ped(id);
        }
    }

    fn close_ped(&mut self, id: EntityId) {
        let Some(t) = self.peds.remove(&id) else {
            return;
        };
        let full = t.seen_before && t.phase == Phase::After;
        self.out_peds.push(PedestrianRecord {
            id,
            first_step: self.first(id),
            crossing: t.crossing,
            started_on_road: t.started_on_road,
            road_speed: t.road.mean(),
            road_time_s: full.then(|| f64::from(t.road.n) * self.dt),
            kerb_wait_s: t.seen_before.then_some(t.wait),
        });
    }

    /// The yielding vehicles of a scene: the ego and every car on a route that yields.
    fn yielders(&self, scene: &Scene) -> Vec<(Vid, RouteId, f64, f64)> {
        let map = self.map;
        let ego_front = scene.ego.s + map.vtypes.ego.length / 2.0;
        let mut v = vec![(None, map.ego_route, scene.ego.s, ego_front)];
        for c in &scene.cars {
            if let Some((r, s)) = car_route(c)
                && map.routes[r].foes.iter().any(|f| f.yields)
            {
                v.push((Some(c.id), r, s, s + map.vtypes.car.length / 2.0));
            }
        }
        v
    }

    /// Time the car needs to reach the conflict zone at its speed (0 inside; `None` past it
    /// or not a foe of `c`).
    fn gap_of(c: &Conflict, foe: &crate::scene::Car) -> Option<f64> {
        let (r, s) = car_route(foe)?;
        if r != c.foe || s > c.foe_end {
            return None;
        }
        Some(if s >= c.foe_start {
            0.0
        } else {
            (c.foe_start - s) / foe.speed.max(1e-6)
        })
    }

    fn gaps_step(&mut self, prev: &Scene, cur: &Scene) {
        let map = self.map;
        let now = self.yielders(cur);
        for (vid, r, s_prev, front_prev) in self.yielders(prev) {
            let Some(&(_, _, s_cur, _)) = now.iter().find(|y| y.0 == vid) else {
                continue;
            };
            let route = &map.routes[r];
            let who = if vid.is_none() { "ego" } else { "car" };
            for (k, c) in route.foes.iter().enumerate().filter(|(_, c)| c.yields) {
                if s_prev >= c.start {
                    continue; // already in or past this zone
                }
                let foe_route = map.routes[c.foe].id.clone();
                let first = &self.first_seen;
                let event = |accepted, gap, foe_id| GapEvent {
                    who: who.into(),
                    id: vid.unwrap_or(0),
                    foe_id,
                    foe_first_step: first.get(&foe_id).copied().unwrap_or(0),
                    route: route.id.clone(),
                    foe_route: foe_route.clone(),
                    accepted,
                    gap,
                };
                if s_cur >= c.start {
                    let nearest = prev
                        .cars
                        .iter()
                        .filter_map(|f| Self::gap_of(c, f).map(|g| (g, f.id)))
                        .min_by(|a, b| a.0.total_cmp(&b.0));
                    if let Some((gap, foe)) = nearest.filter(|(g, _)| *g < GAP_CAP) {
                        self.gaps.push(event(true, gap, foe));
                    }
                    continue;
                }
                let deciding = front_prev >= route.stop_line_s - DECISION_ZONE;
                for f in &prev.cars {
                    let Some(g) = Self::gap_of(c, f) else {
                        continue;
                    };
                    let key = (vid, k, f.id);
                    let entered = cur
                        .cars
                        .iter()
                        .find(|x| x.id == f.id)
                        .and_then(car_route)
                        .is_some_and(|(_, s)| s >= c.foe_start);
                    if g > 0.0 && entered {
                        if let Some(offered) = self.offered.remove(&key) {
                            self.gaps.push(event(false, offered, f.id));
                        }
                    } else if deciding && g > 0.0 && g < GAP_CAP {
                        let e = self.offered.entry(key).or_insert(g);
                        *e = e.max(g);
                    }
                }
            }
        }
    }

    /// Conflict of the ego's route with a car's route.
    fn ego_conflict(&self, car: &crate::scene::Car) -> Option<Conflict> {
        let (r, _) = car_route(car)?;
        self.map.ego().foes.iter().find(|c| c.foe == r).copied()
    }

    fn encounters_start(&mut self, scene: &Scene) {
        for car in &scene.cars {
            self.maybe_open(scene, car);
        }
    }

    fn maybe_open(&mut self, scene: &Scene, car: &crate::scene::Car) {
        if self.settled.contains(&car.id) || self.open.contains_key(&car.id) {
            return;
        }
        match (self.ego_conflict(car), car_route(car)) {
            (Some(c), Some((r, s))) if scene.ego.s < c.start && s < c.foe_start => {
                let route = self.map.routes[r].id.clone();
                self.open.insert(car.id, (route, 0.0));
            }
            _ => {
                self.settled.insert(car.id);
            }
        }
    }

    fn encounters_step(&mut self, prev: &Scene, cur: &Scene) {
        let map = self.map;
        let standing = prev.ego.speed < STANDING;
        let ids: Vec<EntityId> = self.open.keys().copied().collect();
        for id in ids {
            let Some(car) = cur.cars.iter().find(|c| c.id == id) else {
                continue; // left the scene unseen in the zone; closed at the end
            };
            let (Some(c), Some((r, s))) = (self.ego_conflict(car), car_route(car)) else {
                continue;
            };
            let (_, wait) = self.open.get_mut(&id).expect("open");
            if standing {
                *wait += self.dt;
            }
            let (ego_in, car_in) = (cur.ego.s >= c.start, s >= c.foe_start);
            if ego_in || car_in {
                let (_, w) = self.open.remove(&id).expect("open");
                self.settled.insert(id);
                self.encounters.push(Encounter {
                    id,
                    first_step: self.first(id),
                    route: map.routes[r].id.clone(),
                    car_first: Some(car_in),
                    ego_wait_s: w,
                });
            }
        }
        for car in &cur.cars {
            self.maybe_open(cur, car);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Car, EgoState, OnCrossing, Pedestrian};

    fn ego(map: &Map, s: f64, speed: f64) -> EgoState {
        let (pos, heading) = map.ego().pose(s);
        EgoState {
            s,
            speed,
            pos,
            heading,
        }
    }

    fn car(map: &Map, id: EntityId, route: &str, s: f64, speed: f64) -> Car {
        let r = map.route_by_id(route).unwrap();
        let (pos, heading) = map.routes[r].pose(s);
        Car {
            id,
            pos,
            heading,
            speed,
            route: Some((r, s)),
        }
    }

    fn scene(step: u32, ego: EgoState, cars: Vec<Car>, pedestrians: Vec<Pedestrian>) -> Scene {
        Scene {
            step,
            ego,
            cars,
            pedestrians,
            obstacles: vec![],
        }
    }

    #[test]
    fn a_standing_ego_lets_a_car_pass_then_goes() {
        let map = Map::load_default().unwrap();
        let we = map.route_by_id("WE").unwrap();
        let zone = *map.ego().foes.iter().find(|c| c.foe == we).unwrap();
        let mut col = Collector::new(&map, 0.1);
        // The WE car drives at 5 m/s from s = 30 through its zone; the ego stands, then goes.
        let (mut s_car, mut s_ego, mut step) = (30.0, 41.0, 0);
        while s_ego < zone.start + 1.0 {
            let moving = s_car > zone.foe_end;
            let cars = if s_car < 70.0 {
                vec![car(&map, 1, "WE", s_car, 5.0)]
            } else {
                vec![]
            };
            col.observe(&scene(
                step,
                ego(&map, s_ego, if moving { 3.0 } else { 0.0 }),
                cars,
                vec![],
            ));
            s_car += 0.5;
            if moving {
                s_ego += 0.3;
            }
            step += 1;
        }
        let d = col.finish(0, 0, Outcome::Goal, step);
        assert_eq!(d.encounters.len(), 1);
        let e = &d.encounters[0];
        assert_eq!((e.route.as_str(), e.car_first), ("WE", Some(true)));
        // It stood from step 0 until the car entered its zone at s = foe_start.
        let expected = ((zone.foe_start - 30.0) / 0.5).ceil() * 0.1;
        assert!(
            (e.ego_wait_s - expected).abs() < 0.11,
            "{} vs {expected}",
            e.ego_wait_s
        );
        // One rejected gap: the largest the car offered, at its first sighting.
        let rejected: Vec<&GapEvent> = d.gaps.iter().filter(|g| !g.accepted).collect();
        assert_eq!(rejected.len(), 1);
        assert!((rejected[0].gap - (zone.foe_start - 30.0) / 5.0).abs() < 1e-9);
        assert_eq!(d.cars.len(), 1);
        assert_eq!(d.cars[0].line_speed, Some(5.0));
    }

    #[test]
    fn a_pedestrian_waits_then_crosses_kerb_to_kerb() {
        let map = Map::load_default().unwrap();
        let c = &map.crossings[1];
        let mut col = Collector::new(&map, 0.1);
        let (mut s, mut step) = (c.road_start - 0.5, 0);
        while s <= c.path.length() {
            let v = if step < 10 { 0.0 } else { 1.0 };
            let on = OnCrossing {
                crossing: 1,
                s,
                t: 0.0,
                dir: 1.0,
            };
            let (pos, heading) = c.path.to_world(s, 0.0);
            let p = Pedestrian {
                id: 7,
                pos,
                heading,
                speed: v,
                on: Some(on),
            };
            col.observe(&scene(step, ego(&map, 41.0, 0.0), vec![], vec![p]));
            s += v * 0.1;
            step += 1;
        }
        let d = col.finish(0, 0, Outcome::Goal, step);
        let p = &d.pedestrians[0];
        assert!(!p.started_on_road);
        assert!((p.kerb_wait_s.unwrap() - 1.0).abs() < 1e-9);
        assert_eq!(p.road_speed, Some(1.0));
        let width = c.road_end - c.road_start;
        assert!((p.road_time_s.unwrap() - width).abs() <= 0.1 + 1e-9);
    }
}
