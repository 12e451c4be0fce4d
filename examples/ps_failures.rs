//! Lists sampled canonical states where P_S predicts success but the mirror fails.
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
    let samples = validate(&map, &params, &t, 1000, 20, 3000, 7).unwrap();
    for s in samples
        .iter()
        .filter(|s| s.predicted > 0.999 && s.successes < s.episodes)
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

#[allow(dead_code)]
pub fn trace_state(state: usize) {
    use safeturn::checker::{model::scene_of, safest_action, validate::canonical_scenario};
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
    while !w.outcome().is_terminal() {
        let s = w.scene();
        let ps = t.ps_pair(&map, s, s.cars.first(), s.pedestrians.first());
        if held == 0 {
            a = safest_action(&ps);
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
