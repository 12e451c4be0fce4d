"""Issue 14's sharded grids: 3 shards through a local Ray instance (scripts/ray_grid.py), merged,
equal the unsharded run, on the mirror and on SUMO; a second run resumes (skips every shard)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("SAFETURN_BIN", ROOT / "target" / "release" / "safeturn"))
DRIVER = ROOT / "scripts" / "ray_grid.py"

pytest.importorskip("ray", reason="scripts/setup-ray.sh installs the pinned Ray")


def records(path):
    recs = json.loads(Path(path).read_text())
    for r in recs:
        r.pop("wall_s")
    return recs


def lines(path):
    return Path(path).read_text().splitlines()


@pytest.mark.parametrize(
    "world,eval_args",
    [
        ("mirror", ["--scenario", "a,e", "--policy", "safe-rl,rule-based", "--episodes", "90"]),
        ("sumo", ["--scenario", "e", "--policy", "rule-based", "--episodes", "6", "--workers", "1"]),
    ],
)
def test_three_ray_shards_equal_the_whole_run(tmp_path, world, eval_args):
    args = ["--world", world, *eval_args, "--seed", "11"]
    whole = tmp_path / "whole.json"
    subprocess.run([str(BIN), "eval", *args, "--out", str(whole)], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL)
    grid = tmp_path / "grid.json"
    env = dict(os.environ, RAY_AUTH_MODE="disabled")
    cmd = [sys.executable, str(DRIVER), "--shards", "3", "--workers", "2", "--binary", str(BIN),
           "--out", str(grid), "--", *args]
    run = subprocess.run(cmd, check=True, cwd=ROOT, env=env, capture_output=True, text=True)
    assert run.stdout.count("done in") == 3, run.stdout
    assert records(grid) == records(whole)
    got, want = lines(grid.with_suffix("").as_posix() + ".episodes.jsonl"), lines(
        whole.with_suffix("").as_posix() + ".episodes.jsonl")
    if world == "mirror":
        assert got == want  # the same lines in the same order
    else:
        assert sorted(got) == sorted(want)  # SUMO writes episodes as its workers finish them
    again = subprocess.run(cmd, check=True, cwd=ROOT, env=env, capture_output=True, text=True)
    assert "3 of 3 shards already on disk" in again.stdout, again.stdout
    assert records(grid) == records(whole)
