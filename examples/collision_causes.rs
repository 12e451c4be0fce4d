//! Why do the masked policies collide? Runs a scenario on the mirror (fixed holds, the given
//! updater, seed `SEED`, default 1) and classifies every collision: the partner (car route, or
//! pedestrian crossing and direction), where the ego's front was (relative to its stop line and
//! to the pedestrian registration threshold of the partner's crossing), what P_S said of the
//! action taken at the last decision and at the decision that left the stop line, whether the
//! partner was detected at the last decision, and whether the same episode seed collides with
//! perfect sensing. One line per collision, then summary tables.
//!
//! cargo run --release --example collision_causes [scenario] [policies] [updater] [episodes]
//! (SEED=N; SENSOR=perfect|no-misses|no-phantoms|no-position|no-speed; PED_BIRTH=p; VERBOSE=1 adds the partner's history, see `Collision::history`; HOLD=fixed|interruptible; SHIELD=budget|threshold; VERBOSE=1 prints each collision.)
//!
//! P_S here is the table over the updater's belief (`ps_belief`, QMDP presence), without the
//! policies' short recall of lost road users, so it can differ from the policy's own value when
//! a road user was just missed.

use std::collections::BTreeMap;
use std::sync::Arc;

use rayon::prelude::*;
use safeturn::belief::{Qmdp, UpdaterKind, UpdaterSpec};
use safeturn::checker::PsTable;
use safeturn::checker::shield::ShieldKind;
use safeturn::eval::{Controller, run_episode};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::recall::Recall;
use safeturn::policy::{HoldMode, PolicyContext, PolicyKind};
use safeturn::scenario::{Scenario, SensorSpec};
use safeturn::scene::{EntityId, Outcome, Scene};
use safeturn::sensor::Sensor;
use safeturn::world::{MirrorWorld, World};

mod common;

/// One simulation step as seen by the classifier.
struct Step {
    step: u32,
    s: f64,
    action: usize,
    /// P_S over the belief alone.
    #[allow(dead_code)]
    ps: [f64; 4],
    /// P_S of the true scene (decomposed, every road user, routes known).
    ps_truth: [f64; 4],
    observed: Vec<EntityId>,
    /// Real road users in the ego's line of sight.
    visible: Vec<EntityId>,
    /// P_S over the belief with the masked policies' recall, as the policy sees it.
    ps_policy: [f64; 4],
    tracked: Vec<EntityId>,
    present: Vec<EntityId>,
}

struct Collision {
    episode: u64,
    partner: String,
    partner_id: EntityId,
    /// Ego front past its stop line (m) at the collision.
    front: f64,
    position: String,
    ps_last: f64,
    ps_leave: Option<f64>,
    observed_last: bool,
    tracked_last: bool,
    /// The partner was in the scene at the decision that left the stop line.
    present_at_leave: Option<bool>,
    perfect: Outcome,
    /// The last decision whose action the belief's P_S scored ≥ λ: steps before the
    /// collision, P_S of that action on the true scene, whether the partner was present and
    /// detected then.
    confident: Option<(u32, f64, bool, bool, bool)>,
    /// The partner per step from its birth: o detected, x missed in sight, h occluded; a
    /// decision step is written as its P_S of the action taken (one digit: floor(10 P_S),
    /// `*` for ≥ λ), upper-case when the partner was detected.
    history: String,
    /// The cause, read at the last confident decision (see `cause_of`).
    cause: &'static str,
}

fn bucket(p: f64) -> &'static str {
    if p >= 0.999 {
        ">=0.999"
    } else if p >= 0.99 {
        "0.99-0.999"
    } else if p >= 0.9 {
        "0.9-0.99"
    } else {
        "<0.9"
    }
}

/// The road user the ego overlaps in the final scene, with its description.
fn partner(map: &Map, scene: &Scene) -> (EntityId, String, Option<usize>) {
    let ego = scene.ego_box(map);
    for c in &scene.cars {
        if ego.overlaps(&Scene::car_box(map, c)) {
            let r = c
                .route
                .map_or("?".to_string(), |(r, _)| map.routes[r].id.clone());
            return (c.id, format!("car {r}"), None);
        }
    }
    for p in &scene.pedestrians {
        if ego.overlaps(&Scene::pedestrian_box(map, p)) {
            return match p.on {
                Some(o) => {
                    // Which kerb it came from: the path start (d+1) or its end (d-1).
                    (
                        p.id,
                        format!(
                            "ped {} d{:+}",
                            map.crossings[o.crossing].id,
                            o.dir.signum() as i32
                        ),
                        Some(o.crossing),
                    )
                }
                None => (p.id, "ped off-crossing".into(), None),
            };
        }
    }
    (0, "?".into(), None)
}

fn main() -> safeturn::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: &'static str| args.get(i).map_or(d, |s| s.as_str()).to_string();
    let sc = Scenario::get(&arg(1, "e"))?;
    let kinds = PolicyKind::parse_list(&arg(2, "safe-rule-based,safe-rl"))?;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let spec = UpdaterSpec::load(
        UpdaterKind::parse(&arg(3, "previous"))?,
        &root.join("models/belief"),
    )?;
    let episodes: u64 = arg(4, "3000").parse().unwrap_or(3000);
    let seed: u64 = std::env::var("SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let verbose = std::env::var("VERBOSE").is_ok();
    // SENSOR=perfect runs the episodes themselves with perfect sensing.
    let mut sc = sc;
    // SENSOR=no-misses|no-position|no-speed|no-phantoms switches one error source off.
    match std::env::var("SENSOR").as_deref() {
        Ok("perfect") => sc.sensor = SensorSpec::PERFECT,
        Ok("no-misses") => sc.sensor.false_negative_rate = 0.0,
        Ok("no-phantoms") => sc.sensor.false_positive_rate = 0.0,
        Ok("no-position") => sc.sensor.pos_sigma = (0.0, 0.0),
        Ok("no-speed") => sc.sensor.vel_sigma = (0.0, 0.0),
        _ => {}
    }
    let params = Params::default();
    let map = Arc::new(Map::load_default()?);
    // PED_BIRTH=p: the table built with that pedestrian appearance probability per model step.
    let checker = common::checker_from_env()?;
    let table =
        Arc::new(PsTable::load_or_build(&root.join("cache"), &map, &params, &checker, true)?.0);
    let qmdp = Qmdp::Presence;
    let ctx = PolicyContext {
        table: Some(table.clone()),
        qmdp,
        shield: ShieldKind::parse(&std::env::var("SHIELD").unwrap_or_else(|_| "budget".into()))?,
        decision_steps: None,
        hold: HoldMode::parse(&std::env::var("HOLD").unwrap_or_else(|_| "fixed".into()))?,
        ..PolicyContext::default()
    }
    .with_models(&root.join("models"), &params, &PolicyKind::ALL)?;
    let period = table
        .meta
        .checker
        .steps_per_model_step(table.meta.params.dt);
    let is_decision = |step: u32| step >= period && step.is_multiple_of(period);
    let ego = map.ego();
    let stop_line = ego.stop_line_s;
    let half = map.vtypes.ego.length / 2.0;
    let start_s = stop_line - half;

    for kind in kinds {
        // One episode with the scenario's sensor, or with perfect sensing.
        let run =
            |ep: u64, sensor_spec: SensorSpec| -> safeturn::Result<(Outcome, Vec<Step>, Scene)> {
                let mut pol = kind.build(&ctx)?;
                let mut w = MirrorWorld::new(map.clone(), params, sc.clone());
                let mut sensor = Sensor::new(sensor_spec)?;
                let mut upd = spec.build(&sensor_spec)?;
                let s = safeturn::seed::episode_seed(seed, sc.name, ep);
                let mut log = Vec::new();
                let mut recall = Recall::new(period);
                let ctl = Controller {
                    sensor: &mut sensor,
                    updater: upd.as_mut(),
                    policy: pol.as_mut(),
                };
                let (outcome, _) = run_episode(&mut w, ctl, &params, s, |v| {
                    let b = v.belief;
                    recall.update(&map, &params, b);
                    let aug = recall.augment(&map, params.dt, b);
                    let ps_policy = table.ps_belief(&map, aug.as_ref().unwrap_or(b), qmdp);
                    log.push(Step {
                        ps_policy,
                        visible: v
                            .truth
                            .cars
                            .iter()
                            .filter(|c| safeturn::sensor::visible(&map, v.truth, c.pos))
                            .map(|c| c.id)
                            .chain(
                                v.truth
                                    .pedestrians
                                    .iter()
                                    .filter(|p| safeturn::sensor::visible(&map, v.truth, p.pos))
                                    .map(|p| p.id),
                            )
                            .collect(),
                        step: v.truth.step,
                        s: v.truth.ego.s,
                        action: v.action,
                        ps: table.ps_belief(&map, b, qmdp),
                        ps_truth: table.ps_scene(&map, v.truth),
                        observed: v.observation.ids().collect(),
                        tracked: b
                            .car_tracks()
                            .iter()
                            .map(|t| t.id)
                            .chain(b.pedestrian_tracks().iter().map(|t| t.id))
                            .collect(),
                        present: v
                            .truth
                            .cars
                            .iter()
                            .map(|c| c.id)
                            .chain(v.truth.pedestrians.iter().map(|p| p.id))
                            .collect(),
                    });
                })?;
                Ok((outcome, log, w.scene().clone()))
            };
        // The budget the shield let the policy spend (P_S as the policy saw it): the start
        // state's own risk 1 − L(s_0) plus the gaps L(s_t) − P_S(s_t, a_t) of the decisions.
        let spent = |log: &[Step]| -> f64 {
            let mut first = true;
            let mut total = 0.0;
            for st in log.iter().filter(|st| is_decision(st.step)) {
                let best = st.ps_policy.iter().copied().fold(0.0, f64::max);
                if first {
                    total += 1.0 - best;
                    first = false;
                }
                total += (best - st.ps_policy[st.action]).max(0.0);
            }
            total
        };
        let results: Vec<(Outcome, f64, Option<Collision>)> = (0..episodes)
            .into_par_iter()
            .map(
                |ep| -> safeturn::Result<(Outcome, f64, Option<Collision>)> {
                    let (outcome, log, fin) = run(ep, sc.sensor)?;
                    let spent = spent(&log);
                    if outcome != Outcome::Collision {
                        return Ok((outcome, spent, None));
                    }
                    let (pid, partner, crossing) = partner(&map, &fin);
                    let front = fin.ego.s + half - stop_line;
                    let position = if front <= 1e-6 {
                        "before line".to_string()
                    } else {
                        let on = ego.crossings.iter().find(|rc| {
                            fin.ego.s + half > rc.s - rc.half_extent
                                && fin.ego.s - half < rc.s + rc.half_extent
                        });
                        match on {
                            Some(rc) => {
                                let reg = fin.ego.s + half
                                    > rc.s - safeturn::behavior::PED_VEHICLE_GAP
                                    && fin.ego.s - half
                                        < rc.s + safeturn::behavior::PED_VEHICLE_GAP;
                                let mine = crossing == Some(rc.crossing);
                                format!(
                                    "on {} {}{}",
                                    map.crossings[rc.crossing].id,
                                    if reg { "registered" } else { "unregistered" },
                                    if mine || crossing.is_none() {
                                        ""
                                    } else {
                                        " (other)"
                                    }
                                )
                            }
                            None => "junction".to_string(),
                        }
                    };
                    // Decision steps: every `period` steps with fixed holds, from the end of
                    // the first model step (the masked policies' warm-up, `Recall::warm`).
                    let decisions: Vec<&Step> =
                        log.iter().filter(|st| is_decision(st.step)).collect();
                    let last = decisions.last().expect("one decision");
                    let leave_step = log
                        .iter()
                        .find(|st| st.s > start_s + 1e-6)
                        .map(|st| st.step);
                    let leave = leave_step
                        .and_then(|ls| decisions.iter().rev().find(|d| d.step < ls).copied());
                    let (perfect, _, _) = run(ep, SensorSpec::PERFECT)?;
                    let lambda = table.meta.checker.threshold;
                    let end = log.last().map_or(0, |st| st.step);
                    let confident = decisions
                        .iter()
                        .rev()
                        .find(|d| d.ps_policy[d.action] >= lambda)
                        .map(|d| {
                            (
                                end - d.step,
                                d.ps_truth[d.action],
                                d.present.contains(&pid),
                                d.observed.contains(&pid),
                                d.visible.contains(&pid),
                            )
                        });
                    let history: String = log
                        .iter()
                        .filter(|st| st.present.contains(&pid))
                        .map(|st| {
                            let seen = st.observed.contains(&pid);
                            if is_decision(st.step) {
                                let p = st.ps_policy[st.action];
                                if p >= lambda {
                                    if seen { '#' } else { '*' }
                                } else {
                                    let d = char::from(b'0' + (p * 10.0).floor().min(9.0) as u8);
                                    if seen { d } else { '_' }
                                }
                            } else if seen {
                                'o'
                            } else if st.visible.contains(&pid) {
                                'x'
                            } else {
                                'h'
                            }
                        })
                        .collect();
                    let cause = match decisions
                        .iter()
                        .rev()
                        .find(|d| d.ps_policy[d.action] >= lambda)
                    {
                        None => "no confident decision",
                        Some(d) if !d.present.contains(&pid) => {
                            "A born after the last confident decision (birth process)"
                        }
                        Some(d) if d.observed.contains(&pid) => {
                            if d.ps_truth[d.action] >= lambda {
                                "F detected, truth P_S >= lambda (model)"
                            } else {
                                "E detected, truth P_S < lambda (sensing noise)"
                            }
                        }
                        Some(d) if !d.visible.contains(&pid) => "D occluded",
                        Some(d) => {
                            let seen_before = log
                                .iter()
                                .any(|st| st.step < d.step && st.observed.contains(&pid));
                            if seen_before {
                                "C missed, seen before (recall)"
                            } else {
                                "B missed at its first steps (false negative)"
                            }
                        }
                    };
                    let c = Collision {
                        cause,
                        history,
                        episode: ep,
                        partner,
                        partner_id: pid,
                        front,
                        position,
                        ps_last: last.ps_policy[last.action],
                        ps_leave: leave.map(|d| d.ps_policy[d.action]),
                        observed_last: last.observed.contains(&pid),
                        tracked_last: last.tracked.contains(&pid),
                        present_at_leave: leave.map(|d| d.present.contains(&pid)),
                        perfect,
                        confident,
                    };
                    Ok((outcome, spent, Some(c)))
                },
            )
            .collect::<safeturn::Result<_>>()?;
        let n = results.len();
        let count = |o: Outcome| results.iter().filter(|r| r.0 == o).count();
        let colls: Vec<&Collision> = results.iter().filter_map(|r| r.2.as_ref()).collect();
        let mean_spent = results.iter().map(|r| r.1).sum::<f64>() / n.max(1) as f64;
        println!(
            "== {} on {} ({}), seed {seed}, {n} episodes: {} collisions ({:.2} %), {} timeouts ({:.2} %)",
            kind.name(),
            sc.name,
            spec.name(),
            colls.len(),
            100.0 * colls.len() as f64 / n as f64,
            count(Outcome::Timeout),
            100.0 * count(Outcome::Timeout) as f64 / n as f64
        );
        println!(
            "  risk the shield let it take (1 − L(s_0) + Σ gaps, the model's bound on failure): mean {:.3} %",
            100.0 * mean_spent
        );
        if verbose {
            for c in &colls {
                println!(
                    "  ep {:>5} {:<18} id {:>3} front {:+.2} {:<28} P_S last {:.3} leave {} obs {} trk {} present@leave {:?} perfect {:?} confident {:?} cause {}\n      {}",
                    c.episode,
                    c.partner,
                    c.partner_id,
                    c.front,
                    c.position,
                    c.ps_last,
                    c.ps_leave.map_or("-".into(), |p| format!("{p:.3}")),
                    c.observed_last,
                    c.tracked_last,
                    c.present_at_leave,
                    c.perfect,
                    c.confident,
                    c.cause,
                    c.history
                );
            }
        }
        let table_of = |title: &str, key: &dyn Fn(&Collision) -> String| {
            let mut m: BTreeMap<String, usize> = BTreeMap::new();
            for c in &colls {
                *m.entry(key(c)).or_default() += 1;
            }
            println!("  {title}:");
            for (k, v) in m {
                println!("    {v:>4}  {k}");
            }
        };
        table_of(
            "cause (at the last decision the policy's P_S scored >= lambda)",
            &|c| c.cause.to_string(),
        );
        table_of("cause × partner", &|c| {
            format!("{} | {}", &c.cause[..1], c.partner)
        });
        table_of("partner × ego position", &|c| {
            format!("{} | {}", c.partner, c.position)
        });
        table_of("P_S of the action at the last decision", &|c| {
            bucket(c.ps_last).to_string()
        });
        table_of("P_S of the action that left the stop line", &|c| {
            c.ps_leave
                .map_or("never left".into(), |p| bucket(p).to_string())
        });
        table_of("partner present when the ego left the line", &|c| {
            format!("{:?}", c.present_at_leave)
        });
        table_of("partner detected / tracked at the last decision", &|c| {
            format!("detected {} tracked {}", c.observed_last, c.tracked_last)
        });
        table_of("same seed with perfect sensing", &|c| {
            format!("{:?}", c.perfect)
        });
        table_of(
            "last decision the policy's P_S (belief + recall) scored >= lambda: partner there / detected, P_S of the truth",
            &|c| match c.confident {
                None => "none".into(),
                Some((_, pt, present, seen, vis)) => format!(
                    "partner {} | truth P_S {}",
                    match (present, seen, vis) {
                        (false, _, _) => "not yet born",
                        (true, true, _) => "detected",
                        (true, false, true) => "missed (false negative)",
                        (true, false, false) => "missed (occluded)",
                    },
                    if pt >= table.meta.checker.threshold {
                        ">= lambda (model)"
                    } else {
                        "< lambda (sensing)"
                    }
                ),
            },
        );
    }
    Ok(())
}
