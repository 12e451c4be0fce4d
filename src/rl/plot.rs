//! The learning curve as CSV and as a hand-written SVG (no plotting or font dependency).

use std::fmt::Write as _;
use std::path::Path;

use super::dqn::CurvePoint;
use crate::error::{Error, Result};

pub fn write_csv(path: &Path, curve: &[CurvePoint]) -> Result<()> {
    let err = |e: csv::Error| Error::Other(format!("{}: {e}", path.display()));
    let mut w = csv::Writer::from_path(path).map_err(err)?;
    for p in curve {
        w.serialize(p).map_err(err)?;
    }
    w.flush().map_err(|e| Error::Write {
        path: path.into(),
        source: e,
    })
}

pub fn read_csv(path: &Path) -> Result<Vec<CurvePoint>> {
    let err = |e: csv::Error| Error::Other(format!("{}: {e}", path.display()));
    let mut r = csv::Reader::from_path(path).map_err(err)?;
    r.deserialize().map(|x| x.map_err(err)).collect()
}

struct Series<'a> {
    label: &'a str,
    color: &'a str,
    ys: Vec<f64>,
}

/// One panel: series against the training step, y from 0 to `ymax`.
#[allow(clippy::too_many_arguments)]
fn panel(
    out: &mut String,
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
    title: &str,
    xs: &[f64],
    ymax: f64,
    series: &[Series<'_>],
) {
    let xmax = xs.iter().cloned().fold(1.0, f64::max);
    let px = |x: f64| x0 + w * x / xmax;
    let py = |y: f64| y0 + h - h * (y / ymax).clamp(0.0, 1.0);
    let _ = writeln!(
        out,
        r##"<rect x="{x0}" y="{y0}" width="{w}" height="{h}" fill="none" stroke="#888"/>"##
    );
    let _ = writeln!(
        out,
        r#"<text x="{}" y="{}" font-size="13" font-family="sans-serif">{title}</text>"#,
        x0,
        y0 - 8.0
    );
    for k in 0..=4 {
        let y = ymax * k as f64 / 4.0;
        let _ = writeln!(
            out,
            r##"<line x1="{x0}" x2="{}" y1="{:.1}" y2="{:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" font-size="10" text-anchor="end" font-family="sans-serif">{}</text>"##,
            x0 + w,
            py(y),
            py(y),
            x0 - 4.0,
            py(y) + 3.0,
            fmt_num(y)
        );
    }
    for k in 0..=4 {
        let x = xmax * k as f64 / 4.0;
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{}" font-size="10" text-anchor="middle" font-family="sans-serif">{}</text>"#,
            px(x),
            y0 + h + 14.0,
            fmt_num(x)
        );
    }
    for (i, s) in series.iter().enumerate() {
        let pts: Vec<String> = xs
            .iter()
            .zip(&s.ys)
            .map(|(x, y)| format!("{:.1},{:.1}", px(*x), py(*y)))
            .collect();
        let _ = writeln!(
            out,
            r#"<polyline fill="none" stroke="{}" stroke-width="1.8" points="{}"/>"#,
            s.color,
            pts.join(" ")
        );
        let ly = y0 + 14.0 + 14.0 * i as f64;
        let _ = writeln!(
            out,
            r#"<line x1="{}" x2="{}" y1="{ly}" y2="{ly}" stroke="{}" stroke-width="2"/><text x="{}" y="{}" font-size="11" font-family="sans-serif">{}</text>"#,
            x0 + w - 170.0,
            x0 + w - 150.0,
            s.color,
            x0 + w - 145.0,
            ly + 4.0,
            s.label
        );
    }
}

fn fmt_num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x >= 1e6 {
        format!("{:.1}M", x / 1e6)
    } else if x >= 1e3 {
        format!("{:.0}k", x / 1e3)
    } else if x >= 10.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.2}")
    }
}

/// Two panels: evaluation goal, collision and timeout rates (and the training episodes' goal
/// rate); evaluation steps to the goal. x is the number of training decisions.
pub fn svg(curve: &[CurvePoint], title: &str) -> String {
    let xs: Vec<f64> = curve.iter().map(|p| p.step as f64).collect();
    let mut out = String::new();
    let (wd, ht) = (760.0, 560.0);
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{wd}" height="{ht}" viewBox="0 0 {wd} {ht}"><rect width="100%" height="100%" fill="white"/>"#
    );
    let _ = writeln!(
        out,
        r#"<text x="20" y="24" font-size="15" font-family="sans-serif">{title}</text>"#
    );
    let rates = [
        Series {
            label: "eval goal rate",
            color: "#1b7837",
            ys: curve.iter().map(|p| p.eval_goal).collect(),
        },
        Series {
            label: "eval collision rate",
            color: "#d73027",
            ys: curve.iter().map(|p| p.eval_collision).collect(),
        },
        Series {
            label: "eval timeout rate",
            color: "#4575b4",
            ys: curve.iter().map(|p| p.eval_timeout).collect(),
        },
        Series {
            label: "training-episode goal rate",
            color: "#999999",
            ys: curve.iter().map(|p| p.train_goal).collect(),
        },
    ];
    panel(
        &mut out,
        60.0,
        60.0,
        670.0,
        190.0,
        "rates (greedy evaluation on the canonical scenario; training episodes ε-greedy)",
        &xs,
        1.0,
        &rates,
    );
    let smax = curve
        .iter()
        .map(|p| p.eval_steps)
        .fold(10.0, f64::max)
        .ceil();
    let steps = [Series {
        label: "eval steps to goal (0.1 s)",
        color: "#762a83",
        ys: curve.iter().map(|p| p.eval_steps).collect(),
    }];
    panel(
        &mut out,
        60.0,
        320.0,
        670.0,
        190.0,
        "mean steps to the goal (episodes that reached it)",
        &xs,
        smax,
        &steps,
    );
    let _ = writeln!(
        out,
        r#"<text x="395" y="548" font-size="11" text-anchor="middle" font-family="sans-serif">training decisions</text></svg>"#
    );
    out
}
