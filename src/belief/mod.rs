//! Belief updaters: what the controller believes about the scene, updated from the sensor's
//! observations. Policies act on the belief, never on the ground truth.
//!
//! A [`Belief`] holds, per tracked entity, K hypotheses of its state (K = 5 for the ensemble of
//! RNNs, K resampled particles for the particle filter, 1 for the pass-through) and a
//! probability of presence. A hypothesis may itself say "absent" (an ensemble member whose
//! presence output is below the threshold, as the original). Scene-based policies act on
//! [`Belief::most_likely`]: the mean of the present hypotheses of every entity whose presence
//! exceeds the threshold. QMDP consumers average over the hypotheses ([`Belief::cars`],
//! [`Belief::pedestrians`], `PsTable::ps_belief`).
//!
//! Updaters:
//! - [`PreviousObservation`]: the latest observation (the original's
//!   `PreviousObservationUpdater`, the paper's "no updater" rows).
//! - [`ensemble::EnsembleUpdater`]: five LSTMs per entity kind, per-entity trackers (§7 of the
//!   original-implementation notes).
//! - [`particle::ParticleUpdater`]: a model-based particle filter per entity.

pub mod dataset;
pub mod encode;
pub mod ensemble;
pub mod particle;
pub mod tracking;
pub mod train;

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::geometry::{Vec2, v2};
use crate::map::Map;
use crate::scenario::SensorSpec;
use crate::scene::{Car, EgoState, EntityId, Obstacle, OnCrossing, Pedestrian, Scene};
use crate::sensor::Observation;

/// Presence probability above which an entity (or one ensemble member's hypothesis) counts as
/// present (the original's `pres_threshold`).
pub const PRESENCE_THRESHOLD: f64 = 0.3;

/// Ids from here on are the updaters' hidden tracks: priors over road users the sensor has
/// never detected (behind a building, on an approach out of sight).
pub const HIDDEN_ID_BASE: EntityId = 4_000_000_000;

/// Whether `id` is a hidden track's rather than a detected road user's.
pub fn is_hidden(id: EntityId) -> bool {
    id >= HIDDEN_ID_BASE
}

/// One tracked entity: K hypotheses of its state and a probability of presence.
#[derive(Debug, Clone, PartialEq)]
pub struct Track<T> {
    pub id: EntityId,
    /// Probability that the entity exists inside the window.
    pub presence: f64,
    /// The hypotheses; `None` is a hypothesis that the entity is absent.
    pub hyps: Vec<Option<T>>,
    /// Whether the entity was detected at the current step.
    pub observed: bool,
}

impl<T> Track<T> {
    /// Whether the track enters the belief's scenes (presence above the threshold).
    pub fn reported(&self, threshold: f64) -> bool {
        self.presence > threshold && self.hyps.iter().any(Option::is_some)
    }

    /// Hypothesis `k` of a track of fewer hypotheses repeats its hypotheses cyclically.
    pub fn hyp(&self, k: usize) -> Option<&T> {
        if self.hyps.is_empty() {
            None
        } else {
            self.hyps[k % self.hyps.len()].as_ref()
        }
    }
}

/// The controller's belief.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    scene: Scene,
    cars: Vec<Track<Car>>,
    pedestrians: Vec<Track<Pedestrian>>,
    threshold: f64,
    ped_sigma: (f64, f64),
    /// Per crossing, how long (s) the ego has held its kerb pedestrians (empty: unknown).
    ego_holds: Vec<f64>,
    /// Per crossing, how long (s) cars standing on it have held them (empty: unknown).
    car_holds: Vec<f64>,
    /// The shield's view beside a belief that an updater formed ([`Belief::grounding`]).
    grounding: Option<Box<Belief>>,
}

fn mean_heading(hs: impl Iterator<Item = f64>) -> f64 {
    let (mut c, mut s) = (0.0, 0.0);
    for h in hs {
        c += h.cos();
        s += h.sin();
    }
    s.atan2(c)
}

/// The mean pose of a set of car hypotheses (route unknown).
pub fn mean_car(id: EntityId, hyps: &[&Car]) -> Car {
    let n = hyps.len() as f64;
    let pos = hyps.iter().fold(Vec2::zeros(), |a, c| a + c.pos) / n;
    Car {
        id,
        pos,
        heading: mean_heading(hyps.iter().map(|c| c.heading)),
        speed: hyps.iter().map(|c| c.speed).sum::<f64>() / n,
        route: None,
    }
}

/// The mean pose of a set of pedestrian hypotheses, re-matched to the crossings.
pub fn mean_pedestrian(map: &Map, id: EntityId, hyps: &[&Pedestrian]) -> Pedestrian {
    let n = hyps.len() as f64;
    let pos = hyps.iter().fold(Vec2::zeros(), |a, p| a + p.pos) / n;
    let heading = mean_heading(hyps.iter().map(|p| p.heading));
    let on = map.match_crossing(pos, heading).map(|m| OnCrossing {
        crossing: m.crossing,
        s: m.s,
        t: m.t,
        dir: m.dir,
    });
    Pedestrian {
        id,
        pos,
        heading,
        speed: hyps.iter().map(|p| p.speed).sum::<f64>() / n,
        on,
    }
}

impl Belief {
    /// A certain belief: every road user of `scene` with one hypothesis and presence 1.
    pub fn new(scene: Scene) -> Self {
        let cars = scene
            .cars
            .iter()
            .map(|c| Track {
                id: c.id,
                presence: 1.0,
                hyps: vec![Some(*c)],
                observed: true,
            })
            .collect();
        let pedestrians = scene
            .pedestrians
            .iter()
            .map(|p| Track {
                id: p.id,
                presence: 1.0,
                hyps: vec![Some(*p)],
                observed: true,
            })
            .collect();
        Belief {
            scene,
            cars,
            pedestrians,
            threshold: PRESENCE_THRESHOLD,
            ped_sigma: (0.0, 0.0),
            ego_holds: Vec::new(),
            car_holds: Vec::new(),
            grounding: None,
        }
    }

    /// A belief from tracks; the most likely scene is the mean of the present hypotheses of the
    /// tracks whose presence exceeds `threshold`.
    pub fn from_tracks(
        map: &Map,
        step: u32,
        ego: EgoState,
        obstacles: Vec<Obstacle>,
        cars: Vec<Track<Car>>,
        pedestrians: Vec<Track<Pedestrian>>,
        threshold: f64,
    ) -> Self {
        let mut scene = Scene {
            step,
            ego,
            cars: Vec::new(),
            pedestrians: Vec::new(),
            obstacles,
        };
        for t in cars.iter().filter(|t| t.reported(threshold)) {
            let hs: Vec<&Car> = t.hyps.iter().flatten().collect();
            scene.cars.push(mean_car(t.id, &hs));
        }
        for t in pedestrians.iter().filter(|t| t.reported(threshold)) {
            let hs: Vec<&Pedestrian> = t.hyps.iter().flatten().collect();
            scene.pedestrians.push(mean_pedestrian(map, t.id, &hs));
        }
        Belief {
            scene,
            cars,
            pedestrians,
            threshold,
            ped_sigma: (0.0, 0.0),
            ego_holds: Vec::new(),
            car_holds: Vec::new(),
            grounding: None,
        }
    }

    /// This belief with other tracks: the same step, ego, obstacles, presence threshold, noise
    /// and holds; no grounding.
    pub fn retracked(
        &self,
        map: &Map,
        cars: Vec<Track<Car>>,
        pedestrians: Vec<Track<Pedestrian>>,
    ) -> Self {
        let s = &self.scene;
        Belief {
            ped_sigma: self.ped_sigma,
            ego_holds: self.ego_holds.clone(),
            car_holds: self.car_holds.clone(),
            ..Belief::from_tracks(
                map,
                s.step,
                s.ego,
                s.obstacles.clone(),
                cars,
                pedestrians,
                self.threshold,
            )
        }
    }

    /// A belief with no road user and the ego at the origin (before the first update).
    pub fn empty() -> Self {
        Belief::new(Scene {
            step: 0,
            ego: EgoState {
                s: 0.0,
                speed: 0.0,
                pos: v2(0.0, 0.0),
                heading: 0.0,
            },
            cars: vec![],
            pedestrians: vec![],
            obstacles: vec![],
        })
    }

    /// The belief with its pedestrian hypotheses as uncertain as a sensor whose position
    /// noise has σ = `base + per_m·d` at range d: see [`Belief::ped_margin`].
    pub fn with_ped_noise(mut self, sigma: (f64, f64)) -> Self {
        self.ped_sigma = sigma;
        self
    }

    pub fn ped_noise(&self) -> (f64, f64) {
        self.ped_sigma
    }

    /// The belief with the shield's view beside it ([`Belief::grounding`]).
    pub fn with_grounding(mut self, observed: Belief) -> Self {
        self.grounding = Some(Box::new(observed));
        self
    }

    /// The shield's view of a belief an updater formed ([`Grounded`]): the step's detections
    /// where the sensor put them, with the sensor's noise margin, and the updater's tracks of
    /// the road users not detected at this step (occluded, missed, hidden). The shield
    /// evaluates this view instead of the updater's belief
    /// ([`crate::checker::PsTable::safety_belief`]): an updater adds what the sensor does not
    /// see, but cannot move a detected road user or fade it out (docs/belief.md, "Grounding").
    pub fn grounding(&self) -> Option<&Belief> {
        self.grounding.as_deref()
    }

    /// The belief knowing, per crossing, how long (s) the ego has held that crossing's kerb
    /// pedestrians ([`crate::behavior::ego_holds_kerb`]); see [`Belief::shield_pedestrian`].
    pub fn with_ego_holds(mut self, holds: Vec<f64>) -> Self {
        self.ego_holds = holds;
        self
    }

    /// The belief knowing, per crossing, how long (s) cars standing on it over the sensor's
    /// noise ([`Belief::kerb_holders`]) have held its kerb pedestrians.
    pub fn with_car_holds(mut self, holds: Vec<f64>) -> Self {
        self.car_holds = holds;
        self
    }

    /// [`PED_MARGIN_SIGMAS`] σ of the sensor's position noise at pedestrian `p`'s range from
    /// the ego's front: how far along its crossing it may truly be from where the belief puts
    /// it, either way (0 for a belief that carries its uncertainty in its hypotheses, or a
    /// perfect sensor); [`RECALLED_PED_MARGIN_SIGMAS`] σ for a pedestrian not detected at this
    /// step (one the recall put back from an earlier observation).
    pub fn ped_margin(&self, map: &Map, p: &Pedestrian) -> f64 {
        let m = self.noise_margin(map, p.pos);
        let recalled = self.pedestrians.iter().any(|t| t.id == p.id && !t.observed);
        if recalled {
            m * RECALLED_PED_MARGIN_SIGMAS / PED_MARGIN_SIGMAS
        } else {
            m
        }
    }

    /// Where the shield evaluates a car (it takes the worst of them). A car observed standing
    /// (at most [`STANDING_SPEED`]) stands at a stop point of its route: both worlds' cars stand
    /// nowhere else, a queued car aside. With stop points within the sensor's noise margin
    /// (2 σ) it is evaluated standing at each of them, not at the noisy position: a car just
    /// past the ego's wait point no longer waits for the ego and one at it does, so
    /// interpolating the observation between the two nodes weighs the noise either as a
    /// collision (and the ego waits for the car that waits for it) or as a car that waits
    /// (and the ego goes in front of one that will not; docs/checker.md, "Version 12").
    /// Otherwise, without noise, or moving: as observed.
    pub fn shield_cars(&self, map: &Map, params: &crate::params::Params, car: &Car) -> Vec<Car> {
        let as_seen = vec![*car];
        let Some((r, s)) = car.route else {
            return as_seen;
        };
        let band = self.noise_margin(map, car.pos);
        if band == 0.0 || car.speed > STANDING_SPEED {
            return as_seen;
        }
        let near: Vec<Car> = crate::behavior::car_stop_points(map, r, params.car.stop_margin)
            .into_iter()
            .filter(|&p| (p - s).abs() <= band)
            .map(|p| {
                let (pos, heading) = map.routes[r].pose(p);
                Car {
                    pos,
                    heading,
                    speed: 0.0,
                    route: Some((r, p)),
                    ..*car
                }
            })
            .collect();
        if near.is_empty() { as_seen } else { near }
    }

    /// [`PED_MARGIN_SIGMAS`] σ of the sensor's position noise at `pos`'s range from the ego's
    /// front (0 for a belief without noise).
    fn noise_margin(&self, map: &Map, pos: Vec2) -> f64 {
        let (base, per_m) = self.ped_sigma;
        if base == 0.0 && per_m == 0.0 {
            return 0.0;
        }
        let d = (pos - crate::sensor::ego_front(map, &self.scene.ego)).norm();
        PED_MARGIN_SIGMAS * (base + per_m * d)
    }

    /// The cars of the scene indexed by `idx` (this belief's most likely) that stand on a
    /// crossing over the sensor's noise, and so hold its kerb pedestrians
    /// ([`crate::behavior::KerbHolds`]); no pedestrian marked held.
    pub fn kerb_holders(
        &self,
        map: &Map,
        idx: &crate::behavior::SceneIndex,
    ) -> crate::behavior::KerbHolds {
        crate::behavior::KerbHolds::new(map, idx, |o| self.noise_margin(map, o.pos))
    }

    /// [`Belief::kerb_holders`] with the pedestrian tracks held at their kerb: every
    /// hypothesis on one held crossing and surely before its kerb point
    /// ([`Belief::surely_before_kerb`]).
    pub fn kerb_holds(
        &self,
        map: &Map,
        idx: &crate::behavior::SceneIndex,
    ) -> crate::behavior::KerbHolds {
        let holds = self.kerb_holders(map, idx);
        let held = self
            .pedestrians
            .iter()
            .filter_map(|t| {
                let mut ks = t.hyps.iter().map(|h| {
                    let p = h.as_ref()?;
                    let k = p.on?.crossing;
                    (holds.crossing_held(k) && self.surely_before_kerb(map, p)).then_some(k)
                });
                let first = ks.next()??;
                ks.all(|k| k == Some(first)).then_some((t.id, first))
            })
            .collect();
        holds.with_held(held)
    }

    /// Whether pedestrian `p` is surely before its kerb point, wherever its noise interval
    /// ([`Belief::ped_margin`]) puts it: what lies past the kerb point is within the stretch
    /// that nobody can have reached while the crossing was held (by the ego or by cars:
    /// [`Belief::with_ego_holds`], [`Belief::with_car_holds`]), walking at least
    /// [`PAST_KERB_MIN_SPEED`].
    pub fn surely_before_kerb(&self, map: &Map, p: &Pedestrian) -> bool {
        let Some(on) = p.on else {
            return false;
        };
        let len = map.crossings[on.crossing].path.length();
        let prog = |s: f64| if on.dir >= 0.0 { s } else { len - s };
        let kerb = prog(crate::behavior::kerb_s(map, on.crossing, on.dir));
        prog(on.s) + self.ped_margin(map, p) <= self.walkers_from(kerb, on.crossing) + 1e-9
    }

    /// How long (s) crossing `k`'s kerb pedestrians have surely been held, by the ego or by
    /// cars on the crossing.
    fn hold_time(&self, k: usize) -> f64 {
        let at = |v: &[f64]| v.get(k).copied().unwrap_or(0.0);
        at(&self.ego_holds).max(at(&self.car_holds))
    }

    /// The nearest walking progress on crossing `k` of a pedestrian who stepped past the kerb
    /// point `kerb`: not while the crossing was held, and walking at least
    /// [`PAST_KERB_MIN_SPEED`] since.
    fn walkers_from(&self, kerb: f64, k: usize) -> f64 {
        kerb + PAST_KERB_MIN_SPEED * self.hold_time(k)
    }

    /// [`Belief::walkers_from`] for walkers in direction `dir` among the vehicles of `idx`:
    /// no further than where they stop before a vehicle standing across their way
    /// ([`crate::behavior::walker_stops`]). A walker who stepped out before the hold and was
    /// stopped by it stands there (SUMO e, seed 20261225, episode 4996: a walker stood
    /// mid-road for seconds before a car that waited for it, and was put back at its kerb).
    fn walkers_from_in(
        &self,
        map: &Map,
        idx: &crate::behavior::SceneIndex,
        kerb: f64,
        k: usize,
        dir: f64,
    ) -> f64 {
        crate::behavior::walker_stops(map, idx, k, dir)
            .filter(|&(agent, x)| agent != crate::behavior::Agent::Ego && x >= kerb)
            .fold(self.walkers_from(kerb, k), |m, (_, x)| m.min(x))
    }

    /// The walking directions the shield evaluates pedestrian `p` in (it takes the worst): the
    /// one it was matched with, and the other one too when its heading leaves it open (a
    /// pedestrian stepping sideways on the road: [`crate::map::CrossingMatch::sideways`]).
    pub fn shield_directions(&self, map: &Map, p: &Pedestrian) -> Vec<Pedestrian> {
        let Some(on) = p.on else {
            return vec![*p];
        };
        let open = map
            .match_crossing_within(p.pos, p.heading, self.noise_margin(map, p.pos))
            .is_some_and(|m| m.crossing == on.crossing && m.sideways);
        if !open {
            return vec![*p];
        }
        let other = Pedestrian {
            on: Some(crate::scene::OnCrossing { dir: -on.dir, ..on }),
            ..*p
        };
        vec![*p, other]
    }

    /// Pedestrian `p` as the shield evaluates it: its nominal position, and the arcs of its
    /// crossing (lo, hi, in path arc length) where it may truly be, over which the shield
    /// takes the worst P_S. Those are its noise interval ([`Belief::ped_margin`]) less what
    /// the model rules out:
    /// - short of its kerb point a pedestrian has decided nothing yet; past it, it is one who
    ///   walks, also when observed short of it (its interval then takes both parts);
    /// - one who has stepped past it did so while no vehicle held the crossing, so not within
    ///   the time the ego, or cars standing on the crossing, have held it
    ///   ([`Belief::with_ego_holds`], [`Belief::with_car_holds`]); walking at least
    ///   [`PAST_KERB_MIN_SPEED`] since, it is not within that distance past the kerb point;
    /// - one whom the cars on its crossing hold at the kerb
    ///   ([`crate::behavior::kerb_hold_time`], on `idx`, the index of the most likely scene,
    ///   the cars advanced by the margin of their own noise) is put back along its crossing by
    ///   the distance it walks in that time: it reaches the kerb no sooner. In the decomposed
    ///   pair the car that holds it is absent, and the pedestrian would step onto the road at
    ///   once.
    ///
    /// Where the noise interval lies wholly in a ruled-out stretch, the stretch's ends within
    /// two margins (4 σ) of the observation stand in; when neither is, the noise does not
    /// explain the observation and it stands as seen (SUMO's walkers stop where the model's
    /// walk on: before the ego's front corner, changing stripes at the crossing's end).
    /// Without noise (a perfect sensor, or a belief that carries its uncertainty in its
    /// hypotheses) only the held pedestrian's shift applies.
    pub fn shield_pedestrian(
        &self,
        map: &Map,
        params: &crate::params::Params,
        idx: &crate::behavior::SceneIndex,
        p: &Pedestrian,
    ) -> (Pedestrian, Vec<(f64, f64)>) {
        let Some(on) = p.on else {
            return (*p, Vec::new());
        };
        let margin = self.ped_margin(map, p);
        let len = map.crossings[on.crossing].path.length();
        let dir = on.dir.signum();
        // Walking progress: distance from the crossing's start end in the walking direction.
        let prog = |s: f64| if dir >= 0.0 { s } else { len - s };
        let kerb = prog(crate::behavior::kerb_s(map, on.crossing, on.dir));
        let at = prog(on.s);
        let mut spans: Vec<(f64, f64)> = Vec::with_capacity(2);
        let mut nominal = at;
        if at <= kerb + 1e-9 {
            let hold = crate::behavior::kerb_hold_time(map, params, idx, on.crossing, |o| {
                self.noise_margin(map, o.pos)
            });
            let back = params.pedestrian.v_walk * hold.max(0.0);
            if back > 0.0 {
                nominal = (at - back).max(0.0);
            }
            if margin == 0.0 {
                spans.push((nominal, nominal));
            } else {
                spans.push((
                    (at - margin).max(0.0) - back,
                    (at + margin).min(kerb) - back,
                ));
                // Observed short of its kerb point, it may be a walker just past it, unless
                // the crossing has been held since it could have stepped there.
                let walkers_from = self.walkers_from_in(map, idx, kerb, on.crossing, dir);
                if at + margin > walkers_from {
                    spans.push((walkers_from, at + margin));
                }
            }
        } else if margin == 0.0 {
            spans.push((at, at)); // exact: nothing to rule out
        } else {
            let gap = (kerb, self.walkers_from_in(map, idx, kerb, on.crossing, dir));
            let (lo, hi) = (at - margin, at + margin);
            if gap.1 <= gap.0 {
                spans.push((lo, hi));
            } else {
                if lo <= gap.0 {
                    spans.push((lo, gap.0));
                }
                if hi >= gap.1 {
                    spans.push((lo.max(gap.1), hi));
                }
            }
            let mut explained = true;
            if spans.is_empty() {
                for x in [gap.0, gap.1] {
                    if (x - at).abs() <= 2.0 * margin {
                        spans.push((x, x));
                    }
                }
                if spans.is_empty() {
                    // Farther from both ends than the noise reaches: no noise of a walker the
                    // model allows, but a walker that stopped where the model's walk on.
                    spans.push((lo, hi));
                    explained = false;
                }
            }
            if at < gap.1 && explained {
                nominal = gap.0;
            }
        }
        // Back to arc length; the observed position exactly as it was (no rounding).
        let to_s = |x: f64| {
            if x == at {
                return on.s;
            }
            let x = x.clamp(0.0, len);
            if dir >= 0.0 { x } else { len - x }
        };
        let spans = spans
            .into_iter()
            .map(|(a, b)| {
                let (a, b) = (to_s(a), to_s(b.max(a)));
                (a.min(b), a.max(b))
            })
            .collect();
        let mut shown = *p;
        if let Some(h) = shown.on.as_mut() {
            h.s = to_s(nominal);
        }
        (shown, spans)
    }

    /// The most likely scene: what a scene-based policy acts on.
    pub fn most_likely(&self) -> &Scene {
        &self.scene
    }

    /// The most likely scene without its hidden tracks: the road users the sensor has detected,
    /// which the rule-based policies act on (the shield weighs the hidden tracks).
    pub fn detected(&self) -> std::borrow::Cow<'_, Scene> {
        let s = &self.scene;
        if !s.cars.iter().any(|c| is_hidden(c.id)) && !s.pedestrians.iter().any(|p| is_hidden(p.id))
        {
            return std::borrow::Cow::Borrowed(s);
        }
        let mut d = s.clone();
        d.cars.retain(|c| !is_hidden(c.id));
        d.pedestrians.retain(|p| !is_hidden(p.id));
        std::borrow::Cow::Owned(d)
    }

    /// Every car track, reported or not.
    pub fn car_tracks(&self) -> &[Track<Car>] {
        &self.cars
    }

    pub fn pedestrian_tracks(&self) -> &[Track<Pedestrian>] {
        &self.pedestrians
    }

    /// The car tracks whose presence exceeds the threshold.
    pub fn cars(&self) -> impl Iterator<Item = &Track<Car>> {
        self.cars.iter().filter(|t| t.reported(self.threshold))
    }

    pub fn pedestrians(&self) -> impl Iterator<Item = &Track<Pedestrian>> {
        self.pedestrians
            .iter()
            .filter(|t| t.reported(self.threshold))
    }

    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// QMDP over the belief with the scene decomposition (paper eq. 4 and §III-D,
    /// original-implementation.md §8): for every (car track or absent) × (pedestrian track or
    /// absent) pair, the expectation of `f` under the pair's hypotheses (see [`Qmdp`]), then the
    /// element-wise min over the pairs. For a belief of one certain hypothesis per entity both
    /// weightings are the plain decomposition of its most likely scene.
    pub fn qmdp_min<const N: usize>(
        &self,
        weighting: Qmdp,
        f: impl FnMut(Option<&Car>, Option<&Pedestrian>) -> [f64; N],
    ) -> [f64; N] {
        let mut out = [f64::INFINITY; N];
        self.qmdp_pairs(weighting, None, f, |v| {
            for (o, x) in out.iter_mut().zip(v) {
                *o = o.min(x);
            }
        });
        out
    }

    /// The values [`Belief::qmdp_min`] takes the min of, one call of `each` per pair (the
    /// scene with no road user first).
    ///
    /// A pedestrian held at its kerb by cars of `holds` is paired only with them
    /// ([`crate::behavior::KerbHolds`]): the pairs with another car, or none, are left out.
    pub fn qmdp_pairs<const N: usize>(
        &self,
        weighting: Qmdp,
        holds: Option<&crate::behavior::KerbHolds>,
        mut f: impl FnMut(Option<&Car>, Option<&Pedestrian>) -> [f64; N],
        mut each: impl FnMut([f64; N]),
    ) {
        let cars: Vec<Weighed<'_, Car>> = weighed(weighting, &self.cars, self.threshold);
        let peds: Vec<Weighed<'_, Pedestrian>> =
            weighed(weighting, &self.pedestrians, self.threshold);
        let held: Vec<Option<usize>> = peds
            .iter()
            .map(|p| holds.and_then(|h| h.held(p.id)))
            .collect();
        let holder = |c: &Weighed<'_, Car>, k: usize| holds.is_some_and(|h| h.holds(k, c.id));
        let absent = f(None, None);
        each(absent);
        // Each track alone (the other entity absent): the mean over its hypotheses.
        let car_alone: Vec<[f64; N]> = cars
            .iter()
            .map(|c| mean(c.hyps.len(), |k| f(c.hyps[k], None)))
            .collect();
        let ped_alone: Vec<[f64; N]> = peds
            .iter()
            .map(|p| mean(p.hyps.len(), |k| f(None, p.hyps[k])))
            .collect();
        for (c, m) in cars.iter().zip(&car_alone) {
            each(mix(&[(c.presence, *m), (1.0 - c.presence, absent)]));
        }
        for ((p, m), k) in peds.iter().zip(&ped_alone).zip(&held) {
            if k.is_none() {
                each(mix(&[(p.presence, *m), (1.0 - p.presence, absent)]));
            }
        }
        for (c, mc) in cars.iter().zip(&car_alone) {
            for ((p, mp), k) in peds.iter().zip(&ped_alone).zip(&held) {
                if k.is_some_and(|k| !holder(c, k)) {
                    continue;
                }
                let n = c.hyps.len().max(p.hyps.len());
                // Hypothesis k of each track; a track with fewer repeats them cyclically.
                let both = mean(n, |k| f(c.hyps[k % c.hyps.len()], p.hyps[k % p.hyps.len()]));
                let (rc, rp) = (c.presence, p.presence);
                each(mix(&[
                    (rc * rp, both),
                    (rc * (1.0 - rp), *mc),
                    ((1.0 - rc) * rp, *mp),
                    ((1.0 - rc) * (1.0 - rp), absent),
                ]));
            }
        }
    }
}

/// The fastest a car may be observed and still count as standing for [`Belief::shield_cars`]
/// (m/s): one σ of the evaluation sensor's speed noise (a standing car is observed at most
/// this fast in 84 % of the steps).
pub const STANDING_SPEED: f64 = 0.5;

/// The slowest a pedestrian past its kerb point is taken to walk (m/s) when its position is
/// bounded from the time the ego has held its crossing ([`Belief::shield_pedestrian`]): both
/// worlds walk at exactly 1 m/s on the road (SUMO with dawdling 0), less 10 %.
pub const PAST_KERB_MIN_SPEED: f64 = 0.9;

/// Standard deviations of the noise interval of a pedestrian not detected at the decision step
/// ([`Belief::ped_margin`]). A detected pedestrian's 2 σ interval is checked against two
/// observations when the ego stands ([`crate::policy::recall::SecondLook`]): both must err
/// beyond it on the same side, about 5e-4. A recalled one rests on a single observation, which
/// errs beyond 3 σ on one side with 1.3e-3 (mirror e, seed 20261222, episode 2243: 3 σ off,
/// then missed twice).
pub const RECALLED_PED_MARGIN_SIGMAS: f64 = 3.0;

/// A track as QMDP averages it: the probability that it is present and the hypotheses to
/// average over (never empty).
struct Weighed<'a, T> {
    id: EntityId,
    presence: f64,
    hyps: Vec<Option<&'a T>>,
}

/// The tracks that take part, per [`Qmdp`]: for `Threshold` the reported ones, present with
/// probability 1, over all their hypotheses (an absent hypothesis counts as absent); for
/// `Presence` every track with a present hypothesis, with its presence, over the present ones.
fn weighed<T>(weighting: Qmdp, tracks: &[Track<T>], threshold: f64) -> Vec<Weighed<'_, T>> {
    tracks
        .iter()
        .filter_map(|t| match weighting {
            Qmdp::Threshold => t.reported(threshold).then(|| Weighed {
                id: t.id,
                presence: 1.0,
                hyps: t.hyps.iter().map(Option::as_ref).collect(),
            }),
            Qmdp::Presence => {
                let hyps: Vec<Option<&T>> = t.hyps.iter().flatten().map(Some).collect();
                (t.presence > 0.0 && !hyps.is_empty()).then(|| Weighed {
                    id: t.id,
                    presence: t.presence.min(1.0),
                    hyps,
                })
            }
        })
        .collect()
}

fn mean<const N: usize>(n: usize, mut f: impl FnMut(usize) -> [f64; N]) -> [f64; N] {
    let mut out = [0.0; N];
    for k in 0..n {
        for (o, x) in out.iter_mut().zip(f(k)) {
            *o += x;
        }
    }
    out.map(|x| x / n as f64)
}

/// Σ w·v over the terms of non-zero weight (a weight-1 term is returned exactly).
fn mix<const N: usize>(terms: &[(f64, [f64; N])]) -> [f64; N] {
    let mut out = [0.0; N];
    for (w, v) in terms.iter().filter(|(w, _)| *w > 0.0) {
        for (o, x) in out.iter_mut().zip(v) {
            *o += w * x;
        }
    }
    out
}

/// How QMDP weighs a track's hypotheses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Qmdp {
    /// The original: only tracks whose presence exceeds the threshold, the K hypotheses with
    /// uniform weights (a hypothesis that says "absent" counts as absent).
    Threshold,
    /// Every track, weighted by its presence r: r times the mean over its present hypotheses
    /// plus (1 − r) times the value with the entity absent; the two entities of a pair exist
    /// independently.
    #[default]
    Presence,
}

impl Qmdp {
    pub const VALID: &'static str = "presence, threshold";

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "presence" => Ok(Qmdp::Presence),
            "threshold" => Ok(Qmdp::Threshold),
            _ => Err(Error::InvalidArgument(format!(
                "unknown QMDP weighting {s:?}; valid: {}",
                Self::VALID
            ))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Qmdp::Presence => "presence",
            Qmdp::Threshold => "threshold",
        }
    }
}

pub trait BeliefUpdater: Send {
    fn name(&self) -> &'static str;
    /// Called at the start of every episode.
    fn reset(&mut self, seed: u64);
    /// Incorporates the observation of the current step.
    fn update(&mut self, map: &Map, observation: &Observation);
    fn belief(&self) -> &Belief;
}

/// Believes the latest observation: noise, misses, phantoms and occlusions included.
#[derive(Debug, Clone)]
pub struct PreviousObservation {
    belief: Belief,
    ped_sigma: (f64, f64),
}

pub use crate::sensor::PED_MARGIN_SIGMAS;

impl Default for PreviousObservation {
    /// Believes observations exactly (a perfect sensor).
    fn default() -> Self {
        PreviousObservation {
            belief: Belief::empty(),
            ped_sigma: (0.0, 0.0),
        }
    }
}

impl PreviousObservation {
    /// For a sensor with settings `sensor`: each pedestrian is where it was seen, give or take
    /// the sensor's position noise ([`Belief::ped_margin`]).
    pub fn new(sensor: &SensorSpec) -> Self {
        PreviousObservation {
            belief: Belief::empty(),
            ped_sigma: if sensor.perfect {
                (0.0, 0.0)
            } else {
                sensor.pos_sigma
            },
        }
    }
}

/// An updater's belief with the shield's view of it: the step's detections, and the updater's
/// tracks of what it does not detect ([`Belief::grounding`]).
pub struct Grounded {
    inner: Box<dyn BeliefUpdater>,
    observed: PreviousObservation,
    belief: Belief,
}

impl Grounded {
    pub fn new(inner: Box<dyn BeliefUpdater>, sensor: &SensorSpec) -> Self {
        Grounded {
            inner,
            observed: PreviousObservation::new(sensor),
            belief: Belief::empty(),
        }
    }
}

impl BeliefUpdater for Grounded {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed);
        self.observed.reset(seed);
        self.belief = Belief::empty();
    }

    fn update(&mut self, map: &Map, observation: &Observation) {
        self.inner.update(map, observation);
        self.observed.update(map, observation);
        let inner = self.inner.belief();
        let seen = self.observed.belief();
        // The detections as the sensor reports them; the updater's tracks of everything else.
        let mut cars = seen.car_tracks().to_vec();
        cars.extend(inner.car_tracks().iter().filter(|t| !t.observed).cloned());
        let mut peds = seen.pedestrian_tracks().to_vec();
        peds.extend(
            inner
                .pedestrian_tracks()
                .iter()
                .filter(|t| !t.observed)
                .cloned(),
        );
        // The updater's belief is formed on the observation's step, ego and obstacles.
        let view = inner
            .retracked(map, cars, peds)
            .with_ped_noise(seen.ped_noise());
        self.belief = inner.clone().with_grounding(view);
    }

    fn belief(&self) -> &Belief {
        &self.belief
    }
}

impl BeliefUpdater for PreviousObservation {
    fn name(&self) -> &'static str {
        "previous"
    }

    fn reset(&mut self, _seed: u64) {
        self.belief = Belief::empty();
    }

    fn update(&mut self, _map: &Map, observation: &Observation) {
        self.belief = Belief::new(observation.scene.clone()).with_ped_noise(self.ped_sigma);
    }

    fn belief(&self) -> &Belief {
        &self.belief
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpdaterKind {
    Previous,
    Ensemble,
    Particle,
}

impl UpdaterKind {
    pub const VALID: &'static str = "previous, ensemble, particle";

    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "previous" => Ok(UpdaterKind::Previous),
            "ensemble" => Ok(UpdaterKind::Ensemble),
            "particle" => Ok(UpdaterKind::Particle),
            _ => Err(Error::UnknownUpdater {
                name: s.into(),
                valid: Self::VALID.into(),
            }),
        }
    }

    /// Parses a comma-separated list.
    pub fn parse_list(spec: &str) -> Result<Vec<Self>> {
        spec.split(',').map(|p| Self::parse(p.trim())).collect()
    }

    pub fn name(self) -> &'static str {
        match self {
            UpdaterKind::Previous => "previous",
            UpdaterKind::Ensemble => "ensemble",
            UpdaterKind::Particle => "particle",
        }
    }

    pub fn needs_model(self) -> bool {
        self == UpdaterKind::Ensemble
    }
}

/// An updater kind with what it is built from (the loaded ensemble, the particle filter's
/// settings).
#[derive(Debug, Clone)]
pub struct UpdaterSpec {
    pub kind: UpdaterKind,
    /// The ensemble's visibility gate (see [`ensemble`]).
    pub visibility_gate: bool,
    /// Whether the shield also sees the step's observation ([`Belief::grounding`]).
    pub grounded: bool,
    pub ensemble: Option<Arc<ensemble::EnsembleModel>>,
    pub particle: particle::ParticleConfig,
}

impl From<UpdaterKind> for UpdaterSpec {
    fn from(kind: UpdaterKind) -> Self {
        UpdaterSpec {
            kind,
            visibility_gate: true,
            grounded: true,
            ensemble: None,
            particle: particle::ParticleConfig::default(),
        }
    }
}

impl From<&UpdaterSpec> for UpdaterSpec {
    fn from(s: &UpdaterSpec) -> Self {
        s.clone()
    }
}

impl UpdaterSpec {
    /// The spec of `kind`, loading the ensemble from `models` if it needs it.
    pub fn load(kind: UpdaterKind, models: &std::path::Path) -> Result<Self> {
        let mut s = UpdaterSpec::from(kind);
        if kind.needs_model() {
            s.ensemble = Some(Arc::new(ensemble::EnsembleModel::load_variant(
                models,
                encode::Variant::PerEntity,
            )?));
        }
        Ok(s)
    }

    pub fn name(&self) -> &'static str {
        match (self.kind, self.grounded) {
            (UpdaterKind::Ensemble, false) => "ensemble-ungrounded",
            (UpdaterKind::Particle, false) => "particle-ungrounded",
            (k, _) => k.name(),
        }
    }

    /// A fresh updater for episodes observed by a sensor with settings `sensor`.
    pub fn build(&self, sensor: &SensorSpec) -> Result<Box<dyn BeliefUpdater>> {
        let inner = self.build_ungrounded(sensor)?;
        Ok(if self.grounded && self.kind != UpdaterKind::Previous {
            Box::new(Grounded::new(inner, sensor))
        } else {
            inner
        })
    }

    fn build_ungrounded(&self, sensor: &SensorSpec) -> Result<Box<dyn BeliefUpdater>> {
        Ok(match self.kind {
            UpdaterKind::Previous => Box::new(PreviousObservation::new(sensor)),
            UpdaterKind::Ensemble => {
                let m = self.ensemble.clone().ok_or_else(|| {
                    Error::InvalidArgument(
                        "the ensemble updater needs trained models (safeturn train-belief, then --models DIR)"
                            .into(),
                    )
                })?;
                if m.meta.variant != encode::Variant::PerEntity
                    || m.car.is_empty()
                    || m.ped.is_empty()
                {
                    return Err(Error::InvalidArgument(format!(
                        "the ensemble updater needs per-entity car and pedestrian trackers, got a {} model of {} (safeturn train-belief without --joint or --kinds)",
                        m.meta.variant.name(),
                        m.meta.kinds.join(", ")
                    )));
                }
                let mut u = ensemble::EnsembleUpdater::new(m);
                u.visibility_gate = self.visibility_gate;
                Box::new(u)
            }
            UpdaterKind::Particle => Box::new(particle::ParticleUpdater::new(
                self.particle.clone(),
                *sensor,
            )),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_updater_lists_valid_ones() {
        let e = UpdaterKind::parse("rnn").unwrap_err().to_string();
        assert!(e.contains("'rnn'") && e.contains("previous"), "{e}");
        assert_eq!(UpdaterKind::parse("previous").unwrap().name(), "previous");
        assert_eq!(UpdaterKind::parse("ensemble").unwrap().name(), "ensemble");
        assert_eq!(UpdaterKind::parse("particle").unwrap().name(), "particle");
    }

    #[test]
    fn ensemble_without_model_is_an_error() {
        let e = UpdaterSpec::from(UpdaterKind::Ensemble)
            .build(&SensorSpec::EVALUATION)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("train-belief"), "{e}");
    }
}
