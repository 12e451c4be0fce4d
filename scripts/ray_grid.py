#!/usr/bin/env python3
"""Fans the shards of one `safeturn eval` grid out as Ray tasks and merges them as they arrive.

Each task runs the release binary on one shard (`safeturn eval ... --shard K/N --out
DIR/shard-K-of-N.json`); the driver merges the finished shards with `safeturn table --out` after
each one lands, so OUT.json always holds the merged part of the grid that is done. Resumable: a
shard whose `.done` marker exists is skipped. Runs on a local Ray instance by default
(`--address` for a cluster). See docs/grids.md for how the binary,
`nets/`, `models/` and `cache/` reach the workers.

  .venv/bin/python scripts/ray_grid.py --shards 6 --out results/grid.json -- \
      --world mirror --scenario all --policy safe-rl,rl --episodes 10000 --seed 1
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    if "--" in argv:
        i = argv.index("--")
        ours, eval_args = argv[:i], argv[i + 1 :]
    else:
        ours, eval_args = argv, []
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shards", type=int, required=True, help="number of shards N")
    p.add_argument("--out", type=Path, required=True, help="merged evaluation file OUT.json")
    p.add_argument(
        "--binary",
        type=Path,
        default=ROOT / "target" / "release" / "safeturn",
        help="the release binary every worker runs (default: target/release/safeturn)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (default: start a local Ray instance)",
    )
    p.add_argument("--workers", type=int, default=None, help="local Ray: number of CPUs (default: all)")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="threads (and Ray CPUs) per shard task (default 1)",
    )
    p.add_argument(
        "--working-dir",
        action="store_true",
        help="ship the project (binary, nets/, models/, cache/, sumo/) to the workers with Ray's "
        "runtime_env working_dir instead of assuming a shared file system",
    )
    args = p.parse_args(ours)
    if args.shards < 1:
        p.error("--shards must be at least 1")
    if not eval_args:
        p.error("give the eval arguments after --, e.g. -- --world mirror --scenario all ...")
    for bad in ("--out", "--shard"):
        if bad in eval_args:
            p.error(f"{bad} is set by the driver; leave it out of the eval arguments")
    return args, eval_args


def shard_dir(out: Path) -> Path:
    return out.with_name(out.stem + ".shards")


def shard_out(out: Path, k: int, n: int) -> Path:
    return shard_dir(out) / f"shard-{k}-of-{n}.json"


def episodes_of(shard_json: Path) -> Path:
    """The episodes file `safeturn eval --out X.json` writes beside X.json."""
    return shard_json.with_name(shard_json.stem + ".episodes.jsonl")


def merge(binary: Path, out: Path, done: list[Path], n: int) -> None:
    """Merges the finished shards into OUT.json and OUT.episodes.jsonl with safeturn table
    (with --partial while shards are missing)."""
    cmd = [str(binary), "table", *map(str, sorted(done)), "--out", str(out)]
    if len(done) < n:
        cmd.append("--partial")
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)


def main(argv: list[str]) -> int:
    args, eval_args = parse_args(argv)
    import ray  # the project's venv pins it (scripts/setup-ray.sh)

    binary = args.binary.resolve()
    if not binary.exists():
        print(f"error: {binary} not found; build it with cargo build --release", file=sys.stderr)
        return 2
    out = args.out.resolve()
    sdir = shard_dir(out)
    sdir.mkdir(parents=True, exist_ok=True)
    n = args.shards

    runtime_env = None
    if args.working_dir:
        runtime_env = {
            "working_dir": str(ROOT),
            "excludes": ["target/", ".venv/", ".git/", "results/", "docs/", "/*.shards/"],
        }
    init = {"address": args.address, "include_dashboard": False, "log_to_driver": False}
    if args.address is None and args.workers is not None:
        init["num_cpus"] = args.workers
    if runtime_env:
        init["runtime_env"] = runtime_env
    ray.init(**init)

    @ray.remote(num_cpus=args.threads)
    def run_shard(k: int) -> tuple[int, float, str, dict | None]:
        # Without a shared file system the shard is written in the task's working directory
        # and its files travel back with the result.
        cwd = os.getcwd() if args.working_dir else str(ROOT)
        target = Path(cwd, "shards", shard_out(out, k, n).name) if args.working_dir else shard_out(out, k, n)
        cmd = [
            str(binary),
            "eval",
            *eval_args,
            "--threads",
            str(args.threads),
            "--shard",
            f"{k}/{n}",
            "--out",
            str(target),
        ]
        t0 = time.time()
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
        if r.returncode != 0:
            raise RuntimeError(f"shard {k}/{n} failed ({r.returncode}):\n{r.stderr[-4000:]}")
        files = None
        if args.working_dir:
            files = {p.name: p.read_bytes() for p in (target, episodes_of(target))}
        return k, time.time() - t0, os.uname().nodename, files

    done = [shard_out(out, k, n) for k in range(1, n + 1) if shard_out(out, k, n).with_suffix(".done").exists()]
    todo = [k for k in range(1, n + 1) if shard_out(out, k, n) not in done]
    if done:
        print(f"{len(done)} of {n} shards already on disk: skipped")
    t0 = time.time()
    pending = [run_shard.remote(k) for k in todo]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        k, secs, node, files = ray.get(ready[0])
        for name, data in (files or {}).items():
            tmp = sdir / (name + ".tmp")
            tmp.write_bytes(data)
            tmp.replace(sdir / name)
        marker = shard_out(out, k, n).with_suffix(".done")
        marker.write_text(json.dumps({"shard": f"{k}/{n}", "seconds": secs, "node": node}) + "\n")
        done.append(shard_out(out, k, n))
        merge(binary, out, done, n)
        print(f"shard {k}/{n} done in {secs:.1f} s on {node}; merged {len(done)}/{n} into {out}", flush=True)
    if not todo:
        merge(binary, out, done, n)
    print(f"grid of {n} shards complete in {time.time() - t0:.1f} s: {out}")
    ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
