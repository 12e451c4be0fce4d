//! The P_S table as a file: magic, format version, a JSON header (grid, model and behaviour
//! parameters, network hash), the values as little-endian u16 (P_S rounded down to 1/65535),
//! and an FNV-1a checksum of the values.

use std::io::{Read, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::SolveStats;
use super::grid::Grid;
use super::model::CheckerParams;
use crate::error::{Error, Result};
use crate::map::Map;
use crate::params::Params;
use crate::seed::fnv1a;

const MAGIC: &[u8; 12] = b"SAFETURN-PS\0";
pub const FORMAT_VERSION: u32 = 1;
/// Version of the transition model; bump it whenever the model's semantics change so cached
/// tables are rebuilt (2: collisions swept along each step; 3: stopping points as nodes;
/// 4: a node with the ego's front just on the junction; 5: the pedestrians' kerb decision
/// of the paper, `behavior::kerb_wait`; 6: a vehicle whose box is over a crossing's walking
/// area holds its kerb pedestrians, and the ego's first such position is a node; 7: that
/// position is an edge, with a node 1 cm short of it too; 8: the ego moves one Euler step
/// per simulation step within the model step, as in the worlds; the
/// pedestrian registration thresholds as nodes are `Resolution::registration_nodes`, part of
/// the key; 9: the speed a standing ego reaches in one model step is a speed node; 10: a
/// vehicle holds a crossing's kerb pedestrians until its box is off their walking area, and
/// the ego's position where it releases them is an edge; 11: the cars move one Euler
/// step per simulation step within the model step, as the ego does since version 8; 12: a
/// car on the ego's exit lane stays in the model until it leaves the worlds, past the
/// farthest the ego's front reaches before its goal, `Map::car_exit_s`).
pub const MODEL_VERSION: u32 = 12;
const SCALE: f64 = 65535.0;

/// Rounds down, so stored values stay lower bounds.
pub fn quantize(p: f64) -> u16 {
    (p.clamp(0.0, 1.0) * SCALE).floor() as u16
}

pub fn dequantize(q: u16) -> f64 {
    f64::from(q) / SCALE
}

/// Everything a table depends on; a table is only used where all of it matches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableMeta {
    pub format_version: u32,
    pub model_version: u32,
    pub checker: CheckerParams,
    pub params: Params,
    /// FNV-1a of the network and route files' bytes.
    pub map_hash: String,
    pub states: usize,
    /// How it was built (not part of the identity).
    pub stats: Option<SolveStats>,
}

impl TableMeta {
    pub fn new(
        map: &Map,
        params: &Params,
        checker: &CheckerParams,
        grid: &Grid,
        stats: Option<SolveStats>,
    ) -> Result<Self> {
        Ok(TableMeta {
            format_version: FORMAT_VERSION,
            model_version: MODEL_VERSION,
            checker: *checker,
            params: *params,
            map_hash: map_hash(map)?,
            states: grid.n_states(),
            stats,
        })
    }

    /// A short identity for cache file names.
    pub fn key(&self) -> String {
        let id = serde_json::to_string(&(
            self.model_version,
            &self.checker,
            &self.params,
            &self.map_hash,
            self.states,
        ))
        .unwrap_or_default();
        format!("{:016x}", fnv1a(id.as_bytes()))
    }

    fn mismatch(&self, expected: &TableMeta) -> Option<String> {
        if self.format_version != expected.format_version {
            return Some(format!(
                "format version {} (expected {})",
                self.format_version, expected.format_version
            ));
        }
        if self.model_version != expected.model_version {
            return Some(format!(
                "it was built by model version {} (this build: {})",
                self.model_version, expected.model_version
            ));
        }
        if self.map_hash != expected.map_hash {
            return Some("it was built for another network or route file".into());
        }
        if self.checker != expected.checker {
            return Some(format!(
                "it was built with other checker parameters ({:?}; expected {:?})",
                self.checker, expected.checker
            ));
        }
        if self.params != expected.params {
            return Some("it was built with other behaviour parameters".into());
        }
        if self.states != expected.states {
            return Some(format!(
                "it has {} states (expected {})",
                self.states, expected.states
            ));
        }
        None
    }
}

pub fn map_hash(map: &Map) -> Result<String> {
    Ok(format!("{:016x}", map.source_hash))
}

pub struct PsTable {
    pub meta: TableMeta,
    pub grid: Grid,
    q: Vec<u16>,
}

impl PsTable {
    pub fn new(meta: TableMeta, grid: Grid, q: Vec<u16>) -> Result<Self> {
        if q.len() != grid.n_states() * 4 || meta.states != grid.n_states() {
            return Err(Error::Other(format!(
                "table has {} values for {} states",
                q.len(),
                grid.n_states()
            )));
        }
        Ok(PsTable { meta, grid, q })
    }

    pub fn row(&self, state: usize) -> &[u16] {
        &self.q[4 * state..4 * state + 4]
    }

    pub fn values(&self) -> &[u16] {
        &self.q
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let werr = |e| Error::Write {
            path: path.to_path_buf(),
            source: e,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(werr)?;
        }
        let header = serde_json::to_vec(&self.meta).map_err(|e| Error::Other(e.to_string()))?;
        let mut data = Vec::with_capacity(self.q.len() * 2);
        for v in &self.q {
            data.extend_from_slice(&v.to_le_bytes());
        }
        let tmp = path.with_extension("tmp");
        {
            let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp).map_err(werr)?);
            f.write_all(MAGIC).map_err(werr)?;
            f.write_all(&FORMAT_VERSION.to_le_bytes()).map_err(werr)?;
            f.write_all(&(header.len() as u64).to_le_bytes())
                .map_err(werr)?;
            f.write_all(&header).map_err(werr)?;
            f.write_all(&(self.q.len() as u64).to_le_bytes())
                .map_err(werr)?;
            f.write_all(&data).map_err(werr)?;
            f.write_all(&fnv1a(&data).to_le_bytes()).map_err(werr)?;
            f.into_inner()
                .map_err(|e| werr(e.into_error()))?
                .sync_all()
                .map_err(werr)?;
        }
        std::fs::rename(&tmp, path).map_err(werr)
    }

    /// Loads a table and checks that it was built for `expected`'s parameters and network.
    pub fn load(path: &Path, map: &Map, expected: &TableMeta) -> Result<Self> {
        let bad = |msg: String| {
            Error::Other(format!(
                "P_S table {}: {msg}; rebuild it with `safeturn check`",
                path.display()
            ))
        };
        let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut bytes = Vec::new();
        f.read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
        let mut pos = 0usize;
        let mut take = |n: usize| -> Result<&[u8]> {
            let s = bytes
                .get(pos..pos + n)
                .ok_or_else(|| bad("truncated".into()))?;
            pos += n;
            Ok(s)
        };
        if take(12)? != MAGIC {
            return Err(bad("not a safeturn P_S table".into()));
        }
        let version = u32::from_le_bytes(take(4)?.try_into().unwrap());
        if version != FORMAT_VERSION {
            return Err(bad(format!(
                "format version {version}, this build reads {FORMAT_VERSION}"
            )));
        }
        let hlen = u64::from_le_bytes(take(8)?.try_into().unwrap()) as usize;
        if hlen > 1 << 20 {
            return Err(bad("corrupt header length".into()));
        }
        let meta: TableMeta = serde_json::from_slice(take(hlen)?)
            .map_err(|e| bad(format!("corrupt header ({e})")))?;
        if let Some(why) = meta.mismatch(expected) {
            return Err(bad(format!("it does not match this configuration: {why}")));
        }
        let n = u64::from_le_bytes(take(8)?.try_into().unwrap()) as usize;
        if n != meta.states * 4 {
            return Err(bad("value count does not match the header".into()));
        }
        let data = take(2 * n)?;
        let q: Vec<u16> = data
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect();
        let sum = fnv1a(data);
        let stored = u64::from_le_bytes(take(8)?.try_into().unwrap());
        if sum != stored {
            return Err(bad("checksum mismatch (corrupt file)".into()));
        }
        if pos != bytes.len() {
            return Err(bad("trailing bytes".into()));
        }
        let grid = Grid::new(map, &meta.checker, &meta.params);
        PsTable::new(meta, grid, q)
    }

    /// The table for this configuration: loaded from `dir` if cached there, else built and saved.
    pub fn load_or_build(
        dir: &Path,
        map: &Map,
        params: &Params,
        checker: &CheckerParams,
        show: bool,
    ) -> Result<(Self, bool)> {
        let grid = Grid::new(map, checker, params);
        let expected = TableMeta::new(map, params, checker, &grid, None)?;
        let path = dir.join(format!("ps-{}.bin", expected.key()));
        if path.exists() {
            return Ok((Self::load(&path, map, &expected)?, true));
        }
        let (table, _) = super::build_table(map, params, checker, show)?;
        table.save(&path)?;
        Ok((table, false))
    }

    pub fn cache_path(
        dir: &Path,
        map: &Map,
        params: &Params,
        checker: &CheckerParams,
    ) -> Result<std::path::PathBuf> {
        let grid = Grid::new(map, checker, params);
        let expected = TableMeta::new(map, params, checker, &grid, None)?;
        Ok(dir.join(format!("ps-{}.bin", expected.key())))
    }
}
