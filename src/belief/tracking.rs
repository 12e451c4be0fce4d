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
    let upd: Box<dyn BeliefUpdater> = spec.build(sensor)?;
    Ok(evaluate_updater(map, episodes, spec.name(), upd, seed))
}

/// Runs `upd` over `episodes` and scores it under the name `name`.
pub fn evaluate_updater(
    map: &Map,
    episodes: &[Episode],
    name: &str,
    mut upd: Box<dyn BeliefUpdater>,
    seed: u64,
) -> TrackingRow {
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
    TrackingRow {
        updater: name.to_string(),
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
    }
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

/// Network-level accuracy of one kind's networks of a model on held-out trajectories, without
/// the updater's bookkeeping: each network is run over the training encoding of every episode
/// (slot = the first detection of the kind, target = the first true entity of the kind), and
/// at every step where the entity exists the members' mean predicted position is compared with
/// the truth (visible / occluded from the ego's front). Presence: Brier score of the members'
/// mean presence against "an entity of this kind is in the window".
#[derive(Debug, Clone, Serialize)]
pub struct NetRow {
    pub model: String,
    pub variant: String,
    pub kind: String,
    pub members: usize,
    pub hidden: usize,
    pub dense: usize,
    pub params_per_net: usize,
    pub trajectories: usize,
    pub epochs: usize,
    pub train_seconds: f64,
    pub rmse_visible: f64,
    pub rmse_occluded: f64,
    /// Mean over members of each member's own RMSE (visible, occluded).
    pub member_rmse_visible: f64,
    pub member_rmse_occluded: f64,
    pub brier: f64,
    pub steps: u64,
}

/// [`NetRow`]s of every kind a model has (the joint model: car and pedestrian slots).
pub fn evaluate_nets(
    map: &Map,
    episodes: &[Episode],
    model: &super::ensemble::EnsembleModel,
    name: &str,
) -> Vec<NetRow> {
    use super::dataset::{Kind, sequence_slots};
    use super::encode::{Encoder, SLOT_OUTPUTS, Variant};
    use crate::rnn::{Lstm, Scratch};
    let enc = Encoder::new(map);
    // (networks, their slots, the slot scored, its kind)
    type Case<'a> = (&'a [Lstm<f32>], Vec<Kind>, usize, Kind);
    let mut cases: Vec<Case<'_>> = Vec::new();
    match model.meta.variant {
        Variant::PerEntity => {
            if !model.car.is_empty() {
                cases.push((&model.car, vec![Kind::Car], 0, Kind::Car));
            }
            if !model.ped.is_empty() {
                cases.push((&model.ped, vec![Kind::Pedestrian], 0, Kind::Pedestrian));
            }
        }
        Variant::Joint => {
            let slots = vec![Kind::Car, Kind::Pedestrian];
            cases.push((&model.joint, slots.clone(), 0, Kind::Car));
            cases.push((&model.joint, slots, 1, Kind::Pedestrian));
        }
    }
    let mut rows = Vec::new();
    for (nets, slots, j, kind) in cases {
        let k = nets.len();
        let (mut vis, mut occ) = (Acc::default(), Acc::default());
        let mut mem_vis = vec![Acc::default(); k];
        let mut mem_occ = vec![Acc::default(); k];
        let (mut brier, mut steps) = (0.0, 0u64);
        let mut sc = Scratch::default();
        let no = nets[0].shape.outputs;
        let ni = nets[0].shape.inputs;
        for ep in episodes {
            let seq = sequence_slots(&enc, ep, &slots);
            let mut states: Vec<_> = nets.iter().map(Lstm::zero_state).collect();
            let mut y = vec![0f32; no];
            for (t, truth) in ep.truths.iter().enumerate() {
                let x = &seq.inputs[t * ni..(t + 1) * ni];
                let mut pos = Vec2::new(0.0, 0.0);
                let mut pres = 0.0;
                let mut each = Vec::with_capacity(k);
                for (m, net) in nets.iter().enumerate() {
                    net.step(x, &mut states[m], &mut sc, &mut y);
                    let (kin, p) = enc.decode(&y[j * SLOT_OUTPUTS..(j + 1) * SLOT_OUTPUTS]);
                    pos += kin.pos / k as f64;
                    pres += p / k as f64;
                    each.push(kin.pos);
                }
                let real = match kind {
                    Kind::Car => truth.cars.first().map(|c| c.pos),
                    Kind::Pedestrian => truth.pedestrians.first().map(|p| p.pos),
                };
                let y_true = if real.is_some() { 1.0 } else { 0.0 };
                brier += (pres - y_true) * (pres - y_true);
                steps += 1;
                if let Some(rp) = real {
                    let visible = line_of_sight(ego_front(map, &truth.ego), rp, &truth.obstacles);
                    let (acc, mem) = if visible {
                        (&mut vis, &mut mem_vis)
                    } else {
                        (&mut occ, &mut mem_occ)
                    };
                    acc.add(Some((pos - rp).norm()));
                    for (a, p) in mem.iter_mut().zip(&each) {
                        a.add(Some((*p - rp).norm()));
                    }
                }
            }
        }
        let mean = |v: &[Acc]| v.iter().map(Acc::rmse).sum::<f64>() / v.len().max(1) as f64;
        let m = &model.meta;
        rows.push(NetRow {
            model: name.to_string(),
            variant: m.variant.name().to_string(),
            kind: super::train::kind_name(kind).to_string(),
            members: k,
            hidden: m.shape.hidden,
            dense: m.shape.dense,
            params_per_net: m.shape.len(),
            trajectories: m.trajectories,
            epochs: m.epochs,
            train_seconds: m.train_seconds,
            rmse_visible: vis.rmse(),
            rmse_occluded: occ.rmse(),
            member_rmse_visible: mean(&mem_vis),
            member_rmse_occluded: mean(&mem_occ),
            brier: brier / steps.max(1) as f64,
            steps,
        });
    }
    rows
}

/// The Markdown table of network-level rows.
pub fn net_table(rows: &[NetRow]) -> String {
    let mut s = String::from(
        "| model | variant | kind | members | H/D | params/net | traj/member | epochs | train s | RMSE visible (m) | RMSE occluded (m) | member RMSE vis / occ (m) | presence Brier |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {}/{} | {} | {} | {} | {:.0} | {:.2} | {:.2} | {:.2} / {:.2} | {:.4} |\n",
            r.model,
            r.variant,
            r.kind,
            r.members,
            r.hidden,
            r.dense,
            r.params_per_net,
            r.trajectories,
            r.epochs,
            r.train_seconds,
            r.rmse_visible,
            r.rmse_occluded,
            r.member_rmse_visible,
            r.member_rmse_occluded,
            r.brier
        ));
    }
    s
}

/// [`NetRow`]s of the models in each directory of `dirs`, in order (`track-eval --nets`).
pub fn evaluate_net_dirs(
    map: &Map,
    episodes: &[Episode],
    dirs: &[std::path::PathBuf],
) -> Result<Vec<NetRow>> {
    let mut rows = Vec::new();
    for dir in dirs {
        let m = super::ensemble::EnsembleModel::load(dir)?;
        rows.extend(evaluate_nets(map, episodes, &m, &dir.display().to_string()));
    }
    Ok(rows)
}

/// Scores each updater of `specs` (in parallel, in order), then the joint model if given
/// (row "joint", with the visibility gate as `gate`): `track-eval`.
pub fn evaluate_all(
    map: &Map,
    episodes: &[Episode],
    specs: &[UpdaterSpec],
    joint: Option<std::sync::Arc<super::ensemble::EnsembleModel>>,
    gate: bool,
    sensor: &SensorSpec,
    seed: u64,
) -> Result<Vec<TrackingRow>> {
    use rayon::prelude::*;
    let mut rows = specs
        .par_iter()
        .map(|s| evaluate(map, episodes, s, sensor, seed))
        .collect::<Result<Vec<_>>>()?;
    if let Some(m) = joint {
        let mut u = super::ensemble::JointUpdater::new(m)?;
        u.visibility_gate = gate;
        rows.push(evaluate_updater(map, episodes, "joint", Box::new(u), seed));
    }
    Ok(rows)
}
