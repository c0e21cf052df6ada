"""Shared by the training benchmarks: train a policy until an evaluation criterion holds."""

from __future__ import annotations

import os
import time
from typing import Callable

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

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
) -> dict:
    """Train ``policy`` on task until ``holds(evaluate(...))`` or ``budget`` seconds of
    training (evaluation time excluded); the figures at success (or at the end)."""
    learner_cls, settings_cls = learners()[algo]
    st = make_settings(settings_cls, settings or {}, algo)
    torch.manual_seed(seed)
    torch.set_num_threads(1)  # rollouts; the learner switches threads for its updates
    env = VecBiped(st.num_envs, task, seed=seed)
    learner = learner_cls(policy, env, st, seed=seed)

    train_s = eval_s = 0.0
    next_eval = eval_every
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
        while success is None and train_s < budget:
            t = time.perf_counter()
            m = learner.iterate()
            train_s += time.perf_counter() - t
            if "charts/reward_per_step" in m:
                curve.append({"samples": learner.samples, "wall_s": round(train_s, 2),
                              "reward_per_step": round(m["charts/reward_per_step"], 4)})
            if train_s >= next_eval:
                next_eval = train_s + eval_every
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
