//! A picture of one step of an episode, as a hand-written SVG: the net's lanes, sidewalks,
//! crossings and junction, the buildings, the ego, the true and the observed road users,
//! phantoms, and the sight lines from the ego's front bumper (green: visible, red dashed:
//! blocked by a building).

use std::fmt::Write;
use std::sync::Arc;

use crate::belief::UpdaterSpec;
use crate::error::Result;
use crate::eval::{Controller, run_episode};
use crate::geometry::{OrientedBox, Vec2};
use crate::map::{LaneKind, Map};
use crate::params::Params;
use crate::policy::PolicyKind;
use crate::scenario::Scenario;
use crate::scene::Scene;
use crate::sensor::{Observation, Sensor, SightLine, TargetKind, ego_front, is_phantom};
use crate::world::MirrorWorld;

/// Everything drawn for one step.
#[derive(Debug, Clone)]
pub struct Frame {
    pub truth: Scene,
    pub observation: Observation,
    pub sight_lines: Vec<SightLine>,
}

/// Runs the episode of `seed` on the mirror and keeps step `step` (or the last step before the
/// episode ended).
#[allow(clippy::too_many_arguments)]
pub fn capture(
    map: &Arc<Map>,
    params: &Params,
    scenario: &Scenario,
    policy: PolicyKind,
    ctx: &crate::policy::PolicyContext,
    updater: impl Into<UpdaterSpec>,
    seed: u64,
    step: u32,
) -> Result<Frame> {
    let updater: UpdaterSpec = updater.into();
    let mut world = MirrorWorld::new(map.clone(), *params, scenario.clone());
    let mut sensor = Sensor::new(scenario.sensor)?;
    let mut upd = updater.build(&scenario.sensor)?;
    let mut pol = policy.build(ctx)?;
    let mut frame: Option<Frame> = None;
    let ctl = Controller {
        sensor: &mut sensor,
        updater: upd.as_mut(),
        policy: pol.as_mut(),
    };
    run_episode(&mut world, ctl, params, seed, |v| {
        if v.truth.step <= step {
            frame = Some(Frame {
                truth: v.truth.clone(),
                observation: v.observation.clone(),
                sight_lines: crate::sensor::sight_lines(map, v.truth),
            });
        }
    })?;
    frame
        .ok_or_else(|| crate::error::Error::Other("the episode ended before its first step".into()))
}

/// Pixels per metre and the margins of the drawing.
const SCALE: f64 = 12.0;
const MARGIN: f64 = 3.0;
const LEGEND_W: f64 = 270.0;
const TITLE_H: f64 = 30.0;

struct Canvas {
    x0: f64,
    y1: f64,
    out: String,
}

impl Canvas {
    fn px(&self, p: Vec2) -> (f64, f64) {
        ((p.x - self.x0) * SCALE, TITLE_H + (self.y1 - p.y) * SCALE)
    }

    fn points(&self, pts: &[Vec2]) -> String {
        pts.iter()
            .map(|&p| {
                let (x, y) = self.px(p);
                format!("{x:.1},{y:.1}")
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    fn polyline(&mut self, pts: &[Vec2], style: &str) {
        let pts = self.points(pts);
        let _ = writeln!(
            self.out,
            r#"<polyline points="{pts}" fill="none" {style}/>"#
        );
    }

    fn polygon(&mut self, pts: &[Vec2], style: &str) {
        let pts = self.points(pts);
        let _ = writeln!(self.out, r#"<polygon points="{pts}" {style}/>"#);
    }

    fn line(&mut self, a: Vec2, b: Vec2, style: &str) {
        let ((x1, y1), (x2, y2)) = (self.px(a), self.px(b));
        let _ = writeln!(
            self.out,
            r#"<line x1="{x1:.1}" y1="{y1:.1}" x2="{x2:.1}" y2="{y2:.1}" {style}/>"#
        );
    }

    fn text(&mut self, p: Vec2, dx: f64, dy: f64, size: f64, s: &str) {
        let (x, y) = self.px(p);
        let _ = writeln!(
            self.out,
            r#"<text x="{:.1}" y="{:.1}" font-size="{size}" font-family="sans-serif">{}</text>"#,
            x + dx,
            y + dy,
            escape(s)
        );
    }

    fn boxed(&mut self, b: &OrientedBox, style: &str) {
        self.polygon(&b.corners(), style);
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

const CAR_FILL: &str = "#f28e2b";
const PED_FILL: &str = "#b07aa1";
const OBS_STROKE: &str = "#1b7837";
const PHANTOM_STROKE: &str = "#e7298a";

/// The SVG of a frame.
pub fn svg(map: &Map, frame: &Frame, title: &str) -> String {
    let (x0, x1, y0, y1) = bounds(map);
    let w = (x1 - x0) * SCALE;
    let legend_h = 60.0 + 9.0 * 24.0 + 3.0 * 18.0 + 16.0 * frame.sight_lines.len() as f64 + 30.0;
    let h = ((y1 - y0) * SCALE).max(legend_h);
    let mut cv = Canvas {
        x0,
        y1,
        out: String::new(),
    };
    let (tw, th) = (w + LEGEND_W, h + TITLE_H);
    let _ = writeln!(
        cv.out,
        r##"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="{tw:.0}" height="{th:.0}" viewBox="0 0 {tw:.0} {th:.0}">
<defs><pattern id="hatch" width="8" height="8" patternUnits="userSpaceOnUse" patternTransform="rotate(45)"><rect width="8" height="8" fill="#9e9e9e"/><line x1="0" y1="0" x2="0" y2="8" stroke="#555" stroke-width="3"/></pattern></defs>
<clipPath id="map"><rect x="0" y="{TITLE_H}" width="{w:.0}" height="{h:.0}"/></clipPath>
<rect width="{tw:.0}" height="{th:.0}" fill="white"/>
<rect x="0" y="{TITLE_H}" width="{w:.0}" height="{h:.0}" fill="#dfe8d5"/>
<g clip-path="url(#map)">"##
    );

    draw_net(&mut cv, map, frame.truth.ego.pos);

    // Buildings.
    for o in &frame.truth.obstacles {
        cv.polygon(
            &o.polygon,
            r##"fill="url(#hatch)" stroke="#333" stroke-width="1.5""##,
        );
        let centre = o.polygon.iter().fold(Vec2::zeros(), |a, &p| a + p) / o.polygon.len() as f64;
        cv.text(centre, -30.0, 4.0, 11.0, &o.id);
    }

    // Sight lines under the road users.
    for l in &frame.sight_lines {
        let style = if l.visible {
            r##"stroke="#2ca02c" stroke-width="1.5" opacity="0.8""##
        } else {
            r##"stroke="#d62728" stroke-width="2" stroke-dasharray="7 4""##
        };
        cv.line(l.from, l.to, style);
    }

    // Ground truth.
    let truth = &frame.truth;
    cv.boxed(
        &truth.ego_box(map),
        r##"fill="#1f77b4" stroke="#0b3c61" stroke-width="1.5""##,
    );
    cv.text(truth.ego.pos, 12.0, 4.0, 11.0, "ego");
    let front = ego_front(map, &truth.ego);
    let (fx, fy) = cv.px(front);
    let _ = writeln!(
        cv.out,
        r##"<circle cx="{fx:.1}" cy="{fy:.1}" r="3" fill="yellow" stroke="black"/>"##
    );
    for car in &truth.cars {
        cv.boxed(
            &Scene::car_box(map, car),
            &format!(r##"fill="{CAR_FILL}" stroke="#7f4510" stroke-width="1""##),
        );
        cv.text(car.pos, 10.0, -8.0, 11.0, &format!("car {}", car.id));
    }
    for p in &truth.pedestrians {
        cv.boxed(
            &Scene::pedestrian_box(map, p),
            &format!(r##"fill="{PED_FILL}" stroke="#5b3553" stroke-width="1""##),
        );
        cv.text(p.pos, 7.0, -6.0, 10.0, &format!("ped {}", p.id));
    }

    // Observations (hollow, dashed) and phantoms.
    let obs = &frame.observation.scene;
    for car in &obs.cars {
        let (stroke, label) = if is_phantom(car.id) {
            (PHANTOM_STROKE, format!("phantom car {}", car.id))
        } else {
            (OBS_STROKE, String::new())
        };
        cv.boxed(
            &Scene::car_box(map, car),
            &format!(r##"fill="none" stroke="{stroke}" stroke-width="2" stroke-dasharray="4 3""##),
        );
        if !label.is_empty() {
            cv.text(car.pos, 10.0, 14.0, 10.0, &label);
        }
    }
    for p in &obs.pedestrians {
        let (stroke, label) = if is_phantom(p.id) {
            (PHANTOM_STROKE, format!("phantom ped {}", p.id))
        } else {
            (OBS_STROKE, String::new())
        };
        cv.boxed(
            &Scene::pedestrian_box(map, p),
            &format!(r##"fill="none" stroke="{stroke}" stroke-width="2" stroke-dasharray="3 2""##),
        );
        if !label.is_empty() {
            cv.text(p.pos, 7.0, 12.0, 10.0, &label);
        }
    }

    cv.out.push_str("</g>\n");
    let _ = writeln!(
        cv.out,
        r#"<text x="8" y="20" font-size="15" font-family="sans-serif" font-weight="bold">{}</text>"#,
        escape(title)
    );

    // Legend.
    let lx = w + 14.0;
    let mut ly = TITLE_H + 20.0;
    let rect = |fill: &str, stroke: &str, dash: &str| {
        format!(
            r#"<rect x="{lx:.1}" y="-6" width="28" height="12" fill="{fill}" stroke="{stroke}" stroke-width="2" {dash}/>"#
        )
    };
    let ln = |stroke: &str, dash: &str| {
        format!(
            r#"<line x1="{lx:.1}" y1="0" x2="{:.1}" y2="0" stroke="{stroke}" stroke-width="2" {dash}/>"#,
            lx + 28.0
        )
    };
    let items = [
        (
            rect("#1f77b4", "#0b3c61", ""),
            "ego (yellow dot: front bumper)",
        ),
        (rect(CAR_FILL, "#7f4510", ""), "car, ground truth"),
        (rect(PED_FILL, "#5b3553", ""), "pedestrian, ground truth"),
        (
            rect("none", OBS_STROKE, r#"stroke-dasharray="4 3""#),
            "observed (noisy) position",
        ),
        (
            rect("none", PHANTOM_STROKE, r#"stroke-dasharray="4 3""#),
            "phantom (false positive)",
        ),
        (rect("url(#hatch)", "#333", ""), "building (occluder)"),
        (ln("#2ca02c", ""), "sight line, visible"),
        (
            ln("#d62728", r#"stroke-dasharray="7 4""#),
            "sight line, blocked",
        ),
        (
            format!(
                r##"<rect x="{lx:.1}" y="-6" width="28" height="12" fill="#5a5a5a"/><line x1="{lx:.1}" y1="0" x2="{:.1}" y2="0" stroke="white" stroke-width="8" stroke-dasharray="4 4"/>"##,
                lx + 28.0
            ),
            "crossing",
        ),
    ];
    for (swatch, label) in items {
        let _ = writeln!(
            cv.out,
            r#"<g transform="translate(0,{ly:.1})">{swatch}<text x="{:.1}" y="4" font-size="12" font-family="sans-serif">{}</text></g>"#,
            lx + 40.0,
            escape(label)
        );
        ly += 24.0;
    }
    ly += 10.0;
    let blocked = frame.sight_lines.iter().filter(|l| !l.visible).count();
    let counts = [
        format!(
            "road users: {} cars, {} pedestrians",
            truth.cars.len(),
            truth.pedestrians.len()
        ),
        format!(
            "occluded: {blocked}, observed: {}, phantoms: {}",
            frame.observation.real_count(),
            frame.observation.phantom_count()
        ),
        format!(
            "ego speed {:.1} m/s, s = {:.1} m",
            truth.ego.speed, truth.ego.s
        ),
    ];
    for s in counts {
        let _ = writeln!(
            cv.out,
            r#"<text x="{lx:.1}" y="{ly:.1}" font-size="12" font-family="sans-serif">{}</text>"#,
            escape(&s)
        );
        ly += 18.0;
    }
    for l in &frame.sight_lines {
        let what = match l.kind {
            TargetKind::Car => "car",
            TargetKind::Pedestrian => "ped",
        };
        let detected = frame.observation.ids().any(|id| id == l.id);
        let _ = writeln!(
            cv.out,
            r#"<text x="{lx:.1}" y="{ly:.1}" font-size="11" font-family="sans-serif">{what} {}: {}, {}</text>"#,
            l.id,
            if l.visible { "visible" } else { "occluded" },
            if detected { "detected" } else { "not detected" }
        );
        ly += 16.0;
    }
    let _ = writeln!(
        cv.out,
        r##"<text x="{lx:.1}" y="{:.1}" font-size="10" font-family="sans-serif" fill="#555">scale {SCALE} px/m; dotted square: the ±{} m window</text>"##,
        th - 10.0,
        map.window
    );
    cv.out.push_str("</svg>\n");
    cv.out
}

/// The drawn area: the part of the window the net's lanes cover, plus a margin.
fn bounds(map: &Map) -> (f64, f64, f64, f64) {
    let c = map.junction.center;
    let wn = map.window;
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for l in &map.lanes {
        for p in l.shape.points() {
            let (x, y) = (p.x.clamp(c.x - wn, c.x + wn), p.y.clamp(c.y - wn, c.y + wn));
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
    }
    (x0 - MARGIN, x1 + MARGIN, y0 - MARGIN, y1 + MARGIN)
}

/// Walking areas, sidewalks, roads, junction, crossings, centre lines and the window.
fn draw_net(cv: &mut Canvas, map: &Map, ego_pos: Vec2) {
    let c = map.junction.center;
    let wn = map.window;
    for l in map.lanes.iter().filter(|l| l.kind == LaneKind::WalkingArea) {
        cv.polygon(l.shape.points(), r##"fill="#c8c8c8" stroke="none""##);
    }
    for l in map.lanes.iter().filter(|l| l.kind == LaneKind::Sidewalk) {
        let style = format!(
            r##"stroke="#c8c8c8" stroke-width="{:.1}" stroke-linecap="butt""##,
            l.width * SCALE
        );
        cv.polyline(l.shape.points(), &style);
    }
    cv.polygon(&map.junction.shape, r##"fill="#5a5a5a" stroke="none""##);
    for l in map
        .lanes
        .iter()
        .filter(|l| matches!(l.kind, LaneKind::Road | LaneKind::Internal))
    {
        let style = format!(
            r##"stroke="#5a5a5a" stroke-width="{:.1}" stroke-linecap="butt""##,
            l.width * SCALE
        );
        cv.polyline(l.shape.points(), &style);
    }
    for cr in &map.crossings {
        let road = &map.lanes[cr.lane];
        let style = format!(
            r##"stroke="white" stroke-width="{:.1}" stroke-dasharray="{:.1} {:.1}" opacity="0.9""##,
            cr.width * SCALE,
            0.5 * SCALE,
            0.5 * SCALE
        );
        cv.polyline(road.shape.points(), &style);
        // Label beyond the end of the path farther from the ego.
        let ego = ego_pos;
        let (a, b) = (cr.path.point_at(0.0), cr.path.point_at(cr.path.length()));
        let (end, dir) = if (a - ego).norm() > (b - ego).norm() {
            (a, -crate::geometry::unit(cr.path.heading_at(0.0)))
        } else {
            (
                b,
                crate::geometry::unit(cr.path.heading_at(cr.path.length())),
            )
        };
        let at = end + dir * 1.2;
        cv.text(at, -12.0, 4.0, 10.0, &cr.id);
    }
    for l in map.lanes.iter().filter(|l| l.kind == LaneKind::Road) {
        cv.polyline(
            l.shape.points(),
            r##"stroke="#f5f5f5" stroke-width="1" stroke-dasharray="6 6""##,
        );
    }
    // Window.
    cv.polygon(
        &[
            Vec2::new(c.x - wn, c.y - wn),
            Vec2::new(c.x + wn, c.y - wn),
            Vec2::new(c.x + wn, c.y + wn),
            Vec2::new(c.x - wn, c.y + wn),
        ],
        r##"fill="none" stroke="#888" stroke-width="1" stroke-dasharray="3 5""##,
    );
}

/// One frame of a belief picture.
#[derive(Debug, Clone)]
pub struct BeliefFrame {
    pub truth: Scene,
    pub observation: Observation,
    pub belief: crate::belief::Belief,
}

/// Runs an episode with the updater of `spec`, the ego waiting at the stop line (`stay`) or
/// driving the rule-based policy on the belief, and keeps the listed steps.
pub fn capture_belief(
    map: &Arc<Map>,
    params: &Params,
    scenario: &Scenario,
    spec: &UpdaterSpec,
    seed: u64,
    stay: bool,
    steps: &[u32],
) -> Result<Vec<BeliefFrame>> {
    use crate::policy::Policy;
    use crate::world::World;
    let mut world = MirrorWorld::new(map.clone(), *params, scenario.clone());
    let mut sensor = Sensor::new(scenario.sensor)?;
    let mut upd = spec.build(&scenario.sensor)?;
    let mut pol = crate::policy::RuleBased;
    world.reset(seed)?;
    sensor.reset(seed);
    upd.reset(seed);
    let last = steps.iter().copied().max().unwrap_or(0);
    let mut out = Vec::new();
    while !world.outcome().is_terminal() && world.scene().step <= last {
        let obs = sensor.observe(map, world.scene());
        upd.update(map, &obs);
        if steps.contains(&world.scene().step) {
            out.push(BeliefFrame {
                truth: world.scene().clone(),
                observation: obs.clone(),
                belief: upd.belief().clone(),
            });
        }
        let a = if stay {
            0.0
        } else {
            params.ego_actions[pol.act(map, params, upd.belief())]
        };
        world.step(a)?;
    }
    if out.is_empty() {
        return Err(crate::error::Error::Other(
            "the episode ended before the first requested frame".into(),
        ));
    }
    Ok(out)
}

const HYP_FILL: &str = "#1f5fd6";

/// The paper's Fig. 4: one panel per frame with the building, the true car (filled), its
/// detection (dashed), every hypothesis of every car track (blue dots, the track's mean as a
/// blue outline) and, right of each panel, a presence gauge per car track.
pub fn belief_svg(map: &Map, frames: &[BeliefFrame], title: &str) -> String {
    let (x0, x1, y0, y1) = bounds(map);
    let (pw, ph) = ((x1 - x0) * SCALE, (y1 - y0) * SCALE);
    let gauge_w = 150.0;
    let cols = frames.len().clamp(1, 3);
    let rows = frames.len().div_ceil(cols).max(1);
    let zoom = 0.55;
    let (cw, ch) = ((pw + gauge_w) * zoom, (ph + 30.0) * zoom);
    let (tw, th) = (cw * cols as f64, ch * rows as f64 + TITLE_H + 50.0);
    let mut out = format!(
        r##"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="{tw:.0}" height="{th:.0}" viewBox="0 0 {tw:.0} {th:.0}">
<defs><pattern id="hatch" width="8" height="8" patternUnits="userSpaceOnUse" patternTransform="rotate(45)"><rect width="8" height="8" fill="#9e9e9e"/><line x1="0" y1="0" x2="0" y2="8" stroke="#555" stroke-width="3"/></pattern></defs>
<rect width="{tw:.0}" height="{th:.0}" fill="white"/>
<text x="8" y="20" font-size="15" font-family="sans-serif" font-weight="bold">{}</text>
"##,
        escape(title)
    );
    for (i, f) in frames.iter().enumerate() {
        let (cx, cy) = ((i % cols) as f64 * cw, TITLE_H + (i / cols) as f64 * ch);
        let mut cv = Canvas {
            x0,
            y1,
            out: String::new(),
        };
        let _ = writeln!(
            cv.out,
            r##"<g transform="translate({cx:.1},{cy:.1}) scale({zoom})"><clipPath id="p{i}"><rect x="0" y="{TITLE_H}" width="{pw:.0}" height="{ph:.0}"/></clipPath><rect x="0" y="{TITLE_H}" width="{pw:.0}" height="{ph:.0}" fill="#dfe8d5"/><g clip-path="url(#p{i})">"##
        );
        draw_net(&mut cv, map, f.truth.ego.pos);
        for o in &f.truth.obstacles {
            cv.polygon(
                &o.polygon,
                r##"fill="url(#hatch)" stroke="#333" stroke-width="1.5""##,
            );
        }
        for l in crate::sensor::sight_lines(map, &f.truth) {
            if l.kind == TargetKind::Car {
                let style = if l.visible {
                    r##"stroke="#2ca02c" stroke-width="1.5" opacity="0.7""##
                } else {
                    r##"stroke="#d62728" stroke-width="2" stroke-dasharray="7 4""##
                };
                cv.line(l.from, l.to, style);
            }
        }
        cv.boxed(
            &f.truth.ego_box(map),
            r##"fill="#1f77b4" stroke="#0b3c61" stroke-width="1.5""##,
        );
        for car in &f.truth.cars {
            cv.boxed(
                &Scene::car_box(map, car),
                &format!(r##"fill="{CAR_FILL}" stroke="#7f4510" stroke-width="1""##),
            );
        }
        for car in &f.observation.scene.cars {
            let stroke = if is_phantom(car.id) {
                PHANTOM_STROKE
            } else {
                OBS_STROKE
            };
            cv.boxed(
                &Scene::car_box(map, car),
                &format!(
                    r##"fill="none" stroke="{stroke}" stroke-width="3" stroke-dasharray="5 3""##
                ),
            );
        }
        for t in f.belief.car_tracks() {
            if !t.reported(f.belief.threshold()) {
                continue;
            }
            for h in t.hyps.iter().flatten() {
                let (x, y) = cv.px(h.pos);
                let _ = writeln!(
                    cv.out,
                    r##"<circle cx="{x:.1}" cy="{y:.1}" r="5" fill="{HYP_FILL}" fill-opacity="0.75" stroke="white" stroke-width="1"/>"##
                );
            }
        }
        for car in &f.belief.most_likely().cars {
            cv.boxed(
                &Scene::car_box(map, car),
                &format!(r##"fill="none" stroke="{HYP_FILL}" stroke-width="2""##),
            );
        }
        cv.out.push_str("</g>\n");
        let _ = writeln!(
            cv.out,
            r##"<text x="6" y="{:.1}" font-size="22" font-family="sans-serif">t = {:.1} s</text>"##,
            TITLE_H + 26.0,
            f64::from(f.truth.step) * 0.1
        );
        // Gauges: one per car track (hidden-entity trackers first), presence as fill.
        let mut tracks: Vec<_> = f.belief.car_tracks().iter().collect();
        tracks.sort_by_key(|t| std::cmp::Reverse(t.id));
        for (k, t) in tracks.iter().take(3).enumerate() {
            let gx = pw + 12.0 + 46.0 * k as f64;
            let (gy, gh) = (TITLE_H + 40.0, ph - 120.0);
            let fill = t.presence.clamp(0.0, 1.0) * gh;
            let label = if crate::belief::is_hidden(t.id) {
                "hid.".to_string()
            } else if is_phantom(t.id) {
                "phantom".to_string()
            } else {
                format!("id {}", t.id)
            };
            let _ = writeln!(
                cv.out,
                r##"<rect x="{gx:.1}" y="{gy:.1}" width="30" height="{gh:.1}" fill="white" stroke="#333" stroke-width="2"/><rect x="{gx:.1}" y="{:.1}" width="30" height="{fill:.1}" fill="{HYP_FILL}"/><line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#d62728" stroke-width="2"/><text x="{gx:.1}" y="{:.1}" font-size="13" font-family="sans-serif">{}</text><text x="{gx:.1}" y="{:.1}" font-size="15" font-family="sans-serif">{:.2}</text>"##,
                gy + gh - fill,
                gx - 4.0,
                gy + gh * (1.0 - f.belief.threshold()),
                gx + 34.0,
                gy + gh * (1.0 - f.belief.threshold()),
                gy + gh + 22.0,
                escape(&label),
                gy + gh + 42.0,
                t.presence
            );
        }
        cv.out.push_str("</g>\n");
        out.push_str(&cv.out);
    }
    let _ = writeln!(
        out,
        r##"<text x="8" y="{:.1}" font-size="13" font-family="sans-serif">orange: true car · dashed green: detection (pink: phantom) · blue dots: the hypotheses of each car track above the presence threshold, blue outline: their mean · gauges: presence per car track ("hidden": the tracker looking behind the building), red tick: threshold {:.1} · red dashed: blocked sight line</text>"##,
        th - 20.0,
        frames.first().map_or(0.3, |f| f.belief.threshold())
    );
    out.push_str("</svg>\n");
    out
}
