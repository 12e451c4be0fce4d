//! The per-entity tracker's input and output vectors (the original's 12 → 5 trackers, with
//! headings as (cos, sin) and an explicit "detected" flag):
//!
//! - input (15): ego [x, y, cos θ, sin θ, v] | entity [detected, x, y, cos θ, sin θ, v] (all zero
//!   when not detected) | obstacle bounding box [cx, cy, half-width, half-height] (zero if none);
//! - output (6): entity [x, y, cos θ, sin θ, v, presence logit].
//!
//! Positions are in the map frame relative to the junction centre, divided by [`POS_SCALE`];
//! speeds are divided by [`SPEED_SCALE`].

use crate::geometry::Vec2;
use crate::map::Map;
use crate::scene::{EgoState, Obstacle};

pub const INPUTS: usize = 15;
pub const OUTPUTS: usize = 6;
pub const POS_SCALE: f64 = 30.0;
pub const SPEED_SCALE: f64 = 10.0;

/// Pose and speed of a road user.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kin {
    pub pos: Vec2,
    pub heading: f64,
    pub speed: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoder {
    pub center: Vec2,
}

impl Encoder {
    pub fn new(map: &Map) -> Self {
        Encoder {
            center: map.junction.center,
        }
    }

    fn kin(&self, k: &Kin, out: &mut [f32]) {
        let p = (k.pos - self.center) / POS_SCALE;
        out[0] = p.x as f32;
        out[1] = p.y as f32;
        out[2] = k.heading.cos() as f32;
        out[3] = k.heading.sin() as f32;
        out[4] = (k.speed / SPEED_SCALE) as f32;
    }

    /// The input vector of one step.
    pub fn input(
        &self,
        ego: &EgoState,
        entity: Option<Kin>,
        obstacle: Option<&Obstacle>,
    ) -> [f32; INPUTS] {
        let mut x = [0f32; INPUTS];
        self.kin(
            &Kin {
                pos: ego.pos,
                heading: ego.heading,
                speed: ego.speed,
            },
            &mut x[0..5],
        );
        if let Some(k) = entity {
            x[5] = 1.0;
            self.kin(&k, &mut x[6..11]);
        }
        if let Some(o) = obstacle {
            let (mut lo, mut hi) = (Vec2::new(f64::MAX, f64::MAX), Vec2::new(f64::MIN, f64::MIN));
            for p in &o.polygon {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
            if !o.polygon.is_empty() {
                let c = ((lo + hi) / 2.0 - self.center) / POS_SCALE;
                let half = (hi - lo) / (2.0 * POS_SCALE);
                x[11] = c.x as f32;
                x[12] = c.y as f32;
                x[13] = half.x as f32;
                x[14] = half.y as f32;
            }
        }
        x
    }

    /// The training target of one step: the true state and presence 1, or all zeros.
    pub fn target(&self, truth: Option<Kin>) -> [f32; OUTPUTS] {
        let mut y = [0f32; OUTPUTS];
        if let Some(k) = truth {
            self.kin(&k, &mut y[0..5]);
            y[5] = 1.0;
        }
        y
    }

    /// Decodes an output vector: the predicted state and the probability of presence.
    pub fn decode(&self, y: &[f32]) -> (Kin, f64) {
        let pos = self.center + Vec2::new(f64::from(y[0]), f64::from(y[1])) * POS_SCALE;
        let heading = f64::from(y[3]).atan2(f64::from(y[2]));
        let speed = (f64::from(y[4]) * SPEED_SCALE).max(0.0);
        let presence = 1.0 / (1.0 + (-f64::from(y[5])).exp());
        (
            Kin {
                pos,
                heading,
                speed,
            },
            presence,
        )
    }
}
