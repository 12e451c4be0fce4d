//! `safeturn report` on the small committed fixtures (tests/fixtures/report/, selections of the
//! docs/*.json files): it builds; every figure its page and its markdown reference exists and
//! is non-empty; the numbers of its tables equal the JSON's; bad input is a clear error.

use std::path::{Path, PathBuf};
use std::process::Command;

use safeturn::bench::{DecisionReport, UpdaterReport};
use safeturn::checker::validate::{Sample, calibration};
use safeturn::eval::EvalRecord;
use safeturn::report::{self, Args, Inputs, paper};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/report")
        .join(name)
}

fn args(out: &Path) -> Args {
    Args {
        mirror: vec![fixture("mirror.json"), fixture("mirror-updaters.json")],
        sumo: vec![fixture("sumo.json")],
        bench_decision: Some(fixture("bench-decision.json")),
        bench_updater: Some(fixture("bench-updater.json")),
        calibration: Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/ps_calibration")),
        out: out.to_path_buf(),
        readme: None,
    }
}

fn records(path: &Path) -> Vec<EvalRecord> {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn build(a: &Args) -> report::Written {
    let inputs = Inputs::load(a).unwrap();
    report::write(&inputs, &a.out, &a.command_line()).unwrap()
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&amp;", "&")
}

/// The body rows of the page's table `id`, cell by cell.
fn html_rows(html: &str, id: &str) -> Vec<Vec<String>> {
    let start = html
        .find(&format!("<table class=\"data\" id=\"{id}\""))
        .unwrap_or_else(|| panic!("no table {id} in the page"));
    let end = start + html[start..].find("</table>").unwrap();
    html[start..end]
        .lines()
        .filter_map(|l| l.strip_prefix("<tr><td>"))
        .map(|l| {
            l.trim_end_matches("</td></tr>")
                .split("</td><td>")
                .map(unescape)
                .collect()
        })
        .collect()
}

/// The body rows of the markdown table after the line `heading`.
fn md_rows(md: &str, heading: &str) -> Vec<Vec<String>> {
    let mut lines = md.lines().skip_while(|l| *l != heading);
    assert!(lines.next().is_some(), "no heading {heading} in tables.md");
    lines
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(|l| {
            l.trim_matches('|')
                .split(" | ")
                .map(|c| c.trim().replace("\\|", "|"))
                .collect()
        })
        .collect()
}

/// `cell` is `value` at the cell's precision (half a unit of its last digit).
fn assert_close(cell: &str, value: f64, what: &str) {
    let x: f64 = cell
        .trim()
        .parse()
        .unwrap_or_else(|_| panic!("{what}: '{cell}' is not a number"));
    let decimals = cell.trim().split('.').nth(1).map_or(0, str::len) as i32;
    let tol = 0.5 * 10f64.powi(-decimals) + 1e-9;
    assert!(
        (x - value).abs() <= tol,
        "{what}: the table has {cell}, the JSON {value}"
    );
}

/// "v ± se" against (v, se).
fn assert_pm(cell: &str, v: f64, se: f64, what: &str) {
    let (a, b) = cell
        .split_once(" ± ")
        .unwrap_or_else(|| panic!("{what}: '{cell}' is not 'v ± se'"));
    assert_close(a, v, what);
    assert_close(b, se, &format!("{what} (se)"));
}

/// One row of `safeturn table` against its record.
fn check_eval_row(row: &[String], r: &EvalRecord, what: &str) {
    assert_eq!(row.len(), 12, "{what}: {row:?}");
    assert_eq!(
        [&row[0], &row[1], &row[2], &row[3]],
        [&r.scenario, &r.policy, &r.updater, &r.world],
        "{what}"
    );
    assert_eq!(row[4], r.episodes.to_string(), "{what}: episodes");
    assert_pm(&row[5], r.steps_mean, r.steps_se, &format!("{what}: steps"));
    assert_close(&row[6], 100.0 * r.goal_rate, &format!("{what}: goal %"));
    assert_pm(
        &row[7],
        100.0 * r.collision_rate,
        100.0 * r.collision_se,
        &format!("{what}: collision %"),
    );
    assert_close(
        &row[8],
        100.0 * r.collision_upper95,
        &format!("{what}: ub95"),
    );
    assert_close(&row[9], 100.0 * r.timeout_rate, &format!("{what}: timeout"));
    assert_close(&row[10], r.wall_s, &format!("{what}: wall"));
    assert_close(&row[11], r.steps_all_mean, &format!("{what}: steps (all)"));
}

#[test]
fn the_report_builds_and_every_figure_it_references_exists() {
    let dir = tempfile::tempdir().unwrap();
    let a = args(dir.path());
    let w = build(&a);
    let names: Vec<String> = w
        .figures
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for f in [
        "fig7.svg",
        "fig7.png",
        "fig6.svg",
        "fig6.png",
        "ps_calibration.svg",
        "ps_calibration.png",
    ] {
        assert!(names.iter().any(|n| n == f), "{f} not written: {names:?}");
    }
    let html = std::fs::read_to_string(&w.html).unwrap();
    let md = std::fs::read_to_string(&w.markdown).unwrap();
    let mut refs: Vec<String> = Vec::new();
    for attr in ["src=\"", "href=\""] {
        refs.extend(
            html.split(attr)
                .skip(1)
                .map(|s| unescape(&s[..s.find('"').unwrap()])),
        );
    }
    refs.extend(
        md.split("](")
            .skip(1)
            .map(|s| s[..s.find(')').unwrap()].to_string()),
    );
    let figures: Vec<&String> = refs
        .iter()
        .filter(|r| r.ends_with(".svg") || r.ends_with(".png"))
        .collect();
    assert!(
        figures.len() >= 6,
        "the page and the markdown reference the figures: {refs:?}"
    );
    for r in &refs {
        assert!(!r.contains("://"), "the report is self-contained: {r}");
        let p = dir.path().join(r);
        let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{r} is referenced: {e}"));
        assert!(!bytes.is_empty(), "{r} is empty");
        if r.ends_with(".png") {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{r} is a PNG");
        } else if r.ends_with(".svg") {
            let text = String::from_utf8_lossy(&bytes);
            assert!(text.contains("<svg") && text.contains("</svg>"), "{r}");
        }
    }
    assert!(!html.contains("<script"), "a static page, no script needed");
    // The same inputs give the same files (no time stamps).
    let again = tempfile::tempdir().unwrap();
    let w2 = build(&Args {
        out: again.path().to_path_buf(),
        ..a.clone()
    });
    for (f, g) in w.figures.iter().zip(&w2.figures) {
        assert_eq!(
            std::fs::read(f).unwrap(),
            std::fs::read(g).unwrap(),
            "{f:?}"
        );
    }
    let md2 = std::fs::read_to_string(&w2.markdown).unwrap();
    assert_eq!(
        md.replace(&dir.path().display().to_string(), "OUT"),
        md2.replace(&again.path().display().to_string(), "OUT")
    );
}

#[test]
fn the_numbers_in_the_tables_equal_the_json() {
    let dir = tempfile::tempdir().unwrap();
    let a = args(dir.path());
    let w = build(&a);
    let html = std::fs::read_to_string(&w.html).unwrap();
    let md = std::fs::read_to_string(&w.markdown).unwrap();
    let files: Vec<PathBuf> = a.mirror.iter().chain(&a.sumo).cloned().collect();
    let mut all = Vec::new();
    for (i, f) in files.iter().enumerate() {
        let recs = records(f);
        let from_html = html_rows(&html, &format!("eval-{i}"));
        let from_md = md_rows(&md, &format!("### `safeturn table {}`", f.display()));
        assert_eq!(from_html.len(), recs.len(), "{f:?}: one row per record");
        assert_eq!(from_html, from_md, "{f:?}: the page and the markdown agree");
        for (row, r) in from_html.iter().zip(&recs) {
            check_eval_row(row, r, &format!("{} {}", f.display(), r.scenario));
        }
        all.extend(recs);
    }

    // Fig. 7's numbers: one row per (scenario, policy, updater), every world and the paper.
    let fig7 = html_rows(&html, "fig7-data");
    assert_eq!(fig7, md_rows(&md, "## Fig. 7: steps and collisions"));
    let mut keys: Vec<(&str, &str, &str)> = all
        .iter()
        .map(|r| (r.scenario.as_str(), r.policy.as_str(), r.updater.as_str()))
        .collect();
    keys.sort();
    keys.dedup();
    assert_eq!(fig7.len(), keys.len());
    let mut paper_marks = 0;
    for row in &fig7 {
        assert_eq!(row.len(), 10, "{row:?}");
        for (k, world) in ["mirror", "sumo"].iter().enumerate() {
            let r = all.iter().find(|r| {
                r.world == *world
                    && r.scenario == row[0]
                    && r.policy == row[1]
                    && r.updater == row[2]
            });
            let (steps, coll) = (&row[3 + k], &row[6 + k]);
            match r {
                Some(r) => {
                    let what = format!("Fig. 7 {world} {row:?}");
                    assert_pm(steps, r.steps_all_mean, r.steps_all_se, &what);
                    assert_pm(
                        coll,
                        100.0 * r.collision_rate,
                        100.0 * r.collision_se,
                        &what,
                    );
                }
                None => assert_eq!((steps.as_str(), coll.as_str()), ("–", "–")),
            }
        }
        let (series, same) = paper::fig7_series(&row[1], &row[2]).expect("all four policies");
        let (steps, coll) = paper::fig7_value(series, &row[0]).expect("scenarios a–e");
        assert_pm(&row[5], steps.0, steps.1, "paper steps");
        assert_pm(&row[8], 100.0 * coll.0, 100.0 * coll.1, "paper collisions");
        assert!(row[9].starts_with(series.label), "{row:?}");
        assert_eq!(row[9].contains("differs"), !same, "{row:?}");
        paper_marks += usize::from(same);
    }
    assert!(
        paper_marks > 0,
        "some bars are the paper's own configuration"
    );
    // The paper's safe-RL steps as the brief quotes them.
    let safe_rl = paper::fig7_series("safe-rl", "ensemble").unwrap().0;
    let quoted = [124.9, 98.0, 122.4, 107.6, 172.8];
    for (s, q) in safe_rl.steps.iter().zip(quoted) {
        assert!((s.0 - q).abs() < 0.05, "{} vs {q}", s.0);
    }

    // The benchmarks, exactly.
    let dec = DecisionReport::load(&fixture("bench-decision.json")).unwrap();
    let rows = html_rows(&html, "bench-decision");
    assert_eq!(rows.len(), dec.rows.len());
    for (row, r) in rows.iter().zip(&dec.rows) {
        assert_eq!(row[0], r.policy);
        assert_eq!(row[1], r.n_cars.to_string());
        assert_eq!(row[2], r.n_pedestrians.to_string());
        assert_eq!(row[4].parse::<f64>().unwrap(), r.decision_us);
        assert_eq!(row[5].parse::<f64>().ok(), r.median_us);
        assert_eq!(row[6].parse::<f64>().ok(), r.p99_us);
    }
    let upd = UpdaterReport::load(&fixture("bench-updater.json")).unwrap();
    let rows = html_rows(&html, "bench-updater");
    assert_eq!(rows.len(), upd.rows.len());
    for (row, r) in rows.iter().zip(&upd.rows) {
        assert_eq!(row[0], r.updater);
        assert_eq!(row[1], r.n_cars.to_string());
        assert_eq!(row[3].parse::<f64>().unwrap(), r.update_us);
        assert_eq!(row[4].parse::<f64>().ok(), r.update_cpu_us);
        assert_eq!(row[5].parse::<f64>().ok(), r.tracks_per_step);
    }
}

#[test]
fn the_text_table_and_the_report_share_their_cells() {
    let recs = records(&fixture("mirror.json"));
    let text = safeturn::eval::format_table(&recs);
    for (line, r) in text.lines().skip(1).zip(&recs) {
        let c = safeturn::eval::table_cells(r);
        let tokens: Vec<&str> = line.split_whitespace().filter(|t| *t != "±").collect();
        assert_eq!(tokens, c.iter().map(String::as_str).collect::<Vec<_>>());
    }
}

#[test]
fn calibration_rows_are_redrawn() {
    // Rows as `safeturn check --validate` computes them, from made-up samples.
    let samples: Vec<Sample> = (0..40)
        .map(|i| Sample {
            state: i,
            predicted: 0.5 + 0.5 * (i as f64 / 40.0),
            successes: 80 + (i as u32 % 20),
            collisions: 3,
            episodes: 100,
        })
        .collect();
    let rows = calibration(&samples, &[0.0, 0.5, 0.9, 0.99, 0.999, 1.0], 0.0);
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("calibration.json");
    std::fs::write(&cal, serde_json::to_string(&rows).unwrap()).unwrap();
    let a = Args {
        calibration: Some(cal),
        ..args(&dir.path().join("out"))
    };
    let w = build(&a);
    for ext in ["svg", "png"] {
        let f = a.out.join(format!("ps_calibration.{ext}"));
        assert!(std::fs::metadata(&f).unwrap().len() > 0, "{f:?}");
    }
    let html = std::fs::read_to_string(&w.html).unwrap();
    let table = html_rows(&html, "calibration");
    assert_eq!(table.len(), rows.len());
    for (row, r) in table.iter().zip(&rows) {
        assert_eq!(row[1], r.states.to_string());
        assert_close(&row[2], r.predicted_mean, "mean P_S");
        assert_pm(&row[3], r.empirical, r.empirical_se, "success");
    }
}

fn load_err(a: &Args) -> String {
    match Inputs::load(a) {
        Ok(_) => panic!("accepted bad input"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_input_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let only_mirror = |f: PathBuf| Args {
        mirror: vec![f],
        out: out.clone(),
        ..Args::default()
    };
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let p = dir.path().join("missing.json");
    let e = load_err(&only_mirror(p.clone()));
    assert!(
        e.contains(&p.display().to_string()) && e.contains("cannot read"),
        "{e}"
    );
    let p = write("broken.json", "[{\"scenario\": ");
    let e = load_err(&only_mirror(p.clone()));
    assert!(
        e.contains(&p.display().to_string()) && e.contains("not an evaluation file"),
        "{e}"
    );
    let p = write("other.json", "{\"rows\": []}");
    let e = load_err(&only_mirror(p.clone()));
    assert!(e.contains("not an evaluation file"), "{e}");
    let p = write("empty.json", "[]\n");
    let e = load_err(&only_mirror(p.clone()));
    assert!(
        e.contains(&p.display().to_string()) && e.contains("no records"),
        "{e}"
    );
    let e = load_err(&Args {
        sumo: vec![fixture("mirror.json")],
        out: out.clone(),
        ..Args::default()
    });
    assert!(
        e.contains("given to --sumo") && e.contains("mirror.json"),
        "{e}"
    );
    let e = load_err(&Args {
        mirror: vec![fixture("mirror.json"), fixture("mirror.json")],
        out: out.clone(),
        ..Args::default()
    });
    assert!(e.contains("both have a record"), "{e}");
    let e = load_err(&Args {
        out: out.clone(),
        ..Args::default()
    });
    assert!(e.contains("--mirror or --sumo"), "{e}");
    // Bench files.
    let with_bench = |d: Option<PathBuf>, u: Option<PathBuf>| Args {
        bench_decision: d,
        bench_updater: u,
        ..only_mirror(fixture("mirror.json"))
    };
    let p = write("bench.json", "{\"bench\": \"decision\", \"rows\": []}");
    let e = load_err(&with_bench(Some(p.clone()), None));
    assert!(
        e.contains(&p.display().to_string()) && e.contains("no rows"),
        "{e}"
    );
    let e = load_err(&with_bench(Some(fixture("bench-updater.json")), None));
    assert!(e.contains("--bench-decision reads"), "{e}");
    let p = write(
        "bench2.json",
        "{\"bench\": \"updater\", \"rows\": [{\"n_cars\": 1}]}",
    );
    let e = load_err(&with_bench(None, Some(p.clone())));
    assert!(
        e.contains(&p.display().to_string()) && e.contains("not a `safeturn bench updater` file"),
        "{e}"
    );
    let p = write(
        "bench3.json",
        "{\"bench\": \"updater\", \"rows\": [{\"updater\": \"particle\", \"n_cars\": 2, \"n_pedestrians\": 1, \"update_us\": 1.0}, {\"updater\": \"particle\", \"n_cars\": 2, \"n_pedestrians\": 1, \"update_us\": 2.0}]}",
    );
    let e = load_err(&with_bench(None, Some(p.clone())));
    assert!(
        e.contains(&p.display().to_string()) && e.contains("repeats (particle, 2 cars)"),
        "{e}"
    );
    let p = dir.path().join("no-such-bench.json");
    let e = load_err(&with_bench(None, Some(p.clone())));
    assert!(e.contains(&p.display().to_string()), "{e}");
    // Calibration.
    let e = load_err(&Args {
        calibration: Some(dir.path().join("nothing")),
        ..only_mirror(fixture("mirror.json"))
    });
    assert!(
        e.contains("nothing.svg") && e.contains("--validate-plot"),
        "{e}"
    );
    let p = write("cal.json", "[1, 2]");
    let e = load_err(&Args {
        calibration: Some(p.clone()),
        ..only_mirror(fixture("mirror.json"))
    });
    assert!(e.contains("not a calibration file"), "{e}");
}

#[test]
fn the_command_line_reports_bad_input_without_panicking() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.json");
    let out = Command::new(env!("CARGO_BIN_EXE_safeturn"))
        .args(["report", "--mirror"])
        .arg(&missing)
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains(&missing.display().to_string()),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    // And on good input it writes the page.
    let ok = Command::new(env!("CARGO_BIN_EXE_safeturn"))
        .args(["report", "--mirror"])
        .arg(format!(
            "{},{}",
            fixture("mirror.json").display(),
            fixture("mirror-updaters.json").display()
        ))
        .arg("--sumo")
        .arg(fixture("sumo.json"))
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(dir.path().join("out/index.html").exists());
    assert!(dir.path().join("out/fig7.png").exists());
}

#[test]
fn the_benches_write_what_the_report_reads() {
    // One schema: `bench decision --json` and `bench updater --json` are read back by the
    // report as they are, and its bench tables carry their numbers.
    let dir = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_safeturn"))
            .args(args)
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    run(&[
        "bench",
        "decision",
        "--policy",
        "rule-based",
        "--cars",
        "1,3",
        "--calls",
        "20",
        "--json",
        "d.json",
        "--note",
        "test",
    ]);
    run(&[
        "bench",
        "updater",
        "--updater",
        "previous,particle",
        "--cars",
        "2,5",
        "--steps",
        "5",
        "--episodes",
        "1",
        "--json",
        "u.json",
    ]);
    let dec = DecisionReport::load(&dir.path().join("d.json")).unwrap();
    let upd = UpdaterReport::load(&dir.path().join("u.json")).unwrap();
    assert_eq!(dec.bench, "decision");
    assert_eq!(dec.note.as_deref(), Some("test"));
    let cars: Vec<u32> = dec.rows.iter().map(|r| r.n_cars).collect();
    assert_eq!(cars, [1, 3]);
    for r in &dec.rows {
        // The rule-based ego holds nothing: every call decides.
        assert_eq!(r.decisions, Some(20), "{r:?}");
        assert!(r.decision_us > 0.0 && r.call_us.is_some(), "{r:?}");
    }
    let keys: Vec<(&str, u32)> = upd
        .rows
        .iter()
        .map(|r| (r.updater.as_str(), r.n_cars))
        .collect();
    assert_eq!(
        keys,
        [
            ("previous", 2),
            ("previous", 5),
            ("particle", 2),
            ("particle", 5)
        ]
    );
    let a = Args {
        bench_decision: Some(dir.path().join("d.json")),
        bench_updater: Some(dir.path().join("u.json")),
        calibration: None,
        ..args(&dir.path().join("out"))
    };
    let w = build(&a);
    let html = std::fs::read_to_string(&w.html).unwrap();
    let rows = html_rows(&html, "bench-decision");
    assert_eq!(rows.len(), dec.rows.len());
    for (row, r) in rows.iter().zip(&dec.rows) {
        assert_eq!(row[4].parse::<f64>().unwrap(), r.decision_us);
        assert_eq!(row[7], r.decisions.unwrap().to_string());
    }
    let rows = html_rows(&html, "bench-updater");
    assert_eq!(rows.len(), upd.rows.len());
    for (row, r) in rows.iter().zip(&upd.rows) {
        assert_eq!(row[3].parse::<f64>().unwrap(), r.update_us);
    }
    assert!(html.contains("Bench decision: test."), "the note is quoted");
}

/// The command that wrote docs/report/ (docs/report.md).
fn committed_args() -> Args {
    let p = PathBuf::from;
    Args {
        mirror: vec![
            p("docs/eval-mirror.json"),
            p("docs/eval-particle.json"),
            p("docs/eval-ensemble.json"),
        ],
        sumo: vec![
            p("docs/eval-sumo-masked.json"),
            p("docs/eval-sumo-baselines.json"),
        ],
        bench_decision: Some(p("docs/bench-decision.json")),
        bench_updater: Some(p("docs/bench-updater.json")),
        calibration: Some(p("docs/ps_calibration.json")),
        out: p("docs/report"),
        readme: Some(p("README.md")),
    }
}

#[test]
fn the_committed_report_is_what_the_command_writes() {
    // Integration tests run in the package root, where the relative paths of the command are.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let a = committed_args();
    let dir = tempfile::tempdir().unwrap();
    let inputs = Inputs::load(&a).unwrap();
    let w = report::write(&inputs, dir.path(), &a.command_line()).unwrap();
    for f in std::iter::once(&w.html)
        .chain(std::iter::once(&w.markdown))
        .chain(&w.figures)
    {
        let name = f.file_name().unwrap();
        let committed = root.join("docs/report").join(name);
        let fresh = std::fs::read(f).unwrap();
        let old =
            std::fs::read(&committed).unwrap_or_else(|e| panic!("{}: {e}", committed.display()));
        assert!(
            fresh == old,
            "docs/report/{} is stale: run `{}`",
            name.to_string_lossy(),
            a.command_line()
        );
    }
    // The README's result tables are the command's regions, as committed.
    let readme = root.join("README.md");
    let text = std::fs::read_to_string(&readme).unwrap();
    let fresh = report::readme::rewrite(&text, Path::new("README.md")).unwrap();
    if fresh != text {
        let line = text
            .lines()
            .zip(fresh.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(0);
        panic!(
            "README.md's report regions are stale from line {}: run `{}`\n  committed: {:?}\n  fresh:     {:?}",
            line + 1,
            a.command_line(),
            text.lines().nth(line),
            fresh.lines().nth(line)
        );
    }
    assert!(
        text.matches("<!-- report:begin ").count() >= 6,
        "the README's result tables are generated regions"
    );
}

#[test]
fn readme_regions_are_rewritten_and_bad_markers_are_errors() {
    let mirror = fixture("mirror.json");
    let m = mirror.display();
    let text = format!(
        "# Title\n\nprose kept\n<!-- report:begin table {m} -->\n```\nold numbers\n```\n<!-- report:end -->\nmore prose\n<!-- report:begin compare-worlds {m} {} -->\n<!-- report:end -->\n",
        fixture("sumo.json").display()
    );
    let f = Path::new("R.md");
    let out = report::readme::rewrite(&text, f).unwrap();
    let recs = records(&mirror);
    assert!(out.starts_with("# Title\n\nprose kept\n<!-- report:begin table "));
    assert!(out.contains(&format!(
        "-->\n```\n{}```\n<!-- report:end -->\nmore prose\n",
        safeturn::eval::format_table(&recs)
    )));
    assert!(!out.contains("old numbers"));
    let mut both = recs.clone();
    both.extend(records(&fixture("sumo.json")));
    assert!(out.ends_with(&format!(
        "```\n{}```\n<!-- report:end -->\n",
        safeturn::eval::format_world_comparison(&both)
    )));
    // Rewriting again changes nothing.
    assert_eq!(report::readme::rewrite(&out, f).unwrap(), out);
    let err = |t: &str| match report::readme::rewrite(t, f) {
        Ok(_) => panic!("accepted {t:?}"),
        Err(e) => e.to_string(),
    };
    let e = err("no regions\n");
    assert!(
        e.contains("R.md") && e.contains("no `<!-- report:begin"),
        "{e}"
    );
    let e = err(&format!("<!-- report:begin table {m} -->\n"));
    assert!(e.contains("R.md:1") && e.contains("not closed"), "{e}");
    let e = err("x\n<!-- report:end -->\n");
    assert!(e.contains("R.md:2") && e.contains("without"), "{e}");
    let e = err("<!-- report:begin chart a.json -->\n<!-- report:end -->\n");
    assert!(e.contains("unknown kind `chart`"), "{e}");
    let e = err("<!-- report:begin table -->\n<!-- report:end -->\n");
    assert!(e.contains("names no file"), "{e}");
    let e = err("<!-- report:begin table /no/such.json -->\n<!-- report:end -->\n");
    assert!(e.contains("/no/such.json"), "{e}");
}

#[test]
fn calibration_counts_the_sampled_state_as_the_unit() {
    // 100 states of 20 episodes: 99 always succeed, one never does. Pooled as 2,000
    // independent episodes the rate 0.95 would have a binomial standard error of 0.0049; its
    // episodes share one start, so the state is the unit and the error is that of 1 in 100.
    let samples: Vec<Sample> = (0..100)
        .map(|i| Sample {
            state: i,
            predicted: 1.0,
            successes: if i == 0 { 0 } else { 20 },
            collisions: 0,
            episodes: 20,
        })
        .collect();
    let row = calibration(&samples, &[0.0, 1.0], 0.0)[0];
    assert!((row.empirical - 0.99).abs() < 1e-12);
    let pooled = (0.99f64 * 0.01 / 2000.0).sqrt();
    // sqrt(n/(n-1) * sum_i (successes_i - p * episodes_i)^2) / episodes: 0.0100.
    let by_state =
        (100.0f64 / 99.0 * ((20.0f64 * 0.99).powi(2) + 99.0 * 0.2f64.powi(2))).sqrt() / 2000.0;
    assert!(
        (row.empirical_se - by_state).abs() < 1e-12,
        "{} vs {by_state}",
        row.empirical_se
    );
    assert!(row.empirical_se > 4.0 * pooled);
    // Independent failures spread over the states: the binomial error stands.
    let spread: Vec<Sample> = (0..100)
        .map(|i| Sample {
            successes: if i < 20 { 19 } else { 20 },
            ..samples[i]
        })
        .collect();
    let row = calibration(&spread, &[0.0, 1.0], 0.0)[0];
    assert!((row.empirical_se - pooled).abs() < 1e-12);
}
