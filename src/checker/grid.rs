//! The discretization of the canonical scenario (ego, one car, one pedestrian) and multilinear
//! interpolation onto it.

use serde::{Deserialize, Serialize};

use super::CheckerParams;
use crate::geometry::OrientedBox;
use crate::map::Map;

/// A 1-D grid from `lo` to `hi` with `n >= 2` increasing points: uniform, or uniform between
/// anchor points that must be nodes (where road users stop).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub n: usize,
    /// The points, when not uniform.
    points: Option<Vec<f64>>,
}

/// An interpolation weight this close to 0 or 1 is rounding on a point that lies on a node:
/// it is snapped, so a standing road user stays on its node (and its waiting loop stays an end
/// component of the model).
fn snap(t: f64) -> f64 {
    const EPS: f64 = 1e-9;
    if t < EPS {
        0.0
    } else if t > 1.0 - EPS {
        1.0
    } else {
        t
    }
}

/// The ego node just past its start, its front this far onto the junction (m).
const ON_JUNCTION_NODE: f64 = 0.25;

/// How far on the unregistered side of a pedestrian registration threshold its node lies (m):
/// enough that rounding in `s ± length / 2` cannot put the node on the registered side.
const REGISTRATION_EPS: f64 = 1e-6;

/// Anchors closer than this to another node are merged into it (m).
const ANCHOR_MERGE: f64 = 0.2;

/// How far before an edge of the model (a position where what the road users do changes at
/// once) its second node lies (m): the grid resolves both sides of the step, and interpolation
/// smears it over no more than this.
const EDGE_GAP: f64 = 0.01;

impl Axis {
    /// Points spaced at most `res` apart, both ends included.
    pub fn covering(lo: f64, hi: f64, res: f64) -> Self {
        let n = (((hi - lo) / res).ceil() as usize).max(1) + 1;
        Axis {
            lo,
            hi,
            n,
            points: None,
        }
    }

    /// Every anchor inside [lo, hi] is a node; the gaps between consecutive anchors (and the
    /// ends) are split uniformly so that no two nodes are more than `res` apart.
    pub fn anchored(lo: f64, hi: f64, anchors: &[f64], res: f64) -> Self {
        Self::anchored_with_edges(lo, hi, anchors, &[], res)
    }

    /// [`Axis::anchored`] with, for every edge x (a step in the model), the nodes x and
    /// x − [`EDGE_GAP`]; anchors within [`ANCHOR_MERGE`] of an edge merge into it.
    pub fn anchored_with_edges(lo: f64, hi: f64, anchors: &[f64], edges: &[f64], res: f64) -> Self {
        let edges: Vec<f64> = edges
            .iter()
            .copied()
            .filter(|&x| x - EDGE_GAP > lo && x < hi)
            .collect();
        let near_edge = |a: f64| {
            edges
                .iter()
                .any(|&x| a > x - EDGE_GAP - ANCHOR_MERGE && a < x + ANCHOR_MERGE)
        };
        let mut knots: Vec<f64> = vec![lo];
        let mut inner: Vec<f64> = anchors
            .iter()
            .copied()
            .filter(|&a| a > lo && a < hi && !near_edge(a))
            .collect();
        inner.sort_by(f64::total_cmp);
        for a in inner {
            if a - knots[knots.len() - 1] >= ANCHOR_MERGE && hi - a >= ANCHOR_MERGE {
                knots.push(a);
            }
        }
        for &x in &edges {
            knots.extend([x - EDGE_GAP, x]);
        }
        knots.sort_by(f64::total_cmp);
        knots.dedup();
        knots.push(hi);
        let mut points = vec![lo];
        for w in knots.windows(2) {
            let k = (((w[1] - w[0]) / res).ceil() as usize).max(1);
            for j in 1..=k {
                points.push(if j == k {
                    w[1]
                } else {
                    w[0] + (w[1] - w[0]) * j as f64 / k as f64
                });
            }
        }
        Axis {
            lo,
            hi,
            n: points.len(),
            points: Some(points),
        }
    }

    /// The nodes, in increasing order.
    pub fn points(&self) -> Vec<f64> {
        (0..self.n).map(|i| self.value(i)).collect()
    }

    fn step(&self) -> f64 {
        (self.hi - self.lo) / (self.n - 1) as f64
    }

    pub fn value(&self, i: usize) -> f64 {
        match &self.points {
            Some(p) => p[i],
            None if i + 1 == self.n => self.hi,
            None => self.lo + i as f64 * self.step(),
        }
    }

    /// Linear interpolation weights of `x` (clamped to the axis): up to two (index, weight).
    pub fn weights(&self, x: f64) -> [(usize, f64); 2] {
        match &self.points {
            None => {
                let f = ((x - self.lo) / self.step()).clamp(0.0, (self.n - 1) as f64);
                let i = (f.floor() as usize).min(self.n - 2);
                let t = snap(f - i as f64);
                [(i, 1.0 - t), (i + 1, t)]
            }
            Some(p) => {
                let x = x.clamp(self.lo, self.hi);
                let i = p.partition_point(|&q| q <= x).clamp(1, self.n - 1) - 1;
                let t = snap(((x - p[i]) / (p[i + 1] - p[i])).clamp(0.0, 1.0));
                [(i, 1.0 - t), (i + 1, t)]
            }
        }
    }
}

/// Resolution of the discretization.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Resolution {
    /// Position step of the ego and the car (m).
    pub pos: f64,
    /// Speed step of the ego and the car (m/s).
    pub vel: f64,
    /// Position step of the pedestrian along its crossing path (m).
    pub ped_pos: f64,
    /// Whether the places where road users stop are grid nodes: the ego's start and its
    /// front just on the junction, crossing edges and conflict-zone boundaries, the cars'
    /// resting points, the pedestrians' kerbs.
    pub stop_nodes: bool,
    /// Whether, in addition, the places where the pedestrians of each of the ego's crossings
    /// start and stop registering the ego are ego nodes (on the unregistered side):
    /// `--resolution paper-registration` (docs/checker.md, "Scenario e's collisions"). Off in
    /// the default tables; absent from their key when off, so those tables are unchanged.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub registration_nodes: bool,
    /// The ego's own position step (m) when it differs from the cars' `pos`; absent from the
    /// table key when unset, so those tables are unchanged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ego_pos: Option<f64>,
}

impl Resolution {
    /// The paper's resolution (2 m, 2 m/s; pedestrians every 1 m on their 10 m paths), with
    /// the stopping points as nodes.
    pub const PAPER: Resolution = Resolution {
        pos: 2.0,
        vel: 2.0,
        ped_pos: 1.0,
        stop_nodes: true,
        registration_nodes: false,
        ego_pos: None,
    };
    /// [`Resolution::PAPER`] with the pedestrians' registration thresholds as ego nodes.
    pub const PAPER_REGISTRATION: Resolution = Resolution {
        registration_nodes: true,
        ..Resolution::PAPER
    };
    /// [`Resolution::PAPER`] with 1 m position steps for the ego and the cars (3.1× the
    /// states; docs/checker.md, "A standing ego's second look": fewer waits in e).
    pub const FINE: Resolution = Resolution {
        pos: 1.0,
        ..Resolution::PAPER
    };
    /// [`Resolution::PAPER`] with 1 m position steps for the ego only (docs/checker.md,
    /// "A finer ego axis").
    pub const FINE_EGO: Resolution = Resolution {
        ego_pos: Some(1.0),
        ..Resolution::PAPER
    };
    /// The ego's position step.
    pub fn ego_step(&self) -> f64 {
        self.ego_pos.unwrap_or(self.pos)
    }
    /// A coarse grid for tests and quick looks.
    pub const COARSE: Resolution = Resolution {
        pos: 4.0,
        vel: 5.0,
        ped_pos: 2.5,
        stop_nodes: true,
        registration_nodes: false,
        ego_pos: None,
    };
    /// A very coarse uniform grid, small enough for explicit exports.
    pub const TINY: Resolution = Resolution {
        pos: 8.0,
        vel: 5.0,
        ped_pos: 5.0,
        stop_nodes: false,
        registration_nodes: false,
        ego_pos: None,
    };

    pub const NAMES: &'static str = "paper, paper-registration, fine, fine-ego, coarse, tiny";

    /// The resolution of a name (`--resolution`).
    pub fn parse(name: &str) -> crate::error::Result<Resolution> {
        Ok(match name {
            "paper" => Resolution::PAPER,
            "paper-registration" => Resolution::PAPER_REGISTRATION,
            "coarse" => Resolution::COARSE,
            "fine" => Resolution::FINE,
            "fine-ego" => Resolution::FINE_EGO,
            "tiny" => Resolution::TINY,
            other => {
                return Err(crate::error::Error::InvalidArgument(format!(
                    "unknown resolution '{other}'; valid: {}",
                    Resolution::NAMES
                )));
            }
        })
    }
}

/// Index layout: state = (ego · n_car + car) · n_ped + ped, where the last car index and the
/// last pedestrian index mean "absent".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    pub res: Resolution,
    /// Ego arc length, from its start (front on the stop line) to the goal.
    pub ego_s: Axis,
    /// Speed of the ego and the cars.
    pub speed: Axis,
    /// Per car route (in `Map::car_routes` order): arc length over the window.
    pub car_s: Vec<Axis>,
    /// Per (crossing, direction): arc length along the crossing path; direction 0 walks along
    /// the path (+1), direction 1 against it (-1).
    pub ped_s: Vec<Axis>,
    car_offset: Vec<usize>,
    ped_offset: Vec<usize>,
    pub n_ego: usize,
    /// Car states including the absent one.
    pub n_car: usize,
    /// Pedestrian states including the absent one.
    pub n_ped: usize,
}

pub use crate::behavior::car_stop_points;

/// A decoded grid state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridState {
    pub ego_s: usize,
    pub ego_v: usize,
    /// (route slot in `Map::car_routes`, s index, v index), or None when absent.
    pub car: Option<(usize, usize, usize)>,
    /// (crossing, direction slot 0/1, s index), or None when absent.
    pub ped: Option<(usize, usize, usize)>,
}

/// Whether the ego's box, its centre at `s` on its route, overlaps `area`.
fn ego_over(map: &Map, s: f64, area: &OrientedBox) -> bool {
    let d = map.vtypes.ego;
    let (pos, heading) = map.ego().path.to_world(s, 0.0);
    OrientedBox::new(pos, heading, d.length, d.width).overlaps(area)
}

/// The smallest ego position (centre) at which its box overlaps the walking area of crossing
/// `rc` (`behavior::walking_area`), to 1 cm, searched from 5 m before its front reaches the
/// crossing's near edge.
fn first_over_walking_area(
    map: &Map,
    params: &crate::params::Params,
    rc: &crate::map::RouteCrossing,
) -> Option<f64> {
    let area = crate::behavior::walking_area(map, params, rc.crossing);
    let front_on_edge = rc.s - rc.half_extent - map.vtypes.ego.length / 2.0;
    (0..=500)
        .map(|i| front_on_edge - 5.0 + 0.01 * f64::from(i))
        .find(|&s| ego_over(map, s, &area))
}

/// The smallest ego position (centre), to 1 cm, from which it no longer holds crossing `rc`'s
/// kerb pedestrians (`behavior::kerb_wait`): its rear past the crossing's far edge and its box
/// off the walking area. Searched up to 5 m past the rear's edge.
fn release_of_walking_area(
    map: &Map,
    params: &crate::params::Params,
    rc: &crate::map::RouteCrossing,
) -> Option<f64> {
    let area = crate::behavior::walking_area(map, params, rc.crossing);
    let rear_on_edge = rc.s + rc.half_extent + map.vtypes.ego.length / 2.0;
    (0..=500)
        .map(|i| rear_on_edge + 0.01 * f64::from(i))
        .find(|&s| !ego_over(map, s, &area))
}

impl Grid {
    /// The grid for these behaviour parameters (speed limit; the gap the cars' drivers keep
    /// before a stop point, their resting place when waiting, so waiting cars sit on nodes).
    pub fn new(map: &Map, checker: &CheckerParams, params: &crate::params::Params) -> Self {
        let res = checker.res;
        let (speed_limit, stop_margin) = (params.speed_limit, params.car.stop_margin);
        let ego = map.ego();
        let half = map.vtypes.ego.length / 2.0;
        let start = ego.stop_line_s - half;
        let junction_end = ego
            .crossings
            .iter()
            .map(|c| c.s + c.half_extent + half)
            .fold(ego.junction_exit_s, f64::max);
        let ego_s = if res.stop_nodes {
            // Just past the start: the ego's front on the junction, where priority cars wait
            // for it (behaviour::front_on_junction).
            let mut anchors = vec![junction_end, start + ON_JUNCTION_NODE];
            let mut edges = Vec::new();
            for c in &ego.foes {
                anchors.extend([c.start, c.end]);
            }
            for c in &ego.crossings {
                anchors.extend([c.s - c.half_extent - half, c.s + c.half_extent + half]);
                // Where the ego's box first reaches the crossing's walking area: from there its
                // pedestrians wait at the kerb for it, and those on the road walk into it
                // (`behavior::kerb_wait`). An edge: a node on each side, or a standing ego
                // short of it is interpolated with one that the walkers hit.
                // Where it releases them, its rear corner off their band: a standing ego short
                // of it, interpolated with a released node, would be one they walk into.
                edges.extend(first_over_walking_area(map, params, c));
                edges.extend(release_of_walking_area(map, params, c));
                // Where the crossing's pedestrians start and stop registering the ego
                // (`behavior::pedestrian_speed`: its front more than PED_VEHICLE_GAP short of the
                // crossing's centre line, its rear less than that past it), as nodes on the
                // unregistered side. Otherwise the ego entering the crossing, its front up to
                // 1.27 m in and not yet an obstacle to them, is interpolated with a node where
                // they wait for it, and pedestrians walk into it in the world but not in the model.
                if res.registration_nodes {
                    let gap = crate::behavior::PED_VEHICLE_GAP;
                    anchors.extend([
                        c.s - gap - half - REGISTRATION_EPS,
                        c.s + gap + half + REGISTRATION_EPS,
                    ]);
                }
            }
            Axis::anchored_with_edges(start, ego.window_exit_s, &anchors, &edges, res.ego_step())
        } else {
            Axis::covering(start, ego.window_exit_s, res.ego_step())
        };
        let speed = if res.stop_nodes {
            // The speeds a standing ego reaches in one model step: otherwise an ego that starts
            // is interpolated between standing where it started and moving, and the standing
            // half sits further on, where the road users around no longer wait for it. The
            // cars share the axis: the node also resolves cars creeping off their wait points.
            let regular = Axis::covering(0.0, speed_limit, res.vel).points();
            let starts = params
                .ego_actions
                .iter()
                .filter(|&&a| a > 0.0)
                .map(|a| a * checker.dt);
            let anchors: Vec<f64> = regular.into_iter().chain(starts).collect();
            Axis::anchored(0.0, speed_limit, &anchors, res.vel)
        } else {
            Axis::covering(0.0, speed_limit, res.vel)
        };
        let car_s: Vec<Axis> = map
            .car_routes
            .iter()
            .map(|&r| {
                let route = &map.routes[r];
                // A car past the window on another exit lane than the ego's can no longer
                // meet it; on the ego's it can until it leaves the worlds (`Map::car_exit_s`).
                let hi = if map.shares_ego_exit(r) {
                    map.car_exit_s(r, params.ego_step())
                } else {
                    route.window_exit_s
                };
                if res.stop_nodes {
                    Axis::anchored(
                        route.window_entry_s,
                        hi,
                        &car_stop_points(map, r, stop_margin),
                        res.pos,
                    )
                } else {
                    Axis::covering(route.window_entry_s, hi, res.pos)
                }
            })
            .collect();
        let ped_len = map.vtypes.ped.length;
        let ped_s: Vec<Axis> = map
            .crossings
            .iter()
            .flat_map(|c| {
                let len = c.path.length();
                if res.stop_nodes {
                    // The kerb where a pedestrian waits: half its length before the road.
                    let step = res.ped_pos;
                    let kerb_fwd = c.road_start - ped_len / 2.0;
                    let kerb_back = c.road_end + ped_len / 2.0;
                    [
                        Axis::anchored(0.0, len, &[kerb_fwd, c.road_start, c.road_end], step),
                        Axis::anchored(0.0, len, &[kerb_back, c.road_start, c.road_end], step),
                    ]
                } else {
                    let a = Axis::covering(0.0, len, res.ped_pos);
                    [a.clone(), a]
                }
            })
            .collect();
        let mut car_offset = Vec::new();
        let mut n = 0;
        for a in &car_s {
            car_offset.push(n);
            n += a.n * speed.n;
        }
        let n_car = n + 1;
        let mut ped_offset = Vec::new();
        let mut n = 0;
        for a in &ped_s {
            ped_offset.push(n);
            n += a.n;
        }
        let n_ped = n + 1;
        Grid {
            res,
            n_ego: ego_s.n * speed.n,
            ego_s,
            speed,
            car_s,
            ped_s,
            car_offset,
            ped_offset,
            n_car,
            n_ped,
        }
    }

    pub fn n_states(&self) -> usize {
        self.n_ego * self.n_car * self.n_ped
    }

    pub fn car_absent(&self) -> usize {
        self.n_car - 1
    }

    pub fn ped_absent(&self) -> usize {
        self.n_ped - 1
    }

    pub fn ego_index(&self, is: usize, iv: usize) -> usize {
        is * self.speed.n + iv
    }

    pub fn car_index(&self, route_slot: usize, is: usize, iv: usize) -> usize {
        self.car_offset[route_slot] + is * self.speed.n + iv
    }

    pub fn ped_index(&self, crossing: usize, dir_slot: usize, is: usize) -> usize {
        self.ped_offset[2 * crossing + dir_slot] + is
    }

    pub fn state(&self, ego: usize, car: usize, ped: usize) -> usize {
        (ego * self.n_car + car) * self.n_ped + ped
    }

    pub fn split(&self, state: usize) -> (usize, usize, usize) {
        let ped = state % self.n_ped;
        let rest = state / self.n_ped;
        (rest / self.n_car, rest % self.n_car, ped)
    }

    pub fn decode(&self, state: usize) -> GridState {
        let (e, c, p) = self.split(state);
        let car = (c != self.car_absent()).then(|| {
            let slot = self.car_offset.partition_point(|&o| o <= c) - 1;
            let local = c - self.car_offset[slot];
            (slot, local / self.speed.n, local % self.speed.n)
        });
        let ped = (p != self.ped_absent()).then(|| {
            let slot = self.ped_offset.partition_point(|&o| o <= p) - 1;
            (slot / 2, slot % 2, p - self.ped_offset[slot])
        });
        GridState {
            ego_s: e / self.speed.n,
            ego_v: e % self.speed.n,
            car,
            ped,
        }
    }

    /// Bilinear weights of an ego (s, v): up to four (ego index, weight).
    pub fn ego_weights(&self, s: f64, v: f64, out: &mut Vec<(usize, f64)>) {
        out.clear();
        for (i, wi) in self.ego_s.weights(s) {
            for (j, wj) in self.speed.weights(v) {
                let w = wi * wj;
                if w > 0.0 {
                    out.push((self.ego_index(i, j), w));
                }
            }
        }
    }

    /// Bilinear weights of a car (route slot, s, v), appended to `out` scaled by `scale`.
    pub fn car_weights(
        &self,
        slot: usize,
        s: f64,
        v: f64,
        scale: f64,
        out: &mut Vec<(usize, f64)>,
    ) {
        for (i, wi) in self.car_s[slot].weights(s) {
            for (j, wj) in self.speed.weights(v) {
                let w = scale * wi * wj;
                if w > 0.0 {
                    out.push((self.car_index(slot, i, j), w));
                }
            }
        }
    }

    /// Linear weights of a pedestrian on (crossing, direction slot) at s, appended scaled.
    pub fn ped_weights(
        &self,
        crossing: usize,
        dir_slot: usize,
        s: f64,
        scale: f64,
        out: &mut Vec<(usize, f64)>,
    ) {
        for (i, w) in self.ped_s[2 * crossing + dir_slot].weights(s) {
            if w * scale > 0.0 {
                out.push((self.ped_index(crossing, dir_slot, i), w * scale));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_res(res: Resolution) -> CheckerParams {
        CheckerParams {
            res,
            ..CheckerParams::default()
        }
    }

    #[test]
    fn the_speed_a_standing_ego_starts_to_is_a_node() {
        let map = Map::load_default().unwrap();
        let (checker, params) = (CheckerParams::default(), crate::params::Params::default());
        let speeds = Grid::new(&map, &checker, &params).speed.points();
        // +2 m/s² held for the 0.5 s model step; the paper's 2 m/s nodes stay.
        assert_eq!(speeds[..3], [0.0, 1.0, 2.0]);
        let regular = Axis::covering(0.0, params.speed_limit, 2.0).points();
        assert!(regular.iter().all(|v| speeds.contains(v)), "{speeds:?}");
        assert_eq!(speeds.len(), regular.len() + 1);
    }

    #[test]
    fn where_the_ego_holds_and_releases_the_kerb_pedestrians_are_edges() {
        let map = Map::load_default().unwrap();
        let (checker, params) = (CheckerParams::default(), crate::params::Params::default());
        let g = Grid::new(&map, &checker, &params);
        let nodes = g.ego_s.points();
        let node = |x: f64| nodes.iter().any(|&n| (n - x).abs() < 1e-9);
        for rc in &map.ego().crossings {
            let holds = |s: f64| {
                let (pos, heading) = map.ego().pose(s);
                let ego = crate::scene::EgoState {
                    s,
                    speed: 0.0,
                    pos,
                    heading,
                };
                crate::behavior::ego_holds_kerb(&map, &params, &ego, rc.crossing)
            };
            // Straight onto C_c1, the ego's box reaches the walkers' band with its front.
            let first = first_over_walking_area(&map, &params, rc).map(|x| (x, true));
            let release = release_of_walking_area(&map, &params, rc).map(|x| (x, false));
            assert!(release.is_some(), "crossing {}", rc.crossing);
            for (x, held) in first.into_iter().chain(release) {
                assert!(
                    node(x) && node(x - EDGE_GAP),
                    "crossing {}: {x}",
                    rc.crossing
                );
                assert_eq!(holds(x), held, "crossing {} at {x}", rc.crossing);
                assert_eq!(
                    holds(x - EDGE_GAP),
                    !held,
                    "crossing {} short of {x}",
                    rc.crossing
                );
            }
        }
    }

    #[test]
    fn axis_weights_interpolate_and_clamp() {
        let a = Axis::covering(0.0, 10.0, 2.0);
        assert_eq!(a.weights(3.0), [(1, 0.5), (2, 0.5)]);
        assert_eq!(a.weights(-5.0), [(0, 1.0), (1, 0.0)]);
        assert_eq!(a.weights(10.0), [(4, 0.0), (5, 1.0)]);
        assert_eq!(a.weights(99.0), [(4, 0.0), (5, 1.0)]);
        assert_eq!(Axis::covering(0.0, 10.0, 2.0).n, 6);
        assert_eq!(Axis::covering(0.0, 9.0, 2.0).n, 6);
        assert_eq!(a.value(5), 10.0);
    }

    #[test]
    fn an_edge_has_a_node_on_each_side() {
        let a = Axis::anchored_with_edges(0.0, 10.0, &[1.5, 5.1, 8.5], &[5.0], 1.0);
        let p = a.points();
        assert!(p.contains(&5.0) && p.contains(&(5.0 - EDGE_GAP)), "{p:?}");
        assert!(
            !p.contains(&5.1),
            "an anchor next to an edge merges into it: {p:?}"
        );
        assert!(p.contains(&1.5) && p.contains(&8.5), "{p:?}");
        for w in p.windows(2) {
            assert!(w[1] > w[0] && w[1] - w[0] <= 1.0 + 1e-12, "{p:?}");
        }
    }

    #[test]
    fn anchored_axis_keeps_anchors_and_spacing() {
        let a = Axis::anchored(0.0, 10.0, &[1.5, 1.6, 8.5, 12.0], 1.0);
        let p = a.points();
        assert_eq!(p.first(), Some(&0.0));
        assert_eq!(p.last(), Some(&10.0));
        assert!(p.contains(&1.5) && p.contains(&8.5), "{p:?}");
        assert!(!p.contains(&1.6), "anchors within 0.2 m merge: {p:?}");
        for w in p.windows(2) {
            let gap = w[1] - w[0];
            assert!(gap > 0.0 && gap <= 1.0 + 1e-12, "{p:?}");
        }
        assert_eq!(
            a.weights(1.5)[0],
            (p.iter().position(|&x| x == 1.5).unwrap(), 1.0)
        );
        let [(i, wi), (j, wj)] = a.weights(9.0);
        assert!((wi * p[i] + wj * p[j] - 9.0).abs() < 1e-12 && (wi + wj - 1.0).abs() < 1e-12);
        assert_eq!(a.weights(-3.0), [(0, 1.0), (1, 0.0)]);
    }

    #[test]
    fn paper_grid_has_the_stopping_points_as_nodes() {
        let map = Map::load_default().unwrap();
        let g = Grid::new(
            &map,
            &CheckerParams::default(),
            &crate::params::Params::default(),
        );
        let ego = map.ego();
        let half = map.vtypes.ego.length / 2.0;
        let nodes = g.ego_s.points();
        let near = |x: f64| nodes.iter().any(|&n| (n - x).abs() <= ANCHOR_MERGE);
        assert_eq!(nodes[0], ego.stop_line_s - half);
        for c in &ego.foes {
            assert!(
                near(c.start) && near(c.end),
                "zone {c:?} not resolved: {nodes:?}"
            );
        }
        let kerb = map.crossings[0].road_start - map.vtypes.ped.length / 2.0;
        assert!(g.ped_s[0].points().contains(&kerb));
    }

    #[test]
    fn registration_grid_has_the_pedestrians_thresholds_as_nodes() {
        let map = Map::load_default().unwrap();
        let params = crate::params::Params::default();
        let g = Grid::new(&map, &with_res(Resolution::PAPER_REGISTRATION), &params);
        let (ego, half) = (map.ego(), map.vtypes.ego.length / 2.0);
        let nodes = g.ego_s.points();
        // The pedestrians' registration thresholds are nodes, on the unregistered side: no
        // interpolation blends an unregistered ego with a node where pedestrians wait for it.
        let gap = crate::behavior::PED_VEHICLE_GAP;
        let default = Grid::new(&map, &CheckerParams::default(), &params);
        assert_ne!(
            default.ego_s.points(),
            nodes,
            "the default grid is unchanged"
        );
        for c in &ego.crossings {
            let registered = |s: f64| s + half > c.s - gap && s - half < c.s + gap;
            for x in [c.s - gap - half, c.s + gap + half] {
                let n = nodes
                    .iter()
                    .copied()
                    .find(|&n| (n - x).abs() < 1e-3)
                    .unwrap_or_else(|| panic!("threshold {x} is no node: {nodes:?}"));
                assert!(!registered(n), "node {n} registers the ego");
            }
        }
    }

    #[test]
    fn indices_round_trip() {
        let map = Map::load_default().unwrap();
        let g = Grid::new(
            &map,
            &with_res(Resolution::COARSE),
            &crate::params::Params::default(),
        );
        for st in (0..g.n_states()).step_by(97) {
            let d = g.decode(st);
            let e = g.ego_index(d.ego_s, d.ego_v);
            let c = d
                .car
                .map_or(g.car_absent(), |(r, i, j)| g.car_index(r, i, j));
            let p = d
                .ped
                .map_or(g.ped_absent(), |(k, dir, i)| g.ped_index(k, dir, i));
            assert_eq!(g.state(e, c, p), st);
        }
    }
}
