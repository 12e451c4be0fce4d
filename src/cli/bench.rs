//! `bench ...`: run a benchmark of [`safeturn::bench`] and print its report (`--json FILE`
//! also writes the decision and updater reports).

use std::path::PathBuf;
use std::sync::Arc;

use clap::{Args, Subcommand};

use safeturn::belief::UpdaterKind;
use safeturn::bench::{
    self, CheckReport, DecisionReport, MirrorReport, NetworkReport, SensorReport, SumoReport,
    UpdaterReport,
};
use safeturn::error::Result;
use safeturn::params::Params;
use safeturn::policy::PolicyKind;
use safeturn::scenario::Scenario;

use super::args::{MapArgs, SumoArgs, TableArgs, default_models};

/// The options of `bench`.
#[derive(Args)]
pub struct BenchCmd {
    #[command(subcommand)]
    pub what: BenchCommand,
}
/// The benchmarks.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// Decision time of one policy call (decomposition, P_S lookups, Q evaluations) with 1 to
    /// 10 cars and one pedestrian, one thread (the paper's Fig. 6): over all calls, and over
    /// the calls that decide (the held ones excluded).
    Decision(DecisionCmd),
    /// Mirror simulator throughput with the rule-based ego: episodes/s and entity-steps/s.
    Mirror(MirrorCmd),
    /// SUMO: bare libsumo stepping vs the full controller loop, measured in one run.
    Sumo(SumoCmd),
    /// Belief update cost per step with 1 to 10 cars and 1 pedestrian, for each updater (the
    /// paper's Fig. 6).
    Updater(UpdaterCmd),
    /// Sensor cost per call on a crowded scene (10 cars, 10 pedestrians, two buildings).
    Sensor(SensorCmd),
    /// The model checker: one build of the P_S table in memory (nothing cached), its wall
    /// and CPU time, peak memory, sweeps and certified gap.
    Check(CheckCmd),
}

impl BenchCmd {
    /// Runs the benchmark and prints its report.
    pub fn run(self, params: &Params) -> Result<()> {
        match self.what {
            BenchCommand::Decision(c) => c.run(params),
            BenchCommand::Mirror(c) => c.run(params),
            BenchCommand::Sumo(c) => c.run(params),
            BenchCommand::Updater(c) => c.run(params),
            BenchCommand::Sensor(c) => c.run(params),
            BenchCommand::Check(c) => c.run(params),
        }
    }
}

/// The options of `bench decision`.
#[derive(Args)]
pub struct DecisionCmd {
    /// Calls per configuration.
    #[arg(long, default_value_t = 2000)]
    pub calls: u64,
    /// Comma-separated policies to time.
    #[arg(long, default_value = "safe-rl,rl")]
    pub policy: String,
    /// Comma-separated numbers of cars (1 to 10) of the scenes.
    #[arg(long, default_value = "1,2,3,4,5,6,7,8,9,10")]
    pub cars: String,
    /// Also write the report as JSON to FILE, the file `safeturn report --bench-decision`
    /// reads (docs/report.md, "Bench JSON").
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Free text for the JSON's "note" (the machine, what else ran), quoted under Fig. 6.
    #[arg(long, value_name = "TEXT", requires = "json")]
    pub note: Option<String>,
    #[command(flatten)]
    pub map: MapArgs,
    #[command(flatten)]
    pub table: TableArgs,
}
impl DecisionCmd {
    /// Times the policies and prints (and writes) the report.
    pub fn run(self, params: &Params) -> Result<()> {
        let policies = PolicyKind::parse_list(&self.policy)?;
        let cars = bench::parse_cars(&self.cars)?;
        let map = self.map.load(params)?;
        let ctx = self.table.context(&map, params, &policies)?;
        let mut r = bench::decision(&map, params, &policies, &ctx, &cars, self.calls)?;
        r.note = self.note;
        print_decision(&r);
        write_json(self.json.as_deref(), &r)
    }
}

/// The options of `bench check`.
#[derive(Args)]
pub struct CheckCmd {
    /// Also write the report as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub map: MapArgs,
    #[command(flatten)]
    pub table: TableArgs,
}
impl CheckCmd {
    /// Builds the table once and prints the figures.
    pub fn run(self, params: &Params) -> Result<()> {
        let map = self.map.load(params)?;
        let r = bench::check(&map, params, &self.table.checker()?)?;
        print_check(&r);
        write_json(self.json.as_deref(), &r)
    }
}

fn print_check(r: &CheckReport) {
    let s = &r.stats;
    let opt = |x: Option<f64>, unit: &str| x.map_or("n/a".into(), |x| format!("{x:.1} {unit}"));
    println!(
        "model checker, {} states on {} thread(s): {:.1} s wall ({:.1} s model, {:.1} s solve), CPU {}, peak RSS {}",
        s.states,
        r.threads,
        r.wall_s,
        s.model_s,
        s.solve_s,
        opt(r.cpu_s, "s"),
        opt(r.peak_rss_mib, "MiB")
    );
    println!(
        "  {} lower + {} upper sweeps, {} end components ({} states), certified gap {:.2e}",
        s.sweeps,
        s.verify_sweeps,
        s.ecs,
        s.ec_states,
        s.gap.unwrap_or(f64::NAN)
    );
}

/// The options of `bench mirror`.
#[derive(Args)]
pub struct MirrorCmd {
    #[arg(long, default_value = "e")]
    pub scenario: String,
    #[arg(long, default_value_t = 2000)]
    pub episodes: u64,
    #[command(flatten)]
    pub map: MapArgs,
}
impl MirrorCmd {
    /// Runs the episodes and prints the throughput.
    pub fn run(self, params: &Params) -> Result<()> {
        let sc = Scenario::get(&self.scenario)?;
        let map = Arc::new(self.map.load(params)?);
        print_mirror(&bench::mirror(&map, params, &sc, self.episodes)?);
        Ok(())
    }
}

/// The options of `bench sumo`.
#[derive(Args)]
pub struct SumoCmd {
    #[arg(long, default_value = "e")]
    pub scenario: String,
    #[arg(long, default_value_t = 200)]
    pub episodes: u64,
    #[command(flatten)]
    pub sumo: SumoArgs,
    #[command(flatten)]
    pub map: MapArgs,
}
impl SumoCmd {
    /// Runs the episodes on SUMO and prints where the time goes.
    pub fn run(self, params: &Params) -> Result<()> {
        let sc = Scenario::get(&self.scenario)?;
        let map = Arc::new(self.map.load(params)?);
        let r = bench::sumo(&map, params, &sc, self.episodes, self.sumo.options()?)?;
        print_sumo(&r);
        Ok(())
    }
}

/// The options of `bench updater`.
#[derive(Args)]
pub struct UpdaterCmd {
    #[arg(long, default_value = "previous,ensemble,particle")]
    pub updater: String,
    #[arg(long, default_value_os_t = default_models())]
    pub models: PathBuf,
    /// Comma-separated numbers of cars (1 to 10) of the scenes.
    #[arg(long, default_value = "1,2,4,6,8,10")]
    pub cars: String,
    /// Steps per episode of the benchmark.
    #[arg(long, default_value_t = 200)]
    pub steps: u32,
    #[arg(long, default_value_t = 5)]
    pub episodes: u32,
    /// Time the particle filter and the ensemble without the shield's view beside their
    /// belief (`eval --ungrounded`; rows named "<updater>-ungrounded").
    #[arg(long)]
    pub ungrounded: bool,
    /// Also write the report as JSON to FILE, the file `safeturn report --bench-updater`
    /// reads (docs/report.md, "Bench JSON").
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Free text for the JSON's "note" (the machine, what else ran), quoted under Fig. 6.
    #[arg(long, value_name = "TEXT", requires = "json")]
    pub note: Option<String>,
    #[command(flatten)]
    pub map: MapArgs,
}
impl UpdaterCmd {
    /// Times the updaters and prints (and writes) the report.
    pub fn run(self, params: &Params) -> Result<()> {
        let map = Arc::new(self.map.load(params)?);
        let kinds = UpdaterKind::parse_list(&self.updater)?;
        let cars = bench::parse_cars(&self.cars)?;
        let mut r = bench::updater(
            &map,
            params,
            &kinds,
            &self.models,
            &cars,
            self.steps,
            self.episodes,
            !self.ungrounded,
        )?;
        r.note = self.note;
        print_updater(&r);
        write_json(self.json.as_deref(), &r)
    }
}

/// The options of `bench sensor`.
#[derive(Args)]
pub struct SensorCmd {
    /// Number of sensor calls per configuration.
    #[arg(long, default_value_t = 200_000)]
    pub calls: u64,
    #[command(flatten)]
    pub map: MapArgs,
}
impl SensorCmd {
    /// Times the sensor and prints the report.
    pub fn run(self, params: &Params) -> Result<()> {
        let map = self.map.load(params)?;
        print_sensor(&bench::sensor(&map, self.calls)?);
        Ok(())
    }
}

/// Writes a report to `--json FILE`, if given.
fn write_json<T: serde::Serialize>(path: Option<&std::path::Path>, report: &T) -> Result<()> {
    if let Some(p) = path {
        safeturn::io::write_json_atomic(p, report)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

fn print_network(n: &NetworkReport) {
    println!(
        "Q-network 12-32-32-32-32-4 (hand-written, f32): forward batch 1 {:.2} µs; double-DQN train step, batch 32 {:.1} µs",
        n.forward_us, n.train_step_us
    );
}

/// An optional count as the tables print it.
fn count(x: Option<impl std::fmt::Display>) -> String {
    x.map_or("?".to_string(), |v| v.to_string())
}

fn print_decision(r: &DecisionReport) {
    if let Some(n) = &r.network {
        print_network(n);
    }
    println!(
        "decision time per policy call (decomposition, P_S lookups, Q evaluations), 1 thread, {} calls each",
        count(r.calls)
    );
    println!(
        "{:<16} {:>5} {:>5} {:>6} {:>12} {:>12} {:>10} {:>10} {:>14}",
        "policy",
        "cars",
        "peds",
        "pairs",
        "mean µs",
        "median µs",
        "p99 µs",
        "decisions",
        "µs/decision"
    );
    let f = |x: Option<f64>, prec: usize| x.map_or("?".to_string(), |v| format!("{v:.prec$}"));
    for row in &r.rows {
        println!(
            "{:<16} {:>5} {:>5} {:>6} {:>12} {:>12} {:>10} {:>10} {:>14.2}",
            row.policy,
            row.n_cars,
            row.n_pedestrians,
            count(row.pairs),
            f(row.call_us, 2),
            f(row.call_median_us, 2),
            f(row.call_p99_us, 1),
            count(row.decisions),
            row.decision_us
        );
    }
}

fn print_updater(r: &UpdaterReport) {
    // The car and pedestrian counts, in the order of the rows.
    let distinct = |f: fn(&safeturn::bench::UpdaterRow) -> u32| {
        let mut v: Vec<String> = Vec::new();
        for x in r.rows.iter().map(f).map(|n| n.to_string()) {
            if !v.contains(&x) {
                v.push(x);
            }
        }
        v.join(",")
    };
    println!(
        "belief update cost per step, {} cars + {} pedestrian, {} buildings, evaluation sensor, {} episodes x {} steps, 1 thread",
        distinct(|x| x.n_cars),
        distinct(|x| x.n_pedestrians),
        count(r.buildings),
        count(r.episodes),
        count(r.steps)
    );
    for row in &r.rows {
        println!(
            "  {:<10} {:>3} cars {:>9.1} µs/step wall, {} µs/step CPU  ({} tracks/step on average)",
            row.updater,
            row.n_cars,
            row.update_us,
            row.update_cpu_us
                .map_or("?".to_string(), |c| format!("{c:.1}")),
            row.tracks_per_step
                .map_or("?".to_string(), |t| format!("{t:.1}"))
        );
    }
}

fn print_sensor(r: &SensorReport) {
    println!(
        "sensor cost per call, {} cars + {} pedestrians, {} buildings ({} of {} targets occluded), {} calls, 1 thread",
        r.cars, r.pedestrians, r.buildings, r.occluded, r.targets, r.calls
    );
    for row in &r.rows {
        println!(
            "  {:<40} {:>8.2} µs/call  {:>10.0} calls/s  {:>6.2} detections/call",
            row.name, row.us_per_call, row.calls_per_s, row.detections_per_call
        );
    }
    println!(
        "  {:<40} {:>8.2} µs/call  {:>10.0} calls/s  ({:.1} ns per target)",
        "occlusion tests only (20 sight lines)",
        r.occlusion_us_per_call,
        r.occlusion_calls_per_s,
        r.occlusion_ns_per_target
    );
}

fn print_mirror(r: &MirrorReport) {
    println!(
        "mirror throughput, scenario {}, rule-based ego on the previous observation, {} episodes",
        r.scenario, r.episodes
    );
    for row in &r.rows {
        let wall = row.wall_s;
        println!(
            "  {} thread(s): {:>9.0} episodes/s  {:>11.0} steps/s  {:>11.0} entity-steps/s  ({:.2} s, {:.1} entities/step)",
            row.threads,
            r.episodes as f64 / wall,
            row.steps as f64 / wall,
            row.entity_steps as f64 / wall,
            wall,
            row.entity_steps as f64 / row.steps as f64
        );
    }
}

fn print_sumo(r: &SumoReport) {
    let steps = r.steps;
    let per = |d: f64| 1e3 * d / steps as f64;
    let (step_s, loop_s, pol_s) = (r.step_s, r.loop_s, r.policy_s);
    let (read, control, spawn) = (r.read_s, r.control_s, r.spawn_s);
    println!(
        "SUMO benchmark ({} API), scenario {}, rule-based ego, {} episodes, {} steps ({:.1} entities/step)",
        r.api,
        r.scenario,
        r.episodes,
        steps,
        r.entity_steps as f64 / steps as f64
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
        1e3 * r.load_s / r.episodes as f64,
        r.episodes as f64 / r.wall_s,
        r.wall_s
    );
}
