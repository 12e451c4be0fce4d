"""safeturn: the T-intersection of the safeturn project as a Gymnasium environment.

An ego car turns left at a SUMO-defined T-intersection among cars and pedestrians, seen
through an occlusion-aware noisy sensor and a belief updater; the model checker's shield is
the action mask. The simulation (the mirror simulator or SUMO through libsumo) runs in Rust.

    import gymnasium as gym, safeturn
    env = gym.make("safeturn/Intersection-v0", scenario="e")
    obs, info = env.reset(seed=1)
    action = int(np.flatnonzero(info["action_mask"])[-1])
    obs, reward, terminated, truncated, info = env.step(action)

Spaces
------
action: ``Discrete(4)``, the ego accelerations ``accelerations()`` = (-4, -2, 0, +2) m/s², each
held for one decision (``decision_steps`` simulation steps of 0.1 s; default 5 = 0.5 s, the
shield's model step and the Q-networks' training repeat).

observation (``observation="decomposed"``, default): ``Box(-5, 5, (R, 12), float32)`` with
``R = (max_cars + 1) * (max_pedestrians + 1)`` (16 by default): the scene decomposition of the
paper (eq. 4), one row per (car or absent) x (pedestrian or absent) pair over the nearest
``max_cars`` cars and ``max_pedestrians`` pedestrians of the belief's most likely scene, the
both-absent pair first, padded with the both-absent row (so a min over rows of per-row values,
the paper's fusion, is unchanged by the padding). Each row is the Q-network's 12-D canonical
input (``src/rl/features.rs``): ego x, y relative to the junction centre / 24 m, heading / pi,
speed / 10 m/s; the car's x, y relative to the ego / 24 m, heading / pi, speed / 10 m/s; the
same four for the pedestrian; an absent road user sits at the fixed off-grid pose.
``observation="canonical"``: ``Box(-5, 5, (12,), float32)``, the row of the nearest car and
the nearest pedestrian.

info: ``action_mask`` (int8[4], the shield's A_safe, never empty), ``ps`` (float64[4], P_S of
the belief per action, from the model checker's table), ``step`` (simulation step),
``outcome`` (running, goal, collision, timeout), ``mask_violated`` (the last action was outside
its mask; the mask is advisory, every action is executed and charged to the shield's risk
budget), ``episode``, ``run_seed``, ``episode_seed``, and ``reference_action`` when a
``reference`` policy is driven alongside.

reward: +1 at the goal, -1 on a collision, ``step_reward`` (default 0) otherwise; ``terminated``
at the goal or a collision, ``truncated`` at the 400-step (40 s) timeout.

Seeds: ``reset(seed=S)`` starts episode 0 of run seed S (``options={"episode": K}`` picks
episode K); ``reset()`` without a seed starts the next episode. Episode K of run seed S is the
same episode as ``safeturn run --seed S --episode K`` and episode K of ``safeturn eval --seed
S``: its seed is ``episode_seed(S, scenario, K)``, split into world, sensor and policy streams.
"""

from __future__ import annotations

import os
import sys

# The SUMO world checks for the project's Python environment; inside Python it is this one.
os.environ.setdefault("SAFETURN_VENV", sys.prefix)

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402

from ._safeturn import N_FEATURES, Env as _Env, VecCore as _VecCore  # noqa: E402
from ._safeturn import accelerations, episode_seed  # noqa: E402

__all__ = [
    "IntersectionEnv",
    "VectorIntersectionEnv",
    "accelerations",
    "episode_seed",
    "N_FEATURES",
    "OUTCOMES",
]

#: Outcome codes of the vector environment's ``info["outcome"]``.
OUTCOMES = ("running", "goal", "collision", "timeout")

_OBS_BOUND = 5.0


def _obs_space(rows: int, observation: str) -> spaces.Box:
    shape = (N_FEATURES,) if observation == "canonical" else (rows, N_FEATURES)
    return spaces.Box(-_OBS_BOUND, _OBS_BOUND, shape=shape, dtype=np.float32)


class IntersectionEnv(gym.Env):
    """The intersection as a Gymnasium environment (see the module docstring).

    Parameters: ``scenario`` a-e or ``canonical`` (the Q-networks' training scenario, mirror
    only); ``world`` ``mirror`` or ``sumo`` (libsumo from this Python environment; one SUMO
    environment per process); ``updater`` ``previous``, ``particle`` or ``ensemble``;
    ``seed`` the run seed used until ``reset(seed=...)`` (default 1, the command line's);
    ``shield`` ``budget`` or ``threshold``; ``qmdp`` ``presence`` or ``threshold``;
    ``decision_steps`` (default: the table's model step, 5); ``observation`` ``decomposed`` or
    ``canonical``; ``max_cars``, ``max_pedestrians`` (decomposed rows); ``resolution`` of the P_S
    table (``paper``, built once into the project's ``cache/``); ``reference`` a library policy
    (``rule-based``, ``safe-rule-based``, ``safe-rl``, ``rl``) whose action at each decision is
    reported in ``info["reference_action"]``; rewards.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: str = "e",
        world: str = "mirror",
        updater: str = "previous",
        seed: int | None = None,
        *,
        shield: str = "budget",
        qmdp: str = "presence",
        decision_steps: int | None = None,
        observation: str = "decomposed",
        max_cars: int = 3,
        max_pedestrians: int = 3,
        resolution: str = "paper",
        reference: str | None = None,
        goal_reward: float = 1.0,
        collision_reward: float = -1.0,
        step_reward: float = 0.0,
        render_mode: str | None = None,
    ):
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: this environment does not render")
        if observation not in ("decomposed", "canonical"):
            raise ValueError(f"unknown observation {observation!r}; valid: decomposed, canonical")
        self._core = _Env(
            scenario=scenario,
            world=world,
            updater=updater,
            shield=shield,
            qmdp=qmdp,
            decision_steps=decision_steps,
            observation=observation,
            max_cars=max_cars,
            max_pedestrians=max_pedestrians,
            resolution=resolution,
            reference=reference,
            goal_reward=goal_reward,
            collision_reward=collision_reward,
            step_reward=step_reward,
        )
        self.render_mode = None
        self.scenario = scenario
        self.world = world
        self.decision_steps = self._core.decision_steps
        self.action_space = spaces.Discrete(4)
        self.observation_space = _obs_space(self._core.obs_rows, observation)
        self._shape = self.observation_space.shape
        self.run_seed = 1 if seed is None else _check_seed(seed)
        self.episode = -1
        self._mask = np.ones(4, dtype=np.int8)

    def _obs(self, buf: bytearray) -> np.ndarray:
        return np.frombuffer(buf, dtype=np.float32).reshape(self._shape)

    def _info(self, d: dict) -> dict:
        d["action_mask"] = np.asarray(d["action_mask"], dtype=np.int8)
        d["ps"] = np.asarray(d["ps"], dtype=np.float64)
        self._mask = d["action_mask"]
        d["episode"] = self.episode
        d["run_seed"] = self.run_seed
        if d["reference_action"] is None:
            del d["reference_action"]
        return d

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"episode"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; valid: episode")
        if seed is not None:
            self.run_seed = _check_seed(seed)
            self.episode = 0
        else:
            self.episode += 1
        if "episode" in options:
            self.episode = _check_seed(options["episode"], "episode")
        s = episode_seed(self.run_seed, self._core.scenario, self.episode)
        buf, info = self._core.reset(s)
        return self._obs(buf), self._info(info)

    def step(self, action):
        a = _check_action(action)
        buf, reward, terminated, truncated, info = self._core.step(a)
        return self._obs(buf), float(reward), bool(terminated), bool(truncated), self._info(info)

    def truth(self) -> list[dict]:
        """The ground truth now: the ego (with its arc length ``s``), cars, pedestrians."""
        return self._core.truth()

    def belief(self) -> list[dict]:
        """The most likely scene of the belief the current decision is taken on."""
        return self._core.belief()

    def action_masks(self) -> np.ndarray:
        """The current mask as booleans (the ``action_masks()`` convention of masked PPO)."""
        return self._mask.astype(bool)

    def close(self):
        self._core.close()
        super().close()


def _check_seed(v, what: str = "seed") -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise TypeError(f"{what} must be a non-negative integer, got {v!r}")
    if not 0 <= int(v) < 2**64:
        raise ValueError(f"{what} must be in [0, 2**64), got {v}")
    return int(v)


def _check_action(action) -> int:
    if isinstance(action, np.ndarray) and action.shape == ():
        action = action.item()
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise TypeError(f"action must be an integer in 0..3, got {action!r}")
    a = int(action)
    if not 0 <= a < 4:
        raise ValueError(f"action {a} is not one of 0..3 (accelerations {accelerations()} m/s²)")
    return a


class VectorIntersectionEnv(gym.vector.VectorEnv):
    """``num_envs`` mirror environments stepped in one call: the Rust core steps them in
    parallel (rayon; ``threads`` caps its thread pool) with the GIL released.

    Environment ``i`` plays episodes ``i, i + n, i + 2n, ...`` of the run seed (so a batch is
    deterministic for any thread count). Autoreset is Gymnasium's next-step mode: after an
    environment ends, the next ``step`` resets it, ignores its action and returns its first
    observation with reward 0. ``infos`` holds ``action_mask`` (int8[n, 4]), ``ps``
    (float64[n, 4]), ``episode`` (int[n]) and ``outcome`` (int8[n], codes ``OUTCOMES``).
    """

    metadata = {"render_modes": [], "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 16,
        scenario: str = "e",
        updater: str = "previous",
        seed: int | None = None,
        *,
        shield: str = "budget",
        qmdp: str = "presence",
        decision_steps: int | None = None,
        observation: str = "decomposed",
        max_cars: int = 3,
        max_pedestrians: int = 3,
        resolution: str = "paper",
        goal_reward: float = 1.0,
        collision_reward: float = -1.0,
        step_reward: float = 0.0,
        threads: int | None = None,
        world: str = "mirror",
        render_mode: str | None = None,
    ):
        if world != "mirror":
            raise ValueError("the vector environment runs the mirror only (libsumo runs one simulation per process)")
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: this environment does not render")
        if observation not in ("decomposed", "canonical"):
            raise ValueError(f"unknown observation {observation!r}; valid: decomposed, canonical")
        self._core = _VecCore(
            num_envs,
            scenario=scenario,
            updater=updater,
            shield=shield,
            qmdp=qmdp,
            decision_steps=decision_steps,
            observation=observation,
            max_cars=max_cars,
            max_pedestrians=max_pedestrians,
            resolution=resolution,
            goal_reward=goal_reward,
            collision_reward=collision_reward,
            step_reward=step_reward,
            threads=threads,
        )
        self.num_envs = num_envs
        self.render_mode = None
        self.decision_steps = self._core.decision_steps
        self.single_action_space = spaces.Discrete(4)
        self.single_observation_space = _obs_space(self._core.obs_rows, observation)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self._shape = (num_envs, *self.single_observation_space.shape)
        self.run_seed = 1 if seed is None else _check_seed(seed)
        self._started = False

    def _unpack(self, t):
        obs, rew, term, trunc, mask, ps, episode, outcome = t
        n = self.num_envs
        infos = {
            "action_mask": np.frombuffer(mask, dtype=np.int8).reshape(n, 4),
            "ps": np.frombuffer(ps, dtype=np.float64).reshape(n, 4),
            "episode": np.frombuffer(episode, dtype=np.uint64).astype(np.int64),
            "outcome": np.frombuffer(outcome, dtype=np.int8),
        }
        return (
            np.frombuffer(obs, dtype=np.float32).reshape(self._shape),
            np.frombuffer(rew, dtype=np.float64),
            np.frombuffer(term, dtype=np.bool_),
            np.frombuffer(trunc, dtype=np.bool_),
            infos,
        )

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}")
        if seed is not None:
            if isinstance(seed, (list, tuple)):
                raise ValueError("seed the vector environment with one run seed, not a list")
            self.run_seed = _check_seed(seed)
        self._np_random, _ = gym.utils.seeding.np_random(seed)
        obs, _, _, _, infos = self._unpack(self._core.reset(self.run_seed))
        self._started = True
        return obs, infos

    def step(self, actions):
        if not self._started:
            raise RuntimeError("step() before reset(): call reset() first")
        a = np.asarray(actions)
        if a.shape != (self.num_envs,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions must be {self.num_envs} integers, got {a!r}")
        return self._unpack(self._core.step(np.ascontiguousarray(a, dtype=np.int64).tobytes()))

    def close_extras(self, **kwargs):
        self._core = None


gym.register(
    id="safeturn/Intersection-v0",
    entry_point="safeturn:IntersectionEnv",
    vector_entry_point="safeturn:VectorIntersectionEnv",
    disable_env_checker=False,
)
