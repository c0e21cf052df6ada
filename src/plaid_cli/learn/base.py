"""What every learner shares: the settings base and the learner interface.

A learner owns a policy and a batched env (stepped by its ``rollout``); ``iterate()``
collects some samples and updates the policy once, returning namespaced metrics
(``charts/...``, ``losses/...``, as CleanRL).
``state_dict()`` returns everything a checkpoint needs to continue with nothing lost (the
optimiser, counters, random streams); it must load with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Annotated, Any

import torch
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, ValidationInfo
from pydantic_core import PydanticCustomError

from ..errors import ConfigError
from ..limits import EPISODE_STEPS_MAX, HORIZON_MAX, NUM_ENVS_MAX, ROLLOUT_SAMPLES_MAX, THREADS_MAX
from ..policy.networks import ActorCritic
from ..sim.vec import VecBiped
from .rollout import EpisodeStats, Rollout


class LearnerSettings(BaseModel):
    """Common settings of the learners (typed, documented, validated). Every size and
    count is bounded (:mod:`plaid_cli.limits`): a value that cannot be allocated is refused
    here, before any training starts, and numbers are finite."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    num_envs: int = Field(32, ge=1, le=NUM_ENVS_MAX, description="parallel simulations")
    gamma: float = Field(0.95, gt=0, lt=1, description="discount (paper / original code)")
    update_threads: int = Field(2, ge=1, le=THREADS_MAX, description="torch threads for updates")
    episode_steps: int = Field(
        256, ge=1, le=EPISODE_STEPS_MAX,
        description="training episode time limit in actions (30 a second; 256 = 8.5 s). An "
        "episode cut by it is truncated, not terminated: its last value is bootstrapped")


def _rollout_fits(horizon: int, info: ValidationInfo) -> int:
    # a learner that collects `horizon` steps of every env holds them all at once
    n = info.data.get("num_envs")
    if n is not None and n * horizon > ROLLOUT_SAMPLES_MAX:
        raise PydanticCustomError(
            "rollout_too_large", "num_envs x horizon = {n} x {h} = {t} samples held at "
            "once; at most {m}", {"n": n, "h": horizon, "t": f"{n * horizon:,}",
                                  "m": f"{ROLLOUT_SAMPLES_MAX:,}"})
    return horizon


Horizon = Annotated[int, Field(ge=1, le=HORIZON_MAX), AfterValidator(_rollout_fits)]
"""Env steps per env collected at once: at most HORIZON_MAX, and ``num_envs x horizon`` at
most ROLLOUT_SAMPLES_MAX (:mod:`plaid_cli.limits`)."""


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


class Learner:
    """Interface of plaid's learners (``ppo``, ``ptd``, ``distill``) and what they share:
    the policy, the env's :class:`~.rollout.Rollout` (observations and episode figures),
    the counts of samples (env transitions) and updates, and the random stream of
    exploration and minibatches. Subclasses extend ``state_dict`` / ``load_state_dict``
    with their own state (optimisers, buffers)."""

    name: str = "base"
    settings: LearnerSettings

    def __init__(self, policy: ActorCritic, env: VecBiped, settings: LearnerSettings, seed: int):
        self.policy = policy
        self.env = env
        self.settings = settings
        self.rollout = Rollout(env, policy)
        self.samples = 0
        self.updates = 0
        self.generator = torch.Generator().manual_seed(seed)

    @staticmethod
    def value_scale(settings: LearnerSettings) -> float | None:
        """What this learner's critic values are in units of the discounted return of the
        env's reward (PPO: 1; PTD: its reward scale, 1 - γ by default), so that a critic
        transferred from another learner can be put into this one's units; None: no
        critic of that kind (distillation)."""
        return None

    @property
    def stats(self) -> EpisodeStats:
        return self.rollout.stats

    def iterate(self) -> dict[str, float]:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        return {
            "samples": self.samples,
            "updates": self.updates,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.samples = int(state["samples"])
        self.updates = int(state["updates"])
        self.generator.set_state(state["generator"])
