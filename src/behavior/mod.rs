//! Behaviour models of the paper, as pure functions of a scene: IDM car following, the
//! time-to-collision intersection rule with priorities, yielding at crosswalks, and the
//! pedestrians at the zebra crossings. The mirror's cars and pedestrians, the rule-based ego
//! and the model checker's transition model all evaluate these functions; where the paper is
//! silent they follow SUMO's drivers and pedestrians on this network (waiting for a vehicle
//! on the junction, zebra pedestrians), so that both worlds behave alike (docs/fidelity.md,
//! "Behaviour alignment").
//!
//! A vehicle knows its own route. Another car's route is used only when the scene carries it
//! (ground truth); otherwise the rules take the worst case over the routes compatible with its
//! pose ([`Map::match_car_routes`]).

pub mod idm;

use crate::geometry::{OrientedBox, Vec2};
use crate::map::{Map, RouteId, RouteMatch};
use crate::params::{DriverParams, Params};
use crate::scene::{EntityId, Scene};

pub use idm::{advance, idm_accel, idm_free, noise_applies, stop_accel, ttc_with_accel};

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

impl VehicleView {
    /// The ego as the rules see it, on its own route.
    pub fn ego(map: &Map, ego: &crate::scene::EgoState) -> Self {
        let dims = map.vtypes.ego;
        VehicleView {
            agent: Agent::Ego,
            id: None,
            pos: ego.pos,
            heading: ego.heading,
            speed: ego.speed,
            length: dims.length,
            width: dims.width,
            routes: vec![RouteMatch {
                route: map.ego_route,
                s: ego.s,
                t: 0.0,
            }],
        }
    }
}

/// Per-scene precomputation shared by all rules evaluated on that scene. Index 0 is the ego.
#[derive(Debug, Clone, Default)]
pub struct SceneIndex {
    pub vehicles: Vec<VehicleView>,
}

impl SceneIndex {
    pub fn new(map: &Map, scene: &Scene) -> Self {
        let mut vehicles = Vec::with_capacity(1 + scene.cars.len());
        vehicles.push(VehicleView::ego(map, &scene.ego));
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

/// Gap SUMO's striping pedestrians keep to a vehicle (`pedestrian.striping.mingap-to-vehicle`),
/// also how far short of a crossing's centre line a vehicle's front registers with them (m).
pub const PED_VEHICLE_GAP: f64 = 0.25;

/// Below this speed a vehicle counts as standing (m/s).
const STOPPED_SPEED: f64 = 0.1;

/// Whether a front bumper at arc length `front` is past the route's stop line, which is where
/// SUMO puts a vehicle on the junction: the end of its approach lane (sumo-behaviour-notes §2:
/// 0.2 m past it suffices, exactly on it does not).
pub fn front_on_junction(map: &Map, route: RouteId, front: f64) -> bool {
    front > map.routes[route].stop_line_s
}

/// Whether a vehicle of length `length` with its centre at `s` on `route` stands on the junction
/// or on one of the route's crossings: its front past the stop line and its rear not yet past
/// the junction's exit or the far edge of the route's last crossing.
pub fn on_junction(map: &Map, route: RouteId, s: f64, length: f64) -> bool {
    let r = &map.routes[route];
    let clear = r
        .crossings
        .iter()
        .map(|rc| rc.s + rc.half_extent)
        .fold(r.junction_exit_s, f64::max);
    front_on_junction(map, route, s + length / 2.0) && s - length / 2.0 < clear
}

/// [`on_junction`] for the ego at arc length `s`: the states in which the ego makes SUMO's
/// priority traffic wait and must not stand unless it can clear.
pub fn ego_on_junction(map: &Map, s: f64) -> bool {
    on_junction(map, map.ego_route, s, map.vtypes.ego.length)
}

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

    let mut a = idm_accel(driver, me.v, v_des, leader_gap(map, scene, idx, &me));

    // Intersection rule, until the vehicle has left every conflict zone.
    let passed = route.foes.iter().all(|c| me.s > c.end);
    if !passed {
        // Committed once it cannot stop before the first zone where it must yield anymore
        // (the original: within 7.5 m of the centre).
        let zone = route
            .foes
            .iter()
            .filter(|c| c.yields)
            .map(|c| c.start - me.s)
            .fold(f64::INFINITY, f64::min);
        let committed = zone <= 0.0 || me.v * me.v / (2.0 * driver.d_max) >= zone;
        let j = junction_state(map, params, driver, idx, &me);
        if !front_on_junction(map, me.route, front) {
            // Before the line: stop at it unless every foe leaves the gap. The ego also waits
            // there while a pedestrian is on one of its crossings, so that it never has to stop
            // inside the junction for one.
            let hold = !j.gap_ok
                || (agent == Agent::Ego
                    && route
                        .crossings
                        .iter()
                        .any(|rc| pedestrian_pending(map, params, scene, idx, rc.crossing)));
            if hold && !committed {
                a = a.min(stop_accel(driver, me.v, route.stop_line_s - front));
            }
        } else if !j.gap_ok && !committed {
            // On the junction it goes through (SUMO's foes wait for it); only a foe that will
            // not wait (it cannot stop any more) stops it, just before that zone.
            a = a.min(stop_accel(driver, me.v, zone));
        }
        if let Some(dist) = j.occupied_ahead {
            a = a.min(stop_accel(driver, me.v, dist));
        }
        if let Some(dist) = j.blocker_ahead {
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
        if pedestrian_pending(map, params, scene, idx, rc.crossing) {
            a = a.min(stop_accel(driver, me.v, near_edge - front));
        }
    }
    a.clamp(-driver.d_max, driver.a_max)
}

/// Whether a pedestrian is on crossing `k` (sidewalk approach included), has not yet left its
/// road part, and is not waiting at the kerb for a vehicle ([`kerb_wait`]): one who lets a
/// vehicle pass is not about to cross (SUMO's drivers do not yield to a person standing at
/// the kerb either).
fn pedestrian_pending(
    map: &Map,
    params: &Params,
    scene: &Scene,
    idx: &SceneIndex,
    k: usize,
) -> bool {
    let crossing = &map.crossings[k];
    let mut waits = None;
    scene.pedestrians.iter().any(|p| {
        p.on.is_some_and(|on| {
            if on.crossing != k {
                return false;
            }
            let prog = progress(crossing, on.s, on.dir).0;
            if prog >= crossing_exit(crossing, on.dir) {
                return false;
            }
            !before_kerb(prog, kerb_progress(map, crossing, on.dir))
                || !*waits.get_or_insert_with(|| kerb_wait(map, params, idx, k))
        })
    })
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
    /// Every foe `me` must yield to, that has not yet left its conflict zone and will not wait
    /// for `me`, needs at least the threshold to reach it, accelerating at `ttc_accel` (0 if
    /// already inside).
    gap_ok: bool,
    /// Distance to the nearest conflict zone ahead that a foe currently occupies.
    occupied_ahead: Option<f64>,
    /// Distance to where `me` waits for a foe that stands on the junction and must yield to it
    /// (SUMO's drivers wait for any vehicle on the junction until it has left their path).
    blocker_ahead: Option<f64>,
    /// `me` is inside a zone together with a moving foe it must yield to: brake.
    yield_inside: bool,
}

/// Where a driver on `route`, centre at `s`, waits for a foe standing on the junction across
/// conflict `c`, as a distance ahead (for [`stop_accel`]): at its stop line when the foe's
/// route merges into its own and it has not passed the line (SUMO's far-lane car), otherwise
/// just before the conflict zone (SUMO's near-lane car waits inside the junction).
fn blocker_wait_distance(
    map: &Map,
    route: RouteId,
    c: &crate::map::Conflict,
    s: f64,
    front: f64,
) -> f64 {
    let r = &map.routes[route];
    let merge = r.lanes.last() == map.routes[c.foe].lanes.last();
    if merge && front <= r.stop_line_s {
        r.stop_line_s - front
    } else {
        c.start - s
    }
}

/// Distance at which a driver on `route` (centre `s`, front `front`, speed `v`, hardest brake
/// `d_max`) waits for a vehicle on `blocker` route at centre `bs` with front `b_front`: `Some`
/// when the blocker is on the junction and has not left their conflict zone, the driver does
/// not yield to it, has not entered that zone and can still stop before its wait point.
#[allow(clippy::too_many_arguments)]
fn waits_for_blocker(
    map: &Map,
    route: RouteId,
    s: f64,
    front: f64,
    v: f64,
    d_max: f64,
    blocker: RouteId,
    bs: f64,
    b_front: f64,
) -> Option<f64> {
    let c = map.routes[route].foes.iter().find(|c| c.foe == blocker)?;
    if c.yields || s >= c.start || bs > c.foe_end || !front_on_junction(map, blocker, b_front) {
        return None;
    }
    let d = blocker_wait_distance(map, route, c, s, front);
    (d >= 0.0 && v * v / (2.0 * d_max) <= d).then_some(d)
}

/// Where a car of route `r` comes to rest when it waits (centre positions): before its stop
/// line, before each conflict zone and before each crossing, `margin` short of the point.
pub fn car_stop_points(map: &Map, r: crate::map::RouteId, margin: f64) -> Vec<f64> {
    let route = &map.routes[r];
    let half = map.vtypes.car.length / 2.0;
    let mut pts = vec![route.stop_line_s - half - margin];
    pts.extend(route.foes.iter().map(|c| c.start - margin));
    pts.extend(
        route
            .crossings
            .iter()
            .map(|c| c.s - c.half_extent - half - margin),
    );
    pts
}

/// How far ahead a car of `car` length on `route` (centre `s`, speed `v`) stops for the ego at
/// arc length `ego_s` under the shared junction rules, or `None` when it does not: the ego
/// stands on the junction and the car waits for it ([`driver_accel`]'s blocker rule), or the
/// ego is inside their conflict zone, which the car has not entered.
pub fn car_stop_for_ego(
    map: &Map,
    params: &Params,
    route: RouteId,
    s: f64,
    v: f64,
    ego_s: f64,
) -> Option<f64> {
    let c = map.routes[route]
        .foes
        .iter()
        .find(|c| c.foe == map.ego_route)?;
    let occupied =
        (ego_s >= c.foe_start && ego_s <= c.foe_end && s < c.start).then_some(c.start - s);
    let blocker = waits_for_blocker(
        map,
        route,
        s,
        s + map.vtypes.car.length / 2.0,
        v,
        params.car.d_max,
        map.ego_route,
        ego_s,
        ego_s + map.vtypes.ego.length / 2.0,
    );
    match (occupied, blocker) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

fn junction_state(
    map: &Map,
    params: &Params,
    driver: &DriverParams,
    idx: &SceneIndex,
    me: &Me,
) -> JunctionState {
    let foes = &map.routes[me.route].foes;
    let my_front = me.s + me.half_len;
    let mut st = JunctionState {
        gap_ok: true,
        occupied_ahead: None,
        blocker_ahead: None,
        yield_inside: false,
    };
    let min_into = |x: &mut Option<f64>, d: f64| *x = Some(x.map_or(d, |y| y.min(d)));
    for (slot, o) in idx.vehicles.iter().enumerate() {
        if slot == me.slot {
            continue;
        }
        let foe_driver = match o.agent {
            Agent::Ego => &params.ego,
            Agent::Car(_) => &params.car,
        };
        for m in &o.routes {
            let Some(c) = foes.iter().find(|c| c.foe == m.route) else {
                continue;
            };
            if m.s > c.foe_end || me.s > c.end {
                continue; // one of the two has left this conflict zone
            }
            let o_front = m.s + o.length / 2.0;
            if let Some(d) = waits_for_blocker(
                map,
                me.route,
                me.s,
                my_front,
                me.v,
                driver.d_max,
                m.route,
                m.s,
                o_front,
            ) {
                min_into(&mut st.blocker_ahead, d);
            }
            // The foe waits for `me` (standing on the junction): no gap is needed from it.
            let waits = waits_for_blocker(
                map,
                m.route,
                m.s,
                o_front,
                o.speed,
                foe_driver.d_max,
                me.route,
                me.s,
                my_front,
            )
            .is_some();
            let inside = m.s >= c.foe_start;
            if inside {
                if me.s < c.start {
                    min_into(&mut st.occupied_ahead, c.start - me.s);
                } else if c.yields && o.speed > STOPPED_SPEED && !waits {
                    st.yield_inside = true;
                }
            }
            if c.yields && !waits {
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

/// How far onto a crossing (m past its near edge) a vehicle's front must be to count as on
/// it for [`kerb_wait`]: a front bumper on the stop line is not.
const ON_CROSSING_TOLERANCE: f64 = 0.1;

/// The paper's crossing decision (the original's `IntelligentPedestrian`): a pedestrian who has
/// not stepped onto the road of crossing `k` waits at the kerb while a vehicle whose route
/// crosses it is on the crossing (its front past the near edge and its rear short of the far
/// one, or its box over the crossing's walking area: a turning vehicle's corner reaches the
/// walkers before its front does and leaves them after its rear does), or moves towards it
/// and would reach its near edge within `ttc_wait` at its current speed. The ego counts as any
/// vehicle.
pub fn kerb_wait(map: &Map, params: &Params, idx: &SceneIndex, k: usize) -> bool {
    let mut area = None;
    idx.vehicles
        .iter()
        .any(|o| holds_kerb(map, params, o, k, &mut area))
}

/// Whether the ego alone holds crossing `k`'s kerb pedestrians ([`kerb_wait`]): while it does,
/// none of them steps onto the road, whatever the other road users do.
pub fn ego_holds_kerb(map: &Map, params: &Params, ego: &crate::scene::EgoState, k: usize) -> bool {
    holds_kerb(map, params, &VehicleView::ego(map, ego), k, &mut None)
}

/// The vehicles other than the ego that stand or drive on each crossing, and so hold its kerb
/// pedestrians ([`kerb_wait`]), by id: the scene decomposition pairs a pedestrian they hold
/// only with them ([`KerbHolds::held`]). Paired with any other car, or none, it would be a
/// pedestrian free to step out, which it is not while they stay; the pair with its holder
/// models how long they stay (docs/checker.md, "Held pedestrians"). Only a vehicle on the
/// crossing counts, by `margin(vehicle)` metres at either end (the sensor's noise): one that
/// holds the pedestrians by approaching can brake and release them at any step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KerbHolds {
    by_crossing: Vec<Vec<EntityId>>,
    /// The pedestrians held at their kerb, with their crossing.
    held: Vec<(EntityId, usize)>,
}

impl KerbHolds {
    /// The holders of `idx`'s scene; no pedestrian is marked held yet ([`KerbHolds::with_held`]).
    pub fn new(map: &Map, idx: &SceneIndex, margin: impl Fn(&VehicleView) -> f64) -> Self {
        let by_crossing = (0..map.crossings.len())
            .map(|k| {
                idx.vehicles
                    .iter()
                    .filter(|o| o.agent != Agent::Ego)
                    .filter(|o| {
                        let m = margin(o);
                        !o.routes.is_empty()
                            && o.routes.iter().all(|r| {
                                map.routes[r.route]
                                    .crossings
                                    .iter()
                                    .find(|rc| rc.crossing == k)
                                    .is_some_and(|rc| {
                                        let (front, rear) =
                                            (r.s + o.length / 2.0, r.s - o.length / 2.0);
                                        front - m > rc.s - rc.half_extent + ON_CROSSING_TOLERANCE
                                            && rear + m < rc.s + rc.half_extent
                                    })
                            })
                    })
                    .filter_map(|o| o.id)
                    .collect()
            })
            .collect();
        KerbHolds {
            by_crossing,
            held: Vec::new(),
        }
    }

    /// The holders of a scene known exactly, its pedestrians before their kerb point held.
    pub fn of_scene(map: &Map, scene: &Scene, idx: &SceneIndex) -> Self {
        let holds = KerbHolds::new(map, idx, |_| 0.0);
        let held = scene
            .pedestrians
            .iter()
            .filter_map(|p| {
                let k = p.on?.crossing;
                (holds.crossing_held(k) && !past_kerb(map, p)).then_some((p.id, k))
            })
            .collect();
        holds.with_held(held)
    }

    /// Marks pedestrians (id, crossing) as held at their kerb.
    pub fn with_held(mut self, held: Vec<(EntityId, usize)>) -> Self {
        self.held = held;
        self
    }

    /// Whether a vehicle holds crossing `k`.
    pub fn crossing_held(&self, k: usize) -> bool {
        self.by_crossing.get(k).is_some_and(|h| !h.is_empty())
    }

    /// The crossing at whose kerb pedestrian `id` is held.
    pub fn held(&self, id: EntityId) -> Option<usize> {
        self.held.iter().find(|h| h.0 == id).map(|h| h.1)
    }

    /// Whether car `id` is among crossing `k`'s holders.
    pub fn holds(&self, k: usize, id: EntityId) -> bool {
        self.by_crossing.get(k).is_some_and(|h| h.contains(&id))
    }
}

/// Whether vehicle `o` holds crossing `k`'s kerb pedestrians for [`kerb_wait`]; `area` caches
/// the crossing's walking area, built only when needed.
fn holds_kerb(
    map: &Map,
    params: &Params,
    o: &VehicleView,
    k: usize,
    area: &mut Option<OrientedBox>,
) -> bool {
    let ttc = params.pedestrian.ttc_wait;
    o.routes.iter().any(|m| {
        map.routes[m.route].crossings.iter().any(|rc| {
            if rc.crossing != k {
                return false;
            }
            let walk = || *area.get_or_insert_with(|| walking_area(map, params, k));
            if let Some(on) = on_crossing(o, m, rc, walk) {
                return on;
            }
            let front = m.s + o.length / 2.0;
            o.speed > 0.0 && (rc.s - rc.half_extent - front) < ttc * o.speed
        })
    })
}

/// Whether vehicle `o`, on route match `m` that crosses `rc`, is on that crossing for
/// [`kerb_wait`]: with its front past the near edge, while its rear is short of the far one
/// or its box is over the walking area (`Some`: a turning vehicle's rear corner leaves the
/// walkers' band after its rear passes the edge); short of the near edge, `Some(true)` when
/// its box is over the walking area (`walk()`, built only when needed) and `None` otherwise
/// (then it may still hold the pedestrians as it approaches).
fn on_crossing(
    o: &VehicleView,
    m: &RouteMatch,
    rc: &crate::map::RouteCrossing,
    walk: impl FnOnce() -> OrientedBox,
) -> Option<bool> {
    let (front, rear) = (m.s + o.length / 2.0, m.s - o.length / 2.0);
    let over_walk = || OrientedBox::new(o.pos, o.heading, o.length, o.width).overlaps(&walk());
    if front > rc.s - rc.half_extent + ON_CROSSING_TOLERANCE {
        return Some(rear < rc.s + rc.half_extent || over_walk());
    }
    over_walk().then_some(true)
}

/// How long (s) crossing `k`'s kerb pedestrians stay held at least by the vehicles of `idx`
/// other than the ego that are on the crossing for [`kerb_wait`]: the time the last of them
/// needs to bring its rear past the crossing's far edge, accelerating at `a_max` plus three
/// standard deviations of the drivers' noise from its speed, with its position advanced by
/// `advance(vehicle)` metres (the sensor's noise). A lower bound whatever the holders do: no
/// pedestrian of the crossing steps onto the road before it. 0 when no such vehicle is there.
pub fn kerb_hold_time(
    map: &Map,
    params: &Params,
    idx: &SceneIndex,
    k: usize,
    advance: impl Fn(&VehicleView) -> f64,
) -> f64 {
    let a = params.car.a_max + 3.0 * params.car_accel_noise;
    let walk = walking_area(map, params, k);
    idx.vehicles
        .iter()
        .filter(|o| o.agent != Agent::Ego)
        .filter_map(|o| {
            // The shortest hold over the vehicle's compatible routes that cross `k`.
            o.routes
                .iter()
                .filter_map(|m| {
                    let rc = map.routes[m.route]
                        .crossings
                        .iter()
                        .find(|rc| rc.crossing == k)?;
                    if on_crossing(o, m, rc, || walk) != Some(true) {
                        return None;
                    }
                    let rear = m.s - o.length / 2.0;
                    let d = (rc.s + rc.half_extent - rear - advance(o)).max(0.0);
                    let v = o.speed.max(0.0);
                    Some(((v * v + 2.0 * a * d).sqrt() - v) / a)
                })
                .min_by(f64::total_cmp)
        })
        .fold(0.0, f64::max)
}

/// How wide a band of crossing `k` its pedestrians' boxes sweep: the lateral offsets they keep
/// (`params.pedestrian.lateral_margin` from each side) plus their own width. The model
/// checker's pedestrian boxes are this wide.
pub fn walking_width(map: &Map, params: &Params, k: usize) -> f64 {
    let spread = (map.crossings[k].width / 2.0 - params.pedestrian.lateral_margin).max(0.0);
    map.vtypes.ped.width + 2.0 * spread
}

/// Where crossing `k`'s pedestrians walk over the road: its road part, [`walking_width`] wide.
pub fn walking_area(map: &Map, params: &Params, k: usize) -> OrientedBox {
    let c = &map.crossings[k];
    let (centre, heading) = c.path.to_world((c.road_start + c.road_end) / 2.0, 0.0);
    OrientedBox::new(
        centre,
        heading,
        c.road_end - c.road_start,
        walking_width(map, params, k),
    )
}

/// The speed that brings a pedestrian who has not stepped onto the road to its kerb and holds
/// it there, when [`kerb_wait`] says it waits; `None` when it walks (or is on the road or past
/// it). SUMO's zebra pedestrians have no such decision; the SUMO world imposes this one as a
/// speed cap.
pub fn kerb_hold_speed(
    map: &Map,
    params: &Params,
    scene: &Scene,
    idx: &SceneIndex,
    ped: usize,
) -> Option<f64> {
    let on = scene.pedestrians[ped].on?;
    let c = &map.crossings[on.crossing];
    let prog = progress(c, on.s, on.dir).0;
    let kerb = kerb_progress(map, c, on.dir);
    if !before_kerb(prog, kerb) || !kerb_wait(map, params, idx, on.crossing) {
        return None;
    }
    Some(((kerb - prog) / params.dt).clamp(0.0, params.pedestrian.v_walk))
}

/// Walking progress at which a pedestrian's box reaches the road: where it waits at the kerb.
fn kerb_progress(map: &Map, c: &crate::map::Crossing, dir: f64) -> f64 {
    crossing_entry(c, dir) - map.vtypes.ped.length / 2.0
}

/// Arc length along crossing `k`'s path of the kerb point of its pedestrians walking in
/// direction `dir` (the sign of their progress along the path): where they wait.
pub fn kerb_s(map: &Map, k: usize, dir: f64) -> f64 {
    let c = &map.crossings[k];
    let kerb = kerb_progress(map, c, dir);
    if dir >= 0.0 {
        kerb
    } else {
        c.path.length() - kerb
    }
}

/// Whether pedestrian `p` has stepped past its kerb point: it has decided to cross and walks
/// on, over the road part and beyond it.
pub fn past_kerb(map: &Map, p: &crate::scene::Pedestrian) -> bool {
    p.on.is_some_and(|on| {
        let c = &map.crossings[on.crossing];
        !before_kerb(progress(c, on.s, on.dir).0, kerb_progress(map, c, on.dir))
    })
}

/// Whether a pedestrian at `prog` has not stepped past the kerb point `kerb`; one past it has
/// decided to cross and walks on.
fn before_kerb(prog: f64, kerb: f64) -> bool {
    prog <= kerb + 1e-9
}

/// Where the pedestrians of crossing `k` walking in direction `dir` stop before the vehicles
/// of `idx` that they register ([`pedestrian_speed`]), as walking progress of their centre:
/// [`PED_VEHICLE_GAP`] and half their length short of each such vehicle's near extent, each
/// with the vehicle's agent (the ego is among them).
pub fn walker_stops<'a>(
    map: &'a Map,
    idx: &'a SceneIndex,
    k: usize,
    dir: f64,
) -> impl Iterator<Item = (Agent, f64)> + 'a {
    let c = &map.crossings[k];
    let len = c.path.length();
    let half = map.vtypes.ped.length / 2.0;
    idx.vehicles
        .iter()
        .filter(move |o| {
            o.routes.iter().any(|m| {
                map.routes[m.route].crossings.iter().any(|rc| {
                    rc.crossing == k
                        && m.s + o.length / 2.0 > rc.s - PED_VEHICLE_GAP
                        && m.s - o.length / 2.0 < rc.s + PED_VEHICLE_GAP
                })
            })
        })
        .map(move |o| {
            // The vehicle's extent along the crossing, in walking progress.
            let near = crate::geometry::OrientedBox::new(o.pos, o.heading, o.length, o.width)
                .corners()
                .iter()
                .map(|&q| {
                    let s = c.path.project(q).s;
                    if dir >= 0.0 { s } else { len - s }
                })
                .fold(f64::INFINITY, f64::min);
            (o.agent, near - PED_VEHICLE_GAP - half)
        })
}

/// Walking speed a pedestrian chooses. Before stepping onto the road it decides as the paper's
/// pedestrians ([`kerb_wait`]). On the road it behaves as SUMO's striping pedestrians at a
/// zebra (priority) crossing (sumo-behaviour-notes §3): they have the right of way and walk at
/// the walking speed whatever approaches. A vehicle counts only once it stands on the crossing
/// with its front at least [`PED_VEHICLE_GAP`] short of where its route meets the crossing's
/// centre line (and its rear not that far past it); it is then an obstacle across the whole
/// crossing width, over its own extent along the crossing. A pedestrian who has not stepped
/// onto the road waits at the kerb (in both directions, as SUMO's); one on the road stops
/// [`PED_VEHICLE_GAP`] before it. Short of that threshold, or once the vehicle's rear is that
/// far past the centre line, the pedestrian walks on, into the vehicle if it is in the way.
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
    if let Some(v) = kerb_hold_speed(map, params, scene, idx, ped) {
        return v;
    }
    let c = &map.crossings[on.crossing];
    let (prog, _) = progress(c, on.s, on.dir);
    if prog >= crossing_exit(c, on.dir) {
        return pp.v_walk; // past the road: walk off
    }
    let half = map.vtypes.ped.length / 2.0;
    // Ahead: one already beside or past a vehicle walks on.
    let mut stop = walker_stops(map, idx, on.crossing, on.dir)
        .map(|(_, x)| x)
        .filter(|&x| x >= prog)
        .fold(f64::INFINITY, f64::min);
    if !stop.is_finite() {
        return pp.v_walk;
    }
    let entry = crossing_entry(c, on.dir);
    if prog < entry {
        stop = stop.min(entry - half); // not on the road yet: wait at the kerb
    }
    ((stop - prog) / params.dt).clamp(0.0, pp.v_walk)
}
