//! Shards of an evaluation (`eval --shard K/N`) and their merge (`table --out`).
//!
//! Shard K of N runs the contiguous block of episode indices `[E·(K−1)/N, E·K/N)` of each
//! (scenario, policy, updater) cell, with the per-episode seeds of the whole run, so the union
//! of the shards is the whole run. Its records carry a [`ShardTag`]. [`merge`] groups the
//! shard records of each cell, checks that every shard is there exactly once and that each
//! shard's episodes file holds exactly its block, and recomputes the cell's record from the
//! episodes: it equals the whole run's record (wall time aside, which is the shards' sum).

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::EvalRecord;
use super::episodes::{self, AnyRecord, EpisodeRecord, SumoEvalRecord};
use crate::error::{Error, Result};

/// Shard `index` (1-based) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Default for Shard {
    fn default() -> Self {
        Shard::WHOLE
    }
}

impl Shard {
    /// The whole run (shard 1 of 1).
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// Parses `K/N` with 1 ≤ K ≤ N.
    pub fn parse(spec: &str) -> Result<Shard> {
        let bad = || {
            Error::InvalidArgument(format!(
                "--shard '{spec}': expected K/N with 1 <= K <= N, e.g. --shard 2/8"
            ))
        };
        let (k, n) = spec.split_once('/').ok_or_else(bad)?;
        let (index, count): (u64, u64) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// Every shard must get at least one episode of each cell.
    pub fn check(self, episodes: u64) -> Result<()> {
        if episodes == 0 {
            return Err(Error::InvalidArgument(
                "--episodes must be at least 1".into(),
            ));
        }
        if episodes < self.count {
            return Err(Error::InvalidArgument(format!(
                "--shard {self}: {episodes} episodes per cell cannot be split into {} shards (use at most {episodes})",
                self.count
            )));
        }
        Ok(())
    }

    pub fn is_whole(self) -> bool {
        self.count == 1
    }

    /// The episode indices of this shard in a run of `episodes` per cell.
    pub fn range(self, episodes: u64) -> Range<u64> {
        let at = |k: u64| (u128::from(episodes) * u128::from(k) / u128::from(self.count)) as u64;
        at(self.index - 1)..at(self.index)
    }

    /// The tag its records carry (none for the whole run, whose output stays as before).
    pub fn tag(self, episodes: u64) -> Option<ShardTag> {
        (!self.is_whole()).then(|| ShardTag {
            shards: vec![self.index],
            count: self.count,
            episodes_total: episodes,
        })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Which shards of a run a record covers.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardTag {
    /// The shards (1-based) whose episodes the record counts: one for a shard's own record,
    /// several for a partial merge.
    pub shards: Vec<u64>,
    /// N, the number of shards of the run.
    pub count: u64,
    /// Episodes per cell of the whole run.
    pub episodes_total: u64,
}

/// An evaluation file's records and where they came from.
#[derive(Debug, Clone)]
pub struct EvalFile {
    pub path: PathBuf,
    pub records: Vec<AnyRecord>,
}

/// Reads an evaluation file (`eval --out`, mirror or SUMO) keeping every field.
pub fn read_file(path: &Path) -> Result<EvalFile> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let records: Vec<AnyRecord> = serde_json::from_str(&text).map_err(|e| {
        Error::InvalidArgument(format!(
            "{} is not an evaluation file (a JSON array written by safeturn eval --out): {e}",
            path.display()
        ))
    })?;
    Ok(EvalFile {
        path: path.to_path_buf(),
        records,
    })
}

/// The merged records, in the order their cells first appear, and every cell's episode lines
/// (sorted by episode index) for the merged episodes file.
#[derive(Debug, Clone, Default)]
pub struct Merged {
    pub records: Vec<AnyRecord>,
    pub episodes: Vec<EpisodeRecord>,
    /// Cells whose episodes file was not found (their records are kept, without episodes).
    pub missing_episodes: Vec<String>,
}

type CellKey = (String, String, String, String, u64);

fn key(r: &EvalRecord) -> CellKey {
    (
        r.world.clone(),
        r.scenario.clone(),
        r.policy.clone(),
        r.updater.clone(),
        r.seed,
    )
}

fn cell_name(k: &CellKey) -> String {
    format!(
        "(world {}, scenario {}, policy {}, updater {}, seed {})",
        k.0, k.1, k.2, k.3, k.4
    )
}

fn line_key(l: &EpisodeRecord) -> CellKey {
    (
        l.world.clone(),
        l.scenario.clone(),
        l.policy.clone(),
        l.updater.clone(),
        l.seed,
    )
}

/// The episodes files of the evaluation files, each read once and split by cell.
struct CellLines<'a> {
    files: &'a [EvalFile],
    /// Per file: its lines by cell, or `None` when it has no episodes file.
    read: BTreeMap<usize, Option<BTreeMap<CellKey, Vec<EpisodeRecord>>>>,
}

impl<'a> CellLines<'a> {
    fn new(files: &'a [EvalFile]) -> Self {
        CellLines {
            files,
            read: BTreeMap::new(),
        }
    }

    /// The lines of cell `k` in file `fi` (taken: each is asked for once), `None` when that
    /// file has no episodes file.
    fn take(&mut self, fi: usize, k: &CellKey) -> Result<Option<Vec<EpisodeRecord>>> {
        if !self.read.contains_key(&fi) {
            let p = episodes::episodes_path(&self.files[fi].path);
            let by_cell = if p.exists() {
                let mut m: BTreeMap<CellKey, Vec<EpisodeRecord>> = BTreeMap::new();
                for l in episodes::read_lines(&p)? {
                    m.entry(line_key(&l)).or_default().push(l);
                }
                Some(m)
            } else {
                None
            };
            self.read.insert(fi, by_cell);
        }
        Ok(self
            .read
            .get_mut(&fi)
            .and_then(Option::as_mut)
            .map(|m| m.remove(k).unwrap_or_default()))
    }
}

/// Merges evaluation files: records without a shard tag pass through unchanged; the shard
/// records of each cell become one record recomputed from their episodes files. A missing
/// shard is an error unless `partial` (the record then counts the shards present and keeps a
/// tag listing them); a duplicated shard or cell, a shard whose episodes do not cover its
/// block exactly, or shards of different runs are always errors.
pub fn merge(files: &[EvalFile], partial: bool) -> Result<Merged> {
    // Cells in order of first appearance, each with its (file index, record) entries.
    let mut order: Vec<CellKey> = Vec::new();
    let mut cells: BTreeMap<CellKey, Vec<(usize, &AnyRecord)>> = BTreeMap::new();
    for (fi, f) in files.iter().enumerate() {
        for r in &f.records {
            let k = key(r.record());
            if !cells.contains_key(&k) {
                order.push(k.clone());
            }
            cells.entry(k).or_default().push((fi, r));
        }
    }
    let mut lines = CellLines::new(files);
    let mut out = Merged::default();
    for k in &order {
        let entries = &cells[k];
        let sharded: Vec<_> = entries
            .iter()
            .filter(|(_, r)| r.record().shard.is_some())
            .collect();
        if sharded.is_empty() {
            if entries.len() > 1 {
                return Err(Error::InvalidArgument(format!(
                    "cell {} appears in both {} and {}: give each cell once",
                    cell_name(k),
                    files[entries[0].0].path.display(),
                    files[entries[1].0].path.display()
                )));
            }
            let (fi, r) = entries[0];
            out.records.push(r.clone());
            match lines.take(fi, k)? {
                Some(mut mine) => {
                    mine.sort_by_key(|l| l.episode);
                    out.episodes.extend(mine);
                }
                None => out.missing_episodes.push(cell_name(k)),
            }
            continue;
        }
        if sharded.len() != entries.len() {
            return Err(Error::InvalidArgument(format!(
                "cell {} has both a whole-run record and shard records: merge shards of one run only",
                cell_name(k)
            )));
        }
        out.records.push(merge_cell(
            k,
            &sharded,
            files,
            &mut lines,
            partial,
            &mut out.episodes,
        )?);
    }
    Ok(out)
}

fn merge_cell(
    k: &CellKey,
    entries: &[&(usize, &AnyRecord)],
    files: &[EvalFile],
    cell_lines: &mut CellLines<'_>,
    partial: bool,
    episodes_out: &mut Vec<EpisodeRecord>,
) -> Result<AnyRecord> {
    let first = entries[0].1.record();
    let tag0 = first.shard.clone().expect("sharded");
    let (count, total) = (tag0.count, tag0.episodes_total);
    let mut seen: BTreeMap<u64, &Path> = BTreeMap::new();
    let mut lines: Vec<EpisodeRecord> = Vec::new();
    let mut wall = 0.0;
    for &&(fi, r) in entries {
        let rec = r.record();
        let tag = rec.shard.as_ref().expect("sharded");
        if tag.count != count || tag.episodes_total != total {
            return Err(Error::InvalidArgument(format!(
                "cell {}: {} is from a run of {} shards × {} episodes, {} from one of {} × {}: merge shards of one run only",
                cell_name(k),
                files[fi].path.display(),
                tag.count,
                tag.episodes_total,
                files[entries[0].0].path.display(),
                count,
                total
            )));
        }
        let Some(mine) = cell_lines.take(fi, k)? else {
            return Err(Error::InvalidArgument(format!(
                "cell {}: {} has no episodes file {} (the merge recomputes the rates from it)",
                cell_name(k),
                files[fi].path.display(),
                episodes::episodes_path(&files[fi].path).display()
            )));
        };
        for &s in &tag.shards {
            if let Some(other) = seen.insert(s, &files[fi].path) {
                return Err(Error::InvalidArgument(format!(
                    "cell {}: shard {s}/{count} is in both {} and {}",
                    cell_name(k),
                    other.display(),
                    files[fi].path.display()
                )));
            }
        }
        // The record's episodes must be exactly its shards' blocks, each index once.
        let mut want: Vec<u64> = tag
            .shards
            .iter()
            .flat_map(|&s| Shard { index: s, count }.range(total))
            .collect();
        want.sort_unstable();
        let mut got: Vec<u64> = mine.iter().map(|l| l.episode).collect();
        got.sort_unstable();
        if got != want {
            let (n_want, n_got) = (want.len(), got.len());
            let missing = want
                .iter()
                .filter(|e| got.binary_search(e).is_err())
                .count();
            return Err(Error::InvalidArgument(format!(
                "cell {}: {} should hold episodes of shards {:?} ({n_want} lines) but holds {n_got} ({missing} missing, the rest duplicated or foreign); rerun that shard",
                cell_name(k),
                episodes::episodes_path(&files[fi].path).display(),
                tag.shards
            )));
        }
        wall += rec.wall_s;
        lines.extend(mine);
    }
    let missing: Vec<u64> = (1..=count).filter(|s| !seen.contains_key(s)).collect();
    if !missing.is_empty() && !partial {
        return Err(Error::InvalidArgument(format!(
            "cell {}: shards {} of {count} are missing (give every shard's file, or --partial)",
            cell_name(k),
            missing
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    lines.sort_by_key(|l| l.episode);
    let (summary, failed, disagreements) = episodes::summarize_lines(&lines);
    let mut rec = EvalRecord::new(
        &first.scenario,
        &first.policy,
        &first.updater,
        &first.world,
        lines.len() as u64,
        first.seed,
        &summary,
        wall,
    );
    if !missing.is_empty() {
        rec.shard = Some(ShardTag {
            shards: seen.keys().copied().collect(),
            count,
            episodes_total: total,
        });
    }
    episodes_out.extend(lines);
    Ok(match entries[0].1 {
        AnyRecord::Sumo(_) => AnyRecord::Sumo(SumoEvalRecord {
            record: rec,
            failed,
            collision_disagreements: disagreements,
        }),
        AnyRecord::Mirror(_) => AnyRecord::Mirror(rec),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_episodes() {
        for n in 1..=7u64 {
            for e in [0u64, 1, 5, 10, 1000, 1001] {
                let mut all: Vec<u64> = Vec::new();
                for k in 1..=n {
                    all.extend(Shard { index: k, count: n }.range(e));
                }
                assert_eq!(all, (0..e).collect::<Vec<_>>(), "n {n} e {e}");
            }
        }
    }

    #[test]
    fn shard_specs_are_checked() {
        assert_eq!(Shard::parse("2/8").unwrap(), Shard { index: 2, count: 8 });
        for bad in ["0/3", "4/3", "3", "a/b", "1/0", ""] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains("K/N"), "{bad}: {e}");
        }
        assert!(Shard::WHOLE.tag(10).is_none());
    }
}
