//! Safe-RL with a stricter safety threshold λ at evaluation time (the network is the committed
//! one, trained with λ = 0.99): collisions and efficiency on scenarios c, d, e.
//!
//! cargo run --release --example safe_rl_threshold [episodes] [λ,λ,...]

use std::sync::Arc;

use safeturn::belief::UpdaterKind;
use safeturn::checker::{CheckerParams, PsTable};
use safeturn::eval::{self, format_table};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::{PolicyContext, PolicyKind};
use safeturn::rl::model::QNet;
use safeturn::scenario::Scenario;

fn main() -> safeturn::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let episodes: u64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(2000);
    let lambdas: Vec<f64> = args
        .get(2)
        .map_or("0.99,0.995,0.999", |s| s.as_str())
        .split(',')
        .filter_map(|x| x.parse().ok())
        .collect();
    let params = Params::default();
    let map = Arc::new(Map::load_default()?);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let net = Arc::new(QNet::load(
        &root.join("models/safe-rl.json"),
        &params.ego_actions,
    )?);
    for &l in &lambdas {
        let mut table = PsTable::load_or_build(
            &root.join("cache"),
            &map,
            &params,
            &CheckerParams::default(),
            true,
        )?
        .0;
        table.meta.checker.threshold = l;
        let ctx = PolicyContext {
            table: Some(Arc::new(table)),
            safe_rl: Some(net.clone()),
            rl: None,
            shield: safeturn::checker::shield::ShieldKind::Threshold,
            ..Default::default()
        };
        let mut recs = Vec::new();
        for name in ["c", "d", "e"] {
            let sc = Scenario::get(name)?;
            let (_, r) = eval::evaluate(
                &map,
                &params,
                &sc,
                PolicyKind::SafeRl,
                &ctx,
                UpdaterKind::Previous,
                episodes,
                1,
                &indicatif::ProgressBar::hidden(),
            )?;
            recs.push(r);
        }
        println!("λ = {l}");
        print!("{}", format_table(&recs));
    }
    Ok(())
}
