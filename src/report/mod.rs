//! `safeturn report`: the paper's evaluation as one static page. It reads evaluation files
//! (the JSON arrays of `safeturn eval --out`, mirror and SUMO), the benchmark figures
//! ([`bench`]) and the P_S calibration, and writes into one directory:
//!
//! - `index.html`: the page (no script, no server; the figures as `<img>` of their SVG, each
//!   linking its PNG);
//! - `fig7.{svg,png}`: the paper's Fig. 7, steps to the goal and collision rate per scenario
//!   and policy with standard-error bars, one column per world, the paper's values marked;
//! - `fig6.{svg,png}`: the paper's Fig. 6, decision time and belief-update time against the
//!   number of cars (when bench files are given);
//! - `ps_calibration.{svg,png}`: the reliability plot of P_S (when given);
//! - `tables.md`: the same tables in markdown, with the figures, for the README to point to.
//!
//! Every table cell comes from the input files through [`crate::eval::table_cells`] (the
//! precision of `safeturn table`); nothing is typed. The outputs depend only on the inputs
//! (no time stamps), so the committed report is what the command writes.

mod figures;
pub mod paper;
pub mod readme;
mod render;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::checker::validate::CalibrationRow;
use crate::error::{Error, Result};
use crate::eval::EvalRecord;

pub use crate::bench::{DecisionReport, UpdaterReport};

/// The command line of `safeturn report`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Args {
    /// Mirror evaluation files (`safeturn eval --world mirror --out FILE`), comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub mirror: Vec<PathBuf>,
    /// SUMO evaluation files (`safeturn eval --world sumo --out FILE`), comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub sumo: Vec<PathBuf>,
    /// Decision-time benchmark (JSON, docs/report.md "Bench JSON"): Fig. 6, left.
    #[arg(long)]
    pub bench_decision: Option<PathBuf>,
    /// Belief-update benchmark (JSON, docs/report.md "Bench JSON"): Fig. 6, right.
    #[arg(long)]
    pub bench_updater: Option<PathBuf>,
    /// P_S calibration: a JSON array of calibration rows (redrawn), or the SVG/PNG pair that
    /// `safeturn check --validate N --validate-plot STEM` wrote (STEM, STEM.svg or STEM.png;
    /// both files are copied).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "docs/report")]
    pub out: PathBuf,
    /// Also rewrite the generated regions of this markdown file (the README's result tables,
    /// between `<!-- report:begin KIND FILES -->` and `<!-- report:end -->`).
    #[arg(long, value_name = "FILE")]
    pub readme: Option<PathBuf>,
}

impl Args {
    /// The command line that writes this report, as the page quotes it.
    pub fn command_line(&self) -> String {
        let list = |v: &[PathBuf]| {
            v.iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(",")
        };
        let mut s = String::from("safeturn report");
        if !self.mirror.is_empty() {
            s += &format!(" --mirror {}", list(&self.mirror));
        }
        if !self.sumo.is_empty() {
            s += &format!(" --sumo {}", list(&self.sumo));
        }
        for (flag, p) in [
            ("--bench-decision", &self.bench_decision),
            ("--bench-updater", &self.bench_updater),
            ("--calibration", &self.calibration),
        ] {
            if let Some(p) = p {
                s += &format!(" {flag} {}", p.display());
            }
        }
        s += &format!(" --out {}", self.out.display());
        if let Some(r) = &self.readme {
            s += &format!(" --readme {}", r.display());
        }
        s
    }
}

/// One evaluation file and its records, in the file's order.
#[derive(Debug, Clone)]
pub struct EvalFile {
    pub path: PathBuf,
    /// The world the file was given for ("mirror" or "sumo"); every record is from it.
    pub world: String,
    pub records: Vec<EvalRecord>,
}

/// The P_S calibration as given.
#[derive(Debug, Clone)]
pub enum Calibration {
    /// Calibration rows, redrawn with `checker::validate::reliability_plot`.
    Rows {
        path: PathBuf,
        rows: Vec<CalibrationRow>,
    },
    /// The SVG and PNG of `check --validate-plot`, copied.
    Images { svg: PathBuf, png: PathBuf },
}

/// Everything the report is made from, checked.
#[derive(Debug, Clone)]
pub struct Inputs {
    pub evals: Vec<EvalFile>,
    pub decision: Option<(PathBuf, DecisionReport)>,
    pub updater: Option<(PathBuf, UpdaterReport)>,
    pub calibration: Option<Calibration>,
}

/// Reads one evaluation file given for `world`: an error names the file and what is wrong
/// (missing, not JSON, not evaluation records, no records, records of another world).
pub fn load_eval(path: &Path, world: &str) -> Result<EvalFile> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let records: Vec<EvalRecord> = serde_json::from_str(&text).map_err(|e| {
        Error::Other(format!(
            "{} is not an evaluation file (a JSON array of records written by safeturn eval --out): {e}",
            path.display()
        ))
    })?;
    if records.is_empty() {
        return Err(Error::Other(format!(
            "{}: no records (an empty JSON array); an evaluation file has one record per (scenario, policy, updater)",
            path.display()
        )));
    }
    for (i, r) in records.iter().enumerate() {
        let what = format!(
            "{}: record {i} ({}, {}, {})",
            path.display(),
            r.scenario,
            r.policy,
            r.updater
        );
        if r.world != world {
            return Err(Error::Other(format!(
                "{what} is from world \"{}\", but the file was given to --{world}",
                r.world
            )));
        }
        if r.episodes == 0 {
            return Err(Error::Other(format!("{what} has 0 episodes")));
        }
    }
    Ok(EvalFile {
        path: path.to_path_buf(),
        world: world.to_string(),
        records,
    })
}

fn load_calibration(path: &Path) -> Result<Calibration> {
    if path.extension().is_some_and(|e| e == "json") {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let rows: Vec<CalibrationRow> = serde_json::from_str(&text).map_err(|e| {
            Error::Other(format!(
                "{} is not a calibration file (a JSON array of calibration rows: lo, hi, states, predicted_mean, empirical, empirical_se, collision_rate, timeout_rate): {e}",
                path.display()
            ))
        })?;
        if rows.iter().all(|r| r.states == 0) {
            return Err(Error::Other(format!(
                "{}: no calibration bin has a state",
                path.display()
            )));
        }
        return Ok(Calibration::Rows {
            path: path.to_path_buf(),
            rows,
        });
    }
    let stem = match path.extension() {
        Some(e) if e == "svg" || e == "png" => path.with_extension(""),
        _ => path.to_path_buf(),
    };
    let (svg, png) = (stem.with_extension("svg"), stem.with_extension("png"));
    for f in [&svg, &png] {
        let len = std::fs::metadata(f).map_err(|e| {
            Error::Other(format!(
                "--calibration {}: cannot read {} ({e}); give the stem of the SVG/PNG pair of `safeturn check --validate N --validate-plot STEM`, or a JSON of calibration rows",
                path.display(),
                f.display()
            ))
        })?;
        if len.len() == 0 {
            return Err(Error::Other(format!("{} is empty", f.display())));
        }
    }
    Ok(Calibration::Images { svg, png })
}

impl Inputs {
    /// Reads and checks every input of `args`.
    pub fn load(args: &Args) -> Result<Self> {
        if args.mirror.is_empty() && args.sumo.is_empty() {
            return Err(Error::InvalidArgument(
                "report: give at least one evaluation file with --mirror or --sumo".into(),
            ));
        }
        let mut evals = Vec::new();
        for (world, files) in [("mirror", &args.mirror), ("sumo", &args.sumo)] {
            for f in files {
                evals.push(load_eval(f, world)?);
            }
        }
        // One record per (world, scenario, policy, updater): the figure has one bar for it.
        let mut seen: BTreeMap<(&str, &str, &str, &str), &Path> = BTreeMap::new();
        for f in &evals {
            for r in &f.records {
                let key = (
                    f.world.as_str(),
                    r.scenario.as_str(),
                    r.policy.as_str(),
                    r.updater.as_str(),
                );
                if let Some(first) = seen.insert(key, &f.path) {
                    return Err(Error::Other(format!(
                        "{} and {} both have a record of ({}, scenario {}, {}, {}); give one of them (the figure has one bar per world, scenario, policy and updater)",
                        first.display(),
                        f.path.display(),
                        key.0,
                        key.1,
                        key.2,
                        key.3
                    )));
                }
            }
        }
        let decision = match &args.bench_decision {
            Some(p) => Some((p.clone(), DecisionReport::load(p)?)),
            None => None,
        };
        let updater = match &args.bench_updater {
            Some(p) => Some((p.clone(), UpdaterReport::load(p)?)),
            None => None,
        };
        let calibration = args
            .calibration
            .as_deref()
            .map(load_calibration)
            .transpose()?;
        Ok(Inputs {
            evals,
            decision,
            updater,
            calibration,
        })
    }

    /// Every evaluation record with its world, mirror files first, in the given order.
    pub fn records(&self) -> impl Iterator<Item = &EvalRecord> {
        self.evals.iter().flat_map(|f| f.records.iter())
    }
}

/// The files the report wrote.
#[derive(Debug, Clone)]
pub struct Written {
    pub html: PathBuf,
    pub markdown: PathBuf,
    /// Every figure file (SVG and PNG).
    pub figures: Vec<PathBuf>,
}

/// Writes the report of `inputs` into `out`.
pub fn write(inputs: &Inputs, out: &Path, command_line: &str) -> Result<Written> {
    std::fs::create_dir_all(out).map_err(|e| Error::Write {
        path: out.to_path_buf(),
        source: e,
    })?;
    let mut figs = render::Figures::default();
    let records: Vec<&EvalRecord> = inputs.records().collect();
    figs.fig7 = figures::fig7(&records, &out.join("fig7"))?;
    if inputs.decision.is_some() || inputs.updater.is_some() {
        figs.fig6 = figures::fig6(
            inputs.decision.as_ref().map(|d| &d.1),
            inputs.updater.as_ref().map(|u| &u.1),
            &out.join("fig6"),
        )?;
    }
    if let Some(c) = &inputs.calibration {
        let stem = out.join("ps_calibration");
        figs.calibration = match c {
            Calibration::Rows { rows, .. } => {
                crate::checker::validate::reliability_plot(rows, &stem)?
            }
            Calibration::Images { svg, png } => {
                let mut v = Vec::new();
                for (from, ext) in [(svg, "svg"), (png, "png")] {
                    let to = stem.with_extension(ext);
                    if std::fs::canonicalize(from).ok() != std::fs::canonicalize(&to).ok() {
                        std::fs::copy(from, &to).map_err(|e| Error::Write {
                            path: to.clone(),
                            source: e,
                        })?;
                    }
                    v.push(to);
                }
                v
            }
        };
    }
    let write_text = |name: &str, text: String| -> Result<PathBuf> {
        let p = out.join(name);
        std::fs::write(&p, text).map_err(|e| Error::Write {
            path: p.clone(),
            source: e,
        })?;
        Ok(p)
    };
    let html = write_text("index.html", render::html(inputs, &figs, command_line))?;
    let markdown = write_text("tables.md", render::markdown(inputs, &figs, command_line))?;
    Ok(Written {
        html,
        markdown,
        figures: figs.all(),
    })
}

/// `safeturn report`: reads the inputs, writes the report, prints what it wrote.
pub fn run(args: &Args) -> Result<()> {
    let inputs = Inputs::load(args)?;
    let w = write(&inputs, &args.out, &args.command_line())?;
    for f in std::iter::once(&w.html)
        .chain(std::iter::once(&w.markdown))
        .chain(&w.figures)
    {
        println!("wrote {}", f.display());
    }
    if let Some(r) = &args.readme {
        if readme::write(r)? {
            println!("wrote {} (its report regions)", r.display());
        } else {
            println!("{}: its report regions are up to date", r.display());
        }
    }
    Ok(())
}
