"""A small masked double DQN in pure numpy, trained on the mirror and evaluated in scenarios
a-e with the paper's scene decomposition, beside the library's own safe-RL policy on the same
episodes.

Training follows `safeturn train --masked` at a smaller scale: the canonical scenario (at most
one car and one pedestrian, perfect sensing, births 0.1 per step), its 12-D features,
decisions held 0.5 s, reward +1 goal / -1 collision, gamma 0.95; exploration and the
bootstrap's argmax stay within the shield's mask (`info["action_mask"]`). Transitions come
from a vectorized environment (16 mirror episodes per call, stepped in Rust without the GIL).

Evaluation: the decomposed observation (one row per car-or-absent x pedestrian-or-absent
pair), Q fused with a min over the rows, argmax over the mask; the same seeded episodes as
`safeturn eval --seed S` (episode K of seed S), and the library's safe-RL policy
(`reference="safe-rl"`, models/safe-rl.json, 800k decisions) followed on them as a yardstick.

    .venv/bin/python python/examples/masked_dqn.py --steps 300000 --episodes 300   # about 25 s
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import safeturn


class MLP:
    """ReLU MLP with Adam, on float32 arrays."""

    def __init__(self, sizes, rng, lr=5e-4):
        self.W, self.b = [], []
        for i, o in zip(sizes[:-1], sizes[1:]):
            self.W.append((rng.standard_normal((i, o)) * np.sqrt(2.0 / i)).astype(np.float32))
            self.b.append(np.zeros(o, np.float32))
        self.params = self.W + self.b
        self.m = [np.zeros_like(p) for p in self.params]
        self.v = [np.zeros_like(p) for p in self.params]
        self.t, self.lr = 0, lr

    def forward(self, x, keep=False):
        hs = [x]
        for k, (W, b) in enumerate(zip(self.W, self.b)):
            x = x @ W + b
            if k < len(self.W) - 1:
                x = np.maximum(x, 0.0)
            hs.append(x)
        return (x, hs) if keep else x

    def backward(self, hs, dout):
        gW, gb = [None] * len(self.W), [None] * len(self.b)
        d = dout
        for k in reversed(range(len(self.W))):
            gW[k] = hs[k].T @ d
            gb[k] = d.sum(axis=0)
            if k > 0:
                d = (d @ self.W[k].T) * (hs[k] > 0)
        self.adam(gW + gb)

    def adam(self, grads, b1=0.9, b2=0.999, eps=1e-8):
        self.t += 1
        for p, g, m, v in zip(self.params, grads, self.m, self.v):
            m *= b1
            m += (1 - b1) * g
            v *= b2
            v += (1 - b2) * g * g
            p -= self.lr * (m / (1 - b1**self.t)) / (np.sqrt(v / (1 - b2**self.t)) + eps)

    def copy_from(self, other):
        for p, q in zip(self.params, other.params):
            p[...] = q


def masked_argmax(q, mask):
    return np.where(mask.astype(bool), q, -np.inf).argmax(axis=-1)


def train(steps, seed, num_envs=16, batch=64, gamma=0.95, target_every=1000, updates_per_call=4):
    rng = np.random.default_rng(seed)
    online = MLP([12, 64, 64, 4], rng)
    target = MLP([12, 64, 64, 4], rng)
    target.copy_from(online)
    venv = safeturn.VectorIntersectionEnv(num_envs, scenario="canonical", observation="canonical", seed=seed)
    cap = min(steps, 200_000)
    S = np.zeros((cap, 12), np.float32)
    S2 = np.zeros((cap, 12), np.float32)
    A = np.zeros(cap, np.int64)
    R = np.zeros(cap, np.float32)
    D = np.zeros(cap, np.float32)
    M2 = np.zeros((cap, 4), np.int8)
    n = head = 0
    obs, infos = venv.reset(seed=seed)
    mask = infos["action_mask"]
    fresh = np.zeros(num_envs, bool)  # the step after an episode's end is a reset: no transition
    calls, grad_steps, t0 = 0, 0, time.perf_counter()
    ends = {"goal": 0, "collision": 0, "timeout": 0}
    while calls * num_envs < steps:
        eps = max(0.05, 1.0 - (calls * num_envs) / (0.5 * steps))
        greedy = masked_argmax(online.forward(obs), mask)
        explore = masked_argmax(rng.random((num_envs, 4)), mask)
        actions = np.where(rng.random(num_envs) < eps, explore, greedy)
        obs2, rew, term, trunc, infos = venv.step(actions)
        mask2 = infos["action_mask"]
        for i in np.flatnonzero(~fresh):
            S[head], A[head], R[head], S2[head] = obs[i], actions[i], rew[i], obs2[i]
            D[head], M2[head] = float(term[i]), mask2[i]
            head = (head + 1) % cap
            n += 1
        for i in np.flatnonzero(term | trunc):
            ends[safeturn.OUTCOMES[infos["outcome"][i]]] += 1
        fresh = term | trunc
        obs, mask = obs2, mask2
        calls += 1
        if n >= 2000:
            for _ in range(updates_per_call):
                idx = rng.integers(0, min(n, cap), batch)
                q2_online = online.forward(S2[idx])
                a2 = masked_argmax(q2_online, M2[idx])
                q2 = target.forward(S2[idx])[np.arange(batch), a2]
                y = R[idx] + gamma * (1.0 - D[idx]) * q2
                q, hs = online.forward(S[idx], keep=True)
                td = q[np.arange(batch), A[idx]] - y
                dq = np.zeros_like(q)
                dq[np.arange(batch), A[idx]] = np.clip(td, -1.0, 1.0) / batch  # Huber
                online.backward(hs, dq)
                grad_steps += 1
                if grad_steps % target_every == 0:
                    target.copy_from(online)
    venv.close()
    wall = time.perf_counter() - t0
    print(
        f"trained on {calls * num_envs} decisions ({sum(ends.values())} episodes: {ends}), "
        f"{grad_steps} gradient steps, {wall:.1f} s ({calls * num_envs / wall:.0f} decisions/s incl. learning)"
    )
    return online


def evaluate(net, scenario, episodes, seed, reference=False):
    env = safeturn.IntersectionEnv(scenario=scenario, reference="safe-rl" if reference else None)
    counts = {"goal": 0, "collision": 0, "timeout": 0}
    steps = []
    for k in range(episodes):
        obs, info = env.reset(seed=seed, options={"episode": k})
        while True:
            if reference:
                a = info["reference_action"]
            else:
                q = net.forward(obs).min(axis=0)  # the decomposition's min over the pairs
                a = int(masked_argmax(q, info["action_mask"]))
            obs, r, term, trunc, info = env.step(a)
            if term or trunc:
                break
        counts[info["outcome"]] += 1
        steps.append(info["step"])
    env.close()
    return counts, float(np.mean(steps))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300_000, help="training decisions")
    ap.add_argument("--episodes", type=int, default=300, help="evaluation episodes per scenario")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenarios", default="a,b,c,d,e")
    args = ap.parse_args()
    net = train(args.steps, args.seed)
    print(f"evaluation, {args.episodes} episodes per scenario (seed {args.seed}: the episodes of safeturn eval --seed {args.seed})")
    print(f"{'scn':4} {'policy':22} {'goal %':>7} {'collision %':>12} {'timeout %':>10} {'steps (all)':>12}")
    for sc in args.scenarios.split(","):
        for name, ref in [("numpy masked DQN", False), ("safe-rl (models/, Rust)", True)]:
            c, s = evaluate(net, sc, args.episodes, args.seed, reference=ref)
            e = args.episodes
            print(f"{sc:4} {name:22} {100 * c['goal'] / e:7.1f} {100 * c['collision'] / e:12.2f} {100 * c['timeout'] / e:10.1f} {s:12.1f}")


if __name__ == "__main__":
    main()
