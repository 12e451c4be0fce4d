//! Probabilistic model checking of the canonical scenario (ego + one car + one pedestrian):
//! P_S(s, a), the probability of reaching the goal without a collision, by reach-avoid value
//! iteration on a grid, stored as a table and queried online by multilinear interpolation.
//!
//! Values are **certified bounds** of the discrete model's maximal reach-avoid probability
//! (`sound`): the table stores the lower bound L (value iteration from 0, backups rounded down,
//! end components collapsed), rounded down to u16; the solver also proves an upper bound U and
//! reports max U − L. (They are not bounds on the continuous system: interpolation is an
//! approximation.)

pub mod explicit;
pub mod export;
pub mod grid;
pub mod model;
pub mod shield;
pub mod sound;
pub mod table;
pub mod validate;

use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;

pub use grid::{Grid, Resolution};
pub use model::{CheckerParams, Model, Scratch};
pub use sound::Solution;
pub use table::{PsTable, TableMeta};

use crate::error::Result;
use crate::map::{Map, RouteMatch};
use crate::params::Params;
use crate::scene::{Car, Pedestrian, Scene};

/// Figures of one solver run.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveStats {
    pub states: usize,
    /// Lower-iteration sweeps summed over the ego-position blocks, and the largest number in
    /// one block.
    pub sweeps: usize,
    pub max_block_sweeps: usize,
    /// The largest final residual of the lower iteration over the blocks.
    pub residual: f64,
    /// Certified max over non-terminal states of U − L (None: built before certified bounds).
    #[serde(default)]
    pub gap: Option<f64>,
    /// The gap the solver aimed for (the optimistic offset δ).
    #[serde(default)]
    pub gap_target: f64,
    /// Upper sweeps (verification and tightening) summed over the blocks.
    #[serde(default)]
    pub verify_sweeps: usize,
    /// States in maximal end components, and their number.
    #[serde(default)]
    pub ec_states: usize,
    #[serde(default)]
    pub ecs: usize,
    /// Blocks where no optimistic guess verified and U was iterated down from 1.
    #[serde(default)]
    pub fallback_blocks: usize,
    pub model_s: f64,
    pub solve_s: f64,
}

/// Solves the model with certified bounds (`sound`): the ego never moves backwards, so the
/// ego-position blocks are solved from the goal backwards, each by Jacobi sweeps (successors
/// lie in the same or later blocks) with its end components collapsed, the lower bound to the
/// residual and the upper bound verified by Park induction. Deterministic for any number of
/// threads.
pub fn solve(model: &Model, progress: &indicatif::ProgressBar) -> sound::Solution {
    let g = &model.grid;
    let block = g.speed.n * g.n_car * g.n_ped;
    let n_blocks = g.ego_s.n;
    progress.set_length(n_blocks as u64);
    progress.set_position(1);
    let blocks: Vec<_> = (0..n_blocks - 1)
        .rev()
        .map(|b| b * block..(b + 1) * block)
        .collect();
    let cfg = sound::Config {
        residual: model.checker.residual,
        gap_target: sound::GAP_TARGET,
    };
    sound::solve_blocks(model, &blocks, &cfg, progress)
}

/// Builds the model, solves it and returns the table.
pub fn build_table(
    map: &Map,
    params: &Params,
    checker: &CheckerParams,
    show: bool,
) -> Result<(PsTable, SolveStats)> {
    let t0 = Instant::now();
    let bar = |msg: &str| {
        if show {
            let pb = indicatif::ProgressBar::new(0);
            pb.set_style(
                indicatif::ProgressStyle::with_template(
                    "{msg:>12} [{elapsed_precise}] {wide_bar} {pos}/{len}",
                )
                .expect("template"),
            );
            pb.set_message(msg.to_string());
            pb
        } else {
            indicatif::ProgressBar::hidden()
        }
    };
    let pb = bar("decisions");
    let model = Model::build(map, params, checker, &pb);
    pb.finish_and_clear();
    let model_s = t0.elapsed().as_secs_f64();
    let pb = bar("blocks");
    let sol = solve(&model, &pb);
    pb.finish_and_clear();
    let v = sol.lower;
    let n = model.n_states();
    // P_S(s, a) = Σ T L, bounded from below and rounded down to u16: still a lower bound.
    let mut q = vec![0u16; n * 4];
    q.par_chunks_mut(4 * 2048).enumerate().for_each_init(
        || (sound::ModelScratch::default(), Vec::new()),
        |(sc, acts), (ci, out)| {
            for (j, row) in out.chunks_mut(4).enumerate() {
                let st = ci * 2048 + j;
                match model.terminal_value(st) {
                    Some(t) => row.fill(table::quantize(t)),
                    None => {
                        sound::Bellman::acts(&model, st, &v, sc, acts);
                        for (o, a) in row.iter_mut().zip(acts.iter()) {
                            *o = table::quantize(a.q_lo(v[st]));
                        }
                    }
                }
            }
        },
    );
    let stats = SolveStats {
        model_s,
        solve_s: t0.elapsed().as_secs_f64() - model_s,
        ..sol.stats
    };
    let meta = TableMeta::new(map, params, checker, &model.grid, Some(stats))?;
    Ok((PsTable::new(meta, model.grid, q)?, stats))
}

/// P_S of every action for one canonical scene, and the safe-action rule.
impl PsTable {
    /// P_S(s, ·) of the canonical scene (ego, car or absent, pedestrian or absent). A car whose
    /// route is unknown takes the worst case over the routes compatible with its pose; a car
    /// before the window is placed at its entry (closer, so more dangerous), one past it or on
    /// no car route counts as absent, as does a pedestrian off the crossings.
    pub fn ps_pair(
        &self,
        map: &Map,
        scene: &Scene,
        car: Option<&Car>,
        ped: Option<&Pedestrian>,
    ) -> [f64; 4] {
        self.ps_pair_within(map, scene, car, ped, &[])
    }

    /// [`PsTable::ps_pair`] at its worst over the pedestrian anywhere on the arcs `ped_spans`
    /// of its crossing ((lo, hi) in path arc length; none: at its position). Each arc's ends
    /// and the grid nodes inside it: the interpolated value is linear between nodes, so this
    /// is the exact minimum over the arcs.
    pub fn ps_pair_within(
        &self,
        map: &Map,
        scene: &Scene,
        car: Option<&Car>,
        ped: Option<&Pedestrian>,
        ped_spans: &[(f64, f64)],
    ) -> [f64; 4] {
        let g = &self.grid;
        let mut ego_w = Vec::with_capacity(4);
        g.ego_weights(scene.ego.s, scene.ego.speed, &mut ego_w);
        let mut ped_ws: Vec<Vec<(usize, f64)>> = Vec::new();
        match ped.and_then(|p| p.on) {
            Some(on) => {
                let dir = if on.dir >= 0.0 { 0 } else { 1 };
                let mut at = Vec::with_capacity(4);
                if ped_spans.is_empty() {
                    at.push(on.s);
                }
                let axis = &g.ped_s[2 * on.crossing + dir];
                for &(lo, hi) in ped_spans {
                    at.extend([lo, hi]);
                    at.extend(
                        (0..axis.n)
                            .map(|i| axis.value(i))
                            .filter(|&x| x > lo && x < hi),
                    );
                }
                for s in at {
                    let mut w = Vec::with_capacity(2);
                    g.ped_weights(on.crossing, dir, s, 1.0, &mut w);
                    ped_ws.push(w);
                }
            }
            None => ped_ws.push(vec![(g.ped_absent(), 1.0)]),
        }
        let mut hyps: Vec<RouteMatch> = Vec::new();
        if let Some(c) = car {
            match c.route {
                Some((route, s)) => hyps.push(RouteMatch { route, s, t: 0.0 }),
                None => map.match_car_routes(c.pos, c.heading, &mut hyps),
            }
        }
        let mut car_ws: Vec<Vec<(usize, f64)>> = Vec::new();
        for h in &hyps {
            let Some(slot) = map.car_routes.iter().position(|&r| r == h.route) else {
                continue;
            };
            let mut w = Vec::with_capacity(4);
            if h.s > g.car_s[slot].hi {
                w.push((g.car_absent(), 1.0));
            } else {
                g.car_weights(slot, h.s, car.map_or(0.0, |c| c.speed), 1.0, &mut w);
            }
            car_ws.push(w);
        }
        if car_ws.is_empty() {
            car_ws.push(vec![(g.car_absent(), 1.0)]);
        }
        let mut worst = [1.0f64; 4];
        for cw in &car_ws {
            for ped_w in &ped_ws {
                let mut p = [0.0f64; 4];
                for &(e, we) in &ego_w {
                    for &(c, wc) in cw {
                        for &(pp, wp) in ped_w {
                            let row = self.row(g.state(e, c, pp));
                            let w = we * wc * wp;
                            for a in 0..4 {
                                p[a] += w * table::dequantize(row[a]);
                            }
                        }
                    }
                }
                for a in 0..4 {
                    worst[a] = worst[a].min(p[a]);
                }
            }
        }
        worst
    }

    /// Scene decomposition (paper §III-D): P_S over every (car or absent) × (pedestrian or
    /// absent) canonical scene, combined with min; a pedestrian held at its kerb by cars is
    /// paired only with them ([`crate::behavior::KerbHolds`]). Adding a pedestrian, or a car
    /// that holds none, never raises it.
    pub fn ps_scene(&self, map: &Map, scene: &Scene) -> [f64; 4] {
        self.safety_scene(map, scene).ps
    }

    /// [`PsTable::ps_scene`] with its decisive part ([`Safety`]).
    pub fn safety_scene(&self, map: &Map, scene: &Scene) -> Safety {
        let mut out = Safety::default();
        for (c, p) in shield_pairs(map, scene) {
            let ps = self.ps_pair(map, scene, c, p);
            out.fold(&ps, &ps);
        }
        out
    }
}

/// The (car or absent) × (pedestrian or absent) pairs of a scene that the shield evaluates:
/// all of them but those that put a pedestrian held at its kerb with a car that does not hold
/// it ([`crate::behavior::KerbHolds`]).
pub fn shield_pairs<'a>(
    map: &Map,
    scene: &'a Scene,
) -> Vec<(Option<&'a Car>, Option<&'a Pedestrian>)> {
    let idx = crate::behavior::SceneIndex::new(map, scene);
    let holds = crate::behavior::KerbHolds::of_scene(map, scene, &idx);
    let cars = std::iter::once(None).chain(scene.cars.iter().map(Some));
    cars.flat_map(|c| {
        std::iter::once(None)
            .chain(scene.pedestrians.iter().map(Some))
            .map(move |p| (c, p))
    })
    .filter(|(c, p)| {
        let held = p.and_then(|p| holds.held(p.id));
        held.is_none_or(|k| c.is_some_and(|c| holds.holds(k, c.id)))
    })
    .collect()
}

impl PsTable {
    /// P_S over a belief: [`crate::belief::Belief::qmdp_min`] of [`PsTable::ps_pair`]. For a
    /// belief of one certain hypothesis per entity this is [`PsTable::ps_scene`] of its most
    /// likely scene.
    pub fn ps_belief(
        &self,
        map: &Map,
        belief: &crate::belief::Belief,
        weighting: crate::belief::Qmdp,
    ) -> [f64; 4] {
        self.safety_belief(map, belief, weighting).ps
    }

    /// [`PsTable::ps_belief`] with its decisive part ([`Safety`]); of the belief's shield view
    /// when it has one ([`crate::belief::Belief::grounding`]).
    pub fn safety_belief(
        &self,
        map: &Map,
        belief: &crate::belief::Belief,
        weighting: crate::belief::Qmdp,
    ) -> Safety {
        if let Some(view) = belief.grounding() {
            return self.safety_belief(map, view, weighting);
        }
        let scene = belief.most_likely();
        let idx = crate::behavior::SceneIndex::new(map, scene);
        let holds = belief.kerb_holds(map, &idx);
        let mut out = Safety::default();
        belief.qmdp_pairs(
            weighting,
            Some(&holds),
            |c, p| {
                let (worst, nominal) = self.ps_pair_belief(map, belief, &idx, c, p);
                let mut v = [0.0; 8];
                v[..4].copy_from_slice(&worst);
                v[4..].copy_from_slice(&nominal);
                v
            },
            |v| out.fold(&v[..4], &v[4..]),
        );
        out
    }

    /// P_S of one pair of a belief as the shield evaluates it, at its worst over where the
    /// pedestrian may be and at its nominal position: both as
    /// [`crate::belief::Belief::shield_pedestrian`] puts them, and at its worst over where
    /// [`crate::belief::Belief::shield_cars`] puts a standing car.
    pub fn ps_pair_belief(
        &self,
        map: &Map,
        belief: &crate::belief::Belief,
        idx: &crate::behavior::SceneIndex,
        car: Option<&Car>,
        ped: Option<&Pedestrian>,
    ) -> ([f64; 4], [f64; 4]) {
        let Some(car) = car else {
            return self.ps_pair_belief_at(map, belief, idx, None, ped);
        };
        let mut out = ([1.0f64; 4], [1.0f64; 4]);
        for c in &belief.shield_cars(map, &self.meta.params, car) {
            let (w, n) = self.ps_pair_belief_at(map, belief, idx, Some(c), ped);
            for a in 0..4 {
                out.0[a] = out.0[a].min(w[a]);
                out.1[a] = out.1[a].min(n[a]);
            }
        }
        out
    }

    /// [`PsTable::ps_pair_belief`] with the car where it is given.
    fn ps_pair_belief_at(
        &self,
        map: &Map,
        belief: &crate::belief::Belief,
        idx: &crate::behavior::SceneIndex,
        car: Option<&Car>,
        ped: Option<&Pedestrian>,
    ) -> ([f64; 4], [f64; 4]) {
        let scene = belief.most_likely();
        let Some(p) = ped else {
            let ps = self.ps_pair_within(map, scene, car, None, &[]);
            return (ps, ps);
        };
        let mut out = ([1.0f64; 4], [1.0f64; 4]);
        for p in belief.shield_directions(map, p) {
            let (p, spans) = belief.shield_pedestrian(map, &self.meta.params, idx, &p);
            let nominal = self.ps_pair_within(map, scene, car, Some(&p), &[]);
            let at = p.on.map(|on| on.s);
            let worst = if spans
                .iter()
                .all(|&(lo, hi)| Some(lo) == at && Some(hi) == at)
            {
                nominal
            } else {
                self.ps_pair_within(map, scene, car, Some(&p), &spans)
            };
            for a in 0..4 {
                out.0[a] = out.0[a].min(worst[a]);
                out.1[a] = out.1[a].min(nominal[a]);
            }
        }
        out
    }
}

/// P_S of each action over the decomposed pairs, as the shield ranks the actions. `ps` is the
/// min over the pairs, each at its worst over the pedestrian's noise margin; `decisive` the
/// min over the pairs whose P_S depends on the action (spread over the actions more than
/// [`FLAT`]); `nominal` the min over the pairs at the pedestrians' observed positions. A pair
/// the ego cannot influence, a road user that (in the model) hits it whatever it does, does
/// not tell the actions apart, and with it alone every action would tie; the shield breaks
/// such ties with the rest, then with the nominal values ([`Shield::allowed_lex`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Safety {
    pub ps: [f64; 4],
    pub decisive: [f64; 4],
    pub nominal: [f64; 4],
}

impl Default for Safety {
    /// The empty min: nothing folded yet.
    fn default() -> Self {
        Safety {
            ps: [1.0; 4],
            decisive: [1.0; 4],
            nominal: [1.0; 4],
        }
    }
}

/// Spread of a pair's P_S over the actions up to which the ego cannot influence it.
pub const FLAT: f64 = 1e-4;

impl Safety {
    /// The worse of two evaluations, action by action (two observations of one state).
    pub fn worst(&self, other: &Safety) -> Safety {
        let min = |a: &[f64; 4], b: &[f64; 4]| std::array::from_fn(|i| a[i].min(b[i]));
        Safety {
            ps: min(&self.ps, &other.ps),
            decisive: min(&self.decisive, &other.decisive),
            nominal: min(&self.nominal, &other.nominal),
        }
    }

    /// Folds one pair's P_S (at its worst over the noise margin, and nominal) into the mins.
    pub fn fold(&mut self, worst: &[f64], nominal: &[f64]) {
        let (lo, hi) = worst
            .iter()
            .take(4)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            });
        let flat = hi - lo <= FLAT;
        for (a, (&x, &n)) in worst.iter().zip(nominal).take(4).enumerate() {
            self.ps[a] = self.ps[a].min(x);
            self.nominal[a] = self.nominal[a].min(n);
            if !flat {
                self.decisive[a] = self.decisive[a].min(x);
            }
        }
    }
}

/// A_safe = {a : P_S(a) > λ} as a bit mask; if empty, the single safest action.
pub fn safe_actions(ps: &[f64; 4], threshold: f64) -> [bool; 4] {
    let mut safe = [false; 4];
    for a in 0..4 {
        safe[a] = ps[a] > threshold;
    }
    if !safe.iter().any(|&s| s) {
        safe[safest_action(ps)] = true;
    }
    safe
}

/// The action with the highest P_S (the fastest one among ties).
pub fn safest_action(ps: &[f64; 4]) -> usize {
    safest_allowed(ps, &[true; 4])
}

/// The allowed action with the highest P_S (the fastest among ties); the safest action when
/// none is allowed.
pub fn safest_allowed(ps: &[f64; 4], allowed: &[bool; 4]) -> usize {
    let all = !allowed.iter().any(|&a| a);
    let mut best: Option<usize> = None;
    for a in 0..4 {
        if (all || allowed[a]) && best.is_none_or(|b| ps[a] >= ps[b]) {
            best = Some(a);
        }
    }
    best.unwrap_or(0)
}

/// A shared, loaded table.
pub type SharedTable = Arc<PsTable>;
