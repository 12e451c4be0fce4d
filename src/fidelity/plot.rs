//! Plots of a scenario's comparison, each as SVG and PNG (plotters with the embedded
//! DejaVuSans, so no system font is needed): speed profiles per route, gap acceptance,
//! pedestrians, and outcomes with encounters.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::ScenarioReport;
use super::collect::{EpisodeData, PROFILE_BIN, PROFILE_MIN};
use super::compare::{MIN_N, Profile};
use crate::error::{Error, Result};

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
const MIRROR: RGBColor = RGBColor(31, 119, 180);
const SUMO: RGBColor = RGBColor(214, 39, 40);
const MIRROR_LIGHT: RGBColor = RGBColor(120, 180, 230);
const SUMO_LIGHT: RGBColor = RGBColor(245, 150, 60);

static FONT_ONCE: Once = Once::new();

pub(crate) fn register() {
    FONT_ONCE.call_once(|| {
        // The font is compiled in; a failure here would be a corrupt asset.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

pub(crate) fn perr(e: impl std::fmt::Display) -> Error {
    Error::Other(format!("plot: {e}"))
}

/// Draws with `$f(&root, args…)` into `$stem.svg` and `$stem.png`.
macro_rules! both {
    ($stem:expr, $size:expr, $f:ident $(, $arg:expr)*) => {{
        let svg = $stem.with_extension("svg");
        {
            let root = SVGBackend::new(&svg, $size).into_drawing_area();
            $f(&root $(, $arg)*)?;
            root.present().map_err(perr)?;
        }
        let png = $stem.with_extension("png");
        {
            let root = BitMapBackend::new(&png, $size).into_drawing_area();
            $f(&root $(, $arg)*)?;
            root.present().map_err(perr)?;
        }
        vec![svg, png]
    }};
}
pub(crate) use both;

/// Writes every plot of one scenario into `dir`; returns the files.
pub fn scenario_plots(sc: &ScenarioReport, dir: &Path) -> Result<Vec<PathBuf>> {
    register();
    let stem = |name: &str| dir.join(format!("{}_{name}", sc.scenario));
    let mut files = Vec::new();
    let title = format!("scenario {}", sc.scenario);
    let routes = profile_routes(&sc.mirror.profiles, &sc.sumo.profiles).len();
    files.extend(both!(
        stem("speed_profiles"),
        if routes <= 2 {
            (1000, 420)
        } else {
            (1000, 760)
        },
        draw_profiles,
        &title,
        &sc.mirror.profiles,
        &sc.sumo.profiles
    ));
    files.extend(both!(
        stem("gaps"),
        (1000, 760),
        draw_gaps,
        &title,
        &sc.mirror.episodes,
        &sc.sumo.episodes
    ));
    let has_peds = |e: &[EpisodeData]| e.iter().any(|x| !x.pedestrians.is_empty());
    if has_peds(&sc.mirror.episodes) || has_peds(&sc.sumo.episodes) {
        files.extend(both!(
            stem("pedestrians"),
            (1200, 420),
            draw_pedestrians,
            &title,
            &sc.mirror.episodes,
            &sc.sumo.episodes
        ));
    }
    files.extend(both!(
        stem("outcomes"),
        (1000, 420),
        draw_outcomes,
        &title,
        sc
    ));
    Ok(files)
}

fn split_title<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>> {
    root.fill(&WHITE).map_err(perr)?;
    let (top, rest) = root.split_vertically(34);
    top.titled(title, ("sans-serif", 22)).map_err(perr)?;
    Ok(rest)
}

/// The routes with a speed profile in either world, sorted.
fn profile_routes<'a>(mirror: &'a [Profile], sumo: &'a [Profile]) -> Vec<&'a str> {
    let mut routes: Vec<&str> = mirror
        .iter()
        .chain(sumo)
        .map(|p| p.route.as_str())
        .collect();
    routes.sort();
    routes.dedup();
    routes
}

fn draw_profiles<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    mirror: &[Profile],
    sumo: &[Profile],
) -> Result<()> {
    let area = split_title(
        root,
        &format!("{title}: car speed vs front bumper past the stop line (mean over cars)"),
    )?;
    let routes = profile_routes(mirror, sumo);
    let panels = area.split_evenly(if routes.len() <= 2 {
        (1, routes.len().max(1))
    } else {
        (2, 2)
    });
    for (panel, route) in panels.iter().zip(&routes) {
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("route {route}"), ("sans-serif", 17))
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(44)
            .build_cartesian_2d(PROFILE_MIN..40.0, 0.0..11.0)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("front − stop line (m)")
            .y_desc("speed (m/s)")
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(perr)?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (0.0, 11.0)],
                BLACK.mix(0.4).stroke_width(1),
            ))
            .map_err(perr)?;
        let series = [
            (mirror, "free", MIRROR, "mirror free"),
            (sumo, "free", SUMO, "SUMO free"),
            (mirror, "following", MIRROR_LIGHT, "mirror following"),
            (sumo, "following", SUMO_LIGHT, "SUMO following"),
        ];
        for (profiles, regime, color, label) in series {
            let Some(p) = profiles
                .iter()
                .find(|p| p.route == *route && p.regime == regime)
            else {
                continue;
            };
            let pts: Vec<(f64, f64)> = p
                .bins
                .iter()
                .enumerate()
                .filter(|(_, b)| b.n >= MIN_N)
                .map(|(i, b)| (PROFILE_MIN + (i as f64 + 0.5) * PROFILE_BIN, b.mean))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let cars = p.bins.iter().map(|b| b.n).max().unwrap_or(0);
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(perr)?
                .label(format!("{label} (≤{cars} cars/bin)"))
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 2, color.filled())))
                .map_err(perr)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(perr)?;
    }
    Ok(())
}

/// Shares of `xs` in `bins` equal bins over [lo, hi] (values outside go to the end bins).
fn shares(xs: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<f64> {
    let mut h = vec![0.0; bins];
    for &x in xs {
        let b = (((x - lo) / (hi - lo)) * bins as f64).floor();
        h[b.clamp(0.0, (bins - 1) as f64) as usize] += 1.0;
    }
    let n = xs.len().max(1) as f64;
    h.iter().map(|c| c / n).collect()
}

#[allow(clippy::too_many_arguments)]
fn hist_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    xdesc: &str,
    a: &[f64],
    b: &[f64],
    lo: f64,
    hi: f64,
    bins: usize,
) -> Result<()> {
    let (ha, hb) = (shares(a, lo, hi, bins), shares(b, lo, hi, bins));
    let ymax = ha.iter().chain(&hb).fold(0.05f64, |m, &x| m.max(x)) * 1.15;
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(34)
        .y_label_area_size(48)
        .build_cartesian_2d(lo..hi, 0.0..ymax)
        .map_err(perr)?;
    chart
        .configure_mesh()
        .x_desc(xdesc)
        .y_desc("share")
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(perr)?;
    let w = (hi - lo) / bins as f64;
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len().max(1) as f64;
    for (h, xs, color, label, off) in [(&ha, a, MIRROR, "mirror", 0.0), (&hb, b, SUMO, "SUMO", 0.5)]
    {
        let rects = h
            .iter()
            .enumerate()
            .filter(|(_, y)| **y > 0.0)
            .map(|(i, &y)| {
                let x0 = lo + (i as f64 + off) * w;
                Rectangle::new([(x0, 0.0), (x0 + 0.5 * w, y)], color.mix(0.75).filled())
            });
        chart
            .draw_series(rects)
            .map_err(perr)?
            .label(if xs.is_empty() {
                format!("{label}: none")
            } else {
                format!("{label}: n {}, mean {:.2}", xs.len(), mean(xs))
            })
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(perr)?;
    Ok(())
}

fn draw_gaps<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    mirror: &[EpisodeData],
    sumo: &[EpisodeData],
) -> Result<()> {
    let area = split_title(
        root,
        &format!("{title}: time gap to the priority foe when entering / letting it pass"),
    )?;
    let panels = area.split_evenly((2, 2));
    let sel = |eps: &[EpisodeData], who: &str, acc: bool| -> Vec<f64> {
        eps.iter()
            .flat_map(|e| e.gaps.iter())
            .filter(|g| g.who == who && g.accepted == acc)
            .map(|g| g.gap)
            .collect()
    };
    let cells = [
        ("ego", true, "ego: accepted gaps (all foe routes)"),
        ("ego", false, "ego: rejected gaps (foe passed first)"),
        ("car", true, "yielding cars (ES): accepted gaps"),
        ("car", false, "yielding cars (ES): rejected gaps"),
    ];
    for (panel, (who, acc, t)) in panels.iter().zip(cells) {
        hist_panel(
            panel,
            t,
            "gap (s)",
            &sel(mirror, who, acc),
            &sel(sumo, who, acc),
            0.0,
            super::collect::GAP_CAP,
            20,
        )?;
    }
    Ok(())
}

fn draw_pedestrians<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    mirror: &[EpisodeData],
    sumo: &[EpisodeData],
) -> Result<()> {
    let area = split_title(root, &format!("{title}: pedestrians"))?;
    let panels = area.split_evenly((1, 3));
    let peds = |eps: &[EpisodeData],
                f: &dyn Fn(&super::collect::PedestrianRecord) -> Option<f64>| {
        eps.iter()
            .flat_map(|e| e.pedestrians.iter())
            .filter_map(f)
            .collect::<Vec<f64>>()
    };
    let speed = |p: &super::collect::PedestrianRecord| p.road_speed;
    let time = |p: &super::collect::PedestrianRecord| p.road_time_s;
    let wait = |p: &super::collect::PedestrianRecord| p.kerb_wait_s;
    hist_panel(
        &panels[0],
        "mean speed on the road part",
        "speed (m/s)",
        &peds(mirror, &speed),
        &peds(sumo, &speed),
        0.0,
        2.0,
        20,
    )?;
    hist_panel(
        &panels[1],
        "time on the road part (kerb to kerb)",
        "time (s)",
        &peds(mirror, &time),
        &peds(sumo, &time),
        0.0,
        20.0,
        20,
    )?;
    hist_panel(
        &panels[2],
        "standing time at the kerb",
        "wait (s)",
        &peds(mirror, &wait),
        &peds(sumo, &wait),
        0.0,
        20.0,
        20,
    )?;
    Ok(())
}

/// Grouped bars: per label, mirror (blue) and SUMO (red) values in [0, 1]; the labels are
/// written above their bars.
fn bars_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    items: &[(String, f64, f64)],
) -> Result<()> {
    let n = items.len().max(1);
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("{title} (blue mirror, red SUMO)"),
            ("sans-serif", 16),
        )
        .margin(8)
        .x_label_area_size(10)
        .y_label_area_size(44)
        .build_cartesian_2d(0.0..n as f64, 0.0..1.25)
        .map_err(perr)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .light_line_style(WHITE.mix(0.0))
        .y_desc("share")
        .draw()
        .map_err(perr)?;
    for (k, color) in [(0usize, MIRROR), (1, SUMO)] {
        let rects = items.iter().enumerate().filter_map(|(i, it)| {
            let y = if k == 0 { it.1 } else { it.2 };
            y.is_finite().then(|| {
                let x0 = i as f64 + 0.15 + 0.35 * k as f64;
                Rectangle::new([(x0, 0.0), (x0 + 0.35, y)], color.mix(0.8).filled())
            })
        });
        chart.draw_series(rects).map_err(perr)?;
    }
    let style = TextStyle::from(("sans-serif", 14).into_font()).pos(
        plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ),
    );
    chart
        .draw_series(items.iter().enumerate().map(|(i, it)| {
            let v = |x: f64| {
                if x.is_finite() {
                    format!("{x:.2}")
                } else {
                    "–".into()
                }
            };
            Text::new(
                format!("{}: {} / {}", it.0, v(it.1), v(it.2)),
                (i as f64 + 0.5, 1.16),
                style.clone(),
            )
        }))
        .map_err(perr)?;
    Ok(())
}

fn draw_outcomes<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    sc: &ScenarioReport,
) -> Result<()> {
    let area = split_title(
        root,
        &format!("{title}: episode outcomes and ego–car encounters"),
    )?;
    let panels = area.split_evenly((1, 2));
    let pick = |group: &str, f: &dyn Fn(&str) -> Option<String>| -> Vec<(String, f64, f64)> {
        sc.rows
            .iter()
            .filter(|r| r.group == group)
            .filter_map(|r| f(&r.metric).map(|l| (l, r.mirror.mean, r.sumo.mean)))
            .collect()
    };
    let outcomes = pick("outcome", &|m| m.strip_suffix(" rate").map(str::to_string));
    bars_panel(&panels[0], "outcome rates", &outcomes)?;
    let enc = pick("encounters", &|m| {
        m.strip_suffix(": car passes first")
            .map(|r| r.trim_start_matches("ego vs ").to_string())
    });
    bars_panel(&panels[1], "encounters the car passes first", &enc)?;
    Ok(())
}
