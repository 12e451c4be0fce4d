//! Training as a job (`safeturn train`): [`dqn::train`] with a progress bar, then the files of
//! a run: `NAME.json` (best network), `NAME.last.json`, `NAME.curve.csv`, `NAME.curve.svg` and
//! `NAME.train.json` (settings, wall time, figures).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::dqn::{self, TrainConfig};
use crate::checker::SharedTable;
use crate::error::{Error, Result};
use crate::map::Map;
use crate::params::Params;

/// What [`train_to_files`] reports.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    pub wall_s: f64,
    pub decisions_per_s: f64,
    pub best_step: u64,
    /// Evaluation score of the best network (NaN if it has no curve point).
    pub best_score: f64,
}

/// Trains a Q-network with `cfg` on `pool` (its periodic evaluations; the training itself is
/// single-threaded) and writes the run's files to `out` + extension. `resolution` (the P_S
/// table's) and `command` (the command line) are recorded in `NAME.train.json`.
#[allow(clippy::too_many_arguments)]
pub fn train_to_files(
    map: &Arc<Map>,
    params: &Params,
    table: Option<SharedTable>,
    cfg: &TrainConfig,
    out: &Path,
    resolution: &str,
    command: &str,
    pool: &rayon::ThreadPool,
) -> Result<TrainSummary> {
    let with_ext = |ext: &str| {
        let mut p = out.as_os_str().to_owned();
        p.push(ext);
        PathBuf::from(p)
    };
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::Write {
            path: dir.into(),
            source: e,
        })?;
    }
    let pb = indicatif::ProgressBar::new(cfg.steps);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} decisions ({per_sec}, eta {eta}) {msg}",
        )
        .expect("valid template"),
    );
    pb.set_prefix(if cfg.masked { "safe-rl" } else { "rl" });
    let res = pool.install(|| {
        dqn::train(map, params, table, cfg, |step, point| {
            if step.is_multiple_of(1000) {
                pb.set_position(step);
            }
            if let Some(p) = point {
                pb.set_message(format!(
                    "eval goal {:.2} coll {:.3} steps {:.0}",
                    p.eval_goal, p.eval_collision, p.eval_steps
                ));
                let line = format!(
                    "step {:>8} eps {:.3} loss {:.5} | train goal {:.2} coll {:.3} | eval goal {:.3} coll {:.3} timeout {:.3} steps {:.1} | {:.0} s",
                    p.step, p.epsilon, p.loss, p.train_goal, p.train_collision, p.eval_goal,
                    p.eval_collision, p.eval_timeout, p.eval_steps, p.wall_s
                );
                if pb.is_hidden() {
                    eprintln!("{line}");
                } else {
                    pb.println(line);
                }
            }
        })
    })?;
    pb.finish_and_clear();
    res.best.save(&with_ext(".json"))?;
    res.last.save(&with_ext(".last.json"))?;
    super::plot::write_csv(&with_ext(".curve.csv"), &res.curve)?;
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let title = format!(
        "{name}: {} training, {} decisions, seed {}, {:.0} s wall",
        if cfg.masked {
            "masked (safe RL)"
        } else {
            "plain RL"
        },
        cfg.steps,
        cfg.seed,
        res.wall_s
    );
    crate::io::write_text(
        &with_ext(".curve.svg"),
        super::plot::svg(&res.curve, &title),
    )?;
    let best = res.curve.iter().find(|p| p.step == res.best_step).copied();
    let summary = serde_json::json!({
        "settings": cfg,
        "resolution": resolution,
        "wall_s": res.wall_s,
        "decisions_per_s": res.decisions_per_s,
        "threads": rayon::current_num_threads(),
        "eval_threads": pool.current_num_threads(),
        "best_step": res.best_step,
        "best_eval": best,
        "last_eval": res.curve.last(),
        "command": command,
    });
    crate::io::write_json_atomic(&with_ext(".train.json"), &summary)?;
    Ok(TrainSummary {
        wall_s: res.wall_s,
        decisions_per_s: res.decisions_per_s,
        best_step: res.best_step,
        best_score: best.map_or(f64::NAN, |b| b.eval_score),
    })
}
