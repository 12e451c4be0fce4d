//! The masked policies' short memory: road users detected within the last model step of which
//! the belief keeps no track (the previous-observation belief forgets a road user at its first
//! missed detection, 10 % per step in the noisy scenarios), advanced at their last observed
//! speed. A decision is held for one model step, so one missed
//! detection at the decision step must not make a car that is there vanish from the shield's
//! view. Adding road users never raises the decomposed P_S, so the recall is conservative.
//!
//! The same window decides when the shield may trust an absence: until the recall has seen a
//! full model step of observations, a road user the sensor missed at every step so far is
//! invisible to it (10 % at the first step alone), so the masked policies keep a standing ego
//! standing for the episode's first model step and take their first decision at its end, on
//! the decision grid ([`Recall::warm`]).
//!
//! It also counts, per crossing, the consecutive steps in which the ego has held that
//! crossing's kerb pedestrians ([`crate::behavior::ego_holds_kerb`]): none of them can have
//! stepped onto the road meanwhile, which bounds where a noisy observation may truly put them
//! ([`Belief::with_ego_holds`]). The cars' holds count likewise, but only a car standing on
//! the crossing by more than the sensor's noise ([`Belief::kerb_holders`]; a recalled one
//! included): an approaching car's hold rests on its observed speed, and counting those was
//! measured to remove walkers who were there (docs/checker.md, version 8, "Held pedestrians").

use crate::belief::{Belief, Track};
use crate::map::Map;
use crate::params::Params;
use crate::scene::{Car, EntityId, OnCrossing, Pedestrian};

#[derive(Debug, Clone, Default)]
pub struct Recall {
    /// Steps an unseen road user is kept.
    pub horizon: u32,
    cars: Vec<(Car, u32)>,
    pedestrians: Vec<(Pedestrian, u32)>,
    /// Observations recorded since the last reset.
    observed: u32,
    /// Per crossing, the consecutive steps up to the last observation in which the ego held
    /// its kerb pedestrians.
    ego_holds: Vec<u32>,
    /// Per crossing, the consecutive steps up to the last observation in which a car stood on
    /// it over the sensor's noise ([`Belief::kerb_holders`]).
    car_holds: Vec<u32>,
}

impl Recall {
    pub fn new(horizon: u32) -> Self {
        Recall {
            horizon,
            ..Default::default()
        }
    }

    pub fn reset(&mut self) {
        self.cars.clear();
        self.pedestrians.clear();
        self.observed = 0;
        self.ego_holds.clear();
        self.car_holds.clear();
    }

    /// Whether the episode's first model step (`horizon` steps) has been observed: from then
    /// on the window holds `horizon` observations, and a road user missed at every one of them
    /// is as unlikely as the recall assumes (0.1^horizon with the noisy sensor's 10 % misses).
    pub fn warm(&self) -> bool {
        self.observed > self.horizon
    }

    /// The action that keeps a standing ego standing while the recall is not [`Recall::warm`];
    /// `None` once it is, or when the ego moves (then the shield decides as always).
    pub fn warm_up_action(&self, params: &crate::params::Params, belief: &Belief) -> Option<usize> {
        (!self.warm() && belief.most_likely().ego.speed == 0.0).then(|| params.nearest_action(0.0))
    }

    /// Records this step's belief (every step).
    pub fn update(&mut self, map: &Map, params: &Params, belief: &Belief) {
        self.observed = self.observed.saturating_add(1);
        for e in self.cars.iter_mut() {
            e.1 += 1;
        }
        for e in self.pedestrians.iter_mut() {
            e.1 += 1;
        }
        // Each road user's last detection is kept for `horizon` steps, also while the belief
        // still tracks it: a belief may keep an undetected track for a step or two and then
        // drop it (the ensemble does), and the road user must not vanish with it.
        // The detections as the sensor reported them, when the belief has the sensor's view.
        let source = belief.grounding().unwrap_or(belief);
        let horizon = self.horizon;
        let cars = source.car_tracks();
        let peds = source.pedestrian_tracks();
        let scene = source.most_likely();
        let seen = |id| cars.iter().any(|t| t.id == id && t.observed);
        let detected: Vec<Car> = scene.cars.iter().filter(|c| seen(c.id)).copied().collect();
        self.cars
            .retain(|(c, age)| *age <= horizon && !detected.iter().any(|d| d.id == c.id));
        self.cars.extend(detected.into_iter().map(|c| (c, 0)));
        let seen = |id| peds.iter().any(|t| t.id == id && t.observed);
        let detected: Vec<Pedestrian> = scene
            .pedestrians
            .iter()
            .filter(|p| seen(p.id))
            .copied()
            .collect();
        self.pedestrians
            .retain(|(p, age)| *age <= horizon && !detected.iter().any(|d| d.id == p.id));
        self.pedestrians
            .extend(detected.into_iter().map(|p| (p, 0)));
        let ego = &belief.most_likely().ego;
        self.ego_holds.resize(map.crossings.len(), 0);
        for (k, n) in self.ego_holds.iter_mut().enumerate() {
            *n = if crate::behavior::ego_holds_kerb(map, params, ego, k) {
                n.saturating_add(1)
            } else {
                0
            };
        }
        // A car missed at this step and recalled still stands where it stood. Without any car
        // nobody holds a crossing, and the scene need not be indexed.
        let recalled = self.recalled_cars(map, params.dt, source, belief.grounding().is_some());
        let holders = (!scene.cars.is_empty() || !recalled.is_empty()).then(|| {
            let mut with_recalled = scene.clone();
            with_recalled.cars.extend(recalled);
            source.kerb_holders(map, &crate::behavior::SceneIndex::new(map, &with_recalled))
        });
        self.car_holds.resize(map.crossings.len(), 0);
        for (k, n) in self.car_holds.iter_mut().enumerate() {
            *n = if holders.as_ref().is_some_and(|h| h.crossing_held(k)) {
                n.saturating_add(1)
            } else {
                0
            };
        }
    }

    /// How long (s) the ego has surely held each crossing's kerb pedestrians: the consecutive
    /// steps it held them, less [`HOLD_LATENCY_STEPS`] (a world may apply the hold a step
    /// late), times `dt`.
    pub fn ego_hold_times(&self, dt: f64) -> Vec<f64> {
        hold_times(&self.ego_holds, dt)
    }

    /// [`Recall::ego_hold_times`] for the cars standing on each crossing.
    pub fn car_hold_times(&self, dt: f64) -> Vec<f64> {
        hold_times(&self.car_holds, dt)
    }

    /// The cars recalled and not detected at the last step, advanced to it, of which `belief`
    /// keeps no track ([`is_tracked`]). Entries of age 0 are that step's detections, which the
    /// belief holds itself.
    fn recalled_cars(&self, map: &Map, dt: f64, belief: &Belief, view: bool) -> Vec<Car> {
        self.cars
            .iter()
            .filter(|e| e.1 > 0 && !is_tracked(belief.car_tracks(), e.0.id, view))
            .filter_map(|&(c, age)| advance_car(map, c, dt * f64::from(age)))
            .collect()
    }

    /// The belief last passed to [`Recall::update`] with the recalled road users added as
    /// certain tracks and the ego's holds ([`Recall::ego_hold_times`]), or `None` when there is
    /// neither (only needed when deciding). A grounded belief's grounding
    /// ([`Belief::grounding`]) is augmented likewise.
    pub fn augment(&self, map: &Map, dt: f64, belief: &Belief) -> Option<Belief> {
        let Some(view) = belief.grounding() else {
            return self.augment_tracks(map, dt, belief, false);
        };
        let augmented_view = self.augment_tracks(map, dt, view, true);
        let tracks = self.augment_tracks(map, dt, belief, false);
        if tracks.is_none() && augmented_view.is_none() {
            return None;
        }
        let view = augmented_view.unwrap_or_else(|| view.clone());
        Some(
            tracks
                .unwrap_or_else(|| belief.clone())
                .with_grounding(view),
        )
    }

    fn augment_tracks(&self, map: &Map, dt: f64, belief: &Belief, view: bool) -> Option<Belief> {
        let holds = self.ego_hold_times(dt);
        let car_holds = self.car_hold_times(dt);
        let held = holds.iter().chain(&car_holds).any(|&t| t > 0.0);
        let recalled_cars = self.recalled_cars(map, dt, belief, view);
        let recalled_peds: Vec<Pedestrian> = self
            .pedestrians
            .iter()
            .filter(|e| e.1 > 0 && !is_tracked(belief.pedestrian_tracks(), e.0.id, view))
            .map(|&(p, age)| advance_pedestrian(map, p, dt * f64::from(age)))
            .collect();
        if recalled_cars.is_empty() && recalled_peds.is_empty() {
            return held.then(|| {
                belief
                    .clone()
                    .with_ego_holds(holds)
                    .with_car_holds(car_holds)
            });
        }
        let cars = with_recalled(belief.car_tracks(), &recalled_cars, |c| c.id, view);
        let peds = with_recalled(belief.pedestrian_tracks(), &recalled_peds, |p| p.id, view);
        Some(
            belief
                .retracked(map, cars, peds)
                .with_ego_holds(holds)
                .with_car_holds(car_holds),
        )
    }
}

/// Whether `tracks` hold road user `id`, at any presence; in a shield view
/// ([`Belief::grounding`]) only a track detected at this step counts, since an updater's
/// coasting track of a road user does not replace its last detection.
fn is_tracked<T>(tracks: &[Track<T>], id: EntityId, view: bool) -> bool {
    tracks.iter().any(|t| t.id == id && (t.observed || !view))
}

/// `tracks` with the `recalled` road users added as certain tracks; in a shield view a
/// recalled detection replaces the updater's coasting track of it.
fn with_recalled<T: Copy>(
    tracks: &[Track<T>],
    recalled: &[T],
    id: impl Fn(&T) -> EntityId,
    view: bool,
) -> Vec<Track<T>> {
    let is_recalled = |i| recalled.iter().any(|r| id(r) == i);
    tracks
        .iter()
        .filter(|t| !(view && is_recalled(t.id)))
        .cloned()
        .chain(recalled.iter().map(|&r| Track {
            id: id(&r),
            presence: 1.0,
            hyps: vec![Some(r)],
            observed: false,
        }))
        .collect()
}

fn hold_times(steps: &[u32], dt: f64) -> Vec<f64> {
    steps
        .iter()
        .map(|&n| f64::from(n.saturating_sub(HOLD_LATENCY_STEPS)) * dt)
        .collect()
}

/// Steps by which a world may apply the ego's hold on the kerb pedestrians late (the SUMO
/// world caps their speed from the client before each step): not counted as held.
pub const HOLD_LATENCY_STEPS: u32 = 2;

/// A car `t` seconds on at constant speed: along its route when known, else straight ahead.
fn advance_car(map: &Map, c: Car, t: f64) -> Option<Car> {
    let d = c.speed * t;
    Some(match c.route {
        Some((r, s)) => {
            let route = &map.routes[r];
            let s = s + d;
            if s > route.path.length() {
                return None;
            }
            let (pos, heading) = route.pose(s);
            Car {
                pos,
                heading,
                route: Some((r, s)),
                ..c
            }
        }
        None => Car {
            pos: c.pos + crate::geometry::unit(c.heading) * d,
            ..c
        },
    })
}

/// A pedestrian `t` seconds on at constant speed along its crossing (or straight ahead).
fn advance_pedestrian(map: &Map, p: Pedestrian, t: f64) -> Pedestrian {
    let d = p.speed * t;
    match p.on {
        Some(on) => {
            let path = &map.crossings[on.crossing].path;
            let s = (on.s + on.dir * d).clamp(0.0, path.length());
            let (pos, _) = path.to_world(s, on.t);
            Pedestrian {
                pos,
                on: Some(OnCrossing { s, ..on }),
                ..p
            }
        }
        None => Pedestrian {
            pos: p.pos + crate::geometry::unit(p.heading) * d,
            ..p
        },
    }
}

/// A standing ego's second look: the masked policies keep the belief of the previous step
/// while the ego stands, and a standing ego decides on the worse of its last two
/// observations ([`crate::checker::Safety::worst`]). The state is the same in both (the ego has
/// not moved), so this is the shield's worst case over two noisy observations of one scene: a
/// single frame whose noise makes a car or a pedestrian look clear cannot start the ego.
#[derive(Debug, Clone, Default)]
pub struct SecondLook {
    prev: Option<Belief>,
}

impl SecondLook {
    pub fn reset(&mut self) {
        self.prev = None;
    }

    /// The previous step's belief, when the ego stood there and stands now at the same place
    /// (taken out: [`SecondLook::record`] puts this step's in its place).
    pub fn take_previous(&mut self, belief: &Belief) -> Option<Belief> {
        let now = &belief.most_likely().ego;
        self.prev.take().filter(|p| {
            let then = &p.most_likely().ego;
            now.speed == 0.0 && then.speed == 0.0 && then.s == now.s
        })
    }

    /// Records this step's belief (as the shield sees it); called every step.
    pub fn record(&mut self, belief: &Belief) {
        self.prev = (belief.most_likely().ego.speed == 0.0).then(|| belief.clone());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{EgoState, Scene};

    fn belief_with_ego(map: &Map, s: f64, speed: f64) -> Belief {
        let (pos, heading) = map.ego().pose(s);
        Belief::new(Scene {
            step: 0,
            ego: EgoState {
                s,
                speed,
                pos,
                heading,
            },
            cars: vec![],
            pedestrians: vec![],
            obstacles: vec![],
        })
    }

    #[test]
    fn the_ego_s_holds_on_a_crossing_are_counted_and_reach_the_belief() {
        let map = Map::load_default().unwrap();
        let params = Params::default();
        let c1 = map.crossings.iter().position(|c| c.id == "C_c1").unwrap();
        let mut r = Recall::new(5);
        // Standing short of the line the ego holds nobody: nothing to add to the belief.
        let standing = belief_with_ego(&map, map.ego().stop_line_s - 3.0, 0.0);
        r.update(&map, &params, &standing);
        assert!(r.ego_hold_times(params.dt).iter().all(|&t| t == 0.0));
        assert!(r.augment(&map, params.dt, &standing).is_none());
        // Rolling towards the south crossing it holds that crossing's kerb pedestrians; the
        // first HOLD_LATENCY_STEPS steps do not count.
        let rolling = belief_with_ego(&map, map.ego().stop_line_s - 1.0, 2.0);
        for n in 1..=6u32 {
            r.update(&map, &params, &rolling);
            let t = r.ego_hold_times(params.dt)[c1];
            let want = f64::from(n.saturating_sub(HOLD_LATENCY_STEPS)) * params.dt;
            assert!((t - want).abs() < 1e-12, "step {n}: {t} against {want}");
        }
        assert!(r.augment(&map, params.dt, &rolling).is_some());
        // One step without the hold starts the count afresh.
        r.update(&map, &params, &standing);
        assert_eq!(r.ego_hold_times(params.dt)[c1], 0.0);
        r.reset();
        assert!(r.ego_hold_times(params.dt).is_empty());
    }

    #[test]
    fn a_detection_is_recalled_when_the_belief_drops_its_track_a_step_later() {
        // Ensemble e, seed 1, episode 2651: the pedestrian detected at steps 1-2 is tracked
        // undetected at step 3 and dropped at step 4; the ego must still see it at step 4.
        let map = Map::load_default().unwrap();
        let params = Params::default();
        let k = map.crossings.iter().position(|c| c.id == "C_c1").unwrap();
        let c = &map.crossings[k];
        let (pos, heading) = c.path.to_world(7.5, 0.0);
        let ped = Pedestrian {
            id: 1,
            pos,
            heading: heading + std::f64::consts::PI,
            speed: 1.0,
            on: Some(OnCrossing {
                crossing: k,
                s: 7.5,
                t: 0.0,
                dir: -1.0,
            }),
        };
        let ego = belief_with_ego(&map, map.ego().stop_line_s, 0.0)
            .most_likely()
            .ego;
        let with = |observed: bool, presence: f64| {
            Belief::from_tracks(
                &map,
                0,
                ego,
                vec![],
                vec![],
                vec![Track {
                    id: 1,
                    presence,
                    hyps: vec![Some(ped)],
                    observed,
                }],
                crate::belief::PRESENCE_THRESHOLD,
            )
        };
        let mut r = Recall::new(5);
        r.update(&map, &params, &with(true, 1.0));
        // Tracked but not detected: the belief's to weigh, nothing added.
        let kept = with(false, 0.8);
        r.update(&map, &params, &kept);
        let aug = r.augment(&map, params.dt, &kept);
        assert!(aug.is_none_or(|b| b.pedestrian_tracks().len() == 1));
        // Dropped: recalled from its detection two steps back, walked on at its speed.
        let gone = belief_with_ego(&map, map.ego().stop_line_s, 0.0);
        r.update(&map, &params, &gone);
        let aug = r.augment(&map, params.dt, &gone).expect("recalled");
        let p = aug.most_likely().pedestrians[0];
        assert_eq!(p.id, 1);
        assert!((p.on.unwrap().s - (7.5 - 2.0 * params.dt)).abs() < 1e-9);
        // Beyond the horizon it is forgotten.
        for _ in 0..5 {
            r.update(&map, &params, &gone);
        }
        assert!(
            r.augment(&map, params.dt, &gone)
                .is_none_or(|b| b.pedestrian_tracks().is_empty())
        );
    }

    #[test]
    fn a_standing_ego_looks_twice_a_moving_one_once() {
        let map = Map::load_default().unwrap();
        let s = map.ego().stop_line_s;
        let mut look = SecondLook::default();
        assert!(look.take_previous(&belief_with_ego(&map, s, 0.0)).is_none());
        look.record(&belief_with_ego(&map, s, 0.0));
        assert!(look.take_previous(&belief_with_ego(&map, s, 0.0)).is_some());
        // Taken: the next step has only what is recorded then.
        assert!(look.take_previous(&belief_with_ego(&map, s, 0.0)).is_none());
        look.record(&belief_with_ego(&map, s, 0.0));
        assert!(
            look.take_previous(&belief_with_ego(&map, s + 0.1, 0.0))
                .is_none()
        );
        look.record(&belief_with_ego(&map, s, 2.0));
        assert!(look.take_previous(&belief_with_ego(&map, s, 0.0)).is_none());
    }
}
