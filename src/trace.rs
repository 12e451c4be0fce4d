//! The per-step, per-entity CSV trace of an episode (`safeturn run --trace`): the ground truth
//! (ego, cars, pedestrians) and the observation (`obs_car`, `obs_pedestrian`) of every step,
//! and the final state.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::eval::{Controller, run_episode};
use crate::geometry::Vec2;
use crate::map::Map;
use crate::params::Params;
use crate::scene::{EntityId, Outcome, Scene};
use crate::world::World;

/// CSV trace: one row per step and entity.
pub struct TraceWriter {
    path: PathBuf,
    w: csv::Writer<std::fs::File>,
}

impl TraceWriter {
    /// Creates the file and writes the header row.
    pub fn create(path: &std::path::Path) -> Result<Self> {
        let f = std::fs::File::create(path).map_err(|e| Error::Write {
            path: path.into(),
            source: e,
        })?;
        let mut w = csv::Writer::from_writer(f);
        w.write_record([
            "step",
            "time_s",
            "kind",
            "id",
            "x",
            "y",
            "heading",
            "speed",
            "route",
            "s",
            "ego_accel",
        ])
        .map_err(|e| Error::Other(e.to_string()))?;
        Ok(Self {
            path: path.into(),
            w,
        })
    }

    /// Writes the rows of one scene; `observed` marks an observation (kinds `obs_car`,
    /// `obs_pedestrian`; the ego row is written for the ground truth only).
    pub fn write_scene(
        &mut self,
        map: &Map,
        scene: &Scene,
        accel: f64,
        observed: bool,
    ) -> Result<()> {
        let t = format!("{:.1}", f64::from(scene.step) * 0.1);
        let step = scene.step.to_string();
        let f = |x: f64| format!("{x:.3}");
        let a = if accel.is_nan() {
            String::new()
        } else {
            f(accel)
        };
        let path = self.path.clone();
        let w = &mut self.w;
        let mut row = |kind: &str,
                       id: EntityId,
                       pos: Vec2,
                       heading: f64,
                       speed: f64,
                       along: &str,
                       s: &str,
                       accel: &str| {
            w.write_record([
                step.as_str(),
                &t,
                kind,
                &id.to_string(),
                &f(pos.x),
                &f(pos.y),
                &f(heading),
                &f(speed),
                along,
                s,
                accel,
            ])
            .map_err(|e| Error::Other(format!("{}: {e}", path.display())))
        };
        let (car_kind, ped_kind) = if observed {
            ("obs_car", "obs_pedestrian")
        } else {
            ("car", "pedestrian")
        };
        let e = &scene.ego;
        if !observed {
            row(
                "ego",
                0,
                e.pos,
                e.heading,
                e.speed,
                &map.ego().id,
                &f(e.s),
                &a,
            )?;
        }
        for c in &scene.cars {
            let (route, s) = c
                .route
                .map(|(r, s)| (map.routes[r].id.clone(), f(s)))
                .unwrap_or_default();
            row(car_kind, c.id, c.pos, c.heading, c.speed, &route, &s, "")?;
        }
        for p in &scene.pedestrians {
            let (cr, s) =
                p.on.map(|o| (map.crossings[o.crossing].id.clone(), f(o.s)))
                    .unwrap_or_default();
            row(ped_kind, p.id, p.pos, p.heading, p.speed, &cr, &s, "")?;
        }
        Ok(())
    }

    /// Flushes the file.
    pub fn finish(mut self) -> Result<()> {
        self.w.flush().map_err(|e| Error::Write {
            path: self.path.clone(),
            source: e,
        })
    }
}

/// Runs one episode with [`run_episode`] (`map` is the world's), writing its trace to `trace` if given: per step the
/// ground truth with the chosen acceleration and the observation, then the final state.
pub fn run_traced(
    world: &mut dyn World,
    ctl: Controller<'_>,
    map: &Map,
    params: &Params,
    seed: u64,
    trace: Option<&Path>,
) -> Result<(Outcome, u32)> {
    let mut writer = match trace {
        Some(p) => Some(TraceWriter::create(p)?),
        None => None,
    };
    let mut werr = None;
    let (outcome, steps) = run_episode(world, ctl, params, seed, |v| {
        if let Some(tw) = writer.as_mut() {
            let r = tw
                .write_scene(map, v.truth, params.ego_actions[v.action], false)
                .and_then(|_| tw.write_scene(map, &v.observation.scene, f64::NAN, true));
            if let Err(e) = r {
                werr.get_or_insert(e);
            }
        }
    })?;
    if let Some(e) = werr {
        return Err(e);
    }
    if let Some(mut tw) = writer {
        tw.write_scene(map, world.scene(), f64::NAN, false)?;
        tw.finish()?;
    }
    Ok((outcome, steps))
}
