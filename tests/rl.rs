//! The Q-network, its training and the learned policies: gradient check, learning, model files,
//! the safety mask and the decomposition.

use std::sync::{Arc, OnceLock};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use safeturn::checker::shield::ShieldKind;
use safeturn::checker::shield_pairs;
use safeturn::checker::{CheckerParams, PsTable, Resolution, SharedTable, safe_actions};
use safeturn::eval::{Controller, run_episode};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::rl::{DecomposedQ, fused_q, fused_q_ps, pairs};
use safeturn::policy::{Policy, PolicyContext, PolicyKind, RuleBased};
use safeturn::rl::dqn::{Learner, TrainConfig, train};
use safeturn::rl::features::features;
use safeturn::rl::mlp::{BackScratch, Mlp, Q_LAYERS, Tape};
use safeturn::rl::model::QNet;
use safeturn::rl::replay::Transition;
use safeturn::scenario::Scenario;
use safeturn::scene::{Car, Scene};
use safeturn::sensor::Sensor;
use safeturn::world::MirrorWorld;

fn map() -> Arc<Map> {
    static M: OnceLock<Arc<Map>> = OnceLock::new();
    M.get_or_init(|| Arc::new(Map::load_default().expect("committed net loads")))
        .clone()
}

/// The coarse P_S table (built once per test binary into a temporary directory).
fn table() -> SharedTable {
    static T: OnceLock<SharedTable> = OnceLock::new();
    T.get_or_init(|| {
        let dir = std::env::temp_dir().join("safeturn-rl-tests");
        let checker = CheckerParams {
            res: Resolution::COARSE,
            ..Default::default()
        };
        let (t, _) = PsTable::load_or_build(&dir, &map(), &Params::default(), &checker, false)
            .expect("coarse table");
        Arc::new(t)
    })
    .clone()
}

fn random_net(seed: u64) -> QNet {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let mlp = Mlp::<f32>::init(&Q_LAYERS, || r.random::<f64>());
    QNet::new(
        mlp,
        true,
        Params::default().ego_actions,
        serde_json::json!({"test": true}),
    )
}

#[test]
fn gradients_match_finite_differences_in_f64() {
    let mut r = ChaCha8Rng::seed_from_u64(3);
    let net = Mlp::<f64>::init(&Q_LAYERS, || r.random::<f64>());
    // Non-zero biases so that every unit's pre-activation is generic.
    let mut net = net;
    for p in net.params.iter_mut() {
        *p += 0.05 * (r.random::<f64>() - 0.5);
    }
    let n = 5;
    let x: Vec<f64> = (0..n * 12).map(|_| 2.0 * r.random::<f64>() - 1.0).collect();
    let c: Vec<f64> = (0..n * 4).map(|_| 2.0 * r.random::<f64>() - 1.0).collect();
    // L = Σ c ⊙ out + ½ Σ out² (a non-linear loss of the outputs).
    let loss = |m: &Mlp<f64>| {
        let mut t = Tape::default();
        m.forward(&x, n, &mut t);
        let o = t.acts.last().unwrap();
        o.iter()
            .zip(&c)
            .map(|(o, c)| c * o + 0.5 * o * o)
            .sum::<f64>()
    };
    let mut tape = Tape::default();
    net.forward(&x, n, &mut tape);
    let out = tape.acts.last().unwrap().clone();
    let dout: Vec<f64> = out.iter().zip(&c).map(|(o, c)| c + o).collect();
    let mut grad = vec![0.0; net.params.len()];
    net.backward(&tape, &dout, &mut grad, &mut BackScratch::default());
    // With the activation pattern fixed, the outputs are linear in any single parameter and the
    // loss quadratic, so the central difference is exact up to rounding: a large step keeps
    // rounding small (no unit changes sign within ±h for this seed; checked by the bound).
    let h = 1e-4;
    let mut worst: f64 = 0.0;
    let mut worst_i = 0;
    for (i, &g) in grad.iter().enumerate() {
        let mut m = net.clone();
        m.params[i] += h;
        let lp = loss(&m);
        m.params[i] -= 2.0 * h;
        let lm = loss(&m);
        let fd = (lp - lm) / (2.0 * h);
        // Relative to max(|fd| + |analytic|, 1e-4): gradients near zero are compared absolutely.
        let rel = (fd - g).abs() / (fd.abs() + g.abs()).max(1e-4);
        if rel > worst {
            (worst, worst_i) = (rel, i);
        }
    }
    assert!(
        worst < 1e-6,
        "worst relative error {worst:e} at parameter {worst_i} (analytic {})",
        grad[worst_i]
    );
    // Batch-1 forward agrees with the batched one.
    let mut o1 = [0.0f64; 4];
    net.forward1(&x[..12], &mut o1);
    for a in 0..4 {
        assert!((o1[a] - out[a]).abs() < 1e-12);
    }
}

#[test]
fn learner_fits_terminal_rewards() {
    // Terminal transitions with reward depending on the state and action: the double-DQN
    // target is the reward, so the loss must fall by an order of magnitude.
    let mut r = ChaCha8Rng::seed_from_u64(5);
    let init = Mlp::<f32>::init(&Q_LAYERS, || r.random::<f64>());
    let mut learner = Learner::new(init, 1e-3, 0.95);
    let data: Vec<Transition> = (0..256)
        .map(|_| {
            let mut s = [0f32; 12];
            s.iter_mut()
                .for_each(|v| *v = 2.0 * r.random::<f32>() - 1.0);
            let a = r.random_range(0..4u8);
            let rew = (s[0] * f32::from(a) * 0.5).tanh();
            Transition {
                s,
                a,
                r: rew,
                s2: s,
                done: true,
                mask2: [true; 4],
            }
        })
        .collect();
    let w = vec![1.0f32; 32];
    let mut first = 0.0;
    let mut last = 0.0;
    for it in 0..1500 {
        let batch: Vec<&Transition> = (0..32).map(|_| &data[r.random_range(0..256)]).collect();
        let l = learner.train_batch(&batch, &w);
        if it < 50 {
            first += l / 50.0;
        }
        if it >= 1450 {
            last += l / 50.0;
        }
    }
    assert!(last < first / 10.0, "loss {first} -> {last}");
}

#[test]
fn tiny_training_runs_is_deterministic_and_learns() {
    let map = map();
    let params = Params::default();
    let mut cfg = TrainConfig::new(false, 6000, 11);
    cfg.train_start = 500;
    cfg.eval_every = 3000;
    cfg.eval_episodes = 20;
    cfg.lr = 1e-3;
    let a = train(&map, &params, None, &cfg, |_, _| {}).unwrap();
    // The same run with a one-thread pool for the periodic evaluation: identical weights, curve
    // and kept model.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = one.install(|| train(&map, &params, None, &cfg, |_, _| {}).unwrap());
    assert_eq!(a.best.mlp.params, b.best.mlp.params);
    assert_eq!(
        a.curve
            .iter()
            .map(|p| (p.eval_goal, p.loss))
            .collect::<Vec<_>>(),
        b.curve
            .iter()
            .map(|p| (p.eval_goal, p.loss))
            .collect::<Vec<_>>()
    );
    assert_eq!(
        a.last.mlp.params, b.last.mlp.params,
        "same seed, same weights"
    );
    assert_eq!(a.curve.len(), 2);
    // Learning happened: the weights moved and the TD loss is finite and small.
    let init = {
        let mut c = cfg.clone();
        c.steps = 1;
        c.eval_every = 1;
        c.eval_episodes = 1;
        train(&map, &params, None, &c, |_, _| {}).unwrap().last
    };
    assert_ne!(init.mlp.params, a.last.mlp.params);
    for p in &a.curve {
        assert!(p.loss.is_finite() && p.loss < 1.0, "{p:?}");
    }
    // A different seed gives different weights.
    let mut c2 = cfg.clone();
    c2.seed = 12;
    let d = train(&map, &params, None, &c2, |_, _| {}).unwrap();
    assert_ne!(d.last.mlp.params, a.last.mlp.params);
}

#[test]
fn masked_training_runs_with_the_table() {
    let map = map();
    let params = Params::default();
    let mut cfg = TrainConfig::new(true, 1500, 2);
    cfg.train_start = 200;
    cfg.eval_every = 1500;
    cfg.eval_episodes = 10;
    let res = train(&map, &params, Some(table()), &cfg, |_, _| {}).unwrap();
    assert!(res.best.masked);
    assert_eq!(res.curve.len(), 1);
    // Without a table masked training is refused with a clear error.
    let e = train(&map, &params, None, &cfg, |_, _| {})
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("P_S table"), "{e}");
}

#[test]
fn model_round_trip_is_bit_identical_and_bad_files_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("net.json");
    let net = random_net(9);
    net.save(&path).unwrap();
    let actions = Params::default().ego_actions;
    let back = QNet::load(&path, &actions).unwrap();
    assert_eq!(
        back.mlp
            .params
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>(),
        net.mlp
            .params
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    );
    assert_eq!(back, net);

    let original = net.to_file();
    let check = |f: &safeturn::rl::model::ModelFile, want: &str| {
        let p = dir.path().join("bad.json");
        std::fs::write(&p, serde_json::to_vec(f).unwrap()).unwrap();
        let e = QNet::load(&p, &actions).unwrap_err().to_string();
        assert!(e.contains(want) && e.contains("bad.json"), "{e}");
    };
    let mut f = original.clone();
    f.weights[7] += 0.25;
    check(&f, "checksum");
    let mut f = original.clone();
    f.layers = vec![12, 64, 4];
    check(&f, "layer shapes");
    let mut f = original.clone();
    f.version = 99;
    check(&f, "format version 99");
    let mut f = original.clone();
    f.weights.pop();
    f.checksum = safeturn::rl::model::checksum(&f.weights);
    check(&f, "weights");
    let mut f = original.clone();
    f.actions = vec![-3.0, -1.0, 0.0, 1.0];
    check(&f, "actions");
    let mut f = original.clone();
    f.features_version = 0;
    check(&f, "feature layout");
    // Truncated and non-JSON bytes.
    let p = dir.path().join("trunc.json");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    assert!(
        QNet::load(&p, &actions)
            .unwrap_err()
            .to_string()
            .contains("malformed")
    );
    std::fs::write(&p, b"\x00\x01garbage").unwrap();
    assert!(
        QNet::load(&p, &actions)
            .unwrap_err()
            .to_string()
            .contains("malformed")
    );
    assert!(QNet::load(&dir.path().join("missing.json"), &actions).is_err());
}

/// Beliefs sampled from scenario e (noisy sensor, up to 3 cars and 3 pedestrians) under the
/// rule-based ego.
fn sampled_beliefs(episodes: u64) -> Vec<Scene> {
    let map = map();
    let params = Params::default();
    let sc = Scenario::get("e").unwrap();
    let mut w = MirrorWorld::new(map.clone(), params, sc.clone());
    let mut sensor = Sensor::new(sc.sensor).unwrap();
    let mut upd = safeturn::belief::UpdaterSpec::from(safeturn::belief::UpdaterKind::Previous)
        .build(&sc.sensor)
        .unwrap();
    let mut pol = RuleBased;
    let mut out = Vec::new();
    for ep in 0..episodes {
        let ctl = Controller {
            sensor: &mut sensor,
            updater: upd.as_mut(),
            policy: &mut pol,
        };
        let seed = safeturn::seed::episode_seed(4, "e", ep);
        run_episode(&mut w, ctl, &params, seed, |v| {
            if v.truth.step % 7 == 0 {
                out.push(v.belief.most_likely().clone());
            }
        })
        .unwrap();
    }
    out
}

#[test]
fn safe_rl_acts_only_within_a_safe_and_rl_ignores_the_mask() {
    let map = map();
    let t = table();
    let net = Arc::new(random_net(21));
    let mut safe = DecomposedQ::safe(net.clone(), t.clone(), ShieldKind::Threshold);
    let mut plain = DecomposedQ::plain(net.clone());
    let beliefs = sampled_beliefs(30);
    assert!(beliefs.len() > 200);
    let mut restricted = 0;
    for s in &beliefs {
        // The shield's decomposition of a certain belief: the scene's, except that a kerb
        // pedestrian held by a car on its crossing waits (`Belief::shield_pedestrian`).
        let ps = t
            .safety_belief(
                &map,
                &safeturn::belief::Belief::new(s.clone()),
                safeturn::belief::Qmdp::Presence,
            )
            .ps;
        let scene_ps = t.ps_scene(&map, s);
        assert!(
            (0..4).all(|k| ps[k] >= scene_ps[k] - 1e-12),
            "{ps:?} {scene_ps:?}"
        );
        let lambda = t.meta.checker.threshold;
        let (a, q, fused_ps, m) = safe.decide(&map, s);
        assert_eq!(fused_ps, ps, "fused P_S is the table's decomposition");
        let mask = if ps.iter().any(|&p| p > lambda) {
            safe_actions(&ps, lambda)
        } else {
            // Nothing clears λ: one action, a safest one (`Shield::allowed_lex`).
            let best = ps.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert_eq!(m.iter().filter(|&&x| x).count(), 1, "{m:?}");
            assert!(
                best - ps[m.iter().position(|&x| x).unwrap()] <= 1e-5,
                "{ps:?} {m:?}"
            );
            m
        };
        assert_eq!(m, mask);
        assert!(mask[a], "action {a} outside A_safe {mask:?}");
        assert!(mask.iter().zip(&q).all(|(&ok, &qa)| !ok || qa <= q[a]));
        // Safe RL fuses Q over the shield's pairs, RL over all of them (the two differ only
        // where a car holds a pedestrian at its kerb).
        assert_eq!(q, fused_q_ps(&net, &t, &map, s).0);
        let (b, qb, _, _) = plain.decide(&map, s);
        assert_eq!(qb, fused_q(&net, &map, s));
        assert!((0..4).all(|k| qb[k] <= qb[b]));
        restricted += usize::from(mask.iter().any(|m| !m));
    }
    assert!(
        restricted > 0,
        "the mask never bit on {} beliefs",
        beliefs.len()
    );
}

#[test]
fn adding_entities_never_raises_the_fused_values() {
    let map = map();
    let t = table();
    let net = random_net(5);
    let mut r = ChaCha8Rng::seed_from_u64(8);
    let beliefs = sampled_beliefs(15);
    let mut checked = 0;
    for s in beliefs
        .iter()
        .filter(|s| !s.cars.is_empty() || !s.pedestrians.is_empty())
    {
        let (q_full, ps_full) = fused_q_ps(&net, &t, &map, s);
        // Remove one entity at random: the fused values of the smaller scene are >= the full one.
        let mut smaller = s.clone();
        if !smaller.cars.is_empty() && (smaller.pedestrians.is_empty() || r.random_bool(0.5)) {
            let i = r.random_range(0..smaller.cars.len());
            smaller.cars.remove(i);
        } else {
            let i = r.random_range(0..smaller.pedestrians.len());
            smaller.pedestrians.remove(i);
        }
        let (q_small, ps_small) = fused_q_ps(&net, &t, &map, &smaller);
        // Removing a car that holds a pedestrian at its kerb frees that pedestrian: the one
        // removal that may lower them.
        let freed = shield_pairs(&map, s).len() != pairs(s).count();
        for a in 0..4 {
            assert!(freed || (ps_full[a] <= ps_small[a] && q_full[a] <= q_small[a]));
        }
        if !freed {
            assert_eq!(fused_q(&net, &map, s), q_full);
            checked += 1;
        }
    }
    assert!(checked > 50);
    // The pairs include the absent ones: (n_c + 1)(n_p + 1).
    let s = &beliefs[beliefs.len() / 2];
    assert_eq!(
        pairs(s).count(),
        (s.cars.len() + 1) * (s.pedestrians.len() + 1)
    );
}

#[test]
fn absent_entities_have_the_fixed_encoding() {
    let map = map();
    let s = &sampled_beliefs(1)[0];
    let f = features(&map, &s.ego, None, None);
    assert!((f[4] * 24.0 - (-28.0 - s.ego.pos.x as f32)).abs() < 1e-3);
    assert!((f[5] * 24.0 - (-29.1 - s.ego.pos.y as f32)).abs() < 1e-3);
    assert_eq!(&f[6..8], &[0.0, 0.0]);
    assert_eq!(&f[4..8], &f[8..12]);
    let car = Car {
        id: 1,
        pos: s.ego.pos,
        heading: 0.0,
        speed: 10.0,
        route: None,
    };
    let g = features(&map, &s.ego, Some(&car), None);
    assert_eq!(&g[4..8], &[0.0, 0.0, 0.0, 1.0]);
}

#[test]
fn learned_policies_parse_and_need_their_artefacts() {
    assert_eq!(PolicyKind::parse("safe-rl").unwrap(), PolicyKind::SafeRl);
    assert_eq!(PolicyKind::parse("rl").unwrap().name(), "rl");
    assert!(PolicyKind::SafeRl.needs_table() && !PolicyKind::Rl.needs_table());
    let e = PolicyKind::Rl
        .build(&PolicyContext::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("Q-network"), "{e}");
    let ctx = PolicyContext {
        table: Some(table()),
        safe_rl: Some(Arc::new(random_net(1))),
        rl: Some(Arc::new(random_net(2))),
        ..Default::default()
    };
    let mut p: Box<dyn Policy> = PolicyKind::SafeRl.build(&ctx).unwrap();
    assert_eq!(p.name(), "safe-rl");
    let b = safeturn::belief::Belief::new(sampled_beliefs(1)[3].clone());
    assert!(p.act(&map(), &Params::default(), &b) < 4);
}

#[test]
fn committed_models_load() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let actions = Params::default().ego_actions;
    for (name, masked) in [("safe-rl", true), ("rl", false)] {
        let p = dir.join(format!("{name}.json"));
        if !p.exists() {
            eprintln!("{} not committed yet", p.display());
            continue;
        }
        let net = QNet::load(&p, &actions).unwrap();
        assert_eq!(net.masked, masked, "{name}");
    }
}

/// QMDP for the learned policies: with two hypotheses of one car, the fused Q and P_S are the
/// min of the car-absent value and the average over the hypotheses (paper eq. 4); a certain
/// belief gives the scene decomposition.
#[test]
fn decide_belief_averages_q_and_ps_over_hypotheses() {
    use safeturn::belief::{Belief, PRESENCE_THRESHOLD, Qmdp, Track};
    let map = map();
    let t = table();
    let net = Arc::new(random_net(17));
    let scenes = sampled_beliefs(4);
    let mut checked = 0;
    for s in scenes.iter().filter(|s| s.cars.len() >= 2).step_by(5) {
        let (h1, h2) = (s.cars[0], s.cars[1]);
        let mut ego_only = s.clone();
        ego_only.cars.clear();
        ego_only.pedestrians.clear();
        let track = Track {
            id: 9,
            presence: 1.0,
            hyps: vec![Some(h1), Some(h2)],
            observed: true,
        };
        for qmdp in [Qmdp::Presence, Qmdp::Threshold] {
            let b = Belief::from_tracks(
                &map,
                s.step,
                s.ego,
                s.obstacles.clone(),
                vec![track.clone()],
                vec![],
                PRESENCE_THRESHOLD,
            );
            let mut pol =
                DecomposedQ::safe(net.clone(), t.clone(), ShieldKind::Threshold).with_qmdp(qmdp);
            let (_, q, ps, mask) = pol.decide_belief(&map, &b);
            let f = |c: Option<&Car>| net.q(&features(&map, &s.ego, c, None));
            let p = |c: Option<&Car>| t.ps_pair(&map, &ego_only, c, None);
            let (q0, q1, q2) = (f(None), f(Some(&h1)), f(Some(&h2)));
            let (p0, p1, p2) = (p(None), p(Some(&h1)), p(Some(&h2)));
            for a in 0..4 {
                let qe = f64::from(q0[a]).min((f64::from(q1[a]) + f64::from(q2[a])) / 2.0);
                assert_eq!(q[a], qe as f32);
                assert!((ps[a] - p0[a].min((p1[a] + p2[a]) / 2.0)).abs() < 1e-12);
            }
            assert_eq!(mask, safe_actions(&ps, t.meta.checker.threshold));
            // Grounded: Q and P_S of its shield view (here the scene), not of the belief.
            let view = Belief::new(s.clone());
            let grounded = b.clone().with_grounding(view.clone());
            let mut pol =
                DecomposedQ::safe(net.clone(), t.clone(), ShieldKind::Threshold).with_qmdp(qmdp);
            let (_, gq, gps, _) = pol.decide_belief(&map, &grounded);
            let mut on_view =
                DecomposedQ::safe(net.clone(), t.clone(), ShieldKind::Threshold).with_qmdp(qmdp);
            let (_, vq, vps, _) = on_view.decide_belief(&map, &view);
            assert_eq!((gq, gps), (vq, vps));
            assert_eq!(gps, t.safety_belief(&map, &view, qmdp).ps);
            let plain = |b: &Belief| {
                DecomposedQ::plain(net.clone())
                    .with_qmdp(qmdp)
                    .values(&map, b)
                    .0
            };
            assert_eq!(
                plain(&grounded),
                plain(&view),
                "plain RL reads the view too"
            );
        }
        // A certain belief: the decomposition of its scene (P_S as the shield evaluates that
        // belief: a kerb pedestrian held by a car on its crossing waits).
        let (a, q, ps, _) =
            DecomposedQ::safe(net.clone(), t.clone(), ShieldKind::Threshold).decide(&map, s);
        let (qd, _) = fused_q_ps(&net, &t, &map, s);
        let psd = t
            .safety_belief(&map, &Belief::new(s.clone()), Qmdp::Presence)
            .ps;
        assert_eq!((q, ps), (qd, psd));
        assert!(a < 4);
        checked += 1;
    }
    assert!(checked >= 5, "only {checked} scenes with two cars");
}
