//! Shared helpers of the command-line tests: run the binary, capture its output.

use std::path::Path;
use std::process::Command;

/// Runs the `safeturn` binary with `args`: (success, stdout, stderr).
#[allow(dead_code)]
pub fn safeturn(args: &[&str]) -> (bool, String, String) {
    let (code, stdout, stderr) = safeturn_in(None, args);
    (code == Some(0), stdout, stderr)
}

/// Runs the `safeturn` binary with `args` in the working directory `cwd` (this process's
/// if `None`): (exit code, stdout, stderr).
pub fn safeturn_in(cwd: Option<&Path>, args: &[&str]) -> (Option<i32>, String, String) {
    run(cwd, &[], args)
}

/// Runs the `safeturn` binary with `args` and extra environment variables `envs` in `cwd`:
/// (exit code, stdout, stderr).
#[allow(dead_code)]
pub fn run(
    cwd: Option<&Path>,
    envs: &[(&str, &str)],
    args: &[&str],
) -> (Option<i32>, String, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_safeturn"));
    cmd.args(args).envs(envs.iter().copied());
    if let Some(dir) = cwd {
        cmd.current_dir(dir);
    }
    let out = cmd.output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}
