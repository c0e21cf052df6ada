"""Evaluate policies on tasks: the paper's average reward per step and gait figures.

One episode per env, all episodes of a task in one batched env (so 10 episodes cost about
what one does on two cores). Each episode runs up to ``seconds`` of simulated time with
the policy's mean action (no exploration), on terrains drawn from an evaluation split
(:data:`SPLITS`: *validation* by default, *test* for reporting) that training never uses.

Per task:
- ``avg_reward``: mean per-step reward over the whole time budget, a fall counting 0 for
  the steps it did not survive (so falling early cannot look good; the paper's measure),
  and ``avg_reward_se``, its standard error over the episodes;
- ``split``, ``seed``: where the terrains came from;
- ``avg_reward_alive``: mean per-step reward over the steps survived;
- ``distance`` (m), ``speed`` (m/s, distance / time survived), ``falls`` (count),
  ``time_survived`` (s), ``joint_error`` (mean |q - q_ref| over joints and steps, rad,
  against the reference clip at the same phase).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .policy.networks import ActorCritic
from .sim import biped
from .sim.rewards import RewardConfig
from .sim.tasks import TaskSpec
from .sim.vec import VecBiped

#: The evaluation splits: the first seed of each (episode i of a split runs on the terrain
#: of ``seed + i``, up to 256 episodes; training runs use small seeds, so no training
#: episode shares a terrain with either). *validation* is for every decision (tuning,
#: probes, defaults); *test* only reports final results, and nothing is chosen on it.
SPLITS = {"validation": 1_000_003, "test": 2_000_003}
EVAL_SEED = SPLITS["validation"]


def split_seed(split: str) -> int:
    """The first terrain seed of an evaluation split; a ValueError naming the splits."""
    if split not in SPLITS:
        raise ValueError(f"unknown evaluation split {split!r}; the splits are "
                         f"{', '.join(SPLITS)}")
    return SPLITS[split]


def split_name(seed: int) -> str:
    """``validation`` or ``test`` for a split's seed, else ``seed N``."""
    return next((name for name, s in SPLITS.items() if s == seed), f"seed {seed}")


@dataclass
class WalkCriterion:
    """The "it walks" test of issue 3: no falls, speed near the target, reward high."""

    speed: float = 1.0
    speed_tolerance: float = 0.2
    min_reward: float = 0.7

    def holds(self, r: dict) -> bool:
        return (
            r["falls"] == 0
            and abs(r["speed"] - self.speed) <= self.speed_tolerance * self.speed
            and r["avg_reward"] >= self.min_reward
        )


def evaluate(
    policy: ActorCritic,
    task: "str | TaskSpec" = "flat",
    episodes: int = 10,
    seconds: float = 20.0,
    seed: int = EVAL_SEED,
    reward: RewardConfig | None = None,
    record: int | None = None,
) -> dict:
    """Run ``episodes`` deterministic episodes of ``seconds`` on task; figures as a dict.

    record: an episode index whose geom frames are kept (``result["frames"]``) for rendering.

    Long because the per-episode accumulators of the loop and the figures made of them
    are one computation: split, both halves would pass all seven arrays back and forth.
    """
    steps = int(round(seconds * biped.CONTROL_HZ))
    env = VecBiped(episodes, task, reward=reward, max_steps=steps, seed=seed, autoreset=False)
    obs = env.observe()
    alive = np.ones(episodes, dtype=bool)
    total = np.zeros(episodes)
    survived = np.zeros(episodes, dtype=np.int64)
    joint_err = np.zeros(episodes)
    fell = np.zeros(episodes, dtype=bool)
    distance = np.zeros(episodes)
    frames = []
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(steps):
            r = env.step(policy.act(obs))
            obs = r.obs
            ref = env.ref.at(env.clip.phase(env.clip_time()), ("joints",))["joints"]
            err = np.abs(env.joint_angles - ref).mean(1)
            total += np.where(alive, r.reward, 0.0)
            joint_err += np.where(alive, err, 0.0)
            survived += alive
            distance = np.where(alive, env.root_x, distance)
            fell |= alive & r.terminated
            if record is not None and alive[record]:
                frames.append((*env.geom_frames(record), env.heights[record].copy()))
            alive &= ~r.done
            if not alive.any():
                break
    finally:
        torch.set_num_threads(old)
    t_alive = survived / biped.CONTROL_HZ
    per_ep = total / steps
    out = {
        "task": env.tasks[0].name,
        "episodes": episodes,
        "seconds": seconds,
        "split": split_name(seed),
        "seed": int(seed),
        "avg_reward": float(per_ep.mean()),
        # the standard error of the mean over episodes: the evaluation's own noise
        "avg_reward_se": float(per_ep.std(ddof=1) / math.sqrt(episodes)) if episodes > 1
        else 0.0,
        "avg_reward_alive": float((total / np.maximum(survived, 1)).mean()),
        "distance": float(distance.mean()),
        "speed": float((distance / np.maximum(t_alive, 1e-9)).mean()),
        "falls": int(fell.sum()),
        "time_survived": float(t_alive.mean()),
        "joint_error": float((joint_err / np.maximum(survived, 1)).mean()),
        "per_episode": {
            "avg_reward": per_ep.round(4).tolist(),
            "distance": distance.round(3).tolist(),
            "fell": fell.tolist(),
        },
    }
    if record is not None:
        out["frames"] = frames
    if not all(math.isfinite(v) for v in out.values() if isinstance(v, float)):
        raise RuntimeError(f"non-finite evaluation figures: {out}")
    return out
