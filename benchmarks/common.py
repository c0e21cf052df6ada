"""Shared by the training benchmarks: train a policy until an evaluation criterion holds."""

from __future__ import annotations

import os
import time
from typing import Callable

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from plaid_cli.evaluate import evaluate  # noqa: E402
from plaid_cli.learn.base import make_settings  # noqa: E402
from plaid_cli.learn.train import learners  # noqa: E402
from plaid_cli.policy.networks import ActorCritic  # noqa: E402
from plaid_cli.sim.vec import VecBiped  # noqa: E402

FIGURES = ("avg_reward", "speed", "falls", "joint_error", "time_survived", "distance")
MAX_CURVE = 100


def subsample(rows: list[dict], n: int = MAX_CURVE) -> list[dict]:
    """At most n rows, evenly spaced, keeping the first and the last."""
    if len(rows) <= n:
        return rows
    step = (len(rows) - 1) / (n - 1)
    return [rows[round(i * step)] for i in range(n)]


def figures(r: dict) -> dict:
    return {k: (round(r[k], 4) if isinstance(r[k], float) else r[k]) for k in FIGURES}


def train_until(
    policy: ActorCritic, task: str, algo: str, seed: int, budget: float, eval_every: float,
    holds: Callable[[dict], bool], eval_kw: dict, settings: dict | None = None,
    max_samples: int | None = None, eval_every_samples: int | None = None,
) -> dict:
    """Train ``policy`` on task until ``holds(evaluate(...))``, or ``budget`` seconds of
    training (evaluation time excluded), or ``max_samples`` env samples, whichever comes
    first; the figures at success (or at the end). Evaluations come every ``eval_every``
    training seconds, or with ``eval_every_samples`` every that many samples instead (a
    schedule that does not depend on how busy the machine is)."""
    learner_cls, settings_cls = learners()[algo]
    st = make_settings(settings_cls, settings or {}, algo)
    torch.manual_seed(seed)
    torch.set_num_threads(1)  # rollouts; the learner switches threads for its updates
    env = VecBiped(st.num_envs, task, seed=seed)
    learner = learner_cls(policy, env, st, seed=seed)

    train_s = eval_s = 0.0
    by_samples = eval_every_samples is not None
    next_eval = eval_every_samples if by_samples else eval_every
    curve: list[dict] = []
    evaluations: list[dict] = []
    success = None
    last = None

    def check() -> bool:
        nonlocal eval_s, last
        t = time.perf_counter()
        r = evaluate(policy, task, **eval_kw)
        eval_s += time.perf_counter() - t
        ok = holds(r)
        last = {"samples": learner.samples, "wall_s": round(train_s, 2), **figures(r),
                "holds": ok}
        evaluations.append(last)
        return ok

    try:
        if check():  # already there (e.g. a transferred policy): zero cost
            success = last
        while success is None and train_s < budget and (
                max_samples is None or learner.samples < max_samples):
            t = time.perf_counter()
            m = learner.iterate()
            train_s += time.perf_counter() - t
            if "charts/reward_per_step" in m:
                curve.append({"samples": learner.samples, "wall_s": round(train_s, 2),
                              "reward_per_step": round(m["charts/reward_per_step"], 4)})
            now = learner.samples if by_samples else train_s
            if now >= next_eval:
                next_eval = now + (eval_every_samples if by_samples else eval_every)
                if check():
                    success = last
        if success is None and last["samples"] != learner.samples:
            if check():  # the figures at the end of the budget
                success = last
    finally:
        env.close()

    return {
        "result": "reached" if success else "not reached",
        "wall_s": success["wall_s"] if success else None,
        "samples": success["samples"] if success else None,
        "evaluation": {k: last[k] for k in FIGURES},
        "training": {"wall_s": round(train_s, 2), "samples": learner.samples,
                     "updates": learner.updates, "eval_wall_s": round(eval_s, 2)},
        "settings": st.model_dump(mode="json"),
        "evaluations": evaluations,
        "curve": subsample(curve),
    }


class PhysicsRecorder:
    """Records the physics a ``VecBiped`` did, so that :func:`replay` can time that same
    physics alone: the PD targets in force at each control step and the states that
    episodes restarted from. ``start()`` snapshots the state and begins recording;
    ``stop()`` ends it. Meant for flat ground (every env's terrain is the same, so a
    replay on a fresh env of the task meets the same ground)."""

    def __init__(self, env: VecBiped):
        self.env = env
        b = env.batch
        self._qpos, self._qvel, self._ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.recording = False
        self.initial: tuple | None = None
        self.ctrls: list = []
        self.resets: dict[int, tuple] = {}  # step index -> (ids, qpos rows, qvel rows)
        physics, reset = env._physics, env._reset

        def recorded_physics():
            if self.recording:
                self.ctrls.append(self._ctrl.copy())
            return physics()

        def recorded_reset(ids):
            reset(ids)
            if self.recording and self.ctrls:  # restarts after step len(ctrls) - 1
                ids = np.asarray(ids)
                self.resets[len(self.ctrls) - 1] = (
                    ids.copy(), self._qpos[ids].copy(), self._qvel[ids].copy())

        env._physics, env._reset = recorded_physics, recorded_reset

    def start(self) -> None:
        self.initial = (self._qpos.copy(), self._qvel.copy())
        self.ctrls, self.resets, self.recording = [], {}, True

    def stop(self) -> None:
        self.recording = False


class Replayer:
    """Redoes a recording's physics with ``mujoco.batch`` alone on a fresh env of the same
    size, in pieces: each ``run(rec)`` times the steps recorded since the last one (the
    recorded targets each step, the recorded restart states after each step that had them,
    assigned with no forward: the next step computes it), so that a replay can follow its
    pipeline slice by slice. ``steps`` and ``seconds`` add up the pieces."""

    def __init__(self, num_envs: int, task: str = "flat"):
        import mujoco

        self.env = VecBiped(num_envs, task, seed=0)
        b = self.env.batch
        self.qpos, self.qvel, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.vel = int(mujoco.mjtStage.mjSTAGE_VEL)
        self.steps, self.seconds = 0, 0.0

    def run(self, rec: PhysicsRecorder) -> None:
        """``rec``: anything with a recorder's ``initial``, ``ctrls`` and ``resets``."""
        import mujoco

        from plaid_cli.sim import biped

        if rec.initial is None:
            raise ValueError("nothing was recorded")
        if self.steps == 0:
            self.qpos[:], self.qvel[:] = rec.initial
        b, ctrl, qpos, qvel = self.env.batch, self.ctrl, self.qpos, self.qvel
        todo = range(self.steps, len(rec.ctrls))
        t0 = time.perf_counter()
        for k in todo:
            ctrl[:] = rec.ctrls[k]
            try:
                b.step(nstep=biped.SUBSTEPS, stage=self.vel)
            except mujoco.batch.SimulationError:
                pass  # as in VecBiped: those envs are restarted below
            r = rec.resets.get(k)
            if r is not None:
                qpos[r[0]], qvel[r[0]] = r[1], r[2]
        self.seconds += time.perf_counter() - t0
        self.steps += len(todo)

    @property
    def steps_per_s(self) -> float:
        return self.steps * self.env.num_envs / self.seconds


def replay(rec: PhysicsRecorder, task: str = "flat") -> dict:
    """All of ``rec``'s physics redone in one piece (:class:`Replayer`). Control steps/s of
    all envs."""
    rep = Replayer(rec.env.num_envs, task)
    rep.run(rec)
    if rep.steps == 0:
        raise ValueError("nothing was recorded")
    rep.env.close()
    return {"steps_per_s": rep.steps_per_s, "steps": rep.steps}
