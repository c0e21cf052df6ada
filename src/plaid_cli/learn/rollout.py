"""Collecting experience: the one stepping loop of every learner.

A :class:`Rollout` holds a learner's batched env, the observations it acts on next and the
finished episodes since the last log row (:class:`EpisodeStats`). ``collect(steps, act,
record)`` steps every env ``steps`` times: ``act(obs, rows, t)`` chooses the normalised
actions of the rows ``rows`` at step ``t`` (the learner's exploration) and ``record(step)``
takes each step's transition (PPO's rollout tensors, PTD's replay buffer; distillation
labels its aggregate in ``act``, before the step). Collection runs without autograd, on
the torch threads the caller set (one: MuJoCo's threads need the cores).

With an env in lanes (:class:`~plaid_cli.sim.lanes.VecLanes`) and ``lanes=True``, each
lane is driven from its own thread: act, step, record, for its rows only, so one lane's
Python work runs while another's physics does. ``act`` and ``record`` must then be safe
to call from several threads at once for disjoint rows, and give the same result
whatever the order of the lanes (PPO's draws its noise before the collection). Episode
figures are added in the order a single batch would have given them.
"""

from __future__ import annotations

import threading
from typing import Any, Callable, NamedTuple

import numpy as np
import torch

from ..policy.networks import ActorCritic
from ..sim.lanes import VecLanes, globalise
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
    rows: slice = slice(None)  #: the envs of the batch these rows are (a lane's, or all)


#: ``act(obs, rows, t) -> (actions, info)``: normalised actions (n, ACT_DIM) for the
#: observations (n, OBS_DIM) of the batch's rows ``rows`` at step ``t`` of the collection,
#: and anything ``record`` needs from the choice (None if nothing)
Act = Callable[[torch.Tensor, slice, int], tuple[torch.Tensor, Any]]


class Collected(NamedTuple):
    """What a collection saw, step-major."""

    obs: torch.Tensor  #: (T, N, OBS_DIM) the observations acted on
    action: torch.Tensor  #: (T, N, ACT_DIM) the normalised actions applied


class Rollout:
    """Steps a batched env with a learner's actions, ``steps`` at a time."""

    def __init__(self, env: VecBiped | VecLanes, policy: ActorCritic):
        self.env = env
        self.policy = policy
        self.obs = torch.as_tensor(env.observe())  # what the next step acts on
        self.stats = EpisodeStats()

    def collect(self, steps: int, act: Act, record: Callable[[Step], None],
                lanes: bool = False) -> Collected:
        """Step every env ``steps`` times, handing each step to ``record``; ``lanes``: the
        env's lanes (if it has them) each on a thread of their own."""
        env = self.env
        seen = Collected(torch.zeros((steps, env.num_envs, env.obs_dim)),
                         torch.zeros((steps, env.num_envs, env.act_dim)))
        if lanes and isinstance(env, VecLanes):
            self.obs = self._collect_lanes(steps, act, record, seen)
            return seen
        obs = self.obs
        everything = slice(None)
        with torch.no_grad():
            for t in range(steps):
                a, info = act(obs, everything, t)
                r = env.step(self.policy.to_env(a).numpy())
                seen.obs[t], seen.action[t] = obs, a
                self.stats.add(r.episodes)
                record(Step(t, obs, a, info, r))
                obs = torch.as_tensor(r.obs)
        self.obs = obs
        return seen

    def _collect_lanes(self, steps: int, act: Act, record: Callable[[Step], None],
                       seen: Collected) -> torch.Tensor:
        env: VecLanes = self.env
        k = len(env.lanes)
        episodes: list[list[list[dict]]] = [[[] for _ in range(k)] for _ in range(steps)]
        last: list[torch.Tensor | None] = [None] * k
        errors: list[BaseException] = []
        stop = threading.Event()

        def drive(j: int) -> None:
            lane, rows = env.lanes[j], env.rows[j]
            try:
                with torch.no_grad():  # autograd's mode is per thread
                    obs = self.obs[rows]
                    for t in range(steps):
                        if stop.is_set():
                            return
                        a, info = act(obs, rows, t)
                        r = lane.step(self.policy.to_env(a).numpy())
                        seen.obs[t, rows], seen.action[t, rows] = obs, a
                        episodes[t][j] = globalise(r.episodes, rows)
                        record(Step(t, obs, a, info, r, rows))
                        obs = torch.as_tensor(r.obs)
                    last[j] = obs
            except BaseException as exc:  # handed to the caller's thread below
                errors.append(exc)
                stop.set()

        threads = [threading.Thread(target=drive, args=(j,), name=f"plaid-lane-{j}",
                                    daemon=True) for j in range(1, k)]
        for th in threads:
            th.start()
        drive(0)  # lane 0 on the caller's thread: Ctrl-C lands in it, or in a join
        interrupted: BaseException | None = None
        for th in threads:
            while th.is_alive():
                try:
                    th.join()
                except BaseException as exc:  # stop the lanes before handing it on
                    stop.set()
                    interrupted = interrupted or exc
        if interrupted is not None:
            raise interrupted
        if errors:
            raise errors[0]
        for per_lane in episodes:  # in the batch's order: step by step, env by env
            for eps in per_lane:
                self.stats.add(eps)
        return torch.cat(last)
