"""The Gymnasium environment: the env checker on both worlds, the command line's episodes,
the vector form, and errors as Python exceptions. Run by scripts/test.sh (CI) after cargo test,
which builds target/release/safeturn and the P_S table in cache/."""

import csv
import os
import re
import subprocess
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import safeturn

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("SAFETURN_BIN", ROOT / "target" / "release" / "safeturn"))


def test_check_env_mirror():
    for scenario in ["e", "b"]:
        env = safeturn.IntersectionEnv(scenario=scenario)
        check_env(env, skip_render_check=True)
        env.close()
    env = safeturn.IntersectionEnv(scenario="c", observation="canonical", updater="particle")
    check_env(env, skip_render_check=True)
    env.close()


def test_check_env_sumo():
    env = safeturn.IntersectionEnv(scenario="e", world="sumo")
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_make_spaces_and_info():
    env = gym.make("safeturn/Intersection-v0", scenario="e", updater="previous")
    assert env.action_space == gym.spaces.Discrete(4)
    assert env.observation_space.shape == (16, 12)
    assert safeturn.accelerations() == [-4.0, -2.0, 0.0, 2.0]
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (16, 12)
    assert info["action_mask"].dtype == np.int8 and info["action_mask"].shape == (4,)
    assert info["action_mask"].any()
    assert info["ps"].shape == (4,) and ((0 <= info["ps"]) & (info["ps"] <= 1)).all()
    assert info["episode_seed"] == safeturn.episode_seed(3, "e", 0)
    # The padding rows are the both-absent pair, which is row 0.
    assert (obs[-1] == obs[0]).all()
    outcomes = {}
    for episode in range(1, 11):
        obs, info = env.reset()
        assert info["episode"] == episode
        done = False
        while not done:
            assert env.observation_space.contains(obs)
            # The fastest allowed action.
            a = int(np.flatnonzero(info["action_mask"])[-1])
            obs, r, term, trunc, info = env.step(a)
            assert not info["mask_violated"]
            done = term or trunc
        outcomes[info["outcome"]] = outcomes.get(info["outcome"], 0) + 1
        assert r == {"goal": 1.0, "collision": -1.0, "timeout": 0.0}[info["outcome"]]
    assert sum(outcomes.values()) == 10 and "running" not in outcomes
    env.close()


def _cli_run(*args):
    if not BIN.exists():
        pytest.fail(f"{BIN} is missing: build it with cargo build --release (scripts/test.sh does)")
    out = subprocess.run([str(BIN), "run", *args], capture_output=True, text=True, check=True).stdout
    m = re.search(r": (goal|COLLISION|timeout) after (\d+) steps", out)
    assert m, out
    return m.group(1).lower(), int(m.group(2))


def _read_trace(path):
    """Per step: the ego row and the sorted car/pedestrian rows of the ground truth."""
    steps = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            if row["kind"] not in ("ego", "car", "pedestrian"):
                continue
            steps.setdefault(int(row["step"]), []).append(row)
    return steps


def _same_scene(rows, truth):
    want = sorted((r["kind"], int(r["id"]), float(r["x"]), float(r["y"]), float(r["speed"])) for r in rows)
    got = sorted((t["kind"], t["id"], t["x"], t["y"], t["speed"]) for t in truth)
    assert [w[:2] for w in want] == [g[:2] for g in got]
    for w, g in zip(want, got):
        assert abs(w[2] - g[2]) < 1.5e-3 and abs(w[3] - g[3]) < 1.5e-3 and abs(w[4] - g[4]) < 1.5e-3, (w, g)


@pytest.mark.parametrize(
    "world,scenario,policy,seed,episode,steps",
    [
        ("mirror", "e", "safe-rl", 5, 3, None),
        ("mirror", "e", "safe-rule-based", 2, 11, None),
        ("mirror", "b", "rule-based", 1, 7, 1),
        ("sumo", "e", "safe-rl", 1, 3, None),
    ],
)
def test_same_episode_as_safeturn_run(tmp_path, world, scenario, policy, seed, episode, steps):
    """Taking the reference policy's action replays `safeturn run --seed S --episode K`:
    the same ground truth at every decision step, the same outcome after the same steps."""
    trace = tmp_path / "trace.csv"
    outcome, n = _cli_run(
        "--world", world, "--scenario", scenario, "--policy", policy,
        "--seed", str(seed), "--episode", str(episode), "--trace", str(trace),
    )  # fmt: skip
    rows = _read_trace(trace)
    env = safeturn.IntersectionEnv(scenario=scenario, world=world, reference=policy, decision_steps=steps)
    try:
        obs, info = env.reset(seed=seed, options={"episode": episode})
        assert info["episode_seed"] == safeturn.episode_seed(seed, scenario, episode)
        checked = 0
        while True:
            _same_scene(rows[info["step"]], env.truth())
            checked += 1
            obs, r, term, trunc, info = env.step(info["reference_action"])
            if term or trunc:
                break
        assert (info["outcome"], info["step"]) == (outcome, n)
        _same_scene(rows[n], env.truth())
        assert checked == -(-n // env.decision_steps)  # every decision step compared
    finally:
        env.close()


def test_vector_env_matches_single_envs():
    n = 6
    venv = safeturn.VectorIntersectionEnv(n, scenario="e", seed=4)
    obs, infos = venv.reset(seed=4)
    assert obs.shape == (n, 16, 12) and infos["action_mask"].shape == (n, 4)
    assert list(infos["episode"]) == list(range(n))
    singles = [safeturn.IntersectionEnv(scenario="e") for _ in range(n)]
    for i, e in enumerate(singles):
        o, info = e.reset(seed=4, options={"episode": i})
        assert (o == obs[i]).all()
        assert (info["action_mask"] == infos["action_mask"][i]).all()
        assert (info["ps"] == infos["ps"][i]).all()
    rng = np.random.default_rng(0)
    pending = [False] * n
    ended = 0
    for _ in range(120):
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in infos["action_mask"]])
        obs, rew, term, trunc, infos = venv.step(actions)
        for i, e in enumerate(singles):
            if pending[i]:
                o, info = e.reset(options={"episode": int(infos["episode"][i])})
                assert infos["episode"][i] % n == i and rew[i] == 0.0
                pending[i] = False
            else:
                o, r, t, tr, info = e.step(int(actions[i]))
                assert (r, t, tr) == (rew[i], term[i], trunc[i])
                pending[i] = t or tr
                ended += t or tr
            assert (o == obs[i]).all()
            assert (info["action_mask"] == infos["action_mask"][i]).all()
    assert ended > 0
    venv.close()


def test_make_vec():
    venv = gym.make_vec("safeturn/Intersection-v0", num_envs=3, vectorization_mode="vector_entry_point", scenario="a")
    obs, infos = venv.reset(seed=1)
    assert obs.shape == (3, 16, 12)
    obs, rew, term, trunc, infos = venv.step(np.array([3, 3, 3]))
    assert rew.shape == (3,) and term.dtype == np.bool_
    venv.close()


def test_errors_are_python_exceptions(monkeypatch):
    with pytest.raises(ValueError, match="unknown scenario 'z'"):
        safeturn.IntersectionEnv(scenario="z")
    with pytest.raises(ValueError, match="unknown world"):
        safeturn.IntersectionEnv(world="carla")
    with pytest.raises(ValueError, match="unknown belief updater"):
        safeturn.IntersectionEnv(updater="kalman")
    with pytest.raises(ValueError, match="unknown policy"):
        safeturn.IntersectionEnv(reference="greedy")
    with pytest.raises(ValueError, match="decision_steps"):
        safeturn.IntersectionEnv(decision_steps=0)
    env = safeturn.IntersectionEnv(scenario="a")
    with pytest.raises(ValueError, match="reset"):
        env.step(0)
    env.reset(seed=1)
    for bad, exc in [(4, ValueError), (-1, ValueError), (1.5, TypeError), ("0", TypeError)]:
        with pytest.raises(exc):
            env.step(bad)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(3)
        done = term or trunc
    with pytest.raises(ValueError, match="over"):
        env.step(3)
    venv = safeturn.VectorIntersectionEnv(2, scenario="a")
    venv.reset(seed=1)
    with pytest.raises(ValueError):
        venv.step(np.array([0, 7]))
    with pytest.raises(ValueError):
        venv.step(np.array([0]))
    # SUMO missing: a clear RuntimeError with the install command.
    monkeypatch.setenv("SAFETURN_VENV", "/nonexistent-venv")
    with pytest.raises(RuntimeError, match="SUMO is not installed"):
        safeturn.IntersectionEnv(world="sumo")
    monkeypatch.undo()
    # After that failure a SUMO environment still opens.
    env = safeturn.IntersectionEnv(world="sumo", scenario="a")
    with pytest.raises(RuntimeError, match="already open"):
        safeturn.IntersectionEnv(world="sumo", scenario="a")
    env.reset(seed=1)
    env.step(2)
    env.close()
