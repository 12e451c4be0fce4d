//! Sensor model, obstacles and the observation/belief seam, on the project's committed net.

use std::sync::Arc;

use safeturn::belief::{BeliefUpdater, PreviousObservation, UpdaterKind};
use safeturn::eval::{Controller, run_episode};
use safeturn::geometry::{Vec2, point_in_polygon, v2};
use safeturn::map::{LaneKind, Map};
use safeturn::obstacles::{BUILDING_DEPTH, Side, building, from_poly_xml, to_poly_xml};
use safeturn::params::Params;
use safeturn::policy::{Policy, PolicyKind, RuleBased};
use safeturn::scenario::{Scenario, SensorSpec};
use safeturn::scene::{Car, EgoState, EntityId, Obstacle, OnCrossing, Pedestrian, Scene};
use safeturn::sensor::{
    Observation, PHANTOM_ID_BASE, Sensor, ego_front, is_phantom, line_of_sight, sight_lines,
};
use safeturn::world::{MirrorWorld, World};

fn map() -> Map {
    Map::load_default().expect("committed net loads")
}

/// The ego waiting with its front on the stop line, as at the start of every episode.
fn ego(map: &Map) -> EgoState {
    let r = map.ego();
    let s = r.stop_line_s - map.vtypes.ego.length / 2.0;
    let (pos, heading) = r.pose(s);
    EgoState {
        s,
        speed: 0.0,
        pos,
        heading,
    }
}

/// A car on route `id` whose centre is at map x coordinate `x` (straight routes), speed `v`.
fn car_at_x(map: &Map, id: EntityId, route: &str, x: f64, v: f64) -> Car {
    let r = map.route_by_id(route).unwrap();
    let path = &map.routes[r].path;
    let s = path.project(v2(x, path.point_at(0.0).y)).s;
    let (pos, heading) = path.to_world(s, 0.0);
    Car {
        id,
        pos,
        heading,
        speed: v,
        route: Some((r, s)),
    }
}

fn scene(
    map: &Map,
    cars: Vec<Car>,
    pedestrians: Vec<Pedestrian>,
    obstacles: Vec<Obstacle>,
) -> Scene {
    Scene {
        step: 0,
        ego: ego(map),
        cars,
        pedestrians,
        obstacles,
    }
}

fn spec(pos: (f64, f64), vel: (f64, f64), fp: f64, fneg: f64) -> SensorSpec {
    SensorSpec {
        perfect: false,
        pos_sigma: pos,
        vel_sigma: vel,
        false_positive_rate: fp,
        false_negative_rate: fneg,
    }
}

fn sensor(s: SensorSpec, seed: u64) -> Sensor {
    let mut x = Sensor::new(s).unwrap();
    x.reset(seed);
    x
}

#[test]
fn buildings_come_from_the_sidewalks() {
    let m = map();
    let w = building(&m, Side::West, 18.75).unwrap();
    let e = building(&m, Side::East, 12.5).unwrap();
    let bbox = |o: &Obstacle| {
        let xs = o.polygon.iter().map(|p| p.x);
        let ys = o.polygon.iter().map(|p| p.y);
        (
            xs.clone().fold(f64::MAX, f64::min),
            xs.fold(f64::MIN, f64::max),
            ys.clone().fold(f64::MAX, f64::min),
            ys.fold(f64::MIN, f64::max),
        )
    };
    let close = |a: (f64, f64, f64, f64), b: (f64, f64, f64, f64)| {
        (a.0 - b.0).abs() < 1e-9
            && (a.1 - b.1).abs() < 1e-9
            && (a.2 - b.2).abs() < 1e-9
            && (a.3 - b.3).abs() < 1e-9
    };
    // Sidewalks of the net: outer edges at x = ±5 (side road) and y = -5 (main road, south).
    assert!(
        close(bbox(&w), (-23.75, -5.0, -5.0 - BUILDING_DEPTH, -5.0)),
        "{:?}",
        bbox(&w)
    );
    assert!(close(bbox(&e), (5.0, 17.5, -9.5, -5.0)), "{:?}", bbox(&e));
    // No road or sidewalk centre point is inside a building.
    for l in &m.lanes {
        if matches!(
            l.kind,
            LaneKind::Road | LaneKind::Sidewalk | LaneKind::Internal
        ) {
            for p in l.shape.points() {
                assert!(!point_in_polygon(*p, &w.polygon) && !point_in_polygon(*p, &e.polygon));
            }
        }
    }
    assert!(building(&m, Side::West, 0.0).is_err());
    assert!(building(&m, Side::West, f64::NAN).is_err());
    assert_eq!(
        Side::of_route(&m, m.route_by_id("WE").unwrap()).unwrap(),
        Side::West
    );
    assert_eq!(
        Side::of_route(&m, m.route_by_id("EW").unwrap()).unwrap(),
        Side::East
    );
}

#[test]
fn poly_xml_round_trips() {
    let m = map();
    let obs = vec![
        building(&m, Side::West, 25.0).unwrap(),
        building(&m, Side::East, 6.25).unwrap(),
    ];
    let xml = to_poly_xml(&obs);
    assert!(
        xml.contains("<poly id=\"building_west\" type=\"building\""),
        "{xml}"
    );
    let back = from_poly_xml(&xml).unwrap();
    assert_eq!(back.len(), 2);
    for (a, b) in obs.iter().zip(&back) {
        assert_eq!(a.id, b.id);
        assert_eq!(a.polygon.len(), b.polygon.len());
        for (p, q) in a.polygon.iter().zip(&b.polygon) {
            assert!((p - q).norm() < 1e-3);
        }
    }
    assert!(from_poly_xml("<additional><poly id=\"x\" shape=\"1,2 3\"/></additional>").is_err());
    assert!(from_poly_xml("not xml <").is_err());
}

#[test]
fn occluded_target_is_never_observed_and_visible_without_the_building() {
    let m = map();
    let west = building(&m, Side::West, 18.75).unwrap();
    let hidden = car_at_x(&m, 1, "WE", -25.0, 6.0);
    let occluded = scene(&m, vec![hidden], vec![], vec![west]);
    assert!(!sight_lines(&m, &occluded)[0].visible);
    // Even with every detection error on, the hidden car never shows up.
    let mut s = sensor(SensorSpec::DEFAULT, 11);
    for _ in 0..10_000 {
        let o = s.observe(&m, &occluded);
        assert!(o.ids().all(|id| id != 1), "occluded car observed");
        assert_eq!(o.real_count(), 0);
    }
    // The same car without the building: seen in every draw without misses, and ~90 % with.
    let open = scene(&m, vec![hidden], vec![], vec![]);
    assert!(sight_lines(&m, &open)[0].visible);
    let mut s = sensor(spec((0.5, 0.1), (0.5, 0.1), 0.1, 0.0), 12);
    for _ in 0..10_000 {
        assert!(s.observe(&m, &open).ids().any(|id| id == 1));
    }
    let mut s = sensor(SensorSpec::DEFAULT, 13);
    let seen = (0..10_000)
        .filter(|_| s.observe(&m, &open).ids().any(|id| id == 1))
        .count();
    assert!((8_900..=9_100).contains(&seen), "{seen}");
}

#[test]
fn sight_line_starts_at_the_front_bumper() {
    let m = map();
    let e = ego(&m);
    let f = ego_front(&m, &e);
    // The ego's front is on the stop line of its approach.
    let stop = m.ego().pose(m.ego().stop_line_s).0;
    assert!((f - stop).norm() < 1e-9, "{f:?} vs {stop:?}");
    // A segment through a building is blocked, one beside it is not.
    let west = building(&m, Side::West, 18.75).unwrap();
    assert!(!line_of_sight(
        f,
        v2(-20.0, -1.5),
        std::slice::from_ref(&west)
    ));
    assert!(line_of_sight(
        f,
        v2(-8.0, -1.5),
        std::slice::from_ref(&west)
    ));
}

/// Sample mean and standard deviation.
fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, v.sqrt())
}

#[test]
fn noise_is_centred_and_grows_linearly_with_distance() {
    let m = map();
    let line = ((0.5, 0.1), (0.5, 0.1));
    let mut s = sensor(spec(line.0, line.1, 0.0, 0.0), 21);
    let front = ego_front(&m, &ego(&m));
    const N: usize = 20_000;
    // Two distances on the eastbound lane: about 10 m and 25 m from the front bumper.
    for x in [-6.85, -22.9] {
        let truth_car = car_at_x(&m, 1, "WE", x, 10.0);
        let d = (truth_car.pos - front).norm();
        let (sp, sv) = (line.0.0 + line.0.1 * d, line.1.0 + line.1.1 * d);
        let sc = scene(&m, vec![truth_car], vec![], vec![]);
        let (mut ex, mut ey, mut ev) = (vec![], vec![], vec![]);
        for _ in 0..N {
            let o = s.observe(&m, &sc);
            let c = &o.scene.cars[0];
            assert_eq!(c.id, 1);
            assert!(
                c.route.is_none_or(|(r, _)| r == truth_car.route.unwrap().0),
                "an observed car is on no route but its own: {:?}",
                c.route
            );
            assert_eq!(c.heading, truth_car.heading, "heading is not noised");
            ex.push(c.pos.x - truth_car.pos.x);
            ey.push(c.pos.y - truth_car.pos.y);
            ev.push(c.speed - truth_car.speed);
        }
        for (errs, sigma, what) in [(&ex, sp, "x"), (&ey, sp, "y"), (&ev, sv, "speed")] {
            let (mean, sd) = mean_sd(errs);
            // Mean within 4 standard errors of 0; σ within 3 % (its standard error is ~0.5 %).
            assert!(
                mean.abs() < 4.0 * sigma / (N as f64).sqrt(),
                "{what} at d={d:.1}: mean {mean}"
            );
            assert!(
                (sd / sigma - 1.0).abs() < 0.03,
                "{what} at d={d:.1}: sd {sd} vs configured {sigma}"
            );
        }
    }
    // The evaluation scenarios' sensor: 0.5 m and 0.5 m/s at any distance.
    let mut s = sensor(spec((0.5, 0.0), (0.5, 0.0), 0.0, 0.0), 22);
    let far = car_at_x(&m, 1, "WE", -22.9, 10.0);
    let sc = scene(&m, vec![far], vec![], vec![]);
    let ex: Vec<f64> = (0..N)
        .map(|_| s.observe(&m, &sc).scene.cars[0].pos.x - far.pos.x)
        .collect();
    let (_, sd) = mean_sd(&ex);
    assert!((sd / 0.5 - 1.0).abs() < 0.03, "{sd}");
}

#[test]
fn false_negative_rate_matches() {
    let m = map();
    const N: usize = 20_000;
    for rate in [0.1, 0.3] {
        let mut s = sensor(spec((0.5, 0.0), (0.5, 0.0), 0.0, rate), 31);
        let sc = scene(
            &m,
            vec![
                car_at_x(&m, 1, "WE", -15.0, 5.0),
                car_at_x(&m, 2, "EW", 15.0, 5.0),
            ],
            vec![],
            vec![],
        );
        let mut misses = 0usize;
        for _ in 0..N {
            misses += 2 - s.observe(&m, &sc).real_count();
        }
        let p = misses as f64 / (2 * N) as f64;
        let se = (rate * (1.0 - rate) / (2 * N) as f64).sqrt();
        assert!((p - rate).abs() < 4.0 * se, "rate {rate}: measured {p}");
    }
}

#[test]
fn false_positives_only_when_nothing_is_visible() {
    let m = map();
    const N: usize = 10_000;
    let west = building(&m, Side::West, 18.75).unwrap();
    // A visible car: never a phantom, even with a false-positive rate of 1 and many misses.
    let visible = scene(&m, vec![car_at_x(&m, 1, "WE", -10.0, 5.0)], vec![], vec![]);
    let mut s = sensor(spec((0.5, 0.1), (0.5, 0.1), 1.0, 0.5), 41);
    for _ in 0..N {
        assert_eq!(s.observe(&m, &visible).phantom_count(), 0);
    }
    // Only an occluded car, or nobody at all: phantoms at the configured rate, per kind.
    let hidden = scene(
        &m,
        vec![car_at_x(&m, 1, "WE", -25.0, 5.0)],
        vec![],
        vec![west],
    );
    let empty = scene(&m, vec![], vec![], vec![]);
    for sc in [&hidden, &empty] {
        let mut s = sensor(SensorSpec::DEFAULT, 42);
        let (mut cars, mut peds) = (0usize, 0usize);
        let mut ids = std::collections::HashSet::new();
        for _ in 0..N {
            let o = s.observe(&m, sc);
            assert_eq!(o.real_count(), 0);
            for c in &o.scene.cars {
                assert!(is_phantom(c.id) && c.id >= PHANTOM_ID_BASE);
                assert!(ids.insert(c.id), "phantom id {} reused", c.id);
                assert!(m.in_window(c.pos));
                assert!((0.0..=2.0).contains(&c.speed));
                let mut hyp = Vec::new();
                m.match_car_routes(c.pos, c.heading, &mut hyp);
                assert!(!hyp.is_empty(), "phantom car off every route");
                cars += 1;
            }
            for p in &o.scene.pedestrians {
                assert!(is_phantom(p.id));
                assert!(ids.insert(p.id), "phantom id {} reused", p.id);
                assert!(p.on.is_some(), "phantom pedestrian on a crossing");
                peds += 1;
            }
        }
        let se = (0.09 / N as f64).sqrt();
        for k in [cars, peds] {
            let p = k as f64 / N as f64;
            assert!((p - 0.1).abs() < 4.0 * se, "phantom rate {p}");
        }
    }
}

#[test]
fn same_seed_gives_the_same_observation_stream() {
    let m = Arc::new(map());
    let params = Params::default();
    let sc = Scenario::get("e").unwrap();
    let stream = |seed: u64| -> Vec<Observation> {
        let mut world = MirrorWorld::new(m.clone(), params, sc.clone());
        let mut s = Sensor::new(sc.sensor).unwrap();
        let mut u = PreviousObservation::default();
        let mut p = RuleBased;
        let mut out = Vec::new();
        let ctl = Controller {
            sensor: &mut s,
            updater: &mut u,
            policy: &mut p,
        };
        run_episode(&mut world, ctl, &params, seed, |v| {
            out.push(v.observation.clone())
        })
        .unwrap();
        out
    };
    let (a, b) = (stream(5), stream(5));
    assert!(a.len() > 10);
    assert_eq!(a, b);
    assert_ne!(a, stream(6));
}

#[test]
fn observed_pedestrians_are_matched_to_their_crossing() {
    let m = map();
    let k = m.crossing_by_id("C_c1").unwrap();
    let c = &m.crossings[k];
    let s0 = c.path.length() / 2.0;
    let (pos, heading) = c.path.to_world(s0, 0.0);
    let ped = Pedestrian {
        id: 7,
        pos,
        heading,
        speed: 1.0,
        on: Some(OnCrossing {
            crossing: k,
            s: s0,
            t: 0.0,
            dir: 1.0,
        }),
    };
    let sc = scene(&m, vec![], vec![ped], vec![]);
    let mut s = sensor(spec((0.3, 0.0), (0.3, 0.0), 0.0, 0.0), 51);
    for _ in 0..1000 {
        let o = s.observe(&m, &sc);
        let p = &o.scene.pedestrians[0];
        let on = p.on.expect("still on its crossing");
        assert_eq!(on.crossing, k);
        assert_eq!(on.dir, 1.0);
        assert!((on.s - s0).abs() < 2.0);
    }
}

#[test]
fn perfect_sensor_returns_the_truth_with_the_signalled_routes() {
    let m = map();
    let west = building(&m, Side::West, 18.75).unwrap();
    let sc = scene(
        &m,
        vec![car_at_x(&m, 1, "WE", -25.0, 5.0)],
        vec![],
        vec![west],
    );
    let mut s = sensor(SensorSpec::PERFECT, 1);
    let seen = s.observe(&m, &sc).scene;
    let (r, at) = seen.cars[0]
        .route
        .expect("a straight car's route from its (absent) signal");
    let (tr, ts) = sc.cars[0].route.unwrap();
    assert!(r == tr && (at - ts).abs() < 1e-9);
    let mut same = seen.clone();
    same.cars[0].route = sc.cars[0].route;
    assert_eq!(same, sc);
}

#[test]
fn bad_sensor_settings_are_rejected() {
    assert!(Sensor::new(spec((-0.1, 0.0), (0.5, 0.0), 0.1, 0.1)).is_err());
    assert!(Sensor::new(spec((0.5, f64::NAN), (0.5, 0.0), 0.1, 0.1)).is_err());
    assert!(Sensor::new(spec((0.5, 0.0), (0.5, 0.0), 1.5, 0.1)).is_err());
    assert!(Sensor::new(spec((0.5, 0.0), (0.5, 0.0), 0.1, -0.1)).is_err());
    let e = UpdaterKind::parse("tracker").unwrap_err().to_string();
    assert!(e.contains("previous"), "{e}");
}

#[test]
fn scenario_b_starts_with_the_car_occluded_by_a_building_on_its_side() {
    let m = Arc::new(map());
    let params = Params::default();
    let mut w = MirrorWorld::new(m.clone(), params, Scenario::get("b").unwrap());
    let (mut west, mut east) = (0, 0);
    for seed in 0..2000 {
        w.reset(seed).unwrap();
        let sc = w.scene();
        assert_eq!(sc.cars.len(), 1);
        assert_eq!(sc.obstacles.len(), 1);
        let route = &m.routes[sc.cars[0].route.unwrap().0].id;
        let side = if sc.obstacles[0].id.contains("west") {
            west += 1;
            Side::West
        } else {
            east += 1;
            Side::East
        };
        assert_eq!(
            side,
            Side::of_route(&m, sc.cars[0].route.unwrap().0).unwrap(),
            "route {route}"
        );
        assert!(
            !sight_lines(&m, sc)[0].visible,
            "seed {seed}: initial car visible"
        );
    }
    assert!(west > 800 && east > 800, "{west} {east}");
}

#[test]
fn scenario_e_draws_no_west_or_east_building_uniformly() {
    let m = Arc::new(map());
    let sc = Scenario::get("e").unwrap();
    let mut w = MirrorWorld::new(m.clone(), Params::default(), sc.clone());
    let mut counts = [0usize; 3];
    for seed in 0..3000 {
        w.reset(seed).unwrap();
        let obs = &w.scene().obstacles;
        assert!(obs.len() <= 1);
        match obs.first() {
            None => counts[0] += 1,
            Some(o) if o.id.contains("west") => counts[1] += 1,
            Some(_) => counts[2] += 1,
        }
        if let Some(o) = obs.first() {
            let xs: Vec<f64> = o.polygon.iter().map(|p| p.x).collect();
            let width = xs.iter().cloned().fold(f64::MIN, f64::max)
                - xs.iter().cloned().fold(f64::MAX, f64::min);
            assert!(
                sc.obstacle_widths.iter().any(|w| (w - width).abs() < 1e-9),
                "{width}"
            );
        }
    }
    for c in counts {
        assert!((900..=1100).contains(&c), "{counts:?}");
    }
    for name in ["a", "c", "d"] {
        let mut w = MirrorWorld::new(m.clone(), Params::default(), Scenario::get(name).unwrap());
        w.reset(3).unwrap();
        assert!(w.scene().obstacles.is_empty(), "scenario {name}");
    }
}

/// With a perfect sensor the controller pipeline (sensor → previous-observation belief →
/// policy) drives exactly as a policy on the ground truth without routes.
#[test]
fn perfect_sensor_pipeline_equals_acting_on_the_truth() {
    let m = Arc::new(map());
    let params = Params::default();
    for name in ["c", "d"] {
        let sc = Scenario::get(name).unwrap();
        assert!(sc.sensor.perfect);
        for seed in 0..30u64 {
            let mut w = MirrorWorld::new(m.clone(), params, sc.clone());
            let mut s = Sensor::new(sc.sensor).unwrap();
            let mut u = safeturn::belief::UpdaterSpec::from(UpdaterKind::Previous)
                .build(&sc.sensor)
                .unwrap();
            let mut p = PolicyKind::RuleBased.build(&Default::default()).unwrap();
            let mut actions = Vec::new();
            let ctl = Controller {
                sensor: &mut s,
                updater: u.as_mut(),
                policy: p.as_mut(),
            };
            let r1 = run_episode(&mut w, ctl, &params, seed, |v| actions.push(v.action)).unwrap();

            let mut w = MirrorWorld::new(m.clone(), params, sc.clone());
            w.reset(seed).unwrap();
            let mut pol = RuleBased;
            let mut direct = Vec::new();
            while !w.outcome().is_terminal() {
                let b = safeturn::belief::Belief::new(w.scene().clone());
                let a = pol.act(&m, &params, &b);
                direct.push(a);
                w.step(params.ego_actions[a]).unwrap();
            }
            assert_eq!(actions, direct, "scenario {name} seed {seed}");
            assert_eq!(r1, (w.outcome(), w.scene().step));
        }
    }
}

#[test]
fn previous_observation_belief_is_the_latest_observation() {
    let m = map();
    let mut u = PreviousObservation::default();
    u.reset(0);
    assert!(u.belief().most_likely().cars.is_empty());
    let o1 = Observation {
        scene: scene(&m, vec![car_at_x(&m, 1, "WE", -10.0, 3.0)], vec![], vec![]).without_routes(),
    };
    let o2 = Observation {
        scene: scene(&m, vec![], vec![], vec![]),
    };
    u.update(&m, &o1);
    assert_eq!(u.belief().most_likely(), &o1.scene);
    u.update(&m, &o2);
    assert_eq!(u.belief().most_likely(), &o2.scene);
    assert_eq!(u.name(), "previous");
    let _: Vec2 = u.belief().most_likely().ego.pos;
}

#[test]
fn render_draws_a_blocked_sight_line_as_well_formed_svg() {
    let m = Arc::new(map());
    let params = Params::default();
    let sc = Scenario::get("b").unwrap();
    let seed = safeturn::seed::episode_seed(29, "b", 0);
    let frame = safeturn::render::capture(
        &m,
        &params,
        &sc,
        PolicyKind::RuleBased,
        &Default::default(),
        UpdaterKind::Previous,
        seed,
        0,
    )
    .unwrap();
    assert_eq!(frame.truth.step, 0);
    assert!(
        frame.sight_lines.iter().all(|l| !l.visible),
        "b starts occluded"
    );
    let svg = safeturn::render::svg(&m, &frame, "test");
    assert!(
        svg.contains("stroke=\"#d62728\""),
        "blocked sight line drawn"
    );
    assert!(svg.contains("url(#hatch)"), "building drawn");
    let mut reader = quick_xml::Reader::from_str(&svg);
    let mut elements = 0;
    loop {
        match reader.read_event() {
            Ok(quick_xml::events::Event::Eof) => break,
            Ok(quick_xml::events::Event::Start(_) | quick_xml::events::Event::Empty(_)) => {
                elements += 1
            }
            Ok(_) => {}
            Err(e) => panic!("malformed SVG: {e}"),
        }
    }
    assert!(elements > 50, "{elements}");
    // A step past the episode's end draws its last step.
    let last = safeturn::render::capture(
        &m,
        &params,
        &sc,
        PolicyKind::RuleBased,
        &Default::default(),
        UpdaterKind::Previous,
        seed,
        100_000,
    )
    .unwrap();
    assert!(last.truth.step > 0 && last.truth.step < params.max_steps);
}

#[test]
fn evaluation_records_the_updater() {
    let m = Arc::new(map());
    let pb = indicatif::ProgressBar::hidden();
    let (results, rec) = safeturn::eval::evaluate(
        &m,
        &Params::default(),
        &Scenario::get("a").unwrap(),
        PolicyKind::RuleBased,
        &Default::default(),
        UpdaterKind::Previous,
        50,
        1,
        &pb,
    )
    .unwrap();
    assert_eq!(results.len(), 50);
    assert_eq!(rec.updater, "previous");
    let json = serde_json::to_string(&rec).unwrap();
    assert!(json.contains("\"updater\":\"previous\""), "{json}");
}

/// Turning cars show their blinker (as SUMO's do): the sensor reports the one route that the
/// observed pose and the signal leave, so a car on a shared approach is told apart.
#[test]
fn turn_signals_tell_the_route_on_a_shared_approach() {
    use safeturn::map::TurnSignal;
    let m = map();
    let sig = |id: &str| m.turn_signal(m.route_by_id(id).unwrap());
    assert_eq!(sig("EW"), TurnSignal::None);
    assert_eq!(sig("WE"), TurnSignal::None);
    assert_eq!(sig("ES"), TurnSignal::Left);
    assert_eq!(sig("WS"), TurnSignal::Right);
    let mut perfect = Sensor::new(safeturn::scenario::SensorSpec::PERFECT).unwrap();
    for id in ["EW", "ES", "WE", "WS"] {
        let r = m.route_by_id(id).unwrap();
        // On the approach lane, shared by the two routes of the arm.
        let s = m.routes[r].stop_line_s - 10.0;
        let (pos, heading) = m.routes[r].pose(s);
        let truth = Car {
            id: 1,
            pos,
            heading,
            speed: 5.0,
            route: Some((r, s)),
        };
        let mut hyps = Vec::new();
        m.match_car_routes(pos, heading, &mut hyps);
        assert_eq!(hyps.len(), 2, "{id}: the approach is shared by two routes");
        let o = perfect.observe(&m, &scene(&m, vec![truth], vec![], vec![]));
        let (seen, s_seen) = o.scene.cars[0].route.expect("route told by the signal");
        assert_eq!(seen, r, "{id}");
        assert!((s_seen - s).abs() < 1e-6);
    }
}
