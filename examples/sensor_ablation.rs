//! Which sensor error drives the rule-based ego's collisions? Evaluates scenarios a, b and e
//! with the evaluation sensor and with one error source switched off at a time.
//!
//! cargo run --release --example sensor_ablation [episodes]

use std::sync::Arc;

use safeturn::belief::UpdaterKind;
use safeturn::eval::{self, format_table};
use safeturn::map::Map;
use safeturn::params::Params;
use safeturn::policy::PolicyKind;
use safeturn::scenario::{Scenario, SensorSpec};

fn main() -> safeturn::Result<()> {
    let episodes: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10_000);
    let params = Params::default();
    let map = Arc::new(Map::load_default()?);
    let ev = SensorSpec::EVALUATION;
    let variants = [
        ("full", ev),
        (
            "no misses",
            SensorSpec {
                false_negative_rate: 0.0,
                ..ev
            },
        ),
        (
            "no phantoms",
            SensorSpec {
                false_positive_rate: 0.0,
                ..ev
            },
        ),
        (
            "no noise",
            SensorSpec {
                pos_sigma: (0.0, 0.0),
                vel_sigma: (0.0, 0.0),
                ..ev
            },
        ),
        (
            "occlusion only",
            SensorSpec {
                pos_sigma: (0.0, 0.0),
                vel_sigma: (0.0, 0.0),
                false_positive_rate: 0.0,
                false_negative_rate: 0.0,
                ..ev
            },
        ),
    ];
    for name in ["a", "b", "e"] {
        let mut records = Vec::new();
        for (label, spec) in variants {
            let sc = Scenario {
                sensor: spec,
                ..Scenario::get(name)?
            };
            let pb = indicatif::ProgressBar::hidden();
            let (_, mut rec) = eval::evaluate(
                &map,
                &params,
                &sc,
                PolicyKind::RuleBased,
                &Default::default(),
                UpdaterKind::Previous,
                episodes,
                1,
                &pb,
            )?;
            rec.world = label.to_string();
            records.push(rec);
        }
        println!("scenario {name} (the 'world' column names the sensor variant)");
        print!("{}", format_table(&records));
    }
    Ok(())
}
