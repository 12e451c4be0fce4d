//! The 12-D canonical input of the Q-network (original-implementation.md §6.2), the one
//! feature function used by training and by the policies.
//!
//! | index | feature |
//! |---|---|
//! | 0–1 | ego (x − junction centre x)/24, (y − junction centre y)/24 |
//! | 2 | ego heading/π (wrapped to (−π, π]) |
//! | 3 | ego speed/10 |
//! | 4–5 | car (x − ego x)/24, (y − ego y)/24 |
//! | 6 | car heading/π |
//! | 7 | car speed/10 |
//! | 8–11 | the same four for the pedestrian |
//!
//! Differences from the original: our map's coordinates are SUMO's (the junction is not at the
//! origin), so the ego's absolute position is taken relative to the junction centre; every
//! heading is divided by π (the original divided the ego's by π/2). An absent entity is the
//! fixed off-grid pose (−28, −29.1) m from the junction centre, taken relative to the ego like
//! a present one, with heading 0 and speed 0 (the original's absent encoding).

use crate::geometry::{Vec2, wrap_angle};
use crate::map::Map;
use crate::scene::{Car, EgoState, Pedestrian};

pub const N_FEATURES: usize = 12;
/// Version of the feature layout, stored in model files.
pub const FEATURES_VERSION: u32 = 1;
pub const POS_SCALE: f64 = 24.0;
pub const SPEED_SCALE: f64 = 10.0;
/// Where an absent entity is placed, relative to the junction centre (m).
pub const ABSENT_OFFSET: (f64, f64) = (-28.0, -29.1);

/// The 12-D input of the canonical scene (ego, car or absent, pedestrian or absent).
pub fn features(
    map: &Map,
    ego: &EgoState,
    car: Option<&Car>,
    ped: Option<&Pedestrian>,
) -> [f32; N_FEATURES] {
    let c = map.junction.center;
    let mut f = [0f32; N_FEATURES];
    f[0] = ((ego.pos.x - c.x) / POS_SCALE) as f32;
    f[1] = ((ego.pos.y - c.y) / POS_SCALE) as f32;
    f[2] = (wrap_angle(ego.heading) / std::f64::consts::PI) as f32;
    f[3] = (ego.speed / SPEED_SCALE) as f32;
    let absent = c + Vec2::new(ABSENT_OFFSET.0, ABSENT_OFFSET.1);
    let mut other = |base: usize, pose: Option<(Vec2, f64, f64)>| {
        let (p, h, v) = pose.unwrap_or((absent, 0.0, 0.0));
        f[base] = ((p.x - ego.pos.x) / POS_SCALE) as f32;
        f[base + 1] = ((p.y - ego.pos.y) / POS_SCALE) as f32;
        f[base + 2] = (wrap_angle(h) / std::f64::consts::PI) as f32;
        f[base + 3] = (v / SPEED_SCALE) as f32;
    };
    other(4, car.map(|c| (c.pos, c.heading, c.speed)));
    other(8, ped.map(|p| (p.pos, p.heading, p.speed)));
    f
}
