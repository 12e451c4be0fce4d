//! Tracking accuracy of a belief updater on held-out trajectories (issue 7, "must show"):
//! position RMSE of visible and of occluded road users, how often an occluded one is covered
//! at all, and the accuracy of the presence probability (Brier score and ROC AUC).
//!
//! At every step, for every true road user: its estimate is the most likely scene's entry with
//! its id, otherwise the nearest reported entry of the same kind that is not another true road
//! user (a hidden-entity track or a phantom's track) within [`MATCH_GATE`]; with no such entry
//! it is *missed* (not in the RMSE, counted in the coverage). Presence, per kind and step: the label is whether a road
//! user of that kind is in the window (the data have at most one of each), the score the largest
//! presence of the updater's tracks of that kind (the pass-through: 1 if anything of that kind
//! is detected).

use serde::Serialize;

use super::dataset::Episode;
use super::{BeliefUpdater, UpdaterSpec};
use crate::error::Result;
use crate::geometry::Vec2;
use crate::map::Map;
use crate::scenario::SensorSpec;
use crate::sensor::{ego_front, line_of_sight};

/// Largest distance at which a track of another id counts as the estimate of a road user (m).
pub const MATCH_GATE: f64 = 10.0;

#[derive(Debug, Clone, Default)]
struct Acc {
    sq: f64,
    n: u64,
    missed: u64,
}

impl Acc {
    fn add(&mut self, e: Option<f64>) {
        match e {
            Some(e) => {
                self.sq += e * e;
                self.n += 1;
            }
            None => self.missed += 1,
        }
    }
    fn rmse(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            (self.sq / self.n as f64).sqrt()
        }
    }
    fn coverage(&self) -> f64 {
        let t = self.n + self.missed;
        if t == 0 {
            f64::NAN
        } else {
            self.n as f64 / t as f64
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct TrackingRow {
    pub updater: String,
    pub episodes: usize,
    pub steps: u64,
    pub car_visible_rmse: f64,
    pub car_visible_coverage: f64,
    pub car_occluded_rmse: f64,
    pub car_occluded_coverage: f64,
    pub ped_visible_rmse: f64,
    pub ped_visible_coverage: f64,
    pub ped_occluded_rmse: f64,
    pub ped_occluded_coverage: f64,
    pub presence_brier: f64,
    pub presence_auc: f64,
    /// Fraction of (step, kind) with no road user of that kind but one reported.
    pub false_alarm_rate: f64,
    pub update_us: f64,
}

/// ROC AUC by ranks (ties count one half).
pub fn auc(scores: &mut [(f64, bool)]) -> f64 {
    scores.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut rank_sum, mut pos, mut neg) = (0.0, 0u64, 0u64);
    let mut i = 0;
    while i < scores.len() {
        let mut j = i;
        while j < scores.len() && scores[j].0 == scores[i].0 {
            j += 1;
        }
        let mid = (i + j + 1) as f64 / 2.0; // mean 1-based rank of the tie block
        for s in &scores[i..j] {
            if s.1 {
                rank_sum += mid;
                pos += 1;
            } else {
                neg += 1;
            }
        }
        i = j;
    }
    if pos == 0 || neg == 0 {
        return f64::NAN;
    }
    (rank_sum - (pos * (pos + 1)) as f64 / 2.0) / (pos as f64 * neg as f64)
}

/// Runs `spec` over `episodes` (observed with `sensor`) and scores it.
pub fn evaluate(
    map: &Map,
    episodes: &[Episode],
    spec: &UpdaterSpec,
    sensor: &SensorSpec,
    seed: u64,
) -> Result<TrackingRow> {
    let mut upd: Box<dyn BeliefUpdater> = spec.build(sensor)?;
    let (mut cv, mut co, mut pv, mut po) = (
        Acc::default(),
        Acc::default(),
        Acc::default(),
        Acc::default(),
    );
    let mut scores: Vec<(f64, bool)> = Vec::new();
    let (mut brier, mut alarms, mut negatives, mut steps) = (0.0, 0u64, 0u64, 0u64);
    let mut wall = 0.0;
    for (i, ep) in episodes.iter().enumerate() {
        upd.reset(crate::seed::episode_seed(seed, "tracking", i as u64));
        for (truth, obs) in ep.truths.iter().zip(&ep.observations) {
            let t0 = std::time::Instant::now();
            upd.update(map, obs);
            wall += t0.elapsed().as_secs_f64();
            steps += 1;
            let b = upd.belief();
            let ml = b.most_likely();
            let front = ego_front(map, &truth.ego);
            let true_ids: Vec<u32> = truth
                .cars
                .iter()
                .map(|c| c.id)
                .chain(truth.pedestrians.iter().map(|p| p.id))
                .collect();
            let estimate = |id: u32, pos: Vec2, cands: &mut dyn Iterator<Item = (u32, Vec2)>| {
                let mut best: Option<(f64, bool)> = None;
                for (cid, cpos) in cands {
                    let d = (cpos - pos).norm();
                    if cid == id {
                        return Some(d);
                    }
                    if !true_ids.contains(&cid) && best.is_none_or(|b| d < b.0) {
                        best = Some((d, false));
                    }
                }
                best.map(|b| b.0).filter(|&d| d <= MATCH_GATE)
            };
            for c in &truth.cars {
                let e = estimate(c.id, c.pos, &mut ml.cars.iter().map(|x| (x.id, x.pos)));
                if line_of_sight(front, c.pos, &truth.obstacles) {
                    cv.add(e);
                } else {
                    co.add(e);
                }
            }
            for p in &truth.pedestrians {
                let e = estimate(
                    p.id,
                    p.pos,
                    &mut ml.pedestrians.iter().map(|x| (x.id, x.pos)),
                );
                if line_of_sight(front, p.pos, &truth.obstacles) {
                    pv.add(e);
                } else {
                    po.add(e);
                }
            }
            let pc = b
                .car_tracks()
                .iter()
                .map(|t| t.presence)
                .fold(0.0, f64::max);
            let pp = b
                .pedestrian_tracks()
                .iter()
                .map(|t| t.presence)
                .fold(0.0, f64::max);
            for (p, y, reported) in [
                (pc, !truth.cars.is_empty(), !ml.cars.is_empty()),
                (
                    pp,
                    !truth.pedestrians.is_empty(),
                    !ml.pedestrians.is_empty(),
                ),
            ] {
                let yv = if y { 1.0 } else { 0.0 };
                brier += (p - yv) * (p - yv);
                scores.push((p, y));
                if !y {
                    negatives += 1;
                    if reported {
                        alarms += 1;
                    }
                }
            }
        }
    }
    let n_scores = scores.len().max(1) as f64;
    Ok(TrackingRow {
        updater: spec.name().to_string(),
        episodes: episodes.len(),
        steps,
        car_visible_rmse: cv.rmse(),
        car_visible_coverage: cv.coverage(),
        car_occluded_rmse: co.rmse(),
        car_occluded_coverage: co.coverage(),
        ped_visible_rmse: pv.rmse(),
        ped_visible_coverage: pv.coverage(),
        ped_occluded_rmse: po.rmse(),
        ped_occluded_coverage: po.coverage(),
        presence_brier: brier / n_scores,
        presence_auc: auc(&mut scores),
        false_alarm_rate: alarms as f64 / negatives.max(1) as f64,
        update_us: 1e6 * wall / steps.max(1) as f64,
    })
}

/// The Markdown table of tracking rows.
pub fn table(rows: &[TrackingRow]) -> String {
    let mut s = String::from(
        "| updater | car RMSE visible (m) [covered] | car RMSE occluded (m) [covered] | ped RMSE visible (m) [covered] | ped RMSE occluded (m) [covered] | presence Brier | presence AUC | false alarms | µs/step |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let f = |x: f64| {
        if x.is_nan() {
            "–".to_string()
        } else {
            format!("{x:.2}")
        }
    };
    for r in rows {
        s.push_str(&format!(
            "| {} | {} [{:.0}%] | {} [{:.0}%] | {} [{:.0}%] | {} [{:.0}%] | {:.3} | {:.3} | {:.1}% | {:.0} |\n",
            r.updater,
            f(r.car_visible_rmse),
            100.0 * r.car_visible_coverage,
            f(r.car_occluded_rmse),
            100.0 * r.car_occluded_coverage,
            f(r.ped_visible_rmse),
            100.0 * r.ped_visible_coverage,
            f(r.ped_occluded_rmse),
            100.0 * r.ped_occluded_coverage,
            r.presence_brier,
            r.presence_auc,
            100.0 * r.false_alarm_rate,
            r.update_us
        ));
    }
    s
}
