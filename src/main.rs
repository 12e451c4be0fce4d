use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::{Args, Parser, Subcommand};

use safeturn::belief::{UpdaterKind, UpdaterSpec};
use safeturn::checker::{self, CheckerParams, PsTable, Resolution};
use safeturn::error::{Error, Result};
use safeturn::eval::{self, Controller, EvalRecord};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::{PolicyContext, PolicyKind};
use safeturn::scenario::Scenario;
use safeturn::scene::Outcome;
use safeturn::sensor::Sensor;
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
        /// Belief updaters the policy acts on, comma-separated: previous (the latest
        /// observation), ensemble (the RNN ensemble of --models), particle (particle filter).
        #[arg(long, default_value = "previous")]
        updater: String,
        /// Directory of the trained belief ensemble (safeturn train-belief).
        #[arg(long, default_value_os_t = default_models())]
        models: PathBuf,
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
        /// Belief updater the policy acts on: previous, ensemble or particle.
        #[arg(long, default_value = "previous")]
        updater: String,
        /// Directory of the trained belief ensemble (safeturn train-belief).
        #[arg(long, default_value_os_t = default_models())]
        models: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Episode index within the run seed (the evaluator's episode numbering).
        #[arg(long, default_value_t = 0)]
        episode: u64,
        /// CSV trace of the ground truth and of the observations, per step and entity.
        #[arg(long)]
        trace: Option<PathBuf>,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
    },
    /// Draw one step of an episode as SVG: lanes, crossings, buildings, the ego, true and
    /// observed road users, phantoms and sight lines.
    Render {
        #[arg(long, default_value = "mirror")]
        world: String,
        #[arg(long, default_value = "b")]
        scenario: String,
        #[arg(long, default_value = "rule-based")]
        policy: String,
        #[arg(long, default_value = "previous")]
        updater: String,
        /// Directory of the trained belief ensemble (safeturn train-belief).
        #[arg(long, default_value_os_t = default_models())]
        models: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Episode index within the run seed (the evaluator's episode numbering).
        #[arg(long, default_value_t = 0)]
        episode: u64,
        /// Step to draw (the last step is drawn if the episode ends earlier).
        #[arg(long, default_value_t = 0)]
        step: u32,
        #[arg(long, default_value = "scene.svg")]
        out: PathBuf,
        #[command(flatten)]
        map: MapArgs,
        #[command(flatten)]
        table: TableArgs,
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
            map,
            table,
        } => {
            WorldKind::parse(&world)?;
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
            for sc in &scenarios {
                for &pk in &policies {
                    for spec in &specs {
                        let pb = eval::progress_bar(episodes);
                        pb.set_prefix(format!("{} {} {}", sc.name, pk.name(), spec.name()));
                        let (_, rec) = pool.install(|| {
                            eval::evaluate(&map, &params, sc, pk, &ctx, spec, episodes, seed, &pb)
                        })?;
                        pb.finish_and_clear();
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
            Ok(())
        }
        Command::Run {
            world,
            scenario,
            policy,
            updater,
            models,
            seed,
            episode,
            trace,
            map,
            table,
        } => {
            WorldKind::parse(&world)?;
            let sc = Scenario::get(&scenario)?;
            let pk = PolicyKind::parse(&policy)?;
            let uk = UpdaterKind::parse(&updater)?;
            let spec = UpdaterSpec::load(uk, &models)?;
            let map = Arc::new(map.load(&params)?);
            let ctx = table.context(&map, &params, &[pk])?;
            let mut w = MirrorWorld::new(map.clone(), params, sc.clone());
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
            let (outcome, steps) = eval::run_episode(&mut w, ctl, &params, ep_seed, |v| {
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
                use safeturn::world::World;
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
        Command::Render {
            world,
            scenario,
            policy,
            updater,
            models,
            seed,
            episode,
            step,
            out,
            map,
            table,
        } => {
            WorldKind::parse(&world)?;
            let sc = Scenario::get(&scenario)?;
            let pk = PolicyKind::parse(&policy)?;
            let uk = UpdaterKind::parse(&updater)?;
            let spec = UpdaterSpec::load(uk, &models)?;
            let map = Arc::new(map.load(&params)?);
            let ctx = table.context(&map, &params, &[pk])?;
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
            out,
            map,
        } => {
            use safeturn::belief::{dataset, ensemble::EnsembleModel, train};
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
                "wrote {} ({} + {} networks, {} parameters each, checksum {}), reload bit-identical; {:.0} s",
                path.display(),
                model.car.len(),
                model.ped.len(),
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
            out,
            map,
        } => {
            use safeturn::belief::{dataset, tracking};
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
            let rows = specs
                .par_iter()
                .map(|s| tracking::evaluate(&map, &episodes, s, &spec, seed))
                .collect::<Result<Vec<_>>>()?;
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
            what: BenchCommand::Sensor { calls, map },
        } => {
            let map = map.load(&params)?;
            bench_sensor(&map, calls)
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
        let err = |e: csv::Error| Error::Other(format!("{}: {e}", self.path.display()));
        let (car_kind, ped_kind) = if observed {
            ("obs_car", "obs_pedestrian")
        } else {
            ("car", "pedestrian")
        };
        let e = &scene.ego;
        if !observed {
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
        }
        for c in &scene.cars {
            let (route, s) = c
                .route
                .map(|(r, s)| (map.routes[r].id.clone(), f(s)))
                .unwrap_or_default();
            self.w
                .write_record([
                    &step,
                    &t,
                    car_kind,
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
                    ped_kind,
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
