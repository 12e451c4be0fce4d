//! Q-network files: one JSON document with a header (format name and version, feature layout
//! version, layer shapes, the action set, the training settings) and the f32 weights, with an
//! FNV-1a checksum over their little-endian bytes. JSON keeps the ~3,700 weights diffable and
//! small (~45 KB); f32 values round-trip exactly through serde_json's shortest representation.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::features::{FEATURES_VERSION, N_FEATURES};
use super::mlp::{Mlp, Q_LAYERS};
use crate::error::{Error, Result};
use crate::seed::fnv1a;

pub const MODEL_FORMAT: &str = "safeturn-qnet";
pub const MODEL_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    pub format: String,
    pub version: u32,
    pub features_version: u32,
    pub layers: Vec<usize>,
    /// The ego accelerations the outputs stand for (m/s²).
    pub actions: Vec<f64>,
    /// Trained with the safety mask (safe RL) or without (plain RL).
    pub masked: bool,
    /// Settings and figures of the training run (free-form, for the record).
    pub training: serde_json::Value,
    /// FNV-1a of the weights' little-endian bytes, hex.
    pub checksum: String,
    pub weights: Vec<f32>,
}

/// A loaded Q-network.
#[derive(Debug, Clone, PartialEq)]
pub struct QNet {
    pub mlp: Mlp<f32>,
    pub masked: bool,
    pub actions: [f64; 4],
    pub training: serde_json::Value,
}

pub fn checksum(w: &[f32]) -> String {
    let mut bytes = Vec::with_capacity(w.len() * 4);
    for x in w {
        bytes.extend_from_slice(&x.to_le_bytes());
    }
    format!("{:016x}", fnv1a(&bytes))
}

impl QNet {
    pub fn new(
        mlp: Mlp<f32>,
        masked: bool,
        actions: [f64; 4],
        training: serde_json::Value,
    ) -> Self {
        QNet {
            mlp,
            masked,
            actions,
            training,
        }
    }

    /// Q-values of one 12-D input.
    /// Steps each decision was held in training (`action_repeat`; 1 if not recorded).
    pub fn action_repeat(&self) -> u32 {
        self.training
            .get("action_repeat")
            .and_then(serde_json::Value::as_u64)
            .map_or(1, |r| r.max(1) as u32)
    }

    pub fn q(&self, x: &[f32; N_FEATURES]) -> [f32; 4] {
        let mut out = [0f32; 4];
        self.mlp.forward1(x, &mut out);
        out
    }

    pub fn to_file(&self) -> ModelFile {
        ModelFile {
            format: MODEL_FORMAT.into(),
            version: MODEL_VERSION,
            features_version: FEATURES_VERSION,
            layers: self.mlp.sizes.clone(),
            actions: self.actions.to_vec(),
            masked: self.masked,
            training: self.training.clone(),
            checksum: checksum(&self.mlp.params),
            weights: self.mlp.params.clone(),
        }
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        crate::io::write_json_atomic(path, &self.to_file())
    }

    /// Checks a parsed file: format, versions, shapes, action set, weight count, checksum.
    pub fn from_file(f: ModelFile, actions: &[f64; 4]) -> std::result::Result<Self, String> {
        if f.format != MODEL_FORMAT {
            return Err(format!(
                "not a safeturn Q-network (format '{}', expected '{MODEL_FORMAT}')",
                f.format
            ));
        }
        if f.version != MODEL_VERSION {
            return Err(format!(
                "format version {}, this build reads {MODEL_VERSION}",
                f.version
            ));
        }
        if f.features_version != FEATURES_VERSION {
            return Err(format!(
                "feature layout version {}, this build computes {FEATURES_VERSION}",
                f.features_version
            ));
        }
        if f.layers != Q_LAYERS {
            return Err(format!(
                "layer shapes {:?}, this build's Q-network is {:?}",
                f.layers, Q_LAYERS
            ));
        }
        if f.actions.as_slice() != actions {
            return Err(format!(
                "trained for actions {:?}, the parameters have {:?}",
                f.actions, actions
            ));
        }
        let n = Mlp::<f32>::n_params(&f.layers);
        if f.weights.len() != n {
            return Err(format!("{} weights, the shapes need {n}", f.weights.len()));
        }
        if f.weights.iter().any(|w| !w.is_finite()) {
            return Err("non-finite weights".into());
        }
        let sum = checksum(&f.weights);
        if sum != f.checksum {
            return Err(format!(
                "checksum mismatch (stored {}, computed {sum}): corrupt file",
                f.checksum
            ));
        }
        Ok(QNet {
            mlp: Mlp {
                sizes: f.layers,
                params: f.weights,
            },
            masked: f.masked,
            actions: *actions,
            training: f.training,
        })
    }

    pub fn load(path: &Path, actions: &[f64; 4]) -> Result<Self> {
        let bad = |msg: String| {
            Error::Other(format!(
                "Q-network {}: {msg}; retrain it with `safeturn train` or restore it from git",
                path.display()
            ))
        };
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let f: ModelFile =
            serde_json::from_slice(&bytes).map_err(|e| bad(format!("malformed ({e})")))?;
        Self::from_file(f, actions).map_err(bad)
    }
}
