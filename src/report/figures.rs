//! The report's figures, each drawn once per backend by the same code (plotters' SVG and
//! bitmap backends through `fidelity::plot::both!`, with the embedded DejaVuSans).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::paper::{self, FIG6_DECISION, FIG6_UPDATE, PaperTiming};
use crate::bench::{DecisionReport, UpdaterReport};
use crate::error::Result;
use crate::eval::EvalRecord;
use crate::fidelity::plot::{both, perr, register};

const POLICIES: [&str; 4] = ["rule-based", "safe-rule-based", "rl", "safe-rl"];
const UPDATERS: [&str; 3] = ["previous", "ensemble", "particle"];
const PALETTE: [RGBColor; 7] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];

fn rank(list: &[&str], x: &str) -> usize {
    list.iter().position(|y| *y == x).unwrap_or(list.len())
}

/// A (policy, updater) series.
pub(super) type Series<'a> = (&'a str, &'a str);

/// The records of Fig. 7, arranged by world, scenario and series.
pub(super) struct Grid<'a> {
    /// "mirror" before "sumo", then any other world by name.
    pub worlds: Vec<&'a str>,
    pub scenarios: Vec<&'a str>,
    /// Policies in the order rule-based, safe rule-based, RL, safe RL (others after, by
    /// name); per policy the updaters previous, ensemble, particle.
    pub series: Vec<Series<'a>>,
    cells: BTreeMap<(&'a str, &'a str, &'a str, &'a str), &'a EvalRecord>,
}

impl<'a> Grid<'a> {
    pub fn new(records: &[&'a EvalRecord]) -> Self {
        let mut worlds: Vec<&str> = records.iter().map(|r| r.world.as_str()).collect();
        worlds.sort_by_key(|w| (rank(&["mirror", "sumo"], w), *w));
        worlds.dedup();
        let mut scenarios: Vec<&str> = records.iter().map(|r| r.scenario.as_str()).collect();
        scenarios.sort();
        scenarios.dedup();
        let mut series: Vec<Series> = records
            .iter()
            .map(|r| (r.policy.as_str(), r.updater.as_str()))
            .collect();
        series.sort_by_key(|(p, u)| (rank(&POLICIES, p), *p, rank(&UPDATERS, u), *u));
        series.dedup();
        let cells = records
            .iter()
            .map(|r| {
                (
                    (
                        r.world.as_str(),
                        r.scenario.as_str(),
                        r.policy.as_str(),
                        r.updater.as_str(),
                    ),
                    *r,
                )
            })
            .collect();
        Grid {
            worlds,
            scenarios,
            series,
            cells,
        }
    }

    pub fn get(&self, world: &str, scenario: &str, s: Series) -> Option<&'a EvalRecord> {
        self.cells.get(&(world, scenario, s.0, s.1)).copied()
    }

    /// The series with a record at `scenario` in any world.
    pub fn slots(&self, scenario: &str) -> Vec<Series<'a>> {
        self.series
            .iter()
            .copied()
            .filter(|&s| {
                self.worlds
                    .iter()
                    .any(|w| self.get(w, scenario, s).is_some())
            })
            .collect()
    }

    fn color(&self, s: Series) -> RGBColor {
        let base = PALETTE[rank(&POLICIES, s.0).min(PALETTE.len() - 1)];
        let mix = |c: RGBColor, to: u8, t: f64| {
            let f = |x: u8| (f64::from(x) * (1.0 - t) + f64::from(to) * t).round() as u8;
            RGBColor(f(c.0), f(c.1), f(c.2))
        };
        match s.1 {
            "previous" => base,
            "ensemble" => mix(base, 255, 0.5),
            "particle" => mix(base, 0, 0.45),
            _ => mix(base, 255, 0.75),
        }
    }
}

/// The world's name as the figures write it.
pub(super) fn world_title(w: &str) -> String {
    match w {
        "mirror" => "mirror".into(),
        "sumo" => "SUMO".into(),
        other => other.into(),
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Metric {
    Steps,
    Collision,
}

impl Metric {
    /// Our (value, se) in the figure's unit.
    fn ours(self, r: &EvalRecord) -> (f64, f64) {
        match self {
            Metric::Steps => (r.steps_all_mean, r.steps_all_se),
            Metric::Collision => (100.0 * r.collision_rate, 100.0 * r.collision_se),
        }
    }

    /// The paper's value for this bar, and whether its belief is ours.
    fn paper(self, scenario: &str, s: Series) -> Option<(f64, bool)> {
        let (ps, same) = paper::fig7_series(s.0, s.1)?;
        let (steps, coll) = paper::fig7_value(ps, scenario)?;
        Some((
            match self {
                Metric::Steps => steps.0,
                Metric::Collision => 100.0 * coll.0,
            },
            same,
        ))
    }
}

fn split_title<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>> {
    root.fill(&WHITE).map_err(perr)?;
    let (top, rest) = root.split_vertically(40);
    top.titled(title, ("sans-serif", 22)).map_err(perr)?;
    Ok(rest)
}

/// A diamond marker of the paper's value, filled when the belief is ours.
fn diamond<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    at: (i32, i32),
    filled: bool,
) -> Result<()> {
    let r = 6;
    let pts = |d: i32| {
        vec![
            (at.0, at.1 - d),
            (at.0 + d, at.1),
            (at.0, at.1 + d),
            (at.0 - d, at.1),
        ]
    };
    if filled {
        area.draw(&Polygon::new(pts(r), BLACK.filled()))
            .map_err(perr)?;
    } else {
        area.draw(&Polygon::new(pts(r), WHITE.filled()))
            .map_err(perr)?;
        let mut p = pts(r);
        p.push(p[0]);
        area.draw(&PathElement::new(p, BLACK.stroke_width(2)))
            .map_err(perr)?;
    }
    Ok(())
}

fn nice_max(m: f64, metric: Metric) -> f64 {
    match metric {
        Metric::Steps => ((m * 1.08 / 50.0).ceil() * 50.0).max(50.0),
        Metric::Collision if m <= 0.9 => 1.0,
        Metric::Collision => (m * 1.12).ceil(),
    }
}

fn bar_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    g: &Grid,
    world: &str,
    metric: Metric,
    ymax: f64,
) -> Result<()> {
    let n = g.scenarios.len();
    let caption = match metric {
        Metric::Steps => format!(
            "{}: steps to the goal (all episodes, timeouts at 400)",
            world_title(world)
        ),
        Metric::Collision => format!("{}: collision rate (%)", world_title(world)),
    };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(10)
        .margin_right(16)
        .x_label_area_size(34)
        .y_label_area_size(58)
        .build_cartesian_2d(0.0..n as f64, 0.0..ymax)
        .map_err(perr)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_labels(8)
        .y_label_formatter(&|y| match metric {
            Metric::Steps => format!("{y:.0}"),
            Metric::Collision => format!("{y:.1}"),
        })
        .y_desc(match metric {
            Metric::Steps => "steps (0.1 s)",
            Metric::Collision => "collisions (%)",
        })
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.12))
        .draw()
        .map_err(perr)?;
    let max_slots = g
        .scenarios
        .iter()
        .map(|s| g.slots(s).len())
        .max()
        .unwrap_or(1)
        .max(1);
    let w = 0.84 / max_slots as f64;
    let base = area.get_base_pixel();
    let rel = |p: (i32, i32)| (p.0 - base.0, p.1 - base.1);
    let mut marks = Vec::new();
    for (i, sc) in g.scenarios.iter().enumerate() {
        let slots = g.slots(sc);
        let x_start = i as f64 + 0.5 - w * slots.len() as f64 / 2.0;
        for (k, &s) in slots.iter().enumerate() {
            let Some(r) = g.get(world, sc, s) else {
                continue;
            };
            let x0 = x_start + k as f64 * w;
            let xc = x0 + w / 2.0;
            let (v, se) = metric.ours(r);
            let color = g.color(s);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0 + 0.06 * w, 0.0), (x0 + 0.94 * w, v.min(ymax))],
                    color.filled(),
                )))
                .map_err(perr)?;
            if se > 0.0 {
                chart
                    .draw_series(std::iter::once(ErrorBar::new_vertical(
                        xc,
                        (v - se).max(0.0),
                        v,
                        (v + se).min(ymax),
                        BLACK.stroke_width(1),
                        5,
                    )))
                    .map_err(perr)?;
            }
            if let Some((p, same)) = metric.paper(sc, s) {
                marks.push((rel(chart.backend_coord(&(xc, p.min(ymax)))), same));
            }
        }
        // The scenario's name under its group.
        let (x, y) = rel(chart.backend_coord(&(i as f64 + 0.5, 0.0)));
        area.draw(&Text::new(
            format!("scenario {sc}"),
            (x, y + 12),
            TextStyle::from(("sans-serif", 15).into_font()).pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(perr)?;
    }
    for (at, same) in marks {
        diamond(area, at, same)?;
    }
    Ok(())
}

/// A legend entry: a colour swatch and/or a paper marker (filled or not), and its label.
type Entry = (Option<RGBColor>, Option<bool>, String);

const LEGEND_FONT: u32 = 15;
const LEGEND_ROW: u32 = 26;

/// Where each entry goes (left to right, wrapping at `width`), and the number of rows; the
/// label widths are the font's, measured by the backend.
fn legend_layout<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[Entry],
    width: u32,
) -> Result<(Vec<(i32, i32)>, u32)> {
    let font = TextStyle::from(("sans-serif", LEGEND_FONT).into_font());
    let (mut x, mut y, mut rows) = (20i32, 14i32, 1);
    let mut at = Vec::new();
    for (_, _, label) in entries {
        let (tw, _) = area.estimate_text_size(label, &font).map_err(perr)?;
        let w = 30 + tw as i32 + 28;
        if x + w > width as i32 - 10 && x > 20 {
            x = 20;
            y += LEGEND_ROW as i32;
            rows += 1;
        }
        at.push((x, y));
        x += w;
    }
    Ok((at, rows))
}

fn legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, entries: &[Entry]) -> Result<()> {
    let (width, _) = area.dim_in_pixel();
    let (at, _) = legend_layout(area, entries, width)?;
    let style = TextStyle::from(("sans-serif", LEGEND_FONT).into_font())
        .pos(Pos::new(HPos::Left, VPos::Center));
    for ((color, marker, label), &(x, y)) in entries.iter().zip(&at) {
        if let Some(c) = color {
            area.draw(&Rectangle::new([(x, y - 7), (x + 22, y + 7)], c.filled()))
                .map_err(perr)?;
        }
        if let Some(same) = marker {
            diamond(area, (x + 11, y), *same)?;
        }
        area.draw(&Text::new(label.clone(), (x + 30, y), style.clone()))
            .map_err(perr)?;
    }
    Ok(())
}

fn fig7_legend(g: &Grid) -> Vec<Entry> {
    let mut e: Vec<_> = g
        .series
        .iter()
        .map(|&s| (Some(g.color(s)), None, format!("{} · {}", s.0, s.1)))
        .collect();
    let marked = |same: bool| {
        g.series.iter().any(|&s| {
            g.scenarios
                .iter()
                .any(|sc| Metric::Steps.paper(sc, s).is_some_and(|(_, m)| m == same))
        })
    };
    if marked(true) {
        e.push((
            None,
            Some(true),
            "the paper (Fig. 7), same policy and belief".into(),
        ));
    }
    if marked(false) {
        e.push((
            None,
            Some(false),
            "the paper's policy on its ensemble updater (our belief differs)".into(),
        ));
    }
    e
}

const FIG7_WIDTH: u32 = 1500;

fn draw_fig7<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, g: &Grid) -> Result<()> {
    let rest = split_title(
        root,
        "Fig. 7: steps to the goal and collision rate per scenario and policy (bars ± 1 standard error)",
    )?;
    let entries = fig7_legend(g);
    let (_, rows) = legend_layout(root, &entries, FIG7_WIDTH)?;
    let legend_h = 16 + LEGEND_ROW * rows;
    let h = rest.dim_in_pixel().1;
    let (grid_area, legend_area) = rest.split_vertically(h - legend_h);
    let cols = g.worlds.len().max(1);
    let panels = grid_area.split_evenly((2, cols));
    for metric in [Metric::Steps, Metric::Collision] {
        let top = g
            .worlds
            .iter()
            .flat_map(|w| {
                g.scenarios.iter().flat_map(move |sc| {
                    g.slots(sc).into_iter().filter_map(move |s| {
                        let r = g.get(w, sc, s)?;
                        let (v, se) = metric.ours(r);
                        let p = metric.paper(sc, s).map_or(0.0, |p| p.0);
                        Some((v + se).max(p))
                    })
                })
            })
            .fold(0.0f64, f64::max);
        let ymax = nice_max(top, metric);
        let row = if metric == Metric::Steps { 0 } else { 1 };
        for (c, w) in g.worlds.iter().enumerate() {
            bar_panel(&panels[row * cols + c], g, w, metric, ymax)?;
        }
    }
    legend(&legend_area, &entries)
}

/// Fig. 7 into `stem.svg` and `stem.png`.
pub(super) fn fig7(records: &[&EvalRecord], stem: &Path) -> Result<Vec<PathBuf>> {
    register();
    let g = Grid::new(records);
    // The legend's rows, measured on a bitmap of the figure's width (the same font as both
    // backends use).
    let rows = {
        let mut buf = vec![0u8; FIG7_WIDTH as usize * 3];
        let probe = BitMapBackend::with_buffer(&mut buf, (FIG7_WIDTH, 1)).into_drawing_area();
        legend_layout(&probe, &fig7_legend(&g), FIG7_WIDTH)?.1
    };
    let height = 880 + LEGEND_ROW * rows;
    Ok(both!(
        stem.to_path_buf(),
        (FIG7_WIDTH, height),
        draw_fig7,
        &g
    ))
}

/// One line of Fig. 6: label, color, (cars, µs) points, and whether it is the paper's.
type Line = (String, RGBColor, Vec<(f64, f64)>, bool);

fn timing_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    lines: &[Line],
) -> Result<()> {
    let pts = lines.iter().flat_map(|l| l.2.iter()).filter(|p| p.1 > 0.0);
    let (lo, hi) = pts.fold((f64::INFINITY, 0.0f64), |(lo, hi), p| {
        (lo.min(p.1), hi.max(p.1))
    });
    let (lo, hi) = if lo.is_finite() {
        (
            10f64.powf(lo.log10().floor()) / 2.0,
            10f64.powf((hi * 2.0).log10().ceil() + 1.0),
        )
    } else {
        (0.1, 1e6)
    };
    let max_cars = lines
        .iter()
        .flat_map(|l| l.2.iter())
        .fold(10.0f64, |m, p| m.max(p.0));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .margin_right(20)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.5..max_cars + 0.5, (lo..hi).log_scale())
        .map_err(perr)?;
    chart
        .configure_mesh()
        .x_desc("number of cars (one pedestrian)")
        .y_desc("time (log scale)")
        .x_labels(max_cars as usize)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| duration_label(*y))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.12))
        .draw()
        .map_err(perr)?;
    for (label, color, points, is_paper) in lines {
        let points: Vec<(f64, f64)> = points.iter().copied().filter(|p| p.1 > 0.0).collect();
        let color = *color;
        let width = if *is_paper { 3 } else { 2 };
        chart
            .draw_series(LineSeries::new(points.clone(), color.stroke_width(width)))
            .map_err(perr)?
            .label(label.clone())
            .legend(move |(x, y)| {
                PathElement::new([(x, y), (x + 22, y)], color.stroke_width(width))
            });
        if *is_paper {
            chart
                .draw_series(
                    points
                        .iter()
                        .map(|&p| TriangleMarker::new(p, 5, color.filled())),
                )
                .map_err(perr)?;
        } else {
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(perr)?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(perr)?;
    Ok(())
}

/// A time in µs as the axis writes it: µs, ms or s.
fn duration_label(us: f64) -> String {
    let (v, unit) = if us >= 1e6 {
        (us / 1e6, "s")
    } else if us >= 1e3 {
        (us / 1e3, "ms")
    } else {
        (us, "µs")
    };
    let v = if v >= 1.0 {
        format!("{v:.0}")
    } else {
        format!("{}", (v * 1e3).round() / 1e3)
    };
    format!("{v} {unit}")
}

fn paper_line(t: &PaperTiming) -> Line {
    (
        t.label.to_string(),
        RGBColor(60, 60, 60),
        t.ms.iter()
            .map(|&(n, ms)| (f64::from(n), 1000.0 * ms))
            .collect(),
        true,
    )
}

fn draw_fig6<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    decision: Option<&DecisionReport>,
    updater: Option<&UpdaterReport>,
) -> Result<()> {
    let rest = split_title(
        root,
        "Fig. 6: online computation time against the number of cars (one thread)",
    )?;
    let panels = rest.split_evenly((1, 2));
    let group = |names: Vec<(&str, f64, f64)>, order: &[&str]| -> Vec<Line> {
        let mut keys: Vec<&str> = names.iter().map(|n| n.0).collect();
        keys.sort_by_key(|k| (rank(order, k), *k));
        keys.dedup();
        keys.iter()
            .map(|k| {
                let mut pts: Vec<(f64, f64)> = names
                    .iter()
                    .filter(|n| n.0 == *k)
                    .map(|n| (n.1, n.2))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                (
                    format!("ours: {k}"),
                    PALETTE[rank(order, k).min(PALETTE.len() - 1)],
                    pts,
                    false,
                )
            })
            .collect()
    };
    let mut left = vec![paper_line(&FIG6_DECISION)];
    if let Some(d) = decision {
        left.extend(group(
            d.rows
                .iter()
                .map(|r| (r.policy.as_str(), f64::from(r.n_cars), r.decision_us))
                .collect(),
            &POLICIES,
        ));
    }
    timing_panel(&panels[0], "decision: one policy call that decides", &left)?;
    let mut right = vec![paper_line(&FIG6_UPDATE)];
    if let Some(u) = updater {
        right.extend(group(
            u.rows
                .iter()
                .map(|r| (r.updater.as_str(), f64::from(r.n_cars), r.update_us))
                .collect(),
            &UPDATERS,
        ));
    }
    timing_panel(&panels[1], "belief update: one step", &right)
}

/// Fig. 6 into `stem.svg` and `stem.png`.
pub(super) fn fig6(
    decision: Option<&DecisionReport>,
    updater: Option<&UpdaterReport>,
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    register();
    Ok(both!(
        stem.to_path_buf(),
        (1400, 560),
        draw_fig6,
        decision,
        updater
    ))
}
