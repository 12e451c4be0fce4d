//! The page and the markdown fragment: the same tables, one set of cells.

use std::path::{Path, PathBuf};

use super::figures::{Grid, Series, world_title};
use super::paper;
use super::{Calibration, DecisionReport, Inputs, UpdaterReport};
use crate::eval::{self, EvalRecord, TABLE_HEADERS};

/// The figure files written, SVG then PNG each.
#[derive(Debug, Clone, Default)]
pub(super) struct Figures {
    pub fig7: Vec<PathBuf>,
    pub fig6: Vec<PathBuf>,
    pub calibration: Vec<PathBuf>,
}

impl Figures {
    pub fn all(&self) -> Vec<PathBuf> {
        [&self.fig7, &self.fig6, &self.calibration]
            .into_iter()
            .flatten()
            .cloned()
            .collect()
    }
}

/// A table: an id, where its numbers come from, headers and rows of cells.
struct Table {
    id: String,
    source: String,
    headers: Vec<String>,
    rows: Vec<Vec<String>>,
}

const DASH: &str = "–";

fn pm(v: &str, se: &str) -> String {
    format!("{v} ± {se}")
}

fn opt(x: Option<f64>) -> String {
    x.map_or(DASH.to_string(), |v| v.to_string())
}

/// `safeturn table FILE` of one evaluation file: the cells of [`eval::table_cells`], the "±"
/// pairs in one cell.
fn eval_table(id: String, path: &Path, records: &[EvalRecord]) -> Table {
    Table {
        id,
        source: path.display().to_string(),
        headers: TABLE_HEADERS.iter().map(|h| h.to_string()).collect(),
        rows: records
            .iter()
            .map(|r| {
                let c = eval::table_cells(r);
                let mut row: Vec<String> = c[..5].to_vec();
                row.push(pm(&c[5], &c[6]));
                row.push(c[7].clone());
                row.push(pm(&c[8], &c[9]));
                row.extend(c[10..].iter().cloned());
                row
            })
            .collect(),
    }
}

/// Fig. 7's numbers: per scenario and series, each world's steps over all episodes and
/// collision rate, and the paper's.
fn fig7_table(g: &Grid) -> Table {
    let mut headers: Vec<String> = ["scn", "policy", "updater"].map(String::from).to_vec();
    for w in &g.worlds {
        headers.push(format!("{} steps (all) ± se", world_title(w)));
    }
    headers.push("paper steps (all) ± se".into());
    for w in &g.worlds {
        headers.push(format!("{} collision % ± se", world_title(w)));
    }
    headers.push("paper collision % ± se".into());
    headers.push("paper series".into());
    let mut rows = Vec::new();
    for sc in &g.scenarios {
        for s in g.slots(sc) {
            let recs: Vec<Option<&EvalRecord>> = g.worlds.iter().map(|w| g.get(w, sc, s)).collect();
            let p = paper_cells(sc, s);
            let mut row = vec![sc.to_string(), s.0.to_string(), s.1.to_string()];
            for r in &recs {
                row.push(r.map_or(DASH.into(), |r| {
                    let c = eval::table_cells(r);
                    pm(&c[13], &format!("{:.1}", r.steps_all_se))
                }));
            }
            row.push(p.0);
            for r in &recs {
                row.push(r.map_or(DASH.into(), |r| {
                    let c = eval::table_cells(r);
                    pm(&c[8], &c[9])
                }));
            }
            row.push(p.1);
            row.push(p.2);
            rows.push(row);
        }
    }
    Table {
        id: "fig7-data".into(),
        source: "the evaluation files above; the paper's Fig. 7".into(),
        headers,
        rows,
    }
}

/// The paper's steps, collision % and series name for a bar, or dashes.
fn paper_cells(scenario: &str, s: Series) -> (String, String, String) {
    let Some((ps, same)) = paper::fig7_series(s.0, s.1) else {
        return (DASH.into(), DASH.into(), DASH.into());
    };
    let Some((steps, coll)) = paper::fig7_value(ps, scenario) else {
        return (DASH.into(), DASH.into(), DASH.into());
    };
    (
        pm(&format!("{:.1}", steps.0), &format!("{:.1}", steps.1)),
        pm(
            &format!("{:.3}", 100.0 * coll.0),
            &format!("{:.3}", 100.0 * coll.1),
        ),
        if same {
            ps.label.to_string()
        } else {
            format!("{} (our belief differs)", ps.label)
        },
    )
}

fn decision_table(path: &Path, b: &DecisionReport) -> Table {
    Table {
        id: "bench-decision".into(),
        source: path.display().to_string(),
        headers: [
            "policy",
            "cars",
            "pedestrians",
            "pairs",
            "µs per decision",
            "median µs",
            "p99 µs",
            "decisions",
            "µs per call (held included)",
        ]
        .map(String::from)
        .to_vec(),
        rows: b
            .rows
            .iter()
            .map(|r| {
                vec![
                    r.policy.clone(),
                    r.n_cars.to_string(),
                    r.n_pedestrians.to_string(),
                    r.pairs.map_or(DASH.into(), |p| p.to_string()),
                    r.decision_us.to_string(),
                    opt(r.median_us),
                    opt(r.p99_us),
                    r.decisions.map_or(DASH.into(), |d| d.to_string()),
                    opt(r.call_us),
                ]
            })
            .collect(),
    }
}

fn updater_table(path: &Path, b: &UpdaterReport) -> Table {
    Table {
        id: "bench-updater".into(),
        source: path.display().to_string(),
        headers: [
            "updater",
            "cars",
            "pedestrians",
            "µs per update (wall)",
            "µs per update (CPU)",
            "tracks per step",
        ]
        .map(String::from)
        .to_vec(),
        rows: b
            .rows
            .iter()
            .map(|r| {
                vec![
                    r.updater.clone(),
                    r.n_cars.to_string(),
                    r.n_pedestrians.to_string(),
                    r.update_us.to_string(),
                    opt(r.update_cpu_us),
                    opt(r.tracks_per_step),
                ]
            })
            .collect(),
    }
}

fn calibration_table(path: &Path, rows: &[crate::checker::validate::CalibrationRow]) -> Table {
    Table {
        id: "calibration".into(),
        source: path.display().to_string(),
        headers: [
            "predicted P_S",
            "states",
            "mean P_S",
            "success ± se",
            "collisions",
            "timeouts",
            "calibrated",
            "strict",
        ]
        .map(String::from)
        .to_vec(),
        rows: rows
            .iter()
            .map(|r| {
                vec![
                    format!("[{:.3}, {:.3}]", r.lo, r.hi),
                    r.states.to_string(),
                    format!("{:.4}", r.predicted_mean),
                    pm(
                        &format!("{:.4}", r.empirical),
                        &format!("{:.4}", r.empirical_se),
                    ),
                    format!("{:.4}", r.collision_rate),
                    format!("{:.4}", r.timeout_rate),
                    r.verdict().into(),
                    r.verdict_without_allowance().into(),
                ]
            })
            .collect(),
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn name(p: &Path) -> String {
    p.file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
}

fn html_table(t: &Table) -> String {
    let mut s = format!(
        "<table class=\"data\" id=\"{}\" data-source=\"{}\">\n<thead><tr>",
        esc(&t.id),
        esc(&t.source)
    );
    for h in &t.headers {
        s += &format!("<th>{}</th>", esc(h));
    }
    s += "</tr></thead>\n<tbody>\n";
    for r in &t.rows {
        s += "<tr>";
        for c in r {
            s += &format!("<td>{}</td>", esc(c));
        }
        s += "</tr>\n";
    }
    s + "</tbody>\n</table>\n"
}

fn md_table(t: &Table) -> String {
    let cell = |c: &str| c.replace('|', "\\|");
    let mut s = format!(
        "| {} |\n|{}\n",
        t.headers
            .iter()
            .map(|h| cell(h))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(t.headers.len())
    );
    for r in &t.rows {
        s += &format!(
            "| {} |\n",
            r.iter().map(|c| cell(c)).collect::<Vec<_>>().join(" | ")
        );
    }
    s
}

/// A figure: its SVG shown, its PNG linked (HTML); the PNG shown (markdown).
fn html_figure(files: &[PathBuf], alt: &str, caption: &str) -> String {
    let find = |ext: &str| {
        files
            .iter()
            .find(|f| f.extension().is_some_and(|e| e == ext))
            .map(|f| esc(&name(f)))
    };
    let (Some(svg), Some(png)) = (find("svg"), find("png")) else {
        return String::new();
    };
    format!(
        "<figure>\n<a href=\"{png}\"><img src=\"{svg}\" alt=\"{}\"></a>\n<figcaption>{caption} (<a href=\"{svg}\">SVG</a>, <a href=\"{png}\">PNG</a>)</figcaption>\n</figure>\n",
        esc(alt)
    )
}

fn md_figure(files: &[PathBuf], alt: &str) -> String {
    match files
        .iter()
        .find(|f| f.extension().is_some_and(|e| e == "png"))
    {
        Some(png) => format!("![{alt}]({})\n", name(png)),
        None => String::new(),
    }
}

const FIG7_NOTE: &str = "Steps count every episode, timeouts at 400 steps (<code>steps_all_mean</code> ± <code>steps_all_se</code>): the measure of the paper's Fig. 7 and of the original code (<code>n_steps</code> over all episodes). Collision rates ± their standard error. Diamonds: the paper's values (filled: the paper ran this policy on this belief, its \"updater\" being our <code>ensemble</code> and \"no updater\" our <code>previous</code>; hollow: the paper's value of the policy on its ensemble updater, drawn on our bar of another belief). The paper has no particle filter and no SUMO runs; it ran 10,000 episodes per bar.";

fn fig6_note(inputs: &Inputs) -> String {
    let mut s = String::from(
        "One thread. Left: the mean time of a policy call that decides, i.e. computes a new action (scene decomposition, P_S lookups, Q evaluations).",
    );
    if let Some((_, d)) = &inputs.decision {
        // Policies whose calls do not all decide: they hold a decision over several steps.
        let mut held: Vec<String> = Vec::new();
        for r in &d.rows {
            let (Some(n), Some(calls)) = (r.decisions, d.calls) else {
                continue;
            };
            let first = !held
                .iter()
                .any(|h| h.starts_with(&format!("{} ", r.policy)));
            if n < calls && first {
                held.push(format!("{} {n} of {calls} calls", r.policy));
            }
        }
        if !held.is_empty() {
            s += &format!(
                " The masked policies and RL hold each decision for several 0.1 s steps and return the held action in the calls between, at next to no cost; those calls are left out of the plotted time (decisions per configuration: {}; the table gives the mean over all calls too).",
                held.join(", ")
            );
        }
    }
    s += " Right: the mean wall time of one belief update (one 0.1 s step of observations).";
    if let Some((_, u)) = &inputs.updater {
        let mut cars: Vec<u32> = u.rows.iter().map(|r| r.n_cars).collect();
        cars.sort();
        cars.dedup();
        if cars.len() == 1 {
            s += &format!(
                " The belief-update benchmark measured {} cars only, so each updater is one point.",
                cars[0]
            );
        }
    }
    s += " The paper's curves (Julia, its machine) are in milliseconds; here all times are on one log scale.";
    for (what, note) in [
        (
            "decision",
            inputs.decision.as_ref().and_then(|d| d.1.note.as_deref()),
        ),
        (
            "updater",
            inputs.updater.as_ref().and_then(|u| u.1.note.as_deref()),
        ),
    ] {
        if let Some(n) = note {
            s += &format!(" Bench {what}: {}.", esc(n));
        }
    }
    s
}

const STYLE: &str = "body{font-family:DejaVu Sans,Verdana,sans-serif;max-width:1560px;margin:1.5em auto;padding:0 1em;color:#222}\
table.data{border-collapse:collapse;font-size:13px;margin:0.5em 0 1.5em}\
table.data th,table.data td{border:1px solid #ccc;padding:2px 7px;text-align:right;white-space:nowrap}\
table.data th{background:#f1f1f1}\
table.data td:nth-child(-n+3){text-align:left}\
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}\
figcaption{font-size:14px;color:#444;max-width:1200px}\
code,pre{font-size:13px}pre{background:#f7f7f7;padding:0.6em;overflow-x:auto}";

/// The page.
pub(super) fn html(inputs: &Inputs, figs: &Figures, command_line: &str) -> String {
    let records: Vec<&EvalRecord> = inputs.records().collect();
    let g = Grid::new(&records);
    let mut s = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>safeturn: evaluation report</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>safeturn: evaluation report</h1>\n<p>Written by <code>{}</code> from the files below; every number on this page is read from them.</p>\n<ul>\n",
        esc(command_line)
    );
    for f in &inputs.evals {
        s += &format!(
            "<li><code>{}</code>: {} records, {} ({} episodes in all)</li>\n",
            esc(&f.path.display().to_string()),
            f.records.len(),
            world_title(&f.world),
            f.records.iter().map(|r| r.episodes).sum::<u64>()
        );
    }
    for p in [
        inputs.decision.as_ref().map(|d| &d.0),
        inputs.updater.as_ref().map(|u| &u.0),
    ]
    .into_iter()
    .flatten()
    {
        s += &format!(
            "<li><code>{}</code>: benchmark</li>\n",
            esc(&p.display().to_string())
        );
    }
    match &inputs.calibration {
        Some(Calibration::Rows { path, .. }) => {
            s += &format!(
                "<li><code>{}</code>: P_S calibration rows</li>\n",
                esc(&path.display().to_string())
            );
        }
        Some(Calibration::Images { svg, png }) => {
            s += &format!(
                "<li><code>{}</code>, <code>{}</code>: P_S calibration plot (copied)</li>\n",
                esc(&svg.display().to_string()),
                esc(&png.display().to_string())
            );
        }
        None => {}
    }
    s += "</ul>\n<h2>Fig. 7: steps and collisions</h2>\n";
    s += &html_figure(&figs.fig7, "Fig. 7", FIG7_NOTE);
    s += "<h3>The numbers of Fig. 7</h3>\n";
    s += &html_table(&fig7_table(&g));
    if !figs.fig6.is_empty() {
        s += "<h2>Fig. 6: computation time</h2>\n";
        s += &html_figure(&figs.fig6, "Fig. 6", &fig6_note(inputs));
        if let Some((p, d)) = &inputs.decision {
            s += "<h3>Decision time</h3>\n";
            s += &html_table(&decision_table(p, d));
        }
        if let Some((p, u)) = &inputs.updater {
            s += "<h3>Belief-update time</h3>\n";
            s += &html_table(&updater_table(p, u));
        }
    }
    if !figs.calibration.is_empty() {
        s += "<h2>P_S calibration</h2>\n";
        s += &html_figure(
            &figs.calibration,
            "P_S calibration",
            "Observed success in the mirror of the validation's controller (the budget shield at P_S − δ taking the fastest action it allows) against the predicted P_S, per bin (safeturn check --validate N --validate-plot STEM)",
        );
        if let Some(Calibration::Rows { path, rows }) = &inputs.calibration {
            s += &html_table(&calibration_table(path, rows));
        }
    }
    s += "<h2>Evaluation tables</h2>\n<p>One table per file, as <code>safeturn table FILE</code> prints it. <code>steps to goal</code> is over the episodes that reached the goal; <code>steps (all)</code> over all of them.</p>\n";
    for (i, f) in inputs.evals.iter().enumerate() {
        s += &format!(
            "<h3><code>safeturn table {}</code></h3>\n",
            esc(&f.path.display().to_string())
        );
        s += &html_table(&eval_table(format!("eval-{i}"), &f.path, &f.records));
    }
    let owned: Vec<EvalRecord> = records.iter().map(|r| (*r).clone()).collect();
    if g.worlds.contains(&"mirror") && g.worlds.contains(&"sumo") {
        s += "<h2>Mirror against SUMO</h2>\n<p><code>safeturn table … --compare-worlds</code>: steps agree within 10 %, rates when their 95 % intervals overlap.</p>\n";
        s += &format!(
            "<pre>{}</pre>\n",
            esc(&eval::format_world_comparison(&owned))
        );
    }
    s + "</body>\n</html>\n"
}

/// The markdown fragment (`tables.md`): the figures as PNG and the same tables.
pub(super) fn markdown(inputs: &Inputs, figs: &Figures, command_line: &str) -> String {
    let records: Vec<&EvalRecord> = inputs.records().collect();
    let g = Grid::new(&records);
    let strip = |t: &str| t.replace("<code>", "`").replace("</code>", "`");
    let mut s = format!(
        "<!-- Written by `{command_line}`; do not edit, run it again. -->\n\n# Evaluation report\n\nWritten by `{command_line}` (the page: [index.html](index.html)).\n\n## Fig. 7: steps and collisions\n\n"
    );
    s += &md_figure(&figs.fig7, "Fig. 7");
    s += &format!("\n{}\n\n", strip(FIG7_NOTE));
    s += &md_table(&fig7_table(&g));
    if !figs.fig6.is_empty() {
        s += "\n## Fig. 6: computation time\n\n";
        s += &md_figure(&figs.fig6, "Fig. 6");
        s += &format!("\n{}\n\n", fig6_note(inputs));
        if let Some((p, d)) = &inputs.decision {
            s += &format!("### Decision time (`{}`)\n\n", p.display());
            s += &md_table(&decision_table(p, d));
        }
        if let Some((p, u)) = &inputs.updater {
            s += &format!("\n### Belief-update time (`{}`)\n\n", p.display());
            s += &md_table(&updater_table(p, u));
        }
    }
    if !figs.calibration.is_empty() {
        s += "\n## P_S calibration\n\n";
        s += &md_figure(&figs.calibration, "P_S calibration");
        if let Some(Calibration::Rows { path, rows }) = &inputs.calibration {
            s += "\n";
            s += &md_table(&calibration_table(path, rows));
        }
    }
    s += "\n## Evaluation tables\n";
    for (i, f) in inputs.evals.iter().enumerate() {
        s += &format!("\n### `safeturn table {}`\n\n", f.path.display());
        s += &md_table(&eval_table(format!("eval-{i}"), &f.path, &f.records));
    }
    if g.worlds.contains(&"mirror") && g.worlds.contains(&"sumo") {
        let owned: Vec<EvalRecord> = records.iter().map(|r| (*r).clone()).collect();
        s += "\n## Mirror against SUMO (`safeturn table … --compare-worlds`)\n\n```\n";
        s += &eval::format_world_comparison(&owned);
        s += "```\n";
    }
    s
}
