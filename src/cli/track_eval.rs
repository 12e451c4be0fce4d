//! `track-eval`: tracking accuracy of belief updaters (or of bare networks) on held-out
//! trajectories.

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;

use safeturn::belief::{UpdaterKind, UpdaterSpec, dataset, encode::Variant, ensemble, tracking};
use safeturn::error::Result;
use safeturn::params::Params;

use super::args::{MapArgs, default_models};

/// The options of `track-eval`.
#[derive(Args)]
pub struct TrackEvalCmd {
    #[arg(long, default_value = "previous,ensemble,particle")]
    pub updater: String,
    #[arg(long, default_value_os_t = default_models())]
    pub models: PathBuf,
    #[arg(long, default_value_t = 200)]
    pub trajectories: usize,
    /// Seed of the held-out data (the training data use the model's seed).
    #[arg(long, default_value_t = 1001)]
    pub seed: u64,
    #[arg(long, default_value = "evaluation")]
    pub sensor: String,
    #[arg(long, default_value_t = 400)]
    pub steps: u32,
    /// Switch off the ensemble's visibility gate and track confirmation (the original's
    /// bookkeeping).
    #[arg(long)]
    pub no_gate: bool,
    /// Also score the joint car + pedestrian model in this directory (train-belief
    /// --joint), as the row "joint": car slot = the trajectory's car, pedestrian slot = its
    /// pedestrian.
    #[arg(long)]
    pub joint_models: Option<PathBuf>,
    /// Instead of the updaters, score the networks of these model directories
    /// (comma-separated) without the bookkeeping: members' mean prediction against the
    /// truth, per kind.
    #[arg(long, value_delimiter = ',')]
    pub nets: Vec<PathBuf>,
    /// JSON output.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub map: MapArgs,
}
impl TrackEvalCmd {
    /// Simulates the held-out trajectories, scores and prints (and writes) the rows.
    pub fn run(self, params: &Params) -> Result<()> {
        let spec = dataset::parse_sensor(&self.sensor)?;
        let map = Arc::new(self.map.load(params)?);
        let kinds = UpdaterKind::parse_list(&self.updater)?;
        let (trajectories, seed, sensor) = (self.trajectories, self.seed, &self.sensor);
        let cfg = dataset::DataConfig {
            trajectories,
            steps: self.steps,
            seed,
            birth: 0.05,
            sensor: spec,
        };
        let episodes = dataset::simulate_many(&map, params, &cfg, 0..trajectories as u64)?;
        if !self.nets.is_empty() {
            let rows = tracking::evaluate_net_dirs(&map, &episodes, &self.nets)?;
            println!(
                "network level, {trajectories} held-out trajectories (seed {seed}, sensor {sensor})"
            );
            print!("{}", tracking::net_table(&rows));
            if let Some(p) = &self.out {
                safeturn::io::write_json_atomic(p, &rows)?;
                println!("wrote {}", p.display());
            }
            return Ok(());
        }
        let joint = self
            .joint_models
            .as_ref()
            .map(|d| ensemble::EnsembleModel::load_variant(d, Variant::Joint).map(Arc::new))
            .transpose()?;
        let specs = kinds
            .into_iter()
            .map(|k| {
                UpdaterSpec::load(k, &self.models).map(|mut s| {
                    s.visibility_gate = !self.no_gate;
                    s
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let rows =
            tracking::evaluate_all(&map, &episodes, &specs, joint, !self.no_gate, &spec, seed)?;
        println!(
            "{} held-out trajectories (seed {seed}, sensor {sensor}), {} steps",
            trajectories,
            rows.first().map_or(0, |r| r.steps)
        );
        print!("{}", tracking::table(&rows));
        if let Some(p) = &self.out {
            safeturn::io::write_json_atomic(p, &rows)?;
            println!("wrote {}", p.display());
        }
        Ok(())
    }
}
