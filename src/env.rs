//! A Gym-style stepping core: one episode driven decision by decision from outside (the Python
//! package in `python/` wraps it as a Gymnasium environment), with the model checker's shield
//! reported as the action mask.
//!
//! The episode mechanism is the evaluator's own: [`eval::begin_episode`] starts the world,
//! sensor and belief updater from the episode seed, and [`eval::perceive`] runs the sensor and
//! the updater before each simulation step, exactly as in [`eval::run_episode`]; only the
//! choice of the action comes from the agent. An optional reference policy (any of the
//! library's policies) is driven alongside as `run_episode` drives it, so an agent that always
//! takes [`IntersectionEnv::reference_action`] replays `safeturn run --seed S --episode K`
//! step for step (tested in `tests/env.rs`).
//!
//! **One call of [`IntersectionEnv::step`] is one decision**: the action is held for
//! `decision_steps` simulation steps of 0.1 s (default: the table's model step, 0.5 s, the
//! hold of the masked policies and the networks' training repeat), or until the episode ends.
//!
//! **The mask** is the masked policies' shield ([`Shield`], budget by default) on P_S of the
//! belief (QMDP over its hypotheses, min over the decomposed scenes: [`PsTable::ps_belief`]),
//! with the road users missed since the last decision recalled ([`Recall`]) and, for a
//! standing ego, at its worst with the previous step's belief ([`SecondLook`]), as
//! `policy::SafeRuleBased` computes it; the episode's first decision allows only waiting (the
//! masked policies' first model step, [`Recall::warm`]). It is advisory: any action is
//! executed, the chosen one is charged to the shield's risk budget, and
//! [`StepInfo::mask_violated`] says whether it was outside the mask.
//!
//! **The observation** is computed from that same belief's most likely scene, with the road
//! users sorted by distance to the ego ([`ObservationKind`]).

use std::path::PathBuf;
use std::sync::Arc;

use crate::belief::{Belief, BeliefUpdater, Qmdp, UpdaterSpec};
use crate::checker::shield::{Shield, ShieldKind};
use crate::checker::{CheckerParams, PsTable, Resolution, SharedTable};
use crate::error::{Error, Result};
use crate::eval;
use crate::map::Map;
use crate::params::Params;
use crate::policy::recall::{Recall, SecondLook};
use crate::policy::{Hold, Policy, PolicyContext, PolicyKind};
use crate::rl::features::{N_FEATURES, features};
use crate::rl::model::QNet;
use crate::scenario::Scenario;
use crate::scene::{Car, Outcome, Pedestrian, Scene};
use crate::sensor::Sensor;
use crate::world::World;

/// The number of discrete ego accelerations (`Params::ego_actions`).
pub const N_ACTIONS: usize = 4;

/// The project directory the library was built from (nets, models, cache, sumo).
pub fn project_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// What the agent observes, from the most likely scene of the belief.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObservationKind {
    /// The Q-network's 12-D canonical features ([`features`]) of the ego, the nearest
    /// perceived car and the nearest perceived pedestrian (absent ones in the fixed off-grid
    /// pose).
    Canonical,
    /// The scene decomposition (paper eq. 4): one 12-D row per (car or absent) ×
    /// (pedestrian or absent) pair over the `cars` nearest cars and the `pedestrians` nearest
    /// pedestrians, in the order of `policy::rl::pairs` (the both-absent pair first), padded
    /// to `(cars + 1) · (pedestrians + 1)` rows with the both-absent pair; a min over the rows
    /// of per-row values is then unchanged by the padding.
    Decomposed { cars: usize, pedestrians: usize },
}

impl ObservationKind {
    pub const VALID: &'static str = "decomposed, canonical";

    pub fn parse(s: &str, cars: usize, pedestrians: usize) -> Result<Self> {
        match s {
            "canonical" => Ok(ObservationKind::Canonical),
            "decomposed" => Ok(ObservationKind::Decomposed { cars, pedestrians }),
            _ => Err(Error::InvalidArgument(format!(
                "unknown observation '{s}'; valid: {}",
                Self::VALID
            ))),
        }
    }

    /// Rows of 12 features.
    pub fn rows(self) -> usize {
        match self {
            ObservationKind::Canonical => 1,
            ObservationKind::Decomposed { cars, pedestrians } => (cars + 1) * (pedestrians + 1),
        }
    }

    /// Floats per observation.
    pub fn len(self) -> usize {
        self.rows() * N_FEATURES
    }

    pub fn is_empty(self) -> bool {
        self.len() == 0
    }

    /// Writes the observation of `scene` into `out` (`self.len()` floats).
    pub fn write(self, map: &Map, scene: &Scene, out: &mut [f32]) {
        let ego = &scene.ego;
        let d2 = |p: crate::geometry::Vec2| (p - ego.pos).norm_squared();
        let mut cars: Vec<&Car> = scene.cars.iter().collect();
        cars.sort_by(|a, b| d2(a.pos).total_cmp(&d2(b.pos)));
        let mut peds: Vec<&Pedestrian> = scene.pedestrians.iter().collect();
        peds.sort_by(|a, b| d2(a.pos).total_cmp(&d2(b.pos)));
        match self {
            ObservationKind::Canonical => {
                out[..N_FEATURES].copy_from_slice(&features(
                    map,
                    ego,
                    cars.first().copied(),
                    peds.first().copied(),
                ));
            }
            ObservationKind::Decomposed {
                cars: nc,
                pedestrians: np,
            } => {
                cars.truncate(nc);
                peds.truncate(np);
                let absent = features(map, ego, None, None);
                let mut rows = out.chunks_exact_mut(N_FEATURES);
                for c in std::iter::once(None).chain(cars.iter().map(|c| Some(*c))) {
                    for p in std::iter::once(None).chain(peds.iter().map(|p| Some(*p))) {
                        let row = rows.next().expect("rows() rows");
                        row.copy_from_slice(&features(map, ego, c, p));
                    }
                }
                for row in rows {
                    row.copy_from_slice(&absent);
                }
            }
        }
    }
}

/// Rewards per decision (the Q-networks' training: +1 goal, −1 collision, 0 otherwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rewards {
    pub goal: f64,
    pub collision: f64,
    /// Added at every decision that does not end the episode at the goal or in a collision.
    pub step: f64,
}

impl Default for Rewards {
    fn default() -> Self {
        Rewards {
            goal: 1.0,
            collision: -1.0,
            step: 0.0,
        }
    }
}

/// Everything an environment is built from (shareable between the copies of a vector env).
#[derive(Clone)]
pub struct EnvSpec {
    pub map: Arc<Map>,
    pub params: Params,
    pub scenario: Scenario,
    pub updater: UpdaterSpec,
    pub table: SharedTable,
    pub shield: ShieldKind,
    pub qmdp: Qmdp,
    /// Simulation steps per decision (at least 1).
    pub decision_steps: u32,
    pub observation: ObservationKind,
    pub rewards: Rewards,
    /// A library policy driven alongside the agent ([`IntersectionEnv::reference_action`]).
    pub reference: Option<(PolicyKind, PolicyContext)>,
}

impl EnvSpec {
    /// Checks the settings; the error says which one is wrong.
    pub fn validate(&self) -> Result<()> {
        if self.decision_steps == 0 {
            return Err(Error::InvalidArgument(
                "decision_steps must be at least 1".into(),
            ));
        }
        for (name, r) in [
            ("goal_reward", self.rewards.goal),
            ("collision_reward", self.rewards.collision),
            ("step_reward", self.rewards.step),
        ] {
            if !r.is_finite() {
                return Err(Error::InvalidArgument(format!("{name} must be finite")));
            }
        }
        if let ObservationKind::Decomposed { cars, pedestrians } = self.observation
            && (cars > 16 || pedestrians > 16)
        {
            return Err(Error::InvalidArgument(
                "the decomposed observation takes at most 16 cars and 16 pedestrians".into(),
            ));
        }
        Ok(())
    }
}

/// The checker's parameters at a named resolution (`paper`, `coarse`, `tiny`).
pub fn checker_params(resolution: &str) -> Result<CheckerParams> {
    let res = Resolution::parse(resolution)?;
    Ok(CheckerParams {
        res,
        ..CheckerParams::default()
    })
}

/// The P_S table at `resolution` from the project's cache (`cache/`, as the command line), built
/// and cached on first use (about 2.5 minutes at the paper's resolution on 2 cores).
pub fn load_table(map: &Map, params: &Params, resolution: &str) -> Result<SharedTable> {
    let checker = checker_params(resolution)?;
    let dir = project_dir().join("cache");
    if !PsTable::cache_path(&dir, map, params, &checker)?.exists() {
        eprintln!(
            "safeturn: building the P_S table at the {resolution} resolution (cached in {} for later runs)",
            dir.display()
        );
    }
    let (t, _) = PsTable::load_or_build(&dir, map, params, &checker, false)?;
    Ok(Arc::new(t))
}

/// The context a reference policy needs: its Q-network from `models/` and the table.
pub fn reference_context(
    kind: PolicyKind,
    table: &SharedTable,
    params: &Params,
    shield: ShieldKind,
    qmdp: Qmdp,
    decision_steps: Option<u32>,
) -> Result<PolicyContext> {
    let mut ctx = PolicyContext {
        qmdp,
        shield,
        decision_steps,
        ..PolicyContext::default()
    };
    if let Some(name) = kind.model_name() {
        let net = Arc::new(QNet::load(
            &project_dir().join("models").join(format!("{name}.json")),
            &params.ego_actions,
        )?);
        match kind {
            PolicyKind::SafeRl => ctx.safe_rl = Some(net),
            _ => ctx.rl = Some(net),
        }
    }
    if kind.needs_table() {
        ctx.table = Some(table.clone());
    }
    Ok(ctx)
}

/// The environment's view of the current decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// The shield's allowed set A_safe at this decision (never empty).
    pub action_mask: [bool; N_ACTIONS],
    /// P_S(s, a) of the belief, per action.
    pub ps: [f64; N_ACTIONS],
    /// Simulation step (0.1 s) of the world.
    pub step: u32,
    pub outcome: Outcome,
    /// Whether the action of the last decision was outside its mask.
    pub mask_violated: bool,
    /// The reference policy's action at this decision (if one is driven alongside).
    pub reference_action: Option<usize>,
}

/// What one decision returns (Gymnasium's 5-tuple without the observation, which is written
/// into a buffer: [`IntersectionEnv::observation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    pub reward: f64,
    /// Goal or collision.
    pub terminated: bool,
    /// Timeout (the world's step limit).
    pub truncated: bool,
    pub info: StepInfo,
}

/// One environment: a world (the mirror or SUMO), the scenario's sensor, a belief updater and
/// the shield.
pub struct IntersectionEnv<W: World> {
    world: W,
    map: Arc<Map>,
    params: Params,
    sensor: Sensor,
    updater: Box<dyn BeliefUpdater>,
    table: SharedTable,
    qmdp: Qmdp,
    shield: Shield,
    recall: Recall,
    /// A standing ego's second look ([`SecondLook`]), and the previous step's belief it gave
    /// for a decision at this step.
    second_look: SecondLook,
    previous: Option<Belief>,
    /// Whether the current decision is the masked policies' first model step ([`Recall::warm`]).
    warming_up: bool,
    decision_steps: u32,
    observation: ObservationKind,
    rewards: Rewards,
    reference: Option<Box<dyn Policy>>,
    reference_action: Option<usize>,
    /// The belief the current decision is taken on (with the recalled road users).
    decision_belief: Option<Belief>,
    ps: [f64; N_ACTIONS],
    mask: [bool; N_ACTIONS],
    mask_violated: bool,
    episode_seed: Option<u64>,
    /// Whether the episode's end has been returned by `step`.
    done: bool,
}

impl<W: World> IntersectionEnv<W> {
    /// An environment on `world` (built for `spec.scenario`).
    pub fn new(world: W, spec: &EnvSpec) -> Result<Self> {
        spec.validate()?;
        let sensor = Sensor::new(spec.scenario.sensor)?;
        let updater = spec.updater.build(&spec.scenario.sensor)?;
        let reference = match &spec.reference {
            Some((kind, ctx)) => Some(kind.build(ctx)?),
            None => None,
        };
        Ok(IntersectionEnv {
            world,
            map: spec.map.clone(),
            params: spec.params,
            sensor,
            updater,
            table: spec.table.clone(),
            qmdp: spec.qmdp,
            shield: Shield::new(spec.shield, spec.table.meta.checker.threshold),
            recall: Recall::new(spec.decision_steps),
            second_look: SecondLook::default(),
            previous: None,
            warming_up: false,
            decision_steps: spec.decision_steps,
            observation: spec.observation,
            rewards: spec.rewards,
            reference,
            reference_action: None,
            decision_belief: None,
            ps: [1.0; N_ACTIONS],
            mask: [true; N_ACTIONS],
            mask_violated: false,
            episode_seed: None,
            done: false,
        })
    }

    /// The default decision period: the table's model step (0.5 s = 5 steps).
    pub fn default_decision_steps(table: &SharedTable) -> u32 {
        Hold::of_table(table)
    }

    pub fn world(&self) -> &W {
        &self.world
    }

    pub fn map(&self) -> &Map {
        &self.map
    }

    pub fn observation_kind(&self) -> ObservationKind {
        self.observation
    }

    pub fn decision_steps(&self) -> u32 {
        self.decision_steps
    }

    /// The seed of the running episode (`seed::episode_seed(run seed, scenario, episode)`).
    pub fn episode_seed(&self) -> Option<u64> {
        self.episode_seed
    }

    /// The belief the current decision is taken on.
    pub fn belief(&self) -> &Belief {
        self.decision_belief
            .as_ref()
            .unwrap_or_else(|| self.updater.belief())
    }

    /// The reference policy's action at the current decision.
    pub fn reference_action(&self) -> Option<usize> {
        self.reference_action
    }

    /// Starts the episode of seed `episode_seed` and prepares its first decision.
    pub fn reset(&mut self, episode_seed: u64) -> Result<StepInfo> {
        self.episode_seed = None;
        eval::begin_episode(
            &mut self.world,
            &mut self.sensor,
            self.updater.as_mut(),
            episode_seed,
        )?;
        if let Some(r) = &mut self.reference {
            r.reset(episode_seed);
        }
        self.shield.reset();
        self.recall.reset();
        self.second_look.reset();
        self.previous = None;
        self.mask_violated = false;
        self.done = false;
        self.episode_seed = Some(episode_seed);
        if !self.world.outcome().is_terminal() {
            self.perceive();
            self.prepare_decision();
        }
        Ok(self.info())
    }

    /// One simulation step's perception, as in `eval::run_episode`: sensor, updater, then the
    /// reference policy and the shield's recall on the new belief.
    fn perceive(&mut self) {
        eval::perceive(&self.world, &mut self.sensor, self.updater.as_mut());
        let belief = self.updater.belief();
        self.recall.update(&self.map, &self.params, belief);
        // As the masked policies do every step: the previous step's belief for a decision
        // now, and this step's kept for the next.
        let standing = belief.most_likely().ego.speed == 0.0;
        let recalled = standing
            .then(|| self.recall.augment(&self.map, self.params.dt, belief))
            .flatten();
        let seen = recalled.as_ref().unwrap_or(belief);
        self.previous = self.second_look.take_previous(seen);
        self.second_look.record(seen);
        self.reference_action = self
            .reference
            .as_mut()
            .map(|r| r.act(&self.map, &self.params, belief));
    }

    /// P_S and the allowed set at a decision step.
    fn prepare_decision(&mut self) {
        let belief = self.updater.belief();
        let recalled = self.recall.augment(&self.map, self.params.dt, belief);
        let b = recalled.as_ref().unwrap_or(belief);
        let mut safety = self.table.safety_belief(&self.map, b, self.qmdp);
        if let Some(p) = &self.previous {
            safety = safety.worst(&self.table.safety_belief(&self.map, p, self.qmdp));
        }
        self.ps = safety.ps;
        let warm_up = self.recall.warm_up_action(&self.params, belief);
        self.warming_up = warm_up.is_some();
        self.mask = match warm_up {
            // The masked policies' first model step: the standing ego stays standing, and
            // nothing is charged to the budget.
            Some(wait) => std::array::from_fn(|a| a == wait),
            None => self.shield.allowed_lex(&safety),
        };
        self.decision_belief = recalled;
    }

    pub fn info(&self) -> StepInfo {
        StepInfo {
            action_mask: self.mask,
            ps: self.ps,
            step: self.world.scene().step,
            outcome: self.world.outcome(),
            mask_violated: self.mask_violated,
            reference_action: self.reference_action,
        }
    }

    /// Writes the current observation into `out` (`observation_kind().len()` floats).
    pub fn observation(&self, out: &mut [f32]) {
        self.observation
            .write(&self.map, self.belief().most_likely(), out);
    }

    /// Takes `action` (an index into `Params::ego_actions`) for one decision.
    pub fn step(&mut self, action: usize) -> Result<StepResult> {
        if action >= N_ACTIONS {
            return Err(Error::InvalidArgument(format!(
                "action {action} is not one of 0..{N_ACTIONS} (accelerations {:?} m/s²)",
                self.params.ego_actions
            )));
        }
        if self.episode_seed.is_none() {
            return Err(Error::InvalidArgument(
                "step() before reset(): call reset() first".into(),
            ));
        }
        if self.done {
            return Err(Error::InvalidArgument(
                "the episode is over (terminated or truncated): call reset()".into(),
            ));
        }
        if !self.world.outcome().is_terminal() {
            self.mask_violated = !self.mask[action];
            if !self.warming_up {
                self.shield.commit(&self.ps, action);
            }
            // Until the next decision the observation is the updater's latest belief.
            self.decision_belief = None;
            let accel = self.params.ego_actions[action];
            for _ in 0..self.decision_steps {
                self.world.step(accel)?;
                if self.world.outcome().is_terminal() {
                    break;
                }
                self.perceive();
            }
            if !self.world.outcome().is_terminal() {
                self.prepare_decision();
            }
        }
        let outcome = self.world.outcome();
        self.done = outcome.is_terminal();
        let reward = match outcome {
            Outcome::Goal => self.rewards.goal,
            Outcome::Collision => self.rewards.collision,
            Outcome::Running | Outcome::Timeout => self.rewards.step,
        };
        Ok(StepResult {
            reward,
            terminated: matches!(outcome, Outcome::Goal | Outcome::Collision),
            truncated: outcome == Outcome::Timeout,
            info: self.info(),
        })
    }
}

/// Many mirror environments stepped together (in parallel with rayon). Environment `i` of
/// `n` plays the episodes `i, i + n, i + 2n, …` of the run seed, so the batch is
/// deterministic for any thread count. A finished environment is reset by the next
/// [`VecEnv::step`], which ignores its action (Gymnasium's next-step autoreset).
pub struct VecEnv<W: World + Send> {
    pub envs: Vec<IntersectionEnv<W>>,
    scenario: &'static str,
    run_seed: u64,
    /// Episodes started per environment.
    started: Vec<u64>,
    needs_reset: Vec<bool>,
}

/// The batch's outputs of one call, one row per environment.
#[derive(Debug, Clone, Default)]
pub struct VecStep {
    pub obs: Vec<f32>,
    pub reward: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub mask: Vec<bool>,
    pub ps: Vec<f64>,
    pub step: Vec<u32>,
    pub outcome: Vec<Outcome>,
    pub episode: Vec<u64>,
    pub mask_violated: Vec<bool>,
}

impl<W: World + Send> VecEnv<W> {
    pub fn new(envs: Vec<IntersectionEnv<W>>, scenario: &'static str) -> Result<Self> {
        if envs.is_empty() {
            return Err(Error::InvalidArgument(
                "a vector environment needs at least one environment".into(),
            ));
        }
        let n = envs.len();
        Ok(VecEnv {
            envs,
            scenario,
            run_seed: 0,
            started: vec![0; n],
            needs_reset: vec![true; n],
        })
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    fn obs_len(&self) -> usize {
        self.envs[0].observation.len()
    }

    /// The episode index environment `i` is playing.
    pub fn episode(&self, i: usize) -> u64 {
        i as u64 + self.envs.len() as u64 * self.started[i].saturating_sub(1)
    }

    /// Resets every environment to the first episodes of `run_seed`.
    pub fn reset(&mut self, run_seed: u64) -> Result<VecStep> {
        self.run_seed = run_seed;
        self.started.iter_mut().for_each(|s| *s = 0);
        self.needs_reset.iter_mut().for_each(|r| *r = true);
        self.step_all(None)
    }

    /// One decision in every environment (`actions[i]` for environment `i`).
    pub fn step(&mut self, actions: &[usize]) -> Result<VecStep> {
        if actions.len() != self.envs.len() {
            return Err(Error::InvalidArgument(format!(
                "{} actions for {} environments",
                actions.len(),
                self.envs.len()
            )));
        }
        if let Some(a) = actions.iter().find(|&&a| a >= N_ACTIONS) {
            return Err(Error::InvalidArgument(format!(
                "action {a} is not one of 0..{N_ACTIONS}"
            )));
        }
        self.step_all(Some(actions))
    }

    fn step_all(&mut self, actions: Option<&[usize]>) -> Result<VecStep> {
        use rayon::prelude::*;
        let n = self.envs.len();
        let k = self.obs_len();
        let mut out = VecStep {
            obs: vec![0.0; n * k],
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            mask: vec![false; n * N_ACTIONS],
            ps: vec![0.0; n * N_ACTIONS],
            step: vec![0; n],
            outcome: vec![Outcome::Running; n],
            episode: vec![0; n],
            mask_violated: vec![false; n],
        };
        let n_envs = n as u64;
        let run_seed = self.run_seed;
        let scenario = self.scenario;
        let rows: Vec<Result<(f64, bool, bool, StepInfo)>> = self
            .envs
            .par_iter_mut()
            .zip(self.started.par_iter_mut())
            .zip(self.needs_reset.par_iter_mut())
            .zip(out.obs.par_chunks_mut(k))
            .enumerate()
            .map(|(i, (((env, started), needs_reset), obs))| {
                let r = if *needs_reset {
                    let episode = i as u64 + n_envs * *started;
                    *started += 1;
                    *needs_reset = false;
                    let info = env.reset(crate::seed::episode_seed(run_seed, scenario, episode))?;
                    (0.0, false, false, info)
                } else {
                    let a = actions.map_or(0, |a| a[i]);
                    let r = env.step(a)?;
                    *needs_reset = r.terminated || r.truncated;
                    (r.reward, r.terminated, r.truncated, r.info)
                };
                env.observation(obs);
                Ok(r)
            })
            .collect();
        for (i, row) in rows.into_iter().enumerate() {
            let (reward, term, trunc, info) = row?;
            out.reward[i] = reward;
            out.terminated[i] = term;
            out.truncated[i] = trunc;
            out.mask[i * N_ACTIONS..(i + 1) * N_ACTIONS].copy_from_slice(&info.action_mask);
            out.ps[i * N_ACTIONS..(i + 1) * N_ACTIONS].copy_from_slice(&info.ps);
            out.step[i] = info.step;
            out.outcome[i] = info.outcome;
            out.mask_violated[i] = info.mask_violated;
            out.episode[i] = self.episode(i);
        }
        Ok(out)
    }
}
