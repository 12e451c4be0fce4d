//! Random walks in the checker's discrete model from one grid state, the ego following the
//! table's safest action: where does the model put its failure mass? Prints the outcome rates
//! and the last states of a few failing walks.
//!
//! cargo run --release --example model_walk -- EGO_S EGO_V [ROUTE CAR_S CAR_V] [WALKS]
//! (ROUTE `-`: no car; `ACTION=a[:n]`: action a for the first n model steps, then the safest)
//! (`PED="C_c2 0 4.8"`: a pedestrian on a crossing, direction slot, position; `SHOW_GOAL=1`:
//! also print the first walk that reaches the goal, to see how the model leaves a standstill)

use std::sync::Arc;

use rand::RngExt;
use safeturn::checker::table::dequantize;
use safeturn::checker::{CheckerParams, Model, PsTable, Scratch, safest_action};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::seed::{Stream, rng};

fn pick(r: &mut impl RngExt, items: &[(usize, f64)]) -> usize {
    let total: f64 = items.iter().map(|x| x.1).sum();
    let mut u = r.random::<f64>() * total;
    for &(i, w) in items {
        if u < w {
            return i;
        }
        u -= w;
    }
    items.last().map_or(0, |x| x.0)
}

fn main() -> safeturn::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize, d: f64| -> f64 { args.get(i).and_then(|a| a.parse().ok()).unwrap_or(d) };
    let map = Arc::new(Map::load_default()?);
    let params = Params::default();
    let checker = CheckerParams::default();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cache");
    let (t, _) = PsTable::load_or_build(&dir, &map, &params, &checker, true)?;
    let model = Model::build(&map, &params, &checker, &indicatif::ProgressBar::hidden());
    let g = &model.grid;
    let mut w = Vec::new();
    g.ego_weights(num(0, 41.0), num(1, 0.0), &mut w);
    let e0 = w.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
    let mut cw = Vec::new();
    if let Some(route) = args.get(2).filter(|r| r.as_str() != "-") {
        let r = map.route_by_id(route).expect("route");
        let slot = map
            .car_routes
            .iter()
            .position(|&x| x == r)
            .expect("car route");
        g.car_weights(slot, num(3, 30.0), num(4, 5.0), 1.0, &mut cw);
    } else {
        cw.push((g.car_absent(), 1.0));
    }
    let c0 = cw.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
    let p0 = match std::env::var("PED") {
        Ok(spec) => {
            let f: Vec<&str> = spec.split_whitespace().collect();
            let k = map
                .crossings
                .iter()
                .position(|c| c.id == f[0])
                .expect("crossing");
            let mut pw = Vec::new();
            g.ped_weights(
                k,
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
                1.0,
                &mut pw,
            );
            pw.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0
        }
        Err(_) => g.ped_absent(),
    };
    let start = g.state(e0, c0, p0);
    // ACTION=a[:n]: take action a for the first n model steps (default 1), then the safest.
    let (forced, forced_steps) = match std::env::var("ACTION") {
        Ok(v) => {
            let mut it = v.split(':');
            let a: usize = it
                .next()
                .and_then(|x| x.parse().ok())
                .expect("ACTION=a[:n]");
            (Some(a), it.next().and_then(|x| x.parse().ok()).unwrap_or(1))
        }
        Err(_) => (None, 0),
    };
    let mut goal_shown = std::env::var("SHOW_GOAL").is_err();
    let walks = num(5, 2000.0) as u64;
    let mut r = rng(7, Stream::World);
    let mut sc = Scratch::default();
    let (mut goals, mut colls, mut stuck, mut shown) = (0, 0, 0, 0);
    let describe = |st: usize| {
        let d = g.decode(st);
        let car = d.car.map(|(slot, i, j)| {
            format!(
                "{}@{:.1} v{:.0}",
                map.routes[map.car_routes[slot]].id,
                g.car_s[slot].value(i),
                g.speed.value(j)
            )
        });
        let ped = d.ped.map(|(k, dir, i)| {
            format!(
                "{}/{dir}@{:.1}",
                map.crossings[k].id,
                g.ped_s[2 * k + dir].value(i)
            )
        });
        let row: Vec<f64> = t.row(st).iter().map(|&q| dequantize(q)).collect();
        format!(
            "ego {:.2} v{:.0} car {car:?} ped {ped:?} P_S {row:.3?}",
            g.ego_s.value(d.ego_s),
            g.speed.value(d.ego_v)
        )
    };
    println!("start {}", describe(start));
    for _ in 0..walks {
        let mut st = start;
        let mut path = vec![st];
        let mut done = None;
        for _ in 0..400 {
            if let Some(v) = model.terminal_value(st) {
                done = Some(v);
                break;
            }
            let row: [f64; 4] = std::array::from_fn(|a| dequantize(t.row(st)[a]));
            let a = match forced {
                Some(a) if path.len() <= forced_steps => a,
                _ => safest_action(&row),
            };
            model.successors(st, &mut sc);
            let e = pick(&mut r, &sc.ego[a]);
            let k = {
                let weights: Vec<(usize, f64)> = (0..sc.car_split.len() - 1)
                    .map(|k| {
                        let s: f64 = sc.car[sc.car_split[k]..sc.car_split[k + 1]]
                            .iter()
                            .map(|x| x.1)
                            .sum();
                        (k, s)
                    })
                    .collect();
                pick(&mut r, &weights)
            };
            if (sc.swept >> (3 * a + k)) & 1 == 1 {
                done = Some(-1.0);
                break;
            }
            let c = pick(&mut r, &sc.car[sc.car_split[k]..sc.car_split[k + 1]]);
            let p = pick(&mut r, sc.ped_of(a));
            st = g.state(e, c, p);
            path.push(st);
        }
        match done {
            Some(v) if v > 0.5 => {
                goals += 1;
                if !goal_shown {
                    goal_shown = true;
                    println!("-- a walk to the goal:");
                    for &s in path.iter().take(30) {
                        println!("   {}", describe(s));
                    }
                }
            }
            Some(_) => {
                colls += 1;
                if shown < 4 {
                    shown += 1;
                    println!(
                        "-- failing walk ({}):",
                        if done == Some(-1.0) {
                            "swept"
                        } else {
                            "collision state"
                        }
                    );
                    for &s in path.iter().rev().take(8).rev() {
                        println!("   {}", describe(s));
                    }
                }
            }
            None => stuck += 1,
        }
    }
    println!("{walks} walks: goal {goals}, collision {colls}, no end in 400 steps {stuck}");
    Ok(())
}
