//! Model parameters: one source of truth for the mirror simulator, the behaviour models, the
//! rule-based ego and (later) the model checker. Defaults follow the paper, and the authors'
//! evaluation code where the paper is silent (shared/reference/original-implementation.md §4).

use serde::{Deserialize, Serialize};

/// Parameters of a rule-based driver: IDM car following plus the intersection and crosswalk rules.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriverParams {
    /// Maximum acceleration of the IDM (m/s²).
    pub a_max: f64,
    /// Desired speed (m/s).
    pub v_des: f64,
    /// Comfortable deceleration of the IDM (m/s²).
    pub b_comf: f64,
    /// Hardest braking (m/s²), also the emergency brake of the intersection rule.
    pub d_max: f64,
    /// IDM time headway (s).
    pub headway: f64,
    /// IDM minimum gap (m).
    pub s_min: f64,
    /// IDM acceleration exponent.
    pub delta: f64,
    /// A crossing is taken only if every foe reaches the junction centre later than this (s).
    pub ttc_threshold: f64,
    /// Acceleration assumed for a foe when predicting its time to reach the junction centre (m/s²).
    pub ttc_accel: f64,
    /// Gap kept in front of a stop point (stop line or crosswalk edge) (m); SUMO's IDM cars stop
    /// 0.1 m short of their stop line.
    pub stop_margin: f64,
}

/// Parameters of the crosswalk pedestrians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PedestrianParams {
    /// Walking speed (m/s).
    pub v_walk: f64,
    /// Largest spawn speed (m/s); spawn speeds are uniform in [0, v_spawn_max].
    pub v_spawn_max: f64,
    /// Before stepping onto the road a pedestrian waits at the kerb while a vehicle is on its
    /// crossing or would reach it sooner than this (s): the paper's time-to-collision rule
    /// (the original's `IntelligentPedestrian`, 4.5 s).
    pub ttc_wait: f64,
    /// Margin kept between a pedestrian's lateral offset and the crossing's edges (m).
    pub lateral_margin: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Simulation and decision step (s).
    pub dt: f64,
    /// Half-size of the modelled window around the junction centre (m): cars appear where their
    /// route enters it, the ego's goal is where its route leaves it.
    pub window: f64,
    /// Episode length before a timeout (steps).
    pub max_steps: u32,
    /// The ego's discrete longitudinal accelerations (m/s²).
    pub ego_actions: [f64; 4],
    /// Speed cap of every vehicle (m/s).
    pub speed_limit: f64,
    /// Standard deviation of the Gaussian noise on the other cars' accelerations (m/s²).
    pub car_accel_noise: f64,
    /// Other cars' driver model.
    pub car: DriverParams,
    /// The rule-based ego's driver model.
    pub ego: DriverParams,
    pub pedestrian: PedestrianParams,
    /// Minimum bumper-to-bumper gap for a new car to be placed on a lane (m).
    pub spawn_gap: f64,
}

impl Default for Params {
    fn default() -> Self {
        let car = DriverParams {
            a_max: 1.0,
            v_des: 6.0,
            b_comf: 2.0,
            d_max: 9.0,
            headway: 1.5,
            s_min: 1.0,
            delta: 4.0,
            ttc_threshold: 3.0,
            ttc_accel: 1.0,
            stop_margin: 0.1,
        };
        Params {
            dt: 0.1,
            window: 30.0,
            max_steps: 400,
            ego_actions: [-4.0, -2.0, 0.0, 2.0],
            speed_limit: 10.0,
            car_accel_noise: 2.0,
            car,
            // The ego assumes a foe may accelerate at its model's a_max plus one σ of noise.
            // It stops 0.7 m short of a crossing: in the turn its box's front corners reach
            // ahead of its centre line, into the stripe next to the crossing's edge.
            ego: DriverParams {
                a_max: 2.0,
                v_des: 8.0,
                ttc_accel: 3.0,
                stop_margin: 0.7,
                ..car
            },
            pedestrian: PedestrianParams {
                v_walk: 1.0,
                v_spawn_max: 2.0,
                ttc_wait: 4.5,
                lateral_margin: 0.5,
            },
            spawn_gap: 2.0,
        }
    }
}

impl Params {
    /// The farthest the ego moves in one world step (m): the speed limit for `dt`.
    pub fn ego_step(&self) -> f64 {
        self.speed_limit * self.dt
    }

    /// Index of the discrete ego action nearest to a continuous acceleration.
    pub fn nearest_action(&self, accel: f64) -> usize {
        let mut best = 0;
        for (i, a) in self.ego_actions.iter().enumerate() {
            if (a - accel).abs() < (self.ego_actions[best] - accel).abs() {
                best = i;
            }
        }
        best
    }
}
