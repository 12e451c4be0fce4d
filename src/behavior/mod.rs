//! Behaviour models of the paper, as pure functions of a scene: IDM car following, the
//! time-to-collision intersection rule with priorities, yielding at crosswalks, and the
//! pedestrians' time-to-collision crossing rule. The mirror's cars and pedestrians, the
//! rule-based ego and the model checker's transition model all evaluate these functions.
//!
//! A vehicle knows its own route. Another car's route is used only when the scene carries it
//! (ground truth); otherwise the rules take the worst case over the routes compatible with its
//! pose ([`Map::match_car_routes`]).

pub mod idm;

use crate::geometry::Vec2;
use crate::map::{Map, RouteId, RouteMatch};
use crate::params::{DriverParams, Params};
use crate::scene::{EntityId, Scene};

pub use idm::{advance, idm_accel, noise_applies, stop_accel, ttc_with_accel};

/// Which vehicle of a scene a rule is evaluated for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Agent {
    Ego,
    Car(usize),
}

/// A vehicle of a scene with its route hypotheses, computed once per scene.
#[derive(Debug, Clone)]
pub struct VehicleView {
    pub agent: Agent,
    pub id: Option<EntityId>,
    pub pos: Vec2,
    pub heading: f64,
    pub speed: f64,
    pub length: f64,
    pub width: f64,
    /// The known route, or every compatible route of an observed car.
    pub routes: Vec<RouteMatch>,
}

/// Per-scene precomputation shared by all rules evaluated on that scene. Index 0 is the ego.
#[derive(Debug, Clone, Default)]
pub struct SceneIndex {
    pub vehicles: Vec<VehicleView>,
}

impl SceneIndex {
    pub fn new(map: &Map, scene: &Scene) -> Self {
        let mut vehicles = Vec::with_capacity(1 + scene.cars.len());
        let ego_dims = map.vtypes.ego;
        vehicles.push(VehicleView {
            agent: Agent::Ego,
            id: None,
            pos: scene.ego.pos,
            heading: scene.ego.heading,
            speed: scene.ego.speed,
            length: ego_dims.length,
            width: ego_dims.width,
            routes: vec![RouteMatch {
                route: map.ego_route,
                s: scene.ego.s,
                t: 0.0,
            }],
        });
        let car_dims = map.vtypes.car;
        for (i, c) in scene.cars.iter().enumerate() {
            let routes = match c.route {
                Some((route, s)) => vec![RouteMatch { route, s, t: 0.0 }],
                None => {
                    let mut m = Vec::new();
                    map.match_car_routes(c.pos, c.heading, &mut m);
                    m
                }
            };
            vehicles.push(VehicleView {
                agent: Agent::Car(i),
                id: Some(c.id),
                pos: c.pos,
                heading: c.heading,
                speed: c.speed,
                length: car_dims.length,
                width: car_dims.width,
                routes,
            });
        }
        SceneIndex { vehicles }
    }

    fn slot(agent: Agent) -> usize {
        match agent {
            Agent::Ego => 0,
            Agent::Car(i) => i + 1,
        }
    }

    pub fn vehicle(&self, agent: Agent) -> &VehicleView {
        &self.vehicles[Self::slot(agent)]
    }
}

/// How far a bumper must reach into a crossing for the vehicle to be on it (m).
const ON_CROSSING_TOLERANCE: f64 = 0.1;

/// Below this speed a vehicle counts as standing (m/s).
const STOPPED_SPEED: f64 = 0.1;

/// The state a driver rule needs about the vehicle it drives.
#[derive(Debug, Clone, Copy)]
struct Me {
    slot: usize,
    route: RouteId,
    s: f64,
    v: f64,
    half_len: f64,
    half_wid: f64,
}

/// Longitudinal acceleration chosen by a rule-based driver (before noise and clamping to the
/// discrete actions). `agent` must have a known route in `idx` (the ego always does; a car does
/// in a ground-truth scene).
pub fn driver_accel(
    map: &Map,
    params: &Params,
    driver: &DriverParams,
    scene: &Scene,
    idx: &SceneIndex,
    agent: Agent,
) -> f64 {
    let slot = SceneIndex::slot(agent);
    let view = &idx.vehicles[slot];
    let Some(own) = view
        .routes
        .first()
        .copied()
        .filter(|_| view.routes.len() == 1)
    else {
        return 0.0; // a vehicle without a known route cannot be driven
    };
    let me = Me {
        slot,
        route: own.route,
        s: own.s,
        v: view.speed,
        half_len: view.length / 2.0,
        half_wid: view.width / 2.0,
    };
    let route = &map.routes[me.route];
    let v_des = driver.v_des.min(params.speed_limit);
    let front = me.s + me.half_len;

    let idm = match leader_gap(map, scene, idx, &me) {
        Some((gap, v_lead)) => idm_accel(driver, me.v, v_des, Some((gap, v_lead))),
        None => idm_accel(driver, me.v, v_des, None),
    };
    let mut a = idm;

    // Intersection rule, until the vehicle has left every conflict zone.
    let passed = route.foes.iter().all(|c| me.s > c.end);
    if !passed {
        // Committed once it cannot stop before the first zone where it must yield anymore
        // (the original: within 7.5 m of the centre). Before that it stops at the stop line,
        // or just before that zone once its front is past the line.
        let zone = route
            .foes
            .iter()
            .filter(|c| c.yields)
            .map(|c| c.start - me.s)
            .fold(f64::INFINITY, f64::min);
        let committed = zone <= 0.0 || me.v * me.v / (2.0 * driver.d_max) >= zone;
        let j = junction_state(map, params, driver, idx, &me);
        if !j.gap_ok && !committed {
            let dist = if front <= route.stop_line_s {
                route.stop_line_s - front
            } else {
                zone
            };
            a = a.min(stop_accel(driver, me.v, dist));
        }
        if let Some(dist) = j.occupied_ahead {
            a = a.min(stop_accel(driver, me.v, dist));
        }
        if j.yield_inside && me.v > 0.0 {
            a = -driver.d_max;
        }
    }

    // Crosswalk rule: stop before a crossing while a pedestrian is on it or about to cross.
    for rc in &route.crossings {
        let near_edge = rc.s - rc.half_extent;
        if front > near_edge {
            continue; // committed: already on or past the crossing
        }
        let crossing = &map.crossings[rc.crossing];
        let waiting_for = scene.pedestrians.iter().any(|p| {
            p.on.is_some_and(|on| {
                on.crossing == rc.crossing
                    && progress(crossing, on.s, on.dir).0 < crossing_exit(crossing, on.dir)
            })
        });
        if waiting_for {
            a = a.min(stop_accel(driver, me.v, near_edge - front));
        }
    }
    a.clamp(-driver.d_max, driver.a_max)
}

/// Bumper-to-bumper gap and speed of the nearest road user ahead in the vehicle's path:
/// vehicles aligned with the route, and pedestrians standing in its lane.
fn leader_gap(map: &Map, scene: &Scene, idx: &SceneIndex, me: &Me) -> Option<(f64, f64)> {
    let route = &map.routes[me.route];
    let mut best: Option<(f64, f64)> = None;
    let mut consider = |gap: f64, v: f64| {
        if best.is_none_or(|(g, _)| gap < g) {
            best = Some((gap, v));
        }
    };
    let horizon = me.s + 60.0;
    for (slot, o) in idx.vehicles.iter().enumerate() {
        if slot == me.slot {
            continue;
        }
        let f = route.path.project(o.pos);
        if f.s <= me.s || f.s > horizon || f.t.abs() > me.half_wid + o.width / 2.0 {
            continue;
        }
        let aligned = crate::geometry::wrap_angle(o.heading - route.path.heading_at(f.s)).abs()
            < std::f64::consts::FRAC_PI_4;
        if aligned {
            consider(f.s - o.length / 2.0 - (me.s + me.half_len), o.speed);
        }
    }
    let ped = map.vtypes.ped;
    for p in &scene.pedestrians {
        let f = route.path.project(p.pos);
        if f.s <= me.s || f.s > horizon || f.t.abs() > me.half_wid + ped.width / 2.0 {
            continue;
        }
        consider(f.s - ped.length / 2.0 - (me.s + me.half_len), 0.0);
    }
    best
}

/// What the time-to-collision intersection rule sees for one driver.
#[derive(Debug, Clone, Copy)]
struct JunctionState {
    /// Every foe `me` must yield to, and that has not yet left its conflict zone, needs at
    /// least the threshold to reach it, accelerating at `ttc_accel` (0 if already inside).
    gap_ok: bool,
    /// Distance to the nearest conflict zone ahead that a foe currently occupies.
    occupied_ahead: Option<f64>,
    /// `me` is inside a zone together with a moving foe it must yield to: brake.
    yield_inside: bool,
}

fn junction_state(
    map: &Map,
    params: &Params,
    driver: &DriverParams,
    idx: &SceneIndex,
    me: &Me,
) -> JunctionState {
    let foes = &map.routes[me.route].foes;
    let mut st = JunctionState {
        gap_ok: true,
        occupied_ahead: None,
        yield_inside: false,
    };
    for (slot, o) in idx.vehicles.iter().enumerate() {
        if slot == me.slot {
            continue;
        }
        for m in &o.routes {
            let Some(c) = foes.iter().find(|c| c.foe == m.route) else {
                continue;
            };
            if m.s > c.foe_end || me.s > c.end {
                continue; // one of the two has left this conflict zone
            }
            let inside = m.s >= c.foe_start;
            if inside {
                if me.s < c.start {
                    let d = c.start - me.s;
                    st.occupied_ahead = Some(st.occupied_ahead.map_or(d, |x: f64| x.min(d)));
                } else if c.yields && o.speed > STOPPED_SPEED {
                    st.yield_inside = true;
                }
            }
            if c.yields {
                let ttc = if inside {
                    0.0
                } else {
                    ttc_with_accel(
                        c.foe_start - m.s,
                        o.speed,
                        driver.ttc_accel,
                        params.speed_limit,
                    )
                };
                if ttc < driver.ttc_threshold {
                    st.gap_ok = false;
                }
            }
        }
    }
    st
}

/// Distance walked along the crossing path in the walking direction, and the path length.
fn progress(c: &crate::map::Crossing, s: f64, dir: f64) -> (f64, f64) {
    let len = c.path.length();
    (if dir >= 0.0 { s } else { len - s }, len)
}

/// Progress at which a pedestrian has left the road part of the crossing.
fn crossing_exit(c: &crate::map::Crossing, dir: f64) -> f64 {
    if dir >= 0.0 {
        c.road_end
    } else {
        c.path.length() - c.road_start
    }
}

fn crossing_entry(c: &crate::map::Crossing, dir: f64) -> f64 {
    if dir >= 0.0 {
        c.road_start
    } else {
        c.path.length() - c.road_end
    }
}

/// Walking speed a pedestrian chooses: cross at the walking speed, but before stepping onto
/// the road wait at the kerb while a vehicle is on the crossing or would reach it within the
/// waiting time-to-collision.
pub fn pedestrian_speed(
    map: &Map,
    params: &Params,
    scene: &Scene,
    idx: &SceneIndex,
    ped: usize,
) -> f64 {
    let pp = &params.pedestrian;
    let p = &scene.pedestrians[ped];
    let Some(on) = p.on else {
        return pp.v_walk;
    };
    let c = &map.crossings[on.crossing];
    let (prog, _) = progress(c, on.s, on.dir);
    let entry = crossing_entry(c, on.dir);
    if prog >= entry {
        return pp.v_walk; // on the road or done: keep walking
    }
    let wait = idx.vehicles.iter().any(|o| {
        o.routes.iter().any(|m| {
            let r = &map.routes[m.route];
            r.crossings.iter().any(|rc| {
                if rc.crossing != on.crossing {
                    return false;
                }
                let front = m.s + o.length / 2.0;
                let rear = m.s - o.length / 2.0;
                let (near, far) = (rc.s - rc.half_extent, rc.s + rc.half_extent);
                if front > near + ON_CROSSING_TOLERANCE && rear < far {
                    return true; // on the crossing (a front bumper on the stop line is not)
                }
                front < near && o.speed > 0.0 && (near - front) / o.speed < pp.ttc_wait
            })
        })
    });
    if !wait {
        return pp.v_walk;
    }
    let kerb = entry - map.vtypes.ped.length / 2.0;
    ((kerb - prog) / params.dt).clamp(0.0, pp.v_walk)
}
