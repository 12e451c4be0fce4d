//! The intersection map, built from the SUMO network in `nets/` and its route file.
//!
//! Everything geometric the rest of the code needs (lanes, routes as chains of lanes, crossings,
//! the junction polygon, right of way and conflicts) is derived here from the `.net.xml`; no
//! coordinate of the intersection is written in Rust.

mod net;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::geometry::{OrientedBox, Polyline, Vec2, v2, wrap_angle};

pub type LaneId = usize;
pub type RouteId = usize;
pub type CrossingId = usize;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneKind {
    Road,
    Sidewalk,
    Internal,
    Crossing,
    WalkingArea,
}

#[derive(Debug, Clone)]
pub struct Lane {
    pub id: String,
    pub edge: String,
    pub index: u32,
    pub kind: LaneKind,
    pub width: f64,
    /// Length as written by netconvert (the shape's length is `shape.length()`).
    pub length: f64,
    pub speed: f64,
    pub shape: Polyline,
}

/// Length and width of a road-user type, from the route file's `vType`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dims {
    pub length: f64,
    pub width: f64,
}

impl Dims {
    pub fn max_with(self, o: Dims) -> Dims {
        Dims {
            length: self.length.max(o.length),
            width: self.width.max(o.width),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VTypes {
    pub ego: Dims,
    pub car: Dims,
    pub ped: Dims,
}

/// Where a route passes over a pedestrian crossing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteCrossing {
    pub crossing: CrossingId,
    /// Arc length along the route of the crossing's centre line.
    pub s: f64,
    /// Half of the crossing's width, measured along the route.
    pub half_extent: f64,
}

#[derive(Debug, Clone)]
pub struct Route {
    pub id: String,
    pub lanes: Vec<LaneId>,
    /// Arc length along the route at which each lane starts.
    pub lane_start: Vec<f64>,
    pub path: Polyline,
    /// Index of the route's link at the junction (SUMO's request index).
    pub link: usize,
    /// True when the route yields to no other vehicle movement at the junction.
    pub right_of_way: bool,
    /// Routes whose junction links conflict with this one (from the junction's foe matrix),
    /// with the zone where the two paths come closer than a car's width.
    pub foes: Vec<Conflict>,
    /// End of the approach lane: the stop line.
    pub stop_line_s: f64,
    /// Where the route leaves the junction's internal lanes.
    pub junction_exit_s: f64,
    /// Projection of the junction centre onto the route.
    pub center_s: f64,
    /// Where the route enters and leaves the modelled window.
    pub window_entry_s: f64,
    pub window_exit_s: f64,
    /// Crossings the route passes over, in order along the route.
    pub crossings: Vec<RouteCrossing>,
    /// For a car route ending on the ego's exit lane, the arc length of the ego's goal point
    /// (its centre at its window exit) on this route; `None` otherwise.
    pub ego_goal_s: Option<f64>,
}

impl Route {
    pub fn pose(&self, s: f64) -> (Vec2, f64) {
        self.path.to_world(s, 0.0)
    }

    /// The route's lane at arc length `s` (clamped to the first and last lanes).
    pub fn lane_at(&self, s: f64) -> LaneId {
        let i = self
            .lane_start
            .partition_point(|&l| l <= s)
            .saturating_sub(1);
        self.lanes[i]
    }
}

/// Where two conflicting routes share space: intervals of vehicle-centre arc lengths on both
/// within which the two vehicles' boxes could touch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conflict {
    pub foe: RouteId,
    /// Whether this route must yield to the foe (the junction's response matrix).
    pub yields: bool,
    /// Interval of centre positions on this route.
    pub start: f64,
    pub end: f64,
    /// Interval of centre positions on the foe's route.
    pub foe_start: f64,
    pub foe_end: f64,
}

/// Margin added around both vehicles' boxes when deriving conflict zones (m).
const CONFLICT_MARGIN: f64 = 0.25;

/// The conflict zones of routes `a` and `b` (intervals of centre positions): where a vehicle
/// of size `dims` on one, kept on its centre line, could touch a vehicle on the other. Both are
/// taken over their junction portions (from one length before the stop line to the exit).
fn conflict_zone(a: &Route, b: &Route, b_id: RouteId, dims: Dims) -> Option<Conflict> {
    let (len, wid) = (
        dims.length + 2.0 * CONFLICT_MARGIN,
        dims.width + 2.0 * CONFLICT_MARGIN,
    );
    let samples = |r: &Route| -> Vec<(f64, OrientedBox)> {
        let (lo, hi) = ((r.stop_line_s - dims.length).max(0.0), r.junction_exit_s);
        let n = ((hi - lo) / 0.1).ceil() as usize;
        (0..=n)
            .map(|i| {
                let s = (lo + i as f64 * 0.1).min(hi);
                let (p, h) = r.pose(s);
                (s, OrientedBox::new(p, h, len, wid))
            })
            .collect()
    };
    let (sa, sb) = (samples(a), samples(b));
    let mut hit_a = vec![false; sa.len()];
    let mut hit_b = vec![false; sb.len()];
    for (i, (_, ba)) in sa.iter().enumerate() {
        for (j, (_, bb)) in sb.iter().enumerate() {
            if ba.overlaps(bb) {
                hit_a[i] = true;
                hit_b[j] = true;
            }
        }
    }
    let interval = |samples: &[(f64, OrientedBox)], hit: &[bool]| {
        let first = hit.iter().position(|&h| h)?;
        let last = hit.iter().rposition(|&h| h)?;
        Some((samples[first].0, samples[last].0))
    };
    let (start, end) = interval(&sa, &hit_a)?;
    let (foe_start, foe_end) = interval(&sb, &hit_b)?;
    Some(Conflict {
        foe: b_id,
        yields: false,
        start,
        end,
        foe_start,
        foe_end,
    })
}

/// A pedestrian crossing, extended over the sidewalks at both ends: pedestrians walk along
/// `path`, which is on the road between `road_start` and `road_end`.
#[derive(Debug, Clone)]
pub struct Crossing {
    pub id: String,
    pub lane: LaneId,
    pub width: f64,
    pub path: Polyline,
    pub road_start: f64,
    pub road_end: f64,
}

#[derive(Debug, Clone)]
pub struct Junction {
    pub id: String,
    pub center: Vec2,
    pub shape: Vec<Vec2>,
}

/// The blinker a car shows for its turn at the junction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TurnSignal {
    None,
    Left,
    Right,
}

/// A heading change larger than this (rad) across the junction is a turn that is signalled.
const TURN_SIGNAL_ANGLE: f64 = std::f64::consts::FRAC_PI_6;

/// A vehicle position matched to a route: the hypotheses for an observed car.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteMatch {
    pub route: RouteId,
    pub s: f64,
    pub t: f64,
}

/// A pedestrian position matched to a crossing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrossingMatch {
    pub crossing: CrossingId,
    pub s: f64,
    pub t: f64,
    /// +1 when walking along the crossing path, -1 against it.
    pub dir: f64,
    /// Whether the heading leaves `dir` open: the pedestrian steps sideways on the road part
    /// (SUMO's, changing stripes), farther from its ends than the noise reaches; `dir` then
    /// follows the sign of a vanishing cosine.
    pub sideways: bool,
}

/// The sidewalk edges buildings are placed against, in the ego's approach frame: `dir` is the
/// ego's heading on its approach, `left` its left normal, `origin` the junction centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildingAnchors {
    pub origin: Vec2,
    pub dir: Vec2,
    pub left: Vec2,
    /// Offset along `left` of the outer edge of the side road's left sidewalk (positive).
    pub side_road_left: f64,
    /// Offset along `left` of the outer edge of the side road's right sidewalk (negative).
    pub side_road_right: f64,
    /// Offset along `dir` of the outer edge of the main road's sidewalk on the ego's side.
    pub main_road_near: f64,
}

impl BuildingAnchors {
    /// The map point at offsets `a` along the approach and `n` to its left.
    pub fn point(&self, a: f64, n: f64) -> Vec2 {
        self.origin + self.dir * a + self.left * n
    }
}

#[derive(Debug, Clone)]
pub struct Map {
    pub net_path: PathBuf,
    pub lanes: Vec<Lane>,
    pub junction: Junction,
    /// The route file's routes; `ego_route` is the ego's, the others are the cars' routes.
    pub routes: Vec<Route>,
    pub ego_route: RouteId,
    pub car_routes: Vec<RouteId>,
    pub crossings: Vec<Crossing>,
    pub vtypes: VTypes,
    /// Half-size of the modelled window (m).
    pub window: f64,
    /// FNV-1a of the network and route files' text: identifies what tables were built for.
    pub source_hash: u64,
    lane_index: HashMap<String, LaneId>,
}

/// Lateral tolerance beyond a lane's half-width for matching a vehicle to a route (m).
const ROUTE_MATCH_TOLERANCE: f64 = 1.0;
/// Largest heading difference for matching a vehicle to a route (rad).
const ROUTE_MATCH_HEADING: f64 = std::f64::consts::FRAC_PI_3;

fn parse_shape(s: &str) -> Option<Vec<Vec2>> {
    s.split_whitespace()
        .map(|pt| {
            let (x, y) = pt.split_once(',')?;
            let y = y.split(',').next()?; // ignore an optional z
            Some(v2(x.trim().parse().ok()?, y.trim().parse().ok()?))
        })
        .collect()
}

fn bit(mask: &str, j: usize) -> bool {
    // SUMO writes request masks with link 0 as the rightmost character.
    let b = mask.as_bytes();
    j < b.len() && b[b.len() - 1 - j] == b'1'
}

impl Map {
    /// Default network and route file of the project.
    pub fn default_paths() -> (PathBuf, PathBuf) {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("nets");
        (
            root.join("t_intersection.net.xml"),
            root.join("t_intersection.rou.xml"),
        )
    }

    /// Loads the project's default T-intersection with the default window.
    pub fn load_default() -> Result<Self> {
        let (net, rou) = Self::default_paths();
        Self::load(&net, &rou, crate::params::Params::default().window)
    }

    pub fn load(net_path: &Path, routes_path: &Path, window: f64) -> Result<Self> {
        let net_text = std::fs::read_to_string(net_path).map_err(|e| Error::io(net_path, e))?;
        let rou_text =
            std::fs::read_to_string(routes_path).map_err(|e| Error::io(routes_path, e))?;
        Self::from_xml(net_path, &net_text, routes_path, &rou_text, window)
    }

    pub fn from_xml(
        net_path: &Path,
        net_text: &str,
        routes_path: &Path,
        rou_text: &str,
        window: f64,
    ) -> Result<Self> {
        let net_err = |msg: String| Error::Net {
            path: net_path.to_path_buf(),
            msg,
        };
        let rou_err = |msg: String| Error::Routes {
            path: routes_path.to_path_buf(),
            msg,
        };
        let net: net::NetFile =
            quick_xml::de::from_str(net_text).map_err(|e| net_err(format!("XML: {e}")))?;
        let rou: net::RoutesFile =
            quick_xml::de::from_str(rou_text).map_err(|e| rou_err(format!("XML: {e}")))?;
        if window.is_nan() || window <= 0.0 {
            return Err(Error::InvalidArgument(format!(
                "window must be positive, got {window}"
            )));
        }

        // Lanes.
        let mut lanes = Vec::new();
        let mut lane_index = HashMap::new();
        let mut edge_priority = HashMap::new();
        let mut crossing_edges: HashMap<String, Vec<String>> = HashMap::new();
        for e in &net.edges {
            if let Some(p) = e.priority {
                edge_priority.insert(e.id.clone(), p);
            }
            if let Some(ce) = &e.crossing_edges {
                crossing_edges.insert(
                    e.id.clone(),
                    ce.split_whitespace().map(String::from).collect(),
                );
            }
            for l in &e.lanes {
                let pts = parse_shape(&l.shape).ok_or_else(|| {
                    net_err(format!("lane {}: unreadable shape '{}'", l.id, l.shape))
                })?;
                let kind = match e.function.as_deref() {
                    Some("internal") => LaneKind::Internal,
                    Some("crossing") => LaneKind::Crossing,
                    Some("walkingarea") => LaneKind::WalkingArea,
                    None | Some("normal") => {
                        if l.allow.as_deref() == Some("pedestrian") {
                            LaneKind::Sidewalk
                        } else {
                            LaneKind::Road
                        }
                    }
                    Some(other) => {
                        return Err(net_err(format!(
                            "edge {}: unknown function '{other}'",
                            e.id
                        )));
                    }
                };
                // Walking areas are polygons, not centre lines; keep their outline as the shape.
                let shape = Polyline::new(pts).ok_or_else(|| {
                    net_err(format!("lane {}: shape needs two distinct points", l.id))
                })?;
                let _ = &l.disallow;
                lane_index.insert(l.id.clone(), lanes.len());
                lanes.push(Lane {
                    id: l.id.clone(),
                    edge: e.id.clone(),
                    index: l.index,
                    kind,
                    width: l.width.unwrap_or(3.2),
                    length: l.length,
                    speed: l.speed,
                    shape,
                });
            }
        }
        if lanes.is_empty() {
            return Err(net_err("no <edge>/<lane> elements".into()));
        }

        // The junction: the one with internal lanes.
        let mut junctions = net
            .junctions
            .iter()
            .filter(|j| !j.int_lanes.trim().is_empty());
        let nj = junctions
            .next()
            .ok_or_else(|| net_err("no junction with internal lanes (intLanes)".into()))?;
        if let Some(other) = junctions.next() {
            return Err(net_err(format!(
                "expected one intersection, found at least two ('{}' and '{}')",
                nj.id, other.id
            )));
        }
        let junction = Junction {
            id: nj.id.clone(),
            center: v2(nj.x, nj.y),
            shape: parse_shape(&nj.shape)
                .filter(|s| s.len() >= 3)
                .ok_or_else(|| net_err(format!("junction {}: unreadable shape", nj.id)))?,
        };
        let int_lanes: Vec<&str> = nj.int_lanes.split_whitespace().collect();
        let mut requests = vec![None; int_lanes.len()];
        for r in &nj.requests {
            if r.index >= requests.len() {
                return Err(net_err(format!(
                    "junction {}: request index {} out of range",
                    nj.id, r.index
                )));
            }
            requests[r.index] = Some((r.response.as_str(), r.foes.as_str()));
        }
        let vehicle_links: Vec<bool> = int_lanes
            .iter()
            .map(|id| {
                lane_index
                    .get(*id)
                    .is_some_and(|&l| lanes[l].kind == LaneKind::Internal)
            })
            .collect();

        // Crossings, extended over the sidewalks of the edges they cross.
        let lane_of = |id: &str| lane_index.get(id).copied();
        let mut crossings = Vec::new();
        for (li, lane) in lanes
            .iter()
            .enumerate()
            .filter(|(_, l)| l.kind == LaneKind::Crossing)
        {
            let sidewalk = crossing_edges
                .get(&lane.edge)
                .into_iter()
                .flatten()
                .filter_map(|e| {
                    lanes
                        .iter()
                        .find(|l| &l.edge == e && l.kind == LaneKind::Sidewalk)
                })
                .map(|l| l.width)
                .fold(0.0, f64::max);
            let pts = lane.shape.points();
            let d0 = (pts[0] - pts[1]).normalize();
            let d1 = (pts[pts.len() - 1] - pts[pts.len() - 2]).normalize();
            let mut ext = vec![pts[0] + d0 * sidewalk];
            ext.extend_from_slice(pts);
            ext.push(pts[pts.len() - 1] + d1 * sidewalk);
            let path = Polyline::new(ext).expect("extended crossing");
            crossings.push(Crossing {
                id: lane.edge.trim_start_matches(':').to_string(),
                lane: li,
                width: lane.width,
                road_start: sidewalk,
                road_end: sidewalk + lane.shape.length(),
                path,
            });
        }
        if crossings.is_empty() {
            return Err(net_err(
                "no pedestrian crossings (edges with function=\"crossing\")".into(),
            ));
        }

        // Vehicle types.
        let dims = |id: &str| -> Result<Dims> {
            let t = rou
                .vtypes
                .iter()
                .find(|t| t.id == id)
                .ok_or_else(|| rou_err(format!("missing <vType id=\"{id}\">")))?;
            match (t.length, t.width) {
                (Some(length), Some(width)) if length > 0.0 && width > 0.0 => {
                    Ok(Dims { length, width })
                }
                _ => Err(rou_err(format!(
                    "vType '{id}' needs positive length and width"
                ))),
            }
        };
        let vtypes = VTypes {
            ego: dims("ego")?,
            car: dims("car")?,
            ped: dims("ped")?,
        };

        // Routes as chains of lanes.
        let road_lane_of_edge = |edge: &str| {
            lanes
                .iter()
                .position(|l| l.edge == edge && l.kind == LaneKind::Road)
        };
        let mut routes = Vec::new();
        for r in &rou.routes {
            let edges: Vec<&str> = r.edges.split_whitespace().collect();
            if edges.len() < 2 {
                return Err(rou_err(format!(
                    "route '{}' needs at least two edges",
                    r.id
                )));
            }
            let first = road_lane_of_edge(edges[0]).ok_or_else(|| {
                rou_err(format!(
                    "route '{}': edge '{}' has no car lane in the network",
                    r.id, edges[0]
                ))
            })?;
            let mut chain = vec![first];
            for pair in edges.windows(2) {
                let cur = *chain.last().unwrap();
                let con = net
                    .connections
                    .iter()
                    .find(|c| {
                        c.from == pair[0] && c.to == pair[1] && c.from_lane == lanes[cur].index
                    })
                    .ok_or_else(|| {
                        rou_err(format!(
                            "route '{}': no connection {} -> {} in the network",
                            r.id, pair[0], pair[1]
                        ))
                    })?;
                let mut via = con.via.clone();
                let mut to_lane = con.to_lane;
                let mut guard = 0;
                while let Some(v) = via {
                    let vl = lane_of(&v)
                        .ok_or_else(|| net_err(format!("connection via unknown lane {v}")))?;
                    chain.push(vl);
                    let next = net.connections.iter().find(|c| {
                        c.from == lanes[vl].edge
                            && c.from_lane == lanes[vl].index
                            && c.to == pair[1]
                    });
                    via = next.and_then(|c| c.via.clone());
                    if let Some(c) = next {
                        to_lane = c.to_lane;
                    }
                    guard += 1;
                    if guard > 16 {
                        return Err(net_err(format!(
                            "connection chain {} -> {} does not end",
                            pair[0], pair[1]
                        )));
                    }
                }
                let to = lanes
                    .iter()
                    .position(|l| l.edge == pair[1] && l.index == to_lane)
                    .ok_or_else(|| net_err(format!("edge {} has no lane {to_lane}", pair[1])))?;
                chain.push(to);
            }
            let parts: Vec<&Polyline> = chain.iter().map(|&l| &lanes[l].shape).collect();
            let path = Polyline::concat(&parts)
                .ok_or_else(|| net_err(format!("route '{}': degenerate geometry", r.id)))?;
            let mut lane_start = Vec::with_capacity(chain.len());
            let mut acc = 0.0;
            for &l in &chain {
                lane_start.push(acc);
                acc += lanes[l].shape.length();
            }
            let internal: Vec<usize> = (0..chain.len())
                .filter(|&i| lanes[chain[i]].kind == LaneKind::Internal)
                .collect();
            let (&fi, &li) = internal
                .first()
                .zip(internal.last())
                .ok_or_else(|| rou_err(format!("route '{}' does not pass the junction", r.id)))?;
            let link = int_lanes
                .iter()
                .position(|id| *id == lanes[chain[fi]].id)
                .ok_or_else(|| {
                    net_err(format!(
                        "lane {} is not in junction intLanes",
                        lanes[chain[fi]].id
                    ))
                })?;
            let (response, _) = requests[link].ok_or_else(|| {
                net_err(format!("junction {}: no request for link {link}", nj.id))
            })?;
            let right_of_way = (0..int_lanes.len()).all(|j| !vehicle_links[j] || !bit(response, j));
            let center_s = path.project(junction.center).s;

            // Window entry/exit from the crossings of the route with the window's sides.
            let c = junction.center;
            let w = window;
            let corners = [
                v2(c.x - w, c.y - w),
                v2(c.x + w, c.y - w),
                v2(c.x + w, c.y + w),
                v2(c.x - w, c.y + w),
            ];
            let mut hits: Vec<f64> = (0..4)
                .flat_map(|i| path.intersections_with_segment(corners[i], corners[(i + 1) % 4]))
                .collect();
            hits.sort_by(f64::total_cmp);
            let inside = |s: f64| {
                let p = path.point_at(s);
                (p.x - c.x).abs() <= w && (p.y - c.y).abs() <= w
            };
            let window_entry_s = if inside(0.0) {
                0.0
            } else {
                *hits.first().unwrap_or(&f64::NAN)
            };
            let window_exit_s = if inside(path.length()) {
                path.length()
            } else {
                *hits.last().unwrap_or(&f64::NAN)
            };
            if !(window_entry_s.is_finite()
                && window_exit_s.is_finite()
                && window_exit_s > window_entry_s)
            {
                return Err(rou_err(format!(
                    "route '{}' does not cross the {w} m window",
                    r.id
                )));
            }

            let mut rc = Vec::new();
            for (k, cr) in crossings.iter().enumerate() {
                let centre_line = &lanes[cr.lane].shape;
                if let Some((s, _)) = path.first_intersection(centre_line) {
                    let angle = wrap_angle(path.heading_at(s) - centre_line.heading_at(0.0))
                        .sin()
                        .abs();
                    rc.push(RouteCrossing {
                        crossing: k,
                        s,
                        half_extent: cr.width / 2.0 / angle.max(0.2),
                    });
                }
            }
            rc.sort_by(|a, b| a.s.total_cmp(&b.s));

            routes.push(Route {
                id: r.id.clone(),
                stop_line_s: lane_start[fi],
                junction_exit_s: lane_start[li] + lanes[chain[li]].shape.length(),
                lanes: chain,
                lane_start,
                path,
                link,
                right_of_way,
                foes: Vec::new(),
                center_s,
                window_entry_s,
                window_exit_s,
                crossings: rc,
                ego_goal_s: None,
            });
        }
        let dims = vtypes.car.max_with(vtypes.ego);
        for i in 0..routes.len() {
            let (response, foes) = requests[routes[i].link].unwrap();
            let zones: Vec<Conflict> = (0..routes.len())
                .filter(|&j| j != i && bit(foes, routes[j].link))
                .filter_map(|j| {
                    let c = conflict_zone(&routes[i], &routes[j], j, dims)?;
                    Some(Conflict {
                        yields: bit(response, routes[j].link),
                        ..c
                    })
                })
                .collect();
            routes[i].foes = zones;
        }
        let ego_route = routes
            .iter()
            .position(|r| r.id == "ego")
            .ok_or_else(|| rou_err("missing <route id=\"ego\">".into()))?;
        let car_routes: Vec<RouteId> = (0..routes.len()).filter(|&r| r != ego_route).collect();
        let goal = routes[ego_route]
            .path
            .point_at(routes[ego_route].window_exit_s);
        let ego_exit = routes[ego_route].lanes.last().copied();
        for &r in &car_routes {
            if routes[r].lanes.last().copied() == ego_exit {
                routes[r].ego_goal_s = Some(routes[r].path.project(goal).s);
            }
        }
        if car_routes.is_empty() {
            return Err(rou_err("no routes for the other cars".into()));
        }

        Ok(Map {
            net_path: net_path.to_path_buf(),
            lanes,
            junction,
            routes,
            ego_route,
            car_routes,
            crossings,
            vtypes,
            window,
            source_hash: crate::seed::fnv1a(net_text.as_bytes())
                ^ crate::seed::fnv1a(rou_text.as_bytes()).rotate_left(1),
            lane_index,
        })
    }

    /// A human-readable summary of everything derived from the network.
    pub fn describe(&self) -> String {
        use std::fmt::Write;
        let mut o = String::new();
        let c = self.junction.center;
        let _ = writeln!(o, "network {}", self.net_path.display());
        let _ = writeln!(
            o,
            "junction {} at ({:.2}, {:.2}), window ±{} m",
            self.junction.id, c.x, c.y, self.window
        );
        let d = self.vtypes;
        let _ = writeln!(
            o,
            "sizes: ego {}x{} m, car {}x{} m, pedestrian {}x{} m",
            d.ego.length, d.ego.width, d.car.length, d.car.width, d.ped.length, d.ped.width
        );
        for (i, r) in self.routes.iter().enumerate() {
            let lanes: Vec<&str> = r.lanes.iter().map(|&l| self.lanes[l].id.as_str()).collect();
            let _ = writeln!(
                o,
                "route {:<4} {:<28} length {:6.2} link {} {} stop line {:.2} exit {:.2} window [{:.2}, {:.2}]{}",
                r.id,
                lanes.join(" "),
                r.path.length(),
                r.link,
                if r.right_of_way {
                    "priority"
                } else {
                    "yields  "
                },
                r.stop_line_s,
                r.junction_exit_s,
                r.window_entry_s,
                r.window_exit_s,
                if i == self.ego_route { "  (ego)" } else { "" }
            );
            for f in &r.foes {
                let _ = writeln!(
                    o,
                    "    conflict with {:<4} here [{:.2}, {:.2}], on it [{:.2}, {:.2}]{}",
                    self.routes[f.foe].id,
                    f.start,
                    f.end,
                    f.foe_start,
                    f.foe_end,
                    if f.yields { ", yields to it" } else { "" }
                );
            }
            for rc in &r.crossings {
                let _ = writeln!(
                    o,
                    "    crosses {} at {:.2} (±{:.2})",
                    self.crossings[rc.crossing].id, rc.s, rc.half_extent
                );
            }
        }
        for cr in &self.crossings {
            let a = cr.path.points()[0];
            let b = *cr.path.points().last().unwrap();
            let _ = writeln!(
                o,
                "crossing {} width {:.2} path ({:.2}, {:.2}) -> ({:.2}, {:.2}) length {:.2}, road part [{:.2}, {:.2}]",
                cr.id,
                cr.width,
                a.x,
                a.y,
                b.x,
                b.y,
                cr.path.length(),
                cr.road_start,
                cr.road_end
            );
        }
        o
    }

    /// The outer edge of a sidewalk lane: its centre line moved by half its width to the right
    /// of its direction (SUMO puts the sidewalk at lane index 0, the kerb-far side is its right).
    /// `None` for lanes that are not sidewalks.
    pub fn sidewalk_outer_edge(&self, lane: LaneId) -> Option<Polyline> {
        let l = self
            .lanes
            .get(lane)
            .filter(|l| l.kind == LaneKind::Sidewalk)?;
        let pts: Vec<Vec2> = (0..l.shape.points().len())
            .map(|i| {
                let p = l.shape.points()[i];
                let s = l.shape.project(p).s;
                l.shape.to_world(s, -l.width / 2.0).0
            })
            .collect();
        Polyline::new(pts)
    }

    /// Where buildings may stand: behind the outer edges of the sidewalks next to the ego's
    /// approach. `side_road_left` / `side_road_right` are the outer sidewalk edges of the side
    /// road, measured across the ego's approach direction (signed offsets along the ego's
    /// left normal from the junction centre); `main_road_near` is the outer edge of the main
    /// road's sidewalk on the ego's side, measured along the approach direction (negative:
    /// before the junction centre). All from the sidewalk lanes of the net.
    pub fn building_anchors(&self) -> Result<BuildingAnchors> {
        let ego = self.ego();
        let dir = crate::geometry::unit(ego.path.heading_at(ego.stop_line_s - 1.0));
        let left = v2(-dir.y, dir.x);
        let c = self.junction.center;
        let (mut side_left, mut side_right, mut main_near) =
            (f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (i, l) in self.lanes.iter().enumerate() {
            let Some(edge) = self.sidewalk_outer_edge(i) else {
                continue;
            };
            let along = crate::geometry::unit(l.shape.heading_at(0.0));
            let parallel = along.dot(&dir).abs() > 0.9;
            let across = along.dot(&left).abs() > 0.9;
            for p in edge.points() {
                let (a, n) = ((p - c).dot(&dir), (p - c).dot(&left));
                if parallel && a < 0.0 {
                    side_left = side_left.max(n);
                    side_right = side_right.min(n);
                } else if across && a < 0.0 {
                    main_near = main_near.max(a);
                }
            }
        }
        if !(side_left.is_finite() && side_right.is_finite() && main_near.is_finite()) {
            return Err(Error::Net {
                path: self.net_path.clone(),
                msg: "cannot find the sidewalks of the side road and of the main road next to \
                      the ego's approach (needed to place buildings)"
                    .into(),
            });
        }
        Ok(BuildingAnchors {
            origin: c,
            dir,
            left,
            side_road_left: side_left,
            side_road_right: side_right,
            main_road_near: main_near,
        })
    }

    pub fn lane(&self, id: &str) -> Option<&Lane> {
        self.lane_index.get(id).map(|&i| &self.lanes[i])
    }

    pub fn route_by_id(&self, id: &str) -> Option<RouteId> {
        self.routes.iter().position(|r| r.id == id)
    }

    pub fn crossing_by_id(&self, id: &str) -> Option<CrossingId> {
        self.crossings.iter().position(|c| c.id == id)
    }

    pub fn ego(&self) -> &Route {
        &self.routes[self.ego_route]
    }

    /// Whether route `r` ends on the ego's exit lane: a car on it can be ahead of the ego
    /// when the ego reaches its goal.
    pub fn shares_ego_exit(&self, r: RouteId) -> bool {
        self.routes[r].ego_goal_s.is_some()
    }

    /// Where a car of route `r` leaves the worlds (its centre's arc length): once its rear is
    /// past the window's exit and, on the ego's exit lane, past the farthest the ego's front
    /// reaches before the episode ends (its goal plus `ego_step`, one world step at the speed
    /// limit). Until then the ego can run into it (SUMO a, seed 20261250, episode 435: an EW
    /// car no longer read 2 m ahead of the ego at its goal).
    pub fn car_exit_s(&self, r: RouteId, ego_step: f64) -> f64 {
        let route = &self.routes[r];
        let half = self.vtypes.car.length / 2.0;
        let past_window = route.window_exit_s + half;
        match route.ego_goal_s {
            Some(goal) => past_window.max(goal + self.vtypes.ego.length / 2.0 + ego_step + half),
            None => past_window,
        }
    }

    pub fn in_window(&self, p: Vec2) -> bool {
        let c = self.junction.center;
        (p.x - c.x).abs() <= self.window && (p.y - c.y).abs() <= self.window
    }

    /// Car routes compatible with a vehicle pose: close to the route's centre line and aligned
    /// with it. An observed car's route is unknown; behaviour rules take the worst case over these.
    pub fn match_car_routes(&self, pos: Vec2, heading: f64, out: &mut Vec<RouteMatch>) {
        out.clear();
        for &r in &self.car_routes {
            let route = &self.routes[r];
            let f = route.path.project(pos);
            if f.s < -1.0 || f.s > route.path.length() + 1.0 {
                continue;
            }
            let half = self.lanes[route.lane_at(f.s)].width / 2.0;
            if f.t.abs() > half + ROUTE_MATCH_TOLERANCE {
                continue;
            }
            if wrap_angle(heading - route.path.heading_at(f.s)).abs() > ROUTE_MATCH_HEADING {
                continue;
            }
            out.push(RouteMatch {
                route: r,
                s: f.s,
                t: f.t,
            });
        }
    }

    /// The turn a car of `route` signals: its heading change from the approach lane to the exit
    /// lane (left positive), as SUMO's drivers set their blinkers.
    pub fn turn_signal(&self, route: RouteId) -> TurnSignal {
        let r = &self.routes[route];
        let turn = wrap_angle(
            r.path.heading_at(r.junction_exit_s + 1.0) - r.path.heading_at(r.stop_line_s - 1.0),
        );
        if turn > TURN_SIGNAL_ANGLE {
            TurnSignal::Left
        } else if turn < -TURN_SIGNAL_ANGLE {
            TurnSignal::Right
        } else {
            TurnSignal::None
        }
    }

    /// The one car route compatible with a pose and a turn signal, with the pose's arc length
    /// on it; `None` when the pose and signal leave several routes (or none).
    pub fn route_from_signal(
        &self,
        pos: Vec2,
        heading: f64,
        signal: TurnSignal,
    ) -> Option<(RouteId, f64)> {
        let mut hyps = Vec::new();
        self.match_car_routes(pos, heading, &mut hyps);
        let mut it = hyps.iter().filter(|h| self.turn_signal(h.route) == signal);
        match (it.next(), it.next()) {
            (Some(h), None) => Some((h.route, h.s)),
            _ => None,
        }
    }

    /// The crossing a pedestrian pose belongs to, if any: of those within reach, the one whose
    /// road part holds the position first (a pedestrian stepping sideways on C_c1 is on C_c1,
    /// not on C_c0 whose axis its heading follows: SUMO e, seed 20261272, episode 8482), then
    /// the ones the pedestrian walks along (its heading within 45° of the path, either way),
    /// then the nearest centre line. Where two crossings meet at a corner, a position alone
    /// does not tell them apart. A pedestrian off the road part (within `slack`) that walks
    /// sideways away from the centre line (SUMO's, on its way over the walking area to its
    /// sidewalk) is leaving: its direction points away from the road; one walking sideways
    /// towards it (along its sidewalk to the kerb) is coming: its direction points onto it.
    pub fn match_crossing(&self, pos: Vec2, heading: f64) -> Option<CrossingMatch> {
        self.match_crossing_within(pos, heading, 0.0)
    }

    /// [`Map::match_crossing`] for a pose known to within `slack` metres (a noisy
    /// observation): the crossing may be that much farther away.
    pub fn match_crossing_within(
        &self,
        pos: Vec2,
        heading: f64,
        slack: f64,
    ) -> Option<CrossingMatch> {
        let mut best: Option<((bool, bool, f64), CrossingMatch)> = None;
        let slack = slack.max(0.0);
        let reach = 1.0 + slack;
        for (k, c) in self.crossings.iter().enumerate() {
            let f = c.path.project(pos);
            if f.s < -reach || f.s > c.path.length() + reach || f.t.abs() > c.width / 2.0 + reach {
                continue;
            }
            let axis = crate::geometry::unit(c.path.heading_at(f.s));
            let walk = crate::geometry::unit(heading);
            let along = axis.dot(&walk);
            let aligned = along.abs() >= std::f64::consts::FRAC_1_SQRT_2;
            let inside = f.s >= c.road_start - slack
                && f.s <= c.road_end + slack
                && f.t.abs() <= c.width / 2.0 + slack;
            let rank = (inside, aligned, -f.t.abs());
            let better = best.is_none_or(|(b, _)| rank > b);
            if better {
                // Off the road (within the noise) and walking sideways, off the centre line by
                // more than the noise can flip: away from it, it is leaving the crossing; towards
                // it, coming onto the road from the nearer end, whatever the sign of `along`.
                let sideways = Vec2::new(-axis.y, axis.x).dot(&walk);
                let off_road = f.s < c.road_start + slack || f.s > c.road_end - slack;
                let lateral = !aligned
                    && off_road
                    && f.t.abs() > slack
                    && sideways.abs() >= std::f64::consts::FRAC_1_SQRT_2;
                let dir = if lateral {
                    let outwards = if f.s < (c.road_start + c.road_end) / 2.0 {
                        -1.0
                    } else {
                        1.0
                    };
                    if sideways * f.t > 0.0 {
                        outwards
                    } else {
                        -outwards
                    }
                } else if along >= 0.0 {
                    1.0
                } else {
                    -1.0
                };
                let m = CrossingMatch {
                    crossing: k,
                    s: f.s,
                    t: f.t,
                    dir,
                    sideways: !aligned && !off_road,
                };
                best = Some((rank, m));
            }
        }
        best.map(|(_, m)| m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_bits_are_read_right_to_left() {
        assert!(bit("100", 2));
        assert!(!bit("100", 0));
        assert!(!bit("1", 5));
    }

    #[test]
    fn shapes_parse() {
        assert_eq!(
            parse_shape("1,2 3.5,-4").unwrap(),
            vec![v2(1.0, 2.0), v2(3.5, -4.0)]
        );
        assert!(parse_shape("1;2").is_none());
    }
}
