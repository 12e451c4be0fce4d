//! The optional C++ backend (`sumo-cpp` feature): SUMO's C++ API (libsumocpp.so from the venv's
//! eclipse-sumo wheel) through the C shim in `shim.cpp`, with no interpreter on the hot path.
//! Like libsumo it holds one simulation per process.

use std::cell::RefCell;
use std::ffi::{CString, c_char, c_int};
use std::sync::atomic::{AtomicBool, Ordering};

use super::api::{Collision, RawPose, StepState, SumoApi};
use crate::error::{Error, Result};

unsafe extern "C" {
    fn st_last_error(buf: *mut c_char, cap: c_int) -> c_int;
    fn st_start(argc: c_int, argv: *const *const c_char) -> c_int;
    fn st_load(argc: c_int, argv: *const *const c_char) -> c_int;
    fn st_close() -> c_int;
    fn st_step() -> c_int;
    fn st_time(t: *mut f64) -> c_int;
    fn st_route_add(id: *const c_char, n: c_int, edges: *const *const c_char) -> c_int;
    fn st_vehicle_add(
        id: *const c_char,
        route: *const c_char,
        vtype: *const c_char,
        depart_pos: *const c_char,
        depart_speed: *const c_char,
    ) -> c_int;
    fn st_vehicle_set_speed(id: *const c_char, v: f64) -> c_int;
    fn st_vehicle_set_previous_speed(id: *const c_char, v: f64) -> c_int;
    fn st_person_set_speed(id: *const c_char, v: f64) -> c_int;
    fn st_vehicle_set_speed_mode(id: *const c_char, mode: c_int) -> c_int;
    fn st_vehicle_take_control(id: *const c_char) -> c_int;
    fn st_vtype(vtype: *const c_char, decel: *mut f64, min_gap: *mut f64) -> c_int;
    fn st_person_add_walk(
        id: *const c_char,
        vtype: *const c_char,
        edge: *const c_char,
        pos: f64,
        n: c_int,
        edges: *const *const c_char,
        arrival: f64,
        speed: f64,
    ) -> c_int;
    fn st_read(
        kind: c_int,
        skip: *const c_char,
        ids: *mut c_char,
        ids_cap: c_int,
        poses: *mut f64,
        cap: c_int,
        n: *mut c_int,
    ) -> c_int;
    fn st_collision_with(who: *const c_char, out: *mut c_char, cap: c_int) -> c_int;
}

static STARTED: AtomicBool = AtomicBool::new(false);

fn last_error() -> String {
    let mut buf = vec![0u8; 4096];
    // SAFETY: the buffer has the capacity passed; the shim NUL-terminates within it.
    let n = unsafe { st_last_error(buf.as_mut_ptr().cast(), buf.len() as c_int) };
    buf.truncate(n.max(0) as usize);
    String::from_utf8_lossy(&buf).into_owned()
}

fn check(rc: c_int, what: &str) -> Result<()> {
    if rc == 0 {
        Ok(())
    } else {
        Err(Error::Other(format!("SUMO {what}: {}", last_error())))
    }
}

fn cs(s: &str) -> Result<CString> {
    CString::new(s).map_err(|_| Error::InvalidArgument(format!("NUL in SUMO argument {s:?}")))
}

/// C strings and the pointer array the shim takes for a list.
fn cs_list(items: &[String]) -> Result<(Vec<CString>, Vec<*const c_char>)> {
    let owned: Vec<CString> = items.iter().map(|s| cs(s)).collect::<Result<_>>()?;
    let ptrs = owned.iter().map(|c| c.as_ptr()).collect();
    Ok((owned, ptrs))
}

/// Handles on SUMO's C++ API.
pub struct SumoCpp {
    /// Buffers reused every step: ids, poses.
    buf: RefCell<(Vec<u8>, Vec<f64>)>,
}

impl SumoCpp {
    pub fn open() -> Result<Self> {
        Ok(SumoCpp {
            buf: RefCell::new((vec![0u8; 1 << 16], vec![0.0; 5 * 2048])),
        })
    }

    fn read(&self, kind: c_int, skip: &str) -> Result<Vec<(String, [f64; 5])>> {
        let skip = cs(skip)?;
        let mut b = self.buf.borrow_mut();
        let (ids, poses) = &mut *b;
        let mut n: c_int = 0;
        // SAFETY: both buffers are valid for the capacities passed.
        let rc = unsafe {
            st_read(
                kind,
                skip.as_ptr(),
                ids.as_mut_ptr().cast(),
                ids.len() as c_int,
                poses.as_mut_ptr(),
                poses.len() as c_int,
                &mut n,
            )
        };
        check(rc, "getIDList")?;
        let end = ids.iter().position(|&c| c == 0).unwrap_or(ids.len());
        let text = std::str::from_utf8(&ids[..end])
            .map_err(|_| Error::Other("SUMO returned a non-UTF-8 id".into()))?;
        Ok(text
            .split('\n')
            .filter(|s| !s.is_empty())
            .zip(poses.chunks_exact(5))
            .take(n as usize)
            .map(|(id, p)| (id.to_string(), [p[0], p[1], p[2], p[3], p[4]]))
            .collect())
    }
}

impl SumoApi for SumoCpp {
    fn begin(&self, binary: &str, args: &[String]) -> Result<()> {
        let first = !STARTED.load(Ordering::SeqCst);
        let mut full = Vec::new();
        if first {
            full.push(binary.to_string());
        }
        full.extend_from_slice(args);
        let (_own, ptrs) = cs_list(&full)?;
        // SAFETY: `ptrs` points into `_own`, alive for the call.
        let rc = unsafe {
            if first {
                st_start(ptrs.len() as c_int, ptrs.as_ptr())
            } else {
                st_load(ptrs.len() as c_int, ptrs.as_ptr())
            }
        };
        if rc == 0 {
            STARTED.store(true, Ordering::SeqCst);
            Ok(())
        } else {
            let msg = last_error();
            STARTED.store(false, Ordering::SeqCst);
            // SAFETY: plain call; closing a failed simulation is harmless.
            unsafe { st_close() };
            Err(Error::Other(format!(
                "SUMO could not load {}: {}",
                args.join(" "),
                msg.trim()
            )))
        }
    }

    fn close(&self) {
        if STARTED.swap(false, Ordering::SeqCst) {
            // SAFETY: plain call.
            unsafe { st_close() };
        }
    }

    fn step(&self) -> Result<()> {
        // SAFETY: plain call.
        check(unsafe { st_step() }, "step")
    }

    fn time(&self) -> Result<f64> {
        let mut t = 0.0;
        // SAFETY: valid out pointer.
        check(unsafe { st_time(&mut t) }, "getTime")?;
        Ok(t)
    }

    fn route_add(&self, id: &str, edges: &[String]) -> Result<()> {
        let id_c = cs(id)?;
        let (_own, ptrs) = cs_list(edges)?;
        // SAFETY: pointers alive for the call.
        let rc = unsafe { st_route_add(id_c.as_ptr(), ptrs.len() as c_int, ptrs.as_ptr()) };
        check(rc, &format!("route.add {id}"))
    }

    fn vehicle_add(
        &self,
        id: &str,
        route: &str,
        vtype: &str,
        depart_pos: f64,
        depart_speed: Option<f64>,
    ) -> Result<()> {
        let (i, r, t) = (cs(id)?, cs(route)?, cs(vtype)?);
        let (p, v) = (
            cs(&format!("{depart_pos:.3}"))?,
            cs(&super::api::depart_speed_arg(depart_speed))?,
        );
        // SAFETY: pointers alive for the call.
        let rc =
            unsafe { st_vehicle_add(i.as_ptr(), r.as_ptr(), t.as_ptr(), p.as_ptr(), v.as_ptr()) };
        check(rc, &format!("vehicle.add {id}"))
    }

    fn vehicle_set_speed(&self, id: &str, v: f64) -> Result<()> {
        let i = cs(id)?;
        // SAFETY: pointer alive for the call.
        check(unsafe { st_vehicle_set_speed(i.as_ptr(), v) }, "setSpeed")
    }

    fn vehicle_set_previous_speed(&self, id: &str, v: f64) -> Result<()> {
        let i = cs(id)?;
        // SAFETY: pointer alive for the call.
        check(
            unsafe { st_vehicle_set_previous_speed(i.as_ptr(), v) },
            "setPreviousSpeed",
        )
    }

    fn person_set_speed(&self, id: &str, v: f64) -> Result<()> {
        let i = cs(id)?;
        // SAFETY: pointer alive for the call.
        check(
            unsafe { st_person_set_speed(i.as_ptr(), v) },
            "person.setSpeed",
        )
    }

    fn vehicle_set_speed_mode(&self, id: &str, mode: i32) -> Result<()> {
        let i = cs(id)?;
        // SAFETY: pointer alive for the call.
        check(
            unsafe { st_vehicle_set_speed_mode(i.as_ptr(), mode) },
            "setSpeedMode",
        )
    }

    fn vehicle_take_control(&self, id: &str) -> Result<()> {
        let i = cs(id)?;
        // SAFETY: pointer alive for the call.
        check(
            unsafe { st_vehicle_take_control(i.as_ptr()) },
            "setSpeedMode",
        )
    }

    fn vtype_decel_min_gap(&self, vtype: &str) -> Result<(f64, f64)> {
        let t = cs(vtype)?;
        let (mut d, mut g) = (0.0, 0.0);
        // SAFETY: pointers valid for the call.
        check(
            unsafe { st_vtype(t.as_ptr(), &mut d, &mut g) },
            "vehicletype",
        )?;
        Ok((d, g))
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
        let (i, t, e) = (cs(id)?, cs(vtype)?, cs(edge)?);
        let (_own, ptrs) = cs_list(edges)?;
        // SAFETY: pointers alive for the call.
        let rc = unsafe {
            st_person_add_walk(
                i.as_ptr(),
                t.as_ptr(),
                e.as_ptr(),
                pos,
                ptrs.len() as c_int,
                ptrs.as_ptr(),
                arrival_pos,
                speed,
            )
        };
        check(rc, &format!("person.add {id}"))
    }

    fn read_all(&self, ego: &str, skip: &dyn Fn(&str) -> bool) -> Result<StepState> {
        // The C++ getters are cheap: every vehicle is read (`skip` only saves Python calls).
        let _ = skip;
        let mut st = StepState::default();
        for (id, p) in self.read(0, "")? {
            if id == ego {
                st.ego_distance = Some(p[4]);
            }
            let pose = RawPose {
                x: p[0],
                y: p[1],
                angle_deg: p[2],
                speed: p[3],
            };
            st.vehicles.push((id, Some(pose)));
        }
        for (id, p) in self.read(1, "")? {
            st.persons.push((
                id,
                RawPose {
                    x: p[0],
                    y: p[1],
                    angle_deg: p[2],
                    speed: p[3],
                },
            ));
        }
        Ok(st)
    }

    fn collisions_with(&self, who: &str) -> Result<Option<Collision>> {
        let w = cs(who)?;
        let mut out = vec![0u8; 4096];
        // SAFETY: buffer valid for its capacity.
        let rc = unsafe { st_collision_with(w.as_ptr(), out.as_mut_ptr().cast(), 4096) };
        check(rc, "getCollisions")?;
        let end = out.iter().position(|&c| c == 0).unwrap_or(out.len());
        if end == 0 {
            return Ok(None);
        }
        let text = String::from_utf8_lossy(&out[..end]).into_owned();
        let f: Vec<&str> = text.split('\n').collect();
        Ok(Some(Collision {
            collider: f.first().unwrap_or(&"").to_string(),
            victim: f.get(1).unwrap_or(&"").to_string(),
            kind: f.get(2).unwrap_or(&"").to_string(),
            lane: f.get(3).unwrap_or(&"").to_string(),
        }))
    }
}
