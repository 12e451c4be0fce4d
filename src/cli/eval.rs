//! `eval`, `run` and `table`: evaluate policies on many episodes (mirror or SUMO), run one
//! episode with a trace, print and merge evaluation files.

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;

use safeturn::belief::{UpdaterKind, UpdaterSpec};
use safeturn::error::{Error, Result};
use safeturn::eval::shard::{self, Shard};
use safeturn::eval::{self, Controller, EvalRecord};
use safeturn::params::Params;
use safeturn::policy::PolicyKind;
use safeturn::scenario::Scenario;
use safeturn::scene::Outcome;
use safeturn::sensor::Sensor;
use safeturn::world::sumo::{SumoOptions, SumoWorld, batch};
use safeturn::world::{MirrorWorld, World, WorldKind};

use super::args::{Episode, EpisodeArgs, MapArgs, SumoArgs, TableArgs, default_models};

/// The options of `eval`.
#[derive(Args)]
pub struct EvalCmd {
    #[arg(long, default_value = "mirror")]
    pub world: String,
    /// a|b|c|d|e|all, or a comma-separated list.
    #[arg(long, default_value = "all")]
    pub scenario: String,
    /// Comma-separated list of policies.
    #[arg(long, default_value = "rule-based")]
    pub policy: String,
    /// Belief updaters the policy acts on, comma-separated: previous (the latest
    /// observation), ensemble (the RNN ensemble of --models), particle (particle filter).
    #[arg(long, default_value = "previous")]
    pub updater: String,
    /// The particle filter's and the ensemble's beliefs without the step's observation beside
    /// them: the shield sees the updater's belief alone (recorded as "<updater>-ungrounded").
    #[arg(long)]
    pub ungrounded: bool,
    /// Directory of the trained belief ensemble (safeturn train-belief).
    #[arg(id = "belief_models", long = "belief-models", default_value_os_t = default_models())]
    pub models: PathBuf,
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Mirror: worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// JSON output: one record per (scenario, policy, updater), rewritten after each; every
    /// episode's outcome goes to FILE.episodes.jsonl beside it.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// SUMO: worker processes, each owning one libsumo. Results do not depend on it.
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Run shard K of N: the K-th of N contiguous blocks of each cell's episode indices, with
    /// the whole run's seeds; `table --out` merges the shards' files.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    #[command(flatten)]
    pub sumo: SumoArgs,
    #[command(flatten)]
    pub map: MapArgs,
    #[command(flatten)]
    pub table: TableArgs,
}
impl EvalCmd {
    /// Evaluates every (scenario, policy, updater) and prints the table.
    pub fn run(self, params: &Params) -> Result<()> {
        let kind = WorldKind::parse(&self.world)?;
        if kind == WorldKind::Sumo {
            return self.run_sumo(params);
        }
        let scenarios = Scenario::parse_list(&self.scenario)?;
        let policies = PolicyKind::parse_list(&self.policy)?;
        let specs = UpdaterKind::parse_list(&self.updater)?
            .into_iter()
            .map(|k| {
                UpdaterSpec::load(k, &self.models).map(|s| UpdaterSpec {
                    grounded: !self.ungrounded,
                    ..s
                })
            })
            .collect::<Result<Vec<_>>>()?;
        if self.episodes == 0 {
            return Err(Error::InvalidArgument(
                "--episodes must be at least 1".into(),
            ));
        }
        let shard = self.shard()?;
        shard.check(self.episodes)?;
        let map = Arc::new(self.map.load(params)?);
        let ctx = self.table.context(&map, params, &policies)?;
        let pool = super::thread_pool(self.threads)?;
        let out = self.out.as_deref();
        let records = eval::evaluate_grid(
            &map,
            params,
            &scenarios,
            &policies,
            &specs,
            &ctx,
            self.episodes,
            self.seed,
            shard,
            &pool,
            out,
        )?;
        print!("{}", eval::format_table(&records));
        if let Some(path) = out {
            println!("wrote {}", path.display());
            println!(
                "episodes: {}",
                eval::episodes::episodes_path(path).display()
            );
        }
        Ok(())
    }

    fn shard(&self) -> Result<Shard> {
        self.shard.as_deref().map_or(Ok(Shard::WHOLE), Shard::parse)
    }

    /// `eval --world sumo`: worker processes, episodes file for resuming, the mirror's JSON.
    fn run_sumo(self, params: &Params) -> Result<()> {
        let scenarios = Scenario::parse_list(&self.scenario)?;
        let policies = PolicyKind::parse_list(&self.policy)?;
        let grid = batch::Grid {
            scenarios: &scenarios,
            policies: &policies,
            updater: UpdaterKind::parse(&self.updater)?,
            episodes: self.episodes,
            seed: self.seed,
            workers: self.workers,
            shard: self.shard()?,
            out: self.out.as_deref(),
        };
        grid.validate()?;
        let map = Arc::new(self.map.load(params)?);
        // Builds (or finds cached) the P_S table a policy needs, before the workers load it.
        self.table.context(&map, params, &policies)?;
        batch::preflight(map, *params, &scenarios, self.sumo.options()?)?;
        let mut args = vec![
            "--net".to_string(),
            self.map.net.display().to_string(),
            "--routes".into(),
            self.map.routes.display().to_string(),
        ];
        args.extend(self.sumo.worker_args());
        args.extend(self.table.worker_args());
        let log = grid.out.map(batch::workers_log_path);
        let spec = batch::WorkerSpec::this_binary(args, log)?;
        let records = batch::evaluate_grid(&spec, &grid)?;
        let plain: Vec<EvalRecord> = records.iter().map(|r| r.record.record.clone()).collect();
        print!("{}", eval::format_table(&plain));
        for r in &records {
            let (rec, scenario) = (&r.record, &r.record.record.scenario);
            if let Some(e) = &r.first_failure {
                println!("{scenario}: first failure: {e}");
            }
            if rec.failed > 0 || rec.collision_disagreements > 0 {
                println!(
                    "{scenario}: {} failed episodes, {} steps where SUMO's collision report and the box test disagreed",
                    rec.failed, rec.collision_disagreements
                );
            }
        }
        if let Some(path) = grid.out {
            println!("wrote {}", path.display());
            println!("episodes: {}", batch::episodes_path(path).display());
        }
        Ok(())
    }
}

/// The options of `run`.
#[derive(Args)]
pub struct RunCmd {
    #[arg(long, default_value = "mirror")]
    pub world: String,
    #[arg(long, default_value = "e")]
    pub scenario: String,
    #[command(flatten)]
    pub ep: EpisodeArgs,
    /// CSV trace of the ground truth and of the observations, per step and entity.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    #[command(flatten)]
    pub sumo: SumoArgs,
    /// SUMO: floating-car-data output (SUMO's --fcd-output).
    #[arg(long)]
    pub fcd: Option<PathBuf>,
    /// SUMO: SUMO's collision output (--collision-output).
    #[arg(long)]
    pub collisions: Option<PathBuf>,
    /// SUMO: watch the episode in sumo-gui (needs a display).
    #[arg(long)]
    pub gui: bool,
    /// SUMO: delay between GUI steps (ms).
    #[arg(long, default_value_t = 100)]
    pub gui_delay: u32,
}
impl RunCmd {
    /// Runs the episode, writes the trace and prints the outcome.
    pub fn run(self, params: &Params) -> Result<()> {
        let kind = WorldKind::parse(&self.world)?;
        let sc = Scenario::get(&self.scenario)?;
        let Episode {
            pk,
            uk,
            spec,
            map,
            ctx,
            seed,
            episode,
        } = self.ep.resolve(params)?;
        let mut w: Box<dyn World> = match kind {
            WorldKind::Mirror => Box::new(MirrorWorld::new(map.clone(), *params, sc.clone())),
            WorldKind::Sumo => Box::new(SumoWorld::new(
                map.clone(),
                *params,
                sc.clone(),
                SumoOptions {
                    fcd: self.fcd.clone(),
                    collisions: self.collisions.clone(),
                    gui: self.gui,
                    gui_delay_ms: self.gui_delay,
                    ..self.sumo.options()?
                },
            )?),
        };
        let mut sensor = Sensor::new(sc.sensor)?;
        let mut upd = spec.build(&sc.sensor)?;
        let mut pol = pk.build(&ctx)?;
        let ep_seed = safeturn::seed::episode_seed(seed, sc.name, episode);
        let ctl = Controller {
            sensor: &mut sensor,
            updater: upd.as_mut(),
            policy: pol.as_mut(),
        };
        let (outcome, steps) = safeturn::trace::run_traced(
            w.as_mut(),
            ctl,
            &map,
            params,
            ep_seed,
            self.trace.as_deref(),
        )?;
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
        if let Some(p) = &self.trace {
            println!("trace: {}", p.display());
        }
        drop(w); // closes SUMO, which flushes its outputs
        for (what, p) in [("fcd", self.fcd), ("collisions", self.collisions)] {
            if let Some(p) = p {
                println!("{what}: {}", p.display());
            }
        }
        Ok(())
    }
}

/// The options of `table`.
#[derive(Args)]
pub struct TableCmd {
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Write the records as one file (and their episodes as OUT.episodes.jsonl); the shards of
    /// a run (`eval --shard K/N`) are merged into the run's records.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also compare the mirror's and SUMO's records of the same cells (steps within 10 %,
    /// collision and timeout rates within each other's 95 % intervals).
    #[arg(long)]
    pub compare_worlds: bool,
    /// Merge the shards present even if some are missing (the record lists the shards it
    /// counts); without it a missing shard is an error.
    #[arg(long)]
    pub partial: bool,
    /// Keep only the records (and episodes) of these belief updaters, comma-separated.
    #[arg(long)]
    pub updater: Option<String>,
    /// Keep only the records (and episodes) of these policies, comma-separated.
    #[arg(long)]
    pub policy: Option<String>,
}
impl TableCmd {
    /// Prints the files' records (and the world comparison), writes them as one file.
    pub fn run(self) -> Result<()> {
        let mut files = self
            .files
            .iter()
            .map(|f| shard::read_file(f))
            .collect::<Result<Vec<_>>>()?;
        let updaters: Option<Vec<&str>> = self
            .updater
            .as_deref()
            .map(|spec| {
                Ok::<_, Error>(
                    UpdaterKind::parse_list(spec)?
                        .iter()
                        .map(|k| k.name())
                        .collect(),
                )
            })
            .transpose()?;
        let policies: Option<Vec<&str>> = self
            .policy
            .as_deref()
            .map(|spec| {
                Ok::<_, Error>(
                    PolicyKind::parse_list(spec)?
                        .iter()
                        .map(|k| k.name())
                        .collect(),
                )
            })
            .transpose()?;
        let keeps =
            |keep: &Option<Vec<&str>>, name: &str| keep.as_ref().is_none_or(|k| k.contains(&name));
        for f in &mut files {
            f.records.retain(|r| {
                let r = r.record();
                keeps(&updaters, &r.updater) && keeps(&policies, &r.policy)
            });
        }
        let sharded = files
            .iter()
            .any(|f| f.records.iter().any(|r| r.record().shard.is_some()));
        // Merging reads the episodes files: only when the output needs them.
        let merged = if sharded || self.out.is_some() {
            Some(shard::merge(&files, self.partial)?)
        } else {
            None
        };
        let plain: Vec<EvalRecord> = match &merged {
            Some(m) => m.records.iter().map(|r| r.record().clone()).collect(),
            None => files
                .iter()
                .flat_map(|f| f.records.iter().map(|r| r.record().clone()))
                .collect(),
        };
        print!("{}", eval::format_table(&plain));
        if self.compare_worlds {
            print!("\n{}", eval::format_world_comparison(&plain));
        }
        if let (Some(p), Some(merged)) = (&self.out, &merged) {
            safeturn::io::write_json_atomic(p, &merged.records)?;
            println!("wrote {}", p.display());
            let ep = eval::episodes::episodes_path(p);
            if merged.missing_episodes.len() < merged.records.len() {
                safeturn::io::write_jsonl_atomic(&ep, &merged.episodes)?;
                println!("episodes: {}", ep.display());
            }
            for c in &merged.missing_episodes {
                println!(
                    "no episodes file for {c}: its episodes are not in {}",
                    ep.display()
                );
            }
        }
        Ok(())
    }
}
