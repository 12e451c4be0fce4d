//! Lists sampled canonical states where P_S predicts success but the mirror fails
//! (`STATES=n SEED=s LO=x HI=y`: the validation's sample and the P_S range listed, default
//! 1000 states of seed 7 above 0.999), or traces one (`ps_failures STATE`).
use safeturn::checker::{CheckerParams, PsTable, validate::validate};
use safeturn::map::Map;
use safeturn::params::Params;
use std::sync::Arc;
fn main() {
    if let Some(st) = std::env::args().nth(1) {
        return trace_state(st.parse().unwrap());
    }
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cache");
    let (t, _) =
        PsTable::load_or_build(&dir, &map, &params, &CheckerParams::default(), false).unwrap();
    let var = |k: &str, d: f64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let (states, seed) = (var("STATES", 1000.0) as usize, var("SEED", 7.0) as u64);
    let (lo, hi) = (var("LO", 0.999), var("HI", 1.0));
    let samples = validate(&map, &params, &t, states, 20, 3000, allowance(), seed).unwrap();
    for s in samples
        .iter()
        .filter(|s| s.predicted > lo && s.predicted <= hi && s.successes < s.episodes)
    {
        let d = t.grid.decode(s.state);
        println!(
            "{} {} ok/{} ({} collisions, P_S {:.5})  ego s{} v{}  car {:?}  ped {:?}",
            s.state,
            s.successes,
            s.episodes,
            s.collisions,
            s.predicted,
            d.ego_s,
            d.ego_v,
            d.car,
            d.ped
        );
    }
}

/// δ of the validation's controller (`ALLOWANCE=x`, default the validation's).
fn allowance() -> f64 {
    std::env::var("ALLOWANCE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(safeturn::checker::validate::ALLOWANCE)
}

#[allow(dead_code)]
pub fn trace_state(state: usize) {
    use safeturn::checker::{model::scene_of, validate::canonical_scenario};
    use safeturn::world::{MirrorWorld, World};
    let map = Arc::new(Map::load_default().unwrap());
    let params = Params::default();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cache");
    let (t, _) =
        PsTable::load_or_build(&dir, &map, &params, &CheckerParams::default(), false).unwrap();
    let scene = scene_of(&map, &t.grid, &t.grid.decode(state));
    let mut w = MirrorWorld::new(
        map.clone(),
        Params {
            max_steps: 3000,
            ..params
        },
        canonical_scenario(&params, &t.meta.checker),
    );
    w.reset_to(1, scene).unwrap();
    // As the validation: the safest action, held for one model step.
    let hold = t.meta.checker.steps_per_model_step(params.dt);
    let (mut held, mut a) = (0, 0);
    let allowance = allowance();
    let s0 = w.scene();
    let p0 = t.ps_pair(&map, s0, s0.cars.first(), s0.pedestrians.first());
    let best0 = p0.iter().fold(0.0f64, |m, &x| m.max(x));
    let mut shield = safeturn::checker::shield::Shield::new(
        safeturn::checker::shield::ShieldKind::Budget,
        best0 - allowance,
    );
    while !w.outcome().is_terminal() {
        let s = w.scene();
        let ps = t.ps_pair(&map, s, s.cars.first(), s.pedestrians.first());
        if held == 0 {
            a = safeturn::checker::validate::progress_action(&mut shield, &ps);
            held = hold;
        }
        held -= 1;
        let car = s
            .cars
            .first()
            .map(|c| {
                let (route, s) = c
                    .route
                    .map_or(("?", 0.0), |(r, s)| (map.routes[r].id.as_str(), s));
                format!(
                    "car ({:.1},{:.1}) {route}@{s:.2} v{:.1}",
                    c.pos.x, c.pos.y, c.speed
                )
            })
            .unwrap_or_default();
        let ped = s
            .pedestrians
            .first()
            .map(|p| format!("ped ({:.1},{:.1}) v{:.1}", p.pos.x, p.pos.y, p.speed))
            .unwrap_or_default();
        println!(
            "{:3} ego s{:.1} v{:.1} ({:.1},{:.1}) ps {:.4} {:.4} {:.4} {:.4} a{} | {car} | {ped}",
            s.step, s.ego.s, s.ego.speed, s.ego.pos.x, s.ego.pos.y, ps[0], ps[1], ps[2], ps[3], a
        );
        w.step(params.ego_actions[a]).unwrap();
    }
    println!("{:?}", w.outcome());
}
