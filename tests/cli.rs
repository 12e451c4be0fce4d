//! The command line on real files, and its errors on bad input.

mod common;

use common::safeturn;

#[test]
fn eval_writes_the_json_contract() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sub/eval.json");
    let (ok, stdout, stderr) = safeturn(&[
        "eval",
        "--world",
        "mirror",
        "--scenario",
        "a,e",
        "--policy",
        "rule-based",
        "--episodes",
        "50",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("steps to goal") && stdout.lines().count() >= 3,
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let recs = v.as_array().unwrap();
    assert_eq!(recs.len(), 2);
    assert_eq!(recs[0]["scenario"], "a");
    assert_eq!(recs[1]["scenario"], "e");
    assert_eq!(recs[0]["episodes"], 50);
    assert_eq!(recs[0]["seed"], 3);
    assert_eq!(recs[0]["world"], "mirror");
    assert_eq!(recs[0]["policy"], "rule-based");
    assert!(
        !out.with_extension("json.tmp").exists(),
        "no temporary file left behind"
    );
    // Every episode's outcome, in episode order per (scenario, policy, updater).
    let lines = std::fs::read_to_string(dir.path().join("sub/eval.episodes.jsonl")).unwrap();
    let eps: Vec<serde_json::Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(eps.len(), 100);
    for (rec, chunk) in recs.iter().zip(eps.chunks(50)) {
        let collisions = chunk.iter().filter(|e| e["outcome"] == "collision").count();
        let rate = rec["collision_rate"].as_f64().unwrap();
        assert!((collisions as f64 / 50.0 - rate).abs() < 1e-12);
        for (i, e) in chunk.iter().enumerate() {
            assert_eq!(e["scenario"], rec["scenario"]);
            assert_eq!(e["episode"], i as u64);
            assert_eq!(e["world"], "mirror");
            assert!(e["steps"].as_u64().unwrap() > 0);
        }
    }
}

#[test]
fn run_writes_a_trace_with_one_row_per_step_and_entity() {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("t.csv");
    let (ok, stdout, stderr) = safeturn(&[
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
        trace.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let text = std::fs::read_to_string(&trace).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "step,time_s,kind,id,x,y,heading,speed,route,s,ego_accel"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let steps: u32 = stdout
        .split("after ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let ego_rows = rows.iter().filter(|r| r[2] == "ego").count() as u32;
    assert_eq!(
        ego_rows,
        steps + 1,
        "one ego row per step plus the final state"
    );
    assert!(rows.iter().any(|r| r[2] == "car") && rows.iter().any(|r| r[2] == "pedestrian"));
}

#[test]
fn bad_input_gets_a_clear_error() {
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["eval", "--scenario", "z"],
            &["unknown scenario 'z'", "a, b, c, d, e, all"],
        ),
        (
            &["eval", "--policy", "magic"],
            &["unknown policy 'magic'", "rule-based"],
        ),
        (
            &["eval", "--world", "moon"],
            &["unknown world 'moon'", "mirror"],
        ),
        (
            &["eval", "--episodes", "0"],
            &["--episodes must be at least 1"],
        ),
        (
            &["eval", "--qmdp", "mean"],
            &["unknown QMDP weighting \"mean\"", "presence, threshold"],
        ),
        (
            &["run", "--net", "/nonexistent/x.net.xml"],
            &["cannot read /nonexistent/x.net.xml"],
        ),
    ];
    for (args, needles) in cases {
        let (ok, _, stderr) = safeturn(args);
        assert!(!ok, "{args:?} must fail");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        for n in *needles {
            assert!(stderr.contains(n), "{args:?}: expected '{n}' in: {stderr}");
        }
    }
}

#[test]
fn malformed_networks_name_the_file_and_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read_to_string(safeturn::map::Map::default_paths().0).unwrap();
    let cases = [
        (
            "truncated.net.xml",
            good[..good.len() / 2].to_string(),
            "XML",
        ),
        (
            "nojunction.net.xml",
            good.replace("intLanes=\":C_0_0", "intLanesX=\":C_0_0"),
            "no junction with internal lanes",
        ),
        (
            "badshape.net.xml",
            good.replacen("shape=\"7.00,1.50 -7.00,1.50\"", "shape=\"7.00;1.50\"", 1),
            "unreadable shape",
        ),
        ("empty.net.xml", "<net></net>".to_string(), "no <edge>"),
    ];
    for (name, text, needle) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let (ok, _, stderr) =
            safeturn(&["eval", "--episodes", "1", "--net", path.to_str().unwrap()]);
        assert!(!ok && !stderr.contains("panicked"), "{name}: {stderr}");
        assert!(
            stderr.contains(path.to_str().unwrap()) && stderr.contains(needle),
            "{name}: {stderr}"
        );
        assert!(
            stderr.contains("scripts/build-net.sh"),
            "says how to fix: {stderr}"
        );
    }
}

#[test]
fn map_command_describes_the_network() {
    let (ok, stdout, _) = safeturn(&["map"]);
    assert!(ok);
    assert!(
        stdout.contains("route ego") && stdout.contains("C_c1") && stdout.contains("yields to it"),
        "{stdout}"
    );
}

#[test]
fn train_writes_a_model_that_eval_loads() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rl");
    let (ok, stdout, stderr) = safeturn(&[
        "train",
        "--plain",
        "--steps",
        "400",
        "--evals",
        "1",
        "--eval-episodes",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("trained 400 decisions"), "{stdout}");
    for ext in ["json", "last.json", "curve.csv", "curve.svg", "train.json"] {
        assert!(dir.path().join(format!("rl.{ext}")).exists(), "rl.{ext}");
    }
    let (ok, stdout, stderr) = safeturn(&[
        "eval",
        "--policy",
        "rl",
        "--scenario",
        "d",
        "--episodes",
        "10",
        "--models",
        dir.path().to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains(" rl "), "{stdout}");
    // The mode is required, and exclusive.
    let (ok, _, stderr) = safeturn(&["train", "--steps", "10", "--out", out.to_str().unwrap()]);
    assert!(
        !ok && stderr.contains("--masked") && stderr.contains("--plain"),
        "{stderr}"
    );
    let (ok, _, _) = safeturn(&[
        "train",
        "--masked",
        "--plain",
        "--steps",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok);
    // A missing or corrupt model is a clear error, not a panic.
    std::fs::write(dir.path().join("rl.json"), b"{}").unwrap();
    let (ok, _, stderr) = safeturn(&[
        "eval",
        "--policy",
        "rl",
        "--scenario",
        "d",
        "--episodes",
        "2",
        "--models",
        dir.path().to_str().unwrap(),
    ]);
    assert!(
        !ok && stderr.contains("Q-network") && stderr.contains("malformed"),
        "{stderr}"
    );
}

#[test]
fn table_merges_evaluation_files() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
    for (scn, out) in [("a", &a), ("c", &b)] {
        let (ok, _, stderr) = safeturn(&[
            "eval",
            "--scenario",
            scn,
            "--episodes",
            "20",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(ok, "{stderr}");
    }
    let merged = dir.path().join("ab.json");
    let (ok, stdout, stderr) = safeturn(&[
        "table",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let rows: Vec<&str> = stdout
        .lines()
        .filter(|l| l.contains("rule-based"))
        .collect();
    assert_eq!(rows.len(), 2, "{stdout}");
    assert!(
        rows[0].starts_with('a') && rows[1].starts_with('c'),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&merged).unwrap()).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 2);
    let bad = dir.path().join("a.episodes.jsonl");
    let (ok, _, stderr) = safeturn(&["table", bad.to_str().unwrap()]);
    assert!(
        !ok && stderr.contains("is not an evaluation file"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"));
}

#[test]
fn shards_merge_into_the_whole_run_and_refuse_gaps() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let eval = |out: &str, shard: Option<&str>| {
        let mut args = vec![
            "eval",
            "--scenario",
            "a,c",
            "--policy",
            "rule-based",
            "--episodes",
            "25",
            "--seed",
            "3",
            "--out",
            out,
        ];
        if let Some(s) = shard {
            args.extend(["--shard", s]);
        }
        let (ok, _, stderr) = safeturn(&args);
        assert!(ok, "{stderr}");
    };
    eval(&p("whole.json"), None);
    for k in 1..=3 {
        eval(&p(&format!("s{k}.json")), Some(&format!("{k}/3")));
    }
    let (ok, _, stderr) = safeturn(&[
        "table",
        &p("s1.json"),
        &p("s2.json"),
        &p("s3.json"),
        "--out",
        &p("m.json"),
    ]);
    assert!(ok, "{stderr}");
    let strip = |f: &str| -> Vec<serde_json::Value> {
        let mut v: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        for r in &mut v {
            r.as_object_mut().unwrap().remove("wall_s");
        }
        v
    };
    assert_eq!(strip(&p("m.json")), strip(&p("whole.json")));
    assert_eq!(
        std::fs::read_to_string(p("m.episodes.jsonl")).unwrap(),
        std::fs::read_to_string(p("whole.episodes.jsonl")).unwrap()
    );
    // A shard's record says which block it is.
    let s2 = strip(&p("s2.json"));
    assert_eq!(s2[0]["shard"]["shards"], serde_json::json!([2]));
    assert_eq!(s2[0]["episodes"], 8);
    // A missing shard, a duplicated one and a truncated episodes file are errors.
    let (ok, _, stderr) = safeturn(&["table", &p("s1.json"), &p("s3.json")]);
    assert!(
        !ok && stderr.contains("shards 2 of 3 are missing"),
        "{stderr}"
    );
    let (ok, _, stderr) = safeturn(&[
        "table",
        &p("s1.json"),
        &p("s1.json"),
        &p("s2.json"),
        &p("s3.json"),
    ]);
    assert!(!ok && stderr.contains("shard 1/3 is in both"), "{stderr}");
    let (ok, stdout, stderr) = safeturn(&[
        "table",
        &p("s1.json"),
        &p("s3.json"),
        "--partial",
        "--out",
        &p("part.json"),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("wrote"), "{stdout}");
    assert_eq!(
        strip(&p("part.json"))[0]["shard"]["shards"],
        serde_json::json!([1, 3])
    );
    let ep = p("s3.episodes.jsonl");
    let text = std::fs::read_to_string(&ep).unwrap();
    let short: Vec<&str> = text.lines().skip(1).collect();
    std::fs::write(&ep, short.join("\n") + "\n").unwrap();
    let (ok, _, stderr) = safeturn(&["table", &p("s1.json"), &p("s2.json"), &p("s3.json")]);
    assert!(!ok && stderr.contains("rerun that shard"), "{stderr}");
    let (ok, _, stderr) = safeturn(&["eval", "--episodes", "2", "--shard", "1/3"]);
    assert!(
        !ok && stderr.contains("cannot be split into 3 shards"),
        "{stderr}"
    );
}
