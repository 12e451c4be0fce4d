//! `train`, `plot` and `train-belief`: train a Q-network (masked or plain) and redraw its
//! learning curve; train the belief ensemble.

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;

use safeturn::belief::{dataset, encode::Variant, train};
use safeturn::error::{Error, Result};
use safeturn::params::Params;
use safeturn::rl::dqn::TrainConfig;

use super::args::{MapArgs, TableArgs, default_models};

/// The options of `train`.
#[derive(Args)]
#[command(group = clap::ArgGroup::new("mode").required(true).args(["masked", "plain"]))]
pub struct TrainCmd {
    /// Masked (safe-RL) training.
    #[arg(long)]
    pub masked: bool,
    /// Plain RL training, no mask.
    #[arg(long)]
    pub plain: bool,
    /// Training decisions (environment transitions).
    #[arg(long, default_value_t = 300_000)]
    pub steps: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output path without extension, e.g. models/safe-rl.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 5e-4)]
    pub lr: f32,
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// Discount per decision.
    #[arg(long, default_value_t = 0.95)]
    pub gamma: f32,
    #[arg(long, default_value_t = 400_000)]
    pub buffer: usize,
    /// Simulator steps (0.1 s) per training decision.
    #[arg(long, default_value_t = 5)]
    pub action_repeat: u32,
    #[arg(long, default_value_t = 1)]
    pub train_freq: u64,
    /// Target-network copy period (gradient steps).
    #[arg(long, default_value_t = 2000)]
    pub target_update: u64,
    /// Fraction of the steps over which ε decays linearly from 1 to 0.01.
    #[arg(long, default_value_t = 0.5)]
    pub eps_fraction: f64,
    /// Prioritized replay (α 0.6, β 0.4, ε 1e-3).
    #[arg(long)]
    pub prioritized: bool,
    /// Birth probability of a car and of a pedestrian per 0.1 s step.
    #[arg(long, default_value_t = 0.1)]
    pub birth: f64,
    /// Reward of a collision (the goal gives +1).
    #[arg(long, default_value_t = -1.0, allow_hyphen_values = true)]
    pub collision_reward: f32,
    /// Evaluations during training (evenly spaced, the last at the end).
    #[arg(long, default_value_t = 20)]
    pub evals: u64,
    /// Episodes per evaluation.
    #[arg(long, default_value_t = 200)]
    pub eval_episodes: u64,
    /// Threads of the periodic evaluation (training itself is single-threaded).
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub map: MapArgs,
    #[command(flatten)]
    pub table: TableArgs,
}
impl TrainCmd {
    /// Trains and writes the network's files.
    pub fn run(self, params: &Params) -> Result<()> {
        let mut cfg = TrainConfig::new(self.masked, self.steps, self.seed);
        cfg.lr = self.lr;
        cfg.batch = self.batch;
        cfg.gamma = self.gamma;
        cfg.buffer = self.buffer;
        cfg.action_repeat = self.action_repeat;
        cfg.train_freq = self.train_freq;
        cfg.target_update = self.target_update;
        cfg.eps_fraction = self.eps_fraction;
        cfg.prioritized = self.prioritized.then(Default::default);
        cfg.birth = self.birth;
        cfg.collision_reward = self.collision_reward;
        cfg.eval_every = (self.steps / self.evals.max(1)).max(1);
        cfg.eval_episodes = self.eval_episodes.max(1);
        cfg.validate()?;
        let map = Arc::new(self.map.load(params)?);
        let ps = if self.masked {
            Some(self.table.table(&map, params)?)
        } else {
            None
        };
        let pool = super::thread_pool(self.threads)?;
        let command = std::env::args().collect::<Vec<_>>().join(" ");
        let s = safeturn::rl::train::train_to_files(
            &map,
            params,
            ps,
            &cfg,
            &self.out,
            &self.table.resolution,
            &command,
            &pool,
        )?;
        println!(
            "trained {} decisions in {:.1} s ({:.0} decisions/s); best at step {} (score {:.4}); wrote {}.{{json,last.json,curve.csv,curve.svg,train.json}}",
            cfg.steps,
            s.wall_s,
            s.decisions_per_s,
            s.best_step,
            s.best_score,
            self.out.display()
        );
        Ok(())
    }
}

/// The options of `plot`.
#[derive(Args)]
pub struct PlotCmd {
    #[arg(long)]
    pub curve: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value = "learning curve")]
    pub title: String,
}
impl PlotCmd {
    /// Reads the curve and writes the SVG.
    pub fn run(self) -> Result<()> {
        let c = safeturn::rl::plot::read_csv(&self.curve)?;
        if c.is_empty() {
            return Err(Error::InvalidArgument(format!(
                "{} has no rows",
                self.curve.display()
            )));
        }
        safeturn::io::write_text(&self.out, safeturn::rl::plot::svg(&c, &self.title))?;
        println!("wrote {}", self.out.display());
        Ok(())
    }
}

/// The options of `train-belief`.
#[derive(Args)]
pub struct TrainBeliefCmd {
    #[arg(long, default_value_t = 5)]
    pub members: usize,
    /// Trajectories per member (the paper: 3000).
    #[arg(long, default_value_t = 300)]
    pub trajectories: usize,
    /// Validation trajectories (shared by the members).
    #[arg(long, default_value_t = 60)]
    pub validation: usize,
    /// LSTM hidden units (the original: 128).
    #[arg(long, default_value_t = 64)]
    pub hidden: usize,
    /// Units of the dense layer (the original: 64).
    #[arg(long, default_value_t = 32)]
    pub dense: usize,
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    /// Sequences per Adam step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f32,
    /// Steps per trajectory (0.1 s each).
    #[arg(long, default_value_t = 400)]
    pub steps: u32,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Sensor of the data: evaluation, original, default or perfect.
    #[arg(long, default_value = "evaluation")]
    pub sensor: String,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Train the joint car + pedestrian model (one network per member, 21 inputs, 12
    /// outputs) instead of per-entity trackers. It is measured by track-eval
    /// --joint-models, not usable as --updater.
    #[arg(long)]
    pub joint: bool,
    /// Kinds of per-entity trackers to train, comma-separated (car, pedestrian). A file
    /// with one kind is for study (track-eval --nets), not for the updater.
    #[arg(long, default_value = "car,pedestrian")]
    pub kinds: String,
    #[arg(long, default_value_os_t = default_models())]
    pub out: PathBuf,
    #[command(flatten)]
    pub map: MapArgs,
}
impl TrainBeliefCmd {
    /// Trains the ensemble, saves it with its loss curve and prints the final losses.
    pub fn run(self, params: &Params) -> Result<()> {
        let spec = dataset::parse_sensor(&self.sensor)?;
        let map = Arc::new(self.map.load(params)?);
        let cfg = train::TrainConfig {
            members: self.members,
            trajectories: self.trajectories,
            validation: self.validation,
            hidden: self.hidden,
            dense: self.dense,
            epochs: self.epochs,
            batch: self.batch,
            lr: self.lr,
            seed: self.seed,
            data: dataset::DataConfig {
                trajectories: self.trajectories,
                steps: self.steps,
                seed: self.seed,
                birth: 0.05,
                sensor: spec,
            },
            sensor_name: self.sensor.clone(),
            variant: if self.joint {
                Variant::Joint
            } else {
                Variant::PerEntity
            },
            kinds: train::parse_kinds(&self.kinds)?,
        };
        let pool = super::thread_pool(self.threads)?;
        let (model, path, curve) = train::train_to_dir(&map, params, &cfg, &self.out, &pool)?;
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
        for p in curve.iter().filter(|p| p.epoch == self.epochs) {
            println!(
                "  {:<10} member {}: train loss {:.4}, validation loss {:.4}",
                p.kind, p.member, p.train_loss, p.val_loss
            );
        }
        Ok(())
    }
}
