//! The map against the committed SUMO network: lanes, crossings, routes, priorities, Frenet.

use rand::{RngExt, SeedableRng};
use safeturn::geometry::v2;
use safeturn::map::{LaneKind, Map};

fn map() -> Map {
    Map::load_default().expect("committed net loads")
}

#[test]
fn lanes_have_netconvert_lengths_and_widths() {
    let m = map();
    for id in ["S2C_1", "C2S_1", "W2C_1", "C2W_1", "E2C_1", "C2E_1"] {
        let l = m.lane(id).unwrap();
        assert_eq!(l.kind, LaneKind::Road, "{id}");
        assert!((l.length - 43.0).abs() < 1e-9, "{id} length {}", l.length);
        assert!((l.width - 3.0).abs() < 1e-9, "{id} width");
    }
    assert_eq!(m.lane("S2C_0").unwrap().kind, LaneKind::Sidewalk);
    // Internal lanes: the shape's arc length matches netconvert's length attribute.
    for id in [":C_0_0", ":C_1_0", ":C_2_0", ":C_3_0", ":C_4_0", ":C_5_0"] {
        let l = m.lane(id).unwrap();
        assert_eq!(l.kind, LaneKind::Internal);
        assert!(
            (l.shape.length() - l.length).abs() < 0.02,
            "{id}: {} vs {}",
            l.shape.length(),
            l.length
        );
    }
    assert!((m.lane(":C_3_0").unwrap().length - 13.71).abs() < 1e-9);
}

#[test]
fn three_crossings_one_per_arm() {
    let m = map();
    assert_eq!(m.crossings.len(), 3);
    let centre = |id: &str| {
        let c = &m.crossings[m.crossing_by_id(id).unwrap()];
        let mid = c.path.point_at(c.path.length() / 2.0);
        (mid, c.width, c.road_end - c.road_start)
    };
    let (east, w, road) = centre("C_c0");
    assert!(
        (east - v2(5.5, 0.0)).norm() < 1e-9 && (w - 3.0).abs() < 1e-9 && (road - 6.0).abs() < 1e-9
    );
    let (south, _, _) = centre("C_c1");
    assert!((south - v2(0.0, -5.5)).norm() < 1e-9);
    let (west, _, _) = centre("C_c2");
    assert!((west - v2(-5.5, 0.0)).norm() < 1e-9);
    // Paths are extended over the 2 m sidewalks at both ends.
    for c in &m.crossings {
        assert!(
            (c.road_start - 2.0).abs() < 1e-9 && (c.path.length() - 10.0).abs() < 1e-9,
            "{}",
            c.id
        );
    }
}

#[test]
fn routes_are_continuous_chains_of_lanes() {
    let m = map();
    let ids: Vec<&str> = m.routes.iter().map(|r| r.id.as_str()).collect();
    assert_eq!(ids, ["ego", "EW", "ES", "WE", "WS"]);
    let ego = m.ego();
    let lanes: Vec<&str> = ego.lanes.iter().map(|&l| m.lanes[l].id.as_str()).collect();
    assert_eq!(lanes, ["S2C_1", ":C_3_0", "C2W_1"]);
    for r in &m.routes {
        for w in r.lanes.windows(2) {
            let end = *m.lanes[w[0]].shape.points().last().unwrap();
            let start = m.lanes[w[1]].shape.points()[0];
            assert!(
                (end - start).norm() < 1e-9,
                "route {} breaks between lanes",
                r.id
            );
        }
        let total: f64 = r.lanes.iter().map(|&l| m.lanes[l].shape.length()).sum();
        assert!((r.path.length() - total).abs() < 1e-9, "route {}", r.id);
        for (i, &l) in r.lanes.iter().enumerate() {
            assert_eq!(r.lane_at(r.lane_start[i] + 0.01), l);
        }
    }
}

#[test]
fn ego_start_stop_line_and_goal_come_from_the_net() {
    let m = map();
    let ego = m.ego();
    let (stop, _) = ego.pose(ego.stop_line_s);
    assert!(
        (stop - v2(1.5, -7.0)).norm() < 1e-9,
        "stop line at the end of S2C_1: {stop:?}"
    );
    let (goal, h) = ego.pose(ego.window_exit_s);
    assert!(
        (goal - v2(-30.0, 1.5)).norm() < 1e-9,
        "goal 30 m west of the centre: {goal:?}"
    );
    assert!(
        (h.abs() - std::f64::consts::PI).abs() < 1e-9,
        "westbound at the goal"
    );
}

#[test]
fn priorities_and_conflicts_follow_the_junction_request_matrix() {
    let m = map();
    let r = |id: &str| &m.routes[m.route_by_id(id).unwrap()];
    // Main-road straight and right-turn traffic has priority; the left turns yield.
    assert!(r("EW").right_of_way && r("WE").right_of_way && r("WS").right_of_way);
    assert!(!r("ES").right_of_way && !r("ego").right_of_way);
    let yields_to = |a: &str| {
        let mut v: Vec<&str> = r(a)
            .foes
            .iter()
            .filter(|c| c.yields)
            .map(|c| m.routes[c.foe].id.as_str())
            .collect();
        v.sort();
        v
    };
    assert_eq!(yields_to("ego"), ["ES", "EW", "WE"]);
    assert_eq!(yields_to("ES"), ["WE", "WS"]);
    assert!(yields_to("EW").is_empty());
    // The ego crosses the south crossing right after its stop line and the west one at the end.
    let ego = m.ego();
    let crossed: Vec<&str> = ego
        .crossings
        .iter()
        .map(|c| m.crossings[c.crossing].id.as_str())
        .collect();
    assert_eq!(crossed, ["C_c1", "C_c2"]);
    assert!((ego.crossings[0].s - ego.crossings[0].half_extent - ego.stop_line_s).abs() < 0.05);
}

#[test]
fn frenet_round_trip_on_every_route() {
    let m = map();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for r in &m.routes {
        for _ in 0..2000 {
            let s = rng.random_range(0.0..r.path.length());
            let t = rng.random_range(-1.4..1.4);
            let (p, _) = r.path.to_world(s, t);
            let f = r.path.project(p);
            let (q, _) = r.path.to_world(f.s, f.t);
            assert!(
                (p - q).norm() < 1e-9,
                "route {} s {s} t {t}: {p:?} vs {q:?}",
                r.id
            );
            // Away from the turn's corners the coordinates themselves come back.
            let straight = !(r.stop_line_s - 3.0..r.junction_exit_s + 3.0).contains(&s);
            if straight && t.abs() < 0.5 {
                assert!(
                    (f.s - s).abs() < 1e-9 && (f.t - t).abs() < 1e-9,
                    "route {} s {s}",
                    r.id
                );
            }
        }
    }
}

#[test]
fn route_matching_is_conservative_about_the_unknown_route() {
    let m = map();
    let mut out = Vec::new();
    // A westbound car east of the junction could go straight or turn left.
    m.match_car_routes(v2(20.0, 1.5), std::f64::consts::PI, &mut out);
    let mut ids: Vec<&str> = out.iter().map(|x| m.routes[x.route].id.as_str()).collect();
    ids.sort();
    assert_eq!(ids, ["ES", "EW"]);
    // Heading the wrong way matches nothing.
    m.match_car_routes(v2(20.0, 1.5), 0.0, &mut out);
    assert!(out.is_empty());
}

#[test]
fn at_a_corner_a_pedestrian_belongs_to_the_crossing_it_walks_along() {
    // Where the south crossing (C_c1, west-east) ends, the east one (C_c0, south-north)
    // begins: a position in between is nearer one centre line or the other by noise alone.
    // The heading decides: a pedestrian walking west there is on C_c1, one walking north on
    // C_c0, whichever centre line is nearer.
    let m = map();
    let id = |k: usize| m.crossings[k].id.as_str();
    let c1 = m.crossings.iter().position(|c| c.id == "C_c1").unwrap();
    let c0 = m.crossings.iter().position(|c| c.id == "C_c0").unwrap();
    let end_c1 = m.crossings[c1]
        .path
        .to_world(m.crossings[c1].path.length(), 0.0)
        .0;
    let start_c0 = m.crossings[c0].path.to_world(0.0, 0.0).0;
    let between = (end_c1 + start_c0) / 2.0;
    for nudge in [v2(0.1, 0.0), v2(0.0, 0.1), v2(-0.1, 0.0), v2(0.0, -0.1)] {
        let pos = between + nudge;
        let west = m.match_crossing(pos, std::f64::consts::PI).unwrap();
        assert_eq!(id(west.crossing), "C_c1", "walking west at {pos:?}");
        assert_eq!(west.dir, -1.0);
        let north = m.match_crossing(pos, std::f64::consts::FRAC_PI_2).unwrap();
        assert_eq!(id(north.crossing), "C_c0", "walking north at {pos:?}");
        assert_eq!(north.dir, 1.0);
    }
    // Diagonal, neither is walked along: the nearer centre line.
    let diag = m
        .match_crossing(end_c1 + v2(0.0, -0.2), std::f64::consts::FRAC_PI_4)
        .unwrap();
    assert_eq!(id(diag.crossing), "C_c1");
}

#[test]
fn a_pedestrian_walking_off_a_crossing_sideways_is_leaving_it() {
    // SUMO's pedestrian who has crossed C_c1 westwards walks south over the corner's walking
    // area to its sidewalk, across the extension of C_c1's centre line: heading alone (south,
    // perpendicular to the crossing) does not say which way along it walks; moving away from
    // the centre line off the road does. Episode 4563 of SUMO e at seed 20261225.
    let m = map();
    let c1 = m.crossings.iter().position(|c| c.id == "C_c1").unwrap();
    let c = &m.crossings[c1];
    let south = -std::f64::consts::FRAC_PI_2;
    let (pos, _) = c.path.to_world(c.road_start - 0.02, -1.82);
    let leaving = m.match_crossing_within(pos, south, 1.0).unwrap();
    assert_eq!(leaving.crossing, c1);
    assert_eq!(leaving.dir, -1.0, "walking away from C_c1's west kerb");
    // Walking north, towards the centre line, it may be about to cross: towards the road.
    let coming = m.match_crossing_within(pos, -south, 1.0).unwrap();
    assert_eq!(coming.dir, 1.0);
    // At the far kerb the same motion away points the other way along the path.
    let (far, _) = c.path.to_world(c.road_end + 0.5, -1.82);
    assert_eq!(m.match_crossing_within(far, south, 1.0).unwrap().dir, 1.0);
    // Within the noise of the centre line the sign of the offset is not known: no call.
    let (near, _) = c.path.to_world(c.road_start - 0.5, -0.6);
    assert_eq!(m.match_crossing_within(near, south, 1.0).unwrap().dir, 1.0);
    // Observed on the road within the noise of its kerb, the same motion may be the walk
    // over the walking area: leaving (SUMO e at seed 20261240, episodes 924 and 8927, where
    // the sign of a heading perpendicular to the crossing, cos 90° = 6e-17, turned it round).
    let (kerb, _) = c.path.to_world(c.road_start + 0.22, -2.04);
    let seen = m.match_crossing_within(kerb, south, 1.0).unwrap();
    assert_eq!((seen.crossing, seen.dir), (c1, -1.0));
    // Farther on the road than the noise reaches, a sideways step does not make it leave,
    // and its heading leaves the direction open.
    let (on_road, _) = c.path.to_world(c.road_start + 1.5, -1.82);
    let stepping = m.match_crossing_within(on_road, south, 1.0).unwrap();
    assert_eq!(stepping.dir, 1.0);
    assert!(stepping.sideways);
    assert!(!leaving.sideways && !coming.sideways && !seen.sideways);
    // Coming sideways to the far kerb (along its sidewalk), it is about to cross against the
    // path, not leaving: the sign of cos 90° would have it walk off.
    let coming_far = m.match_crossing_within(far, -south, 1.0).unwrap();
    assert_eq!((coming_far.crossing, coming_far.dir), (c1, -1.0));
}

#[test]
fn a_pedestrian_on_a_crossings_road_part_belongs_to_it_whatever_its_heading() {
    // SUMO e, seed 20261272, episode 8482: walkers at C_c1's east end stepping south (to the
    // crossing's edge, in front of the ego at its line) were matched to C_c0, whose axis their
    // heading follows, at its end and walking off, and the shield let the ego start into them.
    let m = map();
    let c1 = m.crossings.iter().position(|c| c.id == "C_c1").unwrap();
    let south = -std::f64::consts::FRAC_PI_2;
    for (pos, slack) in [
        (v2(2.66, -6.57), 0.0),
        (v2(2.66, -6.57), 1.2),
        (v2(3.05, -7.13), 1.2),
    ] {
        let seen = m.match_crossing_within(pos, south, slack).unwrap();
        assert_eq!(seen.crossing, c1, "{pos:?} within {slack}");
    }
    // At the corner, beyond both road parts, the heading still tells the crossings apart.
    let c0 = m.crossings.iter().position(|c| c.id == "C_c0").unwrap();
    let corner = v2(4.3, -4.6);
    assert_eq!(
        m.match_crossing_within(corner, south, 0.3)
            .unwrap()
            .crossing,
        c0
    );
    assert_eq!(
        m.match_crossing_within(corner, 0.0, 0.3).unwrap().crossing,
        c1
    );
}

#[test]
fn a_car_ahead_on_the_egos_exit_lane_stays_until_the_ego_cannot_reach_it() {
    // SUMO a, seed 20261250, episode 435: an EW car no longer read 2 m ahead of the ego at
    // its goal. On the ego's exit lane a car leaves the worlds once its rear is past the
    // ego's front at the goal plus one step; elsewhere once its rear is past the window.
    let m = map();
    let params = safeturn::params::Params::default();
    let half = m.vtypes.car.length / 2.0;
    let step = params.ego_step();
    let ego = m.ego();
    for &r in &m.car_routes {
        let route = &m.routes[r];
        let exit = m.car_exit_s(r, step);
        if m.shares_ego_exit(r) {
            let goal = route.path.project(ego.path.point_at(ego.window_exit_s)).s;
            let reach = goal + m.vtypes.ego.length / 2.0 + step;
            assert!((exit - half - reach).abs() < 1e-9, "{}: {exit}", route.id);
            assert!(exit > route.window_exit_s + half);
        } else {
            assert_eq!(exit, route.window_exit_s + half, "{}", route.id);
        }
    }
    let ew = m.route_by_id("EW").unwrap();
    assert!(m.shares_ego_exit(ew));
    assert!(!m.shares_ego_exit(m.route_by_id("WE").unwrap()));
    // The checker's model keeps it as long.
    let g = safeturn::checker::Grid::new(&m, &safeturn::checker::CheckerParams::default(), &params);
    let slot = m.car_routes.iter().position(|&r| r == ew).unwrap();
    assert!((g.car_s[slot].hi - m.car_exit_s(ew, step)).abs() < 1e-9);
}
