//! `check`: build (or load) the model checker's P_S table and print its figures; export it for
//! Storm and compare; validate it by Monte Carlo.

use std::path::PathBuf;
use std::sync::Arc;

use clap::Args;

use safeturn::checker::export::{Export, ExportReport};
use safeturn::checker::validate::{self, Validation};
use safeturn::checker::{self, PsTable, SolveStats};
use safeturn::error::Result;
use safeturn::params::Params;

use super::args::{MapArgs, TableArgs};

/// The options of `check`.
#[derive(Args)]
pub struct CheckCmd {
    /// Rebuild even if a cached table exists.
    #[arg(long)]
    pub force: bool,
    /// Export the model's part reachable from the ego's start (every car with no
    /// pedestrian, every pedestrian with no car) in Storm's explicit format to DIR.
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// With --export: check the export with stormpy (scripts/setup-storm.sh) and compare.
    #[arg(long, requires = "export")]
    pub storm: bool,
    /// Monte Carlo validation: from N sampled states, follow in the mirror the budget shield at
    /// P_S − δ taking the fastest action it allows (--validate-allowance).
    #[arg(long)]
    pub validate: Option<usize>,
    /// Episodes per sampled state for --validate.
    #[arg(long, default_value_t = 20)]
    pub validate_episodes: u32,
    /// With --validate: δ, the success probability the validation's controller may spend on
    /// progress (a budget shield at P_S(s_0) − δ taking the fastest action it allows); a bin
    /// is calibrated when its success is at least its mean P_S − δ − 2 se.
    #[arg(long, requires = "validate", default_value_t = validate::ALLOWANCE)]
    pub validate_allowance: f64,
    /// With --validate: the seed of the sampled states and their episodes.
    #[arg(long, requires = "validate", default_value_t = validate::SEED)]
    pub validate_seed: u64,
    /// With --validate: write the reliability plot to FILE.svg and FILE.png, and its rows to
    /// FILE.json (what `safeturn report --calibration FILE.json` redraws).
    #[arg(long, requires = "validate")]
    pub validate_plot: Option<PathBuf>,
    #[command(flatten)]
    pub map: MapArgs,
    #[command(flatten)]
    pub table: TableArgs,
}
impl CheckCmd {
    /// Builds, exports or validates the table, as the flags say.
    pub fn run(self, params: &Params) -> Result<()> {
        let map = self.map.load(params)?;
        let checker = self.table.checker()?;
        if let Some(dir) = &self.export {
            let ex = checker::export::export(&map, params, &checker, dir)?;
            print_export(&ex.report, dir);
            let explicit = ex.compare_explicit(&checker);
            println!(
                "explicit certified solve: {:.3} s, {} lower + {} upper sweeps, gap {:.2e}; factorized vs explicit: lower {:.2e}, upper {:.2e}",
                explicit.explicit_s,
                explicit.sweeps,
                explicit.verify_sweeps,
                explicit.gap.unwrap_or(f64::NAN),
                explicit.lower_diff,
                explicit.upper_diff
            );
            if self.storm {
                print_storm(&ex, dir, &explicit)?;
            }
            return Ok(());
        }
        if let Some(n) = self.validate {
            let map = Arc::new(map);
            let (t, _) = PsTable::load_or_build(&self.table.tables, &map, params, &checker, true)?;
            let v = validate::run(
                &map,
                params,
                &t,
                n,
                self.validate_episodes,
                self.validate_allowance,
                self.validate_seed,
            )?;
            print_validation(&v);
            if let Some(stem) = self.validate_plot.as_deref() {
                for f in validate::reliability_plot(&v.rows, stem)? {
                    println!("plot: {}", f.display());
                }
                let rows = stem.with_extension("json");
                safeturn::io::write_json_atomic(&rows, &v.rows)?;
                println!("rows: {}", rows.display());
            }
            return Ok(());
        }
        let path = PsTable::cache_path(&self.table.tables, &map, params, &checker)?;
        if path.exists() && !self.force {
            let t = PsTable::load_or_build(&self.table.tables, &map, params, &checker, false)?.0;
            println!("cached table {} ({} states)", path.display(), t.meta.states);
            if let Some(s) = t.meta.stats {
                print_check_stats(&s);
            }
            return Ok(());
        }
        let (t, stats) = checker::build_table(&map, params, &checker, true)?;
        t.save(&path)?;
        println!("wrote {}", path.display());
        print_check_stats(&stats);
        Ok(())
    }
}

fn print_export(r: &ExportReport, dir: &std::path::Path) {
    println!(
        "exported {} states, {} transitions to {} (grid {} states; our factorized certified solve {:.3} s: {} lower + {} upper sweeps, gap {:.2e})",
        r.states,
        r.transitions,
        dir.display(),
        r.grid_states,
        r.factorized_s,
        r.sweeps,
        r.verify_sweeps,
        r.gap.unwrap_or(f64::NAN)
    );
}

fn print_storm(
    ex: &Export,
    dir: &std::path::Path,
    explicit: &checker::export::ExplicitReport,
) -> Result<()> {
    let s = ex.compare_storm(dir, explicit)?;
    print!("{}", s.stdout);
    println!(
        "Storm (sound, ±{:.0e}) vs our certified [L, U]: Storm lies outside by at most {:.2e} ({}); max |L - Storm| {:.2e}, max |U - Storm| {:.2e}; explicit [L, U] outside by {:.2e}",
        s.precision,
        s.outside,
        if s.bracketed() {
            "bracketed within Storm's precision"
        } else {
            "NOT bracketed"
        },
        s.lower_diff,
        s.upper_diff,
        s.explicit_outside
    );
    let factorized_s = ex.report.factorized_s;
    let explicit_s = explicit.explicit_s;
    println!(
        "wall time: Storm {:.3} s (process, incl. parsing) vs ours {factorized_s:.3} s factorized (whole grid) / {explicit_s:.3} s explicit: ratio Storm / factorized {:.1}, Storm / explicit {:.1}",
        s.wall_s,
        s.wall_s / factorized_s,
        s.wall_s / explicit_s
    );
    Ok(())
}

fn print_validation(v: &Validation) {
    println!(
        "Monte Carlo validation: {} sampled canonical states x {} mirror episodes, the budget shield at P_S - {} taking the fastest action it allows, horizon 300 s ({:.1} s)",
        v.states, v.episodes, v.allowance, v.seconds
    );
    print!("{}", validate::format_rows(&v.rows));
}

fn print_check_stats(s: &SolveStats) {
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
