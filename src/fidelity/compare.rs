//! Metrics of one world's episodes and their comparison between two worlds.
//!
//! Each metric is a mean over independent units (a car, a pedestrian, a gap event, an
//! encounter, an episode) with its standard error. Two worlds agree on a metric when the
//! difference is within the metric's tolerance with its ±2 se interval inside it ("yes"),
//! disagree when that interval lies wholly outside it ("NO"), and are undecided otherwise
//! ("?"); fewer than [`MIN_N`] units on either side gives "n/a".

use serde::{Deserialize, Serialize};

use super::collect::{CarRecord, EpisodeData, PROFILE_BINS, PedestrianRecord};
use crate::scene::Outcome;

/// Fewest units per world for a verdict.
pub const MIN_N: usize = 3;
/// Share of the units that must pair up for a paired difference.
pub const PAIRED_SHARE: f64 = 0.8;

/// Tolerances: what the two worlds should agree on once their behaviours are aligned (IDM cars
/// with the same parameters, pedestrians at 1.0 m/s, the same junction rules).
pub mod tol {
    /// Car speeds (m/s).
    pub const CAR_SPEED: f64 = 0.5;
    /// Gaps and waits at the junction (s).
    pub const GAP: f64 = 0.5;
    pub const EGO_WAIT: f64 = 1.0;
    /// Pedestrian speed on the road (m/s), time on the road (s), wait at the kerb (s).
    pub const PED_SPEED: f64 = 0.05;
    pub const PED_ROAD_TIME: f64 = 0.6;
    pub const PED_WAIT: f64 = 1.0;
    /// Fractions (rates, shares of encounters, of cars that stopped, …).
    pub const FRACTION: f64 = 0.05;
    pub const SHARE: f64 = 0.10;
    /// Episode length (steps).
    pub const STEPS: f64 = 10.0;
}

/// Mean, standard error and number of units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub se: f64,
    pub n: usize,
}

impl Stat {
    pub fn of(xs: &[f64]) -> Stat {
        let n = xs.len();
        if n == 0 {
            return Stat {
                mean: f64::NAN,
                se: f64::NAN,
                n,
            };
        }
        let mean = xs.iter().sum::<f64>() / n as f64;
        let se = if n < 2 {
            f64::NAN
        } else {
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            (var / n as f64).sqrt()
        };
        Stat { mean, se, n }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    Yes,
    No,
    Undecided,
    #[serde(rename = "n/a")]
    NotApplicable,
}

impl Verdict {
    /// Whether the difference is taken over pairs: at least [`MIN_N`] of them, covering at
    /// least [`PAIRED_SHARE`] of the smaller world's units (otherwise the pairs are a
    /// selection, e.g. the road users of scenario e born before the worlds diverged).
    pub fn use_pairs(mirror: Stat, sumo: Stat, pairs: Stat) -> bool {
        pairs.n >= MIN_N && pairs.n as f64 >= PAIRED_SHARE * mirror.n.min(sumo.n) as f64
    }

    /// The difference (SUMO − mirror), its standard error and the verdict: over the paired
    /// units when [`Verdict::use_pairs`], otherwise of the two means.
    pub fn judge(mirror: Stat, sumo: Stat, pairs: Stat, tol: f64) -> (f64, f64, Verdict) {
        let (d, se) = if Self::use_pairs(mirror, sumo, pairs) {
            (pairs.mean, pairs.se)
        } else {
            (
                sumo.mean - mirror.mean,
                (mirror.se.powi(2) + sumo.se.powi(2)).sqrt(),
            )
        };
        if mirror.n < MIN_N || sumo.n < MIN_N || !d.is_finite() || !se.is_finite() {
            return (d, se, Verdict::NotApplicable);
        }
        let v = if d.abs() + 2.0 * se <= tol {
            Verdict::Yes
        } else if d.abs() - 2.0 * se > tol {
            Verdict::No
        } else {
            Verdict::Undecided
        };
        (d, se, v)
    }

    pub fn label(self) -> &'static str {
        match self {
            Verdict::Yes => "yes",
            Verdict::No => "NO",
            Verdict::Undecided => "?",
            Verdict::NotApplicable => "n/a",
        }
    }
}

/// One line of the comparison table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricRow {
    pub scenario: String,
    /// outcome, cars, gaps, encounters, pedestrians.
    pub group: String,
    pub metric: String,
    pub unit: String,
    pub mirror: Stat,
    pub sumo: Stat,
    /// Units present in both worlds (same episode, road user and birth step), and whether the
    /// difference is taken over them ([`Verdict::use_pairs`]).
    pub pairs: usize,
    pub paired: bool,
    /// SUMO minus mirror, and its standard error.
    pub diff: f64,
    pub diff_se: f64,
    pub tolerance: f64,
    pub verdict: Verdict,
}

/// A speed profile over the stop-line bins: per bin the mean over cars of their mean speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    pub route: String,
    /// "free" or "following".
    pub regime: String,
    pub bins: Vec<Stat>,
}

/// Identifies a unit across worlds: (episode, entity id, detail: a foe's id or a crossing,
/// the step the road user was first seen). The shared spawn code gives an episode's road
/// users the same ids and birth steps in both worlds as long as their births coincide; a
/// pair is used only when both worlds have that key in a row.
pub type Key = (u64, u32, u32, u32);

/// The samples of one world in one scenario: (group, metric, unit, tolerance, values).
type Rows = Vec<(String, String, String, f64, Vec<(f64, Key)>)>;

fn frac(b: bool) -> f64 {
    if b { 1.0 } else { 0.0 }
}

/// Keys seen in either world, sorted.
fn keys_of<T: Ord + Clone>(
    a: &[EpisodeData],
    b: &[EpisodeData],
    f: impl Fn(&EpisodeData) -> Vec<T>,
) -> Vec<T> {
    let mut r: Vec<T> = a.iter().chain(b).flat_map(f).collect();
    r.sort();
    r.dedup();
    r
}

/// The metric samples of one world, with the route keys of both worlds (so that both give
/// the same rows).
fn samples(
    eps: &[EpisodeData],
    car_routes: &[String],
    gap_keys: &[(String, String, String)],
    enc_routes: &[String],
) -> Rows {
    let mut rows = Vec::new();
    let mut push = |group: &str, metric: String, unit: &str, tol: f64, xs: Vec<(f64, Key)>| {
        rows.push((group.to_string(), metric, unit.to_string(), tol, xs));
    };
    let of = |o: Outcome| {
        eps.iter()
            .map(|e| (frac(e.outcome == o), (e.episode, 0, 0, 0)))
            .collect::<Vec<_>>()
    };
    push(
        "outcome",
        "goal rate".into(),
        "",
        tol::FRACTION,
        of(Outcome::Goal),
    );
    push(
        "outcome",
        "collision rate".into(),
        "",
        tol::FRACTION,
        of(Outcome::Collision),
    );
    push(
        "outcome",
        "timeout rate".into(),
        "",
        tol::FRACTION,
        of(Outcome::Timeout),
    );
    push(
        "outcome",
        "steps (all episodes)".into(),
        "steps",
        tol::STEPS,
        eps.iter()
            .map(|e| (f64::from(e.steps), (e.episode, 0, 0, 0)))
            .collect(),
    );
    push(
        "outcome",
        "steps to goal".into(),
        "steps",
        tol::STEPS,
        eps.iter()
            .filter(|e| e.outcome == Outcome::Goal)
            .map(|e| (f64::from(e.steps), (e.episode, 0, 0, 0)))
            .collect(),
    );
    let cars = || {
        eps.iter()
            .flat_map(|e| e.cars.iter().map(move |c| (e.episode, c)))
    };
    for r in car_routes {
        let on = |f: &dyn Fn(&CarRecord) -> Option<f64>| -> Vec<(f64, Key)> {
            cars()
                .filter(|(_, c)| &c.route == r)
                .filter_map(|(ep, c)| f(c).map(|x| (x, (ep, c.id, 0, c.first_step))))
                .collect()
        };
        push(
            "cars",
            format!("{r} speed, far approach, free"),
            "m/s",
            tol::CAR_SPEED,
            on(&|c| c.far_free),
        );
        push(
            "cars",
            format!("{r} speed, far approach, following"),
            "m/s",
            tol::CAR_SPEED,
            on(&|c| c.far_follow),
        );
        push(
            "cars",
            format!("{r} speed crossing the stop line"),
            "m/s",
            tol::CAR_SPEED,
            on(&|c| c.line_speed),
        );
        push(
            "cars",
            format!("{r} share stopping before the line"),
            "",
            tol::SHARE,
            on(&|c| c.stopped_at_line.map(frac)),
        );
    }
    let gaps = || {
        eps.iter()
            .flat_map(|e| e.gaps.iter().map(move |g| (e.episode, g)))
    };
    for (who, route, foe) in gap_keys {
        let sel = |acc: bool| -> Vec<(f64, Key)> {
            gaps()
                .filter(|(_, g)| {
                    &g.who == who && &g.route == route && &g.foe_route == foe && g.accepted == acc
                })
                .map(|(ep, g)| (g.gap, (ep, g.id, g.foe_id, g.foe_first_step)))
                .collect()
        };
        let name = if who == "ego" {
            "ego".to_string()
        } else {
            format!("{route} car")
        };
        push(
            "gaps",
            format!("{name} accepted gap to {foe}"),
            "s",
            tol::GAP,
            sel(true),
        );
        push(
            "gaps",
            format!("{name} rejected gap to {foe}"),
            "s",
            tol::GAP,
            sel(false),
        );
    }
    let encs = || {
        eps.iter()
            .flat_map(|e| e.encounters.iter().map(move |x| (e.episode, x)))
    };
    for r in enc_routes {
        let on = || encs().filter(|(_, x)| &x.route == r);
        push(
            "encounters",
            format!("ego vs {r}: car passes first"),
            "",
            tol::SHARE,
            on().filter_map(|(ep, x)| x.car_first.map(|f| (frac(f), (ep, x.id, 0, x.first_step))))
                .collect(),
        );
        push(
            "encounters",
            format!("ego vs {r}: unresolved"),
            "",
            tol::SHARE,
            on().map(|(ep, x)| (frac(x.car_first.is_none()), (ep, x.id, 0, x.first_step)))
                .collect(),
        );
        push(
            "encounters",
            format!("ego vs {r}: ego wait"),
            "s",
            tol::EGO_WAIT,
            on().map(|(ep, x)| (x.ego_wait_s, (ep, x.id, 0, x.first_step)))
                .collect(),
        );
    }
    let peds = |f: &dyn Fn(&PedestrianRecord) -> Option<f64>| -> Vec<(f64, Key)> {
        eps.iter()
            .flat_map(|e| e.pedestrians.iter().map(move |p| (e.episode, p)))
            .filter_map(|(ep, p)| f(p).map(|x| (x, (ep, p.id, p.crossing as u32, p.first_step))))
            .collect()
    };
    push(
        "pedestrians",
        "speed on the road".into(),
        "m/s",
        tol::PED_SPEED,
        peds(&|p| p.road_speed),
    );
    push(
        "pedestrians",
        "time on the road (kerb to kerb)".into(),
        "s",
        tol::PED_ROAD_TIME,
        peds(&|p| p.road_time_s),
    );
    push(
        "pedestrians",
        "wait at the kerb".into(),
        "s",
        tol::PED_WAIT,
        peds(&|p| p.kerb_wait_s),
    );
    push(
        "pedestrians",
        "share waiting > 0.5 s at the kerb".into(),
        "",
        tol::SHARE,
        peds(&|p| p.kerb_wait_s.map(|w| frac(w > 0.5))),
    );
    push(
        "pedestrians",
        "share first seen on the road".into(),
        "",
        tol::SHARE,
        peds(&|p| Some(frac(p.started_on_road))),
    );
    rows
}

/// SUMO − mirror over the units both worlds have (same key).
fn paired(a: &[(f64, Key)], b: &[(f64, Key)]) -> Stat {
    let sumo: std::collections::BTreeMap<Key, f64> = b.iter().map(|(x, k)| (*k, *x)).collect();
    let d: Vec<f64> = a
        .iter()
        .filter_map(|(x, k)| sumo.get(k).map(|y| y - x))
        .collect();
    Stat::of(&d)
}

/// The comparison rows of one scenario; metrics with no unit in either world are left out.
pub fn compare(scenario: &str, mirror: &[EpisodeData], sumo: &[EpisodeData]) -> Vec<MetricRow> {
    let car_routes = keys_of(mirror, sumo, |e| {
        e.cars.iter().map(|c| c.route.clone()).collect()
    });
    let enc_routes = keys_of(mirror, sumo, |e| {
        e.encounters.iter().map(|c| c.route.clone()).collect()
    });
    let gap_keys = keys_of(mirror, sumo, |e| {
        e.gaps
            .iter()
            .map(|g| (g.who.clone(), g.route.clone(), g.foe_route.clone()))
            .collect()
    });
    let a = samples(mirror, &car_routes, &gap_keys, &enc_routes);
    let b = samples(sumo, &car_routes, &gap_keys, &enc_routes);
    a.into_iter()
        .zip(b)
        .filter(|(x, y)| !x.4.is_empty() || !y.4.is_empty())
        .map(|((group, metric, unit, tol, xa), (_, _, _, _, xb))| {
            let values = |xs: &[(f64, Key)]| xs.iter().map(|x| x.0).collect::<Vec<_>>();
            let (m, s) = (Stat::of(&values(&xa)), Stat::of(&values(&xb)));
            let pairs = paired(&xa, &xb);
            let (diff, diff_se, verdict) = Verdict::judge(m, s, pairs, tol);
            MetricRow {
                scenario: scenario.to_string(),
                group,
                metric,
                unit,
                mirror: m,
                sumo: s,
                pairs: pairs.n,
                paired: Verdict::use_pairs(m, s, pairs),
                diff,
                diff_se,
                tolerance: tol,
                verdict,
            }
        })
        .collect()
}

/// The speed profiles of one world, per route and regime.
pub fn profiles(eps: &[EpisodeData]) -> Vec<Profile> {
    let mut routes: Vec<String> = eps
        .iter()
        .flat_map(|e| e.cars.iter().map(|c| c.route.clone()))
        .collect();
    routes.sort();
    routes.dedup();
    let mut out = Vec::new();
    for r in routes {
        for regime in ["free", "following"] {
            let bins = (0..PROFILE_BINS)
                .map(|b| {
                    let xs: Vec<f64> = eps
                        .iter()
                        .flat_map(|e| e.cars.iter())
                        .filter(|c| c.route == r)
                        .filter_map(|c| {
                            if regime == "free" {
                                c.free_bins[b]
                            } else {
                                c.follow_bins[b]
                            }
                        })
                        .collect();
                    Stat::of(&xs)
                })
                .collect();
            out.push(Profile {
                route: r.clone(),
                regime: regime.into(),
                bins,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(mean: f64, se: f64, n: usize) -> Stat {
        Stat { mean, se, n }
    }

    #[test]
    fn verdicts_against_the_tolerance() {
        let none = st(f64::NAN, f64::NAN, 0);
        let v = |a, b| Verdict::judge(a, b, none, 0.5).2;
        assert_eq!(v(st(5.0, 0.1, 50), st(5.1, 0.1, 50)), Verdict::Yes);
        assert_eq!(v(st(5.0, 0.1, 50), st(6.0, 0.1, 50)), Verdict::No);
        assert_eq!(v(st(5.0, 0.2, 50), st(5.4, 0.2, 50)), Verdict::Undecided);
        assert_eq!(v(st(5.0, 0.1, 2), st(5.0, 0.1, 50)), Verdict::NotApplicable);
        // Pairs covering the units decide: a paired shift of 0.1 ± 0.01 agrees although the
        // two means carry a large spread.
        let (a, b) = (st(5.0, 1.0, 40), st(5.1, 1.0, 40));
        let (d, _, verdict) = Verdict::judge(a, b, st(0.1, 0.01, 40), 0.5);
        assert_eq!((d, verdict), (0.1, Verdict::Yes));
        // Too few pairs (a selection of the units): the unpaired difference is used.
        assert!(!Verdict::use_pairs(a, b, st(0.1, 0.01, 10)));
    }

    #[test]
    fn stats_of_samples() {
        let s = Stat::of(&[1.0, 2.0, 3.0]);
        assert_eq!((s.mean, s.n), (2.0, 3));
        assert!((s.se - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(Stat::of(&[]).mean.is_nan());
    }
}
