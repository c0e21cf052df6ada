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
episodes, subsampled to at most 100 points. ``--set ALGO.KEY=VALUE`` changes one
learner setting (a YAML/JSON value; e.g. ``--set ptd.batch_size=256``) for an experiment;
the settings in use are in each result's ``settings``. Usage:

    python benchmarks/time_to_walk.py [--algos ppo ptd] [--seed 0] [--budget 900]
        [--eval-every 30] [--max-samples N] [--eval-every-samples N] [--set ptd.KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from dataclasses import asdict

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import mujoco  # noqa: E402
import torch  # noqa: E402
import yaml  # noqa: E402

from common import train_until  # noqa: E402  (benchmarks/common.py)
from plaid_cli.evaluate import WalkCriterion  # noqa: E402
from plaid_cli.policy.networks import ActorCritic, NetworkSpec  # noqa: E402

TASK = "flat"
FEATURES = ("character",)
EVAL = {"episodes": 10, "seconds": 20.0}


def time_to_walk(algo: str, seed: int, budget: float, eval_every: float,
                 settings: dict | None = None, max_samples: int | None = None,
                 eval_every_samples: int | None = None) -> dict:
    torch.manual_seed(seed)
    policy = ActorCritic(NetworkSpec(features=FEATURES))
    r = train_until(policy, TASK, algo, seed, budget, eval_every, WalkCriterion().holds, EVAL,
                    settings=settings, max_samples=max_samples,
                    eval_every_samples=eval_every_samples)
    r["result"] = "walks" if r["result"] == "reached" else r["result"]
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", nargs="+", choices=["ppo", "ptd"], default=["ppo", "ptd"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=float, default=900.0,
                    help="training seconds per learner (evaluations excluded)")
    ap.add_argument("--eval-every", type=float, default=30.0,
                    help="training seconds between evaluations")
    ap.add_argument("--max-samples", type=int, default=None,
                    help="also stop after this many training samples")
    ap.add_argument("--eval-every-samples", type=int, default=None,
                    help="evaluate every this many samples instead of every --eval-every "
                    "seconds (comparisons of learning speed that a busy machine cannot skew)")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="ALGO.KEY=VALUE", help="a learner setting, e.g. ptd.batch_size=256")
    args = ap.parse_args()
    overrides: dict[str, dict] = {}
    for item in args.overrides:
        key, sep, value = item.partition("=")
        algo, dot, name = key.partition(".")
        if not (sep and dot and name):
            ap.error(f"--set wants ALGO.KEY=VALUE, got {item!r}")
        overrides.setdefault(algo, {})[name] = yaml.safe_load(value)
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
        "max_samples": args.max_samples,
        "eval_every_samples": args.eval_every_samples,
        "evaluation": {"task": TASK, **EVAL},
        "criterion": asdict(WalkCriterion()),
        "results": {},
    }
    for algo in args.algos:
        out["results"][algo] = time_to_walk(algo, args.seed, args.budget, args.eval_every,
                                            overrides.get(algo), args.max_samples,
                                            args.eval_every_samples)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
