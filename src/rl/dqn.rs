//! Deep Q-learning on the canonical scenario (paper §III-B): double DQN with a target
//! network, experience replay (uniform or prioritized), mean Huber loss, Adam and ε-greedy
//! exploration with a linear schedule. Masked training (safe RL) explores and acts greedily
//! only within A_safe of the P_S table, and bootstraps on the greedy action within A_safe of
//! the next state; plain RL uses no mask.
//!
//! Single-threaded and seeded: the same configuration and seed give bit-identical weights.
//! The periodic evaluation runs the real policy (decomposition, 0.1 s decisions) in parallel;
//! it is itself seeded per episode, so its figures and the kept best model do not depend on
//! the thread count either.

use std::sync::Arc;
use std::time::Instant;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::features::{N_FEATURES, features};
use super::mlp::{BackScratch, Mlp, Q_LAYERS, Tape};
use super::model::QNet;
use super::replay::{PerParams, Replay, Transition};
use crate::belief::UpdaterKind;
use crate::checker::SharedTable;
use crate::checker::shield::{Shield, ShieldKind};
use crate::error::{Error, Result};
use crate::eval::{self, EvalRecord};
use crate::map::Map;
use crate::optim::Adam;
use crate::params::Params;
use crate::policy::rl::masked_argmax;
use crate::policy::{PolicyContext, PolicyKind};
use crate::scenario::Scenario;
use crate::scene::{Outcome, Scene};
use crate::seed::{Stream, episode_seed, rng, splitmix64};
use crate::sensor::Sensor;
use crate::world::{MirrorWorld, World};

/// Training settings (stored in the model file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub masked: bool,
    /// Decisions (environment transitions) to train for.
    pub steps: u64,
    pub seed: u64,
    pub lr: f32,
    pub batch: usize,
    /// Discount per decision.
    pub gamma: f32,
    pub buffer: usize,
    /// Decisions with uniformly random (allowed) actions before learning starts.
    pub train_start: u64,
    /// One gradient step every `train_freq` decisions.
    pub train_freq: u64,
    /// Target network copy period (gradient steps).
    pub target_update: u64,
    pub eps_start: f64,
    pub eps_end: f64,
    /// Fraction of `steps` over which ε decays linearly.
    pub eps_fraction: f64,
    /// Simulator steps (0.1 s) per decision.
    pub action_repeat: u32,
    pub prioritized: Option<PerParams>,
    /// Birth probability of a car and of a pedestrian per 0.1 s step.
    pub birth: f64,
    /// Reward at the goal, and at a collision (−1 for both agents by default: the original's
    /// masked training also had it; the mask prevents most, not all, collisions).
    pub goal_reward: f32,
    pub collision_reward: f32,
    /// Evaluate every this many decisions (and at the end).
    pub eval_every: u64,
    pub eval_episodes: u64,
}

impl TrainConfig {
    pub fn new(masked: bool, steps: u64, seed: u64) -> Self {
        TrainConfig {
            masked,
            steps,
            seed,
            lr: 5e-4,
            batch: 32,
            gamma: 0.95,
            buffer: 400_000,
            train_start: 10_000.min(steps / 10),
            train_freq: 1,
            target_update: 2000,
            eps_start: 1.0,
            eps_end: 0.01,
            eps_fraction: 0.5,
            action_repeat: 5,
            prioritized: None,
            birth: 0.1,
            goal_reward: 1.0,
            collision_reward: -1.0,
            eval_every: (steps / 20).max(1),
            eval_episodes: 200,
        }
    }

    pub fn epsilon(&self, step: u64) -> f64 {
        let span = (self.eps_fraction * self.steps as f64).max(1.0);
        let f = (step as f64 / span).min(1.0);
        self.eps_start + f * (self.eps_end - self.eps_start)
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::InvalidArgument(m.into()));
        if self.steps == 0 {
            return bad("--steps must be at least 1");
        }
        if self.batch == 0 || self.buffer < self.batch {
            return bad("the batch must be at least 1 and the buffer at least one batch");
        }
        if self.action_repeat == 0 || self.train_freq == 0 || self.target_update == 0 {
            return bad("--action-repeat, --train-freq and --target-update must be at least 1");
        }
        if !(self.lr > 0.0 && self.lr.is_finite() && (0.0..=1.0).contains(&self.gamma)) {
            return bad("--lr must be positive and --gamma in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.birth) {
            return bad("--birth must be in [0, 1]");
        }
        Ok(())
    }
}

/// One row of the learning curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub step: u64,
    pub episodes: u64,
    pub epsilon: f64,
    /// Mean Huber loss of the gradient steps since the previous row.
    pub loss: f64,
    /// Training episodes finished since the previous row: goal and collision rates.
    pub train_goal: f64,
    pub train_collision: f64,
    /// Greedy evaluation of the policy (decomposition, 0.1 s decisions) on the canonical
    /// scenario, the same seeded episodes each time.
    pub eval_goal: f64,
    pub eval_collision: f64,
    pub eval_timeout: f64,
    pub eval_steps: f64,
    pub eval_score: f64,
    pub wall_s: f64,
}

/// What a training run returns.
pub struct TrainResult {
    /// The best network by evaluation score.
    pub best: QNet,
    pub best_step: u64,
    /// The network at the end.
    pub last: QNet,
    pub curve: Vec<CurvePoint>,
    pub wall_s: f64,
    pub decisions_per_s: f64,
}

/// The evaluation score: goal rate minus collision rate (the plain agent's reward; for the
/// masked agent collisions should not happen), minus a small time cost that breaks ties.
pub fn score(r: &EvalRecord) -> f64 {
    r.goal_rate - r.collision_rate - 1e-4 * r.steps_all_mean
}

/// The canonical training environment: the mirror with at most one car and one pedestrian,
/// the perfect sensor (cars' routes unknown, as in evaluation), decisions every
/// `action_repeat` steps.
pub struct CanonicalEnv {
    pub world: MirrorWorld,
    sensor: Sensor,
    map: Arc<Map>,
    params: Params,
    table: Option<SharedTable>,
    /// The masked agent's shield (the same rule as in evaluation), and the P_S of the
    /// current state, charged when the action is taken.
    shield: Option<Shield>,
    ps: [f64; 4],
    repeat: u32,
    obs: Scene,
}

impl CanonicalEnv {
    pub fn new(
        map: Arc<Map>,
        params: Params,
        birth: f64,
        repeat: u32,
        table: Option<SharedTable>,
    ) -> Result<Self> {
        let sc = Scenario::canonical(birth);
        let sensor = Sensor::new(sc.sensor)?;
        let shield = table
            .as_ref()
            .map(|t| Shield::new(ShieldKind::default(), t.meta.checker.threshold));
        Ok(CanonicalEnv {
            world: MirrorWorld::new(map.clone(), params, sc),
            sensor,
            map,
            params,
            table,
            shield,
            ps: [1.0; 4],
            repeat,
            obs: crate::belief::Belief::empty().most_likely().clone(),
        })
    }

    pub fn reset(&mut self, seed: u64) -> Result<()> {
        self.world.reset(seed)?;
        self.sensor.reset(seed);
        if let Some(s) = &mut self.shield {
            s.reset();
        }
        self.observe();
        Ok(())
    }

    fn observe(&mut self) {
        self.obs = self.sensor.observe(&self.map, self.world.scene()).scene;
    }

    /// The current 12-D features and the actions the shield allows (call once per decision).
    pub fn state(&mut self) -> ([f32; N_FEATURES], [bool; 4]) {
        let s = &self.obs;
        let x = features(&self.map, &s.ego, s.cars.first(), s.pedestrians.first());
        let mask = match (&self.table, &mut self.shield) {
            (Some(t), Some(sh)) => {
                let safety = t.safety_scene(&self.map, s);
                self.ps = safety.ps;
                sh.allowed_lex(&safety)
            }
            _ => [true; 4],
        };
        (x, mask)
    }

    /// Holds the action for `repeat` steps (or until the episode ends), charging it to the
    /// shield.
    pub fn step(&mut self, action: usize) -> Result<Outcome> {
        if let Some(sh) = &mut self.shield {
            sh.commit(&self.ps, action);
        }
        let accel = self.params.ego_actions[action];
        for _ in 0..self.repeat {
            if self.world.step(accel)?.is_terminal() {
                break;
            }
        }
        self.observe();
        Ok(self.world.outcome())
    }
}

/// Greedy evaluation of a network as the safe-RL (masked) or RL policy on the canonical
/// scenario.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_net(
    map: &Arc<Map>,
    params: &Params,
    net: &QNet,
    table: Option<&SharedTable>,
    masked: bool,
    episodes: u64,
    seed: u64,
    birth: f64,
) -> Result<EvalRecord> {
    let net = Arc::new(net.clone());
    let (kind, ctx) = if masked {
        (
            PolicyKind::SafeRl,
            PolicyContext {
                table: table.cloned(),
                safe_rl: Some(net),
                rl: None,
                ..Default::default()
            },
        )
    } else {
        (
            PolicyKind::Rl,
            PolicyContext {
                table: None,
                safe_rl: None,
                rl: Some(net),
                ..Default::default()
            },
        )
    };
    let sc = Scenario::canonical(birth);
    let (_, rec) = eval::evaluate(
        map,
        params,
        &sc,
        kind,
        &ctx,
        UpdaterKind::Previous,
        episodes,
        seed,
        &indicatif::ProgressBar::hidden(),
    )?;
    Ok(rec)
}

/// The learner: online and target networks, Adam, scratch buffers.
pub struct Learner {
    pub online: Mlp<f32>,
    pub target: Mlp<f32>,
    adam: Adam,
    grad: Vec<f32>,
    tape: Tape<f32>,
    tape2: Tape<f32>,
    tape_t: Tape<f32>,
    back: BackScratch<f32>,
    xs: Vec<f32>,
    xs2: Vec<f32>,
    dout: Vec<f32>,
    td: Vec<f32>,
    pub gamma: f32,
}

impl Learner {
    pub fn new(online: Mlp<f32>, lr: f32, gamma: f32) -> Self {
        let n = online.params.len();
        Learner {
            target: online.clone(),
            online,
            adam: Adam::new(n, lr),
            grad: vec![0.0; n],
            tape: Tape::default(),
            tape2: Tape::default(),
            tape_t: Tape::default(),
            back: BackScratch::default(),
            xs: Vec::new(),
            xs2: Vec::new(),
            dout: Vec::new(),
            td: Vec::new(),
            gamma,
        }
    }

    pub fn sync_target(&mut self) {
        self.target.params.copy_from_slice(&self.online.params);
    }

    /// One double-DQN gradient step on the given transitions with importance weights `w`.
    /// Returns the weighted mean Huber loss; `td` holds the absolute TD errors afterwards.
    pub fn train_batch(&mut self, batch: &[&Transition], w: &[f32]) -> f32 {
        let n = batch.len();
        self.xs.clear();
        self.xs2.clear();
        for t in batch {
            self.xs.extend_from_slice(&t.s);
            self.xs2.extend_from_slice(&t.s2);
        }
        self.online.forward(&self.xs, n, &mut self.tape2);
        // tape2 now holds the online net on s; keep it for the backward pass, evaluate s2.
        std::mem::swap(&mut self.tape, &mut self.tape2);
        self.online.forward(&self.xs2, n, &mut self.tape2);
        self.target.forward(&self.xs2, n, &mut self.tape_t);
        let q = self.tape.acts.last().unwrap();
        let q2 = self.tape2.acts.last().unwrap();
        let qt = self.tape_t.acts.last().unwrap();
        self.dout.clear();
        self.dout.resize(n * 4, 0.0);
        self.td.clear();
        let mut loss = 0.0f32;
        let wsum: f32 = w.iter().sum::<f32>().max(1e-12);
        for (i, t) in batch.iter().enumerate() {
            let y = if t.done {
                t.r
            } else {
                let row: [f32; 4] = q2[4 * i..4 * i + 4].try_into().unwrap();
                let a2 = masked_argmax(&row, &t.mask2);
                t.r + self.gamma * qt[4 * i + a2]
            };
            let d = q[4 * i + t.a as usize] - y;
            self.td.push(d.abs());
            let (l, g) = if d.abs() <= 1.0 {
                (0.5 * d * d, d)
            } else {
                (d.abs() - 0.5, d.signum())
            };
            loss += w[i] * l;
            self.dout[4 * i + t.a as usize] = w[i] * g / wsum;
        }
        self.grad.iter_mut().for_each(|g| *g = 0.0);
        self.online
            .backward(&self.tape, &self.dout, &mut self.grad, &mut self.back);
        self.adam.step(&mut self.online.params, &self.grad);
        loss / wsum
    }

    pub fn td_abs(&self) -> &[f32] {
        &self.td
    }
}

/// Trains a Q-network. `table` is required for masked training. `on_progress(step, point)`
/// is called after every decision with the last curve point when one was just added.
pub fn train(
    map: &Arc<Map>,
    params: &Params,
    table: Option<SharedTable>,
    cfg: &TrainConfig,
    mut on_progress: impl FnMut(u64, Option<&CurvePoint>),
) -> Result<TrainResult> {
    cfg.validate()?;
    if cfg.masked && table.is_none() {
        return Err(Error::InvalidArgument(
            "masked training needs the P_S table".into(),
        ));
    }
    let start = Instant::now();
    let env_table = if cfg.masked { table.clone() } else { None };
    let mut env = CanonicalEnv::new(
        map.clone(),
        *params,
        cfg.birth,
        cfg.action_repeat,
        env_table,
    )?;
    let mut rng: ChaCha8Rng = rng(splitmix64(cfg.seed ^ 0x7261_696e), Stream::Policy);
    let init = Mlp::<f32>::init(&Q_LAYERS, || rng.random::<f64>());
    let mut learner = Learner::new(init, cfg.lr, cfg.gamma);
    let mut replay = Replay::new(cfg.buffer, cfg.prioritized);
    let training = serde_json::to_value(cfg).map_err(|e| Error::Other(e.to_string()))?;
    let mk = |m: &Mlp<f32>| QNet::new(m.clone(), cfg.masked, params.ego_actions, training.clone());

    let eval_seed = splitmix64(cfg.seed ^ 0x6576_616c);
    let mut curve = Vec::new();
    let mut best: Option<(f64, u64, Mlp<f32>)> = None;
    let (mut loss_sum, mut loss_n) = (0.0f64, 0u64);
    let (mut ep_goal, mut ep_coll, mut ep_n) = (0u64, 0u64, 0u64);
    let mut episodes = 0u64;
    let mut grad_steps = 0u64;
    let (mut idx, mut w) = (Vec::new(), Vec::new());

    env.reset(episode_seed(cfg.seed, "canonical-train", episodes))?;
    let (mut x, mut mask) = env.state();
    for step in 1..=cfg.steps {
        let eps = cfg.epsilon(step);
        let random = step <= cfg.train_start || rng.random::<f64>() < eps;
        let a = if random {
            let allowed: Vec<usize> = (0..4).filter(|&a| mask[a]).collect();
            allowed[rng.random_range(0..allowed.len())]
        } else {
            masked_argmax(&q_of(&learner.online, &x), &mask)
        };
        let outcome = env.step(a)?;
        let (x2, mask2) = env.state();
        let r = match outcome {
            Outcome::Goal => cfg.goal_reward,
            Outcome::Collision => cfg.collision_reward,
            _ => 0.0,
        };
        let done = matches!(outcome, Outcome::Goal | Outcome::Collision);
        replay.push(Transition {
            s: x,
            a: a as u8,
            r,
            s2: x2,
            done,
            mask2,
        });
        if outcome.is_terminal() {
            episodes += 1;
            ep_n += 1;
            ep_goal += u64::from(outcome == Outcome::Goal);
            ep_coll += u64::from(outcome == Outcome::Collision);
            env.reset(episode_seed(cfg.seed, "canonical-train", episodes))?;
            (x, mask) = env.state();
        } else {
            (x, mask) = (x2, mask2);
        }

        if step > cfg.train_start
            && step.is_multiple_of(cfg.train_freq)
            && replay.len() >= cfg.batch
        {
            replay.sample(cfg.batch, &mut rng, &mut idx, &mut w);
            let batch: Vec<&Transition> = idx.iter().map(|&i| replay.get(i)).collect();
            let l = learner.train_batch(&batch, &w);
            if cfg.prioritized.is_some() {
                let td = learner.td_abs().to_vec();
                replay.update(&idx, &td);
            }
            loss_sum += f64::from(l);
            loss_n += 1;
            grad_steps += 1;
            if grad_steps.is_multiple_of(cfg.target_update) {
                learner.sync_target();
            }
        }

        let mut point = None;
        if step.is_multiple_of(cfg.eval_every) || step == cfg.steps {
            let net = mk(&learner.online);
            let rec = evaluate_net(
                map,
                params,
                &net,
                table.as_ref(),
                cfg.masked,
                cfg.eval_episodes,
                eval_seed,
                cfg.birth,
            )?;
            let sc = score(&rec);
            if best.as_ref().is_none_or(|(b, _, _)| sc > *b) {
                best = Some((sc, step, learner.online.clone()));
            }
            let epn = ep_n.max(1) as f64;
            curve.push(CurvePoint {
                step,
                episodes,
                epsilon: eps,
                loss: if loss_n > 0 {
                    loss_sum / loss_n as f64
                } else {
                    0.0
                },
                train_goal: ep_goal as f64 / epn,
                train_collision: ep_coll as f64 / epn,
                eval_goal: rec.goal_rate,
                eval_collision: rec.collision_rate,
                eval_timeout: rec.timeout_rate,
                eval_steps: rec.steps_mean,
                eval_score: sc,
                wall_s: start.elapsed().as_secs_f64(),
            });
            (loss_sum, loss_n, ep_goal, ep_coll, ep_n) = (0.0, 0, 0, 0, 0);
            point = curve.last();
        }
        on_progress(step, point);
    }
    let wall_s = start.elapsed().as_secs_f64();
    let (_, best_step, best_mlp) = best.expect("at least one evaluation");
    Ok(TrainResult {
        best: mk(&best_mlp),
        best_step,
        last: mk(&learner.online),
        curve,
        wall_s,
        decisions_per_s: cfg.steps as f64 / wall_s,
    })
}

fn q_of(m: &Mlp<f32>, x: &[f32; N_FEATURES]) -> [f32; 4] {
    let mut out = [0f32; 4];
    m.forward1(x, &mut out);
    out
}
