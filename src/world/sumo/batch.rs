//! Batch evaluation on SUMO with worker processes. libsumo holds one simulation per process,
//! so `eval --world sumo --workers N` runs N children of this binary (`safeturn sumo-worker`),
//! each owning one libsumo, and talks to them in JSON lines: a task (scenario, policy, episode,
//! seed) on the child's stdin, a result on its stdout behind a marker (SUMO may print to stdout
//! too).
//!
//! Every episode's seed comes from (run seed, scenario, episode), so the results do not depend
//! on the number of workers. Each finished episode is appended (and flushed) to a JSONL file;
//! a batch started again skips the episodes already there. A worker that dies (SUMO crash,
//! kill, or no answer within the episode timeout) loses only the episode it was running: that
//! one is retried once on a fresh worker and then recorded as `failed`, and the batch goes on.

use std::collections::{BTreeMap, VecDeque};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};

use crate::belief::UpdaterKind;
use crate::error::{Error, Result};
use crate::eval::{Controller, EvalRecord, run_episode};
use crate::map::Map;
use crate::params::Params;
use crate::policy::{PolicyContext, PolicyKind};
use crate::scenario::Scenario;
use crate::seed::episode_seed;
use crate::sensor::Sensor;

pub use crate::eval::episodes::{BatchOutcome, EpisodeRecord, SumoEvalRecord, episodes_path};

use super::{SumoOptions, SumoWorld};
use crate::world::World;

/// Marks a result line on a worker's stdout.
pub const MARKER: &str = "@@safeturn-result ";

/// Test hook: a worker aborts (as a SUMO crash would) when it is given one of these episodes.
pub const CRASH_ENV: &str = "SAFETURN_SUMO_CRASH_EPISODES";

/// Test hook: a worker hangs when it is given one of these episodes.
pub const HANG_ENV: &str = "SAFETURN_SUMO_HANG_EPISODES";

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Task {
    pub scenario: String,
    pub policy: String,
    pub updater: String,
    pub episode: u64,
    /// The episode's seed (from the run seed, scenario and episode index).
    pub seed: u64,
}

/// A worker's answer to a task.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TaskResult {
    pub episode: u64,
    pub outcome: BatchOutcome,
    pub steps: u32,
    /// Steps where SUMO's collision report and the box test disagreed.
    pub disagreements: u64,
    /// Set when the episode raised an error instead of finishing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// SUMO's report of the ego's collision.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collision: Option<String>,
}

/// Builds the policies' context (the P_S table of a policy that needs one) in a worker.
pub type ContextFn<'a> = &'a dyn Fn(PolicyKind) -> Result<PolicyContext>;

/// Runs the worker protocol on stdin/stdout until stdin closes.
pub fn worker_main(
    map: Arc<Map>,
    params: Params,
    opts: SumoOptions,
    context: ContextFn<'_>,
) -> Result<()> {
    let episodes_of = |var: &str| -> Vec<u64> {
        std::env::var(var)
            .unwrap_or_default()
            .split(',')
            .filter_map(|s| s.trim().parse().ok())
            .collect()
    };
    let (crash, hang) = (episodes_of(CRASH_ENV), episodes_of(HANG_ENV));
    let stdin = std::io::stdin();
    let mut world: Option<SumoWorld> = None;
    let mut contexts: Vec<(PolicyKind, PolicyContext)> = Vec::new();
    for line in stdin.lock().lines() {
        let line = line.map_err(|e| Error::Other(format!("worker stdin: {e}")))?;
        if line.trim().is_empty() {
            continue;
        }
        let task: Task = serde_json::from_str(&line)
            .map_err(|e| Error::Other(format!("worker: bad task {line:?}: {e}")))?;
        if crash.contains(&task.episode) {
            eprintln!("worker: aborting on episode {} ({CRASH_ENV})", task.episode);
            std::process::abort();
        }
        if hang.contains(&task.episode) {
            eprintln!("worker: hanging on episode {} ({HANG_ENV})", task.episode);
            loop {
                std::thread::sleep(Duration::from_secs(3600));
            }
        }
        let result = run_task(
            &map,
            &params,
            &opts,
            &mut world,
            &mut contexts,
            context,
            &task,
        );
        let r = match result {
            Ok(r) => r,
            Err(e) => TaskResult {
                episode: task.episode,
                outcome: BatchOutcome::Failed,
                steps: 0,
                disagreements: 0,
                error: Some(e.to_string()),
                collision: None,
            },
        };
        let text = serde_json::to_string(&r).map_err(|e| Error::Other(e.to_string()))?;
        let mut out = std::io::stdout().lock();
        writeln!(out, "\n{MARKER}{text}")
            .and_then(|_| out.flush())
            .map_err(|e| Error::Other(format!("worker stdout: {e}")))?;
    }
    if let Some(w) = &world {
        w.sumo().close();
    }
    Ok(())
}

fn run_task(
    map: &Arc<Map>,
    params: &Params,
    opts: &SumoOptions,
    world: &mut Option<SumoWorld>,
    contexts: &mut Vec<(PolicyKind, PolicyContext)>,
    context: ContextFn<'_>,
    task: &Task,
) -> Result<TaskResult> {
    let scenario = Scenario::get(&task.scenario)?;
    let policy = PolicyKind::parse(&task.policy)?;
    let updater = UpdaterKind::parse(&task.updater)?;
    if !contexts.iter().any(|(p, _)| *p == policy) {
        contexts.push((policy, context(policy)?));
    }
    let ctx = &contexts.iter().find(|(p, _)| *p == policy).unwrap().1;
    let mut sensor = Sensor::new(scenario.sensor)?;
    let sensor_spec = scenario.sensor;
    let w = match world {
        Some(w) => {
            w.set_scenario(scenario);
            w
        }
        None => world.insert(SumoWorld::new(
            map.clone(),
            *params,
            scenario,
            opts.clone(),
        )?),
    };
    w.log_disagreements = false;
    let before = w.stats().collision_disagreements;
    // The ensemble loads its committed weights (models/belief); other updaters need nothing.
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/belief");
    let mut upd = crate::belief::UpdaterSpec::load(updater, &models)?.build(&sensor_spec)?;
    let mut pol = policy.build(ctx)?;
    let ctl = Controller {
        sensor: &mut sensor,
        updater: upd.as_mut(),
        policy: pol.as_mut(),
    };
    let (outcome, steps) = run_episode(w, ctl, params, task.seed, |_| {})?;
    Ok(TaskResult {
        episode: task.episode,
        outcome: outcome.into(),
        steps,
        disagreements: w.stats().collision_disagreements - before,
        error: None,
        collision: w.collision_report().map(str::to_string),
    })
}

/// How to start workers.
#[derive(Debug, Clone)]
pub struct WorkerSpec {
    pub exe: PathBuf,
    /// Arguments after the executable, e.g. `["sumo-worker", "--net", …]`.
    pub args: Vec<String>,
    /// Where the workers' stderr goes (appended); `None` inherits it.
    pub log: Option<PathBuf>,
}

impl WorkerSpec {
    /// This binary's hidden `sumo-worker` subcommand.
    pub fn this_binary(args: Vec<String>, log: Option<PathBuf>) -> Result<Self> {
        let exe = std::env::current_exe()
            .map_err(|e| Error::Other(format!("cannot find this executable: {e}")))?;
        let mut a = vec!["sumo-worker".to_string()];
        a.extend(args);
        Ok(WorkerSpec { exe, args: a, log })
    }
}

/// A worker that gives no answer for this long is taken for hung and killed (its episode is
/// then retried like a crashed one). `SAFETURN_SUMO_EPISODE_TIMEOUT_S` overrides it.
const EPISODE_TIMEOUT: Duration = Duration::from_secs(300);

fn episode_timeout() -> Duration {
    std::env::var("SAFETURN_SUMO_EPISODE_TIMEOUT_S")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|s| *s > 0.0)
        .map(Duration::from_secs_f64)
        .unwrap_or(EPISODE_TIMEOUT)
}

struct Worker {
    child: Arc<Mutex<Child>>,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Worker {
    fn spawn(spec: &WorkerSpec) -> Result<Worker> {
        let stderr = match &spec.log {
            Some(p) => Stdio::from(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .map_err(|e| Error::io(p, e))?,
            ),
            None => Stdio::inherit(),
        };
        let mut child = Command::new(&spec.exe)
            .args(&spec.args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .map_err(|e| {
                Error::Other(format!("cannot start worker {}: {e}", spec.exe.display()))
            })?;
        let stdin = child.stdin.take().expect("piped stdin");
        let stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
        Ok(Worker {
            child: Arc::new(Mutex::new(child)),
            stdin,
            stdout,
        })
    }

    /// Sends a task and waits for its result; `None` when the worker died (or hung and was
    /// killed).
    fn run(&mut self, task: &Task) -> Option<TaskResult> {
        let (done, watch) = mpsc::channel::<()>();
        let child = self.child.clone();
        let timeout = episode_timeout();
        let watchdog = std::thread::spawn(move || {
            if let Err(mpsc::RecvTimeoutError::Timeout) = watch.recv_timeout(timeout) {
                let _ = child.lock().unwrap().kill();
            }
        });
        let r = self.exchange(task);
        let _ = done.send(());
        let _ = watchdog.join();
        r
    }

    fn exchange(&mut self, task: &Task) -> Option<TaskResult> {
        let line = serde_json::to_string(task).ok()?;
        writeln!(self.stdin, "{line}").ok()?;
        self.stdin.flush().ok()?;
        let mut buf = String::new();
        loop {
            buf.clear();
            match self.stdout.read_line(&mut buf) {
                Ok(0) | Err(_) => return None,
                Ok(_) => {
                    if let Some(i) = buf.find(MARKER) {
                        let r: TaskResult =
                            serde_json::from_str(buf[i + MARKER.len()..].trim()).ok()?;
                        if r.episode == task.episode {
                            return Some(r);
                        }
                    }
                }
            }
        }
    }

    fn kill(self) {
        let mut c = self.child.lock().unwrap();
        let _ = c.kill();
        let _ = c.wait();
    }

    fn finish(self) {
        let Worker { child, stdin, .. } = self;
        drop(stdin); // EOF: the worker closes SUMO and exits
        let _ = child.lock().unwrap().wait();
    }
}

/// Reads the finished episodes of (scenario, policy, seed) from an episodes file (the last
/// line of an episode wins).
pub fn read_done(
    path: &Path,
    scenario: &str,
    policy: &str,
    updater: &str,
    seed: u64,
) -> Result<BTreeMap<u64, EpisodeRecord>> {
    let mut done = BTreeMap::new();
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(done),
        Err(e) => return Err(Error::io(path, e)),
    };
    for line in text.lines() {
        // A line cut short by an interrupted batch does not parse and is run again.
        let Ok(r) = serde_json::from_str::<EpisodeRecord>(line) else {
            continue;
        };
        // A failed episode is not a finished one: a resumed batch runs it again.
        if r.scenario == scenario
            && r.policy == policy
            && r.updater == updater
            && r.seed == seed
            && r.world == "sumo"
            && r.outcome != BatchOutcome::Failed
        {
            done.insert(r.episode, r);
        }
    }
    Ok(done)
}

/// The error messages of failed episodes of a scenario in an episodes file.
pub fn read_failures(path: &Path, scenario: &str) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    Ok(text
        .lines()
        .filter_map(|l| serde_json::from_str::<EpisodeRecord>(l).ok())
        .filter(|r| r.scenario == scenario && r.outcome == BatchOutcome::Failed)
        .map(|r| {
            format!(
                "episode {}: {}",
                r.episode,
                r.error.unwrap_or_else(|| "no message".into())
            )
        })
        .collect())
}

/// Evaluates one (scenario, policy) pair on SUMO with `workers` worker processes.
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    spec: &WorkerSpec,
    scenario: &Scenario,
    policy: PolicyKind,
    updater: UpdaterKind,
    episodes: std::ops::Range<u64>,
    seed: u64,
    workers: usize,
    episodes_file: Option<&Path>,
    progress: &ProgressBar,
) -> Result<(Vec<EpisodeRecord>, SumoEvalRecord)> {
    if episodes.is_empty() {
        return Err(Error::InvalidArgument(
            "--episodes must be at least 1".into(),
        ));
    }
    let start = Instant::now();
    let mut done = match episodes_file {
        Some(p) => read_done(p, scenario.name, policy.name(), updater.name(), seed)?,
        None => BTreeMap::new(),
    };
    done.retain(|e, _| episodes.contains(e));
    if let (Some(p), false) = (episodes_file, done.is_empty()) {
        // Resuming is by episode identity only: results of another build are kept as well.
        eprintln!(
            "{} {}: resuming, {} episodes already in {} are kept (delete the file to rerun them)",
            scenario.name,
            policy.name(),
            done.len(),
            p.display()
        );
    }
    progress.inc(done.len() as u64);
    let todo: VecDeque<(Task, u32)> = episodes
        .clone()
        .filter(|e| !done.contains_key(e))
        .map(|episode| {
            (
                Task {
                    scenario: scenario.name.to_string(),
                    policy: policy.name().to_string(),
                    updater: updater.name().to_string(),
                    episode,
                    seed: episode_seed(seed, scenario.name, episode),
                },
                1,
            )
        })
        .collect();
    let n_todo = todo.len();
    let mut file = match episodes_file {
        Some(p) if n_todo > 0 => {
            if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
            }
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .map_err(|e| Error::io(p, e))?;
            // An interrupted batch may have left half a line: start on a fresh one.
            let text = std::fs::read(p).map_err(|e| Error::io(p, e))?;
            if text.last().is_some_and(|&c| c != b'\n') {
                writeln!(f).map_err(|e| Error::Write {
                    path: p.to_path_buf(),
                    source: e,
                })?;
            }
            Some(f)
        }
        _ => None,
    };
    let queue = Arc::new(Mutex::new(todo));
    let (tx, rx) = mpsc::channel::<EpisodeRecord>();
    let mut handles = Vec::new();
    let spawn_error: Arc<Mutex<Option<Error>>> = Arc::new(Mutex::new(None));
    for _ in 0..workers.max(1).min(n_todo) {
        let queue = queue.clone();
        let tx = tx.clone();
        let spec = spec.clone();
        let spawn_error = spawn_error.clone();
        let (sc, pol, upd) = (
            scenario.name.to_string(),
            policy.name().to_string(),
            updater.name().to_string(),
        );
        handles.push(std::thread::spawn(move || {
            let mut worker: Option<Worker> = None;
            loop {
                let Some((task, attempt)) = queue.lock().unwrap().pop_front() else {
                    break;
                };
                if worker.is_none() {
                    match Worker::spawn(&spec) {
                        Ok(w) => worker = Some(w),
                        Err(e) => {
                            spawn_error.lock().unwrap().get_or_insert(e);
                            queue.lock().unwrap().clear();
                            break;
                        }
                    }
                }
                let record = |outcome, steps, disagreements, error, collision| EpisodeRecord {
                    scenario: sc.clone(),
                    policy: pol.clone(),
                    updater: upd.clone(),
                    world: "sumo".into(),
                    seed,
                    episode: task.episode,
                    outcome,
                    steps,
                    attempts: attempt,
                    disagreements,
                    error,
                    collision,
                };
                match worker.as_mut().unwrap().run(&task) {
                    Some(r) if r.outcome == BatchOutcome::Failed && attempt < 2 => {
                        // The episode raised an error: retry once on a fresh worker.
                        worker.take().unwrap().kill();
                        queue.lock().unwrap().push_front((task, attempt + 1));
                    }
                    Some(r) => {
                        let _ = tx.send(record(
                            r.outcome,
                            r.steps,
                            r.disagreements,
                            r.error,
                            r.collision,
                        ));
                    }
                    None => {
                        worker.take().unwrap().kill();
                        if attempt < 2 {
                            queue.lock().unwrap().push_front((task, attempt + 1));
                        } else {
                            let _ = tx.send(record(
                                BatchOutcome::Failed,
                                0,
                                0,
                                Some("worker died twice on this episode".into()),
                                None,
                            ));
                        }
                    }
                }
            }
            if let Some(w) = worker {
                w.finish();
            }
        }));
    }
    drop(tx);
    let mut write_err = None;
    for r in rx {
        if let Some(f) = file.as_mut() {
            let line = serde_json::to_string(&r).map_err(|e| Error::Other(e.to_string()))?;
            if let Err(e) = writeln!(f, "{line}").and_then(|_| f.flush()) {
                write_err.get_or_insert(e);
            }
        }
        progress.inc(1);
        done.insert(r.episode, r);
    }
    for h in handles {
        let _ = h.join();
    }
    if let Some(e) = spawn_error.lock().unwrap().take() {
        return Err(e);
    }
    if let (Some(e), Some(p)) = (write_err, episodes_file) {
        return Err(Error::Write {
            path: p.to_path_buf(),
            source: e,
        });
    }
    let records: Vec<EpisodeRecord> = done.into_values().collect();
    let n = episodes.end - episodes.start;
    let summary = summarize_records(&records, scenario, policy, updater, n, seed, start);
    Ok((records, summary))
}

/// The evaluation record of finished episodes (failed ones are counted, not rated).
pub fn summarize_records(
    records: &[EpisodeRecord],
    scenario: &Scenario,
    policy: PolicyKind,
    updater: UpdaterKind,
    episodes: u64,
    seed: u64,
    start: Instant,
) -> SumoEvalRecord {
    let (s, failed, collision_disagreements) = crate::eval::episodes::summarize_lines(records);
    SumoEvalRecord {
        record: EvalRecord::new(
            scenario.name,
            policy.name(),
            updater.name(),
            "sumo",
            episodes,
            seed,
            &s,
            start.elapsed().as_secs_f64(),
        ),
        failed,
        collision_disagreements,
    }
}

/// Checks, in this process, that the map, SUMO and every scenario's configuration load, so a
/// broken setup fails once here instead of in every episode of the workers.
pub fn preflight(
    map: Arc<Map>,
    params: Params,
    scenarios: &[Scenario],
    opts: SumoOptions,
) -> Result<()> {
    let Some(first) = scenarios.first() else {
        return Ok(());
    };
    let mut w = SumoWorld::new(map, params, first.clone(), opts)?;
    for sc in scenarios {
        w.set_scenario(sc.clone());
        w.reset(0)?;
    }
    Ok(())
}

/// A SUMO evaluation grid (`eval --world sumo`): every (scenario, policy) pair, on `workers`
/// worker processes started from `spec`.
pub struct Grid<'a> {
    pub scenarios: &'a [Scenario],
    pub policies: &'a [PolicyKind],
    /// The belief updater every policy acts on.
    pub updater: UpdaterKind,
    /// Episodes per (scenario, policy).
    pub episodes: u64,
    /// Run seed; each episode's seed is derived from it, the scenario and the episode index.
    pub seed: u64,
    /// Worker processes (results do not depend on it).
    pub workers: usize,
    /// The shard of the run's episodes this grid runs (`--shard K/N`).
    pub shard: crate::eval::shard::Shard,
    /// JSON output, rewritten after each pair; the episodes go to [`episodes_path`] of it,
    /// from which a batch started again resumes.
    pub out: Option<&'a Path>,
}

impl Grid<'_> {
    /// Checks the counts: at least one episode and one worker.
    pub fn validate(&self) -> Result<()> {
        self.shard.check(self.episodes)?;
        if self.workers == 0 {
            return Err(Error::InvalidArgument(
                "--workers must be at least 1".into(),
            ));
        }
        Ok(())
    }
}

/// One evaluated pair of a [`Grid`].
#[derive(Debug, Clone)]
pub struct GridRecord {
    pub record: SumoEvalRecord,
    /// The first failed episode's error message, from the episodes file.
    pub first_failure: Option<String>,
}

/// The log file of the workers of an evaluation output `FILE.json`: `FILE.workers.log`.
pub fn workers_log_path(out: &Path) -> PathBuf {
    PathBuf::from(format!("{}.workers.log", out.with_extension("").display()))
}

/// Runs a [`Grid`] on SUMO (each pair with [`evaluate`] and a progress bar), writing its JSON
/// after each pair; the records in order.
pub fn evaluate_grid(spec: &WorkerSpec, grid: &Grid<'_>) -> Result<Vec<GridRecord>> {
    grid.validate()?;
    let episodes_file = grid.out.map(episodes_path);
    let mut records: Vec<SumoEvalRecord> = Vec::new();
    for sc in grid.scenarios {
        for &pk in grid.policies {
            let range = grid.shard.range(grid.episodes);
            let pb = crate::eval::progress_bar(range.end - range.start);
            pb.set_prefix(format!("{} {}", sc.name, pk.name()));
            let (_, mut rec) = evaluate(
                spec,
                sc,
                pk,
                grid.updater,
                range,
                grid.seed,
                grid.workers,
                episodes_file.as_deref(),
                &pb,
            )?;
            pb.finish_and_clear();
            rec.record.shard = grid.shard.tag(grid.episodes);
            records.push(rec);
            if let Some(path) = grid.out {
                crate::io::write_json_atomic(path, &records)?;
            }
        }
    }
    Ok(records
        .into_iter()
        .map(|record| {
            let first_failure = if record.failed > 0 {
                episodes_file
                    .as_deref()
                    .and_then(|p| read_failures(p, &record.record.scenario).ok())
                    .and_then(|v| v.into_iter().next())
            } else {
                None
            };
            GridRecord {
                record,
                first_failure,
            }
        })
        .collect())
}
