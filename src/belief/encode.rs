//! The networks' input and output vectors, for a network that covers E entity slots (headings
//! as (cos, sin), an explicit "detected" flag per slot):
//!
//! - input (9 + 6E): ego [x, y, cos θ, sin θ, v] | per slot [detected, x, y, cos θ, sin θ, v]
//!   (all zero when not detected) | obstacle bounding box [cx, cy, half-width, half-height]
//!   (zero if none);
//! - output (6E): per slot [x, y, cos θ, sin θ, v, presence logit].
//!
//! Two variants ([`Variant`]):
//! - *per-entity* trackers, E = 1 (the original's evaluated 12 → 5 trackers): 15 → 6;
//! - the *joint* model, E = 2, car slot then pedestrian slot (the paper's 16 → 10 car +
//!   pedestrian model): 21 → 12. Input layout: ego 0..5, car 5..11, pedestrian 11..17,
//!   obstacle 17..21; output layout: car 0..6, pedestrian 6..12.
//!
//! Positions are in the map frame relative to the junction centre, divided by [`POS_SCALE`];
//! speeds are divided by [`SPEED_SCALE`].

use crate::geometry::Vec2;
use crate::map::Map;
use crate::scene::{EgoState, Obstacle};

/// Inputs and outputs of a per-entity tracker.
pub const INPUTS: usize = 15;
pub const OUTPUTS: usize = 6;
/// Inputs and outputs of the joint car + pedestrian model.
pub const JOINT_INPUTS: usize = inputs_for(2);
pub const JOINT_OUTPUTS: usize = outputs_for(2);
/// Outputs per entity slot.
pub const SLOT_OUTPUTS: usize = 6;

/// Inputs of a network with `slots` entity slots.
pub const fn inputs_for(slots: usize) -> usize {
    9 + 6 * slots
}

/// Outputs of a network with `slots` entity slots.
pub const fn outputs_for(slots: usize) -> usize {
    SLOT_OUTPUTS * slots
}

/// Which networks a model file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// One car network and one pedestrian network per member, one entity slot each.
    #[default]
    PerEntity,
    /// One network per member with a car slot and a pedestrian slot.
    Joint,
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::PerEntity => "per-entity",
            Variant::Joint => "joint",
        }
    }

    /// Entity slots per network.
    pub fn slots(self) -> usize {
        match self {
            Variant::PerEntity => 1,
            Variant::Joint => 2,
        }
    }

    pub fn inputs(self) -> usize {
        inputs_for(self.slots())
    }

    pub fn outputs(self) -> usize {
        outputs_for(self.slots())
    }

    /// Networks per member.
    pub fn nets_per_member(self) -> usize {
        match self {
            Variant::PerEntity => 2,
            Variant::Joint => 1,
        }
    }
}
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

    /// The input vector of one step of a per-entity tracker.
    pub fn input(
        &self,
        ego: &EgoState,
        entity: Option<Kin>,
        obstacle: Option<&Obstacle>,
    ) -> [f32; INPUTS] {
        let mut x = [0f32; INPUTS];
        self.input_slots(ego, &[entity], obstacle, &mut x);
        x
    }

    /// The input vector of one step of a network with `entities.len()` slots (the detection
    /// in each slot, if any), written to `x` (length [`inputs_for`]).
    pub fn input_slots(
        &self,
        ego: &EgoState,
        entities: &[Option<Kin>],
        obstacle: Option<&Obstacle>,
        x: &mut [f32],
    ) {
        assert_eq!(x.len(), inputs_for(entities.len()), "input length");
        x.iter_mut().for_each(|v| *v = 0.0);
        self.kin(
            &Kin {
                pos: ego.pos,
                heading: ego.heading,
                speed: ego.speed,
            },
            &mut x[0..5],
        );
        for (j, e) in entities.iter().enumerate() {
            if let Some(k) = e {
                let b = 5 + 6 * j;
                x[b] = 1.0;
                self.kin(k, &mut x[b + 1..b + 6]);
            }
        }
        let ob = 5 + 6 * entities.len();
        if let Some(o) = obstacle {
            let (mut lo, mut hi) = (Vec2::new(f64::MAX, f64::MAX), Vec2::new(f64::MIN, f64::MIN));
            for p in &o.polygon {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
            if !o.polygon.is_empty() {
                let c = ((lo + hi) / 2.0 - self.center) / POS_SCALE;
                let half = (hi - lo) / (2.0 * POS_SCALE);
                x[ob] = c.x as f32;
                x[ob + 1] = c.y as f32;
                x[ob + 2] = half.x as f32;
                x[ob + 3] = half.y as f32;
            }
        }
    }

    /// The training target of one step of a per-entity tracker: the true state and presence
    /// 1, or all zeros.
    pub fn target(&self, truth: Option<Kin>) -> [f32; OUTPUTS] {
        let mut y = [0f32; OUTPUTS];
        self.target_slots(&[truth], &mut y);
        y
    }

    /// The training target of one step, one block of [`SLOT_OUTPUTS`] per slot, written to `y`.
    pub fn target_slots(&self, truths: &[Option<Kin>], y: &mut [f32]) {
        assert_eq!(y.len(), outputs_for(truths.len()), "target length");
        y.iter_mut().for_each(|v| *v = 0.0);
        for (j, t) in truths.iter().enumerate() {
            if let Some(k) = t {
                let b = SLOT_OUTPUTS * j;
                self.kin(k, &mut y[b..b + 5]);
                y[b + 5] = 1.0;
            }
        }
    }

    /// Decodes one slot's block of an output vector: the predicted state and the probability
    /// of presence.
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
