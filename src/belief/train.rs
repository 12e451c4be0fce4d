//! Training the ensemble (issue 7 §2): every member of each kind on its own trajectories
//! (bagging with independent data sets, as the original's `datagen.sh` seeds 1–5), full BPTT
//! over each trajectory, Adam on minibatches of sequences, the masked loss of [`crate::rnn`].
//! The ten networks train in parallel (one per rayon task); each is sequential and seeded, so
//! the result does not depend on the number of threads.
//!
//! With [`Variant::Joint`] each member is one car + pedestrian network instead of two, trained
//! on the same trajectories with the loss masked per slot. `kinds` restricts the per-entity
//! variant to some kinds (for the scale study: one car member); such a file cannot serve as the
//! updater. A network's seed depends only on the run seed, its member and its kind (or
//! "joint"), so one car member trained alone equals member 0 of a full run.

use std::sync::Arc;
use std::time::Instant;

use rand::seq::SliceRandom;
use rayon::prelude::*;
use serde::Serialize;

use super::dataset::{self, DataConfig, Kind};
use super::encode::{Encoder, Variant};
use super::ensemble::{EnsembleMeta, EnsembleModel, FORMAT_VERSION};
use crate::error::{Error, Result};
use crate::map::Map;
use crate::optim::Adam;
use crate::params::Params;
use crate::rnn::{Lstm, Sequence, Shape, Tape};
use crate::seed::{Stream, rng, splitmix64};

#[derive(Debug, Clone)]
pub struct TrainConfig {
    pub members: usize,
    pub trajectories: usize,
    pub validation: usize,
    pub hidden: usize,
    pub dense: usize,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f32,
    pub seed: u64,
    pub data: DataConfig,
    pub sensor_name: String,
    pub variant: Variant,
    /// Kinds to train (per-entity variant); the joint variant needs both.
    pub kinds: Vec<Kind>,
}

impl TrainConfig {
    /// The networks of one member: the entity slots of each.
    fn nets(&self) -> Vec<Vec<Kind>> {
        match self.variant {
            Variant::PerEntity => self.kinds.iter().map(|&k| vec![k]).collect(),
            Variant::Joint => vec![vec![Kind::Car, Kind::Pedestrian]],
        }
    }
}

/// Parses a comma-separated list of kinds: car, pedestrian.
pub fn parse_kinds(s: &str) -> Result<Vec<Kind>> {
    let mut v = Vec::new();
    for p in s.split(',').map(str::trim) {
        let k = match p {
            "car" => Kind::Car,
            "pedestrian" | "ped" => Kind::Pedestrian,
            _ => {
                return Err(Error::InvalidArgument(format!(
                    "unknown kind '{p}'; valid: car, pedestrian"
                )));
            }
        };
        if !v.contains(&k) {
            v.push(k);
        }
    }
    v.sort_by_key(|k| *k as u8);
    Ok(v)
}

/// One point of the loss curve.
#[derive(Debug, Clone, Serialize)]
pub struct LossPoint {
    pub kind: &'static str,
    pub member: usize,
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
}

pub fn kind_name(k: Kind) -> &'static str {
    match k {
        Kind::Car => "car",
        Kind::Pedestrian => "pedestrian",
    }
}

fn net_name(slots: &[Kind]) -> &'static str {
    match slots {
        [k] => kind_name(*k),
        _ => "joint",
    }
}

/// Mean loss over sequences.
pub fn mean_loss(net: &Lstm<f32>, seqs: &[Sequence<f32>]) -> f64 {
    let mut tape = Tape::default();
    let n = seqs.len().max(1) as f64;
    seqs.iter()
        .map(|s| f64::from(net.loss_and_grad(s, &mut tape, None)))
        .sum::<f64>()
        / n
}

/// Trains the ensemble; `progress` counts sequences.
pub fn train(
    map: &Arc<Map>,
    params: &Params,
    cfg: &TrainConfig,
    progress: &indicatif::ProgressBar,
) -> Result<(EnsembleModel, Vec<LossPoint>)> {
    if cfg.members == 0
        || cfg.trajectories == 0
        || cfg.hidden == 0
        || cfg.dense == 0
        || cfg.epochs == 0
    {
        return Err(Error::InvalidArgument(
            "--members, --trajectories, --hidden, --dense and --epochs must be at least 1".into(),
        ));
    }
    if cfg.batch == 0 || !(cfg.lr > 0.0 && cfg.lr.is_finite()) {
        return Err(Error::InvalidArgument(
            "--batch must be at least 1 and --lr positive".into(),
        ));
    }
    if cfg.kinds.is_empty()
        || (cfg.variant == Variant::Joint && cfg.kinds != [Kind::Car, Kind::Pedestrian])
    {
        return Err(Error::InvalidArgument(
            "--kinds must name at least one kind, and the joint model needs car and pedestrian"
                .into(),
        ));
    }
    let start = Instant::now();
    let enc = Encoder::new(map);
    let n = cfg.trajectories as u64;
    let mut data = cfg.data;
    data.seed = cfg.seed;
    progress.set_message("simulating");
    let total = n * cfg.members as u64 + cfg.validation as u64;
    let episodes = dataset::simulate_many(map, params, &data, 0..total)?;
    let seqs = |range: std::ops::Range<usize>, slots: &[Kind]| -> Vec<Sequence<f32>> {
        episodes[range]
            .iter()
            .map(|e| dataset::sequence_slots(&enc, e, slots))
            .filter(|s| !s.is_empty())
            .collect()
    };
    let shape = Shape {
        inputs: cfg.variant.inputs(),
        hidden: cfg.hidden,
        dense: cfg.dense,
        outputs: cfg.variant.outputs(),
    };
    let vstart = cfg.members * cfg.trajectories;
    let jobs: Vec<(Vec<Kind>, usize)> = cfg
        .nets()
        .into_iter()
        .flat_map(|k| (0..cfg.members).map(move |m| (k.clone(), m)))
        .collect();
    let per_epoch = cfg.trajectories as u64;
    progress.set_length(jobs.len() as u64 * cfg.epochs as u64 * per_epoch);
    progress.set_position(0);
    progress.set_message("training");
    let results: Vec<(Lstm<f32>, Vec<LossPoint>)> = jobs
        .par_iter()
        .map(|(slots, m)| {
            let m = *m;
            let train = seqs(m * cfg.trajectories..(m + 1) * cfg.trajectories, slots);
            let val = seqs(vstart..vstart + cfg.validation, slots);
            // Car 1, pedestrian 2 (as before the joint variant), joint 3.
            let code = match slots.as_slice() {
                [k] => *k as u64 + 1,
                _ => 3,
            };
            let job_seed = splitmix64(cfg.seed ^ ((m as u64 + 1) << 8) ^ code);
            let mut r = rng(job_seed, Stream::Policy);
            let mut net: Lstm<f32> = Lstm::init(shape, &mut r);
            let mut adam = Adam::new(shape.len(), cfg.lr).with_clip(1.0);
            let mut grad = vec![0f32; shape.len()];
            let mut tape = Tape::default();
            let mut order: Vec<usize> = (0..train.len()).collect();
            let mut curve = Vec::new();
            for epoch in 0..cfg.epochs {
                order.shuffle(&mut r);
                let mut sum = 0.0f64;
                for chunk in order.chunks(cfg.batch) {
                    grad.iter_mut().for_each(|g| *g = 0.0);
                    for &i in chunk {
                        sum += f64::from(net.loss_and_grad(&train[i], &mut tape, Some(&mut grad)));
                    }
                    let k = 1.0 / chunk.len() as f32;
                    grad.iter_mut().for_each(|g| *g *= k);
                    adam.step(&mut net.params, &grad);
                    progress.inc(chunk.len() as u64);
                }
                progress.inc(per_epoch.saturating_sub(train.len() as u64));
                curve.push(LossPoint {
                    kind: net_name(slots),
                    member: m,
                    epoch: epoch + 1,
                    train_loss: sum / train.len().max(1) as f64,
                    val_loss: mean_loss(&net, &val),
                });
            }
            (net, curve)
        })
        .collect();
    let mut car = Vec::new();
    let mut ped = Vec::new();
    let mut joint = Vec::new();
    let mut curve = Vec::new();
    let mut val_loss = Vec::new();
    for ((slots, _), (net, c)) in jobs.iter().zip(results) {
        val_loss.push(c.last().map_or(f64::NAN, |p| p.val_loss));
        curve.extend(c);
        match slots.as_slice() {
            [Kind::Car] => car.push(net),
            [Kind::Pedestrian] => ped.push(net),
            _ => joint.push(net),
        }
    }
    let mut model = EnsembleModel {
        meta: EnsembleMeta {
            version: FORMAT_VERSION,
            shape,
            members: cfg.members,
            trajectories: cfg.trajectories,
            validation_trajectories: cfg.validation,
            steps: cfg.data.steps,
            epochs: cfg.epochs,
            batch: cfg.batch,
            lr: cfg.lr,
            seed: cfg.seed,
            birth: cfg.data.birth,
            sensor: cfg.sensor_name.clone(),
            val_loss,
            train_seconds: start.elapsed().as_secs_f64(),
            checksum: String::new(),
            variant: cfg.variant,
            kinds: cfg
                .kinds
                .iter()
                .map(|&k| kind_name(k).to_string())
                .collect(),
        },
        car,
        ped,
        joint,
    };
    model.meta.checksum = model.checksum();
    model.meta.version = model.meta.needed_version();
    Ok((model, curve))
}

/// The loss curve as CSV.
pub fn curve_csv(curve: &[LossPoint]) -> String {
    let mut s = String::from("kind,member,epoch,train_loss,val_loss\n");
    for p in curve {
        s.push_str(&format!(
            "{},{},{},{:.6},{:.6}\n",
            p.kind, p.member, p.epoch, p.train_loss, p.val_loss
        ));
    }
    s
}

/// The loss curve as a small SVG: validation (solid) and training (dashed) loss per member,
/// cars in orange, pedestrians in purple, log scale.
pub fn curve_svg(curve: &[LossPoint]) -> String {
    let (w, h, ml, mb, mt, mr) = (640.0, 400.0, 60.0, 40.0, 30.0, 20.0);
    let epochs = curve.iter().map(|p| p.epoch).max().unwrap_or(1).max(2) as f64;
    let vals: Vec<f64> = curve
        .iter()
        .flat_map(|p| [p.train_loss, p.val_loss])
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let lo = vals
        .iter()
        .cloned()
        .fold(f64::MAX, f64::min)
        .max(1e-6)
        .log10()
        .floor();
    let hi = vals
        .iter()
        .cloned()
        .fold(f64::MIN, f64::max)
        .max(1e-6)
        .log10()
        .ceil();
    let hi = if hi <= lo { lo + 1.0 } else { hi };
    let x = |e: f64| ml + (e - 1.0) / (epochs - 1.0) * (w - ml - mr);
    let y = |v: f64| mt + (hi - v.max(1e-9).log10()) / (hi - lo) * (h - mt - mb);
    let mut s = format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">
<rect width="{w}" height="{h}" fill="white"/>
<text x="{ml}" y="18" font-size="13" font-family="sans-serif">belief ensemble loss (solid: validation, dashed: training; orange: car, purple: pedestrian, green: joint)</text>
"#
    );
    let mut d = lo;
    while d <= hi + 1e-9 {
        let yy = y(10f64.powf(d));
        s.push_str(&format!(
            r##"<line x1="{ml}" y1="{yy:.1}" x2="{:.1}" y2="{yy:.1}" stroke="#ddd"/><text x="5" y="{:.1}" font-size="11" font-family="sans-serif">1e{d}</text>
"##,
            w - mr,
            yy + 4.0
        ));
        d += 1.0;
    }
    for e in 1..=epochs as usize {
        s.push_str(&format!(
            r#"<text x="{:.1}" y="{:.1}" font-size="11" font-family="sans-serif">{e}</text>
"#,
            x(e as f64) - 3.0,
            h - mb + 15.0
        ));
    }
    s.push_str(&format!(
        r#"<text x="{:.1}" y="{:.1}" font-size="11" font-family="sans-serif">epoch</text>
"#,
        w / 2.0,
        h - 5.0
    ));
    let mut keys: Vec<(&str, usize)> = curve.iter().map(|p| (p.kind, p.member)).collect();
    keys.dedup();
    for (kind, m) in keys {
        let color = match kind {
            "car" => "#f28e2b",
            "pedestrian" => "#8c5aa5",
            _ => "#3a923a",
        };
        for (val, dash) in [(true, ""), (false, r#" stroke-dasharray="5 4""#)] {
            let pts: Vec<String> = curve
                .iter()
                .filter(|p| p.kind == kind && p.member == m)
                .map(|p| {
                    let v = if val { p.val_loss } else { p.train_loss };
                    format!("{:.1},{:.1}", x(p.epoch as f64), y(v))
                })
                .collect();
            s.push_str(&format!(
                r#"<polyline points="{}" fill="none" stroke="{color}" stroke-width="1.5"{dash}/>
"#,
                pts.join(" ")
            ));
        }
    }
    s.push_str("</svg>\n");
    s
}

/// Trains the ensemble with `cfg` on `pool` (progress bar on stderr), saves it to the
/// directory `out` with its loss curve (`loss_curve.csv`, `loss_curve.svg`), and checks that
/// the saved file reloads bit-identical. Returns the model, the path of its weights and the
/// curve.
pub fn train_to_dir(
    map: &Arc<Map>,
    params: &Params,
    cfg: &TrainConfig,
    out: &std::path::Path,
    pool: &rayon::ThreadPool,
) -> Result<(EnsembleModel, std::path::PathBuf, Vec<LossPoint>)> {
    let pb = indicatif::ProgressBar::new(1);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>10} [{elapsed_precise}] {wide_bar} {pos}/{len} sequences ({per_sec}, eta {eta})",
        )
        .expect("template"),
    );
    let (mut model, curve) = pool.install(|| train(map, params, cfg, &pb))?;
    pb.finish_and_clear();
    let path = model.save(out)?;
    crate::io::write_text(&out.join("loss_curve.csv"), curve_csv(&curve))?;
    crate::io::write_text(&out.join("loss_curve.svg"), curve_svg(&curve))?;
    let loaded = EnsembleModel::load(out)?;
    if !loaded.same_weights(&model) || loaded.meta != model.meta {
        return Err(Error::Other(format!(
            "{}: the reloaded model differs from the trained one",
            path.display()
        )));
    }
    Ok((model, path, curve))
}
