//! Behaviour models on hand-built scenes of the real map, and the geometry they rely on.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use safeturn::behavior::{
    Agent, SceneIndex, driver_accel, idm_accel, pedestrian_speed, stop_accel, ttc_with_accel,
};
use safeturn::geometry::{OrientedBox, v2};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::scene::{Car, EgoState, OnCrossing, Pedestrian, Scene};

fn map() -> Map {
    Map::load_default().unwrap()
}

fn ego_at(m: &Map, s: f64, speed: f64) -> EgoState {
    let (pos, heading) = m.ego().pose(s);
    EgoState {
        s,
        speed,
        pos,
        heading,
    }
}

fn car_on(m: &Map, route: &str, s: f64, speed: f64, known: bool) -> Car {
    let r = m.route_by_id(route).unwrap();
    let (pos, heading) = m.routes[r].pose(s);
    Car {
        id: 1,
        pos,
        heading,
        speed,
        route: known.then_some((r, s)),
    }
}

fn ped_on(m: &Map, crossing: &str, progress: f64, dir: f64) -> Pedestrian {
    let k = m.crossing_by_id(crossing).unwrap();
    let c = &m.crossings[k];
    let s = if dir > 0.0 {
        progress
    } else {
        c.path.length() - progress
    };
    let (pos, h) = c.path.to_world(s, 0.0);
    let heading = if dir > 0.0 { h } else { h + PI };
    Pedestrian {
        id: 7,
        pos,
        heading,
        speed: 1.0,
        on: Some(OnCrossing {
            crossing: k,
            s,
            t: 0.0,
            dir,
        }),
    }
}

fn scene(ego: EgoState, cars: Vec<Car>, pedestrians: Vec<Pedestrian>) -> Scene {
    Scene {
        step: 0,
        ego,
        cars,
        pedestrians,
        obstacles: vec![],
    }
}

#[test]
fn oriented_box_overlap_cases() {
    let a = OrientedBox::new(v2(0.0, 0.0), 0.0, 4.0, 2.0);
    assert!(
        a.overlaps(&OrientedBox::new(v2(3.0, 0.0), 0.0, 4.0, 2.0)),
        "overlapping along x"
    );
    assert!(
        !a.overlaps(&OrientedBox::new(v2(4.5, 0.0), 0.0, 4.0, 2.0)),
        "separated along x"
    );
    assert!(
        !a.overlaps(&OrientedBox::new(v2(4.0, 0.0), 0.0, 4.0, 2.0)),
        "touching is not overlap"
    );
    assert!(
        a.overlaps(&OrientedBox::new(v2(0.0, 0.0), 0.0, 1.0, 1.0)),
        "contained"
    );
    // A 2 m square rotated 45° reaches √2 from its centre; a's face is at x = 2.
    let diamond = |x| OrientedBox::new(v2(x, 0.0), FRAC_PI_4, 2.0, 2.0);
    assert!(a.overlaps(&diamond(3.3)), "diamond tip inside");
    assert!(!a.overlaps(&diamond(3.5)), "diamond tip outside");
    // Separated only along the second box's own normal: both boxes' x and y extents overlap.
    let thin = OrientedBox::new(v2(2.6, 1.6), -FRAC_PI_4, 3.0, 0.2);
    assert!(!a.overlaps(&thin));
    assert!(a.overlaps(&OrientedBox::new(v2(1.9, 1.1), -FRAC_PI_4, 3.0, 0.2)));
    assert!(
        a.overlaps(&OrientedBox::new(v2(0.0, 0.5), FRAC_PI_2, 4.0, 0.5)),
        "crossing bars"
    );
}

#[test]
fn idm_unit_cases() {
    let p = Params::default().car;
    assert!(
        (idm_accel(&p, 2.0, 6.0, None) - 1.0).abs() < 1e-12,
        "free road tracker capped at a_max"
    );
    assert!(
        (idm_accel(&p, 5.5, 6.0, None) - 0.5).abs() < 1e-12,
        "free road k (v_des - v)"
    );
    assert_eq!(
        idm_accel(&p, 3.0, 6.0, Some((-0.1, 0.0))),
        -p.d_max,
        "overlap brakes hard"
    );
    // Standing in a queue at the minimum gap: no acceleration either way (s* = s_min).
    let a = idm_accel(&p, 0.0, 6.0, Some((p.s_min, 0.0)));
    assert!(a.abs() < 1e-12, "{a}");
    // Closing fast on a standing leader brakes, far away it does not.
    assert!(idm_accel(&p, 6.0, 6.0, Some((8.0, 0.0))) < -3.0);
    assert!(idm_accel(&p, 3.0, 6.0, Some((200.0, 3.0))) > 0.5);
    // Stopping at a line: strong braking close to it, free-ish far from it.
    assert!(stop_accel(&p, 6.0, 5.0) <= -p.d_max + 1e-9);
    assert!(stop_accel(&p, 2.0, 100.0) > 0.8);
    assert_eq!(stop_accel(&p, 1.0, 0.0), -p.d_max);
}

#[test]
fn time_to_collision_with_acceleration() {
    assert!((ttc_with_accel(10.0, 5.0, 0.0, 10.0) - 2.0).abs() < 1e-12);
    // From rest with a = 2: d = t² → t = √10.
    assert!((ttc_with_accel(10.0, 0.0, 2.0, 10.0) - 10f64.sqrt()).abs() < 1e-12);
    // Speed cap: reach 10 m/s after 2 s (12 m covered from 2 m/s... then cruise).
    let t = ttc_with_accel(40.0, 2.0, 4.0, 10.0);
    assert!((t - (2.0 + (40.0 - 12.0) / 10.0)).abs() < 1e-12, "{t}");
    assert!(ttc_with_accel(5.0, 0.0, 0.0, 10.0).is_infinite());
    assert_eq!(ttc_with_accel(-1.0, 3.0, 1.0, 10.0), 0.0);
}

#[test]
fn ego_waits_for_a_close_priority_car_and_goes_when_it_is_far() {
    let m = map();
    let p = Params::default();
    let ego = ego_at(&m, m.ego().stop_line_s - 2.0, 0.0);
    let decide = |car: Car| {
        let sc = scene(ego, vec![car], vec![]).without_routes();
        let idx = SceneIndex::new(&m, &sc);
        driver_accel(&m, &p, &p.ego, &sc, &idx, Agent::Ego)
    };
    // Westbound car 10 m before its stop line at 8 m/s: about 1.5 s from the conflict zone.
    let close = decide(car_on(&m, "EW", 33.0, 8.0, true));
    assert!(close < 0.0, "ego holds at the stop line: {close}");
    assert_eq!(
        p.nearest_action(close),
        0,
        "mapped to the hardest brake (it is at rest)"
    );
    // The same car at the window edge, slow: plenty of time.
    let far = decide(car_on(&m, "EW", 20.0, 1.0, true));
    assert!(far > 1.0, "ego goes: {far}");
    // A car on the far side that has already left the conflict zone is ignored.
    let gone = decide(car_on(&m, "WE", 60.0, 8.0, true));
    assert!(gone > 1.0, "{gone}");
}

#[test]
fn left_turner_from_the_east_yields_to_an_ego_inside_the_junction() {
    let m = map();
    let p = Params::default();
    let car = car_on(&m, "ES", 38.0, 5.0, true);
    let decide = |ego: EgoState| {
        let sc = scene(ego, vec![car], vec![]);
        let idx = SceneIndex::new(&m, &sc);
        driver_accel(&m, &p, &p.car, &sc, &idx, Agent::Car(0))
    };
    let ego_waiting = decide(ego_at(&m, m.ego().stop_line_s - 2.0, 0.0));
    let ego_inside = decide(ego_at(&m, 48.0, 4.0));
    assert!(
        ego_waiting > 0.0,
        "the ego at its stop line does not stop the car: {ego_waiting}"
    );
    assert!(
        ego_inside < -2.0,
        "the car stops for the ego in the junction: {ego_inside}"
    );
}

#[test]
fn pedestrian_waits_for_an_approaching_car() {
    let m = map();
    let p = Params::default();
    // A pedestrian at the south kerb of the east crossing, about to cross northwards.
    let ped = ped_on(&m, "C_c0", 1.5, 1.0);
    let speed = |car: Car| {
        let sc = scene(ego_at(&m, 41.0, 0.0), vec![car], vec![ped]);
        let idx = SceneIndex::new(&m, &sc);
        pedestrian_speed(&m, &p, &sc, &idx, 0)
    };
    // A westbound car 12 m before the crossing at 6 m/s reaches it in 2 s < 4.5 s.
    assert_eq!(
        speed(car_on(&m, "WE", 41.0, 6.0, true)),
        0.0,
        "waits at the kerb"
    );
    // The same car standing still, or far away, does not stop the pedestrian.
    assert_eq!(
        speed(car_on(&m, "WE", 41.0, 0.0, true)),
        p.pedestrian.v_walk
    );
    assert_eq!(
        speed(car_on(&m, "WE", 21.0, 2.0, true)),
        p.pedestrian.v_walk
    );
    // Once on the road the pedestrian keeps walking whatever comes.
    let on_road = ped_on(&m, "C_c0", 3.0, 1.0);
    let sc = scene(
        ego_at(&m, 41.0, 0.0),
        vec![car_on(&m, "WE", 41.0, 6.0, true)],
        vec![on_road],
    );
    let idx = SceneIndex::new(&m, &sc);
    assert_eq!(pedestrian_speed(&m, &p, &sc, &idx, 0), p.pedestrian.v_walk);
}

#[test]
fn car_yields_to_a_crossing_pedestrian() {
    let m = map();
    let p = Params::default();
    // A westbound car 14 m before the east crossing at 6 m/s.
    let car = car_on(&m, "EW", 29.0, 6.0, true);
    let accel = |peds: Vec<Pedestrian>| {
        let sc = scene(ego_at(&m, 41.0, 0.0), vec![car], peds);
        let idx = SceneIndex::new(&m, &sc);
        driver_accel(&m, &p, &p.car, &sc, &idx, Agent::Car(0))
    };
    let free = accel(vec![]);
    assert!(free >= 0.0, "{free}");
    let crossing = accel(vec![ped_on(&m, "C_c0", 4.0, 1.0)]);
    assert!(
        crossing < -1.5,
        "brakes for a pedestrian on the crossing: {crossing}"
    );
    let approaching = accel(vec![ped_on(&m, "C_c0", 0.5, -1.0)]);
    assert!(
        approaching < -1.5,
        "and for one about to cross: {approaching}"
    );
    let done = accel(vec![ped_on(&m, "C_c0", 9.0, 1.0)]);
    assert!(done >= 0.0, "not for one who has crossed: {done}");
}
