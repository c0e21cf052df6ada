"""Where plaid's PPO spends its wall-clock, part by part; prints JSON.

Trains ``PPO`` (``PPOSettings`` defaults, the ``character`` observation, 512x256 actor and
critic, as ``trainer_vs_peer.py``) on flat ground for ``--seconds`` after a warm-up of
``--warmup`` seconds, and times every call of the parts it is made of, by wrapping them on
the instances (the code that runs is the training code, unchanged):

- ``physics``: ``mujoco.batch`` stepping (``VecBiped._physics``);
- ``observation_reward``: the rest of the env step after the physics — observations,
  reward terms, termination, episode records (``VecBiped._finish`` minus the resets);
- ``resets``: new terrains and initial states of finished episodes (``VecBiped._reset``);
- ``action_checks``: validating and clipping the actions (``VecBiped.step`` minus the two
  above);
- ``policy_forward``: the actor's Gaussian and its sample (``PPO._act``), the critic's
  values of the rollout (``ActorCritic.value``; the update's own count as update) and
  ``to_env`` (normalised actions to PD targets);
- ``collection_other``: the rest of the rollout (buffers, log-probabilities, episode
  statistics);
- ``update``: the minibatch epochs and the input normaliser's update;
- ``other``: what is left of each iteration (GAE, metrics).

Each part's seconds and share of the timed wall-clock. ``--kernels compiled numpy``
profiles once per implementation of the env's step after the physics
(``VecBiped(kernel=...)``), one after the other, and prints ``{"runs": [...]}``. Usage:

    python benchmarks/profile_ppo.py [--seconds 30] [--warmup 5] [--num-envs 32] [--seed 0]
        [--kernels compiled numpy]

To compare two versions of the code, run this file against each one's sources
(``PYTHONPATH=<other checkout>/src python benchmarks/profile_ppo.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections import defaultdict

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import mujoco  # noqa: E402
import torch  # noqa: E402

import plaid_cli  # noqa: E402
from plaid_cli.learn.ppo import PPO, PPOSettings  # noqa: E402
from plaid_cli.policy.networks import ActorCritic, NetworkSpec  # noqa: E402
from plaid_cli.sim.vec import KERNELS, VecBiped  # noqa: E402


class Clock:
    """Seconds spent in each wrapped callable, counted only while ``on``; a call made
    inside another wrapped one also counts as ``name@outer``."""

    def __init__(self):
        self.on = False
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.active: list[str] = []

    def wrap(self, obj, attr: str, name: str) -> None:
        inner = getattr(obj, attr)

        def timed(*args, **kwargs):
            if not self.on:
                return inner(*args, **kwargs)
            outer = tuple(self.active)
            self.active.append(name)
            t = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                dt = time.perf_counter() - t
                self.active.pop()
                self.seconds[name] += dt
                self.calls[name] += 1
                for o in outer:
                    self.seconds[f"{name}@{o}"] += dt

        setattr(obj, attr, timed)


def profile(seconds: float, warmup: float, num_envs: int | None, seed: int,
            kernel: str | None = None) -> dict:
    overrides = {"target_kl": None}
    if num_envs is not None:
        overrides["num_envs"] = num_envs
    s = PPOSettings(**overrides)
    torch.manual_seed(seed)
    torch.set_num_threads(1)  # rollouts; PPO switches to update_threads for updates
    env = VecBiped(s.num_envs, "flat", seed=seed, kernel=kernel)
    policy = ActorCritic(NetworkSpec(features=("character",), hidden=(512, 256)))
    learner = PPO(policy, env, s, seed=seed)
    clock = Clock()
    # inner parts first, so that the outer wrappers time the wrapped inner ones
    for obj, attr, name in (
        (env, "_physics", "physics"), (env, "_reset", "resets"), (env, "_finish", "finish"),
        (env, "step", "env_step"), (learner, "_act", "act"), (policy, "value", "value"),
        (policy, "to_env", "to_env"), (learner.rollout, "collect", "collect"),
        (learner, "_update", "minibatch_epochs"), (policy, "update_norm", "normaliser"),
    ):
        clock.wrap(obj, attr, name)

    t_start = time.perf_counter()
    while time.perf_counter() - t_start < warmup or learner.updates < 1:
        learner.iterate()
    samples0, t0 = learner.samples, time.perf_counter()
    clock.on = True
    while time.perf_counter() - t0 < seconds:
        learner.iterate()
    wall = time.perf_counter() - t0
    clock.on = False
    env.close()

    sec = clock.seconds
    parts = {
        "physics": sec["physics"],
        "observation_reward": sec["finish"] - sec["resets"],
        "resets": sec["resets"],
        "action_checks": sec["env_step"] - sec["physics"] - sec["finish"],
        # the critic's values in the rollout and after it; the update's own are its part
        "policy_forward": (sec["act"] + sec["value"] - sec["value@minibatch_epochs"]
                           + sec["to_env"]),
        "collection_other": (sec["collect"] - sec["env_step"] - sec["act"] - sec["to_env"]
                             - sec["value@collect"]),
        "update": sec["minibatch_epochs"] + sec["normaliser"],
    }
    parts["other"] = wall - sum(parts.values())
    samples = learner.samples - samples0
    return {
        "benchmark": "profile_ppo",
        "machine": {"cpus": os.cpu_count(), "machine": platform.machine(),
                    "torch": torch.__version__, "mujoco": mujoco.__version__},
        "plaid_cli": getattr(plaid_cli, "__version__", None),
        "kernel": env.kernel,
        "settings": {"num_envs": s.num_envs, "horizon": s.horizon, "epochs": s.epochs,
                     "minibatch": s.minibatch, "seconds": seconds, "warmup_s": warmup,
                     "seed": seed},
        "timed_updates": clock.calls["minibatch_epochs"],
        "samples": samples,
        "wall_s": round(wall, 3),
        "samples_per_s": round(samples / wall, 1),
        "env_steps": clock.calls["physics"],
        "reset_calls": clock.calls["resets"],
        "seconds": {k: round(v, 3) for k, v in parts.items()},
        "share": {k: round(v / wall, 3) for k, v in parts.items()},
        "us_per_env_step": {k: round(v / max(clock.calls["physics"], 1) * 1e6, 1)
                            for k, v in parts.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--num-envs", type=int, default=None, help="default: PPOSettings'")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kernels", nargs="+", default=None, choices=list(KERNELS),
                    help="env step implementations to profile, one run each "
                         "(default: VecBiped's)")
    a = ap.parse_args()
    runs = [profile(a.seconds, a.warmup, a.num_envs, a.seed, k) for k in (a.kernels or [None])]
    print(json.dumps(runs[0] if len(runs) == 1 else {"runs": runs}, indent=2))


if __name__ == "__main__":
    main()
