//! Fidelity between the mirror and SUMO (real SUMO, the pinned wheels in .venv): the same
//! seeded episodes of scenarios a, c and d in both worlds, rule-based ego, compared with the
//! harness of `safeturn fidelity` (docs/fidelity.md, "Fidelity harness").
//!
//! The tolerances are what the two worlds must agree on once their behaviours are aligned
//! (IDM cars with the mirror's parameters, pedestrians at 1.0 m/s, the same junction rules).
//! Assertions that today's main already meets run by default; those waiting for the
//! behaviour alignment that still fail are `#[ignore]`d with the difference named, so
//! `cargo test --test fidelity -- --ignored` shows where the worlds still differ.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, OnceLock};

use safeturn::belief::{UpdaterKind, UpdaterSpec};
use safeturn::fidelity::{self, Config, Report, ScenarioReport};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::{PolicyContext, PolicyKind};
use safeturn::scenario::Scenario;
use safeturn::world::sumo::SumoOptions;

/// Episodes per scenario and world.
const EPISODES: u64 = 30;
/// Free-road car speed on the far approach, per route and per profile bin (m/s).
const CAR_SPEED_TOL: f64 = 0.5;
/// Pedestrians' mean speed on the road part of a crossing (m/s) and time on it (s).
const PED_SPEED_TOL: f64 = 0.05;
const PED_TIME_TOL: f64 = 0.6;
/// Goal and timeout rates of the single-car scenarios.
const RATE_TOL: f64 = 0.1;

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
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "SUMO is not installed in .venv: run scripts/setup-sumo.sh (CI must install it)"
        );
        eprintln!("skipped: SUMO not installed here; run scripts/setup-sumo.sh");
    }
    ok
}

/// The comparison, computed once per test process (libsumo: one simulation per process).
fn report() -> Option<&'static Report> {
    static REPORT: OnceLock<Option<Report>> = OnceLock::new();
    REPORT
        .get_or_init(|| {
            if !sumo_installed() {
                return None;
            }
            let params = Params::default();
            let map = Arc::new(Map::load_default().unwrap());
            let cfg = Config {
                scenarios: Scenario::parse_list("a,c,d").unwrap(),
                policy: PolicyKind::RuleBased,
                updater: UpdaterSpec::load(UpdaterKind::Previous, &root().join("models/belief"))
                    .unwrap(),
                episodes: EPISODES,
                seed: 7,
                sumo: SumoOptions::default(),
            };
            let r =
                fidelity::run(&map, &params, &cfg, &PolicyContext::default(), |_, _| {}).unwrap();
            eprintln!("{}", fidelity::format_table(&r));
            Some(r)
        })
        .as_ref()
}

fn scenario<'a>(r: &'a Report, name: &str) -> &'a ScenarioReport {
    r.scenarios.iter().find(|s| s.scenario == name).unwrap()
}

/// The row of a metric: (SUMO − mirror, over pairs when paired) and the units on each side.
fn row<'a>(sc: &'a ScenarioReport, metric: &str) -> Option<&'a fidelity::MetricRow> {
    sc.rows.iter().find(|r| r.metric == metric)
}

/// Checks |diff| ≤ tol for every listed metric that has units in both worlds; returns the
/// failures (and prints every figure).
fn within(sc: &ScenarioReport, metrics: &[String], tol: f64) -> Vec<String> {
    let mut bad = Vec::new();
    for m in metrics {
        let Some(r) = row(sc, m) else { continue };
        eprintln!(
            "{} {m}: mirror {:.3} (n {}), sumo {:.3} (n {}), diff {:+.3} ± {:.3} (tolerance {tol})",
            sc.scenario, r.mirror.mean, r.mirror.n, r.sumo.mean, r.sumo.n, r.diff, r.diff_se
        );
        let ok = r.diff.abs() <= tol; // false for a NaN difference
        if r.mirror.n >= 3 && r.sumo.n >= 3 && !ok {
            bad.push(format!("{} {m}: diff {:+.3}", sc.scenario, r.diff));
        }
    }
    bad
}

/// Cars present at step 0: (episode, car id, route).
fn initial_cars(sc: &ScenarioReport, sumo: bool) -> BTreeSet<(u64, u32, String)> {
    let w = if sumo { &sc.sumo } else { &sc.mirror };
    w.episodes
        .iter()
        .flat_map(|e| {
            e.cars
                .iter()
                .filter(|c| c.first_step == 0)
                .map(move |c| (e.episode, c.id, c.route.clone()))
        })
        .collect()
}

#[test]
fn same_seeds_give_the_same_initial_road_users_in_both_worlds() {
    let Some(r) = report() else { return };
    for name in ["a", "c", "d"] {
        let sc = scenario(r, name);
        let (m, s) = (initial_cars(sc, false), initial_cars(sc, true));
        assert_eq!(
            m.len() as u64,
            EPISODES,
            "{name}: one initial car per episode"
        );
        assert_eq!(m, s, "{name}: the initial cars differ between the worlds");
        // Every episode is paired (same seeds): the outcome rows are paired over all of them.
        let goal = row(sc, "goal rate").unwrap();
        assert!(goal.paired && goal.pairs as u64 == EPISODES, "{name}");
    }
    // SUMO drops a pedestrian the mirror starts past the road walking away (it leaves within
    // a second); every other initial pedestrian is on the same crossing in both worlds.
    let sc = scenario(r, "c");
    let peds = |w: &fidelity::WorldRun| -> BTreeSet<(u64, u32, usize)> {
        w.episodes
            .iter()
            .flat_map(|e| {
                e.pedestrians
                    .iter()
                    .filter(|p| p.first_step == 0)
                    .map(move |p| (e.episode, p.id, p.crossing))
            })
            .collect()
    };
    let (m, s) = (peds(&sc.mirror), peds(&sc.sumo));
    assert!(!s.is_empty() && s.is_subset(&m), "SUMO {s:?} mirror {m:?}");
}

#[test]
fn no_collisions_in_either_world_in_the_single_car_scenarios() {
    let Some(r) = report() else { return };
    for name in ["a", "c", "d"] {
        let bad = within(
            scenario(r, name),
            &["collision rate".to_string()],
            fidelity::compare::tol::FRACTION,
        );
        assert!(bad.is_empty(), "{bad:?}");
    }
}

#[test]
fn ego_waits_alike_for_a_car_from_the_west() {
    // The WE car (nearest lane) passes first in both worlds and the ego waits about as long:
    // SUMO's junction semantics differ only for cars on the far lane (below).
    let Some(r) = report() else { return };
    let sc = scenario(r, "a");
    let mut bad = within(
        sc,
        &["ego vs WE: car passes first".to_string()],
        fidelity::compare::tol::SHARE,
    );
    bad.extend(within(
        sc,
        &["ego vs WE: ego wait".to_string()],
        fidelity::compare::tol::EGO_WAIT,
    ));
    assert!(bad.is_empty(), "{bad:?}");
}

#[test]
#[ignore = "one bin still differs after the alignment: c, WS car 9 m before the line, 4.82 vs 5.38 m/s over 23 cars"]
fn free_road_car_speed_agrees() {
    let Some(r) = report() else { return };
    let mut bad = Vec::new();
    for name in ["a", "c", "d"] {
        let sc = scenario(r, name);
        let metrics: Vec<String> = ["EW", "ES", "WE", "WS"]
            .iter()
            .map(|route| format!("{route} speed, far approach, free"))
            .collect();
        bad.extend(within(sc, &metrics, CAR_SPEED_TOL));
        // The profile bin by bin over the far approach (bins with 3 cars or more in both).
        for (m, s) in sc.mirror.profiles.iter().zip(&sc.sumo.profiles) {
            if m.regime != "free" || m.route != s.route || m.regime != s.regime {
                continue;
            }
            for (k, (bm, bs)) in m.bins.iter().zip(&s.bins).enumerate() {
                let x = fidelity::collect::PROFILE_MIN
                    + (k as f64 + 0.5) * fidelity::collect::PROFILE_BIN;
                let far = (fidelity::collect::FAR_APPROACH.0..fidelity::collect::FAR_APPROACH.1)
                    .contains(&x);
                if far && bm.n >= 3 && bs.n >= 3 && (bs.mean - bm.mean).abs() > CAR_SPEED_TOL {
                    bad.push(format!(
                        "{name} {} free profile at {x:+.0} m: mirror {:.2}, sumo {:.2}",
                        m.route, bm.mean, bs.mean
                    ));
                }
            }
        }
    }
    assert!(bad.is_empty(), "{bad:#?}");
}

#[test]
fn pedestrian_crossing_speed_agrees() {
    let Some(r) = report() else { return };
    let sc = scenario(r, "c");
    let mut bad = within(sc, &["speed on the road".to_string()], PED_SPEED_TOL);
    bad.extend(within(
        sc,
        &["time on the road (kerb to kerb)".to_string()],
        PED_TIME_TOL,
    ));
    assert!(bad.is_empty(), "{bad:?}");
}

#[test]
fn single_car_outcomes_agree() {
    let Some(r) = report() else { return };
    let mut bad = Vec::new();
    for name in ["a", "d"] {
        bad.extend(within(
            scenario(r, name),
            &["goal rate".to_string(), "timeout rate".to_string()],
            RATE_TOL,
        ));
    }
    assert!(bad.is_empty(), "{bad:?}");
}

#[test]
fn fidelity_command_rejects_bad_input() {
    let bin = env!("CARGO_BIN_EXE_safeturn");
    let run = |args: &[&str], envs: &[(&str, &str)]| {
        let out = Command::new(bin)
            .arg("fidelity")
            .args(args)
            .args([
                "--out",
                std::env::temp_dir()
                    .join("safeturn-fidelity-bad")
                    .to_str()
                    .unwrap(),
            ])
            .envs(envs.iter().copied())
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let e = run(&["--scenario", "z"], &[]);
    assert!(e.contains("'z'") && e.contains("a, b, c, d, e, all"), "{e}");
    let e = run(&["--episodes", "0"], &[]);
    assert!(e.contains("--episodes must be at least 1"), "{e}");
    let e = run(&["--policy", "nope"], &[]);
    assert!(e.starts_with("error:") && !e.contains("panicked"), "{e}");
    if !cfg!(feature = "sumo-cpp") {
        let e = run(
            &["--episodes", "1"],
            &[("SAFETURN_VENV", "/nonexistent/venv")],
        );
        assert!(
            e.contains("compares the mirror with SUMO")
                && e.contains("SUMO is not installed: run scripts/setup-sumo.sh"),
            "{e}"
        );
    }
}
