use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::{Args, Parser, Subcommand};

use safeturn::checker::{self, CheckerParams, PsTable, Resolution};
use safeturn::error::{Error, Result};
use safeturn::eval::{self, EvalRecord};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::{PolicyContext, PolicyKind};
use safeturn::scenario::Scenario;
use safeturn::scene::Outcome;
use safeturn::world::{MirrorWorld, WorldKind};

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
    /// Grid of the model checker: paper (2 m, 2 m/s, pedestrians 1 m) or coarse (for tests).
    #[arg(long, default_value = "paper")]
    resolution: String,
    /// Directory of cached P_S tables.
    #[arg(long, default_value_os_t = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("cache"))]
    tables: PathBuf,
}

impl TableArgs {
    fn checker(&self) -> Result<CheckerParams> {
        let res = match self.resolution.as_str() {
            "paper" => Resolution::PAPER,
            "coarse" => Resolution::COARSE,
            other => {
                return Err(Error::InvalidArgument(format!(
                    "unknown resolution '{other}'; valid: paper, coarse"
                )));
            }
        };
        Ok(CheckerParams {
            res,
            ..CheckerParams::default()
        })
    }

    /// The policies' context: the P_S table if one of them needs it.
    fn context(
        &self,
        map: &Map,
        params: &Params,
        policies: &[PolicyKind],
    ) -> Result<PolicyContext> {
        if !policies.iter().any(|p| p.needs_table()) {
            return Ok(PolicyContext::default());
        }
        let checker = self.checker()?;
        let cached = PsTable::cache_path(&self.tables, map, params, &checker)?.exists();
        if !cached {
            eprintln!(
                "building the P_S table (cached in {} for later runs)",
                self.tables.display()
            );
        }
        let (table, _) = PsTable::load_or_build(&self.tables, map, params, &checker, true)?;
        Ok(PolicyContext {
            table: Some(std::sync::Arc::new(table)),
        })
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
        #[arg(long, default_value_t = 1000)]
        episodes: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// JSON output: one record per (scenario, policy), rewritten after each pair.
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
    },
    /// Build (or load from the cache) the model checker's P_S table and print its figures.
    Check {
        /// Rebuild even if a cached table exists.
        #[arg(long)]
        force: bool,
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
        #[arg(long, default_value = "rule-based")]
        policy: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Episode index within the run seed (the evaluator's episode numbering).
        #[arg(long, default_value_t = 0)]
        episode: u64,
        #[arg(long)]
        trace: Option<PathBuf>,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
    },
    /// Print what the map derived from the network: routes, priorities, conflicts, crossings.
    Map {
        #[command(flatten)]
        map: MapArgs,
    },
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Mirror simulator throughput with the rule-based ego: episodes/s and entity-steps/s.
    Mirror {
        #[arg(long, default_value = "e")]
        scenario: String,
        #[arg(long, default_value_t = 2000)]
        episodes: u64,
        #[command(flatten)]
        map: MapArgs,
    },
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
            seed,
            threads,
            out,
            map,
            table,
        } => {
            WorldKind::parse(&world)?;
            let scenarios = Scenario::parse_list(&scenario)?;
            let policies = PolicyKind::parse_list(&policy)?;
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
            for sc in &scenarios {
                for &pk in &policies {
                    let pb = eval::progress_bar(episodes);
                    pb.set_prefix(format!("{} {}", sc.name, pk.name()));
                    let (_, rec) = pool.install(|| {
                        eval::evaluate(&map, &params, sc, pk, &ctx, episodes, seed, &pb)
                    })?;
                    pb.finish_and_clear();
                    records.push(rec);
                    if let Some(path) = &out {
                        eval::write_json_atomic(path, &records)?;
                    }
                }
            }
            print!("{}", eval::format_table(&records));
            if let Some(path) = &out {
                println!("wrote {}", path.display());
            }
            Ok(())
        }
        Command::Run {
            world,
            scenario,
            policy,
            seed,
            episode,
            trace,
            map,
            table,
        } => {
            WorldKind::parse(&world)?;
            let sc = Scenario::get(&scenario)?;
            let pk = PolicyKind::parse(&policy)?;
            let map = Arc::new(map.load(&params)?);
            let ctx = table.context(&map, &params, &[pk])?;
            let mut w = MirrorWorld::new(map.clone(), params, sc.clone());
            let mut pol = pk.build(&ctx)?;
            let ep_seed = safeturn::seed::episode_seed(seed, sc.name, episode);
            let mut writer = match &trace {
                Some(p) => Some(TraceWriter::create(p)?),
                None => None,
            };
            let mut werr = None;
            let (outcome, steps) =
                eval::run_episode(&mut w, pol.as_mut(), &params, ep_seed, |scene, a| {
                    if let Some(tw) = writer.as_mut()
                        && let Err(e) = tw.write_scene(&map, scene, params.ego_actions[a])
                    {
                        werr.get_or_insert(e);
                    }
                })?;
            if let Some(e) = werr {
                return Err(e);
            }
            if let Some(mut tw) = writer {
                use safeturn::world::World;
                tw.write_scene(&map, w.scene(), f64::NAN)?;
                tw.finish()?;
            }
            println!(
                "scenario {} policy {} seed {} episode {}: {} after {} steps ({:.1} s)",
                sc.name,
                pk.name(),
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
            Ok(())
        }
        Command::Check { force, map, table } => {
            let map = map.load(&params)?;
            let checker = table.checker()?;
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
    }
}

fn bench_mirror(map: &Arc<Map>, params: &Params, sc: &Scenario, episodes: u64) -> Result<()> {
    use safeturn::world::World;
    if episodes == 0 {
        return Err(Error::InvalidArgument(
            "--episodes must be at least 1".into(),
        ));
    }
    println!(
        "mirror throughput, scenario {}, rule-based ego, {} episodes",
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
                            safeturn::policy::RuleBased,
                        )
                    },
                    |(w, pol), ep| {
                        let mut entity_steps = 0u64;
                        let seed = safeturn::seed::episode_seed(99, sc.name, ep);
                        eval::run_episode(w, pol, params, seed, |scene, _| {
                            entity_steps += scene.entity_count() as u64;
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

fn print_check_stats(s: &checker::SolveStats) {
    println!(
        "{} states; decisions {:.1} s; value iteration {:.1} s, {} sweeps over the ego blocks (at most {} in one), final residual {:.2e}",
        s.states, s.model_s, s.solve_s, s.sweeps, s.max_block_sweeps, s.residual
    );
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

    fn write_scene(&mut self, map: &Map, scene: &safeturn::scene::Scene, accel: f64) -> Result<()> {
        let t = format!("{:.1}", f64::from(scene.step) * 0.1);
        let step = scene.step.to_string();
        let f = |x: f64| format!("{x:.3}");
        let a = if accel.is_nan() {
            String::new()
        } else {
            f(accel)
        };
        let err = |e: csv::Error| Error::Other(format!("{}: {e}", self.path.display()));
        let e = &scene.ego;
        self.w
            .write_record([
                &step,
                &t,
                "ego",
                "0",
                &f(e.pos.x),
                &f(e.pos.y),
                &f(e.heading),
                &f(e.speed),
                &map.ego().id,
                &f(e.s),
                &a,
            ])
            .map_err(err)?;
        for c in &scene.cars {
            let (route, s) = c
                .route
                .map(|(r, s)| (map.routes[r].id.clone(), f(s)))
                .unwrap_or_default();
            self.w
                .write_record([
                    &step,
                    &t,
                    "car",
                    &c.id.to_string(),
                    &f(c.pos.x),
                    &f(c.pos.y),
                    &f(c.heading),
                    &f(c.speed),
                    &route,
                    &s,
                    "",
                ])
                .map_err(|e| Error::Other(e.to_string()))?;
        }
        for p in &scene.pedestrians {
            let (cr, s) =
                p.on.map(|o| (map.crossings[o.crossing].id.clone(), f(o.s)))
                    .unwrap_or_default();
            self.w
                .write_record([
                    &step,
                    &t,
                    "pedestrian",
                    &p.id.to_string(),
                    &f(p.pos.x),
                    &f(p.pos.y),
                    &f(p.heading),
                    &f(p.speed),
                    &cr,
                    &s,
                    "",
                ])
                .map_err(|e| Error::Other(e.to_string()))?;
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
