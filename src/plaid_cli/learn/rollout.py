"""Collecting experience: the one stepping loop of every learner.

A :class:`Rollout` holds a learner's batched env, the observations it acts on next and the
finished episodes since the last log row (:class:`EpisodeStats`). ``collect(steps, act,
record)`` steps every env ``steps`` times: ``act(obs)`` chooses the normalised actions
(the learner's exploration, with its own random stream) and ``record(step)`` takes each
step's transition (PPO's rollout tensors, PTD's replay buffer; distillation labels its
aggregate in ``act``, before the step). Collection runs in ``torch.inference_mode`` (no
autograd records, no version counters: cheaper per call than ``no_grad``) on the torch
threads the caller set (one: MuJoCo's threads need the cores). Its outputs (``Collected``)
are allocated outside it, so they are ordinary tensors that updates can train on; a
tensor that ``act`` or ``record`` makes and keeps is an inference tensor, readable
anywhere but not writable in place outside inference mode (the learners copy what they
keep into their own buffers).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import numpy as np
import torch

from ..policy.networks import ActorCritic
from ..sim.vec import StepResult, VecBiped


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


class Step(NamedTuple):
    """One step of every env, as ``record`` gets it."""

    t: int  #: the step's index in this collection
    obs: torch.Tensor  #: (N, OBS_DIM) the observations acted on
    action: torch.Tensor  #: (N, ACT_DIM) the normalised actions applied
    info: Any  #: what ``act`` returned beside the actions
    result: StepResult  #: what the env did


#: ``act(obs) -> (actions, info)``: normalised actions (N, ACT_DIM) for observations
#: (N, OBS_DIM), and anything ``record`` needs from the choice (None if nothing)
Act = Callable[[torch.Tensor], tuple[torch.Tensor, Any]]


class Collected(NamedTuple):
    """What a collection saw, step-major."""

    obs: torch.Tensor  #: (T, N, OBS_DIM) the observations acted on
    action: torch.Tensor  #: (T, N, ACT_DIM) the normalised actions applied


class Rollout:
    """Steps a batched env with a learner's actions, ``steps`` at a time."""

    def __init__(self, env: VecBiped, policy: ActorCritic):
        self.env = env
        self.policy = policy
        self.obs = torch.as_tensor(env.observe())  # what the next step acts on
        self.stats = EpisodeStats()

    def collect(self, steps: int, act: Act, record: Callable[[Step], None]) -> Collected:
        """Step every env ``steps`` times, handing each step to ``record``."""
        env = self.env
        seen = Collected(torch.empty((steps, env.num_envs, env.obs_dim)),
                         torch.empty((steps, env.num_envs, env.act_dim)))
        obs = self.obs
        with torch.inference_mode():
            for t in range(steps):
                a, info = act(obs)
                r = env.step(self.policy.to_env(a).numpy())
                seen.obs[t], seen.action[t] = obs, a
                self.stats.add(r.episodes)
                record(Step(t, obs, a, info, r))
                obs = torch.from_numpy(r.obs)
        self.obs = obs
        return seen
