//! Where does a policy collide? Runs a scenario on the mirror and prints the last decisions
//! before each collision: the ego, the rule-based action, the chosen action, P_S over the
//! belief and A_safe, the true road users and the belief's tracks.
//!
//! cargo run --release --example collisions [scenario] [policy] [updater] [episodes] [shown]
//! (SHOW_STEPS=N: how many steps are shown before each collision; QMDP=presence|threshold;
//! SEED=N; EPISODE=K; WORLD=sumo (the episodes in SUMO); RESOLUTION=name; PED_BIRTH=p; SHIELD=budget|threshold; HOLD=interruptible|fixed; OUTCOME=timeout shows timeouts instead. "safe" is the λ-threshold set, for reference.)

use std::sync::Arc;

use safeturn::belief::{Qmdp, UpdaterKind, UpdaterSpec};
use safeturn::checker::shield::ShieldKind;
use safeturn::checker::{PsTable, safe_actions};
use safeturn::eval::{Controller, run_episode};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::{HoldMode, Policy, PolicyContext, PolicyKind, RuleBased};
use safeturn::scenario::Scenario;
use safeturn::scene::Outcome;
use safeturn::sensor::Sensor;
use safeturn::world::sumo::{SumoOptions, SumoWorld};
use safeturn::world::{MirrorWorld, World};

mod common;

fn main() -> safeturn::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: &'static str| args.get(i).map_or(d, |s| s.as_str()).to_string();
    let sc = Scenario::get(&arg(1, "b"))?;
    let kind = PolicyKind::parse(&arg(2, "safe-rule-based"))?;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let spec = UpdaterSpec::load(
        UpdaterKind::parse(&arg(3, "particle"))?,
        &root.join("models/belief"),
    )?;
    let episodes: u64 = arg(4, "2000").parse().unwrap_or(2000);
    let shown: usize = arg(5, "3").parse().unwrap_or(3);
    let show_steps: usize = std::env::var("SHOW_STEPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(12);
    let params = Params::default();
    let map = Arc::new(Map::load_default()?);
    let table = Arc::new(
        PsTable::load_or_build(
            &root.join("cache"),
            &map,
            &params,
            &common::checker_from_env()?,
            true,
        )?
        .0,
    );
    let qmdp = Qmdp::parse(&std::env::var("QMDP").unwrap_or_else(|_| "presence".into()))?;
    let ctx = PolicyContext {
        table: Some(table.clone()),
        qmdp,
        shield: ShieldKind::parse(&std::env::var("SHIELD").unwrap_or_else(|_| "budget".into()))?,
        decision_steps: None,
        hold: HoldMode::parse(&std::env::var("HOLD").unwrap_or_else(|_| "fixed".into()))?,
        ..PolicyContext::default()
    }
    .with_models(&root.join("models"), &params, &PolicyKind::ALL)?;
    let mut pol = kind.build(&ctx)?;
    // The safe-RL network's fused Q on what the policy sees, for reference.
    let q_of = ctx
        .safe_rl
        .clone()
        .map(|n| safeturn::policy::DecomposedQ::safe(n, table.clone(), ctx.shield).with_qmdp(qmdp));
    // WORLD=sumo: the episodes in SUMO (the same seeds), for a collision the SUMO world had.
    let mut w: Box<dyn World> = match std::env::var("WORLD").as_deref() {
        Ok("sumo") => Box::new(SumoWorld::new(
            map.clone(),
            params,
            sc.clone(),
            SumoOptions::default(),
        )?),
        _ => Box::new(MirrorWorld::new(map.clone(), params, sc.clone())),
    };
    let mut sensor = Sensor::new(sc.sensor)?;
    let mut upd = spec.build(&sc.sensor)?;
    let (mut collisions, mut printed) = (0, 0);
    // SEED=N: the evaluation seed (default 1); EPISODE=K: only that episode.
    let eval_seed: u64 = std::env::var("SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let show_pairs = std::env::var("PAIRS").is_ok();
    let only: Option<u64> = std::env::var("EPISODE").ok().and_then(|v| v.parse().ok());
    for ep in 0..episodes {
        if only.is_some_and(|k| k != ep) {
            continue;
        }
        let seed = safeturn::seed::episode_seed(eval_seed, sc.name, ep);
        let mut log: Vec<String> = Vec::new();
        let mut recall = safeturn::policy::recall::Recall::new(
            table.meta.checker.steps_per_model_step(params.dt),
        );
        let ctl = Controller {
            sensor: &mut sensor,
            updater: upd.as_mut(),
            policy: pol.as_mut(),
        };
        let (outcome, steps) = run_episode(w.as_mut(), ctl, &params, seed, |v| {
            let rule = RuleBased.act(&map, &params, v.belief);
            // The shield's view: the belief with the recall's road users and holds.
            recall.update(&map, &params, v.belief);
            let augmented = recall.augment(&map, params.dt, v.belief);
            let ps = table.ps_belief(&map, augmented.as_ref().unwrap_or(v.belief), qmdp);
            let mask = safe_actions(&ps, table.meta.checker.threshold); // λ-set, for reference
            let q = q_of
                .as_ref()
                .map(|d| d.values(&map, augmented.as_ref().unwrap_or(v.belief)).0);
            let cars: Vec<String> = v
                .truth
                .cars
                .iter()
                .map(|c| {
                    let (r, s) = c.route.unwrap();
                    let seen = if safeturn::sensor::visible(&map, v.truth, c.pos) {
                        ""
                    } else {
                        " hidden"
                    };
                    format!("{}@{:.1} v{:.1}{seen}", map.routes[r].id, s, c.speed)
                })
                .collect();
            let peds: Vec<String> = v
                .truth
                .pedestrians
                .iter()
                .map(|p| {
                    p.on.map_or("off".into(), |o| {
                        format!(
                            "{}@{:.1} d{:+} v{:.1}",
                            map.crossings[o.crossing].id, o.s, o.dir, p.speed
                        )
                    })
                })
                .collect();
            let tracks: Vec<String> = v
                .belief
                .car_tracks()
                .iter()
                .map(|t| {
                    let n = t.hyps.iter().flatten().count();
                    // Where its present hypotheses are (route@s v, or x,y without a route).
                    let at: Vec<String> = t
                        .hyps
                        .iter()
                        .flatten()
                        .map(|c| match c.route {
                            Some((r, s)) => format!("{}@{s:.1}v{:.1}", map.routes[r].id, c.speed),
                            None => format!("({:.0},{:.0})v{:.0}", c.pos.x, c.pos.y, c.speed),
                        })
                        .collect();
                    format!(
                        "c{}:{:.2}/{}{} {}",
                        t.id,
                        t.presence,
                        n,
                        if t.observed { "*" } else { "" },
                        at.join(",")
                    )
                })
                .chain(v.belief.pedestrian_tracks().iter().map(|t| {
                    let n = t.hyps.iter().flatten().count();
                    // Where the first present hypothesis puts it (crossing@s).
                    let at = t
                        .hyps
                        .iter()
                        .flatten()
                        .find_map(|p| p.on)
                        .map_or(String::new(), |o| {
                            format!(" {}@{:.1}d{:+}", map.crossings[o.crossing].id, o.s, o.dir)
                        });
                    format!(
                        "p{}:{:.2}/{}{}{at}",
                        t.id,
                        t.presence,
                        n,
                        if t.observed { "*" } else { "" }
                    )
                }))
                .collect();
            if show_pairs {
                let seen = augmented.as_ref().unwrap_or(v.belief);
                let seen = seen.grounding().unwrap_or(seen);
                {
                    let idx = safeturn::behavior::SceneIndex::new(&map, seen.most_likely());
                    let holds = seen.kerb_holds(&map, &idx);
                    let mut rows: Vec<String> = Vec::new();
                    seen.qmdp_pairs(
                        qmdp,
                        Some(&holds),
                        |c, p| {
                            let (w, _) = table.ps_pair_belief(&map, seen, &idx, c, p);
                            if w.iter().any(|&x| x < 0.99) || std::env::var("ALLPAIRS").is_ok() {
                                rows.push(format!(
                                    "      belief pair car {:?} ped {:?}: {w:.3?}",
                                    c.map(|c| c.id),
                                    p.map(|p| p.id)
                                ));
                            }
                            [0.0; 1]
                        },
                        |_| {},
                    );
                    rows.push(format!(
                        "      view ego s {:.2} v {:.2}",
                        seen.most_likely().ego.s,
                        seen.most_likely().ego.speed
                    ));
                    for t in seen.car_tracks() {
                        rows.push(format!(
                            "      view car track {} presence {:.2} hyps {} {:?}",
                            t.id,
                            t.presence,
                            t.hyps.iter().flatten().count(),
                            t.hyps
                                .iter()
                                .flatten()
                                .take(1)
                                .map(|c| (
                                    c.pos.x,
                                    c.pos.y,
                                    c.route.map(|(r, s)| (map.routes[r].id.clone(), s)),
                                    c.speed
                                ))
                                .collect::<Vec<_>>()
                        ));
                    }
                    log.extend(rows);
                }
                for c in &seen.most_likely().cars {
                    let at: Vec<String> = seen
                        .shield_cars(&map, &params, c)
                        .iter()
                        .map(|x| format!("{:.2?}", x.route.map(|(_, s)| s)))
                        .collect();
                    log.push(format!(
                        "      car {} at ({:.2}, {:.2}) heading {:.3} matches {:?} seen {:?} v {:.2} -> shield at {}",
                        c.id,
                        c.pos.x,
                        c.pos.y,
                        c.heading,
                        {
                            let mut h = Vec::new();
                            map.match_car_routes(c.pos, c.heading, &mut h);
                            h.iter().map(|m| (map.routes[m.route].id.clone(), (m.s * 100.0).round() / 100.0)).collect::<Vec<_>>()
                        },
                        c.route.map(|(r, s)| (map.routes[r].id.clone(), (s * 100.0).round() / 100.0)),
                        c.speed,
                        at.join(", ")
                    ));
                }
                for p in &v.observation.scene.pedestrians {
                    let truth = v.truth.pedestrians.iter().find(|t| t.id == p.id);
                    log.push(format!(
                        "      obs ped {} at ({:.2}, {:.2}) heading {:.0}° on {:?} | truth at {:?} heading {:?}",
                        p.id,
                        p.pos.x,
                        p.pos.y,
                        p.heading.to_degrees(),
                        p.on.map(|o| (o.crossing, o.dir, (o.s * 100.0).round() / 100.0, (o.t * 100.0).round() / 100.0)),
                        truth.map(|t| ((t.pos.x * 100.0).round() / 100.0, (t.pos.y * 100.0).round() / 100.0)),
                        truth.map(|t| t.heading.to_degrees().round()),
                    ));
                }
                // PAIRS=1: every decomposed pair of the shield's most likely scene.
                let seen = augmented.as_ref().unwrap_or(v.belief);
                let scene = seen.most_likely();
                for (c, p) in safeturn::checker::shield_pairs(&map, scene) {
                    let ps = table.ps_pair(&map, scene, c, p);
                    if ps.iter().any(|&x| x < 0.99) {
                        log.push(format!(
                            "      pair car {:?} ped {:?}: {ps:.3?}",
                            c.map(|c| (
                                c.id,
                                c.route.map(|(r, s)| (
                                    map.routes[r].id.clone(),
                                    (s * 10.0).round() / 10.0
                                )),
                                (c.speed * 10.0).round() / 10.0
                            )),
                            p.map(|p| (
                                p.id,
                                p.on.map(|o| (o.crossing, o.dir, (o.s * 10.0).round() / 10.0))
                            )),
                        ));
                    }
                }
            }
            log.push(format!(
                "  step {:>3} ego s {:.2} v {:.2} | rule {} act {} | P_S {:.3?} safe {:?} | Q {:.4?} | cars {:?} peds {:?} | tracks {:?}",
                v.truth.step, v.truth.ego.s, v.truth.ego.speed, rule, v.action, ps, mask, q,
                cars, peds, tracks
            ));
        })?;
        let wanted = match std::env::var("OUTCOME").as_deref() {
            Ok("timeout") => Outcome::Timeout,
            _ => Outcome::Collision,
        };
        if outcome == wanted {
            collisions += 1;
            if printed < shown {
                printed += 1;
                println!("episode {ep}: collision at step {steps}");
                for l in &log[log.len().saturating_sub(show_steps)..] {
                    println!("{l}");
                }
                let s = w.scene();
                println!("  final ego s {:.2} v {:.2}", s.ego.s, s.ego.speed);
            }
        }
    }
    println!(
        "{collisions} collisions in {episodes} episodes of scenario {} ({} with {})",
        sc.name,
        kind.name(),
        spec.name()
    );
    Ok(())
}
