//! Benchmarks: the cost of each part of the pipeline, measured on fixed scenes and returned as
//! typed, serializable reports (`safeturn bench ...` prints them; `--json` writes them, e.g.
//! for the paper's Fig. 6: decision time and belief-update time against the number of cars).
//!
//! - [`decision`]: one policy call with 1 to 10 cars and one pedestrian (with [`network`]).
//! - [`updater`]: one belief update per step with 1 to 10 cars and one pedestrian.
//!
//! The decision and updater reports are also the files `safeturn report` reads for Fig. 6
//! ([`DecisionReport::load`], [`UpdaterReport::load`]; docs/report.md, "Bench JSON").
//! - [`sensor`]: one sensor call on a crowded scene, and the occlusion tests alone.
//! - [`mirror`]: the mirror simulator's episodes/s and entity-steps/s.
//! - [`sumo`]: libsumo's own step against the whole controller loop.
//! - [`check`]: the model checker's build of one table (wall and CPU time, peak memory).

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::belief::{Belief, UpdaterKind, UpdaterSpec};
use crate::error::{Error, Result};
use crate::eval::{self, Controller};
use crate::map::Map;
use crate::obstacles::{Side, building};
use crate::params::Params;
use crate::policy::{PolicyContext, PolicyKind, RuleBased};
use crate::scenario::{Scenario, SensorSpec};
use crate::scene::{Car, EgoState, OnCrossing, Pedestrian, Scene};
use crate::sensor::{self as sensing, Sensor};
use crate::world::sumo::{SumoOptions, SumoWorld};
use crate::world::{MirrorWorld, World};

/// Costs of the hand-written Q-network ([`network`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetworkReport {
    /// One batch-1 forward pass (µs).
    pub forward_us: f64,
    /// One double-DQN training step on a batch of 32 (µs).
    pub train_step_us: f64,
}

/// One (policy, number of cars) cell of [`decision`]. Fields as in docs/report.md, "Bench
/// JSON"; the optional ones may be absent from a file the report reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionRow {
    pub policy: String,
    pub n_cars: u32,
    pub n_pedestrians: u32,
    /// (entity, ego) pairs the decomposition evaluates: (cars + 1) × 2.
    #[serde(default)]
    pub pairs: Option<u32>,
    /// Mean wall time of a call that decides (µs), the figure Fig. 6 plots: the masked
    /// policies and RL hold a decision for several steps and return the held action in the
    /// calls between, which cost next to nothing.
    pub decision_us: f64,
    /// Median of the calls that decide (µs).
    #[serde(default)]
    pub median_us: Option<f64>,
    /// 99th percentile of the calls that decide (µs).
    #[serde(default)]
    pub p99_us: Option<f64>,
    /// Calls that decided, of the bench's `calls`.
    #[serde(default)]
    pub decisions: Option<u64>,
    /// Mean wall time over all calls, held ones included (µs).
    #[serde(default)]
    pub call_us: Option<f64>,
    /// Median over all calls (µs).
    #[serde(default)]
    pub call_median_us: Option<f64>,
    /// 99th percentile over all calls (µs).
    #[serde(default)]
    pub call_p99_us: Option<f64>,
}

/// Decision time per policy call ([`decision`]): what `safeturn bench decision --json FILE`
/// writes and `safeturn report --bench-decision FILE` reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionReport {
    /// Always "decision".
    pub bench: String,
    /// Calls per (policy, number of cars).
    #[serde(default)]
    pub calls: Option<u64>,
    /// Free text (`--note`): the machine, what else ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    #[serde(default)]
    pub network: Option<NetworkReport>,
    pub rows: Vec<DecisionRow>,
}

/// The car counts of the benchmark scenes: 1 to [`MAX_CARS`].
pub const MAX_CARS: usize = 10;

/// Parses a comma-separated list of car counts (`--cars 1,2,4`), each in 1..=[`MAX_CARS`].
pub fn parse_cars(spec: &str) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for part in spec.split(',') {
        let n: usize = part.trim().parse().map_err(|_| {
            Error::InvalidArgument(format!(
                "--cars: '{}' is not a number of cars; give a comma-separated list such as 1,2,4,6,8,10",
                part.trim()
            ))
        })?;
        if !(1..=MAX_CARS).contains(&n) {
            return Err(Error::InvalidArgument(format!(
                "--cars: {n} cars; the benchmark scenes hold 1 to {MAX_CARS}"
            )));
        }
        if out.contains(&n) {
            return Err(Error::InvalidArgument(format!(
                "--cars: {n} is given twice"
            )));
        }
        out.push(n);
    }
    Ok(out)
}

/// A time in µs rounded to the nanosecond, the resolution of [`Instant`].
fn ns(us: f64) -> f64 {
    (us * 1e3).round() / 1e3
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Median and 99th percentile of sorted times.
fn median_p99(sorted: &[f64]) -> (f64, f64) {
    (
        sorted[sorted.len() / 2],
        sorted[(sorted.len() * 99 / 100).min(sorted.len() - 1)],
    )
}

/// Decision time of one policy call (decomposition, P_S lookups, Q evaluations) for each
/// number of cars in `cars` and one pedestrian, `calls` calls each, on this thread; first the
/// network's own costs ([`network`] with at least 1000 calls). Each (policy, cars) starts
/// from a reset policy, so its first call decides; a call counts as deciding when
/// [`crate::policy::Policy::decided`] says so.
pub fn decision(
    map: &Map,
    params: &Params,
    policies: &[PolicyKind],
    ctx: &PolicyContext,
    cars: &[usize],
    calls: u64,
) -> Result<DecisionReport> {
    if calls == 0 {
        return Err(Error::InvalidArgument("--calls must be at least 1".into()));
    }
    if cars.is_empty() {
        return Err(Error::InvalidArgument("--cars: no car count".into()));
    }
    let network = network(calls.max(1000));
    let mut rows = Vec::new();
    for &pk in policies {
        let mut pol = pk.build(ctx)?;
        for &n in cars {
            let belief = Belief::new(decision_scene(map, n));
            let pairs = (n + 1) * 2;
            pol.reset(0);
            let mut times = Vec::with_capacity(calls as usize);
            let mut decided = Vec::with_capacity(calls as usize);
            let mut sink = 0usize;
            for _ in 0..calls {
                let t = Instant::now();
                sink += pol.act(map, params, std::hint::black_box(&belief));
                let us = t.elapsed().as_secs_f64() * 1e6;
                times.push(us);
                if pol.decided() {
                    decided.push(us);
                }
            }
            std::hint::black_box(sink);
            if decided.is_empty() {
                return Err(Error::Other(format!(
                    "bench decision: {} never decided in {calls} calls",
                    pk.name()
                )));
            }
            times.sort_by(f64::total_cmp);
            decided.sort_by(f64::total_cmp);
            let (call_median, call_p99) = median_p99(&times);
            let (median, p99) = median_p99(&decided);
            rows.push(DecisionRow {
                policy: pk.name().to_string(),
                n_cars: n as u32,
                n_pedestrians: 1,
                pairs: Some(pairs as u32),
                decision_us: ns(mean(&decided)),
                median_us: Some(ns(median)),
                p99_us: Some(ns(p99)),
                decisions: Some(decided.len() as u64),
                call_us: Some(ns(mean(&times))),
                call_median_us: Some(ns(call_median)),
                call_p99_us: Some(ns(call_p99)),
            });
        }
    }
    Ok(DecisionReport {
        bench: "decision".into(),
        calls: Some(calls),
        note: None,
        network: Some(network),
        rows,
    })
}

/// The hand-written network's own costs: one batch-1 forward pass (`calls` × 10), and one
/// double-DQN training step on a batch of 32 (`calls`; three batched forwards, backward, Adam).
pub fn network(calls: u64) -> NetworkReport {
    use crate::rl::dqn::Learner;
    use crate::rl::mlp::{Mlp, Q_LAYERS};
    use crate::rl::replay::Transition;
    use rand::{RngExt, SeedableRng};
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mlp = Mlp::<f32>::init(&Q_LAYERS, || r.random::<f64>());
    let x: Vec<[f32; 12]> = (0..64)
        .map(|_| std::array::from_fn(|_| 2.0 * r.random::<f32>() - 1.0))
        .collect();
    let mut out = [0f32; 4];
    let t = Instant::now();
    for i in 0..calls * 10 {
        mlp.forward1(std::hint::black_box(&x[i as usize % 64]), &mut out);
        std::hint::black_box(&out);
    }
    let fwd = t.elapsed().as_secs_f64() * 1e6 / (calls * 10) as f64;
    let data: Vec<Transition> = (0..64)
        .map(|i| Transition {
            s: x[i],
            a: (i % 4) as u8,
            r: 0.0,
            s2: x[(i + 1) % 64],
            done: i % 9 == 0,
            mask2: [true; 4],
        })
        .collect();
    let mut learner = Learner::new(mlp, 1e-4, 0.95);
    let w = vec![1.0f32; 32];
    let t = Instant::now();
    for k in 0..calls {
        let batch: Vec<&Transition> = (0..32).map(|i| &data[(i + k as usize) % 64]).collect();
        std::hint::black_box(learner.train_batch(&batch, &w));
    }
    let step = t.elapsed().as_secs_f64() * 1e6 / calls as f64;
    NetworkReport {
        forward_us: ns(fwd),
        train_step_us: ns(step),
    }
}

/// One (updater, number of cars) cell of [`updater`]. Fields as in docs/report.md, "Bench
/// JSON".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdaterRow {
    pub updater: String,
    pub n_cars: u32,
    pub n_pedestrians: u32,
    /// Mean wall time of one update (µs), the figure Fig. 6 plots.
    pub update_us: f64,
    /// Mean CPU time of this thread per update (µs), where Linux's /proc reports it.
    #[serde(default)]
    pub update_cpu_us: Option<f64>,
    /// Car and pedestrian tracks of the belief per step, on average.
    #[serde(default)]
    pub tracks_per_step: Option<f64>,
}

/// Belief update cost per step ([`updater`]): what `safeturn bench updater --json FILE`
/// writes and `safeturn report --bench-updater FILE` reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdaterReport {
    /// Always "updater".
    pub bench: String,
    /// Steps per episode of the observation stream.
    #[serde(default)]
    pub steps: Option<u32>,
    #[serde(default)]
    pub episodes: Option<u32>,
    /// Buildings of the scene (occluding the sensor).
    #[serde(default)]
    pub buildings: Option<u32>,
    /// Free text (`--note`): the machine, what else ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    pub rows: Vec<UpdaterRow>,
}

/// The observation stream of [`updater`]: `episodes` × `steps` observations of `base` by the
/// evaluation sensor, the cars advancing along their routes at their speed (wrapping back to
/// the window entry), the pedestrians walking their crossings.
fn observation_stream(
    map: &Map,
    params: &Params,
    base: &Scene,
    steps: u32,
    episodes: u32,
) -> Result<Vec<Vec<sensing::Observation>>> {
    let mut sensor = Sensor::new(SensorSpec::EVALUATION)?;
    let mut obs = Vec::new();
    for ep in 0..episodes {
        sensor.reset(u64::from(ep));
        let mut scene = base.clone();
        let mut stream = Vec::new();
        for t in 0..steps {
            scene.step = t;
            stream.push(sensor.observe(map, &scene));
            for c in &mut scene.cars {
                let (r, s) = c.route.expect("bench cars have routes");
                let route = &map.routes[r];
                let mut s = s + c.speed * params.dt;
                if s > route.window_exit_s {
                    s = route.window_entry_s;
                }
                let (p, h) = route.pose(s);
                c.pos = p;
                c.heading = h;
                c.route = Some((r, s));
            }
            for p in &mut scene.pedestrians {
                if let Some(on) = p.on.as_mut() {
                    let len = map.crossings[on.crossing].path.length();
                    on.s = (on.s + on.dir * p.speed * params.dt).rem_euclid(len);
                    let (pos, _) = map.crossings[on.crossing].path.to_world(on.s, on.t);
                    p.pos = pos;
                }
            }
        }
        obs.push(stream);
    }
    Ok(obs)
}

/// Update cost per step on a scene of `n` cars (for each `n` of `cars`, the first `n` of
/// [`crowded_scene`]'s) and 1 pedestrian driving through the junction (both buildings),
/// observed by the evaluation sensor, one thread, for each updater of `kinds` (their models
/// in `models`; `grounded`: with the shield's view, [`crate::belief::Grounded`]). Every updater
/// sees the same observations.
#[allow(clippy::too_many_arguments)]
pub fn updater(
    map: &Arc<Map>,
    params: &Params,
    kinds: &[UpdaterKind],
    models: &Path,
    cars: &[usize],
    steps: u32,
    episodes: u32,
    grounded: bool,
) -> Result<UpdaterReport> {
    if steps == 0 || episodes == 0 {
        return Err(Error::InvalidArgument(
            "--steps and --episodes must be at least 1".into(),
        ));
    }
    if cars.is_empty() {
        return Err(Error::InvalidArgument("--cars: no car count".into()));
    }
    let mut base = crowded_scene(map)?;
    base.pedestrians.truncate(1);
    let mut streams = Vec::new();
    for &n in cars {
        let mut scene = base.clone();
        if n > scene.cars.len() {
            return Err(Error::InvalidArgument(format!(
                "--cars: {n} cars; the benchmark scene holds {}",
                scene.cars.len()
            )));
        }
        scene.cars.truncate(n);
        streams.push((n, observation_stream(map, params, &scene, steps, episodes)?));
    }
    let mut rows = Vec::new();
    for &k in kinds {
        let spec = UpdaterSpec {
            grounded,
            ..UpdaterSpec::load(k, models)?
        };
        let mut upd = spec.build(&SensorSpec::EVALUATION)?;
        // One unmeasured episode first, so the first car count does not pay the warm-up.
        upd.reset(0);
        for o in &streams[0].1[0] {
            upd.update(map, std::hint::black_box(o));
        }
        for (n, obs) in &streams {
            let mut tracks = 0usize;
            let start = Instant::now();
            let cpu0 = thread_cpu_seconds();
            for (ep, stream) in obs.iter().enumerate() {
                upd.reset(ep as u64);
                for o in stream {
                    upd.update(map, std::hint::black_box(o));
                    tracks +=
                        upd.belief().car_tracks().len() + upd.belief().pedestrian_tracks().len();
                }
            }
            let wall = start.elapsed().as_secs_f64();
            let cpu = thread_cpu_seconds().zip(cpu0).map(|(b, a)| b - a);
            let calls = f64::from(steps) * f64::from(episodes);
            rows.push(UpdaterRow {
                updater: spec.name().to_string(),
                n_cars: *n as u32,
                n_pedestrians: base.pedestrians.len() as u32,
                update_us: ns(1e6 * wall / calls),
                update_cpu_us: cpu.map(|c| ns(1e6 * c / calls)),
                tracks_per_step: Some((tracks as f64 / calls * 1e3).round() / 1e3),
            });
        }
    }
    Ok(UpdaterReport {
        bench: "updater".into(),
        steps: Some(steps),
        episodes: Some(episodes),
        buildings: Some(base.obstacles.len() as u32),
        note: None,
        rows,
    })
}

/// Reads a bench file of `kind` ("decision" or "updater"), as `flag` of `safeturn report`.
fn read_bench<T: serde::de::DeserializeOwned>(path: &Path, kind: &str, flag: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let not = |e: &dyn std::fmt::Display| {
        Error::Other(format!(
            "{} is not a `safeturn bench {kind}` file (docs/report.md, \"Bench JSON\"): {e}",
            path.display()
        ))
    };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| not(&e))?;
    match value.get("bench").and_then(|b| b.as_str()) {
        Some(b) if b == kind => {}
        Some(b) => {
            return Err(Error::Other(format!(
                "{}: \"bench\" is \"{b}\"; {flag} reads a \"{kind}\" file (safeturn bench {kind} --json FILE)",
                path.display()
            )));
        }
        None => return Err(not(&"no \"bench\" field")),
    }
    serde_json::from_value(value).map_err(|e| not(&e))
}

/// A bench file's rows: some, with non-negative finite times, one per (name, cars).
fn check_rows<'a>(
    path: &Path,
    rows: impl ExactSizeIterator<Item = (&'a str, u32, f64)>,
) -> Result<()> {
    if rows.len() == 0 {
        return Err(Error::Other(format!(
            "{}: no rows (\"rows\" is empty)",
            path.display()
        )));
    }
    let mut seen = std::collections::BTreeSet::new();
    for (i, (name, cars, t)) in rows.enumerate() {
        if !t.is_finite() || t < 0.0 {
            return Err(Error::Other(format!(
                "{}: row {i} has the time {t}; times are non-negative microseconds",
                path.display()
            )));
        }
        if !seen.insert((name, cars)) {
            return Err(Error::Other(format!(
                "{}: row {i} repeats ({name}, {cars} cars); one row per (name, number of cars)",
                path.display()
            )));
        }
    }
    Ok(())
}

impl DecisionReport {
    /// Reads and checks a `bench decision --json` file (for `report --bench-decision`).
    pub fn load(path: &Path) -> Result<Self> {
        let b: Self = read_bench(path, "decision", "--bench-decision")?;
        check_rows(
            path,
            b.rows
                .iter()
                .map(|r| (r.policy.as_str(), r.n_cars, r.decision_us)),
        )?;
        Ok(b)
    }
}

impl UpdaterReport {
    /// Reads and checks a `bench updater --json` file (for `report --bench-updater`).
    pub fn load(path: &Path) -> Result<Self> {
        let b: Self = read_bench(path, "updater", "--bench-updater")?;
        check_rows(
            path,
            b.rows
                .iter()
                .map(|r| (r.updater.as_str(), r.n_cars, r.update_us)),
        )?;
        Ok(b)
    }
}

/// One sensor configuration of [`sensor`].
#[derive(Debug, Clone, Serialize)]
pub struct SensorRow {
    pub name: String,
    pub us_per_call: f64,
    pub calls_per_s: f64,
    pub detections_per_call: f64,
}

/// Sensor cost per call ([`sensor`]).
#[derive(Debug, Clone, Serialize)]
pub struct SensorReport {
    pub cars: usize,
    pub pedestrians: usize,
    pub buildings: usize,
    /// Targets whose sight line a building blocks, of `targets`.
    pub occluded: usize,
    pub targets: usize,
    pub calls: u64,
    pub rows: Vec<SensorRow>,
    /// The occlusion tests alone: µs per call, calls/s, ns per target.
    pub occlusion_us_per_call: f64,
    pub occlusion_calls_per_s: f64,
    pub occlusion_ns_per_target: f64,
}

/// Sensor cost per call on a crowded scene (10 cars, 10 pedestrians, two buildings) for the
/// evaluation, default and perfect sensors, and of the occlusion tests alone.
pub fn sensor(map: &Map, calls: u64) -> Result<SensorReport> {
    if calls == 0 {
        return Err(Error::InvalidArgument("--calls must be at least 1".into()));
    }
    let scene = crowded_scene(map)?;
    let lines = sensing::sight_lines(map, &scene);
    let occluded = lines.iter().filter(|l| !l.visible).count();
    let configs = [
        (
            "evaluation (0.5 m, 0.5 m/s, rates 0.1)",
            SensorSpec::EVALUATION,
        ),
        ("default (0.5 + 0.1 d, rates 0.1)", SensorSpec::DEFAULT),
        ("perfect", SensorSpec::PERFECT),
    ];
    let mut rows = Vec::new();
    for (name, spec) in configs {
        let mut sensor = Sensor::new(spec)?;
        sensor.reset(7);
        let mut detections = 0u64;
        let start = Instant::now();
        for _ in 0..calls {
            let obs = sensor.observe(map, std::hint::black_box(&scene));
            detections += obs.scene.cars.len() as u64 + obs.scene.pedestrians.len() as u64;
        }
        let wall = start.elapsed().as_secs_f64();
        rows.push(SensorRow {
            name: name.to_string(),
            us_per_call: 1e6 * wall / calls as f64,
            calls_per_s: calls as f64 / wall,
            detections_per_call: detections as f64 / calls as f64,
        });
    }
    // The ray tests alone.
    let start = Instant::now();
    let mut visible = 0u64;
    for _ in 0..calls {
        visible += sensing::sight_lines(map, std::hint::black_box(&scene))
            .iter()
            .filter(|l| l.visible)
            .count() as u64;
    }
    let wall = start.elapsed().as_secs_f64();
    std::hint::black_box(visible);
    Ok(SensorReport {
        cars: scene.cars.len(),
        pedestrians: scene.pedestrians.len(),
        buildings: scene.obstacles.len(),
        occluded,
        targets: lines.len(),
        calls,
        rows,
        occlusion_us_per_call: 1e6 * wall / calls as f64,
        occlusion_calls_per_s: calls as f64 / wall,
        occlusion_ns_per_target: 1e9 * wall / (calls as f64 * lines.len() as f64),
    })
}

/// One thread count of [`mirror`].
#[derive(Debug, Clone, Serialize)]
pub struct MirrorRow {
    pub threads: usize,
    pub wall_s: f64,
    pub steps: u64,
    pub entity_steps: u64,
}

/// Mirror simulator throughput ([`mirror`]).
#[derive(Debug, Clone, Serialize)]
pub struct MirrorReport {
    pub scenario: String,
    pub episodes: u64,
    /// One thread, then all of rayon's threads (one row if that is one).
    pub rows: Vec<MirrorRow>,
}

/// Mirror simulator throughput with the rule-based ego on the previous observation: the same
/// `episodes` on one thread and on all of rayon's threads.
pub fn mirror(
    map: &Arc<Map>,
    params: &Params,
    sc: &Scenario,
    episodes: u64,
) -> Result<MirrorReport> {
    if episodes == 0 {
        return Err(Error::InvalidArgument(
            "--episodes must be at least 1".into(),
        ));
    }
    let sensor = Sensor::new(sc.sensor)?;
    let mut rows = Vec::new();
    for threads in [1usize, rayon::current_num_threads()] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::Other(e.to_string()))?;
        let start = Instant::now();
        let (steps, entity_steps) = pool.install(|| {
            use rayon::prelude::*;
            (0..episodes)
                .into_par_iter()
                .map_init(
                    || {
                        (
                            MirrorWorld::new(map.clone(), *params, sc.clone()),
                            sensor.clone(),
                            UpdaterSpec::from(UpdaterKind::Previous)
                                .build(&sc.sensor)
                                .expect("pass-through"),
                            RuleBased,
                        )
                    },
                    |(w, sensor, upd, pol), ep| {
                        let mut entity_steps = 0u64;
                        let seed = crate::seed::episode_seed(99, sc.name, ep);
                        let ctl = Controller {
                            sensor,
                            updater: upd.as_mut(),
                            policy: pol,
                        };
                        eval::run_episode(w, ctl, params, seed, |v| {
                            entity_steps += v.truth.entity_count() as u64;
                        })
                        .expect("mirror episodes do not fail");
                        (u64::from(w.scene().step), entity_steps)
                    },
                )
                .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
        });
        let wall = start.elapsed().as_secs_f64();
        rows.push(MirrorRow {
            threads,
            wall_s: wall,
            steps,
            entity_steps,
        });
        if threads == rayon::current_num_threads() {
            break;
        }
    }
    Ok(MirrorReport {
        scenario: sc.name.to_string(),
        episodes,
        rows,
    })
}

/// SUMO's own step against the controller loop ([`sumo`]); times in seconds over the run.
#[derive(Debug, Clone, Serialize)]
pub struct SumoReport {
    /// "C++" or "Python libsumo".
    pub api: String,
    pub scenario: String,
    pub episodes: u64,
    /// Controller steps (the resets' insertion steps excluded).
    pub steps: u64,
    pub entity_steps: u64,
    /// Inside `simulation.step`, scaled to the controller steps.
    pub step_s: f64,
    /// The whole controller loop.
    pub loop_s: f64,
    /// Reading the state, scaled to the controller steps.
    pub read_s: f64,
    /// The ego's commands and the collision query.
    pub control_s: f64,
    /// Inserting the scenario's demand.
    pub spawn_s: f64,
    /// The controller itself: sensor, belief updater, policy.
    pub policy_s: f64,
    /// In `load` (the resets).
    pub load_s: f64,
    pub wall_s: f64,
}

/// Steps/s of libsumo's own step against the whole controller loop, in one run: the time
/// spent inside `simulation.step` is measured within the loop that also reads the state,
/// spawns the demand, runs the policy and sets the ego's speed.
pub fn sumo(
    map: &Arc<Map>,
    params: &Params,
    sc: &Scenario,
    episodes: u64,
    opts: SumoOptions,
) -> Result<SumoReport> {
    if episodes == 0 {
        return Err(Error::InvalidArgument(
            "--episodes must be at least 1".into(),
        ));
    }
    let api = if opts.cpp { "C++" } else { "Python libsumo" };
    let mut w = SumoWorld::new(map.clone(), *params, sc.clone(), opts)?;
    w.log_disagreements = false;
    let mut pol = PolicyKind::RuleBased.build(&PolicyContext::default())?;
    let mut sensor = Sensor::new(sc.sensor)?;
    let mut upd = UpdaterSpec::from(UpdaterKind::Previous).build(&sc.sensor)?;
    let mut policy_time = Duration::ZERO;
    let mut loop_time = Duration::ZERO;
    let mut entity_steps = 0u64;
    let mut steps = 0u64;
    let start = Instant::now();
    for ep in 0..episodes {
        let seed = crate::seed::episode_seed(99, sc.name, ep);
        w.reset(seed)?;
        sensor.reset(seed);
        upd.reset(seed);
        pol.reset(seed);
        let t_loop = Instant::now();
        while !w.outcome().is_terminal() {
            // The controller: sensor, belief updater, policy (as in eval::run_episode).
            let t = Instant::now();
            let observation = sensor.observe(w.map(), w.scene());
            upd.update(w.map(), &observation);
            let a = pol.act(w.map(), params, upd.belief());
            policy_time += t.elapsed();
            entity_steps += w.scene().entity_count() as u64;
            w.step(params.ego_actions[a])?;
            steps += 1;
        }
        loop_time += t_loop.elapsed();
    }
    let wall = start.elapsed().as_secs_f64();
    let st = *w.stats();
    // The reset's own insertion step is part of load, not of the loop.
    let scale = steps as f64 / st.steps as f64;
    Ok(SumoReport {
        api: api.to_string(),
        scenario: sc.name.to_string(),
        episodes,
        steps,
        entity_steps,
        step_s: st.step_time.as_secs_f64() * scale,
        loop_s: loop_time.as_secs_f64(),
        read_s: st.read_time.as_secs_f64() * scale,
        control_s: st.control_time.as_secs_f64(),
        spawn_s: st.spawn_time.as_secs_f64(),
        policy_s: policy_time.as_secs_f64(),
        load_s: st.load_time.as_secs_f64(),
        wall_s: wall,
    })
}

/// A scene with `n_cars` cars spread over the car routes inside the window, one pedestrian on
/// a crossing, as the belief sees it (routes unknown).
pub fn decision_scene(map: &Map, n_cars: usize) -> Scene {
    let ego_route = map.ego();
    let s0 = ego_route.stop_line_s - map.vtypes.ego.length / 2.0;
    let (pos, heading) = ego_route.pose(s0);
    let mut cars = Vec::new();
    for i in 0..n_cars {
        let r = map.car_routes[i % map.car_routes.len()];
        let route = &map.routes[r];
        let s = route.window_entry_s
            + (route.stop_line_s - route.window_entry_s)
                * ((i / map.car_routes.len()) as f64 + 1.0)
                / 4.0;
        let (p, h) = route.pose(s);
        cars.push(Car {
            id: i as u32 + 1,
            pos: p,
            heading: h,
            speed: 5.0,
            route: None,
        });
    }
    let c = &map.crossings[0];
    let s = c.path.length() / 3.0;
    let (p, h) = c.path.to_world(s, 0.0);
    Scene {
        step: 0,
        ego: EgoState {
            s: s0,
            speed: 3.0,
            pos,
            heading,
        },
        cars,
        pedestrians: vec![Pedestrian {
            id: 101,
            pos: p,
            heading: h,
            speed: 1.0,
            on: Some(OnCrossing {
                crossing: 0,
                s,
                t: 0.0,
                dir: 1.0,
            }),
        }],
        obstacles: vec![],
    }
}

/// A crowded scene for the sensor and updater benchmarks: 10 cars spread over the car routes,
/// 10 pedestrians over the crossings, both buildings (the scenario table's largest width).
pub fn crowded_scene(map: &Map) -> Result<Scene> {
    let ego_route = map.ego();
    let s0 = ego_route.stop_line_s - map.vtypes.ego.length / 2.0;
    let (pos, heading) = ego_route.pose(s0);
    let mut cars = Vec::new();
    for i in 0..10u32 {
        let r = map.car_routes[i as usize % map.car_routes.len()];
        let route = &map.routes[r];
        let s = route.window_entry_s
            + (route.stop_line_s - route.window_entry_s) * f64::from(i / 4 + 1) / 4.0;
        let (p, h) = route.pose(s);
        cars.push(Car {
            id: i + 1,
            pos: p,
            heading: h,
            speed: 5.0,
            route: Some((r, s)),
        });
    }
    let mut pedestrians = Vec::new();
    for i in 0..10u32 {
        let k = i as usize % map.crossings.len();
        let c = &map.crossings[k];
        let s = c.path.length() * f64::from(i + 1) / 11.0;
        let (p, h) = c.path.to_world(s, 0.0);
        pedestrians.push(Pedestrian {
            id: 100 + i,
            pos: p,
            heading: h,
            speed: 1.0,
            on: Some(OnCrossing {
                crossing: k,
                s,
                t: 0.0,
                dir: 1.0,
            }),
        });
    }
    Ok(Scene {
        step: 0,
        ego: EgoState {
            s: s0,
            speed: 0.0,
            pos,
            heading,
        },
        cars,
        pedestrians,
        obstacles: vec![
            building(map, Side::West, 25.0)?,
            building(map, Side::East, 25.0)?,
        ],
    })
}

/// CPU time of this thread in seconds, to the nanosecond (`clock_gettime` with
/// `CLOCK_THREAD_CPUTIME_ID` on Linux); elsewhere the process's ([`cpu_seconds`]).
pub fn thread_cpu_seconds() -> Option<f64> {
    #[cfg(all(target_os = "linux", target_pointer_width = "64"))]
    {
        #[repr(C)]
        struct Timespec {
            tv_sec: i64,
            tv_nsec: i64,
        }
        unsafe extern "C" {
            fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
        }
        const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
        let mut ts = Timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes one timespec (two 64-bit fields on 64-bit Linux) to a
        // valid pointer and reads nothing else.
        if unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0 {
            return Some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9);
        }
    }
    cpu_seconds()
}

/// CPU time (user + system) of this process from /proc/self/stat, if available: the
/// benchmark's cost without the time other processes take from a shared machine.
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = after.split_whitespace().collect();
    let (u, s): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((u + s) / 100.0)
}

/// One build of the model checker's table ([`check`]).
#[derive(Debug, Clone, Serialize)]
pub struct CheckReport {
    pub resolution: crate::checker::Resolution,
    pub threads: usize,
    pub stats: crate::checker::SolveStats,
    pub wall_s: f64,
    /// CPU time of the process (user + system) over the build, and its peak resident set
    /// (None where getrusage is unavailable).
    pub cpu_s: Option<f64>,
    pub peak_rss_mib: Option<f64>,
}

/// Builds the table for `checker` in memory (no cache read or written) and measures it.
pub fn check(
    map: &Map,
    params: &Params,
    checker: &crate::checker::CheckerParams,
) -> Result<CheckReport> {
    let cpu0 = usage().map(|u| u.0);
    let start = Instant::now();
    let (_, stats) = crate::checker::build_table(map, params, checker, false)?;
    let wall_s = start.elapsed().as_secs_f64();
    let end = usage();
    Ok(CheckReport {
        resolution: checker.res,
        threads: rayon::current_num_threads(),
        stats,
        wall_s,
        cpu_s: cpu0.zip(end).map(|(a, b)| b.0 - a),
        peak_rss_mib: end.map(|u| u.1),
    })
}

/// (CPU seconds, peak RSS in MiB) of this process so far.
fn usage() -> Option<(f64, f64)> {
    // SAFETY: getrusage writes the struct it is given and nothing else.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } != 0 {
        return None;
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Some((
        secs(ru.ru_utime) + secs(ru.ru_stime),
        ru.ru_maxrss as f64 / 1024.0,
    ))
}
