//! The canonical scenario's transition model on the grid, built from the same behaviour models
//! the mirror simulator runs: each grid state is turned into a [`Scene`], the car's acceleration
//! and the pedestrian's speed come from `behavior::{driver_accel, pedestrian_speed}`, the
//! kinematics from `behavior::advance`, collisions from the same oriented boxes. The ego holds
//! its action for the model step and the car its decision; both move as in the worlds, one
//! Euler step per simulation step ([`Model::ego_advance`], [`Model::car_advance`]).
//!
//! The transition factorizes per agent given the state, so nothing is stored but the two
//! decisions per state; successors are generated on the fly in every sweep.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::grid::{Grid, GridState, Resolution};
use crate::behavior::{Agent, SceneIndex, advance, driver_accel, noise_applies, pedestrian_speed};
use crate::geometry::{OrientedBox, wrap_angle};
use crate::map::Map;
use crate::params::Params;
use crate::scene::{Car, EgoState, OnCrossing, Pedestrian, Scene};

/// Parameters of the discrete model and of the value iteration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CheckerParams {
    pub res: Resolution,
    /// Model time step (s): the ego holds its action for this long, the other agents decide
    /// once per step. 0.5 s (the original's) moves a car of 4–10 m/s by 1–2.5 grid cells, which
    /// keeps interpolation diffusion low, and needs 5× fewer sweeps than 0.1 s.
    pub dt: f64,
    /// Probability per model step that an absent car appears (where a random route enters the
    /// window, speed from the birth speeds).
    pub car_birth: f64,
    /// Probability per model step that an absent pedestrian appears (at a random end of a
    /// random crossing).
    pub ped_birth: f64,
    /// Integer speeds of appearing cars (m/s), uniform over the inclusive range.
    pub birth_speeds: (u32, u32),
    /// Value iteration stops in a block when no value changes by more than this.
    pub residual: f64,
    /// Safety threshold λ of A_safe = {a : P_S(s, a) > λ}.
    pub threshold: f64,
}

impl CheckerParams {
    /// Simulation steps of `sim_dt` in one model step: how long a decision is held.
    pub fn steps_per_model_step(&self, sim_dt: f64) -> u32 {
        (self.dt / sim_dt).round().max(1.0) as u32
    }
}

impl Default for CheckerParams {
    fn default() -> Self {
        CheckerParams {
            res: Resolution::PAPER,
            dt: 0.5,
            car_birth: 0.1,
            ped_birth: 0.1,
            birth_speeds: crate::scenario::Scenario::get("e")
                .expect("scenario e")
                .birth_speeds,
            residual: 1e-6,
            threshold: 0.99,
        }
    }
}

/// Number of points of the discretized car-acceleration noise (Gauss–Hermite, exact to the
/// fifth moment).
const NOISE_POINTS: [(f64, f64); 3] = [
    (-1.732_050_807_568_877_2, 1.0 / 6.0),
    (0.0, 2.0 / 3.0),
    (1.732_050_807_568_877_2, 1.0 / 6.0),
];

pub struct Model {
    pub grid: Grid,
    pub params: Params,
    pub checker: CheckerParams,
    /// Scene parameters at the model step (`dt` replaced by the model's).
    model_params: Params,
    /// Per state: the car's rule-based acceleration, held for the model step as the ego's
    /// action is ([`Model::car_advance`]), and the pedestrian's speed.
    car_accel: Vec<f32>,
    ped_speed: Vec<f32>,
    /// Per state with the ego at rest: the pedestrian's mean speed over the model step when the
    /// ego starts moving (an accelerating action). The world's pedestrians decide every 0.1 s:
    /// they see the standing ego for the first simulation step, then a moving one, which may
    /// hold them at the kerb ([`crate::behavior::kerb_wait`]). Elsewhere equal to `ped_speed`.
    ped_speed_go: Vec<f32>,
    /// Collision of ego index × car index, and ego index × pedestrian index.
    coll_car: Vec<bool>,
    coll_ped: Vec<bool>,
    car_birth: Vec<(usize, f64)>,
    ped_birth: Vec<(usize, f64)>,
    /// Per state: bit 3·a + k is set when, under ego action a and car-noise outcome k, the
    /// motion during the step sweeps the ego through the car or the pedestrian.
    swept: Vec<u16>,
    /// Standard deviation of the noise averaged over one model step.
    noise_sd: f64,
    ego_goal_index: usize,
}

/// Successor lists of one state, reused between calls.
#[derive(Default)]
pub struct Scratch {
    pub ego: [Vec<(usize, f64)>; 4],
    pub car: Vec<(usize, f64)>,
    /// Boundaries of the car-noise outcomes in `car` (outcome k is car[split[k]..split[k+1]]).
    pub car_split: Vec<usize>,
    /// Which (action, outcome) pairs collide during the step (see `Model::swept`).
    pub swept: u16,
    pub ped: Vec<(usize, f64)>,
    /// The pedestrian's successors when the ego starts from rest (see `Model::ped_speed_go`),
    /// used by the actions flagged in `go`.
    pub ped_go: Vec<(usize, f64)>,
    pub go: [bool; 4],
    w_cache: Vec<(usize, u16, bool, f64, f64)>,
}

impl Scratch {
    /// The pedestrian's successor distribution under ego action `a`.
    pub fn ped_of(&self, a: usize) -> &[(usize, f64)] {
        if self.go[a] { &self.ped_go } else { &self.ped }
    }
}

impl Model {
    /// Builds the model: decisions for every grid state (in parallel) and collision tables.
    pub fn build(
        map: &Map,
        params: &Params,
        checker: &CheckerParams,
        progress: &indicatif::ProgressBar,
    ) -> Self {
        let grid = Grid::new(map, checker, params);
        let model_params = Params {
            dt: checker.dt,
            ..*params
        };
        let n = grid.n_states();
        progress.set_length(n as u64);
        let chunk = 4096;
        let mut car_accel = vec![0f32; n];
        let mut ped_speed = vec![0f32; n];
        let mut ped_speed_go = vec![0f32; n];
        let substeps = checker.steps_per_model_step(params.dt);
        let go_accel = params.ego_actions.iter().fold(0.0f64, |m, &a| m.max(a));
        car_accel
            .par_chunks_mut(chunk)
            .zip(ped_speed.par_chunks_mut(chunk))
            .zip(ped_speed_go.par_chunks_mut(chunk))
            .enumerate()
            .for_each(|(ci, ((ca, ps), pg))| {
                for k in 0..ca.len() {
                    let st = ci * chunk + k;
                    let scene = scene_of(map, &grid, &grid.decode(st));
                    let idx = SceneIndex::new(map, &scene);
                    if !scene.cars.is_empty() {
                        ca[k] = driver_accel(
                            map,
                            &model_params,
                            &params.car,
                            &scene,
                            &idx,
                            Agent::Car(0),
                        ) as f32;
                    }
                    if !scene.pedestrians.is_empty() {
                        let v = pedestrian_speed(map, &model_params, &scene, &idx, 0);
                        ps[k] = v as f32;
                        pg[k] = if scene.ego.speed == 0.0 && go_accel > 0.0 && substeps > 1 {
                            ped_speed_when_ego_starts(map, params, &scene, substeps, go_accel)
                                as f32
                        } else {
                            v as f32
                        };
                    }
                }
                progress.inc(ca.len() as u64);
            });

        // Collision tables from the same boxes as the mirror; the pedestrian's box is widened
        // over every lateral offset a mirror pedestrian can have on its crossing.
        let ego_boxes: Vec<OrientedBox> = (0..grid.n_ego)
            .map(|e| {
                let (pos, h) = map.ego().pose(grid.ego_s.value(e / grid.speed.n));
                OrientedBox::new(pos, h, map.vtypes.ego.length, map.vtypes.ego.width)
            })
            .collect();
        let mut car_boxes = Vec::with_capacity(grid.n_car);
        for (slot, &r) in map.car_routes.iter().enumerate() {
            for i in 0..grid.car_s[slot].n {
                let (pos, h) = map.routes[r].pose(grid.car_s[slot].value(i));
                for _ in 0..grid.speed.n {
                    car_boxes.push(OrientedBox::new(
                        pos,
                        h,
                        map.vtypes.car.length,
                        map.vtypes.car.width,
                    ));
                }
            }
        }
        let mut ped_boxes = Vec::with_capacity(grid.n_ped);
        for (k, c) in map.crossings.iter().enumerate() {
            let width = crate::behavior::walking_width(map, params, k);
            for dir in 0..2 {
                for i in 0..grid.ped_s[2 * k + dir].n {
                    let (pos, h) = c.path.to_world(grid.ped_s[2 * k + dir].value(i), 0.0);
                    ped_boxes.push(OrientedBox::new(pos, h, map.vtypes.ped.length, width));
                }
            }
        }
        let mut coll_car = vec![false; grid.n_ego * grid.n_car];
        let mut coll_ped = vec![false; grid.n_ego * grid.n_ped];
        for (e, eb) in ego_boxes.iter().enumerate() {
            for (c, cb) in car_boxes.iter().enumerate() {
                coll_car[e * grid.n_car + c] = eb.overlaps(cb);
            }
            for (p, pb) in ped_boxes.iter().enumerate() {
                coll_ped[e * grid.n_ped + p] = eb.overlaps(pb);
            }
        }

        // Appearances.
        let mut car_birth = vec![(grid.car_absent(), 1.0 - checker.car_birth)];
        let (lo, hi) = checker.birth_speeds;
        let speeds = (hi - lo + 1) as f64;
        for slot in 0..map.car_routes.len() {
            for v in lo..=hi {
                let w = checker.car_birth / map.car_routes.len() as f64 / speeds;
                grid.car_weights(slot, grid.car_s[slot].lo, f64::from(v), w, &mut car_birth);
            }
        }
        let mut ped_birth = vec![(grid.ped_absent(), 1.0 - checker.ped_birth)];
        let w = checker.ped_birth / (2 * map.crossings.len()) as f64;
        for k in 0..map.crossings.len() {
            grid.ped_weights(k, 0, 0.0, w, &mut ped_birth);
            grid.ped_weights(k, 1, map.crossings[k].path.length(), w, &mut ped_birth);
        }

        let ped_dims: Vec<(f64, f64)> = (0..map.crossings.len())
            .map(|k| {
                (
                    map.vtypes.ped.length,
                    crate::behavior::walking_width(map, params, k),
                )
            })
            .collect();
        let mut model = Model {
            swept: Vec::new(),
            ego_goal_index: grid.ego_s.n - 1,
            noise_sd: params.car_accel_noise * (params.dt / checker.dt).sqrt(),
            grid,
            params: *params,
            checker: *checker,
            model_params,
            car_accel,
            ped_speed,
            ped_speed_go,
            coll_car,
            coll_ped,
            car_birth,
            ped_birth,
        };
        let swept: Vec<u16> = (0..n)
            .into_par_iter()
            .with_min_len(4096)
            .map(|st| {
                if model.terminal_value(st).is_some() {
                    0
                } else {
                    model.swept_bits(map, st, &ped_dims)
                }
            })
            .collect();
        model.swept = swept;
        model
    }

    pub fn n_states(&self) -> usize {
        self.grid.n_states()
    }

    pub fn is_collision(&self, e: usize, c: usize, p: usize) -> bool {
        self.coll_car[e * self.grid.n_car + c] || self.coll_ped[e * self.grid.n_ped + p]
    }

    pub fn is_goal(&self, e: usize) -> bool {
        e / self.grid.speed.n == self.ego_goal_index
    }

    /// Value of a terminal state (collision 0, goal 1), or None.
    pub fn terminal_value(&self, st: usize) -> Option<f64> {
        let (e, c, p) = self.grid.split(st);
        if self.is_collision(e, c, p) {
            Some(0.0)
        } else if self.is_goal(e) {
            Some(1.0)
        } else {
            None
        }
    }

    /// The successor distributions of a non-terminal state, per agent.
    pub fn successors(&self, st: usize, sc: &mut Scratch) {
        let g = &self.grid;
        let d = g.decode(st);
        let dt = self.checker.dt;
        let (es, ev) = (g.ego_s.value(d.ego_s), g.speed.value(d.ego_v));
        for (a, out) in sc.ego.iter_mut().enumerate() {
            let (s, v) = self.ego_advance(es, ev, a);
            g.ego_weights(s, v, out);
        }
        sc.car.clear();
        sc.car_split.clear();
        sc.car_split.push(0);
        sc.swept = self.swept[st];
        match d.car {
            None => sc.car.extend_from_slice(&self.car_birth),
            Some((slot, is, iv)) => {
                let (s0, v0) = (g.car_s[slot].value(is), g.speed.value(iv));
                let exit = g.car_s[slot].hi;
                let a = f64::from(self.car_accel[st]);
                let push = |a: f64, w: f64, out: &mut Vec<(usize, f64)>| {
                    let (s, v) = self.car_advance(s0, v0, a);
                    if s > exit {
                        out.push((g.car_absent(), w));
                    } else {
                        g.car_weights(slot, s, v, w, out);
                    }
                };
                if noise_applies(v0, a) && self.noise_sd > 0.0 {
                    for (z, w) in NOISE_POINTS {
                        push(a + z * self.noise_sd, w, &mut sc.car);
                        sc.car_split.push(sc.car.len());
                    }
                } else {
                    push(a, 1.0, &mut sc.car);
                }
            }
        }
        if sc.car_split.last() != Some(&sc.car.len()) {
            sc.car_split.push(sc.car.len());
        }
        sc.ped.clear();
        sc.ped_go.clear();
        sc.go = [false; 4];
        match d.ped {
            None => sc.ped.extend_from_slice(&self.ped_birth),
            Some((k, dir, is)) => {
                let axis = &g.ped_s[2 * k + dir];
                let sign = if dir == 0 { 1.0 } else { -1.0 };
                let push = |speed: f32, out: &mut Vec<(usize, f64)>| {
                    let s = axis.value(is) + sign * f64::from(speed) * dt;
                    if s < axis.lo - 1e-9 || s > axis.hi + 1e-9 {
                        out.push((g.ped_absent(), 1.0));
                    } else {
                        g.ped_weights(k, dir, s, 1.0, out);
                    }
                };
                push(self.ped_speed[st], &mut sc.ped);
                if self.ped_speed_go[st] != self.ped_speed[st] {
                    push(self.ped_speed_go[st], &mut sc.ped_go);
                    for (a, go) in sc.go.iter_mut().enumerate() {
                        *go = self.starts(a);
                    }
                }
            }
        }
    }

    /// Whether ego action `a` accelerates, i.e. starts a standing ego: the actions under which
    /// the pedestrian moves by `ped_speed_go`.
    fn starts(&self, a: usize) -> bool {
        self.params.ego_actions[a] > 0.0
    }

    /// The pedestrian's speed in state `st` under ego action `a`.
    fn ped_speed_under(&self, st: usize, a: usize) -> f32 {
        if self.starts(a) {
            self.ped_speed_go[st]
        } else {
            self.ped_speed[st]
        }
    }

    /// Q(s, a) = Σ T(s'|s, a) V(s') for the four actions, with terminal states fixed.
    pub fn q_values(&self, st: usize, v: &[f64], sc: &mut Scratch) -> [f64; 4] {
        match self.terminal_value(st) {
            Some(t) => [t; 4],
            None => {
                let (r, p_self) = self.q_parts(st, v, sc);
                std::array::from_fn(|a| r[a] + p_self[a] * v[st])
            }
        }
    }

    /// The Bellman backup with the self-loop solved exactly: for each action Q = p·V + r,
    /// where p is the probability of staying in `st`; the fixed point of V = max_a Q(a) is
    /// max_a r_a / (1 - p_a). Non-terminal states only.
    pub fn backup(&self, st: usize, v: &[f64], sc: &mut Scratch) -> f64 {
        let (r, p_self) = self.q_parts(st, v, sc);
        (0..4)
            .map(|a| {
                if p_self[a] < 1.0 - 1e-12 {
                    r[a] / (1.0 - p_self[a])
                } else {
                    0.0
                }
            })
            .fold(0.0, f64::max)
            .min(1.0)
    }

    /// (Σ over successors other than `st` of T·V, probability of `st` itself) per action.
    /// Outcomes whose motion sweeps the ego through another road user go to a collision.
    fn q_parts(&self, st: usize, v: &[f64], sc: &mut Scratch) -> ([f64; 4], [f64; 4]) {
        self.successors(st, sc);
        let g = &self.grid;
        sc.w_cache.clear();
        let (mut r, mut p_self) = ([0.0; 4], [0.0; 4]);
        for a in 0..4 {
            let mask = (sc.swept >> (3 * a)) & 0b111;
            let (mut total, mut stay) = (0.0, 0.0);
            for &(e, we) in &sc.ego[a] {
                let go = sc.go[a];
                let (w, s) = match sc
                    .w_cache
                    .iter()
                    .find(|(k, m, g, _, _)| *k == e && *m == mask && *g == go)
                {
                    Some(&(_, _, _, w, s)) => (w, s),
                    None => {
                        let (mut w, mut s) = (0.0, 0.0);
                        let base = e * g.n_car;
                        for k in 0..sc.car_split.len() - 1 {
                            if mask & (1 << k) != 0 {
                                continue; // this outcome collides on the way
                            }
                            for &(c, wc) in &sc.car[sc.car_split[k]..sc.car_split[k + 1]] {
                                let row = (base + c) * g.n_ped;
                                for &(p, wp) in sc.ped_of(a) {
                                    if row + p == st {
                                        s += wc * wp;
                                    } else {
                                        w += wc * wp * v[row + p];
                                    }
                                }
                            }
                        }
                        sc.w_cache.push((e, mask, go, w, s));
                        (w, s)
                    }
                };
                total += we * w;
                stay += we * s;
            }
            r[a] = total;
            p_self[a] = stay;
        }
        (r, p_self)
    }

    /// The swept-collision bits of one state (see `swept`): the ego, the car (per noise
    /// outcome) and the pedestrian move linearly from their grid positions to their continuous
    /// successors, checked at every simulation step (0.1 s) of the model step.
    fn swept_bits(&self, map: &Map, st: usize, ped_boxes: &[(f64, f64)]) -> u16 {
        let g = &self.grid;
        let d = g.decode(st);
        let dt = self.checker.dt;
        let vmax = self.params.speed_limit;
        let substeps = self.checker.steps_per_model_step(self.params.dt) as usize;
        let (es, ev) = (g.ego_s.value(d.ego_s), g.speed.value(d.ego_v));
        let ego_dims = map.vtypes.ego;
        let car: Vec<(usize, f64, Vec<Vec<f64>>)> = match d.car {
            None => vec![],
            Some((slot, is, iv)) => {
                let (s0, v0) = (g.car_s[slot].value(is), g.speed.value(iv));
                let a = f64::from(self.car_accel[st]);
                let path =
                    |a: f64| -> Vec<f64> { self.euler_steps(s0, v0, a).map(|x| x.0).collect() };
                let paths: Vec<Vec<f64>> = if noise_applies(v0, a) && self.noise_sd > 0.0 {
                    NOISE_POINTS
                        .iter()
                        .map(|(z, _)| path(a + z * self.noise_sd))
                        .collect()
                } else {
                    vec![path(a)]
                };
                vec![(map.car_routes[slot], s0, paths)]
            }
        };
        let ped = d.ped.map(|(k, dir, is)| {
            let s0 = g.ped_s[2 * k + dir].value(is);
            let sign = if dir == 0 { 1.0 } else { -1.0 };
            let end = |a: usize| s0 + sign * f64::from(self.ped_speed_under(st, a)) * dt;
            (k, s0, [end(0), end(1), end(2), end(3)])
        });
        let n_out = car.first().map_or(1, |c| c.2.len());
        // Nothing can be hit that is farther than both motions plus both half-diagonals.
        let ego_pos = map.ego().pose(es).0;
        let reach = |d: crate::map::Dims| d.length.hypot(d.width) / 2.0;
        let max_travel = vmax * dt;
        let car = car
            .into_iter()
            .filter(|(r, s0, _)| {
                let p = map.routes[*r].pose(*s0).0;
                (p - ego_pos).norm() <= 2.0 * max_travel + reach(ego_dims) + reach(map.vtypes.car)
            })
            .collect::<Vec<_>>();
        let ped = ped.filter(|&(c, s0, _)| {
            let p = map.crossings[c].path.point_at(s0);
            let (l, w) = ped_boxes[c];
            (p - ego_pos).norm() <= 2.0 * max_travel + reach(ego_dims) + l.hypot(w) / 2.0
        });
        if car.is_empty() && ped.is_none() {
            return 0;
        }
        // The boxes at each simulation step of the model step: the car's per noise outcome, the
        // ego's and the pedestrian's per action.
        let fracs: Vec<f64> = (1..=substeps).map(|j| j as f64 / substeps as f64).collect();
        let car_boxes: Vec<Vec<OrientedBox>> = match car.first() {
            None => vec![],
            Some((r, _, paths)) => paths
                .iter()
                .map(|path| {
                    path.iter()
                        .map(|&s| {
                            let (p, h) = map.routes[*r].pose(s);
                            OrientedBox::new(p, h, map.vtypes.car.length, map.vtypes.car.width)
                        })
                        .collect()
                })
                .collect(),
        };
        let mut bits = 0u16;
        for a in 0..4 {
            let ego: Vec<OrientedBox> = self
                .ego_steps(es, ev, a)
                .map(|(s, _)| {
                    let (pos, h) = map.ego().pose(s);
                    OrientedBox::new(pos, h, ego_dims.length, ego_dims.width)
                })
                .collect();
            let ped_hit: Vec<bool> = match ped {
                None => vec![false; substeps],
                Some((c, s0, s1)) => fracs
                    .iter()
                    .zip(&ego)
                    .map(|(f, eb)| {
                        let (p, h) = map.crossings[c].path.to_world(s0 + f * (s1[a] - s0), 0.0);
                        let (l, w) = ped_boxes[c];
                        eb.overlaps(&OrientedBox::new(p, h, l, w))
                    })
                    .collect(),
            };
            for k in 0..n_out {
                let hit = (0..substeps).any(|j| {
                    ped_hit[j] || car_boxes.get(k).is_some_and(|cb| ego[j].overlaps(&cb[j]))
                });
                if hit {
                    bits |= 1 << (3 * a + k);
                }
            }
        }
        bits
    }

    pub fn model_params(&self) -> &Params {
        &self.model_params
    }

    /// The ego's (s, v) after holding action `a` for one model step from (`s`, `v`): one Euler
    /// step ([`advance`]) per simulation step, as the worlds move it. One Euler step over the
    /// whole model step would stop a braking ego up to 0.8 m short of where it stops.
    pub fn ego_advance(&self, s: f64, v: f64, a: usize) -> (f64, f64) {
        self.ego_steps(s, v, a).last().unwrap_or((s, v))
    }

    /// The ego's (s, v) after each simulation step of one model step under action `a`.
    fn ego_steps(&self, s: f64, v: f64, a: usize) -> impl Iterator<Item = (f64, f64)> + use<> {
        self.euler_steps(s, v, self.params.ego_actions[a])
    }

    /// A car's (s, v) after one model step at acceleration `a` from (`s`, `v`), moved as the
    /// worlds move it: one Euler step ([`advance`]) per simulation step. One Euler step of the
    /// model step's length stops a braking car short (by 0.7 m from 4 m/s at -9 m/s²).
    pub fn car_advance(&self, s: f64, v: f64, a: f64) -> (f64, f64) {
        self.euler_steps(s, v, a).last().unwrap_or((s, v))
    }

    /// (s, v) after each simulation step of one model step of [`advance`] at acceleration `a`:
    /// how the ego and the car move within it.
    fn euler_steps(&self, s: f64, v: f64, a: f64) -> impl Iterator<Item = (f64, f64)> + use<> {
        let (dt, vmax) = (self.params.dt, self.params.speed_limit);
        let steps = self.checker.steps_per_model_step(dt) as usize;
        std::iter::successors(Some((s, v)), move |&(s, v)| {
            Some(advance(s, v, a, dt, vmax))
        })
        .skip(1)
        .take(steps)
    }
}

/// The pedestrian's mean speed over one model step of `steps` simulation steps (`params.dt`
/// each) when the standing ego of `scene` starts with acceleration `accel`. The world's
/// pedestrians decide every simulation step, so the step is walked through: each sub-step the
/// pedestrian chooses its speed seeing the ego at its speed then (standing at the first), and
/// may be held at the kerb once the ego approaches fast enough ([`crate::behavior::kerb_wait`]).
fn ped_speed_when_ego_starts(
    map: &Map,
    params: &Params,
    scene: &Scene,
    steps: u32,
    accel: f64,
) -> f64 {
    let mut sc = scene.clone();
    let (s0, dt) = (scene.ego.s, params.dt);
    let mut walked = 0.0;
    for j in 0..steps {
        // Where the world's Euler steps put the ego after j steps from rest.
        let j = f64::from(j);
        sc.ego.speed = accel * j * dt;
        sc.ego.s = s0 + accel * dt * dt * j * (j + 1.0) / 2.0;
        (sc.ego.pos, sc.ego.heading) = map.ego().pose(sc.ego.s);
        let idx = SceneIndex::new(map, &sc);
        let v = pedestrian_speed(map, params, &sc, &idx, 0);
        walked += v * dt;
        let p = &mut sc.pedestrians[0];
        if let Some(on) = p.on.as_mut() {
            on.s += on.dir * v * dt;
            p.pos = map.crossings[on.crossing].path.to_world(on.s, on.t).0;
        }
    }
    walked / (f64::from(steps) * dt)
}

/// The continuous scene of a grid state (the pedestrian on its crossing's centre line).
pub fn scene_of(map: &Map, grid: &Grid, d: &GridState) -> Scene {
    let s = grid.ego_s.value(d.ego_s);
    let (pos, heading) = map.ego().pose(s);
    let ego = EgoState {
        s,
        speed: grid.speed.value(d.ego_v),
        pos,
        heading,
    };
    let cars = d
        .car
        .map(|(slot, is, iv)| {
            let r = map.car_routes[slot];
            let s = grid.car_s[slot].value(is);
            let (pos, heading) = map.routes[r].pose(s);
            Car {
                id: 1,
                pos,
                heading,
                speed: grid.speed.value(iv),
                route: Some((r, s)),
            }
        })
        .into_iter()
        .collect();
    let pedestrians = d
        .ped
        .map(|(k, dir, is)| {
            let s = grid.ped_s[2 * k + dir].value(is);
            let (pos, h) = map.crossings[k].path.to_world(s, 0.0);
            let sign = if dir == 0 { 1.0 } else { -1.0 };
            let heading = if dir == 0 {
                h
            } else {
                wrap_angle(h + std::f64::consts::PI)
            };
            Pedestrian {
                id: 2,
                pos,
                heading,
                speed: 0.0,
                on: Some(OnCrossing {
                    crossing: k,
                    s,
                    t: 0.0,
                    dir: sign,
                }),
            }
        })
        .into_iter()
        .collect();
    Scene {
        step: 0,
        ego,
        cars,
        pedestrians,
        obstacles: vec![],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_points_match_the_moments() {
        let m0: f64 = NOISE_POINTS.iter().map(|(_, w)| w).sum();
        let m2: f64 = NOISE_POINTS.iter().map(|(z, w)| w * z * z).sum();
        let m4: f64 = NOISE_POINTS.iter().map(|(z, w)| w * z.powi(4)).sum();
        assert!((m0 - 1.0).abs() < 1e-12 && (m2 - 1.0).abs() < 1e-12 && (m4 - 3.0).abs() < 1e-12);
    }
}
