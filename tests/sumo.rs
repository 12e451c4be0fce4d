//! The SUMO world with real SUMO (the pinned wheels in .venv, installed by scripts/setup-sumo.sh;
//! CI must have them). libsumo holds one simulation per process, so the in-process tests take
//! a lock; the batch tests run the binary.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::scenario::{InitialCars, InitialPedestrians, Scenario};
use safeturn::scene::Outcome;
use safeturn::world::sumo::{SumoOptions, SumoWorld};
use safeturn::world::{MirrorWorld, World};

static SUMO: Mutex<()> = Mutex::new(());

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Whether the pinned SUMO is installed; under CI it must be.
fn sumo_installed() -> bool {
    let ok = Command::new(root().join(".venv/bin/python"))
        .args(["-c", "import libsumo, sumo"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        return true;
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "SUMO is not installed in .venv: run scripts/setup-sumo.sh (CI must install it)"
    );
    eprintln!("skipped: SUMO not installed here; run scripts/setup-sumo.sh");
    false
}

fn lock() -> MutexGuard<'static, ()> {
    SUMO.lock().unwrap_or_else(|p| p.into_inner())
}

/// Scenario a without its car: nobody but the ego (and what a test adds).
fn empty() -> Scenario {
    Scenario {
        max_cars: 0,
        max_pedestrians: 0,
        initial_cars: InitialCars::None,
        initial_pedestrians: InitialPedestrians::None,
        ..Scenario::get("a").unwrap()
    }
}

fn world(sc: Scenario, opts: SumoOptions) -> SumoWorld {
    let map = Arc::new(Map::load_default().unwrap());
    SumoWorld::new(map, Params::default(), sc, opts).unwrap()
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_safeturn")
}

#[test]
#[cfg(not(feature = "sumo-cpp"))] // a C++ build finds SUMO through its rpath, not the venv
fn missing_sumo_names_the_install_command() {
    let out = Command::new(bin())
        .args(["run", "--world", "sumo", "--scenario", "a"])
        .env("SAFETURN_VENV", "/nonexistent/venv")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("SUMO is not installed: run scripts/setup-sumo.sh"),
        "{err}"
    );
}

#[test]
fn scripted_ego_into_a_pedestrian_on_the_crossing_is_a_collision() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let mut w = world(empty(), SumoOptions::default());
    w.reset(7).unwrap();
    let map = Map::load_default().unwrap();
    // The south crossing, walked from the east kerb to the west one: past the ego's front.
    let c1 = map.crossing_by_id("C_c1").unwrap();
    w.add_pedestrian(c1, -1.0).unwrap();
    let mut go = false;
    let mut sumo_reported = false;
    for _ in 0..200 {
        // Wait until the pedestrian is about to pass in front of the ego, then drive into it.
        go |= w
            .scene()
            .pedestrians
            .iter()
            .any(|p| p.pos.x < 3.5 && p.pos.y > -7.5);
        let o = w.step(if go { 2.0 } else { 0.0 }).unwrap();
        sumo_reported |= w.sumo_reported_collision();
        if o.is_terminal() {
            break;
        }
    }
    assert!(go, "the pedestrian never reached the crossing");
    assert_eq!(w.outcome(), Outcome::Collision);
    // Our box test may find the overlap a step or two before SUMO's own check: drive on.
    for _ in 0..5 {
        if sumo_reported {
            break;
        }
        w.advance(2.0).unwrap();
        sumo_reported |= w.sumo_reported_collision();
    }
    assert!(sumo_reported, "SUMO did not report the collision");
    assert!(w.stats().sumo_collisions >= 1);
}

/// Ego at +2 m/s² for `accel_steps`, then holding its speed.
fn scripted_goal(w: &mut dyn World, accel_steps: u32) -> (u32, Vec<f64>) {
    w.reset(3).unwrap();
    let mut s = vec![w.scene().ego.s];
    while !w.outcome().is_terminal() {
        let a = if w.scene().step < accel_steps {
            2.0
        } else {
            0.0
        };
        w.step(a).unwrap();
        s.push(w.scene().ego.s);
    }
    assert_eq!(w.outcome(), Outcome::Goal);
    (w.scene().step, s)
}

#[test]
fn empty_scenario_goal_in_the_same_steps_as_the_mirror() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let map = Arc::new(Map::load_default().unwrap());
    for accel_steps in [20, 35] {
        let mut sw = world(empty(), SumoOptions::default());
        let mut mw = MirrorWorld::new(map.clone(), Params::default(), empty());
        let (ns, ss) = scripted_goal(&mut sw, accel_steps);
        let (nm, sm) = scripted_goal(&mut mw, accel_steps);
        assert!(ns.abs_diff(nm) <= 1, "SUMO {ns} steps, mirror {nm}");
        for (k, (a, b)) in ss.iter().zip(&sm).enumerate() {
            assert!((a - b).abs() < 1e-6, "step {k}: SUMO s {a}, mirror s {b}");
        }
    }
}

fn trajectory(w: &mut SumoWorld, seed: u64) -> Vec<(u32, u32, [f64; 4])> {
    use safeturn::belief::UpdaterKind;
    use safeturn::eval::Controller;
    use safeturn::policy::{PolicyContext, PolicyKind};
    use safeturn::sensor::Sensor;
    let params = Params::default();
    let mut pol = PolicyKind::RuleBased
        .build(&PolicyContext::default())
        .unwrap();
    let mut sensor = Sensor::new(w.scenario().sensor).unwrap();
    let mut upd = safeturn::belief::UpdaterSpec::from(UpdaterKind::Previous)
        .build(&w.scenario().sensor)
        .unwrap();
    let ctl = Controller {
        sensor: &mut sensor,
        updater: upd.as_mut(),
        policy: pol.as_mut(),
    };
    let mut out = Vec::new();
    safeturn::eval::run_episode(w, ctl, &params, seed, |v| {
        let scene = v.truth;
        let e = &scene.ego;
        out.push((scene.step, 0, [e.pos.x, e.pos.y, e.speed, v.action as f64]));
        for c in &scene.cars {
            out.push((scene.step, c.id, [c.pos.x, c.pos.y, c.heading, c.speed]));
        }
        for p in &scene.pedestrians {
            out.push((scene.step, p.id, [p.pos.x, p.pos.y, p.heading, p.speed]));
        }
        // What the noisy sensor reported is part of the trajectory too.
        for c in &v.observation.scene.cars {
            out.push((
                scene.step,
                1000 + c.id,
                [c.pos.x, c.pos.y, c.heading, c.speed],
            ));
        }
    })
    .unwrap();
    out
}

#[test]
fn same_seed_gives_identical_trajectories() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let mut w = world(Scenario::get("e").unwrap(), SumoOptions::default());
    let a = trajectory(&mut w, 11);
    let other = trajectory(&mut w, 12);
    let b = trajectory(&mut w, 11);
    assert!(a.len() > 100, "too short to mean anything: {}", a.len());
    assert!(
        a.iter().any(|r| r.1 != 0),
        "scenario e put nobody beside the ego"
    );
    assert_eq!(a, b);
    assert_ne!(a, other);
}

#[test]
fn broken_sumocfg_is_a_clear_error() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("broken.sumocfg");
    std::fs::write(
        &cfg,
        "<configuration><input><net-file value=\"no_such.net.xml\"/></input></configuration>\n",
    )
    .unwrap();
    let mut w = world(
        empty(),
        SumoOptions {
            config: Some(cfg.clone()),
            ..SumoOptions::default()
        },
    );
    let e = w.reset(1).unwrap_err().to_string();
    assert!(e.contains("broken.sumocfg"), "{e}");
    assert!(e.contains("no_such.net.xml"), "{e}");
    // A missing file is named too.
    let mut w = world(
        empty(),
        SumoOptions {
            config: Some(dir.path().join("absent.sumocfg")),
            ..SumoOptions::default()
        },
    );
    let e = w.reset(1).unwrap_err().to_string();
    assert!(
        e.contains("absent.sumocfg") && e.contains("does not exist"),
        "{e}"
    );
    // A batch refuses to start on it, with the same message.
    let out = Command::new(bin())
        .args([
            "eval",
            "--world",
            "sumo",
            "--scenario",
            "a",
            "--episodes",
            "2",
        ])
        .arg("--sumocfg")
        .arg(&cfg)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("broken.sumocfg") && err.contains("no_such.net.xml"),
        "{err}"
    );
    // SUMO is usable again afterwards.
    let mut w = world(empty(), SumoOptions::default());
    w.reset(1).unwrap();
    w.step(2.0).unwrap();
}

fn episodes(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// (episode, outcome, steps) sorted by episode.
fn outcomes(path: &Path) -> Vec<(u64, String, u64)> {
    let mut v: Vec<_> = episodes(path)
        .iter()
        .map(|r| {
            (
                r["episode"].as_u64().unwrap(),
                r["outcome"].as_str().unwrap().to_string(),
                r["steps"].as_u64().unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

fn eval_cmd(out: &Path, workers: u32, n: u32) -> Command {
    let mut c = Command::new(bin());
    c.args(["eval", "--world", "sumo", "--scenario", "d", "--episodes"])
        .arg(n.to_string())
        .args(["--seed", "5", "--workers"])
        .arg(workers.to_string())
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    c
}

/// Child processes of `pid` (children of any of its threads).
fn children(pid: u32) -> Vec<u32> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return vec![];
    };
    tasks
        .flatten()
        .flat_map(|t| {
            std::fs::read_to_string(t.path().join("children"))
                .unwrap_or_default()
                .split_whitespace()
                .filter_map(|s| s.parse().ok())
                .collect::<Vec<u32>>()
        })
        .collect()
}

#[test]
fn killing_a_worker_mid_batch_loses_no_episode_and_workers_do_not_change_results() {
    if !sumo_installed() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let n = 24;
    let reference = dir.path().join("one.json");
    assert!(eval_cmd(&reference, 1, n).status().unwrap().success());
    let ref_eps = outcomes(&dir.path().join("one.episodes.jsonl"));
    assert_eq!(ref_eps.len(), n as usize);

    let out = dir.path().join("two.json");
    let jsonl = dir.path().join("two.episodes.jsonl");
    let mut parent = eval_cmd(&out, 2, n).spawn().unwrap();
    let start = Instant::now();
    let mut killed = None;
    while start.elapsed() < Duration::from_secs(60) {
        if episodes(&jsonl).len() >= 4
            && let Some(&w) = children(parent.id()).first()
        {
            let _ = Command::new("sh")
                .args(["-c", &format!("kill -9 {w}")])
                .status();
            killed = Some(w);
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = parent.wait().unwrap();
    assert!(status.success());
    assert!(killed.is_some(), "no worker was killed");
    let eps = outcomes(&jsonl);
    assert_eq!(eps, ref_eps, "results differ from the one-worker run");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(summary[0]["failed"], 0);
    assert_eq!(summary[0]["episodes"], n);
    assert_eq!(summary[0]["world"], "sumo");
    // The mirror's record fields, plus the failed episodes and the collision-check count.
    let mirror = dir.path().join("mirror.json");
    let st = Command::new(bin())
        .args([
            "eval",
            "--world",
            "mirror",
            "--scenario",
            "d",
            "--episodes",
            "3",
            "--out",
        ])
        .arg(&mirror)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&mirror).unwrap()).unwrap();
    let keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    let mut expected = keys(&m[0]);
    expected.extend(["collision_disagreements".to_string(), "failed".to_string()]);
    expected.sort();
    assert_eq!(keys(&summary[0]), expected);
}

#[test]
fn a_crashing_episode_is_retried_then_failed_and_a_batch_resumes() {
    if !sumo_installed() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("crash.json");
    let jsonl = dir.path().join("crash.episodes.jsonl");
    let status = eval_cmd(&out, 2, 6)
        .env("SAFETURN_SUMO_CRASH_EPISODES", "2")
        .status()
        .unwrap();
    assert!(status.success());
    let recs = episodes(&jsonl);
    assert_eq!(recs.len(), 6);
    let failed: Vec<_> = recs.iter().filter(|r| r["outcome"] == "failed").collect();
    assert_eq!(failed.len(), 1);
    assert_eq!(failed[0]["episode"], 2);
    assert_eq!(failed[0]["attempts"], 2);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(summary[0]["failed"], 1);

    // A hung worker is killed after the episode timeout and its episode retried, then failed.
    let hung = dir.path().join("hung.json");
    let status = eval_cmd(&hung, 2, 4)
        .env("SAFETURN_SUMO_HANG_EPISODES", "1")
        .env("SAFETURN_SUMO_EPISODE_TIMEOUT_S", "3")
        .status()
        .unwrap();
    assert!(status.success());
    let recs = episodes(&dir.path().join("hung.episodes.jsonl"));
    assert_eq!(recs.len(), 4);
    let failed: Vec<_> = recs.iter().filter(|r| r["outcome"] == "failed").collect();
    assert_eq!(failed.len(), 1);
    assert_eq!(failed[0]["episode"], 1);

    // A failed episode is run again by a resumed batch (here without the crash).
    assert!(eval_cmd(&out, 2, 6).status().unwrap().success());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(summary[0]["failed"], 0);
    assert_eq!(episodes(&jsonl).len(), 7);

    // Resume: keep three finished episodes and a line cut short, then run on to 8 episodes.
    let text = std::fs::read_to_string(&jsonl).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| !l.contains("\"failed\""))
        .take(3)
        .collect();
    std::fs::write(
        &jsonl,
        format!("{}\n{{\"scenario\":\"d\",\"pol", kept.join("\n")),
    )
    .unwrap();
    assert!(eval_cmd(&out, 2, 8).status().unwrap().success());
    let eps = outcomes(&jsonl);
    assert_eq!(
        eps.iter().map(|e| e.0).collect::<Vec<_>>(),
        (0..8).collect::<Vec<_>>()
    );
    let fresh = dir.path().join("fresh.json");
    assert!(eval_cmd(&fresh, 1, 8).status().unwrap().success());
    assert_eq!(eps, outcomes(&dir.path().join("fresh.episodes.jsonl")));
}

#[test]
fn a_single_run_writes_sumo_outputs() {
    if !sumo_installed() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (fcd, col, trace) = (
        dir.path().join("fcd.xml"),
        dir.path().join("collisions.xml"),
        dir.path().join("trace.csv"),
    );
    let out = Command::new(bin())
        .args(["run", "--world", "sumo", "--scenario", "e", "--seed", "1"])
        .arg("--fcd")
        .arg(&fcd)
        .arg("--collisions")
        .arg(&col)
        .arg("--trace")
        .arg(&trace)
        .env_remove("DISPLAY")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("scenario e policy rule-based") && text.contains("seed 1 episode 0:"),
        "{text}"
    );
    let fcd = std::fs::read_to_string(&fcd).unwrap();
    let mut steps: Vec<String> = std::fs::read_to_string(&trace)
        .unwrap()
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next().map(str::to_string))
        .collect();
    steps.dedup();
    let steps = steps.len();
    // One FCD time step per simulated step, the ego in them.
    assert!(fcd.matches("<timestep").count() >= steps, "{steps}");
    assert!(fcd.contains("id=\"ego\""));
    assert!(
        std::fs::read_to_string(&col)
            .unwrap()
            .contains("<collisions")
    );
    // Without a display the GUI is refused with a clear message.
    let out = Command::new(bin())
        .args(["run", "--world", "sumo", "--scenario", "a", "--gui"])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--gui needs a display"));
}

/// The rule-based ego's acceleration on the SUMO world's ground truth.
fn rule_based(w: &SumoWorld) -> f64 {
    use safeturn::behavior::{Agent, SceneIndex, driver_accel};
    let (map, p) = (w.map(), Params::default());
    let idx = SceneIndex::new(map, w.scene());
    driver_accel(map, &p, &p.ego, w.scene(), &idx, Agent::Ego)
}

#[test]
fn ego_stopped_before_the_line_lets_a_sumo_car_pass_then_goes() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let mut w = world(empty(), SumoOptions::default());
    w.reset(11).unwrap();
    let map = Map::load_default().unwrap();
    let we = map.route_by_id("WE").unwrap();
    let zone_end = map.routes[we]
        .foes
        .iter()
        .find(|c| c.foe == map.ego_route)
        .unwrap()
        .start;
    let s0 = w.scene().ego.s;
    // A WE car 13 m before its stop line at 6 m/s: about 2.4 s from the ego's conflict zone.
    assert!(w.add_car_on("WE", 30.0, 6.0).unwrap());
    w.step(0.0).unwrap(); // the car appears after a step
    let mut passed_at = None;
    let mut moved_at = None;
    while !w.outcome().is_terminal() {
        let k = w.scene().step;
        if passed_at.is_none()
            && w.scene()
                .cars
                .iter()
                .any(|c| c.route.is_some_and(|(_, s)| s > zone_end + 4.0))
        {
            passed_at = Some(k);
        }
        if moved_at.is_none() && w.scene().ego.s > s0 + 1e-6 {
            moved_at = Some(k);
        }
        w.step(rule_based(&w).clamp(-4.0, 2.0)).unwrap();
    }
    assert_eq!(w.outcome(), Outcome::Goal, "{:?}", w.collision_report());
    let (passed, moved) = (passed_at.unwrap(), moved_at.unwrap());
    assert!(
        moved > 5,
        "the ego waited at its line (moved at step {moved})"
    );
    assert!(
        passed <= moved + 5,
        "the car went first (passed at step {passed}, ego moved at {moved})"
    );
    assert_eq!(w.stats().sumo_collisions, 0);
}

#[test]
fn a_pedestrian_on_the_crossing_is_waited_for_and_nobody_is_hit() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let mut w = world(empty(), SumoOptions::default());
    w.reset(5).unwrap();
    let map = Map::load_default().unwrap();
    let c1 = map.crossing_by_id("C_c1").unwrap();
    // From the east kerb over the ego's lane first, then the other one.
    w.add_pedestrian(c1, -1.0).unwrap();
    w.step(0.0).unwrap(); // the pedestrian appears after a step
    let s0 = w.scene().ego.s;
    let (mut seen_on_road, mut crossed) = (false, false);
    while !w.outcome().is_terminal() {
        for p in &w.scene().pedestrians {
            let on_road = p.pos.x.abs() < 3.0;
            seen_on_road |= on_road;
            crossed |= p.pos.x < -3.0;
            if on_road {
                assert!(
                    w.scene().ego.s < s0 + 1e-6,
                    "the ego moved while the pedestrian was on the road (step {})",
                    w.scene().step
                );
            }
        }
        w.step(rule_based(&w).clamp(-4.0, 2.0)).unwrap();
    }
    assert!(seen_on_road && crossed, "the pedestrian crossed");
    assert_eq!(w.outcome(), Outcome::Goal, "{:?}", w.collision_report());
    assert_eq!(w.stats().sumo_collisions, 0);
}

#[test]
fn pedestrians_wait_at_the_kerb_for_an_ego_standing_on_the_crossing() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let map = Map::load_default().unwrap();
    let line = map.ego().stop_line_s;
    let c1 = map.crossing_by_id("C_c1").unwrap();
    // Ego front 2 and 3 m onto the south crossing (SUMO's pedestrians register it from about
    // 1.3 m; from the east they still walk into its front corner up to about 2.1 m), standing.
    // SUMO moves a held person a few centimetres past its kerb point; it stays held (SUMO e
    // seed 20261250, episode 483, front 2 m on).
    for (front, dir, n) in [(2.0, -1.0, 3), (3.0, -1.0, 1), (3.0, 1.0, 1)] {
        let mut w = world(empty(), SumoOptions::default());
        w.reset(6).unwrap();
        while w.scene().ego.s < line + front - 2.0 - 0.05 {
            let v = w.scene().ego.speed;
            w.step(if v < 1.0 { 2.0 } else { 0.0 }).unwrap();
        }
        while w.scene().ego.speed > 0.0 {
            w.step(-4.0).unwrap();
        }
        for _ in 0..n {
            w.add_pedestrian(c1, dir).unwrap();
            w.step(0.0).unwrap();
        }
        for _ in 0..300 {
            w.step(0.0).unwrap();
            for p in &w.scene().pedestrians {
                assert!(
                    p.pos.x.abs() >= 2.5,
                    "the pedestrian (dir {dir}, ego front {front} m on) walked onto the road: {:?}",
                    p.pos
                );
            }
        }
        assert_eq!(w.outcome(), Outcome::Running);
        assert_eq!(w.stats().sumo_collisions, 0);
        assert_eq!(
            w.scene().pedestrians.len(),
            n,
            "they wait (dir {dir}, front {front})"
        );
    }
}

#[test]
fn pedestrians_at_the_kerb_let_an_approaching_ego_pass_then_cross() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let map = Map::load_default().unwrap();
    let c1 = map.crossing_by_id("C_c1").unwrap();
    // The paper's crossing decision, imposed on SUMO's persons: a pedestrian who reaches the
    // south crossing's kerb while the ego drives over it (on it, or within 4.5 s) waits there
    // and crosses once the ego has left; nobody is hit, in both directions.
    for dir in [-1.0, 1.0] {
        let mut w = world(empty(), SumoOptions::default());
        w.reset(6).unwrap();
        w.add_pedestrian(c1, dir).unwrap();
        w.advance(0.0).unwrap();
        let mut waited = 0;
        let mut crossed = false;
        for _ in 0..250 {
            let (s, v) = (w.scene().ego.s, w.scene().ego.speed);
            // Over the crossing at 3 m/s, then stop well past the junction.
            let a = if s > 65.0 {
                if v > 0.0 { -4.0 } else { 0.0 }
            } else if v < 3.0 {
                2.0
            } else {
                0.0
            };
            w.advance(a).unwrap();
            let on_road = w.scene().pedestrians.iter().any(|p| p.pos.x.abs() < 2.5);
            let ego_over = ego_over_c1(&map, w.scene().ego.s);
            assert!(
                !(on_road && ego_over),
                "the pedestrian (dir {dir}) stepped onto the road in front of the ego"
            );
            if w.scene().pedestrians.iter().any(|p| p.speed < 0.05) && ego_over {
                waited += 1;
            }
            crossed |= on_road && !ego_over;
        }
        assert_eq!(w.stats().sumo_collisions, 0, "dir {dir}");
        assert!(waited > 0, "it waited at the kerb (dir {dir})");
        assert!(crossed, "and crossed after the ego (dir {dir})");
        assert!(w.stats().held_person_steps > 0);
    }
}

/// Whether the ego at arc length `s` covers the south crossing (front past its near edge, rear
/// not past its far edge).
fn ego_over_c1(map: &Map, s: f64) -> bool {
    let c1 = map.crossing_by_id("C_c1").unwrap();
    let rc = map
        .ego()
        .crossings
        .iter()
        .find(|rc| rc.crossing == c1)
        .unwrap();
    let half = map.vtypes.car.length / 2.0;
    s + half > rc.s - rc.half_extent && s - half < rc.s + rc.half_extent
}

#[test]
fn a_sumo_car_waits_for_the_ego_on_the_junction_and_spares_its_rear_corner() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let mut w = world(empty(), SumoOptions::default());
    w.reset(9).unwrap();
    let map = Map::load_default().unwrap();
    let line = map.ego().stop_line_s;
    let drive_to = |w: &mut SumoWorld, s: f64| {
        while w.scene().ego.s < s - 0.1 {
            let v = w.scene().ego.speed;
            w.advance(if v < 1.0 { 2.0 } else { 0.0 }).unwrap();
        }
        while w.scene().ego.speed > 0.0 {
            w.advance(-4.0).unwrap();
        }
    };
    // Ego front 0.5 m past its line: on the junction for SUMO.
    drive_to(&mut w, line - 2.0 + 0.5);
    assert!(w.add_car_on("WE", 25.0, 6.0).unwrap());
    for _ in 0..120 {
        w.advance(0.0).unwrap();
    }
    let car = w.scene().cars[0];
    let front = car.route.unwrap().1 + 2.0;
    // SUMO's IDM car waits with its front at :C_5_0 3.88 m (46.88 on its route); the mirror's
    // rule at 46.4.
    assert!(car.speed < 0.1, "the car waits: {car:?}");
    assert!(
        (46.0..47.2).contains(&front),
        "where SUMO's car waits: {front}"
    );
    // The ego moves on and stands with its front 12.0 m into :C_3_0, where SUMO alone would
    // let the car drive into its rear corner.
    drive_to(&mut w, line + 12.0 - 2.0);
    for _ in 0..100 {
        w.advance(0.0).unwrap();
    }
    eprintln!(
        "ego {:?} cars {:?} {:?}",
        w.scene().ego,
        w.scene().cars,
        w.outcome()
    );
    assert_eq!(w.stats().sumo_collisions, 0, "{:?}", w.collision_report());
    assert!(w.stats().held_car_steps > 0);
    // Then it leaves and the car follows on (past the episode's 400 steps: `advance`).
    let goal = map.ego().window_exit_s;
    while w.scene().ego.s < goal {
        let v = w.scene().ego.speed;
        w.advance(if v < 6.0 { 2.0 } else { 0.0 }).unwrap();
    }
    for _ in 0..60 {
        w.advance(-4.0).unwrap(); // the ego stops beyond the window
    }
    assert_eq!(w.stats().sumo_collisions, 0, "{:?}", w.collision_report());
    let gone = w.scene().cars.iter().all(|c| c.route.unwrap().1 > 50.0);
    assert!(gone, "the car drove on: {:?}", w.scene().cars);
}

#[test]
fn sumo_cars_carry_the_acceleration_noise() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    let mut w = world(empty(), SumoOptions::default());
    w.reset(4).unwrap();
    let p = Params::default();
    assert!(w.add_car_on("WE", 20.0, 4.0).unwrap());
    let mut v = vec![];
    for _ in 0..40 {
        w.step(-4.0).unwrap();
        if let Some(c) = w.scene().cars.first() {
            v.push(c.speed);
        }
    }
    assert_eq!(v[0], 4.0, "inserted at its drawn speed");
    // Residuals of the accelerations against IDM's free-road term: the N(0, 2²) noise.
    let r: Vec<f64> = v
        .windows(2)
        .map(|x| (x[1] - x[0]) / p.dt - safeturn::behavior::idm_free(&p.car, x[0], 6.0))
        .collect();
    let n = r.len() as f64;
    let mean = r.iter().sum::<f64>() / n;
    let sd = (r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!((1.3..2.8).contains(&sd), "noise s.d. {sd} over {n} steps");
}

#[test]
fn traced_sumo_collisions_stay_fixed() {
    if !sumo_installed() {
        return;
    }
    let _g = lock();
    // Every SUMO collision of a masked policy traced so far (docs/checker.md), replayed:
    // (scenario, policy, seed, episode).
    let traced = [
        ("e", "safe-rl", 20_261_225, 4563), // walker on a corner's walking area
        ("e", "safe-rl", 20_261_225, 4996), // walker stopped mid-road before a car
        ("e", "safe-rl", 20_261_240, 924),  // sideways walker turned round by cos 90°
        ("e", "safe-rl", 20_261_240, 8927), // the same
        ("e", "safe-rl", 20_261_250, 483),  // a held person moved past its kerb by SUMO
        ("a", "safe-rl", 20_261_250, 435),  // a car ahead on the exit lane, no longer read
        ("a", "safe-rl", 20_261_250, 4524), // the same
        ("e", "safe-rl", 20_261_272, 8482), // walkers stepping sideways matched to C_c0
    ];
    for (sc, policy, seed, episode) in traced {
        let out = Command::new(bin())
            .args([
                "run",
                "--world",
                "sumo",
                "--scenario",
                sc,
                "--policy",
                policy,
            ])
            .args([
                "--seed",
                &seed.to_string(),
                "--episode",
                &episode.to_string(),
            ])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{sc} {seed} {episode}: {text}");
        let line = text
            .lines()
            .find(|l| l.contains(&format!("episode {episode}:")))
            .unwrap_or_else(|| panic!("no outcome line: {text}"));
        assert!(
            !line.to_lowercase().contains("collision"),
            "{sc} {policy} seed {seed} episode {episode}: {line}"
        );
    }
}
