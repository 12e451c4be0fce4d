//! Where does the safe-RL policy collide? Runs a scenario with safe-rl (perfect or noisy
//! sensing as the scenario says) and prints the last decisions before each collision: the ego,
//! the chosen action, the fused P_S and A_safe, and the road users.
//!
//! cargo run --release --example safe_rl_collisions [scenario] [episodes] [max shown]

use std::sync::Arc;

use safeturn::checker::{CheckerParams, PsTable};
use safeturn::eval::{Controller, run_episode};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::DecomposedQ;
use safeturn::rl::model::QNet;
use safeturn::scenario::Scenario;
use safeturn::scene::Outcome;
use safeturn::sensor::Sensor;
use safeturn::world::{MirrorWorld, World};

fn main() -> safeturn::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let sc = Scenario::get(args.get(1).map_or("c", |s| s.as_str()))?;
    let episodes: u64 = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(2000);
    let shown: usize = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(5);
    let params = Params::default();
    let map = Arc::new(Map::load_default()?);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let table = Arc::new(
        PsTable::load_or_build(
            &root.join("cache"),
            &map,
            &params,
            &CheckerParams::default(),
            true,
        )?
        .0,
    );
    let net = Arc::new(QNet::load(
        &root.join("models/safe-rl.json"),
        &params.ego_actions,
    )?);
    let mut pol = DecomposedQ::safe(net, table.clone());
    let mut w = MirrorWorld::new(map.clone(), params, sc.clone());
    let mut sensor = Sensor::new(sc.sensor)?;
    let mut upd = safeturn::belief::UpdaterSpec::from(safeturn::belief::UpdaterKind::Previous)
        .build(&sc.sensor)?;
    let (mut collisions, mut printed) = (0, 0);
    for ep in 0..episodes {
        let seed = safeturn::seed::episode_seed(1, sc.name, ep);
        let mut log: Vec<String> = Vec::new();
        let probe = DecomposedQ::safe(pol.net.clone(), table.clone());
        let ctl = Controller {
            sensor: &mut sensor,
            updater: upd.as_mut(),
            policy: &mut pol,
        };
        let (outcome, steps) = run_episode(&mut w, ctl, &params, seed, |v| {
            let b = v.belief.most_likely();
            let (a, q, ps, mask) = probe.decide(&map, b);
            let cars: Vec<String> = v
                .truth
                .cars
                .iter()
                .map(|c| {
                    let (r, s) = c.route.unwrap();
                    format!("{}@{:.1} v{:.1}", map.routes[r].id, s, c.speed)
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
            log.push(format!(
                "  step {:>3} ego s {:.2} v {:.2} | a {} | P_S {:.3?} safe {:?} Q {:.3?} | cars {:?} peds {:?} | seen {}c {}p",
                v.truth.step, v.truth.ego.s, v.truth.ego.speed, a,
                ps, mask, q, cars, peds, b.cars.len(), b.pedestrians.len()
            ));
        })?;
        if outcome == Outcome::Collision {
            collisions += 1;
            if printed < shown {
                printed += 1;
                println!("episode {ep}: collision at step {steps}");
                for l in log
                    .iter()
                    .rev()
                    .take(
                        std::env::var("SHOW_STEPS")
                            .ok()
                            .and_then(|v| v.parse().ok())
                            .unwrap_or(12),
                    )
                    .rev()
                {
                    println!("{l}");
                }
                let s = w.scene();
                println!("  final ego s {:.2} v {:.2}", s.ego.s, s.ego.speed);
            }
        }
    }
    println!(
        "{collisions} collisions in {episodes} episodes of scenario {}",
        sc.name
    );
    Ok(())
}
