use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::{Args, Parser, Subcommand};

use safeturn::belief::{Qmdp, UpdaterKind, UpdaterSpec};
use safeturn::checker::shield::ShieldKind;
use safeturn::checker::{self, CheckerParams, PsTable, Resolution};
use safeturn::error::{Error, Result};
use safeturn::eval::{self, Controller, EvalRecord};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::{PolicyContext, PolicyKind};
use safeturn::rl::dqn::{self, TrainConfig};
use safeturn::rl::model::QNet;
use safeturn::scenario::Scenario;
use safeturn::scene::Outcome;
use safeturn::sensor::Sensor;
use safeturn::world::sumo::{SumoOptions, SumoWorld, batch};
use safeturn::world::{MirrorWorld, World, WorldKind};

#[derive(Parser)]
#[command(
    name = "safeturn",
    version,
    about = "Safe RL with scene decomposition at a SUMO T-intersection"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args, Clone)]
struct MapArgs {
    /// SUMO network (.net.xml) of the intersection.
    #[arg(long, default_value_os_t = Map::default_paths().0)]
    net: PathBuf,
    /// SUMO route file with the vehicle types and the routes.
    #[arg(long, default_value_os_t = Map::default_paths().1)]
    routes: PathBuf,
}

impl MapArgs {
    fn load(&self, params: &Params) -> Result<Map> {
        Map::load(&self.net, &self.routes, params.window)
    }
}

#[derive(Args, Clone)]
struct TableArgs {
    /// Grid of the model checker: paper (2 m, 2 m/s, pedestrians 1 m), coarse (4 m, 5 m/s,
    /// 2.5 m) or tiny (8 m, 5 m/s, 5 m; small enough to export).
    #[arg(long, default_value = "paper")]
    resolution: String,
    /// Appearance probability of a car per model step (default: the checker's).
    #[arg(long)]
    car_birth: Option<f64>,
    /// Appearance probability of a pedestrian per model step (default: the checker's).
    #[arg(long)]
    ped_birth: Option<f64>,
    /// Directory of cached P_S tables.
    #[arg(long, default_value_os_t = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("cache"))]
    tables: PathBuf,
    /// Directory of the trained Q-networks (safe-rl.json, rl.json).
    #[arg(long, default_value_os_t = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models"))]
    models: PathBuf,
    /// How safe-rule-based, safe-rl and rl weigh the belief's hypotheses (QMDP): presence
    /// (every track, weighted by its presence) or threshold (the original: tracks above the
    /// presence threshold, uniform weights).
    #[arg(long, default_value = "presence")]
    qmdp: String,
    /// The masked policies' shield: budget (the episode's risk budget 1 − λ, carried over
    /// the decisions) or threshold (the paper's per-decision P_S > λ).
    #[arg(long, default_value = "budget")]
    shield: String,
    /// Steps each decision of the masked and learned policies is held (default: the table's
    /// model step, 5; the networks' training repeat).
    #[arg(long)]
    decision_steps: Option<u32>,
}

/// The controller of one episode: policy, belief updater and which episode (`run`, `render`).
#[derive(Args, Clone)]
struct EpisodeArgs {
    #[arg(long, default_value = "rule-based")]
    policy: String,
    /// Belief updater the policy acts on: previous, ensemble or particle.
    #[arg(long, default_value = "previous")]
    updater: String,
    /// Directory of the trained belief ensemble (safeturn train-belief).
    #[arg(id = "belief_models", long = "belief-models", default_value_os_t = default_models())]
    models: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Episode index within the run seed (the evaluator's episode numbering).
    #[arg(long, default_value_t = 0)]
    episode: u64,
    #[command(flatten)]
    map: MapArgs,
    #[command(flatten)]
    table: TableArgs,
}

/// [`EpisodeArgs`] parsed and loaded.
struct Episode {
    pk: PolicyKind,
    uk: UpdaterKind,
    spec: UpdaterSpec,
    map: Arc<Map>,
    ctx: PolicyContext,
    seed: u64,
    episode: u64,
}

impl EpisodeArgs {
    fn resolve(&self, params: &Params) -> Result<Episode> {
        let pk = PolicyKind::parse(&self.policy)?;
        let uk = UpdaterKind::parse(&self.updater)?;
        let spec = UpdaterSpec::load(uk, &self.models)?;
        let map = Arc::new(self.map.load(params)?);
        let ctx = self.table.context(&map, params, &[pk])?;
        Ok(Episode {
            pk,
            uk,
            spec,
            map,
            ctx,
            seed: self.seed,
            episode: self.episode,
        })
    }
}

impl TableArgs {
    /// The same options for a SUMO worker process.
    fn worker_args(&self) -> Vec<String> {
        let mut a = vec![
            "--resolution".to_string(),
            self.resolution.clone(),
            "--tables".into(),
            self.tables.display().to_string(),
            "--models".into(),
            self.models.display().to_string(),
            "--qmdp".into(),
            self.qmdp.clone(),
            "--shield".into(),
            self.shield.clone(),
        ];
        if let Some(k) = self.decision_steps {
            a.extend(["--decision-steps".into(), k.to_string()]);
        }
        if let Some(p) = self.car_birth {
            a.extend(["--car-birth".into(), p.to_string()]);
        }
        if let Some(p) = self.ped_birth {
            a.extend(["--ped-birth".into(), p.to_string()]);
        }
        a
    }

    fn checker(&self) -> Result<CheckerParams> {
        let res = match self.resolution.as_str() {
            "paper" => Resolution::PAPER,
            "coarse" => Resolution::COARSE,
            "tiny" => Resolution::TINY,
            other => {
                return Err(Error::InvalidArgument(format!(
                    "unknown resolution '{other}'; valid: paper, coarse, tiny"
                )));
            }
        };
        let d = CheckerParams::default();
        let birth = |p: Option<f64>, default: f64, flag: &str| match p {
            Some(p) if !(0.0..=1.0).contains(&p) => Err(Error::InvalidArgument(format!(
                "--{flag} must be a probability, got {p}"
            ))),
            Some(p) => Ok(p),
            None => Ok(default),
        };
        Ok(CheckerParams {
            res,
            car_birth: birth(self.car_birth, d.car_birth, "car-birth")?,
            ped_birth: birth(self.ped_birth, d.ped_birth, "ped-birth")?,
            ..d
        })
    }

    /// The policies' context: the P_S table if one of them needs it.
    fn context(
        &self,
        map: &Map,
        params: &Params,
        policies: &[PolicyKind],
    ) -> Result<PolicyContext> {
        if self.decision_steps == Some(0) {
            return Err(Error::InvalidArgument(
                "--decision-steps must be at least 1".into(),
            ));
        }
        let mut ctx = PolicyContext {
            qmdp: Qmdp::parse(&self.qmdp)?,
            shield: ShieldKind::parse(&self.shield)?,
            decision_steps: self.decision_steps,
            ..PolicyContext::default()
        };
        for p in policies {
            let Some(name) = p.model_name() else { continue };
            let net = Arc::new(QNet::load(
                &self.models.join(format!("{name}.json")),
                &params.ego_actions,
            )?);
            match p {
                PolicyKind::SafeRl => ctx.safe_rl = Some(net),
                _ => ctx.rl = Some(net),
            }
        }
        if policies.iter().any(|p| p.needs_table()) {
            ctx.table = Some(self.table(map, params)?);
        }
        Ok(ctx)
    }

    /// The P_S table at this resolution, loaded from the cache or built.
    fn table(&self, map: &Map, params: &Params) -> Result<checker::SharedTable> {
        let checker = self.checker()?;
        let cached = PsTable::cache_path(&self.tables, map, params, &checker)?.exists();
        if !cached {
            eprintln!(
                "building the P_S table (cached in {} for later runs)",
                self.tables.display()
            );
        }
        let (table, _) = PsTable::load_or_build(&self.tables, map, params, &checker, true)?;
        Ok(Arc::new(table))
    }
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate policies on scenarios, many episodes in parallel; prints a table and writes JSON.
    Eval {
        #[arg(long, default_value = "mirror")]
        world: String,
        /// a|b|c|d|e|all, or a comma-separated list.
        #[arg(long, default_value = "all")]
        scenario: String,
        /// Comma-separated list of policies.
        #[arg(long, default_value = "rule-based")]
        policy: String,
        /// Belief updaters the policy acts on, comma-separated: previous (the latest
        /// observation), ensemble (the RNN ensemble of --models), particle (particle filter).
        #[arg(long, default_value = "previous")]
        updater: String,
        /// Directory of the trained belief ensemble (safeturn train-belief).
        #[arg(id = "belief_models", long = "belief-models", default_value_os_t = default_models())]
        models: PathBuf,
        #[arg(long, default_value_t = 1000)]
        episodes: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Mirror: worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// JSON output: one record per (scenario, policy, updater), rewritten after each; every
        /// episode's outcome goes to FILE.episodes.jsonl beside it.
        #[arg(long)]
        out: Option<PathBuf>,
        /// SUMO: worker processes, each owning one libsumo. Results do not depend on it.
        #[arg(long, default_value_t = 2)]
        workers: usize,
        #[command(flatten)]
        sumo: SumoArgs,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
    },
    /// Train a Q-network on the canonical scenario (double DQN): masked (safe RL, within A_safe
    /// of the P_S table, reward 1 at the goal) or plain (reward -1 collision, +1 goal). Writes
    /// NAME.json (the best network by evaluation), NAME.last.json, NAME.curve.csv,
    /// NAME.curve.svg and NAME.train.json (settings, wall time, figures).
    #[command(group = clap::ArgGroup::new("mode").required(true).args(["masked", "plain"]))]
    Train {
        /// Masked (safe-RL) training.
        #[arg(long)]
        masked: bool,
        /// Plain RL training, no mask.
        #[arg(long)]
        plain: bool,
        /// Training decisions (environment transitions).
        #[arg(long, default_value_t = 300_000)]
        steps: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output path without extension, e.g. models/safe-rl.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 5e-4)]
        lr: f32,
        #[arg(long, default_value_t = 32)]
        batch: usize,
        /// Discount per decision.
        #[arg(long, default_value_t = 0.95)]
        gamma: f32,
        #[arg(long, default_value_t = 400_000)]
        buffer: usize,
        /// Simulator steps (0.1 s) per training decision.
        #[arg(long, default_value_t = 5)]
        action_repeat: u32,
        #[arg(long, default_value_t = 1)]
        train_freq: u64,
        /// Target-network copy period (gradient steps).
        #[arg(long, default_value_t = 2000)]
        target_update: u64,
        /// Fraction of the steps over which ε decays linearly from 1 to 0.01.
        #[arg(long, default_value_t = 0.5)]
        eps_fraction: f64,
        /// Prioritized replay (α 0.6, β 0.4, ε 1e-3).
        #[arg(long)]
        prioritized: bool,
        /// Birth probability of a car and of a pedestrian per 0.1 s step.
        #[arg(long, default_value_t = 0.1)]
        birth: f64,
        /// Reward of a collision (the goal gives +1).
        #[arg(long, default_value_t = -1.0, allow_hyphen_values = true)]
        collision_reward: f32,
        /// Evaluations during training (evenly spaced, the last at the end).
        #[arg(long, default_value_t = 20)]
        evals: u64,
        /// Episodes per evaluation.
        #[arg(long, default_value_t = 200)]
        eval_episodes: u64,
        /// Threads of the periodic evaluation (training itself is single-threaded).
        #[arg(long)]
        threads: Option<usize>,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
    },
    /// Redraw a learning curve (NAME.curve.csv) as SVG.
    Plot {
        #[arg(long)]
        curve: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value = "learning curve")]
        title: String,
    },
    /// Build (or load from the cache) the model checker's P_S table and print its figures.
    Check {
        /// Rebuild even if a cached table exists.
        #[arg(long)]
        force: bool,
        /// Export the model's part reachable from the ego's start (every car with no
        /// pedestrian, every pedestrian with no car) in Storm's explicit format to DIR.
        #[arg(long)]
        export: Option<PathBuf>,
        /// With --export: check the export with stormpy (scripts/setup-storm.sh) and compare.
        #[arg(long, requires = "export")]
        storm: bool,
        /// Monte Carlo validation: follow the safest policy in the mirror from N sampled states.
        #[arg(long)]
        validate: Option<usize>,
        /// Episodes per sampled state for --validate.
        #[arg(long, default_value_t = 20)]
        validate_episodes: u32,
        /// With --validate: write the reliability plot to FILE.svg and FILE.png.
        #[arg(long, requires = "validate")]
        validate_plot: Option<PathBuf>,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
    },
    /// Run one episode and optionally write a per-step, per-entity trace.
    Run {
        #[arg(long, default_value = "mirror")]
        world: String,
        #[arg(long, default_value = "e")]
        scenario: String,
        #[command(flatten)]
        ep: EpisodeArgs,
        /// CSV trace of the ground truth and of the observations, per step and entity.
        #[arg(long)]
        trace: Option<PathBuf>,
        #[command(flatten)]
        sumo: SumoArgs,
        /// SUMO: floating-car-data output (SUMO's --fcd-output).
        #[arg(long)]
        fcd: Option<PathBuf>,
        /// SUMO: SUMO's collision output (--collision-output).
        #[arg(long)]
        collisions: Option<PathBuf>,
        /// SUMO: watch the episode in sumo-gui (needs a display).
        #[arg(long)]
        gui: bool,
        /// SUMO: delay between GUI steps (ms).
        #[arg(long, default_value_t = 100)]
        gui_delay: u32,
    },
    /// Draw one step of an episode as SVG: lanes, crossings, buildings, the ego, true and
    /// observed road users, phantoms and sight lines.
    Render {
        #[arg(long, default_value = "mirror")]
        world: String,
        #[arg(long, default_value = "b")]
        scenario: String,
        #[command(flatten)]
        ep: EpisodeArgs,
        /// Step to draw (the last step is drawn if the episode ends earlier).
        #[arg(long, default_value_t = 0)]
        step: u32,
        #[arg(long, default_value = "scene.svg")]
        out: PathBuf,
    },
    /// Write a building as a SUMO additional file of `<poly>` shapes (the mirror's geometry).
    Obstacles {
        /// west|east
        #[arg(long)]
        side: String,
        /// Width of the building along the main road (m).
        #[arg(long, default_value_t = 18.75)]
        width: f64,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        map: MapArgs,
    },
    /// Print the table of one or more evaluation files (`eval --out`, mirror or SUMO), in
    /// order; --out writes their records as one file.
    Table {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also compare the mirror's and SUMO's records of the same cells (steps within 10 %,
        /// collision and timeout rates within each other's 95 % intervals).
        #[arg(long)]
        compare_worlds: bool,
    },
    /// Print what the map derived from the network: routes, priorities, conflicts, crossings.
    Map {
        #[command(flatten)]
        map: MapArgs,
    },
    /// Train the belief ensemble (five LSTMs per entity kind, each on its own simulated
    /// trajectories); writes the weights, their settings and the loss curve (CSV and SVG).
    TrainBelief {
        #[arg(long, default_value_t = 5)]
        members: usize,
        /// Trajectories per member (the paper: 3000).
        #[arg(long, default_value_t = 300)]
        trajectories: usize,
        /// Validation trajectories (shared by the members).
        #[arg(long, default_value_t = 60)]
        validation: usize,
        /// LSTM hidden units (the original: 128).
        #[arg(long, default_value_t = 64)]
        hidden: usize,
        /// Units of the dense layer (the original: 64).
        #[arg(long, default_value_t = 32)]
        dense: usize,
        #[arg(long, default_value_t = 10)]
        epochs: usize,
        /// Sequences per Adam step.
        #[arg(long, default_value_t = 8)]
        batch: usize,
        #[arg(long, default_value_t = 2e-3)]
        lr: f32,
        /// Steps per trajectory (0.1 s each).
        #[arg(long, default_value_t = 400)]
        steps: u32,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Sensor of the data: evaluation, original, default or perfect.
        #[arg(long, default_value = "evaluation")]
        sensor: String,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Train the joint car + pedestrian model (one network per member, 21 inputs, 12
        /// outputs) instead of per-entity trackers. It is measured by track-eval
        /// --joint-models, not usable as --updater.
        #[arg(long)]
        joint: bool,
        /// Kinds of per-entity trackers to train, comma-separated (car, pedestrian). A file
        /// with one kind is for study (track-eval --nets), not for the updater.
        #[arg(long, default_value = "car,pedestrian")]
        kinds: String,
        #[arg(long, default_value_os_t = default_models())]
        out: PathBuf,
        #[command(flatten)]
        map: MapArgs,
    },
    /// Tracking accuracy of belief updaters on held-out trajectories: position RMSE of visible
    /// and occluded road users, presence Brier score and AUC.
    TrackEval {
        #[arg(long, default_value = "previous,ensemble,particle")]
        updater: String,
        #[arg(long, default_value_os_t = default_models())]
        models: PathBuf,
        #[arg(long, default_value_t = 200)]
        trajectories: usize,
        /// Seed of the held-out data (the training data use the model's seed).
        #[arg(long, default_value_t = 1001)]
        seed: u64,
        #[arg(long, default_value = "evaluation")]
        sensor: String,
        #[arg(long, default_value_t = 400)]
        steps: u32,
        /// Switch off the ensemble's visibility gate and track confirmation (the original's
        /// bookkeeping).
        #[arg(long)]
        no_gate: bool,
        /// Also score the joint car + pedestrian model in this directory (train-belief
        /// --joint), as the row "joint": car slot = the trajectory's car, pedestrian slot = its
        /// pedestrian.
        #[arg(long)]
        joint_models: Option<PathBuf>,
        /// Instead of the updaters, score the networks of these model directories
        /// (comma-separated) without the bookkeeping: members' mean prediction against the
        /// truth, per kind.
        #[arg(long, value_delimiter = ',')]
        nets: Vec<PathBuf>,
        /// JSON output.
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        map: MapArgs,
    },
    /// The paper's Fig. 4: an occluded car tracked by the belief updater over several frames
    /// (predicted positions of the hypotheses and a presence gauge), as one SVG.
    RenderBelief {
        #[arg(long, default_value = "b")]
        scenario: String,
        #[arg(long, default_value = "ensemble")]
        updater: String,
        #[arg(long, default_value_os_t = default_models())]
        models: PathBuf,
        /// Ego policy: stay (wait at the stop line, as the paper's figure) or rule-based.
        #[arg(long, default_value = "stay")]
        ego: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, default_value_t = 0)]
        episode: u64,
        /// Steps to draw, comma-separated.
        #[arg(long, default_value = "0,10,20,30,40,50")]
        frames: String,
        #[arg(long, default_value = "docs/fig4_belief.svg")]
        out: PathBuf,
        #[command(flatten)]
        map: MapArgs,
    },
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// Run the same seeded episodes on the mirror and on SUMO and compare them behaviour by
    /// behaviour: prints a table, writes fidelity.json, table.txt and plots to --out.
    Fidelity {
        #[command(flatten)]
        args: safeturn::fidelity::Args,
        #[command(flatten)]
        sumo: SumoArgs,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
    },
    /// The evaluation report: Fig. 7, Fig. 6, the P_S calibration and the tables, as a static
    /// HTML page with SVG and PNG figures and a markdown fragment (docs/report.md).
    Report(safeturn::report::Args),
    /// Internal: one SUMO worker process of `eval --world sumo` (JSON lines on stdin/stdout).
    #[command(hide = true)]
    SumoWorker {
        #[command(flatten)]
        sumo: SumoArgs,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
    },
}

/// The SUMO API a build drives by default: the C++ one when it is linked in.
const DEFAULT_SUMO_API: &str = if cfg!(feature = "sumo-cpp") {
    "cpp"
} else {
    "python"
};

#[derive(Args, Clone)]
struct SumoArgs {
    /// SUMO: configuration to load instead of sumo/scenario_<name>.sumocfg.
    #[arg(long)]
    sumocfg: Option<PathBuf>,
    /// SUMO: how to drive it: python (libsumo embedded with pyo3; the default build) or cpp (C
    /// shim over SUMO's C++ API; the default of a build with --features sumo-cpp).
    #[arg(long, default_value = DEFAULT_SUMO_API)]
    sumo_api: String,
}

impl SumoArgs {
    fn options(&self) -> Result<SumoOptions> {
        let cpp = match self.sumo_api.as_str() {
            "python" => false,
            "cpp" => true,
            other => {
                return Err(Error::InvalidArgument(format!(
                    "--sumo-api {other}: valid are python, cpp"
                )));
            }
        };
        Ok(SumoOptions {
            config: self.sumocfg.clone(),
            cpp,
            ..SumoOptions::default()
        })
    }

    /// The same choice for a worker process.
    fn worker_args(&self) -> Vec<String> {
        let mut a = vec!["--sumo-api".to_string(), self.sumo_api.clone()];
        if let Some(c) = &self.sumocfg {
            a.extend(["--sumocfg".into(), c.display().to_string()]);
        }
        a
    }
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Decision time of one policy call (decomposition, P_S lookups, Q evaluations) with 1 to
    /// 10 cars and one pedestrian, one thread (the paper's Fig. 6).
    Decision {
        /// Calls per configuration.
        #[arg(long, default_value_t = 2000)]
        calls: u64,
        /// Comma-separated policies to time.
        #[arg(long, default_value = "safe-rl,rl")]
        policy: String,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
    },
    /// Mirror simulator throughput with the rule-based ego: episodes/s and entity-steps/s.
    Mirror {
        #[arg(long, default_value = "e")]
        scenario: String,
        #[arg(long, default_value_t = 2000)]
        episodes: u64,
        #[command(flatten)]
        map: MapArgs,
    },
    /// SUMO: bare libsumo stepping vs the full controller loop, measured in one run.
    Sumo {
        #[arg(long, default_value = "e")]
        scenario: String,
        #[arg(long, default_value_t = 200)]
        episodes: u64,
        #[command(flatten)]
        sumo: SumoArgs,
        #[command(flatten)]
        map: MapArgs,
    },
    /// Belief update cost per step with 10 cars and 1 pedestrian, for each updater.
    Updater {
        #[arg(long, default_value = "previous,ensemble,particle")]
        updater: String,
        #[arg(long, default_value_os_t = default_models())]
        models: PathBuf,
        /// Steps per episode of the benchmark.
        #[arg(long, default_value_t = 200)]
        steps: u32,
        #[arg(long, default_value_t = 5)]
        episodes: u32,
        #[command(flatten)]
        map: MapArgs,
    },
    /// Sensor cost per call on a crowded scene (10 cars, 10 pedestrians, two buildings).
    Sensor {
        /// Number of sensor calls per configuration.
        #[arg(long, default_value_t = 200_000)]
        calls: u64,
        #[command(flatten)]
        map: MapArgs,
    },
}

fn default_models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/belief")
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

fn run(cli: Cli) -> Result<()> {
    let params = Params::default();
    match cli.command {
        Command::Eval {
            world,
            scenario,
            policy,
            episodes,
            updater,
            models,
            seed,
            threads,
            out,
            workers,
            sumo,
            map,
            table,
        } => {
            let kind = WorldKind::parse(&world)?;
            if kind == WorldKind::Sumo {
                return eval_sumo(
                    &scenario, &policy, &updater, episodes, seed, workers, out, &sumo, &map, &table,
                );
            }
            let scenarios = Scenario::parse_list(&scenario)?;
            let policies = PolicyKind::parse_list(&policy)?;
            let specs = UpdaterKind::parse_list(&updater)?
                .into_iter()
                .map(|k| UpdaterSpec::load(k, &models))
                .collect::<Result<Vec<_>>>()?;
            if episodes == 0 {
                return Err(Error::InvalidArgument(
                    "--episodes must be at least 1".into(),
                ));
            }
            let map = Arc::new(map.load(&params)?);
            let ctx = table.context(&map, &params, &policies)?;
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads.unwrap_or(0))
                .build()
                .map_err(|e| Error::Other(format!("thread pool: {e}")))?;
            let mut records: Vec<EvalRecord> = Vec::new();
            let episodes_file = out.as_deref().map(batch::episodes_path);
            if let Some(path) = &episodes_file {
                // A fresh run: the episodes of each record are appended after it.
                let werr = |e| Error::Write {
                    path: path.clone(),
                    source: e,
                };
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(werr)?;
                }
                std::fs::File::create(path).map_err(werr)?;
            }
            for sc in &scenarios {
                for &pk in &policies {
                    for spec in &specs {
                        let pb = eval::progress_bar(episodes);
                        pb.set_prefix(format!("{} {} {}", sc.name, pk.name(), spec.name()));
                        let (results, rec) = pool.install(|| {
                            eval::evaluate(&map, &params, sc, pk, &ctx, spec, episodes, seed, &pb)
                        })?;
                        pb.finish_and_clear();
                        if let Some(path) = &episodes_file {
                            let lines: Vec<batch::EpisodeRecord> = results
                                .iter()
                                .map(|r| batch::EpisodeRecord::mirror(&rec, r))
                                .collect();
                            eval::append_jsonl(path, &lines)?;
                        }
                        records.push(rec);
                        if let Some(path) = &out {
                            eval::write_json_atomic(path, &records)?;
                        }
                    }
                }
            }
            print!("{}", eval::format_table(&records));
            if let Some(path) = &out {
                println!("wrote {}", path.display());
            }
            if let Some(path) = &episodes_file {
                println!("episodes: {}", path.display());
            }
            Ok(())
        }
        Command::Fidelity {
            args,
            sumo,
            map,
            table,
        } => {
            let cfg = args.config(sumo.options()?)?;
            let map = Arc::new(map.load(&params)?);
            let ctx = table.context(&map, &params, &[cfg.policy])?;
            safeturn::fidelity::command(&map, &params, &cfg, &ctx, &args.out)
        }
        Command::Run {
            world,
            scenario,
            ep,
            trace,
            sumo,
            fcd,
            collisions,
            gui,
            gui_delay,
        } => {
            let kind = WorldKind::parse(&world)?;
            let sc = Scenario::get(&scenario)?;
            let Episode {
                pk,
                uk,
                spec,
                map,
                ctx,
                seed,
                episode,
            } = ep.resolve(&params)?;
            let mut w: Box<dyn World> = match kind {
                WorldKind::Mirror => Box::new(MirrorWorld::new(map.clone(), params, sc.clone())),
                WorldKind::Sumo => Box::new(SumoWorld::new(
                    map.clone(),
                    params,
                    sc.clone(),
                    SumoOptions {
                        fcd: fcd.clone(),
                        collisions: collisions.clone(),
                        gui,
                        gui_delay_ms: gui_delay,
                        ..sumo.options()?
                    },
                )?),
            };
            let mut sensor = Sensor::new(sc.sensor)?;
            let mut upd = spec.build(&sc.sensor)?;
            let mut pol = pk.build(&ctx)?;
            let ep_seed = safeturn::seed::episode_seed(seed, sc.name, episode);
            let mut writer = match &trace {
                Some(p) => Some(TraceWriter::create(p)?),
                None => None,
            };
            let mut werr = None;
            let ctl = Controller {
                sensor: &mut sensor,
                updater: upd.as_mut(),
                policy: pol.as_mut(),
            };
            let (outcome, steps) = eval::run_episode(w.as_mut(), ctl, &params, ep_seed, |v| {
                if let Some(tw) = writer.as_mut() {
                    let r = tw
                        .write_scene(&map, v.truth, params.ego_actions[v.action], false)
                        .and_then(|_| tw.write_scene(&map, &v.observation.scene, f64::NAN, true));
                    if let Err(e) = r {
                        werr.get_or_insert(e);
                    }
                }
            })?;
            if let Some(e) = werr {
                return Err(e);
            }
            if let Some(mut tw) = writer {
                tw.write_scene(&map, w.scene(), f64::NAN, false)?;
                tw.finish()?;
            }
            println!(
                "scenario {} policy {} updater {} seed {} episode {}: {} after {} steps ({:.1} s)",
                sc.name,
                pk.name(),
                uk.name(),
                seed,
                episode,
                match outcome {
                    Outcome::Goal => "goal",
                    Outcome::Collision => "COLLISION",
                    Outcome::Timeout => "timeout",
                    Outcome::Running => "running",
                },
                steps,
                f64::from(steps) * params.dt
            );
            if let Some(p) = trace {
                println!("trace: {}", p.display());
            }
            drop(w); // closes SUMO, which flushes its outputs
            for (what, p) in [("fcd", fcd), ("collisions", collisions)] {
                if let Some(p) = p {
                    println!("{what}: {}", p.display());
                }
            }
            Ok(())
        }
        Command::Train {
            masked,
            plain: _,
            steps,
            seed,
            out,
            lr,
            batch,
            gamma,
            buffer,
            action_repeat,
            train_freq,
            target_update,
            eps_fraction,
            prioritized,
            birth,
            collision_reward,
            evals,
            eval_episodes,
            threads,
            map,
            table,
        } => {
            let mut cfg = TrainConfig::new(masked, steps, seed);
            cfg.lr = lr;
            cfg.batch = batch;
            cfg.gamma = gamma;
            cfg.buffer = buffer;
            cfg.action_repeat = action_repeat;
            cfg.train_freq = train_freq;
            cfg.target_update = target_update;
            cfg.eps_fraction = eps_fraction;
            cfg.prioritized = prioritized.then(Default::default);
            cfg.birth = birth;
            cfg.collision_reward = collision_reward;
            cfg.eval_every = (steps / evals.max(1)).max(1);
            cfg.eval_episodes = eval_episodes.max(1);
            cfg.validate()?;
            let map = Arc::new(map.load(&params)?);
            let ps = if masked {
                Some(table.table(&map, &params)?)
            } else {
                None
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads.unwrap_or(0))
                .build()
                .map_err(|e| Error::Other(format!("thread pool: {e}")))?;
            train_command(&map, &params, ps, &cfg, &out, &table, &pool)
        }
        Command::Plot { curve, out, title } => {
            let c = safeturn::rl::plot::read_csv(&curve)?;
            if c.is_empty() {
                return Err(Error::InvalidArgument(format!(
                    "{} has no rows",
                    curve.display()
                )));
            }
            std::fs::write(&out, safeturn::rl::plot::svg(&c, &title)).map_err(|e| {
                Error::Write {
                    path: out.clone(),
                    source: e,
                }
            })?;
            println!("wrote {}", out.display());
            Ok(())
        }
        Command::Check {
            force,
            export,
            storm,
            validate,
            validate_episodes,
            validate_plot,
            map,
            table,
        } => {
            let map = map.load(&params)?;
            let checker = table.checker()?;
            if let Some(dir) = export {
                return export_and_compare(&map, &params, &checker, &dir, storm);
            }
            if let Some(n) = validate {
                let map = Arc::new(map);
                let (t, _) = PsTable::load_or_build(&table.tables, &map, &params, &checker, true)?;
                return run_validation(
                    &map,
                    &params,
                    &t,
                    n,
                    validate_episodes,
                    validate_plot.as_deref(),
                );
            }
            let path = PsTable::cache_path(&table.tables, &map, &params, &checker)?;
            if path.exists() && !force {
                let t = PsTable::load_or_build(&table.tables, &map, &params, &checker, false)?.0;
                println!("cached table {} ({} states)", path.display(), t.meta.states);
                if let Some(s) = t.meta.stats {
                    print_check_stats(&s);
                }
                return Ok(());
            }
            let (t, stats) = checker::build_table(&map, &params, &checker, true)?;
            t.save(&path)?;
            println!("wrote {}", path.display());
            print_check_stats(&stats);
            Ok(())
        }
        Command::Render {
            world,
            scenario,
            ep,
            step,
            out,
        } => {
            WorldKind::parse(&world)?;
            let sc = Scenario::get(&scenario)?;
            let Episode {
                pk,
                uk,
                spec,
                map,
                ctx,
                seed,
                episode,
            } = ep.resolve(&params)?;
            let frame = safeturn::render::capture(
                &map,
                &params,
                &sc,
                pk,
                &ctx,
                &spec,
                safeturn::seed::episode_seed(seed, sc.name, episode),
                step,
            )?;
            let title = format!(
                "scenario {} · seed {seed} · episode {episode} · step {} ({:.1} s) · {} + {}",
                sc.name,
                frame.truth.step,
                f64::from(frame.truth.step) * params.dt,
                pk.name(),
                uk.name()
            );
            let svg = safeturn::render::svg(&map, &frame, &title);
            std::fs::write(&out, svg).map_err(|e| Error::Write {
                path: out.clone(),
                source: e,
            })?;
            let blocked = frame.sight_lines.iter().filter(|l| !l.visible).count();
            println!(
                "wrote {} (step {}, {} road users, {} occluded, {} observed, {} phantoms)",
                out.display(),
                frame.truth.step,
                frame.sight_lines.len(),
                blocked,
                frame.observation.real_count(),
                frame.observation.phantom_count()
            );
            Ok(())
        }
        Command::Obstacles {
            side,
            width,
            out,
            map,
        } => {
            use safeturn::obstacles::{Side, building, to_poly_xml};
            let side = match side.as_str() {
                "west" => Side::West,
                "east" => Side::East,
                _ => {
                    return Err(Error::InvalidArgument(format!(
                        "unknown side '{side}'; valid: west, east"
                    )));
                }
            };
            let map = map.load(&params)?;
            let xml = to_poly_xml(&[building(&map, side, width)?]);
            std::fs::write(&out, xml).map_err(|e| Error::Write {
                path: out.clone(),
                source: e,
            })?;
            println!("wrote {}", out.display());
            Ok(())
        }
        Command::Table {
            files,
            out,
            compare_worlds,
        } => {
            let mut records: Vec<EvalRecord> = Vec::new();
            for f in &files {
                let text = std::fs::read_to_string(f).map_err(|e| Error::io(f, e))?;
                let recs: Vec<EvalRecord> = serde_json::from_str(&text).map_err(|e| {
                    Error::InvalidArgument(format!(
                        "{} is not an evaluation file (a JSON array written by safeturn eval --out): {e}",
                        f.display()
                    ))
                })?;
                records.extend(recs);
            }
            print!("{}", eval::format_table(&records));
            if compare_worlds {
                print!("\n{}", eval::format_world_comparison(&records));
            }
            if let Some(p) = &out {
                eval::write_json_atomic(p, &records)?;
                println!("wrote {}", p.display());
            }
            Ok(())
        }
        Command::Map { map } => {
            let map = map.load(&params)?;
            print!("{}", map.describe());
            Ok(())
        }
        Command::Bench {
            what:
                BenchCommand::Mirror {
                    scenario,
                    episodes,
                    map,
                },
        } => {
            let sc = Scenario::get(&scenario)?;
            let map = Arc::new(map.load(&params)?);
            bench_mirror(&map, &params, &sc, episodes)
        }
        Command::TrainBelief {
            members,
            trajectories,
            validation,
            hidden,
            dense,
            epochs,
            batch,
            lr,
            steps,
            seed,
            sensor,
            threads,
            joint,
            kinds,
            out,
            map,
        } => {
            use safeturn::belief::{dataset, encode::Variant, ensemble::EnsembleModel, train};
            let spec = dataset::parse_sensor(&sensor)?;
            let map = Arc::new(map.load(&params)?);
            let cfg = train::TrainConfig {
                members,
                trajectories,
                validation,
                hidden,
                dense,
                epochs,
                batch,
                lr,
                seed,
                data: dataset::DataConfig {
                    trajectories,
                    steps,
                    seed,
                    birth: 0.05,
                    sensor: spec,
                },
                sensor_name: sensor.clone(),
                variant: if joint {
                    Variant::Joint
                } else {
                    Variant::PerEntity
                },
                kinds: train::parse_kinds(&kinds)?,
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads.unwrap_or(0))
                .build()
                .map_err(|e| Error::Other(format!("thread pool: {e}")))?;
            let pb = indicatif::ProgressBar::new(1);
            pb.set_style(
                indicatif::ProgressStyle::with_template(
                    "{msg:>10} [{elapsed_precise}] {wide_bar} {pos}/{len} sequences ({per_sec}, eta {eta})",
                )
                .expect("template"),
            );
            let (mut model, curve) = pool.install(|| train::train(&map, &params, &cfg, &pb))?;
            pb.finish_and_clear();
            let path = model.save(&out)?;
            let write = |name: &str, text: String| -> Result<()> {
                let p = out.join(name);
                std::fs::write(&p, text).map_err(|e| Error::Write { path: p, source: e })
            };
            write("loss_curve.csv", train::curve_csv(&curve))?;
            write("loss_curve.svg", train::curve_svg(&curve))?;
            let loaded = EnsembleModel::load(&out)?;
            if !loaded.same_weights(&model) || loaded.meta != model.meta {
                return Err(Error::Other(format!(
                    "{}: the reloaded model differs from the trained one",
                    path.display()
                )));
            }
            println!(
                "wrote {} ({} variant: {} car + {} pedestrian + {} joint networks, {} parameters each, checksum {}), reload bit-identical; {:.0} s",
                path.display(),
                model.meta.variant.name(),
                model.car.len(),
                model.ped.len(),
                model.joint.len(),
                model.meta.shape.len(),
                model.meta.checksum,
                model.meta.train_seconds
            );
            for p in curve.iter().filter(|p| p.epoch == epochs) {
                println!(
                    "  {:<10} member {}: train loss {:.4}, validation loss {:.4}",
                    p.kind, p.member, p.train_loss, p.val_loss
                );
            }
            Ok(())
        }
        Command::TrackEval {
            updater,
            models,
            trajectories,
            seed,
            sensor,
            steps,
            no_gate,
            joint_models,
            nets,
            out,
            map,
        } => {
            use safeturn::belief::{dataset, encode::Variant, ensemble, tracking};
            let spec = dataset::parse_sensor(&sensor)?;
            let map = Arc::new(map.load(&params)?);
            let kinds = UpdaterKind::parse_list(&updater)?;
            let cfg = dataset::DataConfig {
                trajectories,
                steps,
                seed,
                birth: 0.05,
                sensor: spec,
            };
            let episodes = dataset::simulate_many(&map, &params, &cfg, 0..trajectories as u64)?;
            if !nets.is_empty() {
                let mut rows = Vec::new();
                for dir in &nets {
                    let m = ensemble::EnsembleModel::load(dir)?;
                    rows.extend(tracking::evaluate_nets(
                        &map,
                        &episodes,
                        &m,
                        &dir.display().to_string(),
                    ));
                }
                println!(
                    "network level, {trajectories} held-out trajectories (seed {seed}, sensor {sensor})"
                );
                print!("{}", tracking::net_table(&rows));
                if let Some(p) = &out {
                    eval::write_json_atomic(p, &rows)?;
                    println!("wrote {}", p.display());
                }
                return Ok(());
            }
            let joint = joint_models
                .as_ref()
                .map(|d| ensemble::EnsembleModel::load_variant(d, Variant::Joint).map(Arc::new))
                .transpose()?;
            let specs = kinds
                .into_iter()
                .map(|k| {
                    UpdaterSpec::load(k, &models).map(|mut s| {
                        s.visibility_gate = !no_gate;
                        s
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            use rayon::prelude::*;
            let mut rows = specs
                .par_iter()
                .map(|s| tracking::evaluate(&map, &episodes, s, &spec, seed))
                .collect::<Result<Vec<_>>>()?;
            if let Some(m) = joint {
                let mut u = ensemble::JointUpdater::new(m)?;
                u.visibility_gate = !no_gate;
                rows.push(tracking::evaluate_updater(
                    &map,
                    &episodes,
                    "joint",
                    Box::new(u),
                    seed,
                ));
            }
            println!(
                "{} held-out trajectories (seed {seed}, sensor {sensor}), {} steps",
                trajectories,
                rows.first().map_or(0, |r| r.steps)
            );
            print!("{}", tracking::table(&rows));
            if let Some(p) = &out {
                eval::write_json_atomic(p, &rows)?;
                println!("wrote {}", p.display());
            }
            Ok(())
        }
        Command::RenderBelief {
            scenario,
            updater,
            models,
            ego,
            seed,
            episode,
            frames,
            out,
            map,
        } => {
            let sc = Scenario::get(&scenario)?;
            let uk = UpdaterKind::parse(&updater)?;
            let spec = UpdaterSpec::load(uk, &models)?;
            let stay = match ego.as_str() {
                "stay" => true,
                "rule-based" => false,
                _ => {
                    return Err(Error::InvalidArgument(format!(
                        "unknown --ego '{ego}'; valid: stay, rule-based"
                    )));
                }
            };
            let frames: Vec<u32> = frames
                .split(',')
                .map(|f| {
                    f.trim().parse::<u32>().map_err(|_| {
                        Error::InvalidArgument(format!("--frames: '{f}' is not a step number"))
                    })
                })
                .collect::<Result<_>>()?;
            let map = Arc::new(map.load(&params)?);
            let ep_seed = safeturn::seed::episode_seed(seed, sc.name, episode);
            let snaps = safeturn::render::capture_belief(
                &map, &params, &sc, &spec, ep_seed, stay, &frames,
            )?;
            let title = format!(
                "scenario {} · seed {seed} · episode {episode} · {} updater · ego {}",
                sc.name,
                spec.name(),
                ego
            );
            let svg = safeturn::render::belief_svg(&map, &snaps, &title);
            std::fs::write(&out, svg).map_err(|e| Error::Write {
                path: out.clone(),
                source: e,
            })?;
            println!("wrote {} ({} frames)", out.display(), snaps.len());
            Ok(())
        }
        Command::Bench {
            what:
                BenchCommand::Updater {
                    updater,
                    models,
                    steps,
                    episodes,
                    map,
                },
        } => {
            let map = Arc::new(map.load(&params)?);
            let kinds = UpdaterKind::parse_list(&updater)?;
            bench_updater(&map, &params, &kinds, &models, steps, episodes)
        }
        Command::Bench {
            what:
                BenchCommand::Decision {
                    calls,
                    policy,
                    map,
                    table,
                },
        } => {
            let policies = PolicyKind::parse_list(&policy)?;
            let map = map.load(&params)?;
            let ctx = table.context(&map, &params, &policies)?;
            bench_decision(&map, &params, &policies, &ctx, calls)
        }
        Command::Bench {
            what: BenchCommand::Sensor { calls, map },
        } => {
            let map = map.load(&params)?;
            bench_sensor(&map, calls)
        }
        Command::Bench {
            what:
                BenchCommand::Sumo {
                    scenario,
                    episodes,
                    sumo,
                    map,
                },
        } => {
            let sc = Scenario::get(&scenario)?;
            let map = Arc::new(map.load(&params)?);
            bench_sumo(&map, &params, &sc, episodes, sumo.options()?)
        }
        Command::Report(args) => safeturn::report::run(&args),
        Command::SumoWorker { sumo, map, table } => {
            let map = Arc::new(map.load(&params)?);
            let m = map.clone();
            let context = move |pk: PolicyKind| table.context(&m, &params, &[pk]);
            batch::worker_main(map, params, sumo.options()?, &context)
        }
    }
}

/// `eval --world sumo`: worker processes, episodes file for resuming, the mirror's JSON.
#[allow(clippy::too_many_arguments)]
fn eval_sumo(
    scenario: &str,
    policy: &str,
    updater: &str,
    episodes: u64,
    seed: u64,
    workers: usize,
    out: Option<PathBuf>,
    sumo: &SumoArgs,
    map: &MapArgs,
    table: &TableArgs,
) -> Result<()> {
    let scenarios = Scenario::parse_list(scenario)?;
    let policies = PolicyKind::parse_list(policy)?;
    let uk = UpdaterKind::parse(updater)?;
    if episodes == 0 {
        return Err(Error::InvalidArgument(
            "--episodes must be at least 1".into(),
        ));
    }
    if workers == 0 {
        return Err(Error::InvalidArgument(
            "--workers must be at least 1".into(),
        ));
    }
    // Fail early, in this process, when the map, SUMO or a scenario's configuration is broken
    // (otherwise every episode would fail in the workers).
    {
        let params = Params::default();
        let m = Arc::new(map.load(&params)?);
        // Builds (or finds cached) the P_S table a policy needs, before the workers load it.
        table.context(&m, &params, &policies)?;
        let mut w = SumoWorld::new(m, params, scenarios[0].clone(), sumo.options()?)?;
        for sc in &scenarios {
            w.set_scenario(sc.clone());
            w.reset(0)?;
        }
    }
    let mut args = vec![
        "--net".to_string(),
        map.net.display().to_string(),
        "--routes".into(),
        map.routes.display().to_string(),
    ];
    args.extend(sumo.worker_args());
    args.extend(table.worker_args());
    let episodes_file = out.as_deref().map(batch::episodes_path);
    let log = out
        .as_deref()
        .map(|o| PathBuf::from(format!("{}.workers.log", o.with_extension("").display())));
    let spec = batch::WorkerSpec::this_binary(args, log)?;
    let mut records: Vec<batch::SumoEvalRecord> = Vec::new();
    for sc in &scenarios {
        for &pk in &policies {
            let pb = eval::progress_bar(episodes);
            pb.set_prefix(format!("{} {}", sc.name, pk.name()));
            let (_, rec) = batch::evaluate(
                &spec,
                sc,
                pk,
                uk,
                episodes,
                seed,
                workers,
                episodes_file.as_deref(),
                &pb,
            )?;
            pb.finish_and_clear();
            records.push(rec);
            if let Some(path) = &out {
                eval::write_json_atomic(path, &records)?;
            }
        }
    }
    let plain: Vec<EvalRecord> = records.iter().map(|r| r.record.clone()).collect();
    print!("{}", eval::format_table(&plain));
    for r in &records {
        if r.failed > 0
            && let Some(e) = episodes_file
                .as_deref()
                .and_then(|p| batch::read_failures(p, &r.record.scenario).ok())
                .and_then(|v| v.into_iter().next())
        {
            println!("{}: first failure: {e}", r.record.scenario);
        }
        if r.failed > 0 || r.collision_disagreements > 0 {
            println!(
                "{}: {} failed episodes, {} steps where SUMO's collision report and the box test disagreed",
                r.record.scenario, r.failed, r.collision_disagreements
            );
        }
    }
    if let Some(path) = &out {
        println!("wrote {}", path.display());
        if let Some(e) = &episodes_file {
            println!("episodes: {}", e.display());
        }
    }
    Ok(())
}

/// Steps/s of libsumo's own step against the whole controller loop, in one run: the time
/// spent inside `simulation.step` is measured within the loop that also reads the state,
/// spawns the demand, runs the policy and sets the ego's speed.
fn bench_sumo(
    map: &Arc<Map>,
    params: &Params,
    sc: &Scenario,
    episodes: u64,
    opts: SumoOptions,
) -> Result<()> {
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
    let mut upd = safeturn::belief::UpdaterSpec::from(UpdaterKind::Previous).build(&sc.sensor)?;
    let mut policy_time = std::time::Duration::ZERO;
    let mut loop_time = std::time::Duration::ZERO;
    let mut entity_steps = 0u64;
    let mut steps = 0u64;
    let start = Instant::now();
    for ep in 0..episodes {
        let seed = safeturn::seed::episode_seed(99, sc.name, ep);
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
    let step_s = st.step_time.as_secs_f64() * (steps as f64 / st.steps as f64);
    let loop_s = loop_time.as_secs_f64();
    let per = |d: f64| 1e3 * d / steps as f64;
    println!(
        "SUMO benchmark ({} API), scenario {}, rule-based ego, {} episodes, {} steps ({:.1} entities/step)",
        api,
        sc.name,
        episodes,
        steps,
        entity_steps as f64 / steps as f64
    );
    println!(
        "  bare SUMO simulation.step      {:>9.0} steps/s  ({:.4} ms/step)",
        steps as f64 / step_s,
        per(step_s)
    );
    println!(
        "  full controller loop           {:>9.0} steps/s  ({:.4} ms/step)",
        steps as f64 / loop_s,
        per(loop_s)
    );
    let read = st.read_time.as_secs_f64() * (steps as f64 / st.steps as f64);
    let control = st.control_time.as_secs_f64();
    let spawn = st.spawn_time.as_secs_f64();
    let pol_s = policy_time.as_secs_f64();
    println!(
        "    of which: state read {:.4} ms, ego command + collision query {:.4} ms, demand insertion {:.4} ms, controller (sensor, belief, policy) {:.4} ms, rest {:.4} ms",
        per(read),
        per(control),
        per(spawn),
        per(pol_s),
        per(loop_s - step_s - read - control - spawn - pol_s).max(0.0)
    );
    println!(
        "  ratio loop/step {:.3}: the loop adds {:.1} % to the SUMO step: {:.1} % the controller itself (sensor, belief, policy), {:.1} % reading the state and commanding the ego, {:.1} % inserting the scenario's demand",
        loop_s / step_s,
        100.0 * (loop_s - step_s) / step_s,
        100.0 * pol_s / step_s,
        100.0 * (loop_s - step_s - pol_s - spawn) / step_s,
        100.0 * spawn / step_s
    );
    println!(
        "  resets: {:.1} ms per load; whole run {:.1} episodes/s ({:.2} s)",
        1e3 * st.load_time.as_secs_f64() / episodes as f64,
        episodes as f64 / wall,
        wall
    );
    Ok(())
}

fn bench_mirror(map: &Arc<Map>, params: &Params, sc: &Scenario, episodes: u64) -> Result<()> {
    if episodes == 0 {
        return Err(Error::InvalidArgument(
            "--episodes must be at least 1".into(),
        ));
    }
    let sensor = Sensor::new(sc.sensor)?;
    println!(
        "mirror throughput, scenario {}, rule-based ego on the previous observation, {} episodes",
        sc.name, episodes
    );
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
                            safeturn::belief::UpdaterSpec::from(UpdaterKind::Previous)
                                .build(&sc.sensor)
                                .expect("pass-through"),
                            safeturn::policy::RuleBased,
                        )
                    },
                    |(w, sensor, upd, pol), ep| {
                        let mut entity_steps = 0u64;
                        let seed = safeturn::seed::episode_seed(99, sc.name, ep);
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
        println!(
            "  {threads} thread(s): {:>9.0} episodes/s  {:>11.0} steps/s  {:>11.0} entity-steps/s  ({:.2} s, {:.1} entities/step)",
            episodes as f64 / wall,
            steps as f64 / wall,
            entity_steps as f64 / wall,
            wall,
            entity_steps as f64 / steps as f64
        );
        if threads == rayon::current_num_threads() {
            break;
        }
    }
    Ok(())
}

fn export_and_compare(
    map: &Map,
    params: &Params,
    checker: &CheckerParams,
    dir: &std::path::Path,
    storm: bool,
) -> Result<()> {
    use safeturn::checker::explicit::{SINK, export_reachable};
    let hidden = indicatif::ProgressBar::hidden();
    let model = checker::Model::build(map, params, checker, &hidden);
    let t0 = Instant::now();
    let sol = checker::solve(&model, &hidden);
    let factorized_s = t0.elapsed().as_secs_f64();
    let g = &model.grid;
    let mut initial = Vec::new();
    for c in 0..g.n_car {
        initial.push(g.state(g.ego_index(0, 0), c, g.ped_absent()));
    }
    for p in 0..g.n_ped - 1 {
        initial.push(g.state(g.ego_index(0, 0), g.car_absent(), p));
    }
    let (mdp, init) = export_reachable(&model, &initial);
    mdp.write_storm(dir, &init)?;
    let s = &sol.stats;
    println!(
        "exported {} states, {} transitions to {} (grid {} states; our factorized certified solve {factorized_s:.3} s: {} lower + {} upper sweeps, gap {:.2e})",
        mdp.n_states(),
        mdp.n_transitions(),
        dir.display(),
        g.n_states(),
        s.sweeps,
        s.verify_sweeps,
        s.gap.unwrap_or(f64::NAN)
    );
    let t0 = Instant::now();
    let ex = mdp.reach_avoid_certified(checker.residual, checker::sound::GAP_TARGET);
    let explicit_s = t0.elapsed().as_secs_f64();
    let pick = |v: &[f64]| -> Vec<f64> {
        mdp.origin
            .iter()
            .map(|&st| if st == SINK { 0.0 } else { v[st] })
            .collect()
    };
    let (lo, hi) = (pick(&sol.lower), pick(&sol.upper));
    let diff = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    // Interval [a, b] against a value x: how far x lies outside (0 if inside).
    let outside = |l: &[f64], u: &[f64], x: &[f64]| {
        l.iter()
            .zip(u)
            .zip(x)
            .map(|((l, u), x)| (l - x).max(x - u).max(0.0))
            .fold(0.0, f64::max)
    };
    println!(
        "explicit certified solve: {explicit_s:.3} s, {} lower + {} upper sweeps, gap {:.2e}; factorized vs explicit: lower {:.2e}, upper {:.2e}",
        ex.stats.sweeps,
        ex.stats.verify_sweeps,
        ex.stats.gap.unwrap_or(f64::NAN),
        diff(&lo, &ex.lower),
        diff(&hi, &ex.upper)
    );
    if !storm {
        return Ok(());
    }
    let precision = 1e-6;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = std::env::var_os("SAFETURN_VENV")
        .map_or_else(|| root.join(".venv"), PathBuf::from)
        .join("bin/python");
    let t0 = Instant::now();
    let out = std::process::Command::new(&python)
        .arg(root.join("scripts/storm_check.py"))
        .arg(dir)
        .arg(format!("{precision:e}"))
        .output()
        .map_err(|e| {
            Error::Other(format!(
                "cannot run {}: {e}; run scripts/setup-storm.sh",
                python.display()
            ))
        })?;
    let storm_wall = t0.elapsed().as_secs_f64();
    if !out.status.success() {
        return Err(Error::Other(format!(
            "stormpy failed (install it with scripts/setup-storm.sh): {}",
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    print!("{}", String::from_utf8_lossy(&out.stdout));
    let text =
        std::fs::read_to_string(dir.join("storm_values.txt")).map_err(|e| Error::io(dir, e))?;
    let storm_v: Vec<f64> = text.lines().filter_map(|l| l.trim().parse().ok()).collect();
    if storm_v.len() != mdp.n_states() {
        return Err(Error::Other(format!(
            "Storm returned {} values for {} states",
            storm_v.len(),
            mdp.n_states()
        )));
    }
    let miss = outside(&lo, &hi, &storm_v);
    println!(
        "Storm (sound, ±{precision:.0e}) vs our certified [L, U]: Storm lies outside by at most {miss:.2e} ({}); max |L - Storm| {:.2e}, max |U - Storm| {:.2e}; explicit [L, U] outside by {:.2e}",
        if miss <= precision {
            "bracketed within Storm's precision"
        } else {
            "NOT bracketed"
        },
        diff(&lo, &storm_v),
        diff(&hi, &storm_v),
        outside(&ex.lower, &ex.upper, &storm_v)
    );
    println!(
        "wall time: Storm {storm_wall:.3} s (process, incl. parsing) vs ours {factorized_s:.3} s factorized (whole grid) / {explicit_s:.3} s explicit: ratio Storm / factorized {:.1}, Storm / explicit {:.1}",
        storm_wall / factorized_s,
        storm_wall / explicit_s
    );
    Ok(())
}

fn run_validation(
    map: &Arc<Map>,
    params: &Params,
    table: &PsTable,
    n: usize,
    episodes: u32,
    plot: Option<&std::path::Path>,
) -> Result<()> {
    use safeturn::checker::validate::{calibration, validate};
    let t0 = Instant::now();
    let samples = validate(map, params, table, n, episodes, 3000, 7)?;
    let rows = calibration(&samples, &[0.0, 0.5, 0.9, 0.99, 0.999, 1.0]);
    println!(
        "Monte Carlo validation: {n} sampled canonical states x {episodes} mirror episodes, safest policy, horizon 300 s ({:.1} s)",
        t0.elapsed().as_secs_f64()
    );
    println!(
        "{:>15} {:>7} {:>12} {:>18} {:>12} {:>10} {:>11}",
        "predicted P_S",
        "states",
        "mean P_S",
        "success ± se",
        "collisions",
        "timeouts",
        "calibrated"
    );
    for r in &rows {
        println!(
            "  [{:.3}, {:.3}] {:>7} {:>12.4} {:>10.4} ± {:.4} {:>12.4} {:>10.4} {:>11}",
            r.lo,
            r.hi,
            r.states,
            r.predicted_mean,
            r.empirical,
            r.empirical_se,
            r.collision_rate,
            r.timeout_rate,
            if r.calibrated() { "yes" } else { "NO" }
        );
    }
    if let Some(stem) = plot {
        for f in safeturn::checker::validate::reliability_plot(&rows, stem)? {
            println!("plot: {}", f.display());
        }
    }
    Ok(())
}

/// Update cost per step on a scene of 10 cars and 1 pedestrian driving through the junction
/// (both buildings), observed by the evaluation sensor, one thread.
fn bench_updater(
    map: &Arc<Map>,
    params: &Params,
    kinds: &[UpdaterKind],
    models: &std::path::Path,
    steps: u32,
    episodes: u32,
) -> Result<()> {
    use safeturn::scenario::SensorSpec;
    if steps == 0 || episodes == 0 {
        return Err(Error::InvalidArgument(
            "--steps and --episodes must be at least 1".into(),
        ));
    }
    let mut base = bench_scene(map)?;
    base.pedestrians.truncate(1);
    let mut sensor = Sensor::new(SensorSpec::EVALUATION)?;
    // The observation stream: cars advance along their routes at their speed (wrapping back to
    // the window entry), the pedestrian walks its crossing.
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
    println!(
        "belief update cost per step, {} cars + {} pedestrian, {} buildings, evaluation sensor, {} episodes x {} steps, 1 thread",
        base.cars.len(),
        base.pedestrians.len(),
        base.obstacles.len(),
        episodes,
        steps
    );
    for &k in kinds {
        let spec = UpdaterSpec::load(k, models)?;
        let mut upd = spec.build(&SensorSpec::EVALUATION)?;
        let mut tracks = 0usize;
        let start = Instant::now();
        let cpu0 = cpu_seconds();
        for (ep, stream) in obs.iter().enumerate() {
            upd.reset(ep as u64);
            for o in stream {
                upd.update(map, std::hint::black_box(o));
                tracks += upd.belief().car_tracks().len() + upd.belief().pedestrian_tracks().len();
            }
        }
        let wall = start.elapsed().as_secs_f64();
        let cpu = cpu_seconds().zip(cpu0).map(|(b, a)| b - a);
        let n = f64::from(steps) * f64::from(episodes);
        println!(
            "  {:<10} {:>9.1} µs/step wall, {} µs/step CPU  ({:.1} tracks/step on average)",
            k.name(),
            1e6 * wall / n,
            cpu.map_or("?".to_string(), |c| format!("{:.1}", 1e6 * c / n)),
            tracks as f64 / n
        );
    }
    Ok(())
}

fn train_command(
    map: &Arc<Map>,
    params: &Params,
    table: Option<checker::SharedTable>,
    cfg: &TrainConfig,
    out: &std::path::Path,
    targs: &TableArgs,
    pool: &rayon::ThreadPool,
) -> Result<()> {
    let with_ext = |ext: &str| {
        let mut p = out.as_os_str().to_owned();
        p.push(ext);
        PathBuf::from(p)
    };
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::Write {
            path: dir.into(),
            source: e,
        })?;
    }
    let pb = indicatif::ProgressBar::new(cfg.steps);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} decisions ({per_sec}, eta {eta}) {msg}",
        )
        .expect("valid template"),
    );
    pb.set_prefix(if cfg.masked { "safe-rl" } else { "rl" });
    let res = pool.install(|| {
        dqn::train(map, params, table, cfg, |step, point| {
            if step.is_multiple_of(1000) {
                pb.set_position(step);
            }
            if let Some(p) = point {
                pb.set_message(format!(
                    "eval goal {:.2} coll {:.3} steps {:.0}",
                    p.eval_goal, p.eval_collision, p.eval_steps
                ));
                let line = format!(
                    "step {:>8} eps {:.3} loss {:.5} | train goal {:.2} coll {:.3} | eval goal {:.3} coll {:.3} timeout {:.3} steps {:.1} | {:.0} s",
                    p.step, p.epsilon, p.loss, p.train_goal, p.train_collision, p.eval_goal,
                    p.eval_collision, p.eval_timeout, p.eval_steps, p.wall_s
                );
                if pb.is_hidden() {
                    eprintln!("{line}");
                } else {
                    pb.println(line);
                }
            }
        })
    })?;
    pb.finish_and_clear();
    res.best.save(&with_ext(".json"))?;
    res.last.save(&with_ext(".last.json"))?;
    safeturn::rl::plot::write_csv(&with_ext(".curve.csv"), &res.curve)?;
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let title = format!(
        "{name}: {} training, {} decisions, seed {}, {:.0} s wall",
        if cfg.masked {
            "masked (safe RL)"
        } else {
            "plain RL"
        },
        cfg.steps,
        cfg.seed,
        res.wall_s
    );
    let svg_path = with_ext(".curve.svg");
    std::fs::write(&svg_path, safeturn::rl::plot::svg(&res.curve, &title)).map_err(|e| {
        Error::Write {
            path: svg_path.clone(),
            source: e,
        }
    })?;
    let best = res.curve.iter().find(|p| p.step == res.best_step).copied();
    let summary = serde_json::json!({
        "settings": cfg,
        "resolution": targs.resolution,
        "wall_s": res.wall_s,
        "decisions_per_s": res.decisions_per_s,
        "threads": rayon::current_num_threads(),
        "eval_threads": pool.current_num_threads(),
        "best_step": res.best_step,
        "best_eval": best,
        "last_eval": res.curve.last(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
    });
    eval::write_json_atomic(&with_ext(".train.json"), &summary)?;
    println!(
        "trained {} decisions in {:.1} s ({:.0} decisions/s); best at step {} (score {:.4}); wrote {}.{{json,last.json,curve.csv,curve.svg,train.json}}",
        cfg.steps,
        res.wall_s,
        res.decisions_per_s,
        res.best_step,
        best.map_or(f64::NAN, |b| b.eval_score),
        out.display()
    );
    Ok(())
}

/// A scene with `n_cars` cars spread over the car routes inside the window, one pedestrian on
/// a crossing, as the belief sees it (routes unknown).
fn decision_scene(map: &Map, n_cars: usize) -> safeturn::scene::Scene {
    use safeturn::scene::{Car, EgoState, OnCrossing, Pedestrian, Scene};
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

fn bench_decision(
    map: &Map,
    params: &Params,
    policies: &[PolicyKind],
    ctx: &PolicyContext,
    calls: u64,
) -> Result<()> {
    if calls == 0 {
        return Err(Error::InvalidArgument("--calls must be at least 1".into()));
    }
    bench_network(calls.max(1000));
    println!(
        "decision time per policy call (decomposition, P_S lookups, Q evaluations), 1 thread, {calls} calls each"
    );
    println!(
        "{:<16} {:>5} {:>5} {:>6} {:>12} {:>12} {:>10}",
        "policy", "cars", "peds", "pairs", "mean µs", "median µs", "p99 µs"
    );
    for &pk in policies {
        let mut pol = pk.build(ctx)?;
        for n in 1..=10usize {
            let belief = safeturn::belief::Belief::new(decision_scene(map, n));
            let pairs = (n + 1) * 2;
            let mut times = Vec::with_capacity(calls as usize);
            let mut sink = 0usize;
            for _ in 0..calls {
                let t = Instant::now();
                sink += pol.act(map, params, std::hint::black_box(&belief));
                times.push(t.elapsed().as_secs_f64() * 1e6);
            }
            std::hint::black_box(sink);
            times.sort_by(f64::total_cmp);
            let mean = times.iter().sum::<f64>() / times.len() as f64;
            println!(
                "{:<16} {:>5} {:>5} {:>6} {:>12.2} {:>12.2} {:>10.1}",
                pk.name(),
                n,
                1,
                pairs,
                mean,
                times[times.len() / 2],
                times[(times.len() * 99 / 100).min(times.len() - 1)]
            );
        }
    }
    Ok(())
}

/// The hand-written network's own costs: one batch-1 forward pass, and one double-DQN
/// training step on a batch of 32 (three batched forwards, backward, Adam).
fn bench_network(calls: u64) {
    use rand::{RngExt, SeedableRng};
    use safeturn::rl::mlp::{Mlp, Q_LAYERS};
    use safeturn::rl::replay::Transition;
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
    let mut learner = dqn::Learner::new(mlp, 1e-4, 0.95);
    let w = vec![1.0f32; 32];
    let t = Instant::now();
    for k in 0..calls {
        let batch: Vec<&Transition> = (0..32).map(|i| &data[(i + k as usize) % 64]).collect();
        std::hint::black_box(learner.train_batch(&batch, &w));
    }
    let step = t.elapsed().as_secs_f64() * 1e6 / calls as f64;
    println!(
        "Q-network 12-32-32-32-32-4 (hand-written, f32): forward batch 1 {fwd:.2} µs; double-DQN train step, batch 32 {step:.1} µs"
    );
}

/// CPU time (user + system) of this process from /proc/self/stat, if available: the
/// benchmark's cost without the time other processes take from a shared machine.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = after.split_whitespace().collect();
    let (u, s): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((u + s) / 100.0)
}

fn print_check_stats(s: &checker::SolveStats) {
    println!(
        "{} states; decisions {:.1} s; value iteration {:.1} s, {} lower sweeps over the ego blocks (at most {} in one), final residual {:.2e}",
        s.states, s.model_s, s.solve_s, s.sweeps, s.max_block_sweeps, s.residual
    );
    match s.gap {
        Some(g) => println!(
            "certified: U - L <= {g:.2e} on every state (target {:.0e}; {} upper sweeps, {} states in {} end components collapsed, {} blocks fell back to U = 1)",
            s.gap_target, s.verify_sweeps, s.ec_states, s.ecs, s.fallback_blocks
        ),
        None => {
            println!("no certified gap (table built before certified bounds; rebuild with --force)")
        }
    }
}

/// CSV trace: one row per step and entity.
struct TraceWriter {
    path: PathBuf,
    w: csv::Writer<std::fs::File>,
}

impl TraceWriter {
    fn create(path: &std::path::Path) -> Result<Self> {
        let f = std::fs::File::create(path).map_err(|e| Error::Write {
            path: path.into(),
            source: e,
        })?;
        let mut w = csv::Writer::from_writer(f);
        w.write_record([
            "step",
            "time_s",
            "kind",
            "id",
            "x",
            "y",
            "heading",
            "speed",
            "route",
            "s",
            "ego_accel",
        ])
        .map_err(|e| Error::Other(e.to_string()))?;
        Ok(Self {
            path: path.into(),
            w,
        })
    }

    /// Writes the rows of one scene; `observed` marks an observation (kinds `obs_car`,
    /// `obs_pedestrian`; the ego row is written for the ground truth only).
    fn write_scene(
        &mut self,
        map: &Map,
        scene: &safeturn::scene::Scene,
        accel: f64,
        observed: bool,
    ) -> Result<()> {
        let t = format!("{:.1}", f64::from(scene.step) * 0.1);
        let step = scene.step.to_string();
        let f = |x: f64| format!("{x:.3}");
        let a = if accel.is_nan() {
            String::new()
        } else {
            f(accel)
        };
        let path = self.path.clone();
        let w = &mut self.w;
        let mut row = |kind: &str,
                       id: safeturn::scene::EntityId,
                       pos: safeturn::geometry::Vec2,
                       heading: f64,
                       speed: f64,
                       along: &str,
                       s: &str,
                       accel: &str| {
            w.write_record([
                step.as_str(),
                &t,
                kind,
                &id.to_string(),
                &f(pos.x),
                &f(pos.y),
                &f(heading),
                &f(speed),
                along,
                s,
                accel,
            ])
            .map_err(|e| Error::Other(format!("{}: {e}", path.display())))
        };
        let (car_kind, ped_kind) = if observed {
            ("obs_car", "obs_pedestrian")
        } else {
            ("car", "pedestrian")
        };
        let e = &scene.ego;
        if !observed {
            row(
                "ego",
                0,
                e.pos,
                e.heading,
                e.speed,
                &map.ego().id,
                &f(e.s),
                &a,
            )?;
        }
        for c in &scene.cars {
            let (route, s) = c
                .route
                .map(|(r, s)| (map.routes[r].id.clone(), f(s)))
                .unwrap_or_default();
            row(car_kind, c.id, c.pos, c.heading, c.speed, &route, &s, "")?;
        }
        for p in &scene.pedestrians {
            let (cr, s) =
                p.on.map(|o| (map.crossings[o.crossing].id.clone(), f(o.s)))
                    .unwrap_or_default();
            row(ped_kind, p.id, p.pos, p.heading, p.speed, &cr, &s, "")?;
        }
        Ok(())
    }

    fn finish(mut self) -> Result<()> {
        self.w.flush().map_err(|e| Error::Write {
            path: self.path.clone(),
            source: e,
        })
    }
}

/// A crowded scene for the sensor benchmark: 10 cars spread over the car routes, 10 pedestrians
/// over the crossings, both buildings (the scenario table's largest width).
fn bench_scene(map: &Map) -> Result<safeturn::scene::Scene> {
    use safeturn::obstacles::{Side, building};
    use safeturn::scene::{Car, EgoState, OnCrossing, Pedestrian, Scene};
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

fn bench_sensor(map: &Map, calls: u64) -> Result<()> {
    use safeturn::scenario::SensorSpec;
    if calls == 0 {
        return Err(Error::InvalidArgument("--calls must be at least 1".into()));
    }
    let scene = bench_scene(map)?;
    let lines = safeturn::sensor::sight_lines(map, &scene);
    let occluded = lines.iter().filter(|l| !l.visible).count();
    println!(
        "sensor cost per call, {} cars + {} pedestrians, {} buildings ({} of {} targets occluded), {} calls, 1 thread",
        scene.cars.len(),
        scene.pedestrians.len(),
        scene.obstacles.len(),
        occluded,
        lines.len(),
        calls
    );
    let configs = [
        (
            "evaluation (0.5 m, 0.5 m/s, rates 0.1)",
            SensorSpec::EVALUATION,
        ),
        ("default (0.5 + 0.1 d, rates 0.1)", SensorSpec::DEFAULT),
        ("perfect", SensorSpec::PERFECT),
    ];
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
        println!(
            "  {name:<40} {:>8.2} µs/call  {:>10.0} calls/s  {:>6.2} detections/call",
            1e6 * wall / calls as f64,
            calls as f64 / wall,
            detections as f64 / calls as f64
        );
    }
    // The ray tests alone.
    let start = Instant::now();
    let mut visible = 0u64;
    for _ in 0..calls {
        visible += safeturn::sensor::sight_lines(map, std::hint::black_box(&scene))
            .iter()
            .filter(|l| l.visible)
            .count() as u64;
    }
    let wall = start.elapsed().as_secs_f64();
    println!(
        "  {:<40} {:>8.2} µs/call  {:>10.0} calls/s  ({:.1} ns per target)",
        "occlusion tests only (20 sight lines)",
        1e6 * wall / calls as f64,
        calls as f64 / wall,
        1e9 * wall / (calls as f64 * lines.len() as f64)
    );
    std::hint::black_box(visible);
    Ok(())
}
