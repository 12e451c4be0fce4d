//! Monte Carlo validation of P_S: from sampled canonical states, the mirror simulator follows
//! a δ-optimal strategy of the table and the empirical success rate is set against the
//! predicted value less δ.
//!
//! The greedy "safest action" (argmax P_S) is not an optimal strategy of a reachability MDP with
//! end components: standing is a self-loop, so P_S(stand) = V wherever waiting is optimal, and
//! the greedy ego stands for ever on near ties (docs/checker.md, "The standstill trap"). The
//! validation's controller is the budget shield started at λ = P_S(s_0) − δ that takes the
//! fastest action it allows ([`progress_action`]): it spends at most δ of the model's success
//! probability on progress, so in the model it succeeds with probability ≥ P_S(s_0) − δ, and
//! a bin is calibrated when its observed success is ≥ its mean P_S − δ − 2 se.

use std::sync::Arc;

use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::grid::GridState;
use super::model::{CheckerParams, scene_of};
use super::shield::{Shield, ShieldKind};
use super::{PsTable, safest_action};
use crate::error::Result;
use crate::map::Map;
use crate::params::Params;
use crate::scenario::{InitialCars, InitialPedestrians, ObstacleSpec, Scenario, SensorSpec};
use crate::scene::Outcome;
use crate::seed::{Stream, rng, splitmix64};
use crate::world::{MirrorWorld, World};

/// The canonical scenario in the mirror: at most one car and one pedestrian, appearing at the
/// model's rates converted to 0.1 s steps, perfect sensing, no building.
pub fn canonical_scenario(params: &Params, checker: &CheckerParams) -> Scenario {
    let per_step = |p: f64| 1.0 - (1.0 - p).powf(params.dt / checker.dt);
    Scenario {
        name: "canonical",
        description: "ego, at most one car and one pedestrian, model-checker birth rates",
        max_cars: 1,
        max_pedestrians: 1,
        car_birth: per_step(checker.car_birth),
        pedestrian_birth: per_step(checker.ped_birth),
        birth_speeds: checker.birth_speeds,
        initial_cars: InitialCars::None,
        initial_pedestrians: InitialPedestrians::None,
        obstacles: ObstacleSpec::None,
        obstacle_widths: vec![],
        sensor: SensorSpec::PERFECT,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    pub state: usize,
    pub predicted: f64,
    pub successes: u32,
    /// Episodes that ended in a collision (the others failed by not reaching the goal in time).
    pub collisions: u32,
    pub episodes: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibrationRow {
    pub lo: f64,
    pub hi: f64,
    pub states: usize,
    pub predicted_mean: f64,
    pub empirical: f64,
    /// Standard error of the empirical rate, with the sampled state as the unit: the episodes
    /// of one state share its start and are not independent draws (cluster-robust; over the
    /// states the rate is a ratio estimator). Not smaller than the pooled binomial one.
    pub empirical_se: f64,
    /// Fraction of the episodes that ended in a collision.
    pub collision_rate: f64,
    /// Fraction that reached neither goal nor collision within the horizon (failures too).
    pub timeout_rate: f64,
    /// δ: the success probability the controller may spend on progress ([`progress_action`]).
    #[serde(default)]
    pub allowance: f64,
}

impl CalibrationRow {
    /// Whether the observed success is at least the predicted P_S minus δ and two standard
    /// errors.
    pub fn calibrated(&self) -> bool {
        self.states == 0
            || self.empirical >= self.predicted_mean - self.allowance - 2.0 * self.empirical_se
    }

    /// [`CalibrationRow::calibrated`] with δ = 0: the observed success against P_S itself.
    pub fn calibrated_without_allowance(&self) -> bool {
        CalibrationRow {
            allowance: 0.0,
            ..*self
        }
        .calibrated()
    }

    pub fn verdict(&self) -> &'static str {
        if self.calibrated() { "yes" } else { "NO" }
    }

    pub fn verdict_without_allowance(&self) -> &'static str {
        if self.calibrated_without_allowance() {
            "yes"
        } else {
            "no"
        }
    }
}

/// Runs `episodes` mirror episodes from each of `n_states` random non-terminal grid states,
/// each following [`progress_action`] with `allowance` δ.
#[allow(clippy::too_many_arguments)]
pub fn validate(
    map: &Arc<Map>,
    params: &Params,
    table: &PsTable,
    n_states: usize,
    episodes: u32,
    max_steps: u32,
    allowance: f64,
    seed: u64,
) -> Result<Vec<Sample>> {
    let g = &table.grid;
    let checker = table.meta.checker;
    let scenario = canonical_scenario(params, &checker);
    let world_params = Params {
        max_steps,
        ..*params
    };
    let mut pick = rng(seed, Stream::Policy);
    let mut states = Vec::with_capacity(n_states);
    while states.len() < n_states {
        let st = pick.random_range(0..g.n_states());
        let d: GridState = g.decode(st);
        let scene = scene_of(map, g, &d);
        let terminal = scene.ego_collides(map) || scene.ego.s >= map.ego().window_exit_s;
        if !terminal {
            states.push((st, scene));
        }
    }
    states
        .into_par_iter()
        .map(|(st, scene)| {
            let ps = table.ps_pair(map, &scene, scene.cars.first(), scene.pedestrians.first());
            let predicted = ps.iter().fold(0.0f64, |m, &x| m.max(x));
            let mut world = MirrorWorld::new(map.clone(), world_params, scenario.clone());
            let (mut successes, mut collisions) = (0, 0);
            // The model's semantics: each action held for one model step.
            let hold = checker.steps_per_model_step(params.dt);
            for k in 0..episodes {
                world.reset_to(
                    splitmix64(seed ^ (st as u64) << 8 ^ u64::from(k)),
                    scene.clone(),
                )?;
                let mut held = 0;
                let mut a = 0;
                let mut shield = Shield::new(ShieldKind::Budget, predicted - allowance);
                while !world.outcome().is_terminal() {
                    if held == 0 {
                        let s = world.scene();
                        let ps = table.ps_pair(map, s, s.cars.first(), s.pedestrians.first());
                        a = progress_action(&mut shield, &ps);
                        held = hold;
                    }
                    held -= 1;
                    world.step(params.ego_actions[a])?;
                }
                successes += u32::from(world.outcome() == Outcome::Goal);
                collisions += u32::from(world.outcome() == Outcome::Collision);
            }
            Ok(Sample {
                state: st,
                predicted,
                successes,
                collisions,
                episodes,
            })
        })
        .collect()
}

/// The validation's controller: the fastest action that `shield` (a budget shield started at
/// λ = P_S(s_0) − δ) allows, charged to it. Within the remaining allowance it prefers progress
/// to the last 1e-4 of P_S, so a standing ego does not stand for ever on a tie that only the
/// model's interpolation breaks; the budget bounds what that costs (δ in all, in the model).
pub fn progress_action(shield: &mut Shield, ps: &[f64; 4]) -> usize {
    let allowed = shield.allowed(ps);
    let a = (0..4)
        .rev()
        .find(|&a| allowed[a])
        .unwrap_or_else(|| safest_action(ps));
    shield.commit(ps, a);
    a
}

/// Horizon of the Monte Carlo validation's episodes (steps of 0.1 s: 300 s).
pub const HORIZON_STEPS: u32 = 3000;
/// δ of the validation's controller ([`progress_action`]), the default of
/// `safeturn check --validate-allowance`.
pub const ALLOWANCE: f64 = 1e-3;
/// Seed of the validation's states and episodes, the default of `safeturn check --validate-seed`.
pub const SEED: u64 = 7;
/// Bin edges of predicted P_S of the validation's calibration table.
pub const BINS: [f64; 6] = [0.0, 0.5, 0.9, 0.99, 0.999, 1.0];

/// The Monte Carlo validation of a table (`safeturn check --validate N`).
#[derive(Debug, Clone)]
pub struct Validation {
    pub states: usize,
    pub episodes: u32,
    pub allowance: f64,
    /// Wall time of the sampling and the episodes (s).
    pub seconds: f64,
    /// Calibration per bin of [`BINS`].
    pub rows: Vec<CalibrationRow>,
}

/// Follows [`progress_action`] with `allowance` δ in the mirror for `episodes` episodes from
/// each of `n_states` sampled canonical states (horizon [`HORIZON_STEPS`]) and pools the
/// outcomes into the bins of [`BINS`].
pub fn run(
    map: &Arc<Map>,
    params: &Params,
    table: &PsTable,
    n_states: usize,
    episodes: u32,
    allowance: f64,
    seed: u64,
) -> Result<Validation> {
    if !(0.0..1.0).contains(&allowance) {
        return Err(crate::error::Error::InvalidArgument(format!(
            "--validate-allowance must be in [0, 1), got {allowance}"
        )));
    }
    let t0 = std::time::Instant::now();
    let samples = validate(
        map,
        params,
        table,
        n_states,
        episodes,
        HORIZON_STEPS,
        allowance,
        seed,
    )?;
    let rows = calibration(&samples, &BINS, allowance);
    Ok(Validation {
        states: n_states,
        episodes,
        allowance,
        seconds: t0.elapsed().as_secs_f64(),
        rows,
    })
}

/// Pools samples into bins of predicted P_S; `allowance` is the δ their controller spent
/// ([`CalibrationRow::calibrated`]).
pub fn calibration(samples: &[Sample], edges: &[f64], allowance: f64) -> Vec<CalibrationRow> {
    edges
        .windows(2)
        .map(|w| {
            let inside: Vec<&Sample> = samples
                .iter()
                .filter(|s| {
                    s.predicted >= w[0]
                        && (s.predicted < w[1] || (w[1] >= 1.0 && s.predicted <= 1.0))
                })
                .collect();
            let n = inside.len().max(1) as f64;
            let eps: u32 = inside.iter().map(|s| s.episodes).sum();
            let succ: u32 = inside.iter().map(|s| s.successes).sum();
            let coll: u32 = inside.iter().map(|s| s.collisions).sum();
            let p = if eps > 0 {
                f64::from(succ) / f64::from(eps)
            } else {
                0.0
            };
            CalibrationRow {
                lo: w[0],
                hi: w[1],
                states: inside.len(),
                predicted_mean: if inside.is_empty() {
                    0.0
                } else {
                    inside.iter().map(|s| s.predicted).sum::<f64>() / n
                },
                empirical: p,
                empirical_se: clustered_se(&inside, p),
                collision_rate: if eps > 0 {
                    f64::from(coll) / f64::from(eps)
                } else {
                    0.0
                },
                timeout_rate: if eps > 0 {
                    f64::from(eps - succ - coll) / f64::from(eps)
                } else {
                    0.0
                },
                allowance,
            }
        })
        .collect()
}

/// Standard error of the pooled success rate `p` of `samples`: the larger of the binomial one
/// (every episode independent) and the cluster-robust one by state,
/// sqrt(n/(n−1) · Σ_i (successes_i − p · episodes_i)²) / Σ_i episodes_i.
pub fn clustered_se(samples: &[&Sample], p: f64) -> f64 {
    let eps: f64 = samples.iter().map(|s| f64::from(s.episodes)).sum();
    if eps == 0.0 {
        return 0.0;
    }
    let binomial = (p * (1.0 - p) / eps).sqrt();
    let n = samples.len() as f64;
    if n < 2.0 {
        return binomial;
    }
    let ss: f64 = samples
        .iter()
        .map(|s| (f64::from(s.successes) - p * f64::from(s.episodes)).powi(2))
        .sum();
    binomial.max((n / (n - 1.0) * ss).sqrt() / eps)
}

/// The calibration rows as `safeturn check --validate` prints them: a header and one line per
/// bin.
pub fn format_rows(rows: &[CalibrationRow]) -> String {
    let allowance = rows.first().map_or(0.0, |r| r.allowance);
    let mut s = format!(
        "{:>15} {:>7} {:>12} {:>18} {:>12} {:>10} {:>11} {:>10}\n",
        "predicted P_S",
        "states",
        "mean P_S",
        "success ± se",
        "collisions",
        "timeouts",
        "calibrated",
        "strict"
    );
    for r in rows {
        s += &format!(
            "  [{:.3}, {:.3}] {:>7} {:>12.4} {:>10.4} ± {:.4} {:>12.4} {:>10.4} {:>11} {:>10}\n",
            r.lo,
            r.hi,
            r.states,
            r.predicted_mean,
            r.empirical,
            r.empirical_se,
            r.collision_rate,
            r.timeout_rate,
            r.verdict(),
            r.verdict_without_allowance()
        );
    }
    s += &format!(
        "calibrated: success >= mean P_S - δ - 2 se, δ = {allowance} (what the controller may spend on progress); strict: >= mean P_S - 2 se\n"
    );
    s
}

/// The reliability plot: observed success (± 2 se) against predicted P_S per bin, with the
/// collision and timeout shares, as SVG and PNG beside `stem`.
pub fn reliability_plot(
    rows: &[CalibrationRow],
    stem: &std::path::Path,
) -> Result<Vec<std::path::PathBuf>> {
    use crate::fidelity::plot::{both, perr, register};
    use plotters::coord::Shift;
    use plotters::prelude::*;
    fn draw<DB: DrawingBackend>(
        root: &DrawingArea<DB, Shift>,
        rows: &[CalibrationRow],
    ) -> Result<()> {
        root.fill(&WHITE).map_err(perr)?;
        let lo = rows
            .iter()
            .filter(|r| r.states > 0)
            .map(|r| r.predicted_mean.min(r.empirical - 2.0 * r.empirical_se))
            .fold(1.0f64, f64::min)
            .clamp(0.0, 0.95);
        let lo = (lo * 20.0).floor() / 20.0;
        let allowance = rows.first().map_or(0.0, |r| r.allowance);
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!("P_S calibration in the mirror (progress controller, δ = {allowance})"),
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(lo..1.0f64, 0.0..1.0f64)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("predicted P_S (bin mean)")
            .y_desc("observed share of episodes")
            .draw()
            .map_err(perr)?;
        chart
            .draw_series(LineSeries::new([(lo, lo), (1.0, 1.0)], BLACK.mix(0.4)))
            .map_err(perr)?
            .label("perfect calibration")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.mix(0.4)));
        let used: Vec<&CalibrationRow> = rows.iter().filter(|r| r.states > 0).collect();
        let blue = RGBColor(31, 119, 180);
        chart
            .draw_series(used.iter().map(|r| {
                ErrorBar::new_vertical(
                    r.predicted_mean,
                    (r.empirical - 2.0 * r.empirical_se).max(0.0),
                    r.empirical,
                    (r.empirical + 2.0 * r.empirical_se).min(1.0),
                    blue.filled(),
                    8,
                )
            }))
            .map_err(perr)?
            .label("goal reached (± 2 se)")
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, blue.filled()));
        let red = RGBColor(214, 39, 40);
        chart
            .draw_series(
                used.iter().map(|r| {
                    Cross::new((r.predicted_mean, r.collision_rate), 6, red.stroke_width(2))
                }),
            )
            .map_err(perr)?
            .label("collision")
            .legend(move |(x, y)| Cross::new((x + 10, y), 5, red.stroke_width(2)));
        let orange = RGBColor(255, 127, 14);
        chart
            .draw_series(used.iter().map(|r| {
                TriangleMarker::new((r.predicted_mean, r.timeout_rate), 6, orange.filled())
            }))
            .map_err(perr)?
            .label("timeout (no goal in 300 s)")
            .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 5, orange.filled()));
        // The legend goes in the first corner or side where it hides no marker, error bar or
        // the diagonal (its box measured with the legend's font, plotters' default).
        let plot = chart.plotting_area();
        let base = plot.get_base_pixel();
        let (w, h) = plot.dim_in_pixel();
        let (w, h) = (w as i32, h as i32);
        let font = TextStyle::from(("sans-serif", 12).into_font());
        let labels = [
            "perfect calibration",
            "goal reached (± 2 se)",
            "collision",
            "timeout (no goal in 300 s)",
        ];
        let mut text_w = 0;
        for l in labels {
            text_w = text_w.max(root.estimate_text_size(l, &font).map_err(perr)?.0 as i32);
        }
        // plotters' box: 30 px of legend area and 10 px margins around the lines of text.
        let (bw, bh) = (text_w + 50, labels.len() as i32 * 16 + 20);
        let px = |x: f64, y: f64| {
            let (a, b) = chart.backend_coord(&(x, y));
            (a - base.0, b - base.1)
        };
        let mut marks: Vec<(i32, i32)> = Vec::new();
        for r in &used {
            for y in [r.collision_rate, r.timeout_rate] {
                marks.push(px(r.predicted_mean, y));
            }
            let (a, b) = (
                (r.empirical - 2.0 * r.empirical_se).max(0.0),
                (r.empirical + 2.0 * r.empirical_se).min(1.0),
            );
            for k in 0..=8 {
                marks.push(px(r.predicted_mean, a + (b - a) * f64::from(k) / 8.0));
            }
        }
        for k in 0..=100 {
            let x = lo + (1.0 - lo) * f64::from(k) / 100.0;
            marks.push(px(x, x));
        }
        let m = 5;
        let (right, bottom) = (w - bw - m, h - bh - m);
        let spots = [
            (m, m),
            (right, bottom),
            (right, (h - bh) / 2),
            (m, (h - bh) / 2),
            ((w - bw) / 2, m),
            ((w - bw) / 2, bottom),
            (m, bottom),
            (right, m),
        ];
        let pad = 6;
        let free = |&(x0, y0): &(i32, i32)| {
            !marks.iter().any(|&(x, y)| {
                x >= x0 - pad && x <= x0 + bw + pad && y >= y0 - pad && y <= y0 + bh + pad
            })
        };
        let (x0, y0) = spots.iter().copied().find(free).unwrap_or(spots[0]);
        let position = SeriesLabelPosition::Coordinate(x0, y0);
        chart
            .configure_series_labels()
            .position(position)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .draw()
            .map_err(perr)?;
        Ok(())
    }
    register();
    Ok(both!(stem.to_path_buf(), (720, 520), draw, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Standing scores 1.0 and accelerating 0.9999 at every decision (the standstill trap): the
    /// greedy controller stands for ever; the validation's goes while its allowance lasts, and
    /// never spends more than it.
    #[test]
    fn the_progress_controller_leaves_a_standstill_within_its_allowance() {
        let ps = [1.0, 1.0, 1.0, 0.9999];
        assert_eq!(safest_action(&ps), 2);
        let mut shield = Shield::new(ShieldKind::Budget, 1.0 - 1e-3);
        let picks: Vec<usize> = (0..20).map(|_| progress_action(&mut shield, &ps)).collect();
        let fast = picks.iter().filter(|&&a| a == 3).count();
        assert!((9..=10).contains(&fast), "{picks:?}");
        assert!(picks[..fast].iter().all(|&a| a == 3));
        assert!(picks[fast..].iter().all(|&a| a == 2), "{picks:?}");
        // Without allowance it is the safest action, the fastest among exact ties.
        let mut strict = Shield::new(ShieldKind::Budget, 1.0);
        assert_eq!(progress_action(&mut strict, &ps), 2);
        assert_eq!(progress_action(&mut strict, &[0.5, 0.9, 0.9, 0.2]), 2);
    }
}
