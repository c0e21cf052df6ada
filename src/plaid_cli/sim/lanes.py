"""Lanes: one batch of N envs split into blocks of rows, each its own :class:`VecBiped`,
so that each block can be stepped on its own thread.

A :class:`VecBiped` steps all its envs in one call: MuJoCo's thread pool uses every core
for the physics, then one Python thread computes the observations and rewards while the
other cores wait. With lanes, a collector drives each block from its own thread (acting,
stepping, recording): while one lane's physics runs (MuJoCo releases the GIL), another
lane's Python work runs beside it, so no core waits (``Rollout.collect``).

Lane j holds the rows ``rows[j]`` of the batch, and env i of the batch is the same env as
in a ``VecBiped`` of the same size and seed: its task (the i-th entry of ``tasks``) and its
random stream (``default_rng(seed + i)``). MuJoCo's results do not depend on how the
simulations are grouped, and the observations are computed row by row, so the lanes
stepped with the same actions give the batch's trajectories bit for bit; the rewards
agree to rounding (BLAS may group the rows of the reward's weighted sums differently by
batch size), ``tests/test_lanes.py``. ``step`` steps the lanes one after another, for
callers that do not drive lanes themselves.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from ..errors import SimulationError
from .tasks import TaskSpec
from .vec import StepResult, VecBiped


def lane_rows(num_envs: int, lanes: int) -> list[slice]:
    """Contiguous blocks of rows, as even as possible (the first ones one longer)."""
    lanes = max(1, min(int(lanes), num_envs))
    base, extra = divmod(num_envs, lanes)
    out, start = [], 0
    for j in range(lanes):
        size = base + (j < extra)
        out.append(slice(start, start + size))
        start += size
    return out


def _concat(results: Sequence[StepResult], rows: Sequence[slice]) -> StepResult:
    """One StepResult of the batch from its lanes' (episode env indices made global)."""
    cat = np.concatenate
    res = StepResult(
        cat([r.obs for r in results]), cat([r.reward for r in results]),
        cat([r.terminated for r in results]), cat([r.truncated for r in results]),
        {k: cat([r.terms[k] for r in results]) for k in results[0].terms},
        cat([r.fall for r in results]), cat([r.unstable for r in results]),
    )
    if any(r.final_obs is not None for r in results):
        res.final_obs = cat([r.obs if r.final_obs is None else r.final_obs for r in results])
    for r, sl in zip(results, rows):
        res.episodes.extend(globalise(r.episodes, sl))
    return res


def globalise(episodes: list[dict], rows: slice) -> list[dict]:
    """A lane's episode records with the batch's env indices."""
    for e in episodes:
        e["env"] += rows.start
    return episodes


class VecLanes:
    """N envs as ``lanes`` blocks of rows (a :class:`VecBiped` each), with the batch's
    interface. Args as :class:`VecBiped`'s; ``nthread`` is each lane's MuJoCo threads
    (default: the CPU count shared among the lanes, at least one)."""

    def __init__(self, num_envs: int, tasks: str | TaskSpec | Sequence[str | TaskSpec] = "flat",
                 seed: int = 0, lanes: int = 2, nthread: int | None = None, **kwargs):
        # kwargs: VecBiped's reward, max_steps, autoreset, random_init, for every lane
        if num_envs < 1:
            raise SimulationError(f"num_envs must be >= 1, got {num_envs}")
        n = int(num_envs)
        if isinstance(tasks, (str, TaskSpec)):
            tasks = [tasks] * n
        if len(tasks) != n:
            raise SimulationError(f"got {len(tasks)} tasks for {n} envs")
        self.rows = lane_rows(n, lanes)
        threads = nthread or max(1, (os.cpu_count() or 1) // len(self.rows))
        self.lanes = [
            VecBiped(sl.stop - sl.start, list(tasks[sl]), seed=seed + sl.start,
                     nthread=threads, **kwargs)
            for sl in self.rows
        ]
        first = self.lanes[0]
        self.num_envs = n
        self.obs_dim, self.act_dim = first.obs_dim, first.act_dim
        self.action_low, self.action_high = first.action_low, first.action_high
        self.dt, self.max_steps, self.reward_cfg = first.dt, first.max_steps, first.reward_cfg
        self.autoreset = first.autoreset

    def _lane(self, i: int) -> tuple[VecBiped, int]:
        if not 0 <= i < self.num_envs:
            raise SimulationError(f"env index {i} is outside 0..{self.num_envs - 1}")
        for lane, sl in zip(self.lanes, self.rows):
            if i < sl.stop:
                return lane, i - sl.start
        raise AssertionError("unreachable")

    # ------------------------------------------------------------- the batch's view
    @property
    def tasks(self) -> list[TaskSpec]:
        """The task each env is on (a copy: change one with :meth:`set_task`)."""
        return [t for lane in self.lanes for t in lane.tasks]

    @property
    def rngs(self) -> list[np.random.Generator]:
        """Each env's random stream (the lanes' own objects, so setting a state sets it)."""
        return [g for lane in self.lanes for g in lane.rngs]

    @property
    def pending_tasks(self) -> dict[int, TaskSpec]:
        return {sl.start + i: t for lane, sl in zip(self.lanes, self.rows)
                for i, t in lane.pending_tasks.items()}

    def seed(self, i: int, seed: int) -> None:
        lane, k = self._lane(i)
        lane.seed(k, seed)

    def set_task(self, i: int, task: str | TaskSpec) -> None:
        lane, k = self._lane(i)
        lane.set_task(k, task)

    def reset_all(self, seed: int | None = None) -> np.ndarray:
        return np.concatenate([
            lane.reset_all(None if seed is None else seed + sl.start)
            for lane, sl in zip(self.lanes, self.rows)
        ])

    def observe(self, rows=None) -> np.ndarray:
        obs = np.concatenate([lane.observe() for lane in self.lanes])
        return obs if rows is None else obs[rows]

    def step(self, actions) -> StepResult:
        """All lanes, one after the other, on this thread."""
        a = np.asarray(actions)
        if a.shape != (self.num_envs, self.act_dim):  # the lanes' own check names rows
            raise SimulationError(
                f"action has shape {a.shape}; expected ({self.num_envs}, {self.act_dim})")
        return _concat([lane.step(a[sl]) for lane, sl in zip(self.lanes, self.rows)],
                       self.rows)

    def _gather(self, name: str) -> np.ndarray:
        return np.concatenate([getattr(lane, name) for lane in self.lanes])

    def close(self) -> None:
        for lane in self.lanes:
            lane.close()


# the state accessors of VecBiped (copies), the lanes' side by side
for _name in ("root_x", "root_z", "root_vx", "joint_angles", "targets"):
    setattr(VecLanes, _name, property(
        lambda self, name=_name: self._gather(name),
        doc=f"VecBiped.{_name} of every env, the lanes' side by side."))
del _name


def make_env(num_envs: int, tasks, lanes: int = 1, **kwargs) -> VecBiped | VecLanes:
    """A :class:`VecBiped` for one lane, else :class:`VecLanes` (fewer envs than lanes:
    one lane per env)."""
    if min(int(lanes), int(num_envs)) <= 1:
        return VecBiped(num_envs, tasks, **kwargs)
    return VecLanes(num_envs, tasks, lanes=lanes, **kwargs)
