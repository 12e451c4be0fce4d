//! The command line: the options of every command (clap) and, per command family, the small
//! function that calls the library and prints its results. `src/main.rs` parses and
//! dispatches to these.

pub mod args;
pub mod bench;
pub mod check;
pub mod eval;
pub mod fidelity;
pub mod map;
pub mod render;
pub mod track_eval;
pub mod train;

use clap::{Parser, Subcommand};

use safeturn::error::{Error, Result};

/// The command line of `safeturn`.
#[derive(Parser)]
#[command(
    name = "safeturn",
    version,
    about = "Safe RL with scene decomposition at a SUMO T-intersection"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The commands.
#[derive(Subcommand)]
pub enum Command {
    /// Evaluate policies on scenarios, many episodes in parallel; prints a table and writes JSON.
    Eval(eval::EvalCmd),
    /// Train a Q-network on the canonical scenario (double DQN): masked (safe RL, within A_safe
    /// of the P_S table, reward 1 at the goal) or plain (reward -1 collision, +1 goal). Writes
    /// NAME.json (the best network by evaluation), NAME.last.json, NAME.curve.csv,
    /// NAME.curve.svg and NAME.train.json (settings, wall time, figures).
    Train(train::TrainCmd),
    /// Redraw a learning curve (NAME.curve.csv) as SVG.
    Plot(train::PlotCmd),
    /// Build (or load from the cache) the model checker's P_S table and print its figures.
    Check(check::CheckCmd),
    /// Run one episode and optionally write a per-step, per-entity trace.
    Run(eval::RunCmd),
    /// Draw one step of an episode as SVG: lanes, crossings, buildings, the ego, true and
    /// observed road users, phantoms and sight lines.
    Render(render::RenderCmd),
    /// Write a building as a SUMO additional file of `<poly>` shapes (the mirror's geometry).
    Obstacles(render::ObstaclesCmd),
    /// Print the table of one or more evaluation files (`eval --out`, mirror or SUMO), in
    /// order; --out writes their records as one file.
    Table(eval::TableCmd),
    /// Print what the map derived from the network: routes, priorities, conflicts, crossings.
    Map(map::MapCmd),
    /// Train the belief ensemble (five LSTMs per entity kind, each on its own simulated
    /// trajectories); writes the weights, their settings and the loss curve (CSV and SVG).
    TrainBelief(train::TrainBeliefCmd),
    /// Tracking accuracy of belief updaters on held-out trajectories: position RMSE of visible
    /// and occluded road users, presence Brier score and AUC.
    TrackEval(track_eval::TrackEvalCmd),
    /// The paper's Fig. 4: an occluded car tracked by the belief updater over several frames
    /// (predicted positions of the hypotheses and a presence gauge), as one SVG.
    RenderBelief(render::RenderBeliefCmd),
    /// Benchmarks that print figures.
    Bench(bench::BenchCmd),
    /// Run the same seeded episodes on the mirror and on SUMO and compare them behaviour by
    /// behaviour: prints a table, writes fidelity.json, table.txt and plots to --out.
    Fidelity(fidelity::FidelityCmd),
    /// The evaluation report: Fig. 7, Fig. 6, the P_S calibration and the tables, as a static
    /// HTML page with SVG and PNG figures and a markdown fragment (docs/report.md).
    Report(safeturn::report::Args),
    /// Internal: one SUMO worker process of `eval --world sumo` (JSON lines on stdin/stdout).
    #[command(hide = true)]
    SumoWorker(fidelity::SumoWorkerCmd),
}

/// A rayon pool of `threads` threads (all cores if `None`).
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| Error::Other(format!("thread pool: {e}")))
}
