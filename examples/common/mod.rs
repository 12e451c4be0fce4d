//! What the diagnostic examples share: the checker settings they read from the environment.

use safeturn::checker::{CheckerParams, Resolution};

/// The default checker settings at `RESOLUTION` (default `paper`), with `PED_BIRTH` as the
/// pedestrians' appearance probability per model step when set.
pub fn checker_from_env() -> safeturn::Result<CheckerParams> {
    let mut checker = CheckerParams {
        res: Resolution::parse(&std::env::var("RESOLUTION").unwrap_or_else(|_| "paper".into()))?,
        ..CheckerParams::default()
    };
    if let Some(p) = std::env::var("PED_BIRTH").ok().and_then(|v| v.parse().ok()) {
        checker.ped_birth = p;
    }
    Ok(checker)
}
