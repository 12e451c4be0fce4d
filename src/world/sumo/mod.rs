//! The SUMO world: the same [`World`] interface as the mirror, backed by Eclipse SUMO through
//! libsumo (embedded Python, [`bridge`]). SUMO moves the background cars with its IDM and
//! walks the pedestrians over its crossings; this module inserts the ego and the scenario's
//! demand with the episode's seeded random stream, adds what SUMO's models lack of the shared
//! behaviour (the cars' acceleration noise, the junction rules with the ego as the foe),
//! drives the ego's speed every 0.1 s and reads every vehicle and person back into a [`Scene`]
//! in the map's coordinates.
//!
//! Conversions (shared/reference/sumo-notes.md §3): SUMO positions are front-bumper centres and
//! angles navigational degrees (0 = north, clockwise); the scene holds box centres and headings
//! in radians from +x, counter-clockwise.

pub mod api;
pub mod batch;
pub mod bridge;
#[cfg(feature = "sumo-cpp")]
pub mod cpp;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::error::{Error, Result};
use crate::geometry::{Vec2, unit, v2, wrap_angle};
use crate::map::{LaneKind, Map, RouteId};
use crate::params::Params;
use crate::scenario::Scenario;
use crate::scene::{Car, EgoState, EntityId, Outcome, Pedestrian, Scene};
use crate::seed::{Stream, rng, splitmix64};

use super::World;
use super::mirror::car_noise_rng;
use super::spawn::{self, PedestrianDraw, Populate};
pub use api::SumoApi;
pub use bridge::{Backend, INSTALL_HINT, Sumo};

/// How a SUMO world is run: which configuration, which optional SUMO outputs, GUI or not.
#[derive(Debug, Clone)]
pub struct SumoOptions {
    /// The `.sumocfg`; default `sumo/scenario_<name>.sumocfg` of the scenario.
    pub config: Option<PathBuf>,
    /// SUMO's floating-car-data output (`--fcd-output`).
    pub fcd: Option<PathBuf>,
    /// SUMO's collision output (`--collision-output`).
    pub collisions: Option<PathBuf>,
    /// Watch in sumo-gui (through traci; libsumo has no GUI).
    pub gui: bool,
    /// Delay between GUI steps (ms).
    pub gui_delay_ms: u32,
    /// Drive SUMO through the C shim over its C++ API instead of embedded Python
    /// (needs a build with the `sumo-cpp` feature).
    pub cpp: bool,
}

impl Default for SumoOptions {
    fn default() -> Self {
        SumoOptions {
            config: None,
            fcd: None,
            collisions: None,
            gui: false,
            gui_delay_ms: 100,
            cpp: cfg!(feature = "sumo-cpp"),
        }
    }
}

#[cfg(feature = "sumo-cpp")]
fn cpp_backend() -> Result<Box<dyn SumoApi>> {
    Ok(Box::new(cpp::SumoCpp::open()?))
}

#[cfg(not(feature = "sumo-cpp"))]
fn cpp_backend() -> Result<Box<dyn SumoApi>> {
    Err(Error::InvalidArgument(
        "this binary has no C++ SUMO backend: build it with `cargo build --release --features sumo-cpp`"
            .into(),
    ))
}

/// The project's SUMO configuration directory.
pub fn sumo_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("sumo")
}

/// The scenario's default configuration.
pub fn scenario_config(name: &str) -> PathBuf {
    sumo_dir().join(format!("scenario_{name}.sumocfg"))
}

/// Counters a run of the SUMO world keeps (diagnostics and the benchmark).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SumoStats {
    pub episodes: u64,
    pub steps: u64,
    /// Steps where SUMO's collision report and the oriented-box test disagreed.
    pub collision_disagreements: u64,
    /// Collisions SUMO reported (ego involved), and collisions our box test found.
    pub sumo_collisions: u64,
    pub box_collisions: u64,
    /// Vehicles SUMO refused to insert (e.g. not enough room to brake).
    pub insert_failures: u64,
    /// Initial cars the mirror would place inside the junction, which SUMO cannot.
    pub skipped_in_junction: u64,
    /// Car-steps under the hold of [`SumoWorld::hold_cars_out_of_occupied_zones`].
    pub held_car_steps: u64,
    /// Person-steps under the hold of [`SumoWorld::hold_pedestrians_at_kerb`].
    pub held_person_steps: u64,
    /// Cars drawn with their front closer to the stop line than SUMO inserts (minGap + 0.5 m)
    /// or past it, inserted that far back instead.
    pub moved_back: u64,
    /// Time in `load` (reset), in `simulation.step`, reading the state, and in the ego's
    /// commands and the collision query.
    pub load_time: Duration,
    pub step_time: Duration,
    pub read_time: Duration,
    pub control_time: Duration,
    /// Time inserting the scenario's demand (vehicle.add, person.add + walking stage).
    pub spawn_time: Duration,
}

/// SUMO's default speed mode, and the one of a car under [`SumoWorld::hold_cars_out_of_occupied_zones`]:
/// safe speed, maximum acceleration, right of way and red lights respected (bits 0, 1, 3, 4),
/// its `decel` not (bit 2): the mirror's drivers brake up to d_max.
const DEFAULT_SPEED_MODE: i32 = 31;
const HELD_SPEED_MODE: i32 = 27;

/// How much more than its minGap before the stop line SUMO needs to insert an IDM car at all
/// (measured: at 1.0 m it refuses even a standing car, at 1.5 m it accepts 0.33 m/s).
const INSERT_MARGIN: f64 = 0.5;

/// How far past its kerb point (m, along its walk) SUMO may move a person it holds there.
const SUMO_KERB_JITTER: f64 = 0.3;

/// A pedestrian's end of a crossing: the sidewalk edge there and the junction-side position.
#[derive(Debug, Clone)]
struct CrossingEnd {
    edge: String,
    /// Lane position of the sidewalk's junction end.
    junction_pos: f64,
    /// +1 when the lane position grows away from the junction.
    away: f64,
}

#[derive(Debug, Clone)]
struct CarInfo {
    id: EntityId,
    route: RouteId,
    /// Its speed at the end of the last step as the mirror would have it (noise included), or
    /// before its first step the speed drawn for it.
    speed: f64,
    /// The speed SUMO inserted it with (the drawn one, or lower: see [`SumoWorld::add_car`]),
    /// until it first appears in the scene.
    inserted: Option<f64>,
}

pub struct SumoWorld {
    map: Arc<Map>,
    params: Params,
    scenario: Scenario,
    opts: SumoOptions,
    sumo: Box<dyn SumoApi>,
    binary: String,
    rng: ChaCha8Rng,
    /// The cars' acceleration noise (the mirror's stream and law).
    noise_rng: ChaCha8Rng,
    accel_noise: Normal<f64>,
    scene: Scene,
    outcome: Outcome,
    next_id: EntityId,
    cars: HashMap<String, CarInfo>,
    /// Cars past the window: still in SUMO, no longer read.
    gone: std::collections::HashSet<String>,
    /// Cars under a speed command that keeps them out of a conflict zone the ego occupies.
    held: std::collections::HashSet<String>,
    /// Persons held at their kerb by the paper's crossing decision, with the walking speed
    /// last sent (a speed command holds until changed).
    held_persons: HashMap<String, f64>,
    /// The ego speed last sent to SUMO (a speed command holds until changed).
    commanded: f64,
    /// Each person's id, crossing and walking direction (+1 along the map's crossing path).
    persons: HashMap<String, (EntityId, usize, f64)>,
    /// Cars added since the last step (checked for refused insertions).
    pending: Vec<String>,
    /// Their centres, for the room rule until SUMO reports them.
    placed: Vec<Vec2>,
    /// Per crossing: the ends at path s = 0 and s = length.
    ends: Vec<[CrossingEnd; 2]>,
    car_min_gap: f64,
    ego_s0: f64,
    last_sumo_collision: bool,
    last_collision: Option<String>,
    stats: SumoStats,
    /// Print collision disagreements to stderr.
    pub log_disagreements: bool,
}

/// Centre of a box from SUMO's front point and navigational angle; returns (centre, heading).
pub fn sumo_to_scene(x: f64, y: f64, angle_deg: f64, length: f64) -> (Vec2, f64) {
    let heading = wrap_angle((90.0 - angle_deg).to_radians());
    (v2(x, y) - unit(heading) * (length / 2.0), heading)
}

impl SumoWorld {
    /// Opens SUMO (libsumo, or traci + sumo-gui with `opts.gui`). Fails with the install
    /// command when SUMO is missing.
    pub fn new(
        map: Arc<Map>,
        params: Params,
        scenario: Scenario,
        opts: SumoOptions,
    ) -> Result<Self> {
        let (sumo, binary): (Box<dyn SumoApi>, String) = if opts.gui {
            if std::env::var_os("DISPLAY").is_none()
                && std::env::var_os("WAYLAND_DISPLAY").is_none()
            {
                return Err(Error::Other(
                    "--gui needs a display (DISPLAY is not set); run headless and look at --fcd FILE instead"
                        .into(),
                ));
            }
            (Box::new(Sumo::open(Backend::Gui)?), Sumo::gui_binary()?)
        } else if opts.cpp {
            (cpp_backend()?, "sumo".to_string())
        } else if cfg!(feature = "sumo-cpp") {
            // Two copies of SUMO (libsumocpp linked in, libsumo's own in the Python module)
            // in one process corrupt each other.
            return Err(Error::InvalidArgument(
                "this binary is linked with SUMO's C++ library (feature sumo-cpp), so libsumo cannot \
                 be loaded beside it: use --sumo-api cpp, or a build without the feature"
                    .into(),
            ));
        } else {
            (Box::new(Sumo::open(Backend::Libsumo)?), "sumo".to_string())
        };
        let ends = Self::crossing_ends(&map)?;
        let accel_noise = Normal::new(0.0, params.car_accel_noise.max(0.0))
            .map_err(|e| Error::InvalidArgument(format!("car acceleration noise: {e}")))?;
        let ego_s0 = map.ego().stop_line_s - map.vtypes.ego.length / 2.0;
        let ego = Self::ego_state(&map, ego_s0);
        Ok(SumoWorld {
            scene: Scene {
                step: 0,
                ego,
                cars: vec![],
                pedestrians: vec![],
                obstacles: vec![],
            },
            map,
            params,
            scenario,
            opts,
            sumo,
            binary,
            rng: rng(0, Stream::World),
            noise_rng: car_noise_rng(0),
            accel_noise,
            outcome: Outcome::Running,
            next_id: 1,
            cars: HashMap::new(),
            gone: Default::default(),
            held: Default::default(),
            held_persons: Default::default(),
            commanded: -1.0,
            persons: HashMap::new(),
            pending: vec![],
            placed: vec![],
            ends,
            car_min_gap: 1.0,
            ego_s0,
            last_sumo_collision: false,
            last_collision: None,
            stats: SumoStats::default(),
            log_disagreements: true,
        })
    }

    fn ego_state(map: &Map, s: f64) -> EgoState {
        let (pos, heading) = map.ego().pose(s);
        EgoState {
            s,
            speed: 0.0,
            pos,
            heading,
        }
    }

    pub fn stats(&self) -> &SumoStats {
        &self.stats
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Switches the scenario used by the next reset (a worker serves several).
    pub fn set_scenario(&mut self, scenario: Scenario) {
        self.scenario = scenario;
    }

    pub fn sumo(&self) -> &dyn SumoApi {
        self.sumo.as_ref()
    }

    /// SUMO's first collision report of this episode that involved the ego.
    pub fn collision_report(&self) -> Option<&str> {
        self.last_collision.as_deref()
    }

    /// Whether SUMO itself reported a collision involving the ego in the last step.
    pub fn sumo_reported_collision(&self) -> bool {
        self.last_sumo_collision
    }

    /// The configuration the next reset loads.
    pub fn config_path(&self) -> PathBuf {
        self.opts
            .config
            .clone()
            .unwrap_or_else(|| scenario_config(self.scenario.name))
    }

    /// The sidewalk edges at both ends of each crossing path, from the map's lanes.
    fn crossing_ends(map: &Map) -> Result<Vec<[CrossingEnd; 2]>> {
        let c = map.junction.center;
        let sidewalks: Vec<(String, Vec2, f64, f64)> = map
            .lanes
            .iter()
            .filter(|l| l.kind == LaneKind::Sidewalk)
            .map(|l| {
                let pts = l.shape.points();
                let (first, last) = (pts[0], pts[pts.len() - 1]);
                if (first - c).norm() <= (last - c).norm() {
                    (l.edge.clone(), first, 0.0, 1.0)
                } else {
                    (l.edge.clone(), last, l.length, -1.0)
                }
            })
            .collect();
        map.crossings
            .iter()
            .map(|cr| {
                let end = |p: Vec2| -> Result<CrossingEnd> {
                    sidewalks
                        .iter()
                        .min_by(|a, b| (a.1 - p).norm().total_cmp(&(b.1 - p).norm()))
                        .map(|(edge, _, pos, away)| CrossingEnd {
                            edge: edge.clone(),
                            junction_pos: *pos,
                            away: *away,
                        })
                        .ok_or_else(|| Error::Other("the network has no sidewalks".into()))
                };
                Ok([
                    end(cr.path.point_at(0.0))?,
                    end(cr.path.point_at(cr.path.length()))?,
                ])
            })
            .collect()
    }

    fn sumo_seed(seed: u64) -> u64 {
        splitmix64(seed ^ 0x5375_6d6f) % 2_147_483_647
    }

    /// SUMO's own error messages for a configuration libsumo refused (its exception only says
    /// "Process Error"): the same options given to the sumo binary, which prints them.
    fn diagnose(args: &[String]) -> String {
        let sumo = bridge::venv_dir().join("bin/sumo");
        let Ok(out) = std::process::Command::new(&sumo)
            .args(args)
            .args(["--end", "0"])
            .output()
        else {
            return String::new();
        };
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .chain(String::from_utf8_lossy(&out.stdout).lines())
            .filter(|l| l.starts_with("Error"))
            .collect::<Vec<_>>()
            .join("; ")
    }

    fn load_args(&self, seed: u64) -> Vec<String> {
        let mut a = vec![
            "-c".to_string(),
            self.config_path().display().to_string(),
            "--seed".into(),
            Self::sumo_seed(seed).to_string(),
            "--no-step-log".into(),
            "true".into(),
            "--duration-log.disable".into(),
            "true".into(),
        ];
        if let Some(f) = &self.opts.fcd {
            a.extend(["--fcd-output".into(), f.display().to_string()]);
        }
        if let Some(f) = &self.opts.collisions {
            a.extend(["--collision-output".into(), f.display().to_string()]);
        }
        if self.opts.gui {
            a.extend([
                "--start".into(),
                "true".into(),
                "--quit-on-end".into(),
                "true".into(),
                "--delay".into(),
                self.opts.gui_delay_ms.to_string(),
            ]);
        }
        a
    }

    fn new_id(&mut self) -> EntityId {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    /// Inserts a car whose centre is at `s` along `route`, with speed `v`.
    fn add_car(&mut self, route: RouteId, s: f64, v: f64) -> Result<bool> {
        let map = self.map.clone();
        let r = &map.routes[route];
        let half = map.vtypes.car.length / 2.0;
        let first_len = map.lanes[r.lanes[0]].length;
        let last = r.lanes.len() - 1;
        let exit_start = r.lane_start[last];
        let front = s + half;
        // SUMO refuses a departure above the type's maxSpeed (the IDM's v0) and, on the approach
        // lane, one from which its IDM could not stop before the line; it also refuses any car
        // less than about its minGap + 0.5 m before the line. So a car is inserted at SUMO's
        // largest safe speed there ("max"), at most that far forward, and gets its drawn speed
        // back once inserted (`apply_car_noise`).
        let v_cap = self.params.car.v_des;
        let (sumo_route, pos, speed) = if front <= first_len + half {
            // On the approach lane (a front beyond the stop line is put on it).
            let max_pos = first_len - (self.car_min_gap + INSERT_MARGIN);
            if front > max_pos {
                self.stats.moved_back += 1;
            }
            (r.id.clone(), front.min(max_pos), None)
        } else if s - half >= exit_start {
            (
                format!("{}__exit", r.id),
                front - exit_start,
                Some(v.min(v_cap)),
            )
        } else {
            // SUMO cannot insert a vehicle on a junction's internal lane.
            self.stats.skipped_in_junction += 1;
            return Ok(false);
        };
        let id = self.new_id();
        let vid = format!("c{id}");
        let t = Instant::now();
        self.sumo
            .vehicle_add(&vid, &sumo_route, "car", pos, speed)?;
        self.stats.spawn_time += t.elapsed();
        self.cars.insert(
            vid.clone(),
            CarInfo {
                id,
                route,
                speed: v,
                inserted: Some(speed.unwrap_or(0.0)),
            },
        );
        self.pending.push(vid);
        self.placed.push(r.pose(s).0);
        Ok(true)
    }

    /// A SUMO person for the shared pedestrian draw, walking to the far sidewalk (SUMO's
    /// striping model picks the lateral position).
    fn add_person(&mut self, d: PedestrianDraw, anywhere: bool) -> Result<()> {
        let map = self.map.clone();
        let (k, dir, s) = (d.crossing, d.dir, d.s);
        let cr = &map.crossings[k];
        let (from, to) = if dir > 0.0 {
            (self.ends[k][0].clone(), self.ends[k][1].clone())
        } else {
            (self.ends[k][1].clone(), self.ends[k][0].clone())
        };
        let arrival = to.junction_pos + to.away * 1.0;
        let id = self.new_id();
        let pid = format!("p{id}");
        let lane = &map.lanes[cr.lane];
        let on_road = s > cr.road_start && s < cr.road_end;
        let t = Instant::now();
        let res = if anywhere && on_road && dir > 0.0 {
            // Already on the crossing: start there. (SUMO walks a person placed on a crossing
            // along the crossing's direction only, which is the map path's direction.)
            let pos = (s - cr.road_start).clamp(0.0, lane.length);
            self.sumo.person_add_walk(
                &pid,
                "ped",
                &lane.edge,
                pos,
                &[lane.edge.clone(), to.edge.clone()],
                arrival,
                self.params.pedestrian.v_walk,
            )
        } else {
            // Still to cross (a person on the road walking against the crossing's direction
            // starts at its kerb, see above).
            let ahead = !anywhere
                || if dir > 0.0 {
                    s < cr.road_end
                } else {
                    s > cr.road_start
                };
            if !ahead {
                // Past the road and walking away: the mirror drops it within a second.
                self.stats.spawn_time += t.elapsed();
                return Ok(());
            }
            self.sumo.person_add_walk(
                &pid,
                "ped",
                &from.edge,
                from.junction_pos + from.away * 0.5,
                &[from.edge.clone(), to.edge.clone()],
                arrival,
                self.params.pedestrian.v_walk,
            )
        };
        self.stats.spawn_time += t.elapsed();
        res?;
        self.persons.insert(pid, (id, k, dir));
        Ok(())
    }

    /// Advances SUMO one step and reads the scene back.
    fn sumo_step(&mut self) -> Result<()> {
        let t = Instant::now();
        self.sumo.step()?;
        self.stats.step_time += t.elapsed();
        self.stats.steps += 1;
        self.read_scene()?;
        self.apply_car_noise()
    }

    /// The paper's acceleration noise on SUMO's IDM cars, which have none (sigma does nothing
    /// for IDM): each step, as the mirror, N(0, σ²) is added to the acceleration SUMO's model
    /// chose, except while a car holds its brake at standstill, and the resulting speed replaces
    /// SUMO's with `setPreviousSpeed` (no TraCI override: SUMO's IDM, junction and pedestrian
    /// rules act on it from the next step). The noise thus enters SUMO's position one step
    /// (0.1 s) later than the mirror's. The same step gives a car above v0 (drawn at up to
    /// 8 m/s; SUMO clamps a vehicle to its type's maxSpeed) the mirror's IDM slow-down while
    /// SUMO holds it at v0, and a car inserted slower than drawn its drawn speed back. The
    /// noise is drawn for every car of the scene in id order, from its own stream.
    fn apply_car_noise(&mut self) -> Result<()> {
        let (dt, limit, v_cap) = (
            self.params.dt,
            self.params.speed_limit,
            self.params.car.v_des,
        );
        let driver = self.params.car;
        let names: HashMap<EntityId, String> = self
            .cars
            .iter()
            .map(|(vid, info)| (info.id, vid.clone()))
            .collect();
        for car in &mut self.scene.cars {
            let Some(info) = names.get(&car.id).and_then(|vid| self.cars.get_mut(vid)) else {
                continue;
            };
            let vid = &names[&car.id];
            let (prev, v_sumo) = (info.speed, car.speed);
            if info.inserted.take().is_some() {
                // Inserted at the end of this step (SUMO inserts after moving, as the mirror's
                // births come after its moves): it has not moved; it gets its drawn speed.
                if (prev - v_sumo).abs() > 1e-9 {
                    self.sumo.vehicle_set_previous_speed(vid, prev)?;
                    car.speed = prev;
                }
                continue;
            }
            let noise = self.accel_noise.sample(&mut self.noise_rng);
            let base = if prev > v_cap + 1e-9 && v_sumo >= v_cap - 1e-9 {
                // Held at maxSpeed by SUMO: the mirror's free-road law from above v0.
                prev + dt * crate::behavior::idm_free(&driver, prev, v_cap)
            } else {
                v_sumo
            }
            .clamp(0.0, limit);
            let v = if crate::behavior::noise_applies(prev, (base - prev) / dt) {
                (base + dt * noise).clamp(0.0, limit)
            } else {
                base
            };
            if (v - v_sumo).abs() > 1e-9 {
                let t = Instant::now();
                self.sumo.vehicle_set_previous_speed(vid, v)?;
                self.stats.control_time += t.elapsed();
                car.speed = v;
            }
            info.speed = v;
        }
        Ok(())
    }

    fn read_scene(&mut self) -> Result<()> {
        let t = Instant::now();
        let map = self.map.clone();
        let gone = &self.gone;
        let st = self.sumo.read_all("ego", &|id| gone.contains(id))?;
        let car_len = map.vtypes.car.length;
        let mut present: Vec<Car> = Vec::with_capacity(st.vehicles.len());
        for (vid, p) in &st.vehicles {
            let Some(p) = p else { continue };
            if vid == "ego" {
                let (pos, heading) = sumo_to_scene(p.x, p.y, p.angle_deg, map.vtypes.ego.length);
                self.scene.ego = EgoState {
                    s: self.ego_s0 + st.ego_distance.unwrap_or(0.0),
                    speed: p.speed,
                    pos,
                    heading,
                };
                continue;
            }
            let Some(info) = self.cars.get(vid) else {
                continue;
            };
            let (pos, heading) = sumo_to_scene(p.x, p.y, p.angle_deg, car_len);
            let route = &map.routes[info.route];
            let s = route.path.project(pos).s;
            // The mirror's window: a car leaves once past `Map::car_exit_s` (for good: SUMO
            // keeps it until the end of its edge, but it is not read any more).
            if s > map.car_exit_s(info.route, self.params.ego_step()) {
                self.gone.insert(vid.clone());
                continue;
            }
            present.push(Car {
                id: info.id,
                pos,
                heading,
                speed: p.speed,
                route: Some((info.route, s)),
            });
        }
        if st.ego_distance.is_none() {
            return Err(Error::Other(format!(
                "SUMO lost the ego at t = {:.1} s (it left the network or was removed)",
                self.sumo.time().unwrap_or(f64::NAN)
            )));
        }
        let in_sumo = |id: &str| st.vehicles.iter().any(|(v, _)| v == id);
        // Cars that SUMO refused to insert are forgotten, and so are cars that left.
        self.placed.clear();
        for vid in std::mem::take(&mut self.pending) {
            if !in_sumo(&vid) {
                self.stats.insert_failures += 1;
                self.cars.remove(&vid);
            }
        }
        if self.cars.len() > 64 {
            self.cars.retain(|k, _| in_sumo(k));
            self.gone.retain(|k| in_sumo(k));
        }
        present.sort_by_key(|c| c.id);
        self.scene.cars = present;

        let ped_len = map.vtypes.ped.length;
        let mut peds = Vec::with_capacity(st.persons.len());
        for (pid, p) in &st.persons {
            let Some(&(id, k, dir)) = self.persons.get(pid) else {
                continue;
            };
            let (pos, heading) = sumo_to_scene(p.x, p.y, p.angle_deg, ped_len);
            // Its own crossing and direction, known from its walk: on the sidewalk and the
            // walking area SUMO's pedestrian walks along the kerb, which a match by heading
            // would take for the other direction, or for no crossing.
            let f = map.crossings[k].path.project(pos);
            let on = Some(crate::scene::OnCrossing {
                crossing: k,
                s: f.s,
                t: f.t,
                dir,
            });
            peds.push(Pedestrian {
                id,
                pos,
                heading,
                speed: p.speed,
                on,
            });
        }
        if self.persons.len() > peds.len() + 16 {
            self.persons
                .retain(|k, _| st.persons.iter().any(|(p, _)| p == k));
        }
        peds.sort_by_key(|p| p.id);
        self.scene.pedestrians = peds;
        self.stats.read_time += t.elapsed();
        Ok(())
    }

    fn evaluate_outcome(&mut self) -> Result<Outcome> {
        let t = Instant::now();
        let hit = self.sumo.collisions_with("ego")?;
        let sumo_hit = hit.is_some();
        if let Some(c) = hit
            && self.last_collision.is_none()
        {
            self.last_collision = Some(format!(
                "{} hit {} ({} on {}) at ego speed {:.1} m/s",
                c.collider, c.victim, c.kind, c.lane, self.scene.ego.speed
            ));
        }
        self.stats.control_time += t.elapsed();
        let box_hit = self.scene.ego_collides(&self.map);
        self.last_sumo_collision = sumo_hit;
        self.stats.sumo_collisions += u64::from(sumo_hit);
        self.stats.box_collisions += u64::from(box_hit);
        if sumo_hit != box_hit {
            self.stats.collision_disagreements += 1;
            if self.log_disagreements {
                let ego = self.scene.ego_box(&self.map);
                let with = self
                    .scene
                    .cars
                    .iter()
                    .find(|c| ego.overlaps(&Scene::car_box(&self.map, c)))
                    .map(|c| format!(" with car {} at ({:.2}, {:.2})", c.id, c.pos.x, c.pos.y))
                    .or_else(|| {
                        self.scene
                            .pedestrians
                            .iter()
                            .find(|p| ego.overlaps(&Scene::pedestrian_box(&self.map, p)))
                            .map(|p| {
                                format!(
                                    " with pedestrian {} at ({:.2}, {:.2})",
                                    p.id, p.pos.x, p.pos.y
                                )
                            })
                    })
                    .unwrap_or_default();
                eprintln!(
                    "sumo: collision disagreement at step {} (SUMO {}, box test {}{with}), ego at ({:.2}, {:.2}) speed {:.1}",
                    self.scene.step,
                    if sumo_hit { "collision" } else { "none" },
                    if box_hit { "overlap" } else { "none" },
                    self.scene.ego.pos.x,
                    self.scene.ego.pos.y,
                    self.scene.ego.speed
                );
            }
        }
        // SUMO's report decides; the box test is the check. They differ mostly where a
        // pedestrian in the crossing's outer stripe sidesteps a few centimetres into the front
        // of an ego standing at the stop line (the crossing's edge), which SUMO does not count,
        // and by a step or two in when an overlap starts.
        Ok(if sumo_hit {
            Outcome::Collision
        } else if self.scene.ego.s >= self.map.ego().window_exit_s {
            Outcome::Goal
        } else if self.scene.step >= self.params.max_steps {
            Outcome::Timeout
        } else {
            Outcome::Running
        })
    }

    /// Adds a pedestrian at the kerb of crossing `crossing` walking over it (`dir` +1 along the
    /// map's crossing path, -1 against it). For scripted tests.
    pub fn add_pedestrian(&mut self, crossing: usize, dir: f64) -> Result<EntityId> {
        let k = crossing;
        if k >= self.ends.len() {
            return Err(Error::InvalidArgument(format!("no crossing {k}")));
        }
        let (from, to) = if dir > 0.0 {
            (self.ends[k][0].clone(), self.ends[k][1].clone())
        } else {
            (self.ends[k][1].clone(), self.ends[k][0].clone())
        };
        let id = self.new_id();
        let pid = format!("p{id}");
        self.sumo.person_add_walk(
            &pid,
            "ped",
            &from.edge,
            from.junction_pos + from.away * 0.5,
            &[from.edge.clone(), to.edge.clone()],
            to.junction_pos + to.away,
            self.params.pedestrian.v_walk,
        )?;
        self.persons.insert(pid, (id, k, dir));
        Ok(id)
    }

    /// Adds a car of the map's route `route` with its centre at `s`, drawn speed `v` (it appears
    /// after the next step). For scripted tests; false if SUMO cannot insert it there.
    pub fn add_car_on(&mut self, route: &str, s: f64, v: f64) -> Result<bool> {
        let r = self
            .map
            .route_by_id(route)
            .ok_or_else(|| Error::InvalidArgument(format!("no route {route}")))?;
        self.add_car(r, s, v)
    }

    /// One step with the given ego acceleration, also past the end of the episode (the outcome
    /// of the step is returned; [`World::outcome`] keeps the episode's). For diagnostics.
    pub fn advance(&mut self, ego_accel: f64) -> Result<Outcome> {
        let v =
            (self.scene.ego.speed + ego_accel * self.params.dt).clamp(0.0, self.params.speed_limit);
        if v != self.commanded {
            let t = Instant::now();
            self.sumo.vehicle_set_speed("ego", v)?;
            self.stats.control_time += t.elapsed();
            self.commanded = v;
        }
        self.hold_cars_out_of_occupied_zones()?;
        self.hold_pedestrians_at_kerb()?;
        spawn::births(self)?;
        self.sumo_step()?;
        self.scene.step += 1;
        self.evaluate_outcome()
    }

    /// The shared junction rules for the ego as the foe, imposed on SUMO's cars as a speed cap:
    /// a car waits for the ego standing on the junction, and nobody enters a conflict zone
    /// the ego occupies ([`crate::behavior::car_stop_for_ego`]). SUMO's own junction model
    /// does the first for a standing ego (sumo-behaviour-notes §2) but (a) lets a car go once
    /// the ego's centre line has passed their lanes' conflict point while the ego's box still
    /// covers the car's lane (the ego's front 11.8–12.2 m into `:C_3_0`: the WE car then
    /// drives into its rear corner, §4), and (b) judges a slowly moving ego by its predicted
    /// clearing time, so that a car may come too close to stop with its decel (2 m/s²). While a
    /// rule holds, the car's speed for the next step is capped at the mirror's IDM braking
    /// towards its stop point ([`crate::behavior::stop_accel`], up to 9 m/s²); SUMO's own,
    /// lower, safe speed still applies (speed mode 27: SUMO's checks except its decel limit).
    /// The cap is lifted when no rule holds.
    fn hold_cars_out_of_occupied_zones(&mut self) -> Result<()> {
        let map = self.map.clone();
        let ego_s = self.scene.ego.s;
        let (p, dt) = (&self.params.car, self.params.dt);
        let names: HashMap<EntityId, &String> =
            self.cars.iter().map(|(vid, i)| (i.id, vid)).collect();
        let mut held = std::collections::HashSet::new();
        for car in &self.scene.cars {
            let (Some((route, s)), Some(&vid)) = (car.route, names.get(&car.id)) else {
                continue;
            };
            let Some(dist) =
                crate::behavior::car_stop_for_ego(&map, &self.params, route, s, car.speed, ego_s)
            else {
                continue;
            };
            let a = crate::behavior::stop_accel(p, car.speed, dist);
            let v = (car.speed + a * dt).max(0.0);
            if !self.held.contains(vid) {
                self.sumo.vehicle_set_speed_mode(vid, HELD_SPEED_MODE)?;
            }
            self.sumo.vehicle_set_speed(vid, v)?;
            self.stats.held_car_steps += 1;
            held.insert(vid.clone());
        }
        for vid in self.held.difference(&held) {
            if self.cars.contains_key(vid) && !self.gone.contains(vid) {
                self.sumo.vehicle_set_speed(vid, -1.0)?; // back to SUMO's own speed
                self.sumo.vehicle_set_speed_mode(vid, DEFAULT_SPEED_MODE)?;
            }
        }
        self.held = held;
        Ok(())
    }
}

impl SumoWorld {
    /// A person held at its kerb last step whom SUMO has moved a few centimetres past the
    /// kerb point (its walking area's shape and stripes; the mirror's pedestrian stands
    /// exactly on it) stays held, at speed 0, while the rule still holds its crossing: the
    /// mirror's pedestrian never steps onto the road while a vehicle holds it (SUMO e seed
    /// 20261250, episode 483: released 0.1 m past its kerb, it walked into the ego standing
    /// on the crossing).
    fn still_held(
        &self,
        pid: &str,
        p: &crate::scene::Pedestrian,
        idx: &crate::behavior::SceneIndex,
    ) -> Option<f64> {
        let on = p.on?;
        let kerb = crate::behavior::kerb_s(&self.map, on.crossing, on.dir);
        let held = self.held_persons.contains_key(pid)
            && (on.s - kerb) * on.dir <= SUMO_KERB_JITTER
            && crate::behavior::kerb_wait(&self.map, &self.params, idx, on.crossing);
        held.then_some(0.0)
    }

    /// The paper's crossing decision on SUMO's persons, which have none (a zebra pedestrian
    /// walks whatever approaches, sumo-behaviour-notes §5): a person who has not stepped onto
    /// the road walks at most at the speed that brings it to its kerb and holds it there while
    /// [`crate::behavior::kerb_hold_speed`] says it waits, exactly the mirror's pedestrian;
    /// its walking speed comes back when the rule lets it go.
    fn hold_pedestrians_at_kerb(&mut self) -> Result<()> {
        let map = self.map.clone();
        let idx = crate::behavior::SceneIndex::new(&map, &self.scene);
        let names: HashMap<EntityId, &String> = self
            .persons
            .iter()
            .map(|(pid, &(id, ..))| (id, pid))
            .collect();
        let mut held = HashMap::new();
        for (k, p) in self.scene.pedestrians.iter().enumerate() {
            let Some(&pid) = names.get(&p.id) else {
                continue;
            };
            let Some(v) =
                crate::behavior::kerb_hold_speed(&map, &self.params, &self.scene, &idx, k)
                    .or_else(|| self.still_held(pid, p, &idx))
            else {
                continue;
            };
            if self.held_persons.get(pid) != Some(&v) {
                self.sumo.person_set_speed(pid, v)?;
            }
            self.stats.held_person_steps += 1;
            held.insert(pid.clone(), v);
        }
        let v_walk = self.params.pedestrian.v_walk;
        let present: std::collections::HashSet<&String> = self
            .scene
            .pedestrians
            .iter()
            .filter_map(|p| names.get(&p.id).copied())
            .collect();
        for pid in self.held_persons.keys() {
            if !held.contains_key(pid) && present.contains(pid) {
                self.sumo.person_set_speed(pid, v_walk)?;
            }
        }
        self.held_persons = held;
        Ok(())
    }
}

impl World for SumoWorld {
    fn reset(&mut self, seed: u64) -> Result<()> {
        let cfg = self.config_path();
        if !cfg.is_file() {
            return Err(Error::Other(format!(
                "SUMO configuration {} does not exist",
                cfg.display()
            )));
        }
        let t = Instant::now();
        let args = self.load_args(seed);
        self.sumo.begin(&self.binary, &args).map_err(|e| {
            let log = Self::diagnose(&args);
            Error::Other(if log.is_empty() {
                format!(
                    "SUMO could not load the configuration {}: {e}",
                    cfg.display()
                )
            } else {
                format!(
                    "SUMO could not load the configuration {}: {log}",
                    cfg.display()
                )
            })
        })?;
        self.stats.load_time += t.elapsed();
        self.stats.episodes += 1;
        (_, self.car_min_gap) = self.sumo.vtype_decel_min_gap("car")?;
        let map = self.map.clone();
        for &r in &map.car_routes {
            let route = &map.routes[r];
            let exit_edge = map.lanes[*route.lanes.last().unwrap()].edge.clone();
            self.sumo
                .route_add(&format!("{}__exit", route.id), &[exit_edge])?;
        }
        self.rng = rng(seed, Stream::World);
        self.noise_rng = car_noise_rng(seed);
        self.last_collision = None;
        self.next_id = 1;
        self.cars.clear();
        self.gone.clear();
        self.held.clear();
        self.held_persons.clear();
        self.commanded = -1.0;
        self.persons.clear();
        self.pending.clear();
        self.placed.clear();
        self.scene = Scene {
            step: 0,
            ego: Self::ego_state(&map, self.ego_s0),
            cars: vec![],
            pedestrians: vec![],
            obstacles: vec![],
        };
        let ego = map.ego();
        let first_lane_pos = ego.stop_line_s - ego.lane_start[0];
        self.sumo
            .vehicle_add("ego", &ego.id, "ego", first_lane_pos, Some(0.0))?;
        spawn::initial_scene(self)?;
        self.sumo_step()?;
        self.sumo.vehicle_take_control("ego")?;
        self.scene.step = 0;
        self.outcome = self.evaluate_outcome()?;
        Ok(())
    }

    fn step(&mut self, ego_accel: f64) -> Result<Outcome> {
        if self.outcome.is_terminal() {
            return Ok(self.outcome);
        }
        self.outcome = self.advance(ego_accel)?;
        Ok(self.outcome)
    }

    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn outcome(&self) -> Outcome {
        self.outcome
    }

    fn map(&self) -> &Map {
        &self.map
    }
}

impl Drop for SumoWorld {
    /// Closes SUMO, which writes out its output files.
    fn drop(&mut self) {
        self.sumo.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sumo_pose_conversion() {
        // Heading north (angle 0): the centre is half a length south of the front.
        let (c, h) = sumo_to_scene(1.5, -7.0, 0.0, 4.0);
        assert!((c - v2(1.5, -9.0)).norm() < 1e-12);
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Heading west (270): centre east of the front, heading pi.
        let (c, h) = sumo_to_scene(-10.0, 1.5, 270.0, 4.0);
        assert!((c - v2(-8.0, 1.5)).norm() < 1e-9);
        assert!((h.abs() - std::f64::consts::PI).abs() < 1e-12);
    }
}
#[cfg(test)]
mod ends_tests {
    use super::*;
    #[test]
    fn crossing_ends_are_the_adjacent_sidewalks() {
        let map = Map::load_default().unwrap();
        let ends = SumoWorld::crossing_ends(&map).unwrap();
        for (k, e) in ends.iter().enumerate() {
            eprintln!("{} {:?}", map.crossings[k].id, e);
        }
        let names: Vec<[&str; 2]> = ends
            .iter()
            .map(|e| [e[0].edge.as_str(), e[1].edge.as_str()])
            .collect();
        assert_eq!(names, vec![["C2E", "E2C"], ["C2S", "S2C"], ["C2W", "W2C"]]);
    }
}

impl Populate for SumoWorld {
    fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }

    fn shared_map(&self) -> Arc<Map> {
        self.map.clone()
    }

    fn params(&self) -> &Params {
        &self.params
    }

    fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    fn truth(&self) -> &Scene {
        &self.scene
    }

    fn pending_cars(&self) -> &[Vec2] {
        &self.placed
    }

    fn add_car(&mut self, route: RouteId, s: f64, v: f64) -> Result<bool> {
        SumoWorld::add_car(self, route, s, v)
    }

    fn add_pedestrian(&mut self, draw: PedestrianDraw, anywhere: bool) -> Result<()> {
        self.add_person(draw, anywhere)
    }

    fn add_obstacle(&mut self, obstacle: crate::scene::Obstacle) {
        self.scene.obstacles.push(obstacle);
    }
}
