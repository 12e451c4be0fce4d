//! Fixed occluders: buildings at the corners of the T-intersection, placed from the scenario
//! table (original-implementation.md §1.8), and their SUMO `<poly>` form.
//!
//! A building is a rectangle behind the sidewalks on the ego's side of the main road: its edge
//! towards the main road is the outer edge of the main road's sidewalk, its edge towards the
//! side road is the outer edge of the side road's sidewalk, it is `BUILDING_DEPTH` deep (away
//! from the main road) and extends away from the side road by its width. On the project's net
//! the west building of width w is x ∈ [−5 − w, −5], y ∈ [−9.5, −5]; the east one is mirrored.
//! The anchors come from the net ([`Map::building_anchors`]), not from coordinates written here.

use rand::RngExt;
use serde::Deserialize;

use crate::error::{Error, Result};
use crate::geometry::{Vec2, v2};
use crate::map::{Map, RouteId};
use crate::scene::Obstacle;

/// Depth of a building, perpendicular to the main road (m), as the original's 4.5 m.
pub const BUILDING_DEPTH: f64 = 4.5;

/// Which corner of the junction a building stands on. West is the ego's left (the side the
/// eastbound cars come from), east its right.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    West,
    East,
}

impl Side {
    pub fn name(self) -> &'static str {
        match self {
            Side::West => "west",
            Side::East => "east",
        }
    }

    /// The side a car route comes from: the side of the ego's approach its window entry is on.
    pub fn of_route(map: &Map, route: RouteId) -> Result<Side> {
        let a = map.building_anchors()?;
        let r = &map.routes[route];
        let entry = r.path.point_at(r.window_entry_s);
        Ok(if (entry - a.origin).dot(&a.left) > 0.0 {
            Side::West
        } else {
            Side::East
        })
    }
}

/// The building of the given width on one side, as a counter-clockwise polygon.
pub fn building(map: &Map, side: Side, width: f64) -> Result<Obstacle> {
    if !(width.is_finite() && width > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "building width must be positive, got {width}"
        )));
    }
    let a = map.building_anchors()?;
    let (n0, n1) = match side {
        Side::West => (a.side_road_left, a.side_road_left + width),
        Side::East => (a.side_road_right - width, a.side_road_right),
    };
    let (a0, a1) = (a.main_road_near - BUILDING_DEPTH, a.main_road_near);
    let mut polygon = vec![
        a.point(a0, n0),
        a.point(a0, n1),
        a.point(a1, n1),
        a.point(a1, n0),
    ];
    if signed_area(&polygon) < 0.0 {
        polygon.reverse();
    }
    Ok(Obstacle {
        id: format!("building_{}", side.name()),
        polygon,
    })
}

fn signed_area(poly: &[Vec2]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (p, q) = (poly[i], poly[(i + 1) % n]);
            p.x * q.y - q.x * p.y
        })
        .sum::<f64>()
        / 2.0
}

/// A width drawn uniformly from the scenario's widths.
pub fn random_width(rng: &mut impl rand::Rng, widths: &[f64]) -> Result<f64> {
    if widths.is_empty() {
        return Err(Error::InvalidArgument(
            "the scenario places a building but lists no obstacle widths".into(),
        ));
    }
    Ok(widths[rng.random_range(0..widths.len())])
}

/// The obstacles as a SUMO additional file of `<poly>` shapes (type "building").
pub fn to_poly_xml(obstacles: &[Obstacle]) -> String {
    let mut o = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<additional>\n");
    for ob in obstacles {
        let shape: Vec<String> = ob
            .polygon
            .iter()
            .chain(ob.polygon.first()) // SUMO polygons are closed explicitly
            .map(|p| format!("{:.3},{:.3}", p.x, p.y))
            .collect();
        o.push_str(&format!(
            "    <poly id=\"{}\" type=\"building\" color=\"140,140,140\" fill=\"1\" layer=\"1\" shape=\"{}\"/>\n",
            xml_escape(&ob.id),
            shape.join(" ")
        ));
    }
    o.push_str("</additional>\n");
    o
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('"', "&quot;")
        .replace('>', "&gt;")
}

#[derive(Debug, Deserialize)]
struct AdditionalFile {
    #[serde(rename = "poly", default)]
    polys: Vec<PolyElem>,
}

#[derive(Debug, Deserialize)]
struct PolyElem {
    #[serde(rename = "@id")]
    id: String,
    #[serde(rename = "@shape")]
    shape: String,
}

/// Reads the `<poly>` shapes of a SUMO additional file back as obstacles (the closing point
/// SUMO repeats is dropped).
pub fn from_poly_xml(text: &str) -> Result<Vec<Obstacle>> {
    let file: AdditionalFile = quick_xml::de::from_str(text)
        .map_err(|e| Error::Other(format!("malformed SUMO additional file: {e}")))?;
    file.polys
        .into_iter()
        .map(|p| {
            let mut pts = Vec::new();
            for pt in p.shape.split_whitespace() {
                let parsed = pt
                    .split_once(',')
                    .and_then(|(x, y)| Some(v2(x.trim().parse().ok()?, y.trim().parse().ok()?)));
                pts.push(parsed.ok_or_else(|| {
                    Error::Other(format!("poly {}: unreadable point '{pt}'", p.id))
                })?);
            }
            if pts.len() > 1 && (pts[0] - pts[pts.len() - 1]).norm() < 1e-9 {
                pts.pop();
            }
            if pts.len() < 3 {
                return Err(Error::Other(format!(
                    "poly {}: needs at least three points",
                    p.id
                )));
            }
            Ok(Obstacle {
                id: p.id,
                polygon: pts,
            })
        })
        .collect()
}
