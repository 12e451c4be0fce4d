//! What the SUMO world needs from SUMO, behind one interface with two implementations: the
//! embedded-Python bridge (libsumo or traci, [`super::bridge`]) and, with the `sumo-cpp`
//! feature, a C shim over SUMO's C++ API ([`super::cpp`]).

use crate::error::Result;

/// A collision SUMO reported.
#[derive(Debug, Clone, PartialEq)]
pub struct Collision {
    pub collider: String,
    pub victim: String,
    pub kind: String,
    pub lane: String,
}

/// A pose read from SUMO: front-bumper centre and navigational angle (degrees, 0 = north,
/// clockwise), plus speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawPose {
    pub x: f64,
    pub y: f64,
    pub angle_deg: f64,
    pub speed: f64,
}

/// One step's state as SUMO reports it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepState {
    /// Vehicles with their pose (`None` when the caller asked to skip it).
    pub vehicles: Vec<(String, Option<RawPose>)>,
    pub persons: Vec<(String, RawPose)>,
    pub ego_distance: Option<f64>,
}

/// SUMO's `departSpeed` value.
pub fn depart_speed_arg(v: Option<f64>) -> String {
    v.map_or_else(|| "max".to_string(), |v| format!("{v:.3}"))
}

#[allow(clippy::too_many_arguments)]
pub trait SumoApi {
    /// Starts the simulation (first episode of this process) or reloads it with new options
    /// (SUMO options without the binary name; `binary` is used by the first start).
    fn begin(&self, binary: &str, args: &[String]) -> Result<()>;
    fn close(&self);
    fn step(&self) -> Result<()>;
    fn time(&self) -> Result<f64>;
    fn route_add(&self, id: &str, edges: &[String]) -> Result<()>;
    /// Inserts a vehicle now at a lane position of its route's first edge (front bumper), at
    /// `depart_speed`, or with `None` at the largest speed SUMO deems safe there ("max").
    fn vehicle_add(
        &self,
        id: &str,
        route: &str,
        vtype: &str,
        depart_pos: f64,
        depart_speed: Option<f64>,
    ) -> Result<()>;
    fn vehicle_set_speed(&self, id: &str, v: f64) -> Result<()>;
    /// Replaces the speed a vehicle ended the last step with, without a TraCI speed override:
    /// its own model acts on it from the next step (`vehicle.setPreviousSpeed`).
    fn vehicle_set_previous_speed(&self, id: &str, v: f64) -> Result<()>;
    /// SUMO's speed mode bits (`vehicle.setSpeedMode`).
    fn vehicle_set_speed_mode(&self, id: &str, mode: i32) -> Result<()>;
    /// Speed mode 0 (no safety checks) and lane-change mode 0.
    fn vehicle_take_control(&self, id: &str) -> Result<()>;
    fn vtype_decel_min_gap(&self, vtype: &str) -> Result<(f64, f64)>;
    /// Adds a person now at `pos` on `edge` walking `edges` to `arrival_pos` at `speed`.
    fn person_add_walk(
        &self,
        id: &str,
        vtype: &str,
        edge: &str,
        pos: f64,
        edges: &[String],
        arrival_pos: f64,
        speed: f64,
    ) -> Result<()>;
    /// A person's walking speed from now on (`person.setSpeed`; 0 holds it where it is).
    fn person_set_speed(&self, id: &str, v: f64) -> Result<()>;
    /// Every vehicle's and person's pose and the odometer of `ego`; vehicles for which `skip`
    /// holds are listed without a pose.
    fn read_all(&self, ego: &str, skip: &dyn Fn(&str) -> bool) -> Result<StepState>;
    /// The first collision of the last step that involved `who`.
    fn collisions_with(&self, who: &str) -> Result<Option<Collision>>;
}
