//! Batch evaluation: episodes in parallel, each seeded from (run seed, scenario, episode
//! index), so results are bit-identical for any number of threads.

pub mod episodes;
pub mod metrics;
pub mod shard;

use std::sync::Arc;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::belief::{Belief, BeliefUpdater, UpdaterKind, UpdaterSpec};
use crate::error::{Error, Result};
use crate::map::Map;
use crate::params::Params;
use crate::policy::{Policy, PolicyContext, PolicyKind};
use crate::scenario::Scenario;
use crate::scene::{Outcome, Scene};
use crate::seed::episode_seed;
use crate::sensor::{Observation, Sensor};
use crate::world::{MirrorWorld, World, WorldKind};

pub use metrics::{EpisodeResult, Summary, summarize};

/// One row of the evaluation JSON: a (scenario, policy) pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    pub scenario: String,
    pub policy: String,
    /// The belief updater the policy ran on.
    #[serde(default = "default_updater")]
    pub updater: String,
    pub world: String,
    pub episodes: u64,
    pub seed: u64,
    pub steps_mean: f64,
    pub steps_se: f64,
    pub collision_rate: f64,
    pub collision_se: f64,
    pub collision_upper95: f64,
    pub timeout_rate: f64,
    pub goal_rate: f64,
    pub steps_all_mean: f64,
    pub steps_all_se: f64,
    pub wall_s: f64,
    /// Set on the record of one shard of a run (`eval --shard K/N`), or of a partial merge;
    /// absent on a whole run and on a complete merge.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<shard::ShardTag>,
}

impl EvalRecord {
    /// The record of one (scenario, policy, updater) batch from its summary; shared by the
    /// mirror's evaluator and the SUMO batch runner.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        scenario: &str,
        policy: &str,
        updater: &str,
        world: &str,
        episodes: u64,
        seed: u64,
        s: &Summary,
        wall_s: f64,
    ) -> Self {
        EvalRecord {
            scenario: scenario.to_string(),
            policy: policy.to_string(),
            updater: updater.to_string(),
            world: world.to_string(),
            episodes,
            seed,
            steps_mean: s.steps_mean,
            steps_se: s.steps_se,
            collision_rate: s.collision_rate,
            collision_se: s.collision_se,
            collision_upper95: s.collision_upper95,
            timeout_rate: s.timeout_rate,
            goal_rate: s.goal_rate,
            steps_all_mean: s.steps_all_mean,
            steps_all_se: s.steps_all_se,
            wall_s,
            shard: None,
        }
    }
}

fn default_updater() -> String {
    UpdaterKind::Previous.name().to_string()
}

/// What the controller saw and did at one step.
#[derive(Debug, Clone, Copy)]
pub struct StepView<'a> {
    pub truth: &'a Scene,
    pub observation: &'a Observation,
    pub belief: &'a Belief,
    pub action: usize,
}

/// The controller: sensor, belief updater and policy.
pub struct Controller<'a> {
    pub sensor: &'a mut Sensor,
    pub updater: &'a mut dyn BeliefUpdater,
    pub policy: &'a mut dyn Policy,
}

/// Starts an episode: the world, the sensor and the belief updater from the episode's seed
/// (each draws its own stream of it). Shared by [`run_episode`] and the Gym-style
/// [`crate::env::IntersectionEnv`].
pub fn begin_episode(
    world: &mut dyn World,
    sensor: &mut Sensor,
    updater: &mut dyn BeliefUpdater,
    seed: u64,
) -> Result<()> {
    world.reset(seed)?;
    sensor.reset(seed);
    updater.reset(seed);
    Ok(())
}

/// The controller's perception of the current step: the sensor's observation of the world,
/// folded into the belief (`updater.belief()` afterwards). Shared by [`run_episode`] and
/// [`crate::env::IntersectionEnv`].
pub fn perceive(
    world: &dyn World,
    sensor: &mut Sensor,
    updater: &mut dyn BeliefUpdater,
) -> Observation {
    let observation = sensor.observe(world.map(), world.scene());
    updater.update(world.map(), &observation);
    observation
}

/// Runs one episode to its end: world → sensor → belief updater → policy at every step.
/// `on_step` sees the ground truth, the observation, the belief and the chosen action index
/// before each step.
pub fn run_episode(
    world: &mut dyn World,
    ctl: Controller<'_>,
    params: &Params,
    seed: u64,
    mut on_step: impl FnMut(&StepView<'_>),
) -> Result<(Outcome, u32)> {
    begin_episode(world, ctl.sensor, ctl.updater, seed)?;
    ctl.policy.reset(seed);
    while !world.outcome().is_terminal() {
        let observation = perceive(world, ctl.sensor, ctl.updater);
        let belief = ctl.updater.belief();
        let action = ctl.policy.act(world.map(), params, belief);
        on_step(&StepView {
            truth: world.scene(),
            observation: &observation,
            belief,
            action,
        });
        world.step(params.ego_actions[action])?;
    }
    Ok((world.outcome(), world.scene().step))
}

/// Evaluates one (scenario, policy, updater) triple on the mirror, with the scenario's sensor.
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    map: &Arc<Map>,
    params: &Params,
    scenario: &Scenario,
    policy: PolicyKind,
    ctx: &PolicyContext,
    updater: impl Into<UpdaterSpec>,
    episodes: u64,
    seed: u64,
    progress: &ProgressBar,
) -> Result<(Vec<EpisodeResult>, EvalRecord)> {
    if episodes == 0 {
        return Err(Error::InvalidArgument(
            "--episodes must be at least 1".into(),
        ));
    }
    evaluate_range(
        map,
        params,
        scenario,
        policy,
        ctx,
        updater,
        0..episodes,
        seed,
        progress,
    )
}

/// [`evaluate`] on the episode indices `range` only (one shard of a run): each episode is
/// seeded as in the whole run, and the record counts the range's episodes.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_range(
    map: &Arc<Map>,
    params: &Params,
    scenario: &Scenario,
    policy: PolicyKind,
    ctx: &PolicyContext,
    updater: impl Into<UpdaterSpec>,
    range: std::ops::Range<u64>,
    seed: u64,
    progress: &ProgressBar,
) -> Result<(Vec<EpisodeResult>, EvalRecord)> {
    let updater: UpdaterSpec = updater.into();
    let episodes = range.end - range.start;
    policy.build(ctx)?; // fail early; each worker thread builds its own below
    updater.build(&scenario.sensor)?;
    let sensor = Sensor::new(scenario.sensor)?;
    let start = Instant::now();
    let results: Vec<EpisodeResult> = range
        .into_par_iter()
        .map_init(
            || {
                let pol = policy.build(ctx).expect("policy built above");
                (
                    MirrorWorld::new(map.clone(), *params, scenario.clone()),
                    sensor.clone(),
                    updater
                        .build(&scenario.sensor)
                        .expect("updater built above"),
                    pol,
                )
            },
            |(world, sensor, upd, pol), episode| {
                let s = episode_seed(seed, scenario.name, episode);
                let ctl = Controller {
                    sensor,
                    updater: upd.as_mut(),
                    policy: pol.as_mut(),
                };
                let r = run_episode(world, ctl, params, s, |_| {});
                progress.inc(1);
                r.map(|(outcome, steps)| EpisodeResult {
                    episode,
                    outcome,
                    steps,
                })
            },
        )
        .collect::<Result<_>>()?;
    let s = summarize(&results);
    let record = EvalRecord::new(
        scenario.name,
        policy.name(),
        updater.name(),
        WorldKind::Mirror.name(),
        episodes,
        seed,
        &s,
        start.elapsed().as_secs_f64(),
    );
    Ok((results, record))
}

/// Evaluates every (scenario, policy, updater) triple on the mirror, in that order, each with
/// [`evaluate`] and a progress bar, on `pool`. With `out`, the records are rewritten there
/// after each triple and every episode is appended to [`episodes::episodes_path`] of it
/// (started afresh).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_grid(
    map: &Arc<Map>,
    params: &Params,
    scenarios: &[Scenario],
    policies: &[PolicyKind],
    specs: &[UpdaterSpec],
    ctx: &PolicyContext,
    episodes: u64,
    seed: u64,
    shard: shard::Shard,
    pool: &rayon::ThreadPool,
    out: Option<&std::path::Path>,
) -> Result<Vec<EvalRecord>> {
    shard.check(episodes)?;
    let range = shard.range(episodes);
    let mut records: Vec<EvalRecord> = Vec::new();
    let episodes_file = out.map(episodes::episodes_path);
    if let Some(path) = &episodes_file {
        // A fresh run: the episodes of each record are appended after it.
        crate::io::create_parent(path)?;
        std::fs::File::create(path).map_err(|e| Error::Write {
            path: path.clone(),
            source: e,
        })?;
    }
    for sc in scenarios {
        for &pk in policies {
            for spec in specs {
                let pb = progress_bar(range.end - range.start);
                pb.set_prefix(format!("{} {} {}", sc.name, pk.name(), spec.name()));
                let (results, mut rec) = pool.install(|| {
                    evaluate_range(map, params, sc, pk, ctx, spec, range.clone(), seed, &pb)
                })?;
                rec.shard = shard.tag(episodes);
                pb.finish_and_clear();
                if let Some(path) = &episodes_file {
                    let lines: Vec<episodes::EpisodeRecord> = results
                        .iter()
                        .map(|r| episodes::EpisodeRecord::mirror(&rec, r))
                        .collect();
                    crate::io::append_jsonl(path, &lines)?;
                }
                records.push(rec);
                if let Some(path) = out {
                    crate::io::write_json_atomic(path, &records)?;
                }
            }
        }
    }
    Ok(records)
}

/// Reads an evaluation file (`eval --out`, mirror or SUMO): its records.
pub fn read_records(path: &std::path::Path) -> Result<Vec<EvalRecord>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| {
        Error::InvalidArgument(format!(
            "{} is not an evaluation file (a JSON array written by safeturn eval --out): {e}",
            path.display()
        ))
    })
}

/// The progress bar of an evaluation of `total` episodes (hidden when stderr is no terminal).
pub fn progress_bar(total: u64) -> ProgressBar {
    let pb = ProgressBar::new(total);
    pb.set_style(
        ProgressStyle::with_template("{prefix:>8} [{elapsed_precise}] {wide_bar} {pos}/{len} episodes ({per_sec}, eta {eta})")
            .expect("valid template"),
    );
    pb
}

/// The terminal table of evaluation records.
/// Mirror against SUMO for every (scenario, policy, updater) evaluated in both worlds: steps
/// to the goal (agree within 10 %), collision and timeout rates (agree when their 95 %
/// intervals overlap: ±1.96 se, and [0, Clopper–Pearson bound] for a zero collision rate).
pub fn format_world_comparison(records: &[EvalRecord]) -> String {
    let interval = |p: f64, se: f64, n: u64, ub: Option<f64>| -> (f64, f64) {
        if p == 0.0 {
            (
                0.0,
                ub.unwrap_or_else(|| 1.0 - 0.05f64.powf(1.0 / n.max(1) as f64)),
            )
        } else {
            ((p - 1.96 * se).max(0.0), (p + 1.96 * se).min(1.0))
        }
    };
    let overlap = |a: (f64, f64), b: (f64, f64)| a.0 <= b.1 && b.0 <= a.1;
    let yes = |b: bool| if b { "yes" } else { "NO" };
    let mut out = format!(
        "{:<4} {:<15} {:<9} {:>15} {:>15} {:>7} {:>4} {:>21} {:>4} {:>19} {:>4}\n",
        "scn",
        "policy",
        "updater",
        "steps mirror",
        "steps sumo",
        "diff %",
        "ok",
        "collision % m / s",
        "ok",
        "timeout % m / s",
        "ok"
    );
    for m in records.iter().filter(|r| r.world == "mirror") {
        let Some(s) = records.iter().find(|r| {
            r.world == "sumo"
                && r.scenario == m.scenario
                && r.policy == m.policy
                && r.updater == m.updater
        }) else {
            continue;
        };
        let diff = s.steps_mean / m.steps_mean - 1.0;
        let coll = overlap(
            interval(
                m.collision_rate,
                m.collision_se,
                m.episodes,
                Some(m.collision_upper95),
            ),
            interval(
                s.collision_rate,
                s.collision_se,
                s.episodes,
                Some(s.collision_upper95),
            ),
        );
        let se = |r: &EvalRecord| {
            (r.timeout_rate * (1.0 - r.timeout_rate) / r.episodes.max(1) as f64).sqrt()
        };
        let tout = overlap(
            interval(m.timeout_rate, se(m), m.episodes, None),
            interval(s.timeout_rate, se(s), s.episodes, None),
        );
        out.push_str(&format!(
            "{:<4} {:<15} {:<9} {:>8.1} ± {:<4.1} {:>8.1} ± {:<4.1} {:>+7.1} {:>4} {:>10.3} / {:<8.3} {:>4} {:>9.2} / {:<7.2} {:>4}\n",
            m.scenario,
            m.policy,
            m.updater,
            m.steps_mean,
            m.steps_se,
            s.steps_mean,
            s.steps_se,
            100.0 * diff,
            yes(diff.abs() <= 0.10),
            100.0 * m.collision_rate,
            100.0 * s.collision_rate,
            yes(coll),
            100.0 * m.timeout_rate,
            100.0 * s.timeout_rate,
            yes(tout),
        ));
    }
    out
}

/// The column headers of [`format_table`]. The two "± se" columns are two cells each in
/// [`table_cells`] (value, then standard error).
pub const TABLE_HEADERS: [&str; 12] = [
    "scn",
    "policy",
    "updater",
    "world",
    "episodes",
    "steps to goal",
    "goal %",
    "collision % ± se",
    "ub95 %",
    "timeout %",
    "wall s",
    "steps (all)",
];

/// One record's cells as [`format_table`] prints them (the same precision): scenario, policy,
/// updater, world, episodes, steps to goal, its se, goal %, collision %, its se, ub95 %,
/// timeout %, wall s, steps over all episodes. Other renderings of the table (the report's
/// HTML and markdown) use these cells, so every rendering shows the same numbers.
pub fn table_cells(r: &EvalRecord) -> [String; 14] {
    [
        r.scenario.clone(),
        r.policy.clone(),
        r.updater.clone(),
        r.world.clone(),
        r.episodes.to_string(),
        format!("{:.1}", r.steps_mean),
        format!("{:.1}", r.steps_se),
        format!("{:.2}", 100.0 * r.goal_rate),
        format!("{:.3}", 100.0 * r.collision_rate),
        format!("{:.3}", 100.0 * r.collision_se),
        format!("{:.3}", 100.0 * r.collision_upper95),
        format!("{:.2}", 100.0 * r.timeout_rate),
        format!("{:.1}", r.wall_s),
        format!("{:.1}", r.steps_all_mean),
    ]
}

pub fn format_table(records: &[EvalRecord]) -> String {
    let h = TABLE_HEADERS;
    let mut out = format!(
        "{:<4} {:<15} {:<9} {:<7} {:>8} {:>16} {:>8} {:>18} {:>10} {:>9} {:>8} {:>11}\n",
        h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8], h[9], h[10], h[11]
    );
    for r in records {
        let c = table_cells(r);
        out.push_str(&format!(
            "{:<4} {:<15} {:<9} {:<7} {:>8} {:>9} ± {:<4} {:>8} {:>10} ± {:<5} {:>10} {:>9} {:>8} {:>11}\n",
            c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12], c[13],
        ));
    }
    out
}
