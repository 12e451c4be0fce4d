//! The mirror simulator and the batch evaluator end to end.

use std::sync::Arc;

use safeturn::belief::{PreviousObservation, UpdaterKind};
use safeturn::eval::{self, Controller, run_episode};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::{PolicyKind, RuleBased};
use safeturn::scenario::Scenario;
use safeturn::scene::Outcome;
use safeturn::sensor::Sensor;
use safeturn::world::{MirrorWorld, World};

/// Runs one episode with the scenario's sensor and the rule-based ego; one row per step.
fn episode(w: &mut MirrorWorld, params: &Params, seed: u64) -> (Vec<String>, Outcome) {
    let mut sensor = Sensor::new(w.scenario().sensor).unwrap();
    let mut updater = PreviousObservation::default();
    let ctl = Controller {
        sensor: &mut sensor,
        updater: &mut updater,
        policy: &mut RuleBased,
    };
    let mut rows = Vec::new();
    let (outcome, _) = run_episode(w, ctl, params, seed, |v| {
        rows.push(format!("{} {:?} {:?}", v.action, v.truth, v.observation));
    })
    .unwrap();
    (rows, outcome)
}

fn trajectory(seed: u64, scenario: &str) -> (Vec<String>, Outcome) {
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    let mut w = MirrorWorld::new(map, params, Scenario::get(scenario).unwrap());
    episode(&mut w, &params, seed)
}

#[test]
fn same_seed_same_trajectory() {
    let (a, oa) = trajectory(42, "e");
    let (b, ob) = trajectory(42, "e");
    assert!(a.len() > 10);
    assert_eq!(oa, ob);
    assert_eq!(a, b, "identical scenes and actions step by step");
    let (c, _) = trajectory(43, "e");
    assert_ne!(a, c, "another seed gives another episode");
}

#[test]
fn reset_reproduces_an_episode_after_another_one() {
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    let mut w = MirrorWorld::new(map, params, Scenario::get("c").unwrap());
    let run = |w: &mut MirrorWorld, seed| episode(w, &params, seed).0;
    let first = run(&mut w, 7);
    let _ = run(&mut w, 8);
    assert_eq!(first, run(&mut w, 7));
}

#[test]
fn episodes_start_as_the_scenarios_say() {
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    for name in ["a", "b", "c", "d", "e"] {
        let sc = Scenario::get(name).unwrap();
        let mut w = MirrorWorld::new(map.clone(), params, sc.clone());
        for seed in 0..200 {
            w.reset(seed).unwrap();
            let s = w.scene();
            assert_eq!(
                w.outcome(),
                Outcome::Running,
                "{name} seed {seed} starts running"
            );
            assert_eq!(s.ego.speed, 0.0);
            let front = s.ego.s + map.vtypes.ego.length / 2.0;
            assert!(
                (front - map.ego().stop_line_s).abs() < 1e-9,
                "front bumper on the stop line"
            );
            assert!(s.cars.len() <= sc.max_cars && s.pedestrians.len() <= sc.max_pedestrians);
            if name == "d" {
                assert_eq!(s.cars.len(), 1);
                assert_eq!(map.routes[s.cars[0].route.unwrap().0].id, "ES");
            }
            if name == "a" || name == "b" {
                let id = &map.routes[s.cars[0].route.unwrap().0].id;
                assert!(id == "EW" || id == "WE", "{id}");
            }
            if name == "c" {
                assert_eq!((s.cars.len(), s.pedestrians.len()), (1, 1));
            }
        }
    }
}

#[test]
fn flows_appear_at_the_rate_of_scenario_e() {
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    let sc = Scenario::get("e").unwrap();
    let mut w = MirrorWorld::new(map.clone(), params, sc.clone());
    let (mut car_chances, mut cars_new, mut ped_chances, mut peds_new) = (0, 0, 0, 0);
    for seed in 0..40 {
        w.reset(seed).unwrap();
        let mut known: std::collections::HashSet<u32> = w
            .scene()
            .cars
            .iter()
            .map(|c| c.id)
            .chain(w.scene().pedestrians.iter().map(|p| p.id))
            .collect();
        while !w.outcome().is_terminal() {
            let (nc, np) = (w.scene().cars.len(), w.scene().pedestrians.len());
            w.step(-4.0).unwrap(); // the ego stays at the stop line: the episode times out
            let s = w.scene();
            // Chances exist where the capacity is not reached after this step's departures.
            car_chances += usize::from(nc < sc.max_cars);
            ped_chances += usize::from(np < sc.max_pedestrians);
            for c in &s.cars {
                if known.insert(c.id) {
                    cars_new += 1;
                    let (r, at) = c.route.unwrap();
                    assert_eq!(
                        at, map.routes[r].window_entry_s,
                        "cars appear where their route enters the window"
                    );
                }
            }
            for p in &s.pedestrians {
                if known.insert(p.id) {
                    peds_new += 1;
                    let on = p.on.unwrap();
                    let len = map.crossings[on.crossing].path.length();
                    assert!(
                        on.s == 0.0 || on.s == len,
                        "pedestrians appear at an end of a crossing"
                    );
                }
            }
            assert!(s.cars.len() <= sc.max_cars && s.pedestrians.len() <= sc.max_pedestrians);
        }
        assert_eq!(w.outcome(), Outcome::Timeout);
    }
    // About 0.1 per step whenever there is capacity (cars also need room at the entry).
    let car_rate = cars_new as f64 / car_chances as f64;
    let ped_rate = peds_new as f64 / ped_chances as f64;
    assert!(
        car_rate > 0.07 && car_rate < 0.115,
        "car appearance rate {car_rate} over {car_chances}"
    );
    assert!(
        ped_rate > 0.08 && ped_rate < 0.115,
        "pedestrian appearance rate {ped_rate} over {ped_chances}"
    );
}

#[test]
fn rule_based_is_collision_free_with_perfect_observation_in_c_and_d() {
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    let pb = indicatif::ProgressBar::hidden();
    for name in ["c", "d"] {
        let sc = Scenario::get(name).unwrap();
        let (_, rec) = eval::evaluate(
            &map,
            &params,
            &sc,
            PolicyKind::RuleBased,
            &Default::default(),
            UpdaterKind::Previous,
            500,
            3,
            &pb,
        )
        .unwrap();
        assert_eq!(rec.collision_rate, 0.0, "{name}");
        assert!(rec.goal_rate > 0.95, "{name}: {}", rec.goal_rate);
        assert!(
            rec.steps_mean > 60.0 && rec.steps_mean < 250.0,
            "{name}: {}",
            rec.steps_mean
        );
    }
}

#[test]
fn one_and_two_threads_give_identical_json() {
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    let pb = indicatif::ProgressBar::hidden();
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut recs = Vec::new();
        let mut episodes = Vec::new();
        for sc in Scenario::parse_list("all").unwrap() {
            let (eps, mut rec) = pool
                .install(|| {
                    eval::evaluate(
                        &map,
                        &params,
                        &sc,
                        PolicyKind::RuleBased,
                        &Default::default(),
                        UpdaterKind::Previous,
                        300,
                        11,
                        &pb,
                    )
                })
                .unwrap();
            rec.wall_s = 0.0; // the only field that may differ
            recs.push(rec);
            episodes.push(eps);
        }
        (serde_json::to_string_pretty(&recs).unwrap(), episodes)
    };
    let (one, e1) = run(1);
    let (two, e2) = run(2);
    assert_eq!(e1, e2, "per-episode outcomes");
    assert_eq!(one, two);
    let v: serde_json::Value = serde_json::from_str(&one).unwrap();
    let rec = &v[0];
    for field in [
        "scenario",
        "policy",
        "world",
        "episodes",
        "seed",
        "steps_mean",
        "steps_se",
        "collision_rate",
        "collision_se",
        "collision_upper95",
        "timeout_rate",
        "wall_s",
    ] {
        assert!(rec.get(field).is_some(), "JSON field {field}");
    }
}

fn scene_with(map: &Map, ego_s: f64, cars: &[(&str, f64, f64)]) -> safeturn::scene::Scene {
    use safeturn::scene::{Car, EgoState, Scene};
    let (pos, heading) = map.ego().pose(ego_s);
    Scene {
        step: 0,
        ego: EgoState {
            s: ego_s,
            speed: 0.0,
            pos,
            heading,
        },
        cars: cars
            .iter()
            .enumerate()
            .map(|(i, &(route, s, v))| {
                let r = map.route_by_id(route).unwrap();
                let (pos, heading) = map.routes[r].pose(s);
                Car {
                    id: i as u32 + 1,
                    pos,
                    heading,
                    speed: v,
                    route: Some((r, s)),
                }
            })
            .collect(),
        pedestrians: vec![],
        obstacles: vec![],
    }
}

/// In the mirror as in SUMO (sumo-behaviour-notes §2): a priority car waits for an ego standing
/// 0.5 m past its line, WE inside the junction, EW at its stop line, with the noise on; once the
/// ego has gone both drive on, and nobody collides.
#[test]
fn mirror_cars_wait_for_an_ego_standing_on_the_junction() {
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    let line = map.ego().stop_line_s;
    for seed in 0..20 {
        let mut w = MirrorWorld::new(map.clone(), params, Scenario::get("a").unwrap());
        let sc = scene_with(&map, line - 1.5, &[("WE", 22.0, 6.0), ("EW", 22.0, 6.0)]);
        w.reset_to(seed, sc).unwrap();
        for _ in 0..150 {
            assert_eq!(w.step(0.0).unwrap(), Outcome::Running);
        }
        for c in &w.scene().cars {
            let (r, s) = c.route.unwrap();
            let front = s + 2.0;
            let id = &map.routes[r].id;
            let (lo, hi) = if id == "WE" {
                (45.5, 47.0)
            } else {
                (42.0, 43.0)
            };
            assert!(
                c.speed < 0.2 && front > lo && front < hi,
                "seed {seed}: {id} front {front} speed {}",
                c.speed
            );
        }
        let mut out = Outcome::Running;
        while !out.is_terminal() {
            let v = w.scene().ego.speed;
            out = w.step(if v < 6.0 { 2.0 } else { 0.0 }).unwrap();
        }
        assert_eq!(out, Outcome::Goal, "seed {seed}");
    }
}

/// The rule-based ego with perfect observation never stands on the junction (its front past
/// the stop line, its rear not yet past the west crossing) in c and d.
#[test]
fn rule_based_never_stands_on_the_junction_with_perfect_observation() {
    use safeturn::behavior::ego_on_junction;
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    for name in ["c", "d"] {
        let mut w = MirrorWorld::new(map.clone(), params, Scenario::get(name).unwrap());
        for seed in 0..200 {
            let mut sensor = Sensor::new(w.scenario().sensor).unwrap();
            let mut updater = PreviousObservation::default();
            let ctl = Controller {
                sensor: &mut sensor,
                updater: &mut updater,
                policy: &mut RuleBased,
            };
            let mut stood = 0;
            run_episode(&mut w, ctl, &params, seed, |v| {
                let e = &v.truth.ego;
                stood += usize::from(ego_on_junction(&map, e.s) && e.speed < 0.05);
            })
            .unwrap();
            assert_eq!(stood, 0, "{name} seed {seed}");
        }
    }
}
