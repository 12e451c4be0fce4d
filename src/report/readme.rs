//! The README's generated regions (`safeturn report --readme FILE`): every block between
//! `<!-- report:begin KIND ARGS -->` and `<!-- report:end -->` is rewritten from the files the
//! marker names, so the README's result tables are what `safeturn table` prints, never typed.
//!
//! Kinds:
//! - `table F [F…]`: `safeturn table F [F…]` (the records of the files, in order);
//! - `compare-worlds F [F…]`: the comparison that `safeturn table F… --compare-worlds` prints
//!   after the table;
//! - `calibration F.json`: the calibration rows as `safeturn check --validate` prints them,
//!   from the rows JSON that `--validate-plot STEM` writes beside its plot (`STEM.json`).
//!
//! Paths are relative to the working directory, as the other arguments of `safeturn report`.
//! Everything outside the regions is kept byte for byte.

use std::path::{Path, PathBuf};

use crate::checker::validate::{self, CalibrationRow};
use crate::error::{Error, Result};
use crate::eval::{self, EvalRecord};

const BEGIN: &str = "<!-- report:begin ";
const END: &str = "<!-- report:end -->";

/// What one region holds.
#[derive(Debug, Clone, PartialEq)]
enum Region {
    Table(Vec<PathBuf>),
    CompareWorlds(Vec<PathBuf>),
    Calibration(PathBuf),
}

fn parse_marker(file: &Path, line_no: usize, spec: &str) -> Result<Region> {
    let bad = |what: String| {
        Error::Other(format!(
            "{}:{line_no}: {what} (a region starts with `<!-- report:begin table F [F…] -->`, `compare-worlds F [F…]` or `calibration F.json`)",
            file.display()
        ))
    };
    let mut words = spec.split_whitespace();
    let kind = words.next().ok_or_else(|| bad("no kind".into()))?;
    let files: Vec<PathBuf> = words.map(PathBuf::from).collect();
    if files.is_empty() {
        return Err(bad(format!("`{kind}` names no file")));
    }
    match kind {
        "table" => Ok(Region::Table(files)),
        "compare-worlds" => Ok(Region::CompareWorlds(files)),
        "calibration" if files.len() == 1 => Ok(Region::Calibration(files[0].clone())),
        "calibration" => Err(bad("`calibration` names one rows file".into())),
        other => Err(bad(format!("unknown kind `{other}`"))),
    }
}

fn records(files: &[PathBuf]) -> Result<Vec<EvalRecord>> {
    let mut out = Vec::new();
    for f in files {
        out.extend(eval::read_records(f)?);
    }
    Ok(out)
}

fn calibration_rows(path: &Path) -> Result<Vec<CalibrationRow>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| {
        Error::Other(format!(
            "{} is not a calibration rows file (what `safeturn check --validate N --validate-plot STEM` writes to STEM.json): {e}",
            path.display()
        ))
    })
}

/// The text of a region, a fenced block.
fn render(region: &Region) -> Result<String> {
    let body = match region {
        Region::Table(f) => eval::format_table(&records(f)?),
        Region::CompareWorlds(f) => eval::format_world_comparison(&records(f)?),
        Region::Calibration(f) => validate::format_rows(&calibration_rows(f)?),
    };
    Ok(format!("```\n{body}```\n"))
}

/// `text` (the README, read from `file`) with every region rewritten; an error for a marker
/// without its end, an end without its marker, a bad marker, or no region at all.
pub fn rewrite(text: &str, file: &Path) -> Result<String> {
    let mut out = String::new();
    let mut open: Option<(usize, Region)> = None;
    let mut regions = 0;
    for (i, line) in text.split_inclusive('\n').enumerate() {
        let n = i + 1;
        let trimmed = line.trim();
        if let Some(spec) = trimmed.strip_prefix(BEGIN) {
            if let Some((at, _)) = &open {
                return Err(Error::Other(format!(
                    "{}:{n}: a region begins inside the region of line {at}; close it with `{END}`",
                    file.display()
                )));
            }
            let spec = spec.strip_suffix("-->").ok_or_else(|| {
                Error::Other(format!(
                    "{}:{n}: the marker does not end with `-->` on its line",
                    file.display()
                ))
            })?;
            open = Some((n, parse_marker(file, n, spec)?));
            out.push_str(line);
        } else if trimmed == END {
            let Some((_, region)) = open.take() else {
                return Err(Error::Other(format!(
                    "{}:{n}: `{END}` without a `{BEGIN}… -->` before it",
                    file.display()
                )));
            };
            out.push_str(&render(&region)?);
            out.push_str(line);
            regions += 1;
        } else if open.is_none() {
            out.push_str(line);
        }
    }
    if let Some((at, _)) = open {
        return Err(Error::Other(format!(
            "{}:{at}: the region is not closed with `{END}`",
            file.display()
        )));
    }
    if regions == 0 {
        return Err(Error::Other(format!(
            "{}: no `{BEGIN}KIND FILES -->` … `{END}` region to write",
            file.display()
        )));
    }
    Ok(out)
}

/// Rewrites the regions of the README at `path` in place; whether it changed.
pub fn write(path: &Path) -> Result<bool> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let new = rewrite(&text, path)?;
    if new == text {
        return Ok(false);
    }
    crate::io::write_text(path, &new)?;
    Ok(true)
}
