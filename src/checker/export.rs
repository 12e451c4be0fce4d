//! The independent check of the factorized model (`safeturn check --export DIR [--storm]`):
//! export its part reachable from the ego's start in Storm's explicit format, solve that
//! explicit MDP with our own certified solver, and optionally with Storm (stormpy, through
//! `scripts/storm_check.py`), and compare the values.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::explicit::{ExplicitMdp, SINK, export_reachable};
use super::{CheckerParams, Model, sound};
use crate::error::{Error, Result};
use crate::map::Map;
use crate::params::Params;

/// The precision Storm is asked for (sound value iteration, ±).
pub const STORM_PRECISION: f64 = 1e-6;

/// A written export and our factorized solution on its states.
pub struct Export {
    pub mdp: ExplicitMdp,
    /// Our certified lower and upper bounds on each exported state.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub report: ExportReport,
}

/// Figures of an [`export`].
#[derive(Debug, Clone)]
pub struct ExportReport {
    pub states: usize,
    pub transitions: usize,
    pub grid_states: usize,
    /// Wall time of our factorized certified solve of the whole grid (s).
    pub factorized_s: f64,
    pub sweeps: usize,
    pub verify_sweeps: usize,
    pub gap: Option<f64>,
}

/// Builds the model, solves it, and writes the part reachable from the ego's start (every car
/// with no pedestrian, every pedestrian with no car) to `dir` in Storm's explicit format.
pub fn export(map: &Map, params: &Params, checker: &CheckerParams, dir: &Path) -> Result<Export> {
    let hidden = indicatif::ProgressBar::hidden();
    let model = Model::build(map, params, checker, &hidden);
    let t0 = Instant::now();
    let sol = super::solve(&model, &hidden);
    let factorized_s = t0.elapsed().as_secs_f64();
    let g = &model.grid;
    let mut initial = Vec::new();
    for c in 0..g.n_car {
        initial.push(g.state(g.ego_index(0, 0), c, g.ped_absent()));
    }
    for p in 0..g.n_ped - 1 {
        initial.push(g.state(g.ego_index(0, 0), g.car_absent(), p));
    }
    let (mdp, init) = export_reachable(&model, &initial);
    mdp.write_storm(dir, &init)?;
    let pick = |v: &[f64]| -> Vec<f64> {
        mdp.origin
            .iter()
            .map(|&st| if st == SINK { 0.0 } else { v[st] })
            .collect()
    };
    let (lower, upper) = (pick(&sol.lower), pick(&sol.upper));
    let s = &sol.stats;
    let report = ExportReport {
        states: mdp.n_states(),
        transitions: mdp.n_transitions(),
        grid_states: g.n_states(),
        factorized_s,
        sweeps: s.sweeps,
        verify_sweeps: s.verify_sweeps,
        gap: s.gap,
    };
    Ok(Export {
        mdp,
        lower,
        upper,
        report,
    })
}

/// Our explicit certified solve of an export against the factorized bounds.
#[derive(Debug, Clone)]
pub struct ExplicitReport {
    pub explicit_s: f64,
    pub sweeps: usize,
    pub verify_sweeps: usize,
    pub gap: Option<f64>,
    /// Max |factorized − explicit| of the lower and of the upper bounds.
    pub lower_diff: f64,
    pub upper_diff: f64,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

/// Max |a − b| over the states.
fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// How far the values `x` lie outside the intervals [l, u] (0 where inside), at most.
fn max_outside(l: &[f64], u: &[f64], x: &[f64]) -> f64 {
    l.iter()
        .zip(u)
        .zip(x)
        .map(|((l, u), x)| (l - x).max(x - u).max(0.0))
        .fold(0.0, f64::max)
}

impl Export {
    /// Solves the exported MDP with the explicit certified solver and compares.
    pub fn compare_explicit(&self, checker: &CheckerParams) -> ExplicitReport {
        let t0 = Instant::now();
        let ex = self
            .mdp
            .reach_avoid_certified(checker.residual, sound::GAP_TARGET);
        let explicit_s = t0.elapsed().as_secs_f64();
        ExplicitReport {
            explicit_s,
            sweeps: ex.stats.sweeps,
            verify_sweeps: ex.stats.verify_sweeps,
            gap: ex.stats.gap,
            lower_diff: max_diff(&self.lower, &ex.lower),
            upper_diff: max_diff(&self.upper, &ex.upper),
            lower: ex.lower,
            upper: ex.upper,
        }
    }

    /// Checks the export in `dir` with Storm (`scripts/storm_check.py` in the venv of
    /// `SAFETURN_VENV`, default `.venv`) and compares its values with ours.
    pub fn compare_storm(&self, dir: &Path, explicit: &ExplicitReport) -> Result<StormReport> {
        let precision = STORM_PRECISION;
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let python = std::env::var_os("SAFETURN_VENV")
            .map_or_else(|| root.join(".venv"), PathBuf::from)
            .join("bin/python");
        let t0 = Instant::now();
        let out = std::process::Command::new(&python)
            .arg(root.join("scripts/storm_check.py"))
            .arg(dir)
            .arg(format!("{precision:e}"))
            .output()
            .map_err(|e| {
                Error::Other(format!(
                    "cannot run {}: {e}; run scripts/setup-storm.sh",
                    python.display()
                ))
            })?;
        let storm_wall = t0.elapsed().as_secs_f64();
        if !out.status.success() {
            return Err(Error::Other(format!(
                "stormpy failed (install it with scripts/setup-storm.sh): {}",
                String::from_utf8_lossy(&out.stderr)
            )));
        }
        let text =
            std::fs::read_to_string(dir.join("storm_values.txt")).map_err(|e| Error::io(dir, e))?;
        let storm_v: Vec<f64> = text.lines().filter_map(|l| l.trim().parse().ok()).collect();
        if storm_v.len() != self.mdp.n_states() {
            return Err(Error::Other(format!(
                "Storm returned {} values for {} states",
                storm_v.len(),
                self.mdp.n_states()
            )));
        }
        Ok(StormReport {
            stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
            precision,
            wall_s: storm_wall,
            outside: max_outside(&self.lower, &self.upper, &storm_v),
            lower_diff: max_diff(&self.lower, &storm_v),
            upper_diff: max_diff(&self.upper, &storm_v),
            explicit_outside: max_outside(&explicit.lower, &explicit.upper, &storm_v),
        })
    }
}

/// Storm's values against ours ([`Export::compare_storm`]).
#[derive(Debug, Clone)]
pub struct StormReport {
    /// What `storm_check.py` printed.
    pub stdout: String,
    pub precision: f64,
    /// Wall time of the Storm process, parsing included (s).
    pub wall_s: f64,
    /// How far Storm's values lie outside our factorized [L, U], at most.
    pub outside: f64,
    /// Max |L − Storm| and |U − Storm|.
    pub lower_diff: f64,
    pub upper_diff: f64,
    /// How far Storm's values lie outside the explicit solver's [L, U], at most.
    pub explicit_outside: f64,
}

impl StormReport {
    /// Do our bounds bracket Storm's values within its precision?
    pub fn bracketed(&self) -> bool {
        self.outside <= self.precision
    }
}
