"""Steps per second through Python: safeturn's mirror environment (single and vectorized)
against highway-env's intersection-v0, measured in the same run.

highway-env is not a project dependency: install it into a throwaway venv and pass its
interpreter, e.g.

    python3 -m venv /tmp/hwenv && /tmp/hwenv/bin/pip install highway-env==1.12.2
    .venv/bin/python python/bench/bench.py --highway-python /tmp/hwenv/bin/python

One step is one env.step() call: for safeturn one decision held 0.5 s (5 simulation steps of
0.1 s, sensor, belief and the shield's P_S at every decision); for intersection-v0 (default
config) one action at 1 Hz over 15 simulation steps. Both figures are printed, and the
simulated seconds per wall-clock second as well, since the steps differ in length.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time


def bench_highway(seconds: float, seed: int) -> dict:
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the environments)

    env = gym.make("intersection-v0")
    cfg = env.unwrapped.config
    env.reset(seed=seed)
    env.action_space.seed(seed)
    steps = episodes = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        steps += 1
        if term or trunc:
            env.reset()
            episodes += 1
    wall = time.perf_counter() - t0
    return {
        "steps_per_s": steps / wall,
        "steps": steps,
        "episodes": episodes,
        "sim_s_per_step": 1.0 / cfg["policy_frequency"],
        "sim_hz": cfg["simulation_frequency"],
    }


def bench_safeturn(scenario: str, seconds: float, num_envs: int, seed: int, threads: int | None) -> dict:
    import numpy as np

    import safeturn

    env = safeturn.IntersectionEnv(scenario=scenario)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    steps = episodes = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a = int(rng.choice(np.flatnonzero(info["action_mask"])))
        _, _, term, trunc, info = env.step(a)
        steps += 1
        if term or trunc:
            _, info = env.reset()
            episodes += 1
    single = steps / (time.perf_counter() - t0)

    venv = safeturn.VectorIntersectionEnv(num_envs, scenario=scenario, threads=threads)
    _, infos = venv.reset(seed=seed)
    calls = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        masks = infos["action_mask"].astype(bool)
        # A random allowed action per environment.
        u = rng.random(masks.shape) * masks
        _, _, _, _, infos = venv.step(u.argmax(axis=1))
        calls += 1
    wall = time.perf_counter() - t0
    return {
        "single_steps_per_s": single,
        "single_episodes": episodes,
        "vector_steps_per_s": calls * num_envs / wall,
        "vector_calls_per_s": calls / wall,
        "num_envs": num_envs,
        "sim_s_per_step": 0.1 * env.decision_steps,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="e")
    ap.add_argument("--seconds", type=float, default=10.0, help="per measurement")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--threads", type=int, default=None, help="rayon threads of the vector env (default: all cores)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--highway-python", help="interpreter with highway-env installed")
    ap.add_argument("--only-highway", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()

    if args.only_highway:
        print(json.dumps(bench_highway(args.seconds, args.seed)))
        return

    hw = None
    if args.highway_python:
        out = subprocess.run(
            [args.highway_python, __file__, "--only-highway", "--seconds", str(args.seconds), "--seed", str(args.seed)],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        hw = json.loads(out.stdout.strip().splitlines()[-1])
    st = bench_safeturn(args.scenario, args.seconds, args.num_envs, args.seed, args.threads)

    print(f"safeturn scenario {args.scenario}, mirror, random allowed actions, {args.seconds:.0f} s per measurement")
    print(f"  single     {st['single_steps_per_s']:10.0f} steps/s  ({st['single_steps_per_s'] * st['sim_s_per_step']:9.0f} simulated s/s)")
    print(
        f"  vectorized {st['vector_steps_per_s']:10.0f} steps/s  ({st['vector_steps_per_s'] * st['sim_s_per_step']:9.0f} simulated s/s;"
        f" {args.num_envs} envs, {st['vector_calls_per_s']:.0f} calls/s)"
    )
    if hw:
        print(f"highway-env intersection-v0, random actions")
        print(f"  single     {hw['steps_per_s']:10.1f} steps/s  ({hw['steps_per_s'] * hw['sim_s_per_step']:9.1f} simulated s/s)")
        print("ratios (safeturn / highway-env)")
        print(f"  single     {st['single_steps_per_s'] / hw['steps_per_s']:8.0f}x steps/s  {st['single_steps_per_s'] * st['sim_s_per_step'] / (hw['steps_per_s'] * hw['sim_s_per_step']):8.0f}x simulated time")
        print(f"  vectorized {st['vector_steps_per_s'] / hw['steps_per_s']:8.0f}x steps/s  {st['vector_steps_per_s'] * st['sim_s_per_step'] / (hw['steps_per_s'] * hw['sim_s_per_step']):8.0f}x simulated time")
    print(json.dumps({"safeturn": st, "highway_env": hw}))


if __name__ == "__main__":
    sys.exit(main())
