"""Time to walk: training wall-clock and samples until the walking criterion first holds,
for each learner from the same seed; prints JSON.

Each learner (``ppo``, ``ptd``; default settings, as ``plaid train`` uses them) trains a
fresh blind policy (features ``character``) on flat ground: ``VecBiped`` with the
learner's ``num_envs`` and ``--seed``, torch on 1 thread for rollouts (the learners switch
to their ``update_threads`` for updates). Every ``--eval-every`` seconds of training the
current policy is evaluated with ``evaluate(policy, "flat", episodes=10, seconds=20)``
and tested with ``WalkCriterion().holds`` (no falls, speed within 20% of 1 m/s,
avg_reward >= 0.7). Training wall-clock excludes the evaluations (they are timed
apart). A learner stops at its first success, or after ``--budget`` seconds of training
(then evaluated once more, and reported "not reached" with those last figures).

Per learner the JSON has: ``result`` ("walks" or "not reached"), ``wall_s`` and
``samples`` (at the first success; null if not reached), ``evaluation`` (avg_reward,
speed, falls, joint_error, ... at success or at the end), ``evaluations`` (every check),
the training totals, and ``curve``: (samples, wall_s, reward_per_step) of the training
episodes, subsampled to at most 100 points. Usage:

    python benchmarks/time_to_walk.py [--algos ppo ptd] [--seed 0] [--budget 900]
        [--eval-every 30]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import asdict

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import mujoco  # noqa: E402
import torch  # noqa: E402

from plaid_cli.evaluate import WalkCriterion, evaluate  # noqa: E402
from plaid_cli.learn.base import make_settings  # noqa: E402
from plaid_cli.learn.train import learners  # noqa: E402
from plaid_cli.policy.networks import ActorCritic, NetworkSpec  # noqa: E402
from plaid_cli.sim.vec import VecBiped  # noqa: E402

TASK = "flat"
FEATURES = ("character",)
EVAL = {"episodes": 10, "seconds": 20.0}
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


def time_to_walk(algo: str, seed: int, budget: float, eval_every: float) -> dict:
    learner_cls, settings_cls = learners()[algo]
    settings = make_settings(settings_cls, {}, algo)
    criterion = WalkCriterion()
    torch.manual_seed(seed)
    torch.set_num_threads(1)  # rollouts; the learner switches threads for its updates
    env = VecBiped(settings.num_envs, TASK, seed=seed)
    policy = ActorCritic(NetworkSpec(features=FEATURES))
    learner = learner_cls(policy, env, settings, seed=seed)

    train_s = eval_s = 0.0
    next_eval = eval_every
    curve: list[dict] = []
    evaluations: list[dict] = []
    success = None
    last = None

    def check() -> bool:
        nonlocal eval_s, last
        t = time.perf_counter()
        r = evaluate(policy, TASK, **EVAL)
        eval_s += time.perf_counter() - t
        ok = criterion.holds(r)
        last = {"samples": learner.samples, "wall_s": round(train_s, 2), **figures(r),
                "holds": ok}
        evaluations.append(last)
        return ok

    try:
        while train_s < budget:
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
                    break
        if success is None and (last is None or last["samples"] != learner.samples):
            check()  # the figures at the end of the budget
            if last["holds"]:
                success = last
    finally:
        env.close()

    return {
        "result": "walks" if success else "not reached",
        "wall_s": success["wall_s"] if success else None,
        "samples": success["samples"] if success else None,
        "evaluation": {k: last[k] for k in FIGURES},
        "training": {"wall_s": round(train_s, 2), "samples": learner.samples,
                     "updates": learner.updates, "eval_wall_s": round(eval_s, 2)},
        "settings": settings.model_dump(mode="json"),
        "evaluations": evaluations,
        "curve": subsample(curve),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", nargs="+", choices=sorted(learners()), default=["ppo", "ptd"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=float, default=900.0,
                    help="training seconds per learner (evaluations excluded)")
    ap.add_argument("--eval-every", type=float, default=30.0,
                    help="training seconds between evaluations")
    args = ap.parse_args()
    out = {
        "benchmark": "time_to_walk",
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "mujoco": mujoco.__version__,
        },
        "task": TASK,
        "features": list(FEATURES),
        "seed": args.seed,
        "budget_s": args.budget,
        "eval_every_s": args.eval_every,
        "evaluation": {"task": TASK, **EVAL},
        "criterion": asdict(WalkCriterion()),
        "results": {},
    }
    for algo in args.algos:
        out["results"][algo] = time_to_walk(algo, args.seed, args.budget, args.eval_every)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
