//! Belief updaters (issue 7): determinism, model files, occluded entities, false positives, the
//! data set and QMDP over hypotheses.

use std::sync::Arc;

use safeturn::belief::dataset::{self, DataConfig, Episode, Kind};
use safeturn::belief::encode::Variant;
use safeturn::belief::ensemble::EnsembleModel;
use safeturn::belief::train::{TrainConfig, train};
use safeturn::belief::{Belief, BeliefUpdater, PRESENCE_THRESHOLD, Qmdp, UpdaterKind, UpdaterSpec};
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

/// The checker's table at the coarse resolution (seconds to build).
fn coarse_table(m: &Map, params: &Params) -> safeturn::checker::PsTable {
    use safeturn::checker::{CheckerParams, Resolution, build_table};
    let checker = CheckerParams {
        res: Resolution::COARSE,
        ..CheckerParams::default()
    };
    build_table(m, params, &checker, false).unwrap().0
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

/// The joint encoding is the per-entity encodings side by side: ego, car slot, pedestrian
/// slot, obstacle (21 inputs); car block then pedestrian block (12 outputs), masked per slot.
#[test]
fn joint_sequence_layout_matches_the_per_entity_ones() {
    use safeturn::belief::encode::{JOINT_INPUTS, JOINT_OUTPUTS};
    let m = map();
    let eps = held_out(4, 31);
    let enc = safeturn::belief::encode::Encoder::new(&m);
    let mut some_car = false;
    let mut some_ped = false;
    for ep in &eps {
        let car = dataset::sequence(&enc, ep, Kind::Car);
        let ped = dataset::sequence(&enc, ep, Kind::Pedestrian);
        let j = dataset::sequence_slots(&enc, ep, &[Kind::Car, Kind::Pedestrian]);
        let n = ep.truths.len();
        assert_eq!((j.len(), j.slots), (n, 2));
        assert_eq!(j.inputs.len(), n * JOINT_INPUTS);
        assert_eq!(j.targets.len(), n * JOINT_OUTPUTS);
        for t in 0..n {
            let x = &j.inputs[t * 21..(t + 1) * 21];
            let xc = &car.inputs[t * 15..(t + 1) * 15];
            let xp = &ped.inputs[t * 15..(t + 1) * 15];
            assert_eq!(&x[0..11], &xc[0..11], "ego + car slot");
            assert_eq!(&x[11..17], &xp[5..11], "pedestrian slot");
            assert_eq!(&x[17..21], &xc[11..15], "obstacle");
            let y = &j.targets[t * 12..(t + 1) * 12];
            assert_eq!(&y[0..6], &car.targets[t * 6..(t + 1) * 6]);
            assert_eq!(&y[6..12], &ped.targets[t * 6..(t + 1) * 6]);
            assert_eq!(j.present[2 * t], car.present[t]);
            assert_eq!(j.present[2 * t + 1], ped.present[t]);
            some_car |= car.present[t];
            some_ped |= ped.present[t];
        }
    }
    assert!(some_car && some_ped);
}

/// A joint model trains reproducibly, reloads bit-identically with its variant in the header,
/// runs as the joint updater, and is refused where per-entity trackers are needed (and the
/// reverse), with a message that says which model is needed.
#[test]
fn joint_model_trains_reloads_and_is_checked_by_variant() {
    use safeturn::belief::ensemble::JointUpdater;
    let m = map();
    let pb = indicatif::ProgressBar::hidden();
    let cfg = TrainConfig {
        variant: Variant::Joint,
        ..tiny_config()
    };
    let (mut a, curve) = train(&m, &Params::default(), &cfg, &pb).unwrap();
    let (b, _) = train(&m, &Params::default(), &cfg, &pb).unwrap();
    assert_eq!(a.joint, b.joint, "same seed, same weights");
    assert!(a.car.is_empty() && a.ped.is_empty());
    assert_eq!(a.joint.len(), 2);
    assert_eq!((a.meta.shape.inputs, a.meta.shape.outputs), (21, 12));
    assert_eq!(curve.len(), 2 * 2);
    assert!(curve.iter().all(|p| p.kind == "joint"));
    let dir = tempfile::tempdir().unwrap();
    let path = a.save(dir.path()).unwrap();
    assert_eq!(a.meta.version, 2);
    let loaded = EnsembleModel::load_variant(dir.path(), Variant::Joint).unwrap();
    assert_eq!(loaded, a, "bit-identical reload");
    assert!(loaded.same_weights(&a));
    // A joint file is not a per-entity updater ...
    let e = UpdaterSpec::load(UpdaterKind::Ensemble, dir.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("joint") && e.contains("per-entity"), "{e}");
    // ... and a per-entity file is not a joint model.
    let e = EnsembleModel::load_variant(&models_dir(), Variant::Joint)
        .unwrap_err()
        .to_string();
    assert!(e.contains("per-entity") && e.contains("--joint"), "{e}");
    let e = JointUpdater::new(committed()).err().unwrap().to_string();
    assert!(e.contains("joint"), "{e}");
    let e = spec(UpdaterKind::Ensemble, Some(Arc::new(a.clone())))
        .build(&SensorSpec::EVALUATION)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("per-entity") && e.contains("joint model"), "{e}");
    // The joint updater: one car and one pedestrian track every step, deterministic.
    let model = Arc::new(loaded);
    let ep = &held_out(1, 78)[0];
    let mut u1 = JointUpdater::new(model.clone()).unwrap();
    let mut u2 = JointUpdater::new(model).unwrap();
    let x = run(&mut u1, &m, &ep.observations, 1);
    run(&mut u2, &m, &held_out(1, 79)[0].observations, 1);
    let y = run(&mut u2, &m, &ep.observations, 1);
    assert_eq!(x, y, "reset clears the joint updater");
    for bel in &x {
        assert_eq!(bel.car_tracks().len(), 1);
        assert_eq!(bel.pedestrian_tracks().len(), 1);
        assert_eq!(bel.car_tracks()[0].hyps.len(), 2);
    }
    // Corrupting the weights is still caught.
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let e = EnsembleModel::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("checksum"), "{e}");
}

/// Rewrites a model file with another version number and header.
fn rewrite(path: &std::path::Path, version: u32, edit: impl Fn(&str) -> String) {
    let bytes = std::fs::read(path).unwrap();
    let hlen = u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize;
    let header = edit(std::str::from_utf8(&bytes[20..20 + hlen]).unwrap());
    let mut out = bytes[0..8].to_vec();
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&bytes[20 + hlen..]);
    std::fs::write(path, out).unwrap();
}

/// Header variant validation: a version-1 file is per-entity (old files load unchanged), and a
/// header whose variant, version or shapes disagree gives an error, not a panic.
#[test]
fn header_variant_is_validated() {
    let mut m = (*committed()).clone();
    assert_eq!(
        m.meta.variant,
        Variant::PerEntity,
        "version-1 file: per-entity"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = m.save(dir.path()).unwrap();
    let load = || {
        EnsembleModel::load(dir.path())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let joint = |h: &str| h.replace(r#""checksum""#, r#""variant":"joint","checksum""#);
    // Version 1 with a variant field: inconsistent.
    rewrite(&path, 1, joint);
    let e = load();
    assert!(
        e.contains("variant joint") && e.contains("train-belief"),
        "{e}"
    );
    // Version 2, joint, but per-entity shapes (a per-entity file relabelled).
    m.save(dir.path()).unwrap();
    rewrite(&path, 2, |h| {
        joint(&h.replace(r#""version":1"#, r#""version":2"#))
    });
    let e = load();
    assert!(e.contains("joint networks have 15 inputs"), "{e}");
    // An unknown variant.
    m.save(dir.path()).unwrap();
    rewrite(&path, 2, |h| {
        h.replace(r#""version":1"#, r#""version":2"#)
            .replace(r#""checksum""#, r#""variant":"bogus","checksum""#)
    });
    let e = load();
    assert!(e.contains("bad header") && e.contains("bogus"), "{e}");
    // A future version.
    m.save(dir.path()).unwrap();
    rewrite(&path, 3, |h| h.to_string());
    let e = load();
    assert!(e.contains("format version 3"), "{e}");
    // Untouched, it loads again.
    m.save(dir.path()).unwrap();
    assert_eq!(EnsembleModel::load(dir.path()).unwrap(), m);
}

/// One car member trained alone (`--kinds car --members 1`) is member 0 of a full run; such a
/// file loads for study but is refused as the updater.
#[test]
fn one_kind_member_equals_member_zero_of_a_full_run() {
    let m = map();
    let pb = indicatif::ProgressBar::hidden();
    let (full, _) = train(&m, &Params::default(), &tiny_config(), &pb).unwrap();
    let cfg = TrainConfig {
        members: 1,
        kinds: vec![Kind::Car],
        ..tiny_config()
    };
    let (mut one, _) = train(&m, &Params::default(), &cfg, &pb).unwrap();
    assert_eq!(one.car.len(), 1);
    assert!(one.ped.is_empty());
    assert_eq!(one.car[0], full.car[0]);
    let dir = tempfile::tempdir().unwrap();
    one.save(dir.path()).unwrap();
    let loaded = EnsembleModel::load(dir.path()).unwrap();
    assert_eq!(loaded, one);
    assert_eq!(loaded.meta.version, 2);
    let e = UpdaterSpec::load(UpdaterKind::Ensemble, dir.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("only car networks"), "{e}");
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
    // Cars now wait for an ego on the junction, so they rarely pass behind a building while
    // the ego drives on: 60 episodes held fewer than 3 such events, 240 hold enough.
    let eps = held_out(240, 4242);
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
    let m = map();
    let params = Params::default();
    let table = coarse_table(&m, &params);
    let eps = held_out(2, 11);
    let mut checked = 0;
    for ep in &eps {
        for o in ep.observations.iter().step_by(7) {
            let b = Belief::new(o.scene.clone());
            let direct = table.ps_scene(&m, &o.scene);
            assert_eq!(table.ps_belief(&m, &b, Qmdp::Threshold), direct);
            assert_eq!(table.ps_belief(&m, &b, Qmdp::Presence), direct);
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
            let p5 = table.ps_belief(&m, &b5, Qmdp::Threshold);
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
            let pm = table.ps_belief(&m, &bm, Qmdp::Threshold);
            for a in 0..4 {
                assert!(pm[a] <= p5[a] + 1e-12);
            }
            checked += 1;
        }
    }
    assert!(checked > 20);
}

/// Presence-weighted QMDP: a track below the presence threshold still counts, with its
/// presence as weight; the original's thresholded QMDP ignores it.
#[test]
fn presence_weighted_qmdp_counts_uncertain_tracks() {
    use safeturn::belief::Track;
    let m = map();
    let params = Params::default();
    let table = coarse_table(&m, &params);
    // The ego at its start, moving; a car on a priority route short of the junction.
    let route = &m.routes[m.ego_route];
    let (pos, heading) = route.pose(route.stop_line_s - 6.0);
    let ego = safeturn::scene::EgoState {
        s: route.stop_line_s - 6.0,
        speed: 4.0,
        pos,
        heading,
    };
    let mut found = false;
    for &r in &m.car_routes {
        let (cpos, ch) = m.routes[r].pose(m.routes[r].stop_line_s - 8.0);
        let car = Car {
            id: 7,
            pos: cpos,
            heading: ch,
            speed: 8.0,
            route: None,
        };
        let belief = |presence: f64| {
            Belief::from_tracks(
                &m,
                0,
                ego,
                vec![],
                vec![Track {
                    id: 7,
                    presence,
                    hyps: vec![Some(car); 5],
                    observed: false,
                }],
                vec![],
                PRESENCE_THRESHOLD,
            )
        };
        let empty = belief(0.0);
        let absent = table.ps_belief(&m, &empty, Qmdp::Presence);
        let present = table.ps_belief(&m, &belief(1.0), Qmdp::Presence);
        let faint = belief(0.2);
        assert!(faint.most_likely().cars.is_empty(), "below the threshold");
        let ps = table.ps_belief(&m, &faint, Qmdp::Presence);
        assert_eq!(table.ps_belief(&m, &faint, Qmdp::Threshold), absent);
        for a in 0..4 {
            let expected = absent[a].min(0.2 * present[a] + 0.8 * absent[a]);
            assert!((ps[a] - expected).abs() < 1e-12, "{ps:?} vs {expected}");
        }
        found |= (0..4).any(|a| present[a] < absent[a] - 0.01 && ps[a] < absent[a]);
    }
    assert!(found, "no car route made the faint car matter");
}

/// A road user the ensemble tracks and detects at this step is never a hypothesis that the
/// checker would count as absent (a pedestrian on no crossing, a car on no route) while the
/// detection itself is on one: the LSTMs' first estimates, from a zero state, stray.
#[test]
fn detected_road_users_are_never_stray_ensemble_hypotheses() {
    let m = map();
    let eps = held_out(40, 17);
    let mut u = spec(UpdaterKind::Ensemble, Some(committed()))
        .build(&SensorSpec::EVALUATION)
        .unwrap();
    let mut routes = Vec::new();
    let (mut checked_peds, mut checked_cars) = (0, 0);
    for (i, ep) in eps.iter().enumerate() {
        for b in run(u.as_mut(), &m, &ep.observations, i as u64)
            .iter()
            .zip(&ep.observations)
        {
            let (belief, obs) = b;
            for t in belief.pedestrian_tracks().iter().filter(|t| t.observed) {
                let Some(det) = obs.scene.pedestrians.iter().find(|p| p.id == t.id) else {
                    continue;
                };
                if m.match_crossing(det.pos, det.heading).is_none() {
                    continue;
                }
                for h in t.hyps.iter().flatten() {
                    checked_peds += 1;
                    assert!(
                        h.on.is_some(),
                        "pedestrian {} off every crossing: {h:?}",
                        t.id
                    );
                }
            }
            for t in belief.car_tracks().iter().filter(|t| t.observed) {
                let Some(det) = obs.scene.cars.iter().find(|c| c.id == t.id) else {
                    continue;
                };
                m.match_car_routes(det.pos, det.heading, &mut routes);
                if routes.is_empty() {
                    continue;
                }
                for h in t.hyps.iter().flatten() {
                    checked_cars += 1;
                    m.match_car_routes(h.pos, h.heading, &mut routes);
                    assert!(!routes.is_empty(), "car {} on no route: {h:?}", t.id);
                }
            }
        }
    }
    assert!(
        checked_peds > 1000 && checked_cars > 1000,
        "{checked_peds} {checked_cars}"
    );
}

/// The updaters that form their own belief (the particle filter here) carry the shield's view
/// beside it: the step's detections as the sensor reported them, and the updater's tracks of
/// what it does not detect. An updater that misplaces or fades a car the sensor sees cannot
/// make the shield forget it.
#[test]
fn a_grounded_belief_keeps_what_the_sensor_sees() {
    use safeturn::belief::Track;
    let m = map();
    let eps = held_out(1, 5);
    let mut u = UpdaterSpec::from(UpdaterKind::Particle)
        .build(&SensorSpec::EVALUATION)
        .unwrap();
    let mut hidden_kept = 0;
    for o in &eps[0].observations {
        u.update(&m, o);
        let b = u.belief();
        let view = b.grounding().expect("a particle belief is grounded");
        assert!(view.grounding().is_none());
        // Every detection, where the sensor put it.
        for c in &o.scene.cars {
            let t = view.car_tracks().iter().find(|t| t.id == c.id).unwrap();
            assert!(t.observed && t.hyps == vec![Some(*c)]);
        }
        for p in &o.scene.pedestrians {
            let t = view
                .pedestrian_tracks()
                .iter()
                .find(|t| t.id == p.id)
                .unwrap();
            assert!(t.observed && t.hyps == vec![Some(*p)]);
        }
        // The updater's tracks of what is not detected, and none of those that are.
        for t in b.car_tracks() {
            let kept = view.car_tracks().iter().any(|v| v == t);
            assert_eq!(kept, !t.observed, "track {}", t.id);
            hidden_kept += usize::from(kept);
        }
        assert_eq!(view.most_likely().ego, o.scene.ego);
    }
    assert!(
        hidden_kept > 0,
        "the particle filter's hidden tracks reach the view"
    );
    let mut previous = UpdaterSpec::from(UpdaterKind::Previous)
        .build(&SensorSpec::EVALUATION)
        .unwrap();
    previous.update(&m, &eps[0].observations[0]);
    assert!(
        previous.belief().grounding().is_none(),
        "the observation is its own view"
    );

    let params = Params::default();
    let table = coarse_table(&m, &params);
    let route = &m.routes[m.ego_route];
    let (pos, heading) = route.pose(route.stop_line_s - 6.0);
    let ego = safeturn::scene::EgoState {
        s: route.stop_line_s - 6.0,
        speed: 4.0,
        pos,
        heading,
    };
    let mut found = false;
    for &r in &m.car_routes {
        let (cpos, ch) = m.routes[r].pose(m.routes[r].stop_line_s - 8.0);
        let seen = Car {
            id: 7,
            pos: cpos,
            heading: ch,
            speed: 8.0,
            route: None,
        };
        let observed = Belief::new(safeturn::scene::Scene {
            step: 0,
            ego,
            cars: vec![seen],
            pedestrians: vec![],
            obstacles: vec![],
        });
        // The updater believes the car all but gone.
        let faded = Belief::from_tracks(
            &m,
            0,
            ego,
            vec![],
            vec![Track {
                id: 7,
                presence: 0.05,
                hyps: vec![Some(seen); 5],
                observed: true,
            }],
            vec![],
            PRESENCE_THRESHOLD,
        );
        let alone = table.ps_belief(&m, &faded, Qmdp::Presence);
        let sensor = table.ps_belief(&m, &observed, Qmdp::Presence);
        let grounded = faded.clone().with_grounding(observed);
        assert_eq!(table.ps_belief(&m, &grounded, Qmdp::Presence), sensor);
        found |= (0..4).any(|a| sensor[a] < alone[a] - 0.01);
    }
    assert!(found, "no car route made the faded car matter");
}

/// Safe rule-based in scenario b with the particle filter: its hidden tracks believe in cars
/// behind the building (the shield weighs them), and the rule acts on the detected road users
/// only. Acting on the hidden tracks would hold the rule back.
#[test]
fn the_rule_acts_on_detected_road_users_not_on_hidden_tracks() {
    use safeturn::belief::is_hidden;
    use safeturn::checker::shield::ShieldKind;
    use safeturn::eval::{Controller, run_episode};
    use safeturn::policy::{Policy, RuleBased, SafeRuleBased};
    use safeturn::scene::Outcome;
    use safeturn::sensor::Sensor;
    use safeturn::world::MirrorWorld;
    let m = map();
    let params = Params::default();
    let table = coarse_table(&m, &params);
    let mut policy = SafeRuleBased::new(Arc::new(table), Qmdp::default(), ShieldKind::default());
    let sc = safeturn::scenario::Scenario::get("b").unwrap();
    let mut w = MirrorWorld::new(m.clone(), params, sc.clone());
    let mut sensor = Sensor::new(sc.sensor).unwrap();
    let mut upd = UpdaterSpec::from(UpdaterKind::Particle)
        .build(&sc.sensor)
        .unwrap();
    let rule_on = |scene: &Scene| {
        use safeturn::behavior::{Agent, SceneIndex, driver_accel};
        let idx = SceneIndex::new(&m, scene);
        params.nearest_action(driver_accel(
            &m,
            &params,
            &params.ego,
            scene,
            &idx,
            Agent::Ego,
        ))
    };
    let mut believed = 0;
    for ep in 0..10 {
        let ctl = Controller {
            sensor: &mut sensor,
            updater: upd.as_mut(),
            policy: &mut policy,
        };
        let seed = safeturn::seed::episode_seed(1, "b", ep);
        let (outcome, _) = run_episode(&mut w, ctl, &params, seed, |v| {
            let ml = v.belief.most_likely();
            let detected = v.belief.detected();
            assert!(detected.cars.iter().all(|c| !is_hidden(c.id)));
            assert_eq!(
                detected.cars.len() + ml.cars.iter().filter(|c| is_hidden(c.id)).count(),
                ml.cars.len()
            );
            believed += usize::from(detected.cars.len() < ml.cars.len());
            assert_eq!(RuleBased.act(&m, &params, v.belief), rule_on(&detected));
        })
        .unwrap();
        assert_eq!(outcome, Outcome::Goal, "episode {ep}");
    }
    assert!(
        believed > 0,
        "the hidden tracks enter the most likely scene"
    );

    // As the filter holds a hidden track that stood long out of sight (b, seed 1, episode 4):
    // slow particles 18 m east of the junction. On them the rule would wait for ever.
    let ego = &m.routes[m.ego_route];
    let (pos, heading) = ego.pose(41.0);
    let ego = safeturn::scene::EgoState {
        s: 41.0,
        speed: 0.0,
        pos,
        heading,
    };
    let car_at = |route: &str, id, x: f64, speed: f64| {
        // EW and WE run straight east-west: the point of the route at `x`.
        let r = &m.routes[m.route_by_id(route).expect("route")];
        let (pos, heading) = r.pose(r.path.project(safeturn::geometry::v2(x, 0.0)).s);
        Some(Car {
            id,
            pos,
            heading,
            speed,
            route: None,
        })
    };
    let track = |route: &str, id, presence, hyps: [(f64, f64); 5]| safeturn::belief::Track {
        id,
        presence,
        hyps: hyps.iter().map(|&(x, v)| car_at(route, id, x, v)).collect(),
        observed: false,
    };
    let east = safeturn::belief::particle::HIDDEN_CAR_ID;
    let hidden = vec![
        track(
            "EW",
            east,
            0.74,
            [
                (18.0, 1.0),
                (17.0, 0.0),
                (19.0, 0.0),
                (17.0, 4.0),
                (27.0, 3.0),
            ],
        ),
        track(
            "WE",
            east + 1,
            0.6,
            [
                (30.0, 1.0),
                (25.0, 1.0),
                (30.0, 0.0),
                (31.0, 0.0),
                (23.0, 0.0),
            ],
        ),
    ];
    let b = Belief::from_tracks(&m, 0, ego, vec![], hidden, vec![], PRESENCE_THRESHOLD);
    assert_eq!(b.most_likely().cars.len(), 2);
    assert!(b.detected().cars.is_empty());
    let empty = Belief::new(b.detected().into_owned());
    assert_eq!(
        RuleBased.act(&m, &params, &b),
        RuleBased.act(&m, &params, &empty)
    );
    assert_eq!(
        rule_on(b.detected().as_ref()),
        RuleBased.act(&m, &params, &b)
    );
    assert!(
        rule_on(b.most_likely()) < RuleBased.act(&m, &params, &empty),
        "on the hidden tracks the rule would wait"
    );
}
