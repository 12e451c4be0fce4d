//! A model-based baseline (issue 7 §5; the paper's "standard particle filters could have been
//! used"): one Bernoulli particle filter per entity, with the mirror's own motion and sensor
//! models, behind the same [`BeliefUpdater`] trait.
//!
//! Each track holds an existence probability r and N weighted particles:
//! - **cars**: (route, arc length s, speed v) on the map's car routes; motion: constant speed
//!   plus the mirror's Gaussian acceleration noise (σ = 2 m/s²), clamped to [0, 10] m/s, the
//!   mirror's Euler step; a particle that leaves the window dies;
//! - **pedestrians**: (crossing, s, lateral t, direction, v): constant speed plus a small
//!   random walk, clamped to [0, 2] m/s; leaving the crossing kills the particle.
//!
//! Sensor model (the scenario's settings): a particle whose centre the ego cannot see (the
//! sensor's own ray test against the buildings) explains a missing detection with probability
//! 1, a visible one with the miss rate; a detection has likelihood
//! (1 − miss)·visible·N(pos; σ_pos(d))·N(speed; σ_vel(d))·N(heading; 0.15 rad) (the sensor does not
//! noise headings; the 0.15 rad absorbs the route geometry), against a false-positive density
//! κ (the phantom rate spread uniformly over the car routes or crossings, speeds U[0, 2]).
//! r follows the Bernoulli filter: predict r ← r·survival (+ birth), update
//! r ← r·L̄ / (r·L̄ + (1 − r)·L₀) with L₀ = 1 without a detection and κ with one.
//!
//! Tracks: one per detected id, born from its first detection (particles on the routes or the
//! crossing matching the detection; prior probability [`ParticleConfig::p_new_real`] that a new
//! id is real), dropped once its r falls below the threshold while undetected; plus one
//! *hidden* car track per approach (car routes grouped by their first lane) and one hidden
//! pedestrian track per crossing, which start from a uniform prior (r = `hidden_prior`) and get
//! births at the window's entry / crossing ends at the training data's appearance rate, and
//! are only ever told "not detected", so their mass lives where the ego cannot see.
//! The belief's K hypotheses per track are particles picked deterministically at the K
//! weight quantiles (k + ½)/K. Systematic resampling every step, seeded from the episode seed
//! ([`Stream::Belief`]): the filter is deterministic given its seed and observations.

#![allow(clippy::needless_range_loop)] // index loops over parallel arrays read best here

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::{Belief, BeliefUpdater, PRESENCE_THRESHOLD, Track};
use crate::geometry::{Vec2, wrap_angle};
use crate::map::{CrossingId, Map, RouteId};
use crate::scenario::SensorSpec;
use crate::scene::{Car, EgoState, EntityId, OnCrossing, Pedestrian, Scene};
use crate::seed::{Stream, rng};
use crate::sensor::{PHANTOM_MAX_SPEED, ego_front, line_of_sight};

/// Ids of the hidden tracks (cars, then pedestrians).
pub const HIDDEN_CAR_ID: EntityId = super::HIDDEN_ID_BASE + 200_000_000;
pub const HIDDEN_PED_ID: EntityId = super::HIDDEN_ID_BASE + 250_000_000;

#[derive(Debug, Clone, PartialEq)]
pub struct ParticleConfig {
    pub particles: usize,
    pub hypotheses: usize,
    /// Appearance probability per step of a car (split over the approaches by route count) and
    /// of a pedestrian (split over the crossings).
    pub birth: f64,
    /// Prior probability that a new id is a real road user rather than a phantom.
    pub p_new_real: f64,
    /// Initial existence probability of each hidden track.
    pub hidden_prior: f64,
    pub car_accel_sigma: f64,
    pub ped_accel_sigma: f64,
    pub heading_sigma: f64,
    pub dt: f64,
    pub speed_limit: f64,
    pub threshold: f64,
}

impl Default for ParticleConfig {
    fn default() -> Self {
        ParticleConfig {
            particles: 128,
            hypotheses: 5,
            birth: 0.05,
            p_new_real: 0.05,
            hidden_prior: 0.5,
            car_accel_sigma: 2.0,
            ped_accel_sigma: 0.5,
            heading_sigma: 0.15,
            dt: 0.1,
            speed_limit: 10.0,
            threshold: PRESENCE_THRESHOLD,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Particle {
    Car {
        route: RouteId,
        s: f64,
        v: f64,
    },
    Ped {
        crossing: CrossingId,
        s: f64,
        t: f64,
        dir: f64,
        v: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hidden {
    /// Car routes of one approach (indices into `Map::car_routes`' groups).
    Approach(usize),
    Crossing(CrossingId),
}

#[derive(Debug, Clone)]
struct PfTrack {
    id: EntityId,
    is_car: bool,
    hidden: Option<Hidden>,
    r: f64,
    particles: Vec<Particle>,
    weights: Vec<f64>,
    observed: bool,
    /// The route the car's turn signal showed at its last detection.
    signalled: Option<RouteId>,
}

/// A detection as the filter sees it.
#[derive(Debug, Clone, Copy)]
struct Meas {
    pos: Vec2,
    heading: f64,
    speed: f64,
    /// A car's route, when its turn signal tells it (see `sensor`).
    route: Option<(RouteId, f64)>,
}

pub struct ParticleUpdater {
    cfg: ParticleConfig,
    sensor: SensorSpec,
    rng: ChaCha8Rng,
    tracks: Vec<PfTrack>,
    started: bool,
    belief: Belief,
    /// Car routes grouped by approach (first lane).
    approaches: Vec<Vec<RouteId>>,
    scratch: Vec<Particle>,
}

fn gauss(x: f64, sigma: f64) -> f64 {
    let s = sigma.max(1e-3);
    (-(x * x) / (2.0 * s * s)).exp() / (s * (2.0 * std::f64::consts::PI).sqrt())
}

/// Likelihood of a measured speed: the sensor reports negative noisy speeds as 0, so a 0 has
/// the probability mass Φ(−v/σ).
fn speed_lik(measured: f64, v: f64, sigma: f64) -> f64 {
    if measured <= 0.0 {
        // Φ(−v/σ) via the complementary error function's logistic approximation.
        let z = -v / sigma.max(1e-3);
        1.0 / (1.0 + (-1.702 * z).exp()) / sigma.max(1e-3)
    } else {
        gauss(measured - v, sigma)
    }
}

impl ParticleUpdater {
    pub fn new(cfg: ParticleConfig, sensor: SensorSpec) -> Self {
        ParticleUpdater {
            cfg,
            sensor,
            rng: rng(0, Stream::Belief),
            tracks: Vec::new(),
            started: false,
            belief: Belief::empty(),
            approaches: Vec::new(),
            scratch: Vec::new(),
        }
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    fn pos_sigma(&self, d: f64) -> f64 {
        (self.sensor.pos_sigma.0 + self.sensor.pos_sigma.1 * d).max(0.05)
    }

    fn vel_sigma(&self, d: f64) -> f64 {
        (self.sensor.vel_sigma.0 + self.sensor.vel_sigma.1 * d).max(0.05)
    }

    fn pose(map: &Map, p: &Particle) -> (Vec2, f64, f64) {
        match *p {
            Particle::Car { route, s, v } => {
                let (pos, h) = map.routes[route].pose(s);
                (pos, h, v)
            }
            Particle::Ped {
                crossing,
                s,
                t,
                dir,
                v,
            } => {
                let (pos, h) = map.crossings[crossing].path.to_world(s, t);
                let h = if dir >= 0.0 {
                    h
                } else {
                    wrap_angle(h + std::f64::consts::PI)
                };
                (pos, h, v)
            }
        }
    }

    /// Moves a particle one step; false if it left the window or its crossing.
    fn propagate(&mut self, map: &Map, p: &mut Particle) -> bool {
        let dt = self.cfg.dt;
        match p {
            Particle::Car { route, s, v } => {
                // A stopped car of the mirror holds its brake (no noise) until its rule lets it
                // go: most stopped particles stay stopped.
                let hold = *v <= 0.0 && self.rng.random_bool(0.8);
                let a = if hold {
                    0.0
                } else {
                    self.cfg.car_accel_sigma * self.normal()
                };
                *v = (*v + a * dt).clamp(0.0, self.cfg.speed_limit);
                *s += *v * dt;
                *s <= map.car_exit_s(*route, self.cfg.speed_limit * dt)
            }
            Particle::Ped {
                crossing,
                s,
                dir,
                v,
                ..
            } => {
                let a = self.cfg.ped_accel_sigma * self.normal();
                *v = (*v + a * dt).clamp(0.0, PHANTOM_MAX_SPEED);
                *s += *dir * *v * dt;
                *s >= 0.0 && *s <= map.crossings[*crossing].path.length()
            }
        }
    }

    /// A particle from the prior of a hidden track (`entry`: where new entities appear).
    fn prior_particle(&mut self, map: &Map, h: Hidden, entry: bool) -> Particle {
        match h {
            Hidden::Approach(k) => {
                let n = self.approaches[k].len();
                let route = self.approaches[k][self.rng.random_range(0..n)];
                let r = &map.routes[route];
                if entry {
                    let v = f64::from(self.rng.random_range(4..=7u32));
                    Particle::Car {
                        route,
                        s: r.window_entry_s + self.rng.random_range(0.0..=v * self.cfg.dt),
                        v,
                    }
                } else {
                    Particle::Car {
                        route,
                        s: self.rng.random_range(r.window_entry_s..=r.window_exit_s),
                        v: self.rng.random_range(0.0..=8.0),
                    }
                }
            }
            Hidden::Crossing(c) => {
                let len = map.crossings[c].path.length();
                let half = (map.crossings[c].width / 2.0 - 0.5).max(0.0);
                let dir = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let s = if entry {
                    if dir > 0.0 { 0.0 } else { len }
                } else {
                    self.rng.random_range(0.0..=len)
                };
                Particle::Ped {
                    crossing: c,
                    s,
                    t: self.rng.random_range(-half..=half),
                    dir,
                    v: self.rng.random_range(0.0..=PHANTOM_MAX_SPEED),
                }
            }
        }
    }

    /// Particles around a detection: on every car route compatible with it (or the nearest),
    /// or on its crossing (or the nearest).
    fn particles_from(
        &mut self,
        map: &Map,
        is_car: bool,
        m: Meas,
        sp: f64,
        sv: f64,
    ) -> Vec<Particle> {
        let n = self.cfg.particles;
        let mut out = Vec::with_capacity(n);
        if is_car {
            let mut hyps = Vec::new();
            match m.route {
                Some((route, s)) => hyps.push(crate::map::RouteMatch { route, s, t: 0.0 }),
                None => map.match_car_routes(m.pos, m.heading, &mut hyps),
            }
            if hyps.is_empty() {
                // The nearest route, by lateral distance and heading.
                let mut best: Option<(f64, RouteId, f64)> = None;
                for &r in &map.car_routes {
                    let f = map.routes[r].path.project(m.pos);
                    let dh = wrap_angle(m.heading - map.routes[r].path.heading_at(f.s)).abs();
                    let cost = f.t.abs() + 5.0 * dh;
                    if best.is_none_or(|b| cost < b.0) {
                        best = Some((cost, r, f.s));
                    }
                }
                if let Some((_, route, s)) = best {
                    hyps.push(crate::map::RouteMatch { route, s, t: 0.0 });
                }
            }
            if hyps.is_empty() {
                return out;
            }
            for i in 0..n {
                let h = hyps[i % hyps.len()];
                let s = h.s + sp * self.normal();
                let v = (m.speed + sv * self.normal()).clamp(0.0, self.cfg.speed_limit);
                out.push(Particle::Car {
                    route: h.route,
                    s,
                    v,
                });
            }
        } else {
            let on = map
                .match_crossing(m.pos, m.heading)
                .map(|c| (c.crossing, c.s, c.t, c.dir));
            let on = on.or_else(|| {
                let mut best: Option<(f64, (CrossingId, f64, f64, f64))> = None;
                for (k, c) in map.crossings.iter().enumerate() {
                    let f = c.path.project(m.pos);
                    if best.is_none_or(|b| f.t.abs() < b.0) {
                        let along = crate::geometry::unit(c.path.heading_at(f.s))
                            .dot(&crate::geometry::unit(m.heading));
                        best = Some((
                            f.t.abs(),
                            (k, f.s, f.t, if along >= 0.0 { 1.0 } else { -1.0 }),
                        ));
                    }
                }
                best.map(|b| b.1)
            });
            let Some((crossing, s0, t0, dir)) = on else {
                return out;
            };
            let len = map.crossings[crossing].path.length();
            for _ in 0..n {
                out.push(Particle::Ped {
                    crossing,
                    s: (s0 + sp * self.normal()).clamp(0.0, len),
                    t: t0 + sp * self.normal(),
                    dir,
                    v: (m.speed + sv * self.normal()).clamp(0.0, PHANTOM_MAX_SPEED),
                });
            }
        }
        out
    }

    /// False-positive density of a detection (per m² per m/s per rad).
    fn clutter_density(&self, map: &Map, is_car: bool) -> f64 {
        let fp = self.sensor.false_positive_rate.max(1e-6);
        let area = if is_car {
            map.car_routes
                .iter()
                .map(|&r| {
                    let route = &map.routes[r];
                    (route.window_exit_s - route.window_entry_s) * 3.0
                })
                .sum::<f64>()
        } else {
            map.crossings
                .iter()
                .map(|c| c.path.length() * c.width)
                .sum::<f64>()
        };
        fp / (area.max(1.0) * PHANTOM_MAX_SPEED * 2.0 * std::f64::consts::PI)
    }

    fn start(&mut self, map: &Map) {
        self.started = true;
        let mut groups: Vec<(usize, Vec<RouteId>)> = Vec::new();
        for &r in &map.car_routes {
            let first = map.routes[r].lanes[0];
            match groups.iter_mut().find(|g| g.0 == first) {
                Some(g) => g.1.push(r),
                None => groups.push((first, vec![r])),
            }
        }
        self.approaches = groups.into_iter().map(|g| g.1).collect();
        let n = self.cfg.particles;
        let hidden: Vec<(EntityId, bool, Hidden)> = (0..self.approaches.len())
            .map(|k| (HIDDEN_CAR_ID + k as u32, true, Hidden::Approach(k)))
            .chain(
                (0..map.crossings.len())
                    .map(|c| (HIDDEN_PED_ID + c as u32, false, Hidden::Crossing(c))),
            )
            .collect();
        for (id, is_car, h) in hidden {
            let particles = (0..n).map(|_| self.prior_particle(map, h, false)).collect();
            self.tracks.push(PfTrack {
                id,
                is_car,
                hidden: Some(h),
                r: self.cfg.hidden_prior,
                particles,
                weights: vec![1.0 / n as f64; n],
                observed: false,
                signalled: None,
            });
        }
    }

    /// Systematic resampling to `n` particles.
    fn resample(&mut self, ti: usize) {
        let n = self.cfg.particles;
        let u0: f64 = self.rng.random_range(0.0..1.0);
        let t = &mut self.tracks[ti];
        let total: f64 = t.weights.iter().sum();
        if total.is_nan() || total <= 0.0 || t.particles.is_empty() {
            return;
        }
        self.scratch.clear();
        let mut c = t.weights[0] / total;
        let mut i = 0;
        for k in 0..n {
            let u = (u0 + k as f64) / n as f64;
            while u > c && i + 1 < t.particles.len() {
                i += 1;
                c += t.weights[i] / total;
            }
            self.scratch.push(t.particles[i]);
        }
        std::mem::swap(&mut t.particles, &mut self.scratch);
        t.weights.clear();
        t.weights.resize(n, 1.0 / n as f64);
    }

    fn step_track(
        &mut self,
        map: &Map,
        ego: &EgoState,
        scene: &Scene,
        ti: usize,
        meas: Option<Meas>,
    ) {
        let front = ego_front(map, ego);
        // Predict.
        let mut parts = std::mem::take(&mut self.tracks[ti].particles);
        let mut weights = std::mem::take(&mut self.tracks[ti].weights);
        let mut alive = 0.0;
        let mut total = 0.0;
        for (p, w) in parts.iter_mut().zip(weights.iter_mut()) {
            total += *w;
            if self.propagate(map, p) {
                alive += *w;
            } else {
                *w = 0.0;
            }
        }
        let (is_car, hidden) = (self.tracks[ti].is_car, self.tracks[ti].hidden);
        let mut r = self.tracks[ti].r * if total > 0.0 { alive / total } else { 0.0 };
        if let Some(h) = hidden {
            let share = match h {
                Hidden::Approach(k) => {
                    self.approaches[k].len() as f64 / map.car_routes.len().max(1) as f64
                }
                Hidden::Crossing(_) => 1.0 / map.crossings.len().max(1) as f64,
            };
            let b = self.cfg.birth * share;
            let r_new = r + (1.0 - r) * b;
            let beta = if r_new > 0.0 {
                (1.0 - r) * b / r_new
            } else {
                0.0
            };
            let nb = (self.cfg.particles / 8).max(1);
            let scale = if alive > 0.0 {
                (1.0 - beta) / alive
            } else {
                0.0
            };
            let beta = if alive > 0.0 { beta } else { 1.0 };
            for w in weights.iter_mut() {
                *w *= scale;
            }
            for _ in 0..nb {
                let p = self.prior_particle(map, h, true);
                parts.push(p);
                weights.push(beta / nb as f64);
            }
            r = r_new;
        }
        // Update.
        let fnr = self.sensor.false_negative_rate;
        let mut lbar = 0.0;
        let mut wsum = 0.0;
        match meas {
            None => {
                for (p, w) in parts.iter().zip(weights.iter_mut()) {
                    if *w == 0.0 {
                        continue;
                    }
                    wsum += *w;
                    let (pos, _, _) = Self::pose(map, p);
                    let l = if line_of_sight(front, pos, &scene.obstacles) {
                        fnr
                    } else {
                        1.0
                    };
                    *w *= l;
                    lbar += *w;
                }
                let lbar = if wsum > 0.0 { lbar / wsum } else { 0.0 };
                r = r * lbar / (r * lbar + (1.0 - r)).max(1e-300);
            }
            Some(m) => {
                let d = (m.pos - front).norm();
                let (sp, sv) = (self.pos_sigma(d), self.vel_sigma(d));
                let lik = |p: &Particle| {
                    let (pos, h, v) = Self::pose(map, p);
                    if !line_of_sight(front, pos, &scene.obstacles) {
                        return 0.0;
                    }
                    if let (Some((r, _)), Particle::Car { route, .. }) = (m.route, p)
                        && r != *route
                    {
                        return 0.0; // the turn signal rules this route out
                    }
                    let e = m.pos - pos;
                    (1.0 - fnr)
                        * gauss(e.x, sp)
                        * gauss(e.y, sp)
                        * speed_lik(m.speed, v, sv)
                        * gauss(wrap_angle(m.heading - h), self.cfg.heading_sigma)
                };
                for (p, w) in parts.iter().zip(weights.iter_mut()) {
                    if *w == 0.0 {
                        continue;
                    }
                    wsum += *w;
                    *w *= lik(p);
                    lbar += *w;
                }
                let kappa = self.clutter_density(map, is_car);
                let lb = if wsum > 0.0 { lbar / wsum } else { 0.0 };
                if lb < 1e-12 * kappa {
                    // The detection is far from every particle: restart from it, with the
                    // expected likelihood of a detection of a real road user at its position.
                    parts = self.particles_from(map, is_car, m, sp, sv);
                    weights = vec![1.0; parts.len()];
                    // A real road user is where the ego can see it: the share of the new
                    // particles in sight.
                    let visible = parts
                        .iter()
                        .filter(|p| line_of_sight(front, Self::pose(map, p).0, &scene.obstacles))
                        .count() as f64
                        / parts.len().max(1) as f64;
                    let l_real = visible * (1.0 - fnr)
                        / (4.0 * std::f64::consts::PI * sp * sp)
                        / (2.0 * std::f64::consts::PI.sqrt() * sv)
                        / (2.0 * std::f64::consts::PI.sqrt() * self.cfg.heading_sigma);
                    let prior = r.max(self.cfg.p_new_real);
                    r = prior * l_real / (prior * l_real + (1.0 - prior) * kappa);
                } else {
                    r = r * lb / (r * lb + (1.0 - r) * kappa);
                }
            }
        }
        let t = &mut self.tracks[ti];
        t.particles = parts;
        t.weights = weights;
        t.r = if r.is_finite() {
            r.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let total: f64 = t.weights.iter().sum();
        if total.is_nan() || total <= 0.0 || t.particles.is_empty() {
            // Nothing left: a hidden track restarts from its prior with r = 0.
            t.r = 0.0;
            if let Some(h) = hidden {
                let n = self.cfg.particles;
                let ps: Vec<Particle> =
                    (0..n).map(|_| self.prior_particle(map, h, false)).collect();
                let t = &mut self.tracks[ti];
                t.particles = ps;
                t.weights = vec![1.0 / n as f64; n];
            }
            return;
        }
        self.resample(ti);
    }

    fn hypotheses(&self, map: &Map, t: &PfTrack) -> (Vec<Option<Car>>, Vec<Option<Pedestrian>>) {
        let k = self.cfg.hypotheses.max(1);
        let total: f64 = t.weights.iter().sum();
        let mut cars = Vec::new();
        let mut peds = Vec::new();
        if total.is_nan() || total <= 0.0 {
            return (cars, peds);
        }
        let mut c = 0.0;
        let mut i = 0;
        for j in 0..k {
            let u = (j as f64 + 0.5) / k as f64 * total;
            while c + t.weights[i] < u && i + 1 < t.particles.len() {
                c += t.weights[i];
                i += 1;
            }
            let p = &t.particles[i];
            let (pos, heading, speed) = Self::pose(map, p);
            match *p {
                Particle::Car { route, s, .. } => cars.push(Some(Car {
                    id: t.id,
                    pos,
                    heading,
                    speed,
                    route: t.signalled.filter(|&r| r == route).map(|r| (r, s)),
                })),
                Particle::Ped {
                    crossing,
                    s,
                    t: lat,
                    dir,
                    ..
                } => peds.push(Some(Pedestrian {
                    id: t.id,
                    pos,
                    heading,
                    speed,
                    on: Some(OnCrossing {
                        crossing,
                        s,
                        t: lat,
                        dir,
                    }),
                })),
            }
        }
        (cars, peds)
    }
}

impl BeliefUpdater for ParticleUpdater {
    fn name(&self) -> &'static str {
        "particle"
    }

    fn reset(&mut self, seed: u64) {
        self.rng = rng(seed, Stream::Belief);
        self.tracks.clear();
        self.started = false;
        self.belief = Belief::empty();
    }

    fn update(&mut self, map: &Map, observation: &crate::sensor::Observation) {
        let scene = &observation.scene;
        if !self.started {
            self.start(map);
        }
        for t in &mut self.tracks {
            t.observed = false;
        }
        let dets: Vec<(EntityId, bool, Meas)> = scene
            .cars
            .iter()
            .map(|c| {
                (
                    c.id,
                    true,
                    Meas {
                        pos: c.pos,
                        heading: c.heading,
                        speed: c.speed,
                        route: c.route,
                    },
                )
            })
            .chain(scene.pedestrians.iter().map(|p| {
                (
                    p.id,
                    false,
                    Meas {
                        pos: p.pos,
                        heading: p.heading,
                        speed: p.speed,
                        route: None,
                    },
                )
            }))
            .collect();
        let mut meas: Vec<Option<Meas>> = vec![None; self.tracks.len()];
        for (id, is_car, m) in dets {
            match self
                .tracks
                .iter()
                .position(|t| t.id == id && t.is_car == is_car && t.hidden.is_none())
            {
                Some(i) => {
                    meas[i] = Some(m);
                    self.tracks[i].observed = true;
                    self.tracks[i].signalled = m.route.map(|r| r.0);
                }
                None => {
                    // A new id: an empty track whose first update restarts from the detection.
                    self.tracks.push(PfTrack {
                        id,
                        is_car,
                        hidden: None,
                        r: self.cfg.p_new_real,
                        particles: Vec::new(),
                        weights: Vec::new(),
                        observed: true,
                        signalled: m.route.map(|r| r.0),
                    });
                    meas.push(Some(m));
                }
            }
        }
        for ti in 0..self.tracks.len() {
            self.step_track(map, &scene.ego, scene, ti, meas[ti]);
        }
        let thr = self.cfg.threshold;
        self.tracks
            .retain(|t| t.hidden.is_some() || t.observed || t.r > thr);
        let mut cars = Vec::new();
        let mut peds = Vec::new();
        for t in &self.tracks {
            let (ch, ph) = self.hypotheses(map, t);
            if t.is_car {
                cars.push(Track {
                    id: t.id,
                    presence: t.r,
                    hyps: ch,
                    observed: t.observed,
                });
            } else {
                peds.push(Track {
                    id: t.id,
                    presence: t.r,
                    hyps: ph,
                    observed: t.observed,
                });
            }
        }
        self.belief = Belief::from_tracks(
            map,
            scene.step,
            scene.ego,
            scene.obstacles.clone(),
            cars,
            peds,
            thr,
        );
    }

    fn belief(&self) -> &Belief {
        &self.belief
    }
}
