//! Planar geometry: polylines with a Frenet frame, oriented boxes with a separating-axis
//! overlap test, and segment/polygon tests for occlusion.

use nalgebra::Vector2;

pub type Vec2 = Vector2<f64>;

pub fn v2(x: f64, y: f64) -> Vec2 {
    Vec2::new(x, y)
}

/// Unit vector of a heading (radians, counter-clockwise from +x).
pub fn unit(heading: f64) -> Vec2 {
    v2(heading.cos(), heading.sin())
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    } else if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    a
}

fn cross(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Frenet coordinates of a point relative to a polyline: `s` along it, `t` to its left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frenet {
    pub s: f64,
    pub t: f64,
}

/// A polyline parametrised by arc length. Beyond its ends it extends along the first and last
/// segments, so projections and positions are defined everywhere.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    points: Vec<Vec2>,
    cum: Vec<f64>,
    /// Per segment: its unit direction and heading.
    dirs: Vec<(Vec2, f64)>,
}

impl Polyline {
    /// Builds a polyline, dropping repeated points. Needs at least two distinct points.
    pub fn new(points: Vec<Vec2>) -> Option<Self> {
        let mut pts: Vec<Vec2> = Vec::with_capacity(points.len());
        for p in points {
            if !p.x.is_finite() || !p.y.is_finite() {
                return None;
            }
            if pts.last().is_none_or(|q| (p - q).norm() > 1e-9) {
                pts.push(p);
            }
        }
        if pts.len() < 2 {
            return None;
        }
        let mut cum = Vec::with_capacity(pts.len());
        cum.push(0.0);
        for w in pts.windows(2) {
            cum.push(cum.last().unwrap() + (w[1] - w[0]).norm());
        }
        let dirs = (0..pts.len() - 1)
            .map(|i| {
                let d = (pts[i + 1] - pts[i]) / (cum[i + 1] - cum[i]);
                (d, d.y.atan2(d.x))
            })
            .collect();
        Some(Self {
            points: pts,
            cum,
            dirs,
        })
    }

    /// Concatenates polylines end to end (each is expected to start where the previous ends).
    pub fn concat(parts: &[&Polyline]) -> Option<Self> {
        let mut pts = Vec::new();
        for p in parts {
            pts.extend_from_slice(&p.points);
        }
        Self::new(pts)
    }

    pub fn points(&self) -> &[Vec2] {
        &self.points
    }

    pub fn length(&self) -> f64 {
        *self.cum.last().unwrap()
    }

    fn segment_index(&self, s: f64) -> usize {
        let n = self.points.len() - 1;
        match self.cum.binary_search_by(|c| c.total_cmp(&s)) {
            Ok(i) => i.min(n - 1),
            Err(i) => i.saturating_sub(1).min(n - 1),
        }
    }

    fn segment_dir(&self, i: usize) -> Vec2 {
        self.dirs[i].0
    }

    /// Position and heading of the Frenet point (s, t).
    pub fn to_world(&self, s: f64, t: f64) -> (Vec2, f64) {
        let i = self.segment_index(s);
        let (d, heading) = self.dirs[i];
        let normal = v2(-d.y, d.x);
        let p = self.points[i] + d * (s - self.cum[i]) + normal * t;
        (p, heading)
    }

    pub fn point_at(&self, s: f64) -> Vec2 {
        self.to_world(s, 0.0).0
    }

    pub fn heading_at(&self, s: f64) -> f64 {
        self.dirs[self.segment_index(s)].1
    }

    /// Nearest-point projection. Points beyond the ends project onto the extended end
    /// segments, so `s` may be negative or exceed the length.
    pub fn project(&self, p: Vec2) -> Frenet {
        let n = self.points.len() - 1;
        let mut best = (f64::INFINITY, Frenet { s: 0.0, t: 0.0 });
        for i in 0..n {
            let a = self.points[i];
            let d = self.segment_dir(i);
            let seg_len = self.cum[i + 1] - self.cum[i];
            let mut u = (p - a).dot(&d);
            if i > 0 {
                u = u.max(0.0);
            }
            if i < n - 1 {
                u = u.min(seg_len);
            }
            let foot = a + d * u;
            let dist = (p - foot).norm();
            if dist < best.0 - 1e-12 {
                best = (
                    dist,
                    Frenet {
                        s: self.cum[i] + u,
                        t: cross(d, p - a),
                    },
                );
            }
        }
        best.1
    }

    /// Arc lengths at which the segment a-b crosses this polyline, ascending.
    pub fn intersections_with_segment(&self, a: Vec2, b: Vec2) -> Vec<f64> {
        let mut out = Vec::new();
        for i in 0..self.points.len() - 1 {
            if let Some((u, _)) = segment_intersection(self.points[i], self.points[i + 1], a, b) {
                out.push(self.cum[i] + u * (self.cum[i + 1] - self.cum[i]));
            }
        }
        out.sort_by(f64::total_cmp);
        out
    }

    /// First crossing with another polyline: (s on self, s on other).
    pub fn first_intersection(&self, other: &Polyline) -> Option<(f64, f64)> {
        let mut best: Option<(f64, f64)> = None;
        for i in 0..self.points.len() - 1 {
            for j in 0..other.points.len() - 1 {
                if let Some((u, w)) = segment_intersection(
                    self.points[i],
                    self.points[i + 1],
                    other.points[j],
                    other.points[j + 1],
                ) {
                    let s = self.cum[i] + u * (self.cum[i + 1] - self.cum[i]);
                    let so = other.cum[j] + w * (other.cum[j + 1] - other.cum[j]);
                    if best.is_none_or(|(b, _)| s < b) {
                        best = Some((s, so));
                    }
                }
            }
        }
        best
    }
}

/// Intersection of segments p0-p1 and q0-q1 as fractions (u along p, w along q), touching included.
pub fn segment_intersection(p0: Vec2, p1: Vec2, q0: Vec2, q1: Vec2) -> Option<(f64, f64)> {
    let r = p1 - p0;
    let s = q1 - q0;
    let denom = cross(r, s);
    let qp = q0 - p0;
    if denom.abs() < 1e-12 {
        return None; // parallel or collinear: no single crossing point
    }
    let u = cross(qp, s) / denom;
    let w = cross(qp, r) / denom;
    const EPS: f64 = 1e-9;
    ((-EPS..=1.0 + EPS).contains(&u) && (-EPS..=1.0 + EPS).contains(&w))
        .then_some((u.clamp(0.0, 1.0), w.clamp(0.0, 1.0)))
}

/// Whether segments a-b and c-d share a point (collinear overlaps included).
pub fn segments_intersect(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> bool {
    fn orient(a: Vec2, b: Vec2, c: Vec2) -> f64 {
        cross(b - a, c - a)
    }
    fn on_segment(a: Vec2, b: Vec2, p: Vec2) -> bool {
        p.x >= a.x.min(b.x) - 1e-12
            && p.x <= a.x.max(b.x) + 1e-12
            && p.y >= a.y.min(b.y) - 1e-12
            && p.y <= a.y.max(b.y) + 1e-12
    }
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on_segment(c, d, a))
        || (d2 == 0.0 && on_segment(c, d, b))
        || (d3 == 0.0 && on_segment(a, b, c))
        || (d4 == 0.0 && on_segment(a, b, d))
}

/// Even-odd point-in-polygon test (the polygon may be open or closed).
pub fn point_in_polygon(p: Vec2, poly: &[Vec2]) -> bool {
    let n = poly.len();
    if n < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Whether the segment a-b touches the polygon: crosses an edge or lies inside it.
pub fn segment_hits_polygon(a: Vec2, b: Vec2, poly: &[Vec2]) -> bool {
    let n = poly.len();
    if n < 2 {
        return false;
    }
    (0..n).any(|i| segments_intersect(a, b, poly[i], poly[(i + 1) % n]))
        || point_in_polygon(a, poly)
}

/// A rectangle of the given length (along the heading) and width, centred on `center`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    pub center: Vec2,
    pub heading: f64,
    pub length: f64,
    pub width: f64,
}

impl OrientedBox {
    pub fn new(center: Vec2, heading: f64, length: f64, width: f64) -> Self {
        Self {
            center,
            heading,
            length,
            width,
        }
    }

    pub fn axes(&self) -> (Vec2, Vec2) {
        let u = unit(self.heading);
        (u, v2(-u.y, u.x))
    }

    /// Corners counter-clockwise, starting front-right.
    pub fn corners(&self) -> [Vec2; 4] {
        let (u, n) = self.axes();
        let (hl, hw) = (self.length / 2.0, self.width / 2.0);
        let c = self.center;
        [
            c + u * hl - n * hw,
            c + u * hl + n * hw,
            c - u * hl + n * hw,
            c - u * hl - n * hw,
        ]
    }

    /// Separating-axis test; boxes that only touch do not overlap.
    pub fn overlaps(&self, other: &OrientedBox) -> bool {
        let d = other.center - self.center;
        let bound = self.length.hypot(self.width) / 2.0 + other.length.hypot(other.width) / 2.0;
        if d.norm_squared() > bound * bound {
            return false;
        }
        let (u1, n1) = self.axes();
        let (u2, n2) = other.axes();
        let half = |axis: Vec2, u: Vec2, n: Vec2, l: f64, w: f64| {
            (u.dot(&axis)).abs() * l / 2.0 + (n.dot(&axis)).abs() * w / 2.0
        };
        for axis in [u1, n1, u2, n2] {
            let r1 = half(axis, u1, n1, self.length, self.width);
            let r2 = half(axis, u2, n2, other.length, other.width);
            if d.dot(&axis).abs() >= r1 + r2 {
                return false;
            }
        }
        true
    }

    pub fn contains(&self, p: Vec2) -> bool {
        let (u, n) = self.axes();
        let d = p - self.center;
        d.dot(&u).abs() <= self.length / 2.0 && d.dot(&n).abs() <= self.width / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn polyline_rejects_degenerate() {
        assert!(Polyline::new(vec![v2(0.0, 0.0)]).is_none());
        assert!(Polyline::new(vec![v2(0.0, 0.0), v2(0.0, 0.0)]).is_none());
        assert!(Polyline::new(vec![v2(0.0, 0.0), v2(f64::NAN, 0.0)]).is_none());
    }

    #[test]
    fn segments() {
        assert!(segments_intersect(
            v2(0., 0.),
            v2(2., 2.),
            v2(0., 2.),
            v2(2., 0.)
        ));
        assert!(!segments_intersect(
            v2(0., 0.),
            v2(1., 0.),
            v2(0., 1.),
            v2(1., 1.)
        ));
        assert!(segments_intersect(
            v2(0., 0.),
            v2(1., 0.),
            v2(1., 0.),
            v2(1., 1.)
        ));
        let sq = [v2(0., 0.), v2(1., 0.), v2(1., 1.), v2(0., 1.)];
        assert!(segment_hits_polygon(v2(-1., 0.5), v2(2., 0.5), &sq));
        assert!(segment_hits_polygon(v2(0.2, 0.2), v2(0.8, 0.8), &sq));
        assert!(!segment_hits_polygon(v2(-1., 2.), v2(2., 2.), &sq));
    }

    #[test]
    fn box_corners_ccw() {
        let b = OrientedBox::new(v2(0., 0.), FRAC_PI_2, 4.0, 2.0);
        let c = b.corners();
        assert!((c[0] - v2(1., 2.)).norm() < 1e-12);
        assert!((c[2] - v2(-1., -2.)).norm() < 1e-12);
    }
}
