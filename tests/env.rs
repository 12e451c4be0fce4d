//! The Gym-style environment (`safeturn::env`) against the evaluator's episode loop: an agent
//! that always takes the reference policy's action replays `eval::run_episode` (and so
//! `safeturn run --seed S --episode K`) step for step.

use std::sync::{Arc, OnceLock};

use safeturn::belief::{Qmdp, UpdaterKind, UpdaterSpec};
use safeturn::checker::SharedTable;
use safeturn::checker::shield::ShieldKind;
use safeturn::env::{self, EnvSpec, IntersectionEnv, ObservationKind, Rewards, VecEnv};
use safeturn::eval::{self, Controller};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::PolicyKind;
use safeturn::scenario::Scenario;
use safeturn::scene::Outcome;
use safeturn::seed::episode_seed;
use safeturn::sensor::Sensor;
use safeturn::world::{MirrorWorld, World};

fn map() -> Arc<Map> {
    static M: OnceLock<Arc<Map>> = OnceLock::new();
    M.get_or_init(|| Arc::new(Map::load_default().expect("committed net loads")))
        .clone()
}

/// The paper-resolution table from the project cache (as the command line; built once).
fn table() -> SharedTable {
    static T: OnceLock<SharedTable> = OnceLock::new();
    T.get_or_init(|| env::load_table(&map(), &Params::default(), "paper").expect("table"))
        .clone()
}

fn spec(scenario: &str, reference: PolicyKind, decision_steps: u32) -> EnvSpec {
    let params = Params::default();
    let table = table();
    let ctx = env::reference_context(
        reference,
        &table,
        &params,
        ShieldKind::Budget,
        Qmdp::default(),
        None,
    )
    .unwrap();
    EnvSpec {
        map: map(),
        params,
        scenario: Scenario::get(scenario).unwrap(),
        updater: UpdaterSpec::from(UpdaterKind::Previous),
        table,
        shield: ShieldKind::Budget,
        qmdp: Qmdp::default(),
        decision_steps,
        observation: ObservationKind::Decomposed {
            cars: 3,
            pedestrians: 3,
        },
        rewards: Rewards::default(),
        reference: Some((reference, ctx)),
    }
}

/// The ego's (step, s, speed) before every simulation step and the outcome, through
/// `eval::run_episode` with the reference policy itself.
fn run_episode_trace(spec: &EnvSpec, seed: u64) -> (Vec<(u32, f64, f64)>, Outcome, u32) {
    let (kind, ctx) = spec.reference.as_ref().unwrap();
    let mut w = MirrorWorld::new(spec.map.clone(), spec.params, spec.scenario.clone());
    let mut sensor = Sensor::new(spec.scenario.sensor).unwrap();
    let mut upd = spec.updater.build(&spec.scenario.sensor).unwrap();
    let mut pol = kind.build(ctx).unwrap();
    let mut trace = vec![];
    let ctl = Controller {
        sensor: &mut sensor,
        updater: upd.as_mut(),
        policy: pol.as_mut(),
    };
    let (outcome, steps) = eval::run_episode(&mut w, ctl, &spec.params, seed, |v| {
        trace.push((v.truth.step, v.truth.ego.s, v.truth.ego.speed))
    })
    .unwrap();
    (trace, outcome, steps)
}

/// The same through the environment, always taking the reference action.
fn env_trace(
    env: &mut IntersectionEnv<MirrorWorld>,
    seed: u64,
) -> (Vec<(u32, f64, f64)>, Outcome, u32, usize) {
    let mut info = env.reset(seed).unwrap();
    let mut trace = vec![];
    let mut violations = 0;
    loop {
        let s = env.world().scene();
        trace.push((s.step, s.ego.s, s.ego.speed));
        let a = info.reference_action.unwrap();
        if !info.action_mask[a] {
            violations += 1;
        }
        let r = env.step(a).unwrap();
        info = r.info;
        if r.terminated || r.truncated {
            break;
        }
    }
    (
        trace,
        env.world().outcome(),
        env.world().scene().step,
        violations,
    )
}

#[test]
fn the_environment_replays_run_episode_with_the_reference_policy() {
    for (scenario, policy, k) in [
        ("a", PolicyKind::SafeRl, 5),
        ("e", PolicyKind::SafeRl, 5),
        ("e", PolicyKind::SafeRuleBased, 5),
        ("b", PolicyKind::RuleBased, 1),
        ("c", PolicyKind::Rl, 5),
    ] {
        let spec = spec(scenario, policy, k);
        let world = MirrorWorld::new(spec.map.clone(), spec.params, spec.scenario.clone());
        let mut env = IntersectionEnv::new(world, &spec).unwrap();
        let mut outcomes = std::collections::BTreeMap::new();
        for episode in 0..25 {
            let seed = episode_seed(3, scenario, episode);
            let (want, outcome, steps) = run_episode_trace(&spec, seed);
            let (got, env_outcome, env_steps, violations) = env_trace(&mut env, seed);
            assert_eq!(
                (env_outcome, env_steps),
                (outcome, steps),
                "{scenario} {policy:?} {episode}"
            );
            // The environment sees every k-th step of the episode.
            let sampled: Vec<_> = want.iter().copied().filter(|t| t.0 % k == 0).collect();
            assert_eq!(got, sampled, "{scenario} {policy:?} episode {episode}");
            // The masked policies choose within the environment's mask: the same shield.
            if policy.needs_table() {
                assert_eq!(violations, 0, "{scenario} {policy:?} episode {episode}");
            }
            *outcomes.entry(format!("{outcome:?}")).or_insert(0) += 1;
        }
        eprintln!("{scenario} {policy:?}: {outcomes:?}");
    }
}

#[test]
fn errors_are_reported_not_panics() {
    let spec = spec("a", PolicyKind::RuleBased, 5);
    let world = MirrorWorld::new(spec.map.clone(), spec.params, spec.scenario.clone());
    let mut env = IntersectionEnv::new(world, &spec).unwrap();
    let e = env.step(0).unwrap_err().to_string();
    assert!(e.contains("reset"), "{e}");
    env.reset(1).unwrap();
    let e = env.step(4).unwrap_err().to_string();
    assert!(e.contains("action 4"), "{e}");
    loop {
        let r = env.step(3).unwrap();
        if r.terminated || r.truncated {
            break;
        }
    }
    let e = env.step(0).unwrap_err().to_string();
    assert!(e.contains("over"), "{e}");
    let bad = EnvSpec {
        decision_steps: 0,
        ..spec.clone()
    };
    let world = MirrorWorld::new(spec.map.clone(), spec.params, spec.scenario.clone());
    assert!(IntersectionEnv::new(world, &bad).is_err());
}

#[test]
fn the_vector_environment_plays_the_same_episodes_as_single_ones() {
    let spec = EnvSpec {
        reference: None,
        ..spec("e", PolicyKind::RuleBased, 5)
    };
    let n = 4;
    let envs = (0..n)
        .map(|_| {
            let w = MirrorWorld::new(spec.map.clone(), spec.params, spec.scenario.clone());
            IntersectionEnv::new(w, &spec).unwrap()
        })
        .collect();
    let mut venv = VecEnv::new(envs, "e").unwrap();
    let k = spec.observation.len();
    let mut batch = venv.reset(7).unwrap();
    // Single environments on the same episode indices, the same fixed actions.
    let mut single: Vec<IntersectionEnv<MirrorWorld>> = (0..n)
        .map(|_| {
            let w = MirrorWorld::new(spec.map.clone(), spec.params, spec.scenario.clone());
            IntersectionEnv::new(w, &spec).unwrap()
        })
        .collect();
    let mut episode: Vec<u64> = (0..n as u64).collect();
    let mut pending_reset = vec![false; n];
    for (i, e) in single.iter_mut().enumerate() {
        e.reset(episode_seed(7, "e", episode[i])).unwrap();
    }
    let mut obs = vec![0f32; k];
    for t in 0..200 {
        for (i, e) in single.iter_mut().enumerate() {
            e.observation(&mut obs);
            assert_eq!(&batch.obs[i * k..(i + 1) * k], &obs[..], "t {t} env {i}");
            assert_eq!(batch.episode[i], episode[i]);
        }
        let actions: Vec<usize> = (0..n).map(|i| (t + i) % 4).collect();
        batch = venv.step(&actions).unwrap();
        for (i, e) in single.iter_mut().enumerate() {
            if pending_reset[i] {
                episode[i] += n as u64;
                e.reset(episode_seed(7, "e", episode[i])).unwrap();
                pending_reset[i] = false;
                assert_eq!(batch.reward[i], 0.0);
            } else {
                let r = e.step(actions[i]).unwrap();
                assert_eq!(batch.reward[i], r.reward);
                assert_eq!(batch.terminated[i], r.terminated);
                pending_reset[i] = r.terminated || r.truncated;
            }
        }
    }
    assert!(
        episode.iter().any(|&e| e >= n as u64),
        "some episodes ended"
    );
}
