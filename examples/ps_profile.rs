//! P_S of each action for a stopped or slow ego along its first metres, with and without a
//! car on a given route: shows where creeping past the start changes the table's view.
//!
//! cargo run --release --example ps_profile [route] [car s] [car v] [ego v]

use std::sync::Arc;

use safeturn::checker::{CheckerParams, PsTable};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::scene::{Car, EgoState, Scene};

fn main() -> safeturn::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let route_id = args.get(1).map_or("EW", |s| s.as_str());
    let num = |i: usize, d: f64| args.get(i).and_then(|a| a.parse().ok()).unwrap_or(d);
    let (car_s, car_v, ego_v) = (num(2, 31.8), num(3, 6.2), num(4, 0.0));
    let map = Arc::new(Map::load_default()?);
    let params = Params::default();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cache");
    // PED_BIRTH=p: the table built with that pedestrian appearance probability per model step.
    let mut checker = CheckerParams::default();
    if let Some(p) = std::env::var("PED_BIRTH").ok().and_then(|v| v.parse().ok()) {
        checker.ped_birth = p;
    }
    let (t, _) = PsTable::load_or_build(&dir, &map, &params, &checker, true)?;
    let r = map
        .route_by_id(route_id)
        .ok_or_else(|| safeturn::Error::InvalidArgument(format!("no route {route_id}")))?;
    let (cpos, ch) = map.routes[r].pose(car_s);
    let car = Car {
        id: 1,
        pos: cpos,
        heading: ch,
        speed: car_v,
        route: None,
    };
    let ego_route = map.ego();
    println!(
        "ego v {ego_v} m/s; car {route_id} at s {car_s} v {car_v}; ego stop line {} (ego s is its centre; start {})",
        ego_route.stop_line_s,
        ego_route.stop_line_s - map.vtypes.ego.length / 2.0
    );
    println!("ego s    P_S no car [-4 -2 0 +2]           P_S with car");
    for k in 0..=12 {
        let s = ego_route.stop_line_s - map.vtypes.ego.length / 2.0 + 0.25 * f64::from(k);
        let (pos, heading) = ego_route.pose(s);
        let mut scene = Scene {
            step: 0,
            ego: EgoState {
                s,
                speed: ego_v,
                pos,
                heading,
            },
            cars: vec![],
            pedestrians: vec![],
            obstacles: vec![],
        };
        let alone = t.ps_scene(&map, &scene);
        scene.cars.push(car);
        let with = t.ps_scene(&map, &scene);
        println!("{s:6.2}   {alone:.4?}   {with:.4?}");
    }
    Ok(())
}
