//! Belief updaters (issue 7): determinism, model files, occluded entities, false positives, the
//! data set and QMDP over hypotheses.

use std::sync::Arc;

use safeturn::belief::dataset::{self, DataConfig, Episode, Kind};
use safeturn::belief::encode::Variant;
use safeturn::belief::ensemble::EnsembleModel;
use safeturn::belief::train::{TrainConfig, train};
use safeturn::belief::{Belief, BeliefUpdater, PRESENCE_THRESHOLD, UpdaterKind, UpdaterSpec};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::scenario::SensorSpec;
use safeturn::scene::{Car, Scene};
use safeturn::sensor::{Observation, PHANTOM_ID_BASE, ego_front, line_of_sight};

fn map() -> Arc<Map> {
    Arc::new(Map::load_default().expect("committed net loads"))
}

fn models_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/belief")
}

fn committed() -> Arc<EnsembleModel> {
    Arc::new(
        EnsembleModel::load(&models_dir())
            .expect("the committed ensemble in models/belief loads (safeturn train-belief)"),
    )
}

fn tiny_config() -> TrainConfig {
    TrainConfig {
        members: 2,
        trajectories: 6,
        validation: 2,
        hidden: 8,
        dense: 6,
        epochs: 2,
        batch: 2,
        lr: 1e-2,
        seed: 5,
        data: DataConfig {
            trajectories: 6,
            steps: 60,
            seed: 5,
            birth: 0.05,
            sensor: SensorSpec::EVALUATION,
        },
        sensor_name: "evaluation".into(),
        variant: Variant::PerEntity,
        kinds: vec![Kind::Car, Kind::Pedestrian],
    }
}

fn held_out(n: u64, seed: u64) -> Vec<Episode> {
    let cfg = DataConfig {
        trajectories: n as usize,
        steps: 400,
        seed,
        birth: 0.05,
        sensor: SensorSpec::EVALUATION,
    };
    dataset::simulate_many(&map(), &Params::default(), &cfg, 0..n).unwrap()
}

fn spec(kind: UpdaterKind, model: Option<Arc<EnsembleModel>>) -> UpdaterSpec {
    let mut s = UpdaterSpec::from(kind);
    s.ensemble = model;
    s
}

fn run(upd: &mut dyn BeliefUpdater, m: &Map, obs: &[Observation], seed: u64) -> Vec<Belief> {
    upd.reset(seed);
    obs.iter()
        .map(|o| {
            upd.update(m, o);
            upd.belief().clone()
        })
        .collect()
}

#[test]
fn data_set_is_identical_for_any_thread_count() {
    let m = map();
    let cfg = DataConfig {
        trajectories: 6,
        steps: 80,
        ..DataConfig::default()
    };
    let go = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| dataset::simulate_many(&m, &Params::default(), &cfg, 0..6).unwrap())
    };
    let (a, b) = (go(1), go(2));
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.truths, y.truths);
        assert_eq!(x.observations, y.observations);
    }
    // Every variant appears and sequences are as long as the episodes.
    let enc = safeturn::belief::encode::Encoder::new(&m);
    let s = dataset::sequence(&enc, &a[0], dataset::Kind::Car);
    assert_eq!(s.len(), a[0].truths.len());
    assert_eq!(s.inputs.len(), s.len() * safeturn::belief::encode::INPUTS);
}

#[test]
fn training_is_reproducible_and_reloads_bit_identically() {
    let m = map();
    let pb = indicatif::ProgressBar::hidden();
    let (mut a, curve) = train(&m, &Params::default(), &tiny_config(), &pb).unwrap();
    let (b, _) = train(&m, &Params::default(), &tiny_config(), &pb).unwrap();
    assert_eq!(a.car, b.car, "same seed, same weights");
    assert_eq!(curve.len(), 2 * 2 * 2);
    let dir = tempfile::tempdir().unwrap();
    let path = a.save(dir.path()).unwrap();
    let loaded = EnsembleModel::load(dir.path()).unwrap();
    assert_eq!(loaded, a, "bit-identical reload");
    for (x, y) in loaded.car.iter().zip(&a.car) {
        assert!(
            x.params
                .iter()
                .zip(&y.params)
                .all(|(p, q)| p.to_bits() == q.to_bits())
        );
    }
    // Corruption is detected with a clear message.
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let e = EnsembleModel::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("checksum") && e.contains("train-belief"), "{e}");
    std::fs::write(&path, &bytes[..100]).unwrap();
    let e = EnsembleModel::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("truncated") || e.contains("weight bytes"), "{e}");
    std::fs::write(&path, b"hello").unwrap();
    assert!(EnsembleModel::load(dir.path()).is_err());
    let e = EnsembleModel::load(&dir.path().join("missing"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing"), "{e}");
}

#[test]
fn committed_model_reloads_bit_identically() {
    let mut m = (*committed()).clone();
    assert_eq!(m.meta.checksum, m.checksum());
    assert_eq!(m.car.len(), 5);
    assert_eq!(m.ped.len(), 5);
    let dir = tempfile::tempdir().unwrap();
    let p = m.save(dir.path()).unwrap();
    assert_eq!(
        std::fs::read(p).unwrap(),
        std::fs::read(models_dir().join(EnsembleModel::FILE)).unwrap(),
        "saving the loaded model rewrites the committed file byte for byte"
    );
}

#[test]
fn updaters_are_deterministic_given_their_inputs() {
    let m = map();
    let eps = held_out(3, 77);
    let model = committed();
    for kind in [
        UpdaterKind::Previous,
        UpdaterKind::Ensemble,
        UpdaterKind::Particle,
    ] {
        let s = spec(kind, Some(model.clone()));
        for ep in &eps {
            let mut u1 = s.build(&SensorSpec::EVALUATION).unwrap();
            let mut u2 = s.build(&SensorSpec::EVALUATION).unwrap();
            let a = run(u1.as_mut(), &m, &ep.observations, 9);
            // The second updater first runs another episode: reset must clear everything.
            run(u2.as_mut(), &m, &eps[0].observations[..50], 3);
            let b = run(u2.as_mut(), &m, &ep.observations, 9);
            assert_eq!(a, b, "{}", kind.name());
        }
    }
}

/// A car that is detected for a while and then disappears behind a building (found in
/// held-out data): its track keeps a presence above the threshold for a while.
#[test]
fn occluded_entity_keeps_its_presence_for_a_while() {
    let m = map();
    let eps = held_out(60, 4242);
    // (episode, step at which the car becomes occluded), the car detected on the 5 steps
    // before and occluded for at least 10 steps after.
    let mut cases = Vec::new();
    for (i, ep) in eps.iter().enumerate() {
        let n = ep.truths.len();
        for t in 6..n.saturating_sub(10) {
            let hidden = |k: usize| {
                let tr = &ep.truths[k];
                tr.cars
                    .first()
                    .is_some_and(|c| !line_of_sight(ego_front(&m, &tr.ego), c.pos, &tr.obstacles))
            };
            let id = ep.truths[t].cars.first().map(|c| c.id);
            let seen = (t - 5..t).all(|k| {
                ep.observations[k]
                    .scene
                    .cars
                    .iter()
                    .any(|c| Some(c.id) == id)
            });
            if seen && (t..t + 10).all(hidden) {
                cases.push((i, t, id.unwrap()));
                break;
            }
        }
    }
    assert!(
        cases.len() >= 3,
        "held-out data have occlusion events: {cases:?}"
    );
    let model = committed();
    for kind in [UpdaterKind::Ensemble, UpdaterKind::Particle] {
        let s = spec(kind, Some(model.clone()));
        let mut kept = 0;
        for &(i, t, id) in &cases {
            let mut u = s.build(&SensorSpec::EVALUATION).unwrap();
            let beliefs = run(u.as_mut(), &m, &eps[i].observations[..t + 5], 1);
            // Five steps (0.5 s) after the car vanished, a car is still believed near it.
            let b = &beliefs[t + 4];
            let truth = eps[i].truths[t + 4].cars[0].pos;
            let near = b
                .most_likely()
                .cars
                .iter()
                .any(|c| (c.pos - truth).norm() < 8.0);
            let track = b.car_tracks().iter().find(|c| c.id == id);
            if near && track.is_none_or(|c| c.presence > PRESENCE_THRESHOLD) {
                kept += 1;
            }
        }
        assert!(
            kept * 4 >= cases.len() * 3,
            "{}: the occluded car was kept in {kept} of {} cases",
            kind.name(),
            cases.len()
        );
    }
}

/// An empty road with one phantom car seen once in plain sight: after a few steps no updater
/// but the pass-through believes in it.
#[test]
fn a_false_positive_seen_once_does_not_survive() {
    let m = map();
    let r = m.ego();
    let s = r.stop_line_s - m.vtypes.ego.length / 2.0;
    let (pos, heading) = r.pose(s);
    let ego = safeturn::scene::EgoState {
        s,
        speed: 0.0,
        pos,
        heading,
    };
    let empty = Observation {
        scene: Scene {
            step: 0,
            ego,
            cars: vec![],
            pedestrians: vec![],
            obstacles: vec![],
        },
    };
    let route = m.car_routes[0];
    let rt = &m.routes[route];
    let (p, h) = rt.pose((rt.window_entry_s + rt.stop_line_s) / 2.0);
    let phantom = Car {
        id: PHANTOM_ID_BASE,
        pos: p,
        heading: h,
        speed: 1.0,
        route: None,
    };
    let mut obs: Vec<Observation> = (0..30)
        .map(|k| {
            let mut o = empty.clone();
            o.scene.step = k;
            o
        })
        .collect();
    obs[10].scene.cars.push(phantom);
    let model = committed();
    for kind in [UpdaterKind::Ensemble, UpdaterKind::Particle] {
        let mut u = spec(kind, Some(model.clone()))
            .build(&SensorSpec::EVALUATION)
            .unwrap();
        let b = run(u.as_mut(), &m, &obs, 1);
        assert!(
            b[10].car_tracks().iter().any(|t| t.id == PHANTOM_ID_BASE),
            "{}: the detection is tracked",
            kind.name()
        );
        if std::env::var_os("BELIEF_DEBUG").is_some() {
            for (k, bk) in b.iter().enumerate() {
                let p = bk
                    .car_tracks()
                    .iter()
                    .find(|t| t.id == PHANTOM_ID_BASE)
                    .map(|t| t.presence);
                eprintln!("{} step {k}: {p:?}", kind.name());
            }
        }
        // Gone within 7 steps (0.7 s): the ensemble drops it after 6, the filter after ~3.
        for (k, bk) in b.iter().enumerate().skip(17) {
            assert!(
                !bk.cars().any(|t| t.id == PHANTOM_ID_BASE),
                "{}: the phantom is still believed at step {k}",
                kind.name()
            );
        }
    }
}

#[test]
fn pass_through_belief_is_the_observation() {
    let m = map();
    let eps = held_out(1, 3);
    let mut u = UpdaterSpec::from(UpdaterKind::Previous)
        .build(&SensorSpec::EVALUATION)
        .unwrap();
    for o in &eps[0].observations {
        u.update(&m, o);
        assert_eq!(u.belief().most_likely(), &o.scene);
        assert_eq!(u.belief().cars().count(), o.scene.cars.len());
    }
}

/// QMDP over a belief: for one certain hypothesis per entity it is the scene decomposition of
/// the observation; repeating hypotheses changes nothing; an extra uncertain car never raises it.
#[test]
fn ps_belief_reduces_to_ps_scene_for_certain_beliefs() {
    use safeturn::belief::Track;
    use safeturn::checker::{CheckerParams, Resolution, build_table};
    let m = map();
    let params = Params::default();
    let checker = CheckerParams {
        res: Resolution::COARSE,
        ..CheckerParams::default()
    };
    let (table, _) = build_table(&m, &params, &checker, false).unwrap();
    let eps = held_out(2, 11);
    let mut checked = 0;
    for ep in &eps {
        for o in ep.observations.iter().step_by(7) {
            let b = Belief::new(o.scene.clone());
            let direct = table.ps_scene(&m, &o.scene);
            assert_eq!(table.ps_belief(&m, &b), direct);
            // Five copies of each hypothesis: the same average.
            let five = |c: &Car| Track {
                id: c.id,
                presence: 1.0,
                hyps: vec![Some(*c); 5],
                observed: true,
            };
            let cars: Vec<_> = o.scene.cars.iter().map(five).collect();
            let peds: Vec<_> = b.pedestrian_tracks().to_vec();
            let b5 = Belief::from_tracks(
                &m,
                o.scene.step,
                o.scene.ego,
                o.scene.obstacles.clone(),
                cars.clone(),
                peds.clone(),
                PRESENCE_THRESHOLD,
            );
            let p5 = table.ps_belief(&m, &b5);
            for a in 0..4 {
                assert!((p5[a] - direct[a]).abs() < 1e-12);
            }
            // One more car, present in 2 of 5 hypotheses at the ego's stop line.
            let r = m.car_routes[0];
            let (pos, heading) = m.routes[r].pose(m.routes[r].stop_line_s - 3.0);
            let extra = Car {
                id: 4_000_000_123,
                pos,
                heading,
                speed: 5.0,
                route: None,
            };
            let mut more = cars;
            more.push(Track {
                id: extra.id,
                presence: 0.4,
                hyps: vec![Some(extra), None, Some(extra), None, None],
                observed: false,
            });
            let bm = Belief::from_tracks(
                &m,
                o.scene.step,
                o.scene.ego,
                o.scene.obstacles.clone(),
                more,
                peds,
                PRESENCE_THRESHOLD,
            );
            let pm = table.ps_belief(&m, &bm);
            for a in 0..4 {
                assert!(pm[a] <= p5[a] + 1e-12);
            }
            checked += 1;
        }
    }
    assert!(checked > 20);
}
