//! `safeturn._safeturn`: the pyo3 bindings of `safeturn::env`. The Gymnasium classes are in
//! Python (`pysrc/safeturn/`); this module holds the Rust cores they wrap. Observations and
//! batched outputs cross as `bytearray`s of native-endian numbers, which the Python side views
//! with `numpy.frombuffer`.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyDict, PyList};

use safeturn::belief::{Qmdp, UpdaterKind, UpdaterSpec};
use safeturn::checker::SharedTable;
use safeturn::checker::shield::ShieldKind;
use safeturn::env::{self, EnvSpec, IntersectionEnv, ObservationKind, Rewards, StepInfo, VecEnv};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::PolicyKind;
use safeturn::scenario::Scenario;
use safeturn::scene::{Outcome, Scene};
use safeturn::world::sumo::{SumoOptions, SumoWorld};
use safeturn::world::{MirrorWorld, World, WorldKind};

/// A library error as a Python exception: bad arguments are `ValueError`, missing files
/// `FileNotFoundError`, everything else (SUMO missing or failing) `RuntimeError`.
fn py_err(e: safeturn::Error) -> PyErr {
    use safeturn::Error as E;
    let msg = e.to_string();
    match e {
        E::UnknownScenario { .. }
        | E::UnknownPolicy { .. }
        | E::UnknownUpdater { .. }
        | E::UnknownWorld { .. }
        | E::InvalidArgument(_) => PyValueError::new_err(msg),
        E::Io { .. } => PyFileNotFoundError::new_err(msg),
        _ => PyRuntimeError::new_err(msg),
    }
}

fn map() -> Result<Arc<Map>, PyErr> {
    static M: OnceLock<Arc<Map>> = OnceLock::new();
    if let Some(m) = M.get() {
        return Ok(m.clone());
    }
    let m = Arc::new(Map::load_default().map_err(py_err)?);
    Ok(M.get_or_init(|| m).clone())
}

/// Tables are loaded once per process and resolution.
fn table(py: Python<'_>, map: &Map, params: &Params, resolution: &str) -> PyResult<SharedTable> {
    static T: OnceLock<Mutex<HashMap<String, SharedTable>>> = OnceLock::new();
    let cache = T.get_or_init(Default::default);
    if let Some(t) = cache
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .get(resolution)
    {
        return Ok(t.clone());
    }
    let t = py
        .detach(|| env::load_table(map, params, resolution))
        .map_err(py_err)?;
    cache
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(resolution.to_string(), t.clone());
    Ok(t)
}

/// The scenario by name; `canonical` is the Q-networks' training scenario (at most one car and
/// one pedestrian, births 0.1 per step, perfect sensing).
fn scenario(name: &str) -> PyResult<Scenario> {
    if name == "canonical" {
        return Ok(Scenario::canonical(0.1));
    }
    Scenario::get(name).map_err(|e| match e {
        safeturn::Error::UnknownScenario { name, valid } => PyValueError::new_err(format!(
            "unknown scenario '{name}'; valid: {}, canonical",
            valid.trim_end_matches(", all")
        )),
        e => py_err(e),
    })
}

#[allow(clippy::too_many_arguments)]
fn build_spec(
    py: Python<'_>,
    scenario_name: &str,
    updater: &str,
    shield: &str,
    qmdp: &str,
    decision_steps: Option<u32>,
    observation: &str,
    max_cars: usize,
    max_pedestrians: usize,
    resolution: &str,
    reference: Option<&str>,
    rewards: Rewards,
) -> PyResult<EnvSpec> {
    let params = Params::default();
    let sc = scenario(scenario_name)?;
    let uk = UpdaterKind::parse(updater).map_err(py_err)?;
    let shield = ShieldKind::parse(shield).map_err(py_err)?;
    let qmdp = Qmdp::parse(qmdp).map_err(py_err)?;
    let observation =
        ObservationKind::parse(observation, max_cars, max_pedestrians).map_err(py_err)?;
    let reference = reference
        .map(PolicyKind::parse)
        .transpose()
        .map_err(py_err)?;
    if decision_steps == Some(0) {
        return Err(PyValueError::new_err("decision_steps must be at least 1"));
    }
    let map = map()?;
    let spec_u =
        UpdaterSpec::load(uk, &env::project_dir().join("models/belief")).map_err(py_err)?;
    let table = table(py, &map, &params, resolution)?;
    let steps = decision_steps
        .unwrap_or_else(|| IntersectionEnv::<MirrorWorld>::default_decision_steps(&table));
    let reference = match reference {
        Some(k) => Some((
            k,
            env::reference_context(k, &table, &params, shield, qmdp, decision_steps)
                .map_err(py_err)?,
        )),
        None => None,
    };
    let spec = EnvSpec {
        map,
        params,
        scenario: sc,
        updater: spec_u,
        table,
        shield,
        qmdp,
        decision_steps: steps,
        observation,
        rewards,
        reference,
    };
    spec.validate().map_err(py_err)?;
    Ok(spec)
}

fn outcome_name(o: Outcome) -> &'static str {
    match o {
        Outcome::Running => "running",
        Outcome::Goal => "goal",
        Outcome::Collision => "collision",
        Outcome::Timeout => "timeout",
    }
}

/// Whether a SUMO environment is open in this process (libsumo runs one simulation per
/// process).
static SUMO_OPEN: AtomicBool = AtomicBool::new(false);

enum Inner {
    Mirror(Box<IntersectionEnv<MirrorWorld>>),
    Sumo(Box<IntersectionEnv<SumoWorld>>),
}

macro_rules! with_env {
    ($inner:expr, $e:ident => $body:expr) => {
        match $inner {
            Inner::Mirror($e) => $body,
            Inner::Sumo($e) => $body,
        }
    };
}

/// One environment (the Rust core of `safeturn.IntersectionEnv`).
#[pyclass(unsendable, module = "safeturn._safeturn")]
struct Env {
    inner: Option<Inner>,
    scenario: &'static str,
    world: &'static str,
    obs_rows: usize,
    decision_steps: u32,
}

type StepTuple<'py> = (Bound<'py, PyByteArray>, f64, bool, bool, Bound<'py, PyDict>);

fn info_dict<'py>(
    py: Python<'py>,
    info: &StepInfo,
    seed: Option<u64>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("action_mask", info.action_mask.to_vec())?;
    d.set_item("ps", info.ps.to_vec())?;
    d.set_item("step", info.step)?;
    d.set_item("outcome", outcome_name(info.outcome))?;
    d.set_item("mask_violated", info.mask_violated)?;
    d.set_item("reference_action", info.reference_action)?;
    d.set_item("episode_seed", seed)?;
    Ok(d)
}

fn obs_bytes<'py, W: World>(py: Python<'py>, env: &IntersectionEnv<W>) -> Bound<'py, PyByteArray> {
    let mut buf = vec![0f32; env.observation_kind().len()];
    env.observation(&mut buf);
    let bytes: Vec<u8> = buf.iter().flat_map(|x| x.to_ne_bytes()).collect();
    PyByteArray::new(py, &bytes)
}

fn scene_list<'py>(py: Python<'py>, s: &Scene) -> PyResult<Bound<'py, PyList>> {
    let l = PyList::empty(py);
    let e = &s.ego;
    let row =
        |kind: &str, id: u64, x: f64, y: f64, h: f64, v: f64| -> PyResult<Bound<'py, PyDict>> {
            let d = PyDict::new(py);
            d.set_item("kind", kind)?;
            d.set_item("id", id)?;
            d.set_item("x", x)?;
            d.set_item("y", y)?;
            d.set_item("heading", h)?;
            d.set_item("speed", v)?;
            Ok(d)
        };
    let ego = row("ego", 0, e.pos.x, e.pos.y, e.heading, e.speed)?;
    ego.set_item("s", e.s)?;
    l.append(ego)?;
    for c in &s.cars {
        l.append(row(
            "car",
            u64::from(c.id),
            c.pos.x,
            c.pos.y,
            c.heading,
            c.speed,
        )?)?;
    }
    for p in &s.pedestrians {
        l.append(row(
            "pedestrian",
            u64::from(p.id),
            p.pos.x,
            p.pos.y,
            p.heading,
            p.speed,
        )?)?;
    }
    Ok(l)
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (scenario="e", world="mirror", updater="previous", shield="budget", qmdp="presence", decision_steps=None, observation="decomposed", max_cars=3, max_pedestrians=3, resolution="paper", reference=None, goal_reward=1.0, collision_reward=-1.0, step_reward=0.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scenario: &str,
        world: &str,
        updater: &str,
        shield: &str,
        qmdp: &str,
        decision_steps: Option<u32>,
        observation: &str,
        max_cars: usize,
        max_pedestrians: usize,
        resolution: &str,
        reference: Option<&str>,
        goal_reward: f64,
        collision_reward: f64,
        step_reward: f64,
    ) -> PyResult<Self> {
        let kind = WorldKind::parse(world).map_err(py_err)?;
        let spec = build_spec(
            py,
            scenario,
            updater,
            shield,
            qmdp,
            decision_steps,
            observation,
            max_cars,
            max_pedestrians,
            resolution,
            reference,
            Rewards {
                goal: goal_reward,
                collision: collision_reward,
                step: step_reward,
            },
        )?;
        let inner = match kind {
            WorldKind::Mirror => {
                let w = MirrorWorld::new(spec.map.clone(), spec.params, spec.scenario.clone());
                Inner::Mirror(Box::new(IntersectionEnv::new(w, &spec).map_err(py_err)?))
            }
            WorldKind::Sumo => {
                if spec.scenario.name == "canonical" {
                    return Err(PyValueError::new_err(
                        "the canonical scenario exists in the mirror only (no sumo/scenario_canonical.sumocfg)",
                    ));
                }
                if SUMO_OPEN.swap(true, Ordering::SeqCst) {
                    return Err(PyRuntimeError::new_err(
                        "a SUMO environment is already open in this process (libsumo runs one simulation per process): close() it first",
                    ));
                }
                let w = SumoWorld::new(
                    spec.map.clone(),
                    spec.params,
                    spec.scenario.clone(),
                    SumoOptions::default(),
                );
                let env = w.and_then(|mut w| {
                    w.log_disagreements = false;
                    IntersectionEnv::new(w, &spec)
                });
                match env {
                    Ok(e) => Inner::Sumo(Box::new(e)),
                    Err(e) => {
                        SUMO_OPEN.store(false, Ordering::SeqCst);
                        return Err(py_err(e));
                    }
                }
            }
        };
        Ok(Env {
            inner: Some(inner),
            scenario: spec.scenario.name,
            world: kind.name(),
            obs_rows: spec.observation.rows(),
            decision_steps: spec.decision_steps,
        })
    }

    /// Starts the episode of this seed (`episode_seed(run_seed, scenario, episode)`);
    /// returns (observation bytes, info).
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        episode_seed: u64,
    ) -> PyResult<(Bound<'py, PyByteArray>, Bound<'py, PyDict>)> {
        let inner = self.inner_mut()?;
        with_env!(inner, e => {
            let info = e.reset(episode_seed).map_err(py_err)?;
            Ok((obs_bytes(py, e), info_dict(py, &info, e.episode_seed())?))
        })
    }

    /// One decision; returns (observation bytes, reward, terminated, truncated, info).
    fn step<'py>(&mut self, py: Python<'py>, action: i64) -> PyResult<StepTuple<'py>> {
        let a = usize::try_from(action)
            .map_err(|_| PyValueError::new_err(format!("action {action} is not one of 0..4")))?;
        let inner = self.inner_mut()?;
        with_env!(inner, e => {
            let r = e.step(a).map_err(py_err)?;
            Ok((
                obs_bytes(py, e),
                r.reward,
                r.terminated,
                r.truncated,
                info_dict(py, &r.info, e.episode_seed())?,
            ))
        })
    }

    /// The ground truth of the current step: the ego (with its arc length `s`), cars and
    /// pedestrians as dicts.
    fn truth<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let inner = self.inner_mut()?;
        with_env!(inner, e => scene_list(py, e.world().scene()))
    }

    /// The most likely scene of the belief the current decision is taken on.
    fn belief<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let inner = self.inner_mut()?;
        with_env!(inner, e => scene_list(py, e.belief().most_likely()))
    }

    /// Closes the world (for SUMO: closes the simulation, so another may be opened).
    fn close(&mut self) {
        if let Some(Inner::Sumo(e)) = self.inner.take() {
            drop(e);
            SUMO_OPEN.store(false, Ordering::SeqCst);
        }
    }

    #[getter]
    fn obs_rows(&self) -> usize {
        self.obs_rows
    }

    #[getter]
    fn decision_steps(&self) -> u32 {
        self.decision_steps
    }

    #[getter]
    fn scenario(&self) -> &'static str {
        self.scenario
    }

    #[getter]
    fn world(&self) -> &'static str {
        self.world
    }
}

impl Env {
    fn inner_mut(&mut self) -> PyResult<&mut Inner> {
        self.inner
            .as_mut()
            .ok_or_else(|| PyRuntimeError::new_err("the environment is closed"))
    }
}

impl Drop for Env {
    fn drop(&mut self) {
        self.close();
    }
}

/// Many mirror environments stepped in one call, in parallel, without the GIL (the Rust core
/// of `safeturn.VectorIntersectionEnv`).
#[pyclass(unsendable, module = "safeturn._safeturn")]
struct VecCore {
    inner: VecEnv<MirrorWorld>,
    obs_rows: usize,
    decision_steps: u32,
    threads: Option<rayon::ThreadPool>,
}

type VecTuple<'py> = (
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
);

fn bytes_of<T: Copy, const N: usize>(v: &[T], f: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|&x| f(x)).collect()
}

fn vec_tuple<'py>(py: Python<'py>, s: &env::VecStep) -> VecTuple<'py> {
    let b = |v: Vec<u8>| PyByteArray::new(py, &v);
    let outcome: Vec<u8> = s
        .outcome
        .iter()
        .map(|o| match o {
            Outcome::Running => 0,
            Outcome::Goal => 1,
            Outcome::Collision => 2,
            Outcome::Timeout => 3,
        })
        .collect();
    (
        b(bytes_of(&s.obs, f32::to_ne_bytes)),
        b(bytes_of(&s.reward, f64::to_ne_bytes)),
        b(s.terminated.iter().map(|&x| u8::from(x)).collect()),
        b(s.truncated.iter().map(|&x| u8::from(x)).collect()),
        b(s.mask.iter().map(|&x| u8::from(x)).collect()),
        b(bytes_of(&s.ps, f64::to_ne_bytes)),
        b(bytes_of(&s.episode, u64::to_ne_bytes)),
        b(outcome),
    )
}

#[pymethods]
impl VecCore {
    #[new]
    #[pyo3(signature = (num_envs, scenario="e", updater="previous", shield="budget", qmdp="presence", decision_steps=None, observation="decomposed", max_cars=3, max_pedestrians=3, resolution="paper", goal_reward=1.0, collision_reward=-1.0, step_reward=0.0, threads=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        num_envs: usize,
        scenario: &str,
        updater: &str,
        shield: &str,
        qmdp: &str,
        decision_steps: Option<u32>,
        observation: &str,
        max_cars: usize,
        max_pedestrians: usize,
        resolution: &str,
        goal_reward: f64,
        collision_reward: f64,
        step_reward: f64,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let spec = build_spec(
            py,
            scenario,
            updater,
            shield,
            qmdp,
            decision_steps,
            observation,
            max_cars,
            max_pedestrians,
            resolution,
            None,
            Rewards {
                goal: goal_reward,
                collision: collision_reward,
                step: step_reward,
            },
        )?;
        let envs = (0..num_envs)
            .map(|_| {
                let w = MirrorWorld::new(spec.map.clone(), spec.params, spec.scenario.clone());
                IntersectionEnv::new(w, &spec)
            })
            .collect::<safeturn::Result<Vec<_>>>()
            .map_err(py_err)?;
        let threads = match threads {
            Some(0) => return Err(PyValueError::new_err("threads must be at least 1")),
            Some(n) => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| PyRuntimeError::new_err(format!("thread pool: {e}")))?,
            ),
            None => None,
        };
        Ok(VecCore {
            inner: VecEnv::new(envs, spec.scenario.name).map_err(py_err)?,
            obs_rows: spec.observation.rows(),
            decision_steps: spec.decision_steps,
            threads,
        })
    }

    /// Resets every environment to the first episodes of `run_seed`; returns the batch bytes
    /// (obs, reward, terminated, truncated, mask, ps, episode, outcome).
    fn reset<'py>(&mut self, py: Python<'py>, run_seed: u64) -> PyResult<VecTuple<'py>> {
        let (inner, pool) = (&mut self.inner, &self.threads);
        let s = py
            .detach(|| match pool {
                Some(p) => p.install(|| inner.reset(run_seed)),
                None => inner.reset(run_seed),
            })
            .map_err(py_err)?;
        Ok(vec_tuple(py, &s))
    }

    /// One decision in every environment; `actions` holds one native-endian int64 per
    /// environment. The GIL is released while the environments step.
    fn step<'py>(&mut self, py: Python<'py>, actions: &[u8]) -> PyResult<VecTuple<'py>> {
        let n = self.inner.len();
        if actions.len() != 8 * n {
            return Err(PyValueError::new_err(format!(
                "expected {n} int64 actions, got {} bytes",
                actions.len()
            )));
        }
        let acts = actions
            .chunks_exact(8)
            .map(|c| {
                let a = i64::from_ne_bytes(c.try_into().expect("8 bytes"));
                usize::try_from(a)
                    .ok()
                    .filter(|&a| a < env::N_ACTIONS)
                    .ok_or_else(|| PyValueError::new_err(format!("action {a} is not one of 0..4")))
            })
            .collect::<PyResult<Vec<usize>>>()?;
        let (inner, pool) = (&mut self.inner, &self.threads);
        let s = py
            .detach(|| match pool {
                Some(p) => p.install(|| inner.step(&acts)),
                None => inner.step(&acts),
            })
            .map_err(py_err)?;
        Ok(vec_tuple(py, &s))
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.len()
    }

    #[getter]
    fn obs_rows(&self) -> usize {
        self.obs_rows
    }

    #[getter]
    fn decision_steps(&self) -> u32 {
        self.decision_steps
    }
}

/// The seed of episode `episode` of a run: `safeturn::seed::episode_seed`, as `safeturn run
/// --seed S --episode K` and `safeturn eval` derive it.
#[pyfunction]
fn episode_seed(run_seed: u64, scenario: &str, episode: u64) -> u64 {
    safeturn::seed::episode_seed(run_seed, scenario, episode)
}

/// The ego's accelerations (m/s²) the four actions stand for.
#[pyfunction]
fn accelerations() -> Vec<f64> {
    Params::default().ego_actions.to_vec()
}

#[pymodule]
fn _safeturn(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<VecCore>()?;
    m.add_function(wrap_pyfunction!(episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(accelerations, m)?)?;
    m.add("N_FEATURES", safeturn::rl::features::N_FEATURES)?;
    Ok(())
}
