//! Behaviour models on hand-built scenes of the real map, and the geometry they rely on.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use safeturn::behavior::{
    Agent, SceneIndex, advance, driver_accel, ego_on_junction, idm_accel, idm_free,
    pedestrian_speed, stop_accel, ttc_with_accel,
};
use safeturn::geometry::{OrientedBox, v2};
use safeturn::map::{Map, RouteCrossing};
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
        (idm_accel(&p, 4.0, 6.0, None) - (1.0 - (4.0f64 / 6.0).powi(4))).abs() < 1e-12,
        "free road: IDM's a_max (1 - (v / v0)^4)"
    );
    assert_eq!(idm_accel(&p, 6.0, 6.0, None), 0.0);
    assert!(
        idm_accel(&p, 8.0, 6.0, None) < 0.0,
        "above v0 it slows down"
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
fn free_road_matches_sumo_idm() {
    // sumo-behaviour-notes §1: SUMO's IDM car inserted at 4 m/s, speed after 0.1, 0.9, 1.9,
    // 3.9 and 9.9 s (printed to 3 decimals).
    let p = Params::default();
    let (mut s, mut v) = (0.0, 4.0);
    let mut at = vec![];
    for k in 1..=99 {
        (s, v) = advance(s, v, idm_free(&p.car, v, p.car.v_des), p.dt, p.speed_limit);
        if [1, 9, 19, 39, 99].contains(&k) {
            at.push(v);
        }
    }
    let sumo = [4.080, 4.659, 5.203, 5.765, 5.996];
    for (a, b) in at.iter().zip(sumo) {
        assert!((a - b).abs() < 1.5e-3, "{at:?} vs {sumo:?}");
    }
    assert!(s > 0.0);
}

#[test]
fn on_junction_is_front_past_the_stop_line() {
    let m = map();
    let line = m.ego().stop_line_s;
    let half = m.vtypes.ego.length / 2.0;
    assert!(!ego_on_junction(&m, line - half), "front on the line");
    assert!(ego_on_junction(&m, line - half + 0.2));
    assert!(ego_on_junction(&m, 52.0));
    assert!(
        !ego_on_junction(&m, m.ego().junction_exit_s + half + 0.1),
        "rear past the west crossing"
    );
}

/// A pedestrian on crossing `crossing` at `progress` walking `dir`, beside the given vehicles.
fn ped_speed(m: &Map, ego: EgoState, cars: Vec<Car>, ped: Pedestrian) -> f64 {
    let p = Params::default();
    let sc = scene(ego, cars, vec![ped]);
    let idx = SceneIndex::new(m, &sc);
    pedestrian_speed(m, &p, &sc, &idx, 0)
}

#[test]
fn pedestrians_wait_at_the_kerb_for_a_vehicle_within_the_time_to_collision() {
    let m = map();
    let p = Params::default();
    let ego = ego_at(&m, 41.0, 0.0);
    let c0 = m.crossing_by_id("C_c0").unwrap();
    let entry = m.crossings[c0].road_start;
    let at_kerb = entry - m.vtypes.ped.length / 2.0;
    // At the kerb of the east crossing, a WE car 12 m before it at 6 m/s (2 s away): the
    // paper's pedestrian waits; the same car at 2 m/s (6 s) or standing lets it go, and one
    // already on the road walks on whatever approaches (SUMO's zebra).
    let speed = |car_v: f64, progress: f64, dir: f64| {
        ped_speed(
            &m,
            ego,
            vec![car_on(&m, "WE", 41.0, car_v, true)],
            ped_on(&m, "C_c0", progress, dir),
        )
    };
    assert_eq!(speed(6.0, at_kerb, 1.0), 0.0, "waits at the kerb");
    let approach = speed(6.0, at_kerb - 0.05, 1.0);
    assert!(
        (approach - 0.5).abs() < 1e-9,
        "walks to the kerb: {approach}"
    );
    assert_eq!(speed(2.0, at_kerb, 1.0), p.pedestrian.v_walk);
    assert_eq!(speed(0.0, at_kerb, 1.0), p.pedestrian.v_walk);
    assert_eq!(speed(6.0, entry + 0.5, 1.0), p.pedestrian.v_walk);
    // The ego counts as any vehicle: driving towards the south crossing, it holds a pedestrian
    // at either kerb; standing at its line it does not.
    let line = m.ego().stop_line_s;
    let c1 = m.crossing_by_id("C_c1").unwrap();
    let kerb1 = m.crossings[c1].road_start - m.vtypes.ped.length / 2.0;
    for dir in [1.0, -1.0] {
        let ped = ped_on(&m, "C_c1", kerb1, dir);
        assert_eq!(ped_speed(&m, ego_at(&m, line - 2.0, 2.0), vec![], ped), 0.0);
        assert_eq!(
            ped_speed(&m, ego_at(&m, line - 2.0, 0.0), vec![], ped),
            p.pedestrian.v_walk
        );
    }
}

#[test]
fn pedestrians_stop_for_a_vehicle_standing_on_the_crossing_as_in_sumo() {
    let m = map();
    let p = Params::default();
    let line = m.ego().stop_line_s;
    let ego_front = |d: f64| ego_at(&m, line + d - 2.0, 0.0);
    // The south crossing's path runs west to east (dir +1 = eastbound); the ego's lane is its
    // eastern half, so an eastbound pedestrian meets the ego after crossing the other lane.
    let east_far = ped_on(&m, "C_c1", 1.5, 1.0); // west kerb, eastbound
    let west_near = ped_on(&m, "C_c1", 1.5, -1.0); // east kerb, westbound (the ego's side)
    // d = 2: registered (front past 1.52 - 0.25 m). Both wait at their kerb (SUMO 1.28 with
    // this project's options: d 2.3-5 m, both directions), one already on the road walks
    // towards it and stops in front.
    assert_eq!(ped_speed(&m, ego_front(2.0), vec![], east_far), 0.0, "kerb");
    // Walked step by step from the road, it stops short of the ego's box and stays there.
    let mut walker = ped_on(&m, "C_c1", 2.6, 1.0);
    for _ in 0..100 {
        let v = ped_speed(&m, ego_front(2.0), vec![], walker);
        let mut on = walker.on.unwrap();
        on.s += on.dir * v * p.dt;
        walker.on = Some(on);
        walker.pos = m.crossings[on.crossing].path.to_world(on.s, 0.0).0;
    }
    let ego_box = scene(ego_front(2.0), vec![], vec![walker]);
    assert!(!ego_box.ego_collides(&m), "stopped in front");
    assert_eq!(ped_speed(&m, ego_front(2.0), vec![], walker), 0.0);
    assert!(
        walker.pos.x > -1.0,
        "it crossed the other lane: {:?}",
        walker.pos
    );
    let close = ped_on(&m, "C_c1", 4.0, 1.0);
    assert_eq!(
        ped_speed(&m, ego_front(2.0), vec![], west_near),
        0.0,
        "waits at the kerb"
    );
    // d = 0.8 and d = 6 (the rear 2 m onto the crossing): not registered, so one on the road
    // walks on (SUMO: "free" or "HIT"), and one at the kerb waits by the paper's decision (a
    // vehicle on the crossing); d = 0, a standing ego with its front on the stop line, is not
    // on the crossing: both walk.
    for d in [0.0, 0.8, 6.0] {
        let kerb = ped_speed(&m, ego_front(d), vec![], west_near);
        if d == 0.0 {
            assert_eq!(kerb, p.pedestrian.v_walk);
        } else {
            assert_eq!(kerb, 0.0, "d {d}");
        }
        assert_eq!(
            ped_speed(&m, ego_front(d), vec![], close),
            p.pedestrian.v_walk
        );
    }
    // A WE car standing on the west crossing (waiting inside the junction) blocks it too.
    let car = car_on(&m, "WE", 43.8, 0.0, true);
    let south = ped_on(&m, "C_c2", 4.8, 1.0); // walking south on the west crossing
    let v = ped_speed(&m, ego_at(&m, 41.0, 0.0), vec![car], south);
    assert!(v < 0.6, "slows to stop in front of the car: {v}");
}

#[test]
fn priority_cars_wait_for_an_ego_on_the_junction_where_sumo_does() {
    let m = map();
    let p = Params::default();
    let line = m.ego().stop_line_s;
    let run = |route: &str, d: f64| -> (f64, f64) {
        // A car 30 m out at 6 m/s, ego standing with its front d past the line; simulate the
        // car alone (no noise) for 25 s.
        let (mut s, mut v) = (20.0, 6.0);
        for _ in 0..250 {
            let sc = scene(
                ego_at(&m, line + d - 2.0, 0.0),
                vec![car_on(&m, route, s, v, true)],
                vec![],
            );
            let idx = SceneIndex::new(&m, &sc);
            let a = driver_accel(&m, &p, &p.car, &sc, &idx, Agent::Car(0));
            (s, v) = advance(s, v, a, p.dt, p.speed_limit);
        }
        (s + 2.0, v) // front, speed
    };
    // d = 0: not on the junction, both pass.
    assert!(run("WE", 0.0).0 > 80.0);
    assert!(run("EW", 0.0).0 > 80.0);
    // d = 0.5: WE waits inside the junction past the west crossing (SUMO's IDM car: front
    // 46.88; here 46.4), ES inside before the ego's lane (SUMO 48.17; here 48.6), EW at its
    // stop line (SUMO 42.9; here 42.9).
    let (we, vwe) = run("WE", 0.5);
    assert!(vwe < 0.05 && we > 46.0 && we < 47.0, "WE front {we}");
    let (es, ves) = run("ES", 0.5);
    assert!(ves < 0.05 && es > 48.0 && es < 49.0, "ES front {es}");
    let (ew, vew) = run("EW", 0.5);
    assert!(vew < 0.05 && ew > 42.5 && ew <= 43.0, "EW front {ew}");
}

#[test]
fn rule_based_ego_commits_once_past_the_line() {
    let m = map();
    let p = Params::default();
    let line = m.ego().stop_line_s;
    let decide = |ego: EgoState, cars: Vec<Car>, peds: Vec<Pedestrian>| {
        let sc = scene(ego, cars, peds).without_routes();
        let idx = SceneIndex::new(&m, &sc);
        driver_accel(&m, &p, &p.ego, &sc, &idx, Agent::Ego)
    };
    let close_ew = car_on(&m, "EW", 33.0, 8.0, true); // ~1.5 s from the zone
    // At the line: waits. 0.5 m past it: goes on, the car can stop for it.
    assert!(decide(ego_at(&m, line - 2.0, 0.0), vec![close_ew], vec![]) < 0.0);
    let past = decide(ego_at(&m, line - 1.5, 1.0), vec![close_ew], vec![]);
    assert!(past > 0.0, "past the line it goes through: {past}");
    // A car that can no longer stop before its wait point does stop it, before the zone.
    let late = car_on(&m, "WE", 41.5, 8.0, true);
    let stopped = decide(ego_at(&m, 41.2, 2.0), vec![late], vec![]);
    assert!(stopped < -1.0, "{stopped}");
    let free = decide(ego_at(&m, 41.2, 2.0), vec![], vec![]);
    assert!(free > 0.0, "{free}");
    // At the line it waits for a pedestrian on the exit (west) crossing, so that it does not
    // have to stop inside the junction for it.
    let west = ped_on(&m, "C_c2", 1.0, -1.0);
    assert!(decide(ego_at(&m, line - 2.0, 0.0), vec![], vec![west]) <= 0.0);
    assert!(decide(ego_at(&m, line - 2.0, 0.0), vec![], vec![]) > 0.0);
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
    // One at the kerb waits for the car 2.3 s away (the paper's pedestrian), so it drives on.
    let approaching = accel(vec![ped_on(&m, "C_c0", 0.5, -1.0)]);
    assert!(
        approaching >= 0.0,
        "not for one letting it pass: {approaching}"
    );
    // A car 8 m before the crossing at 1.5 m/s (5.3 s away): the pedestrian is about to cross,
    // and the car plans its stop before the crossing (IDM towards the stop point).
    let slow = |peds: Vec<Pedestrian>| {
        let sc = scene(
            ego_at(&m, 41.0, 0.0),
            vec![car_on(&m, "EW", 33.0, 1.5, true)],
            peds,
        );
        let idx = SceneIndex::new(&m, &sc);
        driver_accel(&m, &p, &p.car, &sc, &idx, Agent::Car(0))
    };
    let (free_slow, about) = (slow(vec![]), slow(vec![ped_on(&m, "C_c0", 0.5, -1.0)]));
    assert!(
        about < free_slow - 0.1,
        "plans to stop for one about to cross: {about} (free road {free_slow})"
    );
    let done = accel(vec![ped_on(&m, "C_c0", 9.0, 1.0)]);
    assert!(done >= 0.0, "not for one who has crossed: {done}");
}

/// The ego's crossing `id` (its index and where the ego's route meets it) and whether the
/// ego's box, its centre at `s`, is over the crossing's walking area.
fn ego_crossing<'a>(
    m: &'a Map,
    p: &Params,
    id: &str,
) -> (usize, RouteCrossing, impl Fn(f64) -> bool + 'a) {
    let k = m.crossing_by_id(id).unwrap();
    let rc = *m
        .ego()
        .crossings
        .iter()
        .find(|rc| rc.crossing == k)
        .unwrap();
    let area = safeturn::behavior::walking_area(m, p, k);
    let over = move |s: f64| {
        let e = ego_at(m, s, 0.0);
        OrientedBox::new(e.pos, e.heading, m.vtypes.ego.length, m.vtypes.ego.width).overlaps(&area)
    };
    (k, rc, over)
}

#[test]
fn a_turning_ego_whose_corner_is_over_the_walking_area_holds_the_kerb_pedestrians() {
    let m = map();
    let p = Params::default();
    let (c2, rc, over) = ego_crossing(&m, &p, "C_c2");
    let front_on_edge = rc.s - rc.half_extent - m.vtypes.ego.length / 2.0;
    let kerb = m.crossings[c2].road_start - m.vtypes.ped.length / 2.0;
    // Turning onto the west arm, the standing ego's corner is over the walkers' part of the
    // crossing 0.3 m before its front reaches the near edge (mirror e, seed 1, episode 805:
    // the pedestrians walked into it there); 1 m before, it is clear of them.
    assert!(over(front_on_edge - 0.3) && !over(front_on_edge - 1.0));
    for dir in [1.0, -1.0] {
        let ped = ped_on(&m, "C_c2", kerb, dir);
        let at = |d: f64| ped_speed(&m, ego_at(&m, front_on_edge - d, 0.0), vec![], ped);
        assert_eq!(
            at(0.3),
            0.0,
            "dir {dir}: waits for the ego over the crossing"
        );
        assert_eq!(at(1.0), p.pedestrian.v_walk, "dir {dir}: walks");
    }
}

#[test]
fn a_turning_ego_holds_the_kerb_pedestrians_until_its_rear_corner_leaves_the_walking_area() {
    let m = map();
    let p = Params::default();
    let (c1, rc, over) = ego_crossing(&m, &p, "C_c1");
    let rear_on_edge = rc.s + rc.half_extent + m.vtypes.ego.length / 2.0;
    // Turning left, the ego's rear passes C_c1's far edge while its corner is still over the
    // walkers' band (mirror e, seed 20261225, episode 535: released at 48.38 m, they stepped
    // out towards the ego standing there); 0.6 m further on it is clear of them.
    assert!(over(rear_on_edge + 0.3) && !over(rear_on_edge + 0.6));
    for dir in [1.0, -1.0] {
        let s = safeturn::behavior::kerb_s(&m, c1, dir);
        let kerb = if dir > 0.0 {
            s
        } else {
            m.crossings[c1].path.length() - s
        };
        let ped = ped_on(&m, "C_c1", kerb, dir);
        let at = |d: f64| ped_speed(&m, ego_at(&m, rear_on_edge + d, 0.0), vec![], ped);
        assert_eq!(
            at(0.3),
            0.0,
            "dir {dir}: waits while the ego's corner is over the crossing"
        );
        assert_eq!(
            at(0.6),
            p.pedestrian.v_walk,
            "dir {dir}: walks once it is clear"
        );
    }
}

#[test]
fn a_car_standing_on_a_crossing_holds_its_kerb_pedestrians_at_least_until_its_rear_can_clear_it() {
    let m = map();
    let p = Params::default();
    let c2 = m.crossing_by_id("C_c2").unwrap();
    let r = m.route_by_id("WE").unwrap();
    let rc = *m.routes[r]
        .crossings
        .iter()
        .find(|rc| rc.crossing == c2)
        .unwrap();
    let far = rc.s + rc.half_extent;
    let hold = |car: Car| {
        let idx = SceneIndex::new(&m, &scene(ego_at(&m, 50.0, 0.0), vec![car], vec![]));
        safeturn::behavior::kerb_hold_time(&m, &p, &idx, c2, |_| 0.0)
    };
    // Standing with its rear 2 m short of the far edge: the fastest it can clear it.
    let a = p.car.a_max + 3.0 * p.car_accel_noise;
    let s = far - 2.0 + m.vtypes.car.length / 2.0;
    for known in [true, false] {
        let t = hold(car_on(&m, "WE", s, 0.0, known));
        assert!(
            (t - (2.0 * 2.0 / a).sqrt()).abs() < 1e-9,
            "known {known}: {t}"
        );
    }
    // Moving, it clears it sooner; past it, or short of it, it holds nobody; the ego never
    // counts (the model checker resolves its own hold).
    assert!(hold(car_on(&m, "WE", s, 3.0, true)) < hold(car_on(&m, "WE", s, 0.0, true)));
    assert_eq!(
        hold(car_on(&m, "WE", far + m.vtypes.car.length, 0.0, true)),
        0.0
    );
    assert_eq!(
        hold(car_on(&m, "WE", rc.s - rc.half_extent - 5.0, 0.0, true)),
        0.0
    );
    let idx = SceneIndex::new(&m, &scene(ego_at(&m, 53.0, 0.0), vec![], vec![]));
    assert_eq!(
        safeturn::behavior::kerb_hold_time(&m, &p, &idx, c2, |_| 0.0),
        0.0
    );
    // The pedestrians' own rule agrees that it holds them.
    let ped = ped_on(
        &m,
        "C_c2",
        m.crossings[c2].road_start - m.vtypes.ped.length / 2.0,
        1.0,
    );
    let idx = SceneIndex::new(
        &m,
        &scene(
            ego_at(&m, 30.0, 0.0),
            vec![car_on(&m, "WE", s, 0.0, true)],
            vec![ped],
        ),
    );
    assert!(safeturn::behavior::kerb_wait(&m, &p, &idx, c2));
}
