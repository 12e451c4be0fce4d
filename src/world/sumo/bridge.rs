//! The only place that talks to Python: an embedded interpreter (pyo3) importing `libsumo`
//! (or `traci` for sumo-gui) from the project's virtual environment, with every SUMO function
//! the world needs looked up once (shared/reference/sumo-notes.md §10a).
//!
//! libsumo holds one simulation per process; a second `start` would silently replace the first,
//! so [`Sumo::begin`] starts once per process and reloads afterwards.

use std::path::PathBuf;
use std::sync::Once;
use std::sync::atomic::{AtomicBool, Ordering};

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};

use crate::error::{Error, Result};

pub use super::api::{Collision, RawPose, StepState, SumoApi};

/// How this process drives SUMO.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Backend {
    /// libsumo in this process: fast, headless.
    Libsumo,
    /// traci talking to a sumo-gui child process (libsumo has no GUI).
    Gui,
}

/// The project's virtual environment: `$SAFETURN_VENV`, else `<crate>/.venv`.
pub fn venv_dir() -> PathBuf {
    std::env::var_os("SAFETURN_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv"))
}

pub const INSTALL_HINT: &str = "SUMO is not installed: run scripts/setup-sumo.sh";

static PYTHON_ENV: Once = Once::new();
/// Whether this process has started a SUMO simulation (later episodes reload it).
static STARTED: AtomicBool = AtomicBool::new(false);

/// Points the embedded interpreter at the venv before its first use.
fn prepare_python() -> Result<()> {
    let py = venv_dir().join("bin/python");
    if !py.exists() {
        return Err(Error::Other(format!(
            "{INSTALL_HINT} (no Python environment at {})",
            venv_dir().display()
        )));
    }
    PYTHON_ENV.call_once(|| {
        if std::env::var_os("PYTHONEXECUTABLE").is_none() {
            // SAFETY: runs once, before the interpreter exists and before any SUMO thread;
            // nothing in this crate reads the environment concurrently with it.
            unsafe { std::env::set_var("PYTHONEXECUTABLE", &py) };
        }
    });
    Ok(())
}

/// The message of a Python exception (libsumo's `TraCIException` text).
fn py_msg(py: Python<'_>, e: &PyErr) -> String {
    e.value(py)
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| format!("{e}"))
}

fn err(py: Python<'_>, what: &str, e: PyErr) -> Error {
    Error::Other(format!("SUMO {what}: {}", py_msg(py, &e)))
}

fn ext<'py, T>(py: Python<'py>, what: &str, v: PyResult<Bound<'py, PyAny>>) -> Result<T>
where
    T: FromPyObjectOwned<'py>,
{
    let v = v.map_err(|e| err(py, what, e))?;
    v.extract::<T>().map_err(|e| err(py, what, e.into()))
}

/// Handles on the SUMO functions, looked up once.
pub struct Sumo {
    backend: Backend,
    module: Py<PyAny>,
    start: Py<PyAny>,
    load: Py<PyAny>,
    close: Py<PyAny>,
    step: Py<PyAny>,
    get_time: Py<PyAny>,
    get_collisions: Py<PyAny>,
    route_add: Py<PyAny>,
    veh_add: Py<PyAny>,
    veh_ids: Py<PyAny>,
    veh_pos: Py<PyAny>,
    veh_angle: Py<PyAny>,
    veh_speed: Py<PyAny>,
    veh_distance: Py<PyAny>,
    veh_set_speed: Py<PyAny>,
    veh_set_prev_speed: Py<PyAny>,
    veh_speed_mode: Py<PyAny>,
    veh_lc_mode: Py<PyAny>,
    vtype_decel: Py<PyAny>,
    vtype_min_gap: Py<PyAny>,
    per_add: Py<PyAny>,
    per_walk: Py<PyAny>,
    per_ids: Py<PyAny>,
    per_pos: Py<PyAny>,
    per_angle: Py<PyAny>,
    per_speed: Py<PyAny>,
    per_set_speed: Py<PyAny>,
}

impl Sumo {
    /// Imports the backend from the venv; a missing SUMO is reported with the install command.
    pub fn open(backend: Backend) -> Result<Sumo> {
        prepare_python()?;
        Python::attach(|py| {
            let name = match backend {
                Backend::Libsumo => "libsumo",
                Backend::Gui => "traci",
            };
            let module = py.import(name).map_err(|e| {
                Error::Other(format!(
                    "{INSTALL_HINT} (import {name} failed in {}: {})",
                    venv_dir().display(),
                    py_msg(py, &e)
                ))
            })?;
            let get = |path: &str| -> Result<Py<PyAny>> {
                let mut obj: Bound<'_, PyAny> = module.clone().into_any();
                for part in path.split('.') {
                    obj = obj
                        .getattr(part)
                        .map_err(|e| err(py, &format!("lookup {name}.{path}"), e))?;
                }
                Ok(obj.unbind())
            };
            Ok(Sumo {
                start: get("start")?,
                load: get("load")?,
                close: get("close")?,
                step: get("simulation.step").or_else(|_| get("simulationStep"))?,
                get_time: get("simulation.getTime")?,
                get_collisions: get("simulation.getCollisions")?,
                route_add: get("route.add")?,
                veh_add: get("vehicle.add")?,
                veh_ids: get("vehicle.getIDList")?,
                veh_pos: get("vehicle.getPosition")?,
                veh_angle: get("vehicle.getAngle")?,
                veh_speed: get("vehicle.getSpeed")?,
                veh_distance: get("vehicle.getDistance")?,
                veh_set_speed: get("vehicle.setSpeed")?,
                veh_set_prev_speed: get("vehicle.setPreviousSpeed")?,
                veh_speed_mode: get("vehicle.setSpeedMode")?,
                veh_lc_mode: get("vehicle.setLaneChangeMode")?,
                vtype_decel: get("vehicletype.getDecel")?,
                vtype_min_gap: get("vehicletype.getMinGap")?,
                per_add: get("person.add")?,
                per_walk: get("person.appendWalkingStage")?,
                per_ids: get("person.getIDList")?,
                per_pos: get("person.getPosition")?,
                per_angle: get("person.getAngle")?,
                per_speed: get("person.getSpeed")?,
                per_set_speed: get("person.setSpeed")?,
                module: module.into_any().unbind(),
                backend,
            })
        })
    }

    pub fn backend(&self) -> &Backend {
        &self.backend
    }

    /// The sumo-gui binary shipped in the venv's `sumo` package.
    pub fn gui_binary() -> Result<String> {
        prepare_python()?;
        Python::attach(|py| {
            let sumo = py.import("sumo").map_err(|e| {
                Error::Other(format!("{INSTALL_HINT} (import sumo: {})", py_msg(py, &e)))
            })?;
            let home: String = ext(py, "SUMO_HOME", sumo.getattr("SUMO_HOME"))?;
            Ok(format!("{home}/bin/sumo-gui"))
        })
    }

    /// Starts the simulation (first episode of this process) or reloads it with new options.
    /// `args` are SUMO options without the binary name; `binary` is used by the first start.
    pub fn begin(&self, binary: &str, args: &[String]) -> Result<()> {
        Python::attach(|py| {
            let first = !STARTED.load(Ordering::SeqCst);
            let r = if first {
                let mut full = vec![binary.to_string()];
                full.extend_from_slice(args);
                self.start.bind(py).call1((PyList::new(py, full)?,))
            } else {
                self.load.bind(py).call1((PyList::new(py, args)?,))
            };
            match r {
                Ok(_) => {
                    STARTED.store(true, Ordering::SeqCst);
                    Ok(())
                }
                Err(e) => {
                    // A failed load leaves no usable simulation; the next episode starts anew.
                    STARTED.store(false, Ordering::SeqCst);
                    let _ = self.close.bind(py).call0();
                    Err(e)
                }
            }
        })
        .map_err(|e: PyErr| {
            Python::attach(|py| {
                Error::Other(format!(
                    "SUMO could not load {}: {}",
                    args.join(" "),
                    py_msg(py, &e).trim()
                ))
            })
        })
    }

    pub fn close(&self) {
        if STARTED.swap(false, Ordering::SeqCst) {
            Python::attach(|py| {
                let _ = self.close.bind(py).call0();
            });
        }
    }

    pub fn step(&self) -> Result<()> {
        Python::attach(|py| {
            self.step
                .bind(py)
                .call0()
                .map(|_| ())
                .map_err(|e| err(py, "step", e))
        })
    }

    pub fn time(&self) -> Result<f64> {
        Python::attach(|py| ext(py, "getTime", self.get_time.bind(py).call0()))
    }

    pub fn route_add(&self, id: &str, edges: &[String]) -> Result<()> {
        Python::attach(|py| {
            self.route_add
                .bind(py)
                .call1((id, PyList::new(py, edges).map_err(|e| err(py, "route", e))?))
                .map(|_| ())
                .map_err(|e| err(py, &format!("route.add {id}"), e))
        })
    }

    /// Inserts a vehicle now at a lane position of its route's first edge (front bumper).
    pub fn vehicle_add(
        &self,
        id: &str,
        route: &str,
        vtype: &str,
        depart_pos: f64,
        depart_speed: Option<f64>,
    ) -> Result<()> {
        Python::attach(|py| {
            let kw = PyDict::new(py);
            let set = |k: &str, v: String| kw.set_item(k, v);
            set("typeID", vtype.into())
                .and_then(|_| set("depart", "now".into()))
                .and_then(|_| set("departPos", format!("{depart_pos:.3}")))
                .and_then(|_| set("departSpeed", super::api::depart_speed_arg(depart_speed)))
                .and_then(|_| set("departLane", "best".into()))
                .and_then(|_| self.veh_add.bind(py).call((id, route), Some(&kw)))
                .map(|_| ())
                .map_err(|e| err(py, &format!("vehicle.add {id}"), e))
        })
    }

    pub fn vehicle_ids(&self) -> Result<Vec<String>> {
        Python::attach(|py| ext(py, "vehicle.getIDList", self.veh_ids.bind(py).call0()))
    }

    pub fn vehicle_pose(&self, id: &str) -> Result<RawPose> {
        Python::attach(|py| {
            let (x, y): (f64, f64) = ext(py, "getPosition", self.veh_pos.bind(py).call1((id,)))?;
            let angle_deg = ext(py, "getAngle", self.veh_angle.bind(py).call1((id,)))?;
            let speed = ext(py, "getSpeed", self.veh_speed.bind(py).call1((id,)))?;
            Ok(RawPose {
                x,
                y,
                angle_deg,
                speed,
            })
        })
    }

    /// Odometer since insertion (m).
    pub fn vehicle_distance(&self, id: &str) -> Result<f64> {
        Python::attach(|py| ext(py, "getDistance", self.veh_distance.bind(py).call1((id,))))
    }

    pub fn vehicle_set_speed(&self, id: &str, v: f64) -> Result<()> {
        Python::attach(|py| {
            self.veh_set_speed
                .bind(py)
                .call1((id, v))
                .map(|_| ())
                .map_err(|e| err(py, "setSpeed", e))
        })
    }

    pub fn person_set_speed(&self, id: &str, v: f64) -> Result<()> {
        Python::attach(|py| {
            self.per_set_speed
                .bind(py)
                .call1((id, v))
                .map(|_| ())
                .map_err(|e| err(py, "person.setSpeed", e))
        })
    }

    pub fn vehicle_set_previous_speed(&self, id: &str, v: f64) -> Result<()> {
        Python::attach(|py| {
            self.veh_set_prev_speed
                .bind(py)
                .call1((id, v))
                .map(|_| ())
                .map_err(|e| err(py, "setPreviousSpeed", e))
        })
    }

    pub fn vehicle_set_speed_mode(&self, id: &str, mode: i32) -> Result<()> {
        Python::attach(|py| {
            self.veh_speed_mode
                .bind(py)
                .call1((id, mode))
                .map(|_| ())
                .map_err(|e| err(py, "setSpeedMode", e))
        })
    }

    /// Speed mode 0 (no safety checks) and lane-change mode 0.
    pub fn vehicle_take_control(&self, id: &str) -> Result<()> {
        Python::attach(|py| {
            self.veh_speed_mode
                .bind(py)
                .call1((id, 0))
                .and_then(|_| self.veh_lc_mode.bind(py).call1((id, 0)))
                .map(|_| ())
                .map_err(|e| err(py, "setSpeedMode", e))
        })
    }

    pub fn vtype_decel(&self, vtype: &str) -> Result<f64> {
        Python::attach(|py| ext(py, "getDecel", self.vtype_decel.bind(py).call1((vtype,))))
    }

    pub fn vtype_min_gap(&self, vtype: &str) -> Result<f64> {
        Python::attach(|py| ext(py, "getMinGap", self.vtype_min_gap.bind(py).call1((vtype,))))
    }

    /// Adds a person now at `pos` on `edge` walking `edges` to `arrival_pos` at `speed`.
    #[allow(clippy::too_many_arguments)]
    pub fn person_add_walk(
        &self,
        id: &str,
        vtype: &str,
        edge: &str,
        pos: f64,
        edges: &[String],
        arrival_pos: f64,
        speed: f64,
    ) -> Result<()> {
        Python::attach(|py| {
            let kw = PyDict::new(py);
            kw.set_item("depart", -3)
                .and_then(|_| kw.set_item("typeID", vtype))
                .and_then(|_| self.per_add.bind(py).call((id, edge, pos), Some(&kw)))
                .and_then(|_| {
                    let kw = PyDict::new(py);
                    kw.set_item("arrivalPos", arrival_pos)?;
                    kw.set_item("speed", speed)?;
                    self.per_walk
                        .bind(py)
                        .call((id, PyList::new(py, edges)?), Some(&kw))
                })
                .map(|_| ())
                .map_err(|e| err(py, &format!("person.add {id}"), e))
        })
    }

    pub fn person_ids(&self) -> Result<Vec<String>> {
        Python::attach(|py| ext(py, "person.getIDList", self.per_ids.bind(py).call0()))
    }

    pub fn person_pose(&self, id: &str) -> Result<RawPose> {
        Python::attach(|py| {
            let (x, y): (f64, f64) = ext(py, "getPosition", self.per_pos.bind(py).call1((id,)))?;
            let angle_deg = ext(py, "getAngle", self.per_angle.bind(py).call1((id,)))?;
            let speed = ext(py, "getSpeed", self.per_speed.bind(py).call1((id,)))?;
            Ok(RawPose {
                x,
                y,
                angle_deg,
                speed,
            })
        })
    }

    /// The whole state in one entry into the interpreter: every vehicle's and person's pose
    /// (SUMO's own id objects passed back as arguments), and the odometer of `ego` (`None` when
    /// it is not in the network). Vehicles for which `skip` holds are listed without a pose.
    pub fn read_all(&self, ego: &str, skip: &dyn Fn(&str) -> bool) -> Result<StepState> {
        Python::attach(|py| {
            let e = |what: &str, x: PyErr| err(py, what, x);
            let pose = |pos: &Py<PyAny>,
                        ang: &Py<PyAny>,
                        spd: &Py<PyAny>,
                        id: &Bound<'_, PyAny>|
             -> Result<RawPose> {
                let args = PyTuple::new(py, [id]).map_err(|x| e("args", x))?;
                let (x, y): (f64, f64) = ext(py, "getPosition", pos.bind(py).call1(&args))?;
                Ok(RawPose {
                    x,
                    y,
                    angle_deg: ext(py, "getAngle", ang.bind(py).call1(&args))?,
                    speed: ext(py, "getSpeed", spd.bind(py).call1(&args))?,
                })
            };
            let mut st = StepState::default();
            let ids = self
                .veh_ids
                .bind(py)
                .call0()
                .map_err(|x| e("getIDList", x))?;
            for id in ids.try_iter().map_err(|x| e("getIDList", x))? {
                let id = id.map_err(|x| e("getIDList", x))?;
                let name = id
                    .cast::<PyString>()
                    .map_err(|x| e("getIDList", x.into()))?
                    .to_str()
                    .map_err(|x| e("getIDList", x))?
                    .to_string();
                if skip(&name) {
                    st.vehicles.push((name, None));
                    continue;
                }
                let p = pose(&self.veh_pos, &self.veh_angle, &self.veh_speed, &id)?;
                if name == ego {
                    st.ego_distance = Some(ext(
                        py,
                        "getDistance",
                        self.veh_distance.bind(py).call1((&id,)),
                    )?);
                }
                st.vehicles.push((name, Some(p)));
            }
            let ids = self
                .per_ids
                .bind(py)
                .call0()
                .map_err(|x| e("getIDList", x))?;
            for id in ids.try_iter().map_err(|x| e("getIDList", x))? {
                let id = id.map_err(|x| e("getIDList", x))?;
                let name: String = id.extract().map_err(|x| e("getIDList", x))?;
                let p = pose(&self.per_pos, &self.per_angle, &self.per_speed, &id)?;
                st.persons.push((name, p));
            }
            Ok(st)
        })
    }

    pub fn collisions(&self) -> Result<Vec<Collision>> {
        Python::attach(|py| {
            let list = self
                .get_collisions
                .bind(py)
                .call0()
                .map_err(|e| err(py, "getCollisions", e))?;
            let mut out = Vec::new();
            for c in list.try_iter().map_err(|e| err(py, "getCollisions", e))? {
                let c = c.map_err(|e| err(py, "getCollisions", e))?;
                out.push(Collision {
                    collider: ext(py, "collider", c.getattr("collider"))?,
                    victim: ext(py, "victim", c.getattr("victim"))?,
                    kind: ext(py, "type", c.getattr("type"))?,
                    lane: ext(py, "lane", c.getattr("lane"))?,
                });
            }
            Ok(out)
        })
    }

    /// Any other function of the backend module, by dotted path, for tools and tests.
    pub fn call(&self, path: &str, args: Vec<String>) -> Result<String> {
        Python::attach(|py| {
            let mut obj = self.module.bind(py).clone();
            for part in path.split('.') {
                obj = obj.getattr(part).map_err(|e| err(py, path, e))?;
            }
            let args = PyTuple::new(py, args).map_err(|e| err(py, path, e))?;
            let r = obj.call1(args).map_err(|e| err(py, path, e))?;
            Ok(r.str().map(|s| s.to_string()).unwrap_or_default())
        })
    }
}

impl SumoApi for Sumo {
    fn begin(&self, binary: &str, args: &[String]) -> Result<()> {
        Sumo::begin(self, binary, args)
    }
    fn close(&self) {
        Sumo::close(self)
    }
    fn step(&self) -> Result<()> {
        Sumo::step(self)
    }
    fn time(&self) -> Result<f64> {
        Sumo::time(self)
    }
    fn route_add(&self, id: &str, edges: &[String]) -> Result<()> {
        Sumo::route_add(self, id, edges)
    }
    fn vehicle_add(
        &self,
        id: &str,
        route: &str,
        vtype: &str,
        depart_pos: f64,
        depart_speed: Option<f64>,
    ) -> Result<()> {
        Sumo::vehicle_add(self, id, route, vtype, depart_pos, depart_speed)
    }
    fn vehicle_set_speed(&self, id: &str, v: f64) -> Result<()> {
        Sumo::vehicle_set_speed(self, id, v)
    }
    fn vehicle_set_previous_speed(&self, id: &str, v: f64) -> Result<()> {
        Sumo::vehicle_set_previous_speed(self, id, v)
    }
    fn person_set_speed(&self, id: &str, v: f64) -> Result<()> {
        Sumo::person_set_speed(self, id, v)
    }
    fn vehicle_set_speed_mode(&self, id: &str, mode: i32) -> Result<()> {
        Sumo::vehicle_set_speed_mode(self, id, mode)
    }
    fn vehicle_take_control(&self, id: &str) -> Result<()> {
        Sumo::vehicle_take_control(self, id)
    }
    fn vtype_decel_min_gap(&self, vtype: &str) -> Result<(f64, f64)> {
        Ok((self.vtype_decel(vtype)?, self.vtype_min_gap(vtype)?))
    }
    fn person_add_walk(
        &self,
        id: &str,
        vtype: &str,
        edge: &str,
        pos: f64,
        edges: &[String],
        arrival_pos: f64,
        speed: f64,
    ) -> Result<()> {
        Sumo::person_add_walk(self, id, vtype, edge, pos, edges, arrival_pos, speed)
    }
    fn read_all(&self, ego: &str, skip: &dyn Fn(&str) -> bool) -> Result<StepState> {
        Sumo::read_all(self, ego, skip)
    }
    fn collisions_with(&self, who: &str) -> Result<Option<Collision>> {
        Ok(self
            .collisions()?
            .into_iter()
            .find(|c| c.collider == who || c.victim == who))
    }
}
