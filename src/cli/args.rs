//! Options shared by several commands: the network (`--net`, `--routes`), the P_S table and
//! the policies' context (`--resolution`, `--tables`, `--models`, ...), one episode's
//! controller (`run`, `render`) and the SUMO backend (`--sumocfg`, `--sumo-api`).

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;

use safeturn::belief::{Qmdp, UpdaterKind, UpdaterSpec};
use safeturn::checker::shield::ShieldKind;
use safeturn::checker::{self, CheckerParams, PsTable, Resolution};
use safeturn::error::{Error, Result};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::{HoldMode, PolicyContext, PolicyKind};
use safeturn::world::sumo::SumoOptions;

/// The SUMO network and route files of the intersection.
#[derive(Args, Clone)]
pub struct MapArgs {
    /// SUMO network (.net.xml) of the intersection.
    #[arg(long, default_value_os_t = Map::default_paths().0)]
    pub net: PathBuf,
    /// SUMO route file with the vehicle types and the routes.
    #[arg(long, default_value_os_t = Map::default_paths().1)]
    pub routes: PathBuf,
}

impl MapArgs {
    /// Loads the map of `--net` and `--routes`.
    pub fn load(&self, params: &Params) -> Result<Map> {
        Map::load(&self.net, &self.routes, params.window)
    }
}

/// The model checker's table and the policies' settings.
#[derive(Args, Clone)]
pub struct TableArgs {
    /// Grid of the model checker: paper (2 m, 2 m/s, pedestrians 1 m), paper-registration
    /// (paper with the pedestrians' registration thresholds as ego nodes; docs/checker.md),
    /// fine (paper with 1 m positions), fine-ego (paper with 1 m ego positions), coarse (4 m, 5 m/s, 2.5 m) or tiny (8 m, 5 m/s, 5 m;
    /// small enough to export).
    #[arg(long, default_value = "paper")]
    pub resolution: String,
    /// Appearance probability of a car per model step (default: the checker's).
    #[arg(long)]
    pub car_birth: Option<f64>,
    /// Appearance probability of a pedestrian per model step (default: the checker's).
    #[arg(long)]
    pub ped_birth: Option<f64>,
    /// Directory of cached P_S tables.
    #[arg(long, default_value_os_t = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("cache"))]
    pub tables: PathBuf,
    /// Directory of the trained Q-networks (safe-rl.json, rl.json).
    #[arg(long, default_value_os_t = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models"))]
    pub models: PathBuf,
    /// How safe-rule-based, safe-rl and rl weigh the belief's hypotheses (QMDP): presence
    /// (every track, weighted by its presence) or threshold (the original: tracks above the
    /// presence threshold, uniform weights).
    #[arg(long, default_value = "presence")]
    pub qmdp: String,
    /// The masked policies' shield: budget (the episode's risk budget 1 − λ, carried over
    /// the decisions) or threshold (the paper's per-decision P_S > λ).
    #[arg(long, default_value = "budget")]
    pub shield: String,
    /// Steps each decision of the masked and learned policies is held (default: the table's
    /// model step, 5; the networks' training repeat).
    #[arg(long)]
    pub decision_steps: Option<u32>,
    /// The masked policies' held decision: fixed (held for the whole period) or interruptible
    /// (re-decided once the shield refuses the held action in 2 consecutive steps).
    #[arg(long, default_value = "fixed")]
    pub hold: String,
}

/// The controller of one episode: policy, belief updater and which episode (`run`, `render`).
#[derive(Args, Clone)]
pub struct EpisodeArgs {
    #[arg(long, default_value = "rule-based")]
    pub policy: String,
    /// Belief updater the policy acts on: previous, ensemble or particle.
    #[arg(long, default_value = "previous")]
    pub updater: String,
    /// Directory of the trained belief ensemble (safeturn train-belief).
    #[arg(id = "belief_models", long = "belief-models", default_value_os_t = default_models())]
    pub models: PathBuf,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Episode index within the run seed (the evaluator's episode numbering).
    #[arg(long, default_value_t = 0)]
    pub episode: u64,
    #[command(flatten)]
    pub map: MapArgs,
    #[command(flatten)]
    pub table: TableArgs,
}

/// [`EpisodeArgs`] parsed and loaded.
pub struct Episode {
    pub pk: PolicyKind,
    pub uk: UpdaterKind,
    pub spec: UpdaterSpec,
    pub map: Arc<Map>,
    pub ctx: PolicyContext,
    pub seed: u64,
    pub episode: u64,
}

impl EpisodeArgs {
    /// Parses the policy and updater, loads the updater's models, the map and the policy's
    /// context.
    pub fn resolve(&self, params: &Params) -> Result<Episode> {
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
    pub fn worker_args(&self) -> Vec<String> {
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
        a.extend(["--hold".into(), self.hold.clone()]);
        if let Some(p) = self.car_birth {
            a.extend(["--car-birth".into(), p.to_string()]);
        }
        if let Some(p) = self.ped_birth {
            a.extend(["--ped-birth".into(), p.to_string()]);
        }
        a
    }

    /// The model checker's parameters: the resolution and the birth probabilities.
    pub fn checker(&self) -> Result<CheckerParams> {
        let res = Resolution::parse(&self.resolution)?;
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
    pub fn context(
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
            hold: HoldMode::parse(&self.hold)?,
            ..PolicyContext::default()
        }
        .with_models(&self.models, params, policies)?;
        if policies.iter().any(|p| p.needs_table()) {
            ctx.table = Some(self.table(map, params)?);
        }
        Ok(ctx)
    }

    /// The P_S table at this resolution, loaded from the cache or built.
    pub fn table(&self, map: &Map, params: &Params) -> Result<checker::SharedTable> {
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

/// The SUMO API a build drives by default: the C++ one when it is linked in.
pub const DEFAULT_SUMO_API: &str = if cfg!(feature = "sumo-cpp") {
    "cpp"
} else {
    "python"
};

/// How to run SUMO.
#[derive(Args, Clone)]
pub struct SumoArgs {
    /// SUMO: configuration to load instead of sumo/scenario_<name>.sumocfg.
    #[arg(long)]
    pub sumocfg: Option<PathBuf>,
    /// SUMO: how to drive it: python (libsumo embedded with pyo3; the default build) or cpp (C
    /// shim over SUMO's C++ API; the default of a build with --features sumo-cpp).
    #[arg(long, default_value = DEFAULT_SUMO_API)]
    pub sumo_api: String,
}

impl SumoArgs {
    /// The SUMO options of `--sumocfg` and `--sumo-api`.
    pub fn options(&self) -> Result<SumoOptions> {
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
    pub fn worker_args(&self) -> Vec<String> {
        let mut a = vec!["--sumo-api".to_string(), self.sumo_api.clone()];
        if let Some(c) = &self.sumocfg {
            a.extend(["--sumocfg".into(), c.display().to_string()]);
        }
        a
    }
}

/// The default directory of the belief ensemble: `models/belief` of the repository.
pub fn default_models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/belief")
}
