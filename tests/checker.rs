//! The model checker on small real models: transition rows, agreement with an explicit solver
//! and with Storm, monotonicity of the decomposition, and the table file.

use std::path::Path;
use std::process::Command;

use rand::{RngExt, SeedableRng};
use safeturn::checker::explicit::{ExplicitMdp, SINK, export_reachable};
use safeturn::checker::sound::{Bellman, ModelScratch, end_components};
use safeturn::checker::{
    CheckerParams, Model, PsTable, Resolution, Scratch, TableMeta, build_table, solve,
};
use safeturn::geometry::v2;
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::scene::{Car, EgoState, OnCrossing, Pedestrian, Scene};

/// A very coarse grid: small enough for explicit exports.
const TINY: Resolution = Resolution::TINY;

fn model(res: Resolution, car_birth: f64, ped_birth: f64) -> (Map, Model) {
    model_at(res, car_birth, ped_birth, 1e-12)
}

fn model_at(res: Resolution, car_birth: f64, ped_birth: f64, residual: f64) -> (Map, Model) {
    let map = Map::load_default().unwrap();
    let checker = CheckerParams {
        res,
        car_birth,
        ped_birth,
        residual,
        ..CheckerParams::default()
    };
    let m = Model::build(
        &map,
        &Params::default(),
        &checker,
        &indicatif::ProgressBar::hidden(),
    );
    (map, m)
}

#[test]
fn the_model_moves_a_braking_car_as_the_worlds_do() {
    let (_, m) = model(Resolution::TINY, 0.1, 0.1);
    let p = Params::default();
    let world = |mut s: f64, mut v: f64, a: f64| {
        for _ in 0..m.checker.steps_per_model_step(p.dt) {
            (s, v) = safeturn::behavior::advance(s, v, a, p.dt, p.speed_limit);
        }
        (s, v)
    };
    for (v, a) in [(4.0, -p.car.d_max), (6.0, -3.0), (2.0, 1.0), (10.0, 0.5)] {
        let (s, v1) = m.car_advance(30.0, v, a);
        let (ws, wv) = world(30.0, v, a);
        assert!(
            (s - ws).abs() < 1e-12 && (v1 - wv).abs() < 1e-12,
            "{v} m/s at {a}: {s} {v1}"
        );
    }
    // From 4 m/s at -9 m/s² the worlds' car rolls 3.1, 2.2, 1.3 and 0.4 m/s for 0.1 s each; one
    // Euler step of 0.5 s would leave it where it was.
    let (s, v) = m.car_advance(30.0, 4.0, -9.0);
    assert!((s - 30.7).abs() < 1e-9 && v == 0.0, "{s} {v}");
    assert_eq!(
        safeturn::behavior::advance(30.0, 4.0, -9.0, 0.5, 10.0),
        (30.0, 0.0)
    );
}

#[test]
fn transition_rows_sum_to_one() {
    let (_, m) = model(Resolution::COARSE, 0.1, 0.1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut sc = Scratch::default();
    let mut checked = 0;
    for _ in 0..5000 {
        let st = rng.random_range(0..m.n_states());
        if m.terminal_value(st).is_some() {
            continue;
        }
        m.successors(st, &mut sc);
        let car: f64 = sc.car.iter().map(|x| x.1).sum();
        assert!((car - 1.0).abs() < 1e-9, "state {st}: {car}");
        for a in 0..4 {
            let ego: f64 = sc.ego[a].iter().map(|x| x.1).sum();
            let ped: f64 = sc.ped_of(a).iter().map(|x| x.1).sum();
            assert!((ego - 1.0).abs() < 1e-9, "state {st} action {a}: {ego}");
            assert!((ped - 1.0).abs() < 1e-9, "state {st} action {a}: {ped}");
            assert!(
                sc.ego[a]
                    .iter()
                    .chain(&sc.car)
                    .chain(sc.ped_of(a))
                    .all(|x| x.1 > 0.0)
            );
        }
        checked += 1;
    }
    assert!(checked > 1000);
}

/// Exports the part reachable from the ego's start with the given car / pedestrian states.
fn export(
    m: &Model,
    cars: bool,
    peds: bool,
) -> (safeturn::checker::explicit::ExplicitMdp, Vec<usize>) {
    let g = &m.grid;
    let mut initial = Vec::new();
    for c in 0..g.n_car {
        for p in 0..g.n_ped {
            let wanted = (cars && p == g.ped_absent()) || (peds && c == g.car_absent());
            if wanted {
                initial.push(g.state(g.ego_index(0, 0), c, p));
            }
        }
    }
    export_reachable(m, &initial)
}

#[test]
fn factorized_solver_agrees_with_the_explicit_oracle() {
    for (cb, pb, cars, peds) in [(0.1, 0.0, true, false), (0.0, 0.1, false, true)] {
        let (_, m) = model(TINY, cb, pb);
        let sol = solve(&m, &indicatif::ProgressBar::hidden());
        let v = &sol.lower;
        let (mdp, _) = export(&m, cars, peds);
        assert!(mdp.n_states() > 100, "{}", mdp.n_states());
        let (oracle, _) = mdp.reach_avoid(1e-13, 1_000_000);
        for (i, &st) in mdp.origin.iter().enumerate().filter(|(_, st)| **st != SINK) {
            assert!(
                (v[st] - oracle[i]).abs() < 1e-6,
                "state {st}: {} vs {}",
                v[st],
                oracle[i]
            );
        }
        // Not trivial: both safe and unsafe starts exist.
        assert!(oracle.iter().any(|&x| x > 0.99) && oracle.iter().any(|&x| x > 0.0 && x < 0.9));
    }
}

/// The python of the project's venv if stormpy is installed there (CI must have it).
fn storm_python() -> Option<std::path::PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = root.join(".venv/bin/python");
    let has_storm = python.exists()
        && Command::new(&python)
            .args(["-c", "import stormpy"])
            .status()
            .is_ok_and(|s| s.success());
    if !has_storm {
        assert!(
            std::env::var_os("CI").is_none(),
            "stormpy missing: run scripts/setup-storm.sh (CI must)"
        );
        eprintln!("skipped: stormpy not installed; run scripts/setup-storm.sh");
        return None;
    }
    Some(python)
}

/// Storm's sound values (interval iteration, absolute precision `precision`) of an export.
fn storm_values(python: &Path, mdp: &ExplicitMdp, init: &[usize], precision: f64) -> Vec<f64> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    mdp.write_storm(dir.path(), init).unwrap();
    let out = Command::new(python)
        .arg(root.join("scripts/storm_check.py"))
        .arg(dir.path())
        .arg(format!("{precision:e}"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.path().join("storm_values.txt")).unwrap();
    let storm: Vec<f64> = text.lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(storm.len(), mdp.n_states());
    storm
}

/// Our certified [L, U] at the default stopping rule contains Storm's sound value of every
/// exported state, up to Storm's stated precision: cars only, and cars and pedestrians
/// appearing (the case where the old residual stopping was 2.6e-4 off). (Pedestrians only is
/// left out: there the waiting loops leak ~1e-15 per step through interpolation round-off, so
/// they are no end components and Storm's sound interval iteration does not terminate.)
#[test]
fn certified_bounds_bracket_storms_sound_values() {
    let Some(python) = storm_python() else {
        return;
    };
    let precision = 1e-6;
    let residual = CheckerParams::default().residual;
    for (cb, pb, cars, peds) in [(0.1, 0.0, true, false), (0.1, 0.1, true, true)] {
        let (_, m) = model_at(TINY, cb, pb, residual);
        let sol = solve(&m, &indicatif::ProgressBar::hidden());
        let gap = sol.stats.gap.unwrap();
        assert!(
            gap <= sol.stats.gap_target * 1.0001,
            "gap {gap:e} above the target {:e}",
            sol.stats.gap_target
        );
        let (mdp, init) = export(&m, cars, peds);
        let storm = storm_values(&python, &mdp, &init, precision);
        let (mut outside, mut inner) = (0.0f64, 0usize);
        for (&st, &x) in mdp.origin.iter().zip(&storm) {
            let (l, u) = if st == SINK {
                (0.0, 0.0)
            } else {
                (sol.lower[st], sol.upper[st])
            };
            assert!(l <= u, "state {st}: L {l} > U {u}");
            outside = outside.max(l - x).max(x - u);
            inner += usize::from(u - l > 0.0);
        }
        assert!(
            outside <= precision,
            "births ({cb}, {pb}): Storm's value lies {outside:e} outside our [L, U]"
        );
        assert!(inner > 100, "non-trivial intervals: {inner}");
        if pb > 0.0 && cb > 0.0 {
            assert!(sol.stats.ec_states > 0, "waiting ego forms end components");
        }
    }
}

/// A hand-made MDP with an end component: s0 and s1 wait for each other (wait: s0 → s1 with
/// 0.5, else stay; s1 → s0), and each can go: s0 reaches the goal with 0.6, s1 with 0.9. s2
/// enters the loop with 0.5 or collides; s3 only loops forever. V* = (0.9, 0.9, 0.45, 0).
fn waiting_mdp() -> ExplicitMdp {
    let (goal, coll) = (4, 5);
    let choices = vec![
        vec![vec![(0, 0.5), (1, 0.5)], vec![(goal, 0.6), (coll, 0.4)]],
        vec![vec![(0, 1.0)], vec![(goal, 0.9), (coll, 0.1)]],
        vec![vec![(0, 0.5), (coll, 0.5)]],
        vec![vec![(3, 1.0)], vec![(3, 0.7), (coll, 0.3)]],
        vec![vec![(goal, 1.0)]],
        vec![vec![(coll, 1.0)]],
    ];
    ExplicitMdp {
        goal: (0..6).map(|s| s == goal).collect(),
        collision: (0..6).map(|s| s == coll).collect(),
        origin: (0..6).collect(),
        choices,
    }
}

#[test]
fn end_components_are_found_and_certified_bounds_converge_where_upper_iteration_stalls() {
    let m = waiting_mdp();
    let exact = [0.9, 0.9, 0.45, 0.0, 1.0, 0.0];
    let ecs = end_components(&m, 0..m.n_states());
    assert_eq!(ecs.members, vec![vec![0, 1], vec![3]]);
    assert_eq!((ecs.stay[0], ecs.stay[1], ecs.stay[3]), (0b01, 0b01, 0b01));
    // Plain value iteration from 1 stalls at the greatest fixed point: 1 on the loop.
    let mut u = [1.0, 1.0, 1.0, 1.0, 1.0, 0.0];
    for _ in 0..10_000 {
        let prev = u;
        for (s, us) in u.iter_mut().enumerate().take(4) {
            *us = m.choices[s]
                .iter()
                .map(|succ| succ.iter().map(|&(t, p)| p * prev[t]).sum::<f64>())
                .fold(0.0, f64::max);
        }
    }
    assert_eq!(
        &u[..4],
        &[1.0, 1.0, 0.5, 1.0],
        "upper iteration from 1 stalls"
    );
    // The certified solver brackets V* and closes the gap.
    for target in [1e-3, 1e-9] {
        let sol = m.reach_avoid_certified(1e-6, target);
        for (s, &x) in exact.iter().enumerate() {
            let (l, h) = (sol.lower[s], sol.upper[s]);
            assert!(l <= x && x <= h, "state {s}: [{l}, {h}]");
            assert!(h - l <= target, "state {s}: gap {} > {target}", h - l);
        }
        assert_eq!(sol.stats.ec_states, 3);
        assert_eq!(
            sol.stats.gap.unwrap(),
            (0..4)
                .map(|s| sol.upper[s] - sol.lower[s])
                .fold(0.0, f64::max)
        );
    }
}

#[test]
fn the_certified_backup_sums_like_the_model() {
    // `sound`'s sums of the factorized model must be the model's (`q_values`), with rows that
    // sum to 1.
    let (_, m) = model(Resolution::COARSE, 0.1, 0.1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let v: Vec<f64> = (0..m.n_states())
        .map(|_| rng.random_range(0.0..1.0))
        .collect();
    let (mut sc, mut ws, mut acts) = (Scratch::default(), ModelScratch::default(), Vec::new());
    let mut checked = 0;
    for _ in 0..3000 {
        let st = rng.random_range(0..m.n_states());
        if m.terminal_value(st).is_some() {
            continue;
        }
        let q = m.q_values(st, &v, &mut sc);
        m.acts(st, &v, &mut ws, &mut acts);
        for a in 0..4 {
            let x = &acts[a];
            assert!(
                (x.r + x.p * v[st] - q[a]).abs() <= 1e-15,
                "state {st} action {a}"
            );
            assert!(
                (x.m + x.p - 1.0).abs() <= 1e-12,
                "state {st} action {a}: row {}",
                x.m + x.p
            );
            let (lo, hi) = (x.ratio_lo(), x.ratio_hi());
            if let (Some(lo), Some(hi)) = (lo, hi) {
                let r = x.r / x.m;
                assert!(lo <= r && r <= hi && hi - lo < 1e-12);
            }
        }
        checked += 1;
    }
    assert!(checked > 1000);
}

/// One coarse table shared by the tests of this file.
fn coarse_table() -> (Map, &'static PsTable) {
    static TABLE: std::sync::OnceLock<PsTable> = std::sync::OnceLock::new();
    let map = Map::load_default().unwrap();
    let t = TABLE.get_or_init(|| {
        let checker = CheckerParams {
            res: Resolution::COARSE,
            ..CheckerParams::default()
        };
        build_table(&map, &Params::default(), &checker, false)
            .unwrap()
            .0
    });
    (map, t)
}

/// The paper's table (the project cache, shared with tests/shield.rs and the command line),
/// built at most once per test binary: the tests that need it wait for the first.
fn paper_table() -> &'static PsTable {
    static TABLE: std::sync::OnceLock<PsTable> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        PsTable::load_or_build(
            &root.join("cache"),
            &Map::load_default().unwrap(),
            &Params::default(),
            &CheckerParams::default(),
            false,
        )
        .unwrap()
        .0
    })
}

/// Pedestrian `id` on crossing `k` at arc length `s`, on its centre line, walking the path's way.
fn ped_on(map: &Map, id: u32, k: usize, s: f64, speed: f64) -> Pedestrian {
    let (pos, heading) = map.crossings[k].path.to_world(s, 0.0);
    Pedestrian {
        id,
        pos,
        heading,
        speed,
        on: Some(OnCrossing {
            crossing: k,
            s,
            t: 0.0,
            dir: 1.0,
        }),
    }
}

/// The previous-observation belief of `scene` seen exactly, with the evaluation sensor's noise
/// margins.
fn evaluation_belief(map: &Map, scene: &Scene) -> safeturn::belief::Belief {
    use safeturn::belief::{BeliefUpdater, PreviousObservation};
    let mut u = PreviousObservation::new(&safeturn::scenario::SensorSpec::EVALUATION);
    u.update(
        map,
        &safeturn::sensor::Observation {
            scene: scene.clone(),
        },
    );
    u.belief().clone()
}

fn ego(map: &Map, s: f64, v: f64) -> EgoState {
    let (pos, heading) = map.ego().pose(s);
    EgoState {
        s,
        speed: v,
        pos,
        heading,
    }
}

#[test]
fn decomposition_never_rises_when_entities_are_added_but_a_holder() {
    let (map, t) = coarse_table();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let ego_start = map.ego().stop_line_s - 2.0;
    for _ in 0..300 {
        let mut scene = Scene {
            step: 0,
            ego: ego(
                &map,
                ego_start + rng.random_range(0.0..20.0),
                rng.random_range(0.0..8.0),
            ),
            cars: vec![],
            pedestrians: vec![],
            obstacles: vec![],
        };
        let mut prev = t.ps_scene(&map, &scene);
        for k in 0..4 {
            if k % 2 == 0 {
                let r = map.car_routes[rng.random_range(0..map.car_routes.len())];
                let s = rng.random_range(map.routes[r].window_entry_s..map.routes[r].window_exit_s);
                let (pos, heading) = map.routes[r].pose(s);
                scene.cars.push(Car {
                    id: k,
                    pos,
                    heading,
                    speed: rng.random_range(0.0..10.0),
                    route: None,
                });
            } else {
                let c = rng.random_range(0..map.crossings.len());
                let s = rng.random_range(0.0..map.crossings[c].path.length());
                let (pos, heading) = map.crossings[c].path.to_world(s, 0.0);
                let on = Some(OnCrossing {
                    crossing: c,
                    s,
                    t: 0.0,
                    dir: 1.0,
                });
                scene.pedestrians.push(Pedestrian {
                    id: 100 + k,
                    pos,
                    heading,
                    speed: 1.0,
                    on,
                });
            }
            let now = t.ps_scene(&map, &scene);
            // A car that holds a pedestrian at its kerb takes that pedestrian's pairs to itself
            // (`behavior::KerbHolds`): the one addition that may raise P_S.
            let idx = safeturn::behavior::SceneIndex::new(&map, &scene);
            let holds = safeturn::behavior::KerbHolds::of_scene(&map, &scene, &idx);
            let holder = k % 2 == 0
                && scene
                    .pedestrians
                    .iter()
                    .any(|p| holds.held(p.id).is_some_and(|c| holds.holds(c, k)));
            for a in 0..4 {
                assert!(
                    holder || now[a] <= prev[a] + 1e-12,
                    "adding an entity raised P_S: {prev:?} -> {now:?}"
                );
                assert!((0.0..=1.0).contains(&now[a]));
            }
            prev = now;
        }
    }
}

#[test]
fn p_s_makes_sense_on_clear_cases() {
    // The paper's table (the project cache, shared with tests/shield.rs and the command line):
    // the coarse grid puts 2.4 % risk on entering an empty junction, as zebra pedestrians may
    // step out in front of the ego and its 4 m cells blur where it can stop.
    let map = Map::load_default().unwrap();
    let t = paper_table();
    let start = ego(&map, map.ego().stop_line_s - 2.0, 0.0);
    let empty = Scene {
        step: 0,
        ego: start,
        cars: vec![],
        pedestrians: vec![],
        obstacles: vec![],
    };
    let ps = t.ps_scene(&map, &empty);
    assert!(ps[3] > 0.99, "an empty junction is safe to enter: {ps:?}");
    // A westbound car at 10 m/s just before the junction and the ego driving through its line
    // at 6 m/s: accelerating on is less safe than braking, which is safe. (From standing, the
    // first model step of accelerating only creeps the ego 0.25 m onto the junction, where the
    // car waits for it: as safe as waiting.)
    let busy_ego = ego(&map, map.ego().stop_line_s - 2.0, 6.0);
    let r = map.route_by_id("EW").unwrap();
    let (pos, heading) = map.routes[r].pose(map.routes[r].stop_line_s - 6.0);
    let car = Car {
        id: 1,
        pos,
        heading,
        speed: 10.0,
        route: None,
    };
    let busy = Scene {
        ego: busy_ego,
        cars: vec![car],
        ..empty.clone()
    };
    let ps = t.ps_scene(&map, &busy);
    assert!(
        ps[0] > 0.99 && ps[3] < ps[0],
        "brake beats accelerate: {ps:?}"
    );
    let _ = v2(0.0, 0.0);
}

#[test]
fn table_file_round_trips_and_rejects_bad_files() {
    let (map, t) = coarse_table();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ps.bin");
    t.save(&path).unwrap();
    let expected =
        TableMeta::new(&map, &Params::default(), &t.meta.checker, &t.grid, None).unwrap();
    let back = PsTable::load(&path, &map, &expected).unwrap();
    assert_eq!(back.values(), t.values());

    let bytes = std::fs::read(&path).unwrap();
    let mut flipped = bytes.clone();
    let n = flipped.len();
    flipped[n - 100] ^= 0x40;
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated", bytes[..bytes.len() / 2].to_vec(), "truncated"),
        ("flipped", flipped, "checksum"),
        (
            "garbage",
            b"hello world, not a table at all".to_vec(),
            "not a safeturn P_S table",
        ),
    ];
    for (name, data, needle) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, data).unwrap();
        let e = PsTable::load(&p, &map, &expected)
            .err()
            .expect("must be rejected")
            .to_string();
        assert!(
            e.contains(needle) && e.contains("safeturn check"),
            "{name}: {e}"
        );
    }
    // A table built for other parameters is refused.
    let other = CheckerParams {
        threshold: 0.9,
        ..t.meta.checker
    };
    let other_meta = TableMeta::new(&map, &Params::default(), &other, &t.grid, None).unwrap();
    let e = PsTable::load(&path, &map, &other_meta)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("other checker parameters"), "{e}");
}

#[test]
fn certified_solve_is_the_same_for_any_thread_count() {
    let (_, m) = model_at(TINY, 0.1, 0.1, CheckerParams::default().residual);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| solve(&m, &indicatif::ProgressBar::hidden()))
    };
    let (a, b) = (run(1), run(3));
    assert!(a.lower == b.lower && a.upper == b.upper);
    assert_eq!(
        (a.stats.sweeps, a.stats.verify_sweeps, a.stats.gap),
        (b.stats.sweeps, b.stats.verify_sweeps, b.stats.gap)
    );
}

#[test]
fn a_pedestrian_short_of_the_kerb_is_held_by_an_ego_starting_from_its_line() {
    // The world's pedestrians decide every 0.1 s: one walking to the south crossing's kerb
    // sees the ego move after its first step and waits there (`behavior::kerb_wait`), so in
    // the model the accelerating action moves it less far than the others.
    let (_, m) = model(Resolution::COARSE, 0.1, 0.1);
    let mut sc = Scratch::default();
    let (mut go_states, mut slower) = (0, 0);
    for st in 0..m.n_states() {
        if m.terminal_value(st).is_some() {
            continue;
        }
        m.successors(st, &mut sc);
        if !sc.go.iter().any(|&g| g) {
            continue;
        }
        go_states += 1;
        let mean = |peds: &[(usize, f64)]| peds.iter().map(|&(p, w)| p as f64 * w).sum::<f64>();
        if mean(sc.ped_of(3)) != mean(sc.ped_of(0)) {
            slower += 1;
        }
    }
    assert!(
        go_states > 0 && slower > 0,
        "{go_states} states, {slower} differ"
    );
}

#[test]
fn the_noise_interval_of_a_pedestrian_on_the_road_is_its_exact_worst_case() {
    use safeturn::belief::{Belief, BeliefUpdater, PreviousObservation};
    use safeturn::scenario::SensorSpec;
    use safeturn::sensor::Observation;
    let (map, t) = coarse_table();
    let k = map.crossing_by_id("C_c1").unwrap();
    let c = &map.crossings[k];
    let ped_at = |s: f64| ped_on(&map, 3, k, s, 1.0);
    let scene = Scene {
        step: 0,
        ego: ego(&map, map.ego().stop_line_s - 2.0, 0.0),
        cars: vec![],
        pedestrians: vec![],
        obstacles: vec![],
    };
    let mut tightened = false;
    for i in 0..=20 {
        let s = c.road_start + (c.road_end - c.road_start) * f64::from(i) / 20.0;
        let p = ped_at(s);
        let point = t.ps_pair(&map, &scene, None, Some(&p));
        assert_eq!(t.ps_pair_within(&map, &scene, None, Some(&p), &[]), point);
        let within = t.ps_pair_within(&map, &scene, None, Some(&p), &[(s - 1.0, s + 1.0)]);
        // Brute force over the interval: the value is linear between grid nodes.
        let mut brute = [1.0f64; 4];
        for j in 0..=400 {
            let q = ped_at(s - 1.0 + 2.0 * f64::from(j) / 400.0);
            let v = t.ps_pair(&map, &scene, None, Some(&q));
            for a in 0..4 {
                brute[a] = brute[a].min(v[a]);
            }
        }
        for a in 0..4 {
            assert!(within[a] <= point[a], "s {s}: {within:?} above {point:?}");
            assert!(
                (within[a] - brute[a]).abs() < 1e-9,
                "s {s} action {a}: {} against the brute-force minimum {}",
                within[a],
                brute[a]
            );
        }
        tightened |= within[3] < point[3] - 1e-3;
    }
    assert!(tightened, "the interval changes some value on the road");

    // The previous-observation belief gives every pedestrian ±2 σ of the sensor's position
    // noise (none with a perfect sensor). The shield evaluates one on the road over that
    // interval; one observed before the kerb as one who decides there up to the kerb point,
    // and past it as a walker who stepped out (nobody held the crossing).
    let kerb = c.road_start - map.vtypes.ped.length / 2.0;
    let on_road = ped_at(c.road_start + 1.0);
    let at_kerb = ped_at(kerb - 0.3);
    let observation = Observation {
        scene: Scene {
            pedestrians: vec![on_road, at_kerb],
            ..scene.clone()
        },
    };
    let params = Params::default();
    let idx = safeturn::behavior::SceneIndex::new(&map, &scene);
    let spans = |sensor: SensorSpec| {
        let mut u = PreviousObservation::new(&sensor);
        u.update(&map, &observation);
        let b: &Belief = u.belief();
        assert_eq!(b.ped_margin(&map, &on_road), b.ped_margin(&map, &at_kerb));
        (
            b.shield_pedestrian(&map, &params, &idx, &on_road).1,
            b.shield_pedestrian(&map, &params, &idx, &at_kerb).1,
        )
    };
    let close = |a: &[(f64, f64)], b: &[(f64, f64)]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| (x.0 - y.0).abs() < 1e-9 && (x.1 - y.1).abs() < 1e-9)
    };
    let (road, waiting) = spans(SensorSpec::EVALUATION);
    let (s_road, s_kerb) = (c.road_start + 1.0, kerb - 0.3);
    assert!(close(&road, &[(s_road - 1.0, s_road + 1.0)]), "{road:?}");
    assert!(
        close(&waiting, &[(s_kerb - 1.0, kerb), (kerb, s_kerb + 1.0)]),
        "{waiting:?}"
    );
    let (road, waiting) = spans(SensorSpec::PERFECT);
    assert!(close(&road, &[(s_road, s_road)]), "{road:?}");
    assert!(close(&waiting, &[(s_kerb, s_kerb)]), "{waiting:?}");
}

#[test]
fn a_pedestrian_cannot_have_stepped_out_while_its_crossing_was_held() {
    // A pedestrian observed just past its kerb point whose crossing the ego has held for 2 s:
    // had it stepped out, it would have done so more than 2 s ago and walked on at least
    // `PAST_KERB_MIN_SPEED` since. So within that distance past the kerb it is not, and the
    // shield's interval has a gap there; without the hold it is the whole noise interval.
    use safeturn::belief::PAST_KERB_MIN_SPEED;
    let map = Map::load_default().unwrap();
    let params = Params::default();
    let k = map.crossings.iter().position(|c| c.id == "C_c1").unwrap();
    let kerb = safeturn::behavior::kerb_s(&map, k, 1.0);
    let s = kerb + 0.3;
    let ped = ped_on(&map, 3, k, s, 0.0);
    let scene = Scene {
        step: 0,
        ego: ego(&map, map.ego().stop_line_s - 2.0, 0.0),
        cars: vec![],
        pedestrians: vec![ped],
        obstacles: vec![],
    };
    let idx = safeturn::behavior::SceneIndex::new(&map, &scene);
    let b = evaluation_belief(&map, &scene);
    let m = b.ped_margin(&map, &ped);
    assert!(m > 0.5, "{m}");
    let free = b.shield_pedestrian(&map, &params, &idx, &ped).1;
    assert_eq!(free.len(), 1);
    assert!((free[0].0 - (s - m)).abs() < 1e-9 && (free[0].1 - (s + m)).abs() < 1e-9);
    let mut holds = vec![0.0; map.crossings.len()];
    holds[k] = 2.0;
    let held = b.with_ego_holds(holds);
    let (shown, spans) = held.shield_pedestrian(&map, &params, &idx, &ped);
    let gap_end = kerb + PAST_KERB_MIN_SPEED * 2.0;
    assert!(
        s + m < gap_end,
        "the test wants the interval's end inside the gap"
    );
    // Only the part before the kerb is left: where it waits.
    assert_eq!(spans.len(), 1, "{spans:?}");
    assert!((spans[0].0 - (s - m)).abs() < 1e-9 && (spans[0].1 - kerb).abs() < 1e-9);
    assert!(
        (shown.on.unwrap().s - kerb).abs() < 1e-9,
        "shown at the kerb"
    );
}

#[test]
fn a_pedestrian_seen_farther_into_the_held_stretch_than_the_noise_reaches_stands_as_seen() {
    // The hold rules out walkers within a stretch past the kerb point; a detection there is
    // taken for the noise of one at the stretch's ends, but only within two margins of them.
    // Farther in, no walker the model allows explains it: SUMO's walkers stop where the
    // model's walk on, and the shield must not move it away.
    use safeturn::belief::PAST_KERB_MIN_SPEED;
    let map = Map::load_default().unwrap();
    let params = Params::default();
    let k = map.crossings.iter().position(|c| c.id == "C_c1").unwrap();
    let kerb = safeturn::behavior::kerb_s(&map, k, 1.0);
    let scene_with = |s: f64| Scene {
        step: 0,
        ego: ego(&map, map.ego().stop_line_s - 2.0, 0.0),
        cars: vec![],
        pedestrians: vec![ped_on(&map, 3, k, s, 0.0)],
        obstacles: vec![],
    };
    let hold = 10.0;
    let gap_end = kerb + PAST_KERB_MIN_SPEED * hold;
    let mut holds = vec![0.0; map.crossings.len()];
    holds[k] = hold;
    let view = |s: f64| {
        let scene = scene_with(s);
        let idx = safeturn::behavior::SceneIndex::new(&map, &scene);
        let b = evaluation_belief(&map, &scene).with_ego_holds(holds.clone());
        let p = scene.pedestrians[0];
        let m = b.ped_margin(&map, &p);
        let (shown, spans) = b.shield_pedestrian(&map, &params, &idx, &p);
        (m, shown.on.unwrap().s, spans)
    };
    let m = view(kerb + 1.0).0;
    let deep = kerb + 2.0 * m + 0.2;
    assert!(
        deep + 2.0 * m < gap_end,
        "the test wants {deep} deep inside the stretch"
    );
    let (m, shown, spans) = view(deep);
    assert_eq!(spans.len(), 1, "{spans:?}");
    assert!((spans[0].0 - (deep - m)).abs() < 1e-6 && (spans[0].1 - (deep + m)).abs() < 1e-6);
    assert!(
        (shown - deep).abs() < 1e-9,
        "shown where seen, not at {shown}"
    );
    // Within two margins of the kerb point the detection is still one waiting there.
    let near = kerb + 1.5 * m;
    let (_, shown, spans) = view(near);
    assert!((shown - kerb).abs() < 1e-9, "{shown}");
    assert!(
        spans
            .iter()
            .all(|&(lo, hi)| lo <= kerb + 1e-9 && hi <= kerb + 1e-9),
        "{spans:?}"
    );
}

#[test]
fn a_pedestrian_stepping_sideways_on_the_road_is_evaluated_walking_either_way() {
    // SUMO's walkers change stripes on the road: heading across the crossing, which says
    // nothing of the way they walk along it. The shield takes the worse of both ways, and
    // the pair's P_S is the min of the two.
    let map = Map::load_default().unwrap();
    let t = paper_table();
    let k = map.crossings.iter().position(|c| c.id == "C_c1").unwrap();
    let c = &map.crossings[k];
    let mid = c.road_start + 1.5;
    let along = ped_on(&map, 4, k, mid, 0.0);
    let sideways = Pedestrian {
        heading: along.heading - std::f64::consts::FRAC_PI_2,
        ..along
    };
    let scene = Scene {
        step: 0,
        ego: ego(&map, map.ego().stop_line_s - 8.0, 4.0),
        cars: vec![],
        pedestrians: vec![sideways],
        obstacles: vec![],
    };
    let b = evaluation_belief(&map, &scene);
    let dirs: Vec<f64> = b
        .shield_directions(&map, &sideways)
        .iter()
        .map(|p| p.on.unwrap().dir)
        .collect();
    assert_eq!(dirs, vec![1.0, -1.0]);
    assert_eq!(b.shield_directions(&map, &along).len(), 1);
    let idx = safeturn::behavior::SceneIndex::new(&map, &scene);
    let (both, _) = t.ps_pair_belief(&map, &b, &idx, None, Some(&sideways));
    let each: Vec<[f64; 4]> = [1.0, -1.0]
        .iter()
        .map(|&d| {
            let one = Pedestrian {
                on: Some(OnCrossing {
                    dir: d,
                    ..along.on.unwrap()
                }),
                ..along
            };
            t.ps_pair_belief(&map, &b, &idx, None, Some(&one)).0
        })
        .collect();
    assert!(
        (0..4).any(|a| (each[0][a] - each[1][a]).abs() > 0.05),
        "the two ways must differ for the test to mean anything: {each:?}"
    );
    for a in 0..4 {
        assert_eq!(
            both[a],
            each[0][a].min(each[1][a]),
            "{a}: {both:?} {each:?}"
        );
    }
}

#[test]
fn a_kerb_pedestrian_held_by_a_car_on_its_crossing_does_not_hold_the_ego() {
    // The deadlock of scenario e: the ego stands in the junction just short of the west
    // crossing's walking area; an eastbound car that waits for it stands on that crossing and
    // holds its kerb pedestrian (`behavior::kerb_wait`). In the pair (ego, pedestrian) the car
    // is absent and the pedestrian would step out at once, so without the hold nothing but
    // waiting is safe, and everybody waits.
    let map = Map::load_default().unwrap();
    let t = paper_table();
    let k = map.crossings.iter().position(|c| c.id == "C_c2").unwrap();
    let kerb_ped = ped_on(&map, 7, k, 1.5, 0.0);
    let r = map.route_by_id("WE").unwrap();
    let (pos, heading) = map.routes[r].pose(44.4);
    let holder = Car {
        id: 3,
        pos,
        heading,
        speed: 0.0,
        route: None,
    };
    let alone = Scene {
        step: 0,
        ego: ego(&map, 50.76, 0.0),
        cars: vec![],
        pedestrians: vec![kerb_ped],
        obstacles: vec![],
    };
    let held = Scene {
        cars: vec![holder],
        ..alone.clone()
    };
    let ps = |scene: &Scene| {
        t.safety_belief(
            &map,
            &safeturn::belief::Belief::new(scene.clone()),
            safeturn::belief::Qmdp::Presence,
        )
        .ps
    };
    let (free, holding) = (ps(&alone), ps(&held));
    assert!(
        free[2] > 0.99 && free[3] < 0.5,
        "a free kerb pedestrian steps out: {free:?}"
    );
    assert!(
        holding[3] > 0.99,
        "a held one does not, before the ego is over its area: {holding:?}"
    );
}

#[test]
fn a_kerb_pedestrian_is_paired_only_with_the_car_that_holds_it() {
    // Scenario e's gridlock: the ego stands in the junction short of the west crossing, an
    // eastbound car stands on that crossing waiting for it, a westbound one waits at its line.
    // Paired with the westbound car, or with none, the kerb pedestrian would be free to step
    // out; it is not while the eastbound car stands there, and that pair models how long.
    use safeturn::belief::{Belief, Qmdp};
    let map = Map::load_default().unwrap();
    let params = Params::default();
    let t = paper_table();
    let k = map.crossings.iter().position(|c| c.id == "C_c2").unwrap();
    let ped = ped_on(&map, 7, k, 1.5, 0.0);
    let car = |id: u32, route: &str, s: f64| {
        let (pos, heading) = map.routes[map.route_by_id(route).unwrap()].pose(s);
        Car {
            id,
            pos,
            heading,
            speed: 0.0,
            route: None,
        }
    };
    let (holder, other) = (car(3, "WE", 44.4), car(4, "EW", 40.9));
    let scene = Scene {
        step: 0,
        ego: ego(&map, 50.14, 0.0),
        cars: vec![holder, other],
        pedestrians: vec![ped],
        obstacles: vec![],
    };
    let pair = |c: Option<&Car>, p: Option<&Pedestrian>| t.ps_pair(&map, &scene, c, p);
    let min = |pairs: &[[f64; 4]]| -> [f64; 4] {
        std::array::from_fn(|a| pairs.iter().map(|v| v[a]).fold(1.0, f64::min))
    };
    let without_free_ped = [
        pair(None, None),
        pair(Some(&holder), None),
        pair(Some(&other), None),
        pair(Some(&holder), Some(&ped)),
    ];
    let mut all = without_free_ped.to_vec();
    all.extend([pair(None, Some(&ped)), pair(Some(&other), Some(&ped))]);
    let (held, plain) = (min(&without_free_ped), min(&all));
    assert!(
        plain[3] < held[3] - 0.1,
        "the free pairs make the difference: {plain:?} / {held:?}"
    );
    let close = |x: [f64; 4], y: [f64; 4]| (0..4).all(|a| (x[a] - y[a]).abs() < 1e-12);
    assert!(close(t.ps_scene(&map, &scene), held));
    let belief = Belief::new(scene.clone());
    assert!(close(t.ps_belief(&map, &belief, Qmdp::Presence), held));

    // Under noise its interval reaches past its kerb point: a walker who stepped out before the
    // car came may be there, and it is paired as always; unless the crossing has been held
    // for longer than such a walker needs to be further on.
    let noisy = belief.with_ped_noise((0.3, 0.0));
    assert!(noisy.ped_margin(&map, &ped) > 0.5);
    let unheld = t.ps_belief(&map, &noisy, Qmdp::Presence);
    assert!(unheld[3] <= plain[3] + 1e-12, "{unheld:?} / {plain:?}");
    let mut holds = vec![0.0; map.crossings.len()];
    holds[k] = 5.0;
    let long_held = noisy.with_car_holds(holds);
    let idx = safeturn::behavior::SceneIndex::new(&map, &scene);
    assert_eq!(long_held.kerb_holds(&map, &idx).held(ped.id), Some(k));
    assert!(long_held.surely_before_kerb(&map, &ped));
    assert!(t.ps_belief(&map, &long_held, Qmdp::Presence)[3] > plain[3] + 0.1);

    // A walker who stepped out before the car came stops before it and stands there however
    // long the car has held the crossing (SUMO e, seed 20261225, episode 4996: it stood
    // mid-road before the eastbound car, was put back at its kerb, and the ego drove into it).
    let stop = safeturn::behavior::walker_stops(&map, &idx, k, 1.0)
        .filter(|&(a, _)| a != safeturn::behavior::Agent::Ego)
        .map(|(_, x)| x)
        .fold(f64::INFINITY, f64::min);
    let kerb = safeturn::behavior::kerb_s(&map, k, 1.0);
    assert!(
        stop > kerb + 1.0 && stop < kerb + 5.0 * 0.9,
        "{kerb} {stop}"
    );
    let stopped = ped_on(&map, 7, k, stop, 0.0);
    let (shown, spans) = long_held.shield_pedestrian(&map, &params, &idx, &stopped);
    assert_eq!(shown.on.unwrap().s, stop, "{spans:?}");
    assert!(
        spans.iter().any(|&(lo, hi)| lo <= stop && stop <= hi),
        "{spans:?}"
    );
    // The ego's own hold rules such a walker out as before: the ego, standing on the
    // crossing, saw whoever stepped out in front of it.
    let ego_on = Scene {
        ego: ego(&map, 55.19, 0.0),
        cars: vec![],
        ..scene.clone()
    };
    let ego_idx = safeturn::behavior::SceneIndex::new(&map, &ego_on);
    let before_ego = safeturn::behavior::walker_stops(&map, &ego_idx, k, 1.0)
        .map(|(_, x)| x)
        .fold(f64::INFINITY, f64::min);
    assert!(
        before_ego > kerb + 0.2 && before_ego < kerb + 5.0 * 0.9,
        "{kerb} {before_ego}"
    );
    let mut held_by_ego = vec![0.0; map.crossings.len()];
    held_by_ego[k] = 5.0;
    let by_ego = Belief::new(ego_on)
        .with_ped_noise((0.3, 0.0))
        .with_ego_holds(held_by_ego);
    let before = ped_on(&map, 7, k, before_ego, 0.0);
    let (shown, _) = by_ego.shield_pedestrian(&map, &params, &ego_idx, &before);
    assert!(shown.on.unwrap().s <= kerb + 1e-9, "{:?}", shown.on);

    // Off the crossing the car holds nobody.
    let away = Scene {
        cars: vec![car(3, "WE", 30.0), other],
        ..scene.clone()
    };
    let idx = safeturn::behavior::SceneIndex::new(&map, &away);
    assert_eq!(
        safeturn::behavior::KerbHolds::of_scene(&map, &away, &idx).held(ped.id),
        None
    );
}

/// The compiled solver sums `transitions`; the final table sums `acts`: the same model.
#[test]
fn transitions_sum_to_the_actions_values() {
    let (_, m) = model(Resolution::COARSE, 0.1, 0.1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let v: Vec<f64> = (0..m.n_states()).map(|_| rng.random::<f64>()).collect();
    let (mut sc, mut tr, mut acts) = (ModelScratch::default(), Default::default(), Vec::new());
    let mut checked = 0;
    while checked < 3000 {
        let st = rng.random_range(0..m.n_states());
        if m.terminal_value(st).is_some() {
            continue;
        }
        m.acts(st, &v, &mut sc, &mut acts);
        m.transitions(st, &mut sc, &mut tr);
        let tr: &safeturn::checker::sound::Transitions = &tr;
        assert_eq!(tr.acts.len(), acts.len());
        let mut from = 0;
        for (a, (&(end, collided, terms), act)) in tr.acts.iter().zip(&acts).enumerate() {
            let (mut r, mut mass, mut p) = (0.0, collided, 0.0);
            for &(t, w) in &tr.succ[from..end] {
                if t == st {
                    p += w;
                } else {
                    r += w * v[t];
                    mass += w;
                }
            }
            from = end;
            let close = |x: f64, y: f64| (x - y).abs() <= 1e-12 * (1.0 + y.abs());
            assert!(
                close(r, act.r) && close(mass, act.m) && close(p, act.p),
                "state {st} action {a}: ({r}, {mass}, {p}) against ({}, {}, {})",
                act.r,
                act.m,
                act.p
            );
            assert!(
                close(mass + p, 1.0),
                "state {st} action {a}: mass {}",
                mass + p
            );
            assert!(
                terms >= act.terms,
                "state {st} action {a}: {terms} < {}",
                act.terms
            );
        }
        checked += 1;
    }
}

#[test]
fn a_car_standing_within_the_noise_past_its_wait_point_is_taken_to_wait_there() {
    // Scenario e's gridlock: the ego stands in the junction, an eastbound car waits for it at
    // its wait point (44.4 m). Observed 0.2 m further on (within the sensor's σ), interpolation
    // between the wait node and the next (where a car no longer waits and drives into the
    // ego) would weigh the noise as a collision; the shield takes it at its wait point.
    use safeturn::belief::{Belief, Qmdp, STANDING_SPEED};
    let map = Map::load_default().unwrap();
    let t = paper_table();
    let we = map.route_by_id("WE").unwrap();
    let car = |s: f64, speed: f64| {
        let (pos, heading) = map.routes[we].pose(s);
        Car {
            id: 3,
            pos,
            heading,
            speed,
            route: Some((we, s)),
        }
    };
    let scene = |ego_s: f64, c: Car| Scene {
        step: 0,
        ego: ego(&map, ego_s, 0.0),
        cars: vec![c],
        pedestrians: vec![],
        obstacles: vec![],
    };
    let at_wait = scene(50.38, car(44.4, 0.0));
    let seen = scene(50.38, car(44.6, 0.3));
    let exact = t.ps_scene(&map, &at_wait);
    assert!(exact[3] > 0.99, "waiting car: {exact:?}");
    let raw = t.ps_scene(&map, &seen);
    assert!(raw[3] < 0.9, "the observation as it is: {raw:?}");
    let noisy = |s: Scene| Belief::new(s).with_ped_noise((0.5, 0.0));
    let shielded = t.ps_belief(&map, &noisy(seen.clone()), Qmdp::Presence);
    assert!(
        (shielded[3] - exact[3]).abs() < 1e-9,
        "{shielded:?} / {exact:?}"
    );
    // Not when it moves, nor without noise, nor beyond the noise, nor where it does not wait
    // for the ego (the ego before the junction: the priority car goes).
    let moving = scene(50.38, car(44.9, STANDING_SPEED + 0.5));
    let at = |s: &Scene| noisy(s.clone()).shield_cars(&map, &t.meta.params, &s.cars[0]);
    assert_eq!(at(&moving), moving.cars);
    let perfect = Belief::new(seen.clone());
    assert_eq!(
        perfect.shield_cars(&map, &t.meta.params, &seen.cars[0]),
        seen.cars
    );
    let snapped = at(&seen);
    assert_eq!(snapped.len(), 1);
    assert_eq!(
        (snapped[0].route, snapped[0].speed),
        (Some((we, 44.4)), 0.0)
    );
    // Within the noise of the next stop point too (45.7 m, where it waits while an ES car is in
    // their conflict zone, and from where it goes once that car has left, whatever the ego
    // does): evaluated at both, the worse counts (particle filter, e seed 20261232, episode
    // 7725: a WE car standing at 45.7 m, released, was seen within the noise of 44.4 m and
    // the ego went in front of it).
    let released = scene(43.1, car(45.36, 0.0));
    let both: Vec<f64> = at(&released).iter().map(|c| c.route.unwrap().1).collect();
    assert_eq!(both.len(), 2, "{both:?}");
    assert!(
        (both[0] - 44.4).abs() < 1e-9 && (both[1] - 45.7).abs() < 1e-9,
        "{both:?}"
    );
    let mut go = released.clone();
    go.ego = ego(&map, 43.1, 2.8);
    let worst = t.ps_belief(&map, &noisy(go.clone()), Qmdp::Presence);
    let at_457 = {
        let mut s = go.clone();
        s.cars[0] = car(45.7, 0.0);
        t.ps_scene(&map, &s)
    };
    assert!(
        (worst[3] - at_457[3]).abs() < 1e-9,
        "{worst:?} / {at_457:?}"
    );
    assert!(
        worst[3] < 0.6,
        "going in front of the released car: {worst:?}"
    );
    // A standing car with no stop point within the noise (a queued one): as observed.
    let queued = scene(50.38, car(35.0, 0.0));
    assert_eq!(at(&queued), queued.cars);
}
