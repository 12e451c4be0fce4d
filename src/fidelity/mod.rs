//! The fidelity harness: the same seeded episodes in the mirror and in SUMO, driven by the
//! same controller, compared behaviour by behaviour (docs/fidelity.md, "Fidelity harness").
//!
//! Episode seeds are the evaluator's (`episode_seed(run seed, scenario, episode)`), so episode
//! K here is episode K of `eval` and `run --episode K` replays it in either world. The metrics
//! come from the ground-truth scene of every step ([`collect`]); [`compare`] turns them into
//! rows with a verdict against stated tolerances; [`plot`] draws them.

pub mod collect;
pub mod compare;
pub mod plot;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::belief::{UpdaterKind, UpdaterSpec};
use crate::error::{Error, Result};
use crate::eval::{Controller, run_episode};
use crate::map::Map;
use crate::params::Params;
use crate::policy::{PolicyContext, PolicyKind};
use crate::scenario::Scenario;
use crate::seed::episode_seed;
use crate::sensor::Sensor;
use crate::world::sumo::{SumoOptions, SumoWorld};
use crate::world::{MirrorWorld, World};

pub use collect::{Collector, EpisodeData};
pub use compare::{MetricRow, Profile, Stat, Verdict};

/// The command line of `safeturn fidelity` (besides the SUMO, map and table options).
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// a|b|c|d|e|all, or a comma-separated list.
    #[arg(long, default_value = "all")]
    pub scenario: String,
    /// The ego's controller in both worlds.
    #[arg(long, default_value = "rule-based")]
    pub policy: String,
    /// Belief updater the policy acts on: previous, ensemble or particle.
    #[arg(long, default_value = "previous")]
    pub updater: String,
    /// Directory of the trained belief ensemble.
    #[arg(id = "belief_models", long = "belief-models", default_value_os_t = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/belief"))]
    pub models: PathBuf,
    /// Episodes per scenario and world.
    #[arg(long, default_value_t = 200)]
    pub episodes: u64,
    /// Run seed; episode seeds are derived from it as `eval` derives them.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory (fidelity.json, table.txt, plots).
    #[arg(long, default_value = "docs/fidelity")]
    pub out: PathBuf,
}

impl Args {
    /// Parses the options (unknown scenario, policy or updater, zero episodes: an error).
    pub fn config(&self, sumo: SumoOptions) -> Result<Config> {
        if self.episodes == 0 {
            return Err(Error::InvalidArgument(
                "--episodes must be at least 1".into(),
            ));
        }
        Ok(Config {
            scenarios: Scenario::parse_list(&self.scenario)?,
            policy: PolicyKind::parse(&self.policy)?,
            updater: UpdaterSpec::load(UpdaterKind::parse(&self.updater)?, &self.models)?,
            episodes: self.episodes,
            seed: self.seed,
            sumo,
        })
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct Config {
    pub scenarios: Vec<Scenario>,
    pub policy: PolicyKind,
    pub updater: UpdaterSpec,
    pub episodes: u64,
    pub seed: u64,
    pub sumo: SumoOptions,
}

/// One world's episodes of one scenario.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WorldRun {
    pub world: String,
    /// The raw samples (the plots' input; not written to the JSON).
    #[serde(skip)]
    pub episodes: Vec<EpisodeData>,
    pub profiles: Vec<Profile>,
    /// SUMO only: cars SUMO refused or could not insert (inside the junction).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub insert_failures: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skipped_in_junction: Option<u64>,
}

/// Both worlds in one scenario and their comparison.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ScenarioReport {
    pub scenario: String,
    pub mirror: WorldRun,
    pub sumo: WorldRun,
    pub rows: Vec<MetricRow>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    pub policy: String,
    pub updater: String,
    pub episodes: u64,
    pub seed: u64,
    pub scenarios: Vec<ScenarioReport>,
}

/// Runs one episode in `world` and collects its behaviour samples.
pub fn collect_episode(
    world: &mut dyn World,
    map: &Map,
    params: &Params,
    cfg: &Config,
    ctx: &PolicyContext,
    scenario: &Scenario,
    episode: u64,
) -> Result<EpisodeData> {
    let seed = episode_seed(cfg.seed, scenario.name, episode);
    let mut sensor = Sensor::new(scenario.sensor)?;
    let mut updater = cfg.updater.build(&scenario.sensor)?;
    let mut policy = cfg.policy.build(ctx)?;
    let mut col = Collector::new(map, params.dt);
    let ctl = Controller {
        sensor: &mut sensor,
        updater: updater.as_mut(),
        policy: policy.as_mut(),
    };
    let (outcome, steps) = run_episode(world, ctl, params, seed, |v| col.observe(v.truth))?;
    col.observe(world.scene());
    Ok(col.finish(episode, seed, outcome, steps))
}

fn world_run(world: &str, episodes: Vec<EpisodeData>) -> WorldRun {
    WorldRun {
        world: world.into(),
        profiles: compare::profiles(&episodes),
        episodes,
        insert_failures: None,
        skipped_in_junction: None,
    }
}

/// Opens SUMO, or says why the harness cannot run.
pub fn open_sumo(map: &Arc<Map>, params: &Params, cfg: &Config) -> Result<SumoWorld> {
    let first = cfg
        .scenarios
        .first()
        .ok_or_else(|| Error::InvalidArgument("no scenario to compare".into()))?;
    let mut w =
        SumoWorld::new(map.clone(), *params, first.clone(), cfg.sumo.clone()).map_err(|e| {
            Error::Other(format!(
                "the fidelity harness compares the mirror with SUMO: {e}"
            ))
        })?;
    w.log_disagreements = false;
    Ok(w)
}

/// Runs every scenario's episodes in both worlds (SUMO in this process, one libsumo) and
/// compares them. `progress` is called after each episode with (done, total).
pub fn run(
    map: &Arc<Map>,
    params: &Params,
    cfg: &Config,
    ctx: &PolicyContext,
    mut progress: impl FnMut(u64, u64),
) -> Result<Report> {
    if cfg.episodes == 0 {
        return Err(Error::InvalidArgument(
            "--episodes must be at least 1".into(),
        ));
    }
    cfg.policy.build(ctx)?;
    let mut sumo = open_sumo(map, params, cfg)?;
    let total = 2 * cfg.episodes * cfg.scenarios.len() as u64;
    let mut done = 0;
    let mut scenarios = Vec::new();
    for sc in &cfg.scenarios {
        let mut mirror = MirrorWorld::new(map.clone(), *params, sc.clone());
        let mut m = Vec::new();
        for k in 0..cfg.episodes {
            m.push(collect_episode(&mut mirror, map, params, cfg, ctx, sc, k)?);
            done += 1;
            progress(done, total);
        }
        sumo.set_scenario(sc.clone());
        let before = *sumo.stats();
        let mut s = Vec::new();
        for k in 0..cfg.episodes {
            s.push(collect_episode(&mut sumo, map, params, cfg, ctx, sc, k)?);
            done += 1;
            progress(done, total);
        }
        let after = *sumo.stats();
        let rows = compare::compare(sc.name, &m, &s);
        let mut sumo_run = world_run("sumo", s);
        sumo_run.insert_failures = Some(after.insert_failures - before.insert_failures);
        sumo_run.skipped_in_junction = Some(after.skipped_in_junction - before.skipped_in_junction);
        scenarios.push(ScenarioReport {
            scenario: sc.name.into(),
            mirror: world_run("mirror", m),
            sumo: sumo_run,
            rows,
        });
    }
    Ok(Report {
        policy: cfg.policy.name().into(),
        updater: cfg.updater.name().into(),
        episodes: cfg.episodes,
        seed: cfg.seed,
        scenarios,
    })
}

fn fmt_stat(s: &Stat) -> String {
    if s.n == 0 {
        return "–".into();
    }
    let se = if s.se.is_finite() {
        format!("{:.3}", s.se)
    } else {
        "–".into()
    };
    format!("{:.3} ± {se} ({})", s.mean, s.n)
}

/// The comparison table: one line per metric, mirror and SUMO as mean ± se (units), SUMO −
/// mirror, the tolerance and the verdict.
pub fn format_table(report: &Report) -> String {
    let mut out = format!(
        "fidelity: policy {}, updater {}, {} episodes per scenario and world, seed {}\n\
         diff = SUMO - mirror; pairs: units both worlds have (same episode, road user, birth step), the diff taken over them\n\
         when they are at least {} and {:.0} % of the units, else ('-') the difference of the means\n\
         ok: yes = |diff| + 2 se within tolerance, NO = |diff| - 2 se beyond it, ? = undecided, n/a = under {} units\n",
        report.policy,
        report.updater,
        report.episodes,
        report.seed,
        compare::MIN_N,
        100.0 * compare::PAIRED_SHARE,
        compare::MIN_N
    );
    for sc in &report.scenarios {
        out.push_str(&format!(
            "\n{:<4} {:<40} {:<27} {:<27} {:>5} {:>16} {:>5} {:>4}\n",
            "scn",
            "metric",
            "mirror mean ± se (n)",
            "sumo mean ± se (n)",
            "pairs",
            "diff ± se",
            "tol",
            "ok"
        ));
        for r in &sc.rows {
            let metric = if r.unit.is_empty() {
                r.metric.clone()
            } else {
                format!("{} ({})", r.metric, r.unit)
            };
            let diff = if r.diff.is_finite() {
                let se = if r.diff_se.is_finite() {
                    format!("{:.3}", r.diff_se)
                } else {
                    "–".into()
                };
                format!("{:+.3} ± {se}", r.diff)
            } else {
                "–".into()
            };
            out.push_str(&format!(
                "{:<4} {:<40} {:<27} {:<27} {:>5} {:>16} {:>5} {:>4}\n",
                r.scenario,
                metric,
                fmt_stat(&r.mirror),
                fmt_stat(&r.sumo),
                if r.paired {
                    r.pairs.to_string()
                } else {
                    "-".into()
                },
                diff,
                r.tolerance,
                r.verdict.label()
            ));
        }
        if let (Some(f), Some(j)) = (sc.sumo.insert_failures, sc.sumo.skipped_in_junction) {
            out.push_str(&format!(
                "{:<4} sumo: {f} cars refused at insertion, {j} initial cars skipped inside the junction\n",
                sc.scenario
            ));
        }
    }
    out
}

/// The `fidelity` command: runs, prints the table, writes `fidelity.json`, `table.txt` and
/// the plots of every scenario under `out`.
pub fn command(
    map: &Arc<Map>,
    params: &Params,
    cfg: &Config,
    ctx: &PolicyContext,
    out: &Path,
) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let pb = crate::eval::progress_bar(2 * cfg.episodes * cfg.scenarios.len() as u64);
    pb.set_prefix("fidelity");
    let report = run(map, params, cfg, ctx, |d, _| pb.set_position(d))?;
    pb.finish_and_clear();
    let table = format_table(&report);
    print!("{table}");
    let json = out.join("fidelity.json");
    crate::io::write_json_atomic(&json, &report)?;
    let txt = out.join("table.txt");
    std::fs::write(&txt, &table).map_err(|e| Error::Write {
        path: txt.clone(),
        source: e,
    })?;
    let mut files = vec![json, txt];
    for sc in &report.scenarios {
        files.extend(plot::scenario_plots(sc, out)?);
    }
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
