//! The command line's outputs against golden files recorded before `src/main.rs` was split
//! into `src/cli/` (issue 13): stdout, the files written and the error messages of the main
//! commands on small inputs, and the `--help` of every subcommand (the flags).
//!
//! Wall times, rates and other timing figures are masked (`#`), the temporary directory reads
//! `$TMP` and the repository `$ROOT`. To re-record after an intended change of an output, run
//! `SAFETURN_BLESS=1 cargo test --release --test cli_golden` and review the diff of
//! `tests/golden/`.

mod common;

use std::path::{Path, PathBuf};

use common::safeturn_in;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// One golden case: a temporary working directory and the golden files of `tests/golden/NAME/`.
struct Case {
    name: &'static str,
    dir: tempfile::TempDir,
}

impl Case {
    fn new(name: &'static str) -> Self {
        Self {
            name,
            dir: tempfile::tempdir().unwrap(),
        }
    }

    fn tmp(&self) -> &Path {
        self.dir.path()
    }

    /// Runs the binary in the case's directory; its stdout, after the command succeeded.
    fn ok(&self, args: &[&str]) -> String {
        let (code, stdout, stderr) = safeturn_in(Some(self.tmp()), args);
        assert_eq!(code, Some(0), "{args:?} failed: {stderr}");
        self.paths(&stdout)
    }

    /// Runs the binary, expecting it to fail: exit code and stderr.
    fn err(&self, args: &[&str]) -> String {
        let (code, _, stderr) = safeturn_in(Some(self.tmp()), args);
        assert_ne!(code, Some(0), "{args:?} must fail");
        format!("exit {code:?}\n{}", self.paths(&stderr))
    }

    /// A file the command wrote, relative to the case's directory.
    fn file(&self, rel: &str) -> String {
        let p = self.tmp().join(rel);
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        self.paths(&text)
    }

    fn paths(&self, text: &str) -> String {
        let tmp = self.tmp().display().to_string();
        text.replace(&tmp, "$TMP").replace(ROOT, "$ROOT")
    }

    /// Compares `actual` with `tests/golden/NAME/FILE` (or records it with SAFETURN_BLESS=1).
    fn check(&self, file: &str, actual: &str) {
        let path: PathBuf = [ROOT, "tests/golden", self.name, file].iter().collect();
        if std::env::var_os("SAFETURN_BLESS").is_some() {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, actual).unwrap();
            return;
        }
        let golden = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (record with SAFETURN_BLESS=1)", path.display()));
        if golden != actual {
            let line = golden
                .lines()
                .zip(actual.lines())
                .position(|(g, a)| g != a)
                .unwrap_or(golden.lines().count().min(actual.lines().count()));
            panic!(
                "{}: differs from the golden file at line {}:\n  golden: {:?}\n  actual: {:?}\n--- actual ---\n{actual}",
                path.display(),
                line + 1,
                golden.lines().nth(line),
                actual.lines().nth(line)
            );
        }
    }
}

/// Is `c` part of a number as the outputs print them (digits, point, exponent, sign)?
fn numeric(c: char) -> bool {
    c.is_ascii_digit() || matches!(c, '.' | 'e' | '-' | '+')
}

/// Masks the number right after each occurrence of each prefix.
fn mask_after(text: &str, prefixes: &[&str]) -> String {
    let mut out = text.to_string();
    for p in prefixes {
        let mut res = String::new();
        let mut rest = out.as_str();
        while let Some(i) = rest.find(p) {
            let (head, tail) = rest.split_at(i + p.len());
            res.push_str(head);
            let n = tail
                .char_indices()
                .find(|&(k, c)| !(numeric(c) || (k == 0 && c == ' ')))
                .map_or(tail.len(), |(k, _)| k);
            if tail[..n].chars().any(|c| c.is_ascii_digit()) {
                res.push('#');
                rest = &tail[n..];
            } else {
                rest = tail;
            }
        }
        res.push_str(rest);
        out = res;
    }
    out
}

/// Masks the values of JSON fields (`"field": value`, pretty or compact).
fn mask_json(text: &str, fields: &[&str]) -> String {
    let mut out = text.to_string();
    for f in fields {
        let key = format!("\"{f}\":");
        let mut res = String::new();
        let mut rest = out.as_str();
        while let Some(i) = rest.find(&key) {
            let (head, tail) = rest.split_at(i + key.len());
            res.push_str(head);
            let ws = tail.len() - tail.trim_start().len();
            res.push_str(&tail[..ws]);
            let v = &tail[ws..];
            let n = if let Some(s) = v.strip_prefix('"') {
                s.find('"').map_or(v.len(), |k| k + 2)
            } else {
                v.find([',', '}', '\n']).unwrap_or(v.len())
            };
            res.push('#');
            rest = &v[n..];
        }
        res.push_str(rest);
        out = res;
    }
    out
}

/// Masks the "wall s" column of the evaluation tables (second to last column).
fn mask_wall_column(text: &str) -> String {
    let mut in_table = false;
    let mut out = String::new();
    for line in text.lines() {
        if line.starts_with("scn ") && line.contains("wall s") {
            in_table = true;
        } else if in_table && line.split_whitespace().count() >= 10 {
            let mut spans: Vec<(usize, usize)> = Vec::new();
            let mut start = None;
            for (i, c) in line.char_indices().chain([(line.len(), ' ')]) {
                match (c == ' ', start) {
                    (false, None) => start = Some(i),
                    (true, Some(s)) => {
                        spans.push((s, i));
                        start = None;
                    }
                    _ => {}
                }
            }
            let (s, e) = spans[spans.len() - 2];
            let prev_end = spans[spans.len() - 3].1;
            out.push_str(&format!("{} #{}\n", &line[..prev_end], &line[e..]));
            let _ = s;
            continue;
        } else {
            in_table = false;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

/// Masks every number, its sign and the spaces before it (benchmarks: only the text of the lines is
/// stable, the numbers and so the widths of their columns are not).
fn mask_numbers(text: &str) -> String {
    let mut out = String::new();
    let mut in_num = false;
    for c in text.chars() {
        if c.is_ascii_digit() || (in_num && c == '.') {
            if !in_num {
                // A sign belongs to the number (an overhead measured below zero under load).
                if out.ends_with(" -") {
                    out.pop();
                }
                if out.ends_with(' ') {
                    out.truncate(out.trim_end_matches(' ').len());
                    out.push(' ');
                }
                out.push('#');
                in_num = true;
            }
        } else {
            in_num = false;
            out.push(c);
        }
    }
    out
}

/// Masks the cells of the column `header` in the Markdown tables of `text`.
fn mask_md_column(text: &str, header: &str) -> String {
    let mut col = None;
    let mut out = String::new();
    for line in text.lines() {
        let cells: Vec<&str> = line.split('|').collect();
        if let Some(k) = cells.iter().position(|c| c.trim() == header) {
            col = Some(k);
        } else if let Some(k) = col.filter(|_| line.starts_with("| ")) {
            let mut cells: Vec<String> = cells.iter().map(|c| c.to_string()).collect();
            cells[k] = " # ".into();
            out.push_str(&cells.join("|"));
            out.push('\n');
            continue;
        } else if !line.starts_with('|') {
            col = None;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

#[test]
fn help_of_every_subcommand() {
    let c = Case::new("help");
    let commands: &[&[&str]] = &[
        &[],
        &["eval"],
        &["train"],
        &["plot"],
        &["check"],
        &["run"],
        &["render"],
        &["obstacles"],
        &["table"],
        &["map"],
        &["train-belief"],
        &["track-eval"],
        &["render-belief"],
        &["bench"],
        &["bench", "decision"],
        &["bench", "mirror"],
        &["bench", "sumo"],
        &["bench", "updater"],
        &["bench", "sensor"],
        &["fidelity"],
        &["sumo-worker"],
    ];
    for cmd in commands {
        let mut args = cmd.to_vec();
        args.push("--help");
        let name = if cmd.is_empty() {
            "safeturn".to_string()
        } else {
            cmd.join("-")
        };
        c.check(&format!("{name}.txt"), &c.ok(&args));
    }
    c.check("version.txt", &c.ok(&["--version"]));
}

#[test]
fn eval_mirror_and_sumo_and_table() {
    let c = Case::new("eval");
    let tiny = ["--resolution", "tiny", "--tables", "tables"];
    let mut args = vec![
        "eval",
        "--world",
        "mirror",
        "--scenario",
        "a,c",
        "--policy",
        "rule-based,safe-rule-based,rl",
        "--updater",
        "previous,particle",
        "--episodes",
        "12",
        "--seed",
        "3",
        "--out",
        "ev/eval.json",
    ];
    args.extend(tiny);
    c.check("mirror.stdout.txt", &mask_wall_column(&c.ok(&args)));
    c.check(
        "mirror.json",
        &mask_json(&c.file("ev/eval.json"), &["wall_s"]),
    );
    c.check("mirror.episodes.jsonl", &c.file("ev/eval.episodes.jsonl"));
    let stdout = c.ok(&[
        "eval",
        "--world",
        "sumo",
        "--scenario",
        "a,c",
        "--policy",
        "rule-based",
        "--episodes",
        "3",
        "--seed",
        "5",
        "--workers",
        "1",
        "--out",
        "su/eval.json",
    ]);
    c.check("sumo.stdout.txt", &mask_wall_column(&stdout));
    c.check(
        "sumo.json",
        &mask_json(&c.file("su/eval.json"), &["wall_s"]),
    );
    c.check("sumo.episodes.jsonl", &c.file("su/eval.episodes.jsonl"));
    let stdout = c.ok(&[
        "table",
        "ev/eval.json",
        "su/eval.json",
        "--compare-worlds",
        "--out",
        "merged.json",
    ]);
    c.check("table.stdout.txt", &mask_wall_column(&stdout));
    c.check(
        "merged.json",
        &mask_json(&c.file("merged.json"), &["wall_s"]),
    );
}

#[test]
fn run_with_traces() {
    let c = Case::new("run");
    let out = c.ok(&[
        "run",
        "--world",
        "mirror",
        "--scenario",
        "c",
        "--policy",
        "rule-based",
        "--seed",
        "2",
        "--trace",
        "t.csv",
    ]);
    c.check("mirror.stdout.txt", &out);
    c.check("mirror.trace.csv", &c.file("t.csv"));
    let out = c.ok(&[
        "run",
        "--scenario",
        "b",
        "--policy",
        "safe-rule-based",
        "--updater",
        "particle",
        "--episode",
        "3",
        "--resolution",
        "tiny",
        "--tables",
        "tables",
        "--trace",
        "t2.csv",
    ]);
    c.check("safe.stdout.txt", &out);
    c.check("safe.trace.csv", &c.file("t2.csv"));
    let out = c.ok(&[
        "run",
        "--world",
        "sumo",
        "--scenario",
        "a",
        "--seed",
        "4",
        "--trace",
        "ts.csv",
    ]);
    c.check("sumo.stdout.txt", &out);
    c.check("sumo.trace.csv", &c.file("ts.csv"));
}

#[test]
fn map_render_obstacles() {
    let c = Case::new("draw");
    c.check("map.txt", &c.ok(&["map"]));
    let out = c.ok(&[
        "render",
        "--scenario",
        "b",
        "--step",
        "20",
        "--out",
        "s.svg",
    ]);
    c.check("render.stdout.txt", &out);
    c.check("render.svg", &c.file("s.svg"));
    let out = c.ok(&[
        "render-belief",
        "--updater",
        "particle",
        "--frames",
        "0,10,20",
        "--out",
        "b.svg",
    ]);
    c.check("render-belief.stdout.txt", &out);
    c.check("render-belief.svg", &c.file("b.svg"));
    let out = c.ok(&["obstacles", "--side", "west", "--out", "w.add.xml"]);
    c.check("obstacles.stdout.txt", &out);
    c.check("obstacles.add.xml", &c.file("w.add.xml"));
}

#[test]
fn check_tiny() {
    let c = Case::new("check");
    let tiny = ["check", "--resolution", "tiny", "--tables", "tb"];
    let times = ["decisions ", "value iteration "];
    c.check("build.txt", &mask_after(&c.ok(&tiny), &times));
    c.check("cached.txt", &mask_after(&c.ok(&tiny), &times));
    let mut args = tiny.to_vec();
    args.extend(["--validate", "4", "--validate-episodes", "2"]);
    c.check(
        "validate.txt",
        &mask_after(&c.ok(&args), &["horizon 300 s ("]),
    );
    let mut args = tiny.to_vec();
    args.extend(["--export", "ex"]);
    let out = mask_after(&c.ok(&args), &["certified solve ", "certified solve: "]);
    c.check("export.txt", &out);
    let mut names: Vec<String> = std::fs::read_dir(c.tmp().join("ex"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let mut listing = String::new();
    for n in names {
        let text = c.file(&format!("ex/{n}"));
        // FNV-1a of the whole file: the export is too large for a golden file.
        let hash = text.bytes().fold(0xcbf29ce484222325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x100000001b3)
        });
        listing.push_str(&format!(
            "{n}: {} lines, {} bytes, FNV-1a {hash:016x}\n",
            text.lines().count(),
            text.len()
        ));
        let head: Vec<&str> = text.lines().take(5).collect();
        listing.push_str(&format!("{}\n", head.join("\n")));
    }
    c.check("export.files.txt", &listing);
}

#[test]
fn train_plot_and_belief() {
    let c = Case::new("train");
    let out = c.ok(&[
        "train",
        "--plain",
        "--steps",
        "400",
        "--evals",
        "1",
        "--eval-episodes",
        "4",
        "--threads",
        "1",
        "--out",
        "m/rl",
    ]);
    c.check(
        "train.stdout.txt",
        &mask_after(&out, &["decisions in ", " s ("]),
    );
    c.check("rl.json", &c.file("m/rl.json"));
    c.check("rl.last.json", &c.file("m/rl.last.json"));
    c.check(
        "rl.train.json",
        &mask_json(
            &c.file("m/rl.train.json"),
            &[
                "wall_s",
                "decisions_per_s",
                "threads",
                "eval_threads",
                "command",
            ],
        ),
    );
    let curve = c.file("m/rl.curve.csv");
    c.check("rl.curve.header.csv", curve.lines().next().unwrap());
    let out = c.ok(&["plot", "--curve", "m/rl.curve.csv", "--out", "p.svg"]);
    c.check("plot.stdout.txt", &out);
    let out = c.ok(&[
        "train-belief",
        "--members",
        "1",
        "--trajectories",
        "3",
        "--validation",
        "2",
        "--hidden",
        "4",
        "--dense",
        "4",
        "--epochs",
        "1",
        "--steps",
        "40",
        "--threads",
        "1",
        "--out",
        "belief",
    ]);
    c.check(
        "train-belief.stdout.txt",
        &mask_after(&out, &["reload bit-identical; "]),
    );
    c.check("loss_curve.csv", &c.file("belief/loss_curve.csv"));
    c.check(
        "settings.json",
        &mask_json(&c.file("belief/settings.json"), &["train_seconds"]),
    );
    let out = c.ok(&[
        "track-eval",
        "--updater",
        "previous,particle,ensemble",
        "--models",
        "belief",
        "--trajectories",
        "3",
        "--steps",
        "40",
        "--out",
        "track.json",
    ]);
    c.check("track-eval.stdout.txt", &mask_md_column(&out, "µs/step"));
    c.check(
        "track-eval.json",
        &mask_json(&c.file("track.json"), &["update_us"]),
    );
    let out = c.ok(&[
        "track-eval",
        "--nets",
        "belief",
        "--trajectories",
        "3",
        "--steps",
        "40",
        "--out",
        "nets.json",
    ]);
    c.check(
        "track-eval-nets.stdout.txt",
        &mask_md_column(&out, "train s"),
    );
    c.check(
        "track-eval-nets.json",
        &mask_json(&c.file("nets.json"), &["train_seconds"]),
    );
}

#[test]
fn bench_outputs_keep_their_layout() {
    let c = Case::new("bench");
    let tiny = ["--resolution", "tiny", "--tables", "tables"];
    let mut args = vec![
        "bench",
        "decision",
        "--calls",
        "10",
        "--policy",
        "safe-rule-based,rl",
    ];
    args.extend(tiny);
    c.check("decision.txt", &mask_numbers(&c.ok(&args)));
    let out = c.ok(&[
        "bench",
        "updater",
        "--updater",
        "previous,particle,ensemble",
        "--steps",
        "10",
        "--episodes",
        "1",
    ]);
    c.check("updater.txt", &mask_numbers(&out));
    // The reports as JSON (an addition of the split; the tables above are unchanged).
    let mut args = vec![
        "bench",
        "decision",
        "--calls",
        "10",
        "--policy",
        "safe-rule-based",
        "--json",
        "decision.json",
    ];
    args.extend(tiny);
    let out = c.ok(&args);
    assert!(out.ends_with("wrote decision.json\n"), "{out}");
    c.check("decision.json", &mask_numbers(&c.file("decision.json")));
    c.ok(&[
        "bench",
        "updater",
        "--updater",
        "previous",
        "--steps",
        "10",
        "--episodes",
        "1",
        "--json",
        "updater.json",
    ]);
    c.check("updater.json", &mask_numbers(&c.file("updater.json")));
    let out = c.ok(&["bench", "sensor", "--calls", "50"]);
    c.check("sensor.txt", &mask_numbers(&out));
    let (code, out, err) = common::run(
        Some(c.tmp()),
        &[("RAYON_NUM_THREADS", "2")],
        &["bench", "mirror", "--episodes", "8"],
    );
    assert_eq!(code, Some(0), "{err}");
    c.check("mirror.txt", &mask_numbers(&out));
    let out = c.ok(&["bench", "sumo", "--episodes", "1", "--scenario", "a"]);
    c.check("sumo.txt", &mask_numbers(&out));
}

#[test]
fn errors_keep_their_messages() {
    let c = Case::new("errors");
    let cases: &[&[&str]] = &[
        &["eval", "--scenario", "z"],
        &["eval", "--policy", "magic"],
        &["eval", "--world", "moon"],
        &["eval", "--episodes", "0"],
        &[
            "eval",
            "--world",
            "sumo",
            "--workers",
            "0",
            "--episodes",
            "1",
        ],
        &["eval", "--qmdp", "mean"],
        &["run", "--net", "/nonexistent/x.net.xml"],
        &["run", "--scenario", "q"],
        &["check", "--resolution", "huge"],
        &["check", "--car-birth", "2", "--resolution", "tiny"],
        &["train", "--steps", "10", "--out", "x"],
        &["table", "missing.json"],
        &["bench", "mirror", "--episodes", "0"],
        &["bench", "sensor", "--calls", "0"],
        &["render-belief", "--ego", "fly"],
        &["obstacles", "--side", "north", "--out", "o.xml"],
        &[
            "eval",
            "--sumo-api",
            "rust",
            "--world",
            "sumo",
            "--episodes",
            "1",
        ],
    ];
    let mut all = String::new();
    for args in cases {
        all.push_str(&format!("$ safeturn {}\n{}\n", args.join(" "), c.err(args)));
    }
    c.check("errors.txt", &all);
}
