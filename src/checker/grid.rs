//! The discretization of the canonical scenario (ego, one car, one pedestrian) and multilinear
//! interpolation onto it.

use serde::{Deserialize, Serialize};

use crate::map::Map;

/// A uniform 1-D grid from `lo` to `hi` with `n >= 2` points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub n: usize,
}

impl Axis {
    /// Points spaced at most `res` apart, both ends included.
    pub fn covering(lo: f64, hi: f64, res: f64) -> Self {
        let n = (((hi - lo) / res).ceil() as usize).max(1) + 1;
        Axis { lo, hi, n }
    }

    pub fn step(&self) -> f64 {
        (self.hi - self.lo) / (self.n - 1) as f64
    }

    pub fn value(&self, i: usize) -> f64 {
        if i + 1 == self.n {
            self.hi
        } else {
            self.lo + i as f64 * self.step()
        }
    }

    /// Linear interpolation weights of `x` (clamped to the axis): up to two (index, weight).
    pub fn weights(&self, x: f64) -> [(usize, f64); 2] {
        let f = ((x - self.lo) / self.step()).clamp(0.0, (self.n - 1) as f64);
        let i = (f.floor() as usize).min(self.n - 2);
        let t = f - i as f64;
        [(i, 1.0 - t), (i + 1, t)]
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
}

impl Resolution {
    /// The paper's resolution (2 m, 2 m/s); pedestrians every 1 m on their 10 m paths.
    pub const PAPER: Resolution = Resolution {
        pos: 2.0,
        vel: 2.0,
        ped_pos: 1.0,
    };
    /// A coarse grid for tests and quick looks.
    pub const COARSE: Resolution = Resolution {
        pos: 4.0,
        vel: 5.0,
        ped_pos: 2.5,
    };
}

/// Index layout: state = (ego · n_car + car) · n_ped + ped, where the last car index and the
/// last pedestrian index mean "absent".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    pub res: Resolution,
    /// Ego arc length, from its start (front on the stop line) to the goal.
    pub ego_s: Axis,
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

impl Grid {
    pub fn new(map: &Map, res: Resolution, speed_limit: f64) -> Self {
        let ego = map.ego();
        let start = ego.stop_line_s - map.vtypes.ego.length / 2.0;
        let ego_s = Axis::covering(start, ego.window_exit_s, res.pos);
        let speed = Axis::covering(0.0, speed_limit, res.vel);
        let car_s: Vec<Axis> = map
            .car_routes
            .iter()
            .map(|&r| {
                Axis::covering(
                    map.routes[r].window_entry_s,
                    map.routes[r].window_exit_s,
                    res.pos,
                )
            })
            .collect();
        let ped_s: Vec<Axis> = map
            .crossings
            .iter()
            .flat_map(|c| {
                let a = Axis::covering(0.0, c.path.length(), res.ped_pos);
                [a, a]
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

    #[test]
    fn axis_weights_interpolate_and_clamp() {
        let a = Axis {
            lo: 0.0,
            hi: 10.0,
            n: 6,
        };
        assert_eq!(a.weights(3.0), [(1, 0.5), (2, 0.5)]);
        assert_eq!(a.weights(-5.0), [(0, 1.0), (1, 0.0)]);
        assert_eq!(a.weights(10.0), [(4, 0.0), (5, 1.0)]);
        assert_eq!(a.weights(99.0), [(4, 0.0), (5, 1.0)]);
        assert_eq!(Axis::covering(0.0, 10.0, 2.0).n, 6);
        assert_eq!(Axis::covering(0.0, 9.0, 2.0).n, 6);
        assert_eq!(a.value(5), 10.0);
    }

    #[test]
    fn indices_round_trip() {
        let map = Map::load_default().unwrap();
        let g = Grid::new(&map, Resolution::COARSE, 10.0);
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
