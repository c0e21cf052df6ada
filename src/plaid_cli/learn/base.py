"""What every learner shares: the settings base, the learner interface, episode stats.

A learner owns a policy and a batched env; ``iterate()`` collects some samples and updates
the policy once, returning namespaced metrics (``charts/...``, ``losses/...``, as CleanRL).
``state_dict()`` returns everything a checkpoint needs to continue with nothing lost (the
optimiser, counters, random streams); it must load with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import ConfigError
from ..policy.networks import ActorCritic
from ..sim.vec import VecBiped


class LearnerSettings(BaseModel):
    """Common settings of the learners (typed, documented, validated)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    num_envs: int = Field(32, ge=1, le=1024, description="parallel simulations")
    gamma: float = Field(0.95, gt=0, lt=1, description="discount (paper / original code)")
    update_threads: int = Field(2, ge=1, le=64, description="torch threads for updates")


def make_settings(cls: type[BaseModel], values: dict[str, Any] | None, where: str) -> Any:
    """Validate learner settings, turning pydantic's errors into one ConfigError."""
    try:
        return cls(**(values or {}))
    except ValidationError as exc:
        parts = [f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()]
        raise ConfigError(f"invalid {where} settings: " + "; ".join(parts)) from None


@contextmanager
def torch_threads(n: int):
    """Use n torch threads inside the block (updates), 1 outside (rollouts: MuJoCo's
    threads need the cores, and idle OpenMP threads spin)."""
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


class EpisodeStats:
    """Finished-episode figures since the last drain (for logging)."""

    KEYS = (
        "charts/episode_return", "charts/episode_length", "charts/reward_per_step",
        "charts/avg_reward",
        "charts/fall_rate", "charts/episodes",
    )

    def __init__(self):
        self.items: list[dict] = []

    def add(self, episodes: list[dict]) -> None:
        self.items.extend(episodes)

    def drain(self) -> dict[str, float]:
        if not self.items:
            return {}
        ret = np.array([e["return"] for e in self.items])
        length = np.array([e["length"] for e in self.items])
        out = {
            "charts/episode_return": float(ret.mean()),
            "charts/episode_length": float(length.mean()),
            "charts/reward_per_step": float((ret / np.maximum(length, 1)).mean()),
            # over the whole time limit, a fall counting 0 for the rest (evaluate's measure)
            "charts/avg_reward": float(np.mean([e["return"] / e["max_steps"] for e in self.items])),
            "charts/fall_rate": float(np.mean([e["fall"] for e in self.items])),
            "charts/episodes": float(len(self.items)),
        }
        # per task (multi-task training and distillation; the report's per-task curves)
        for task in sorted({e["task"] for e in self.items}):
            mine = [e for e in self.items if e["task"] == task]
            out[f"charts/avg_reward/{task}"] = float(
                np.mean([e["return"] / e["max_steps"] for e in mine]))
        self.items = []
        return out


class Learner:
    """Interface of plaid's learners (``ppo``, ``ptd``)."""

    name: str = "base"
    settings: LearnerSettings

    def __init__(self, policy: ActorCritic, env: VecBiped, settings: LearnerSettings, seed: int):
        self.policy = policy
        self.env = env
        self.settings = settings
        self.samples = 0
        self.updates = 0
        self.stats = EpisodeStats()
        self.generator = torch.Generator().manual_seed(seed)

    def iterate(self) -> dict[str, float]:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def load_state_dict(self, state: dict[str, Any]) -> None:
        raise NotImplementedError
