//! The grid nodes behind one P_S query: for an ego (s, v), a car (route, s, v) and optionally
//! a pedestrian (crossing, direction, s), prints every interpolation node with its weight, its
//! grid coordinates and the table's P_S(node, ·). Shows which node drags a value down.
//!
//! cargo run --release --example ps_nodes -- EGO_S EGO_V [ROUTE CAR_S CAR_V] [CROSSING DIR PED_S]
//! (ROUTE `-`: no car, with a pedestrian: `ps_nodes 51.4 0 - 0 0 C_c2 -1 8.5`)

use std::sync::Arc;

use safeturn::checker::PsTable;
use safeturn::checker::table::dequantize;

mod common;
use safeturn::map::Map;
use safeturn::params::Params;

fn main() -> safeturn::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize| -> f64 { args.get(i).and_then(|a| a.parse().ok()).unwrap_or(0.0) };
    let map = Arc::new(Map::load_default()?);
    let params = Params::default();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cache");
    let (t, _) = PsTable::load_or_build(&dir, &map, &params, &common::checker_from_env()?, true)?;
    let g = &t.grid;
    let mut ego_w = Vec::new();
    g.ego_weights(num(0), num(1), &mut ego_w);
    let mut car_w = Vec::new();
    if let Some(route) = args.get(2).filter(|r| r.as_str() != "-") {
        let r = map
            .route_by_id(route)
            .ok_or_else(|| safeturn::Error::InvalidArgument(format!("no route {route}")))?;
        let slot = map
            .car_routes
            .iter()
            .position(|&x| x == r)
            .expect("car route");
        g.car_weights(slot, num(3), num(4), 1.0, &mut car_w);
    } else {
        car_w.push((g.car_absent(), 1.0));
    }
    let mut ped_w = Vec::new();
    if let Some(c) = args.get(5) {
        let k = map
            .crossings
            .iter()
            .position(|x| &x.id == c)
            .ok_or_else(|| safeturn::Error::InvalidArgument(format!("no crossing {c}")))?;
        let d = if num(6) >= 0.0 { 0 } else { 1 };
        g.ped_weights(k, d, num(7), 1.0, &mut ped_w);
    } else {
        ped_w.push((g.ped_absent(), 1.0));
    }
    println!("ego nodes {:?}", g.ego_s.points());
    let mut total = [0.0; 4];
    for &(e, we) in &ego_w {
        for &(c, wc) in &car_w {
            for &(p, wp) in &ped_w {
                let st = g.state(e, c, p);
                let d = g.decode(st);
                let row: Vec<f64> = t.row(st).iter().map(|&q| dequantize(q)).collect();
                let w = we * wc * wp;
                for a in 0..4 {
                    total[a] += w * row[a];
                }
                let car = d.car.map(|(slot, i, j)| {
                    (
                        map.routes[map.car_routes[slot]].id.clone(),
                        g.car_s[slot].value(i),
                        g.speed.value(j),
                    )
                });
                println!(
                    "w {w:.3}  ego ({:.2}, {:.0})  car {car:?}  ped {:?}  P_S {row:.4?}",
                    g.ego_s.value(d.ego_s),
                    g.speed.value(d.ego_v),
                    d.ped,
                );
            }
        }
    }
    println!("interpolated P_S {total:.4?}");
    Ok(())
}
