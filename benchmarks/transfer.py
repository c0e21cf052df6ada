"""Transfer vs learning from scratch on a new task: samples and wall-clock to the same
reward; prints JSON.

PLAID's acquisition step: the flat walker gets terrain inputs by input injection and is
fine-tuned on the new task (``transfer``); the baseline is a fresh sighted policy trained
on the same task (``scratch``). Both use the same learner settings and seed; every
``--eval-every`` training seconds the policy is evaluated (``--episodes`` x
``--seconds``) and the run stops when the average reward reaches ``--target`` (or at
``--budget`` training seconds). Usage:

    python benchmarks/transfer.py --from models/flat.pt [--task incline] [--target 0.7]
        [--budget 600] [--eval-every 30] [--algo ppo] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import platform

from common import train_until  # benchmarks/common.py

import torch  # noqa: E402

from plaid_cli.policy import artifact  # noqa: E402
from plaid_cli.policy.inject import inject  # noqa: E402
from plaid_cli.policy.networks import ActorCritic  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="init", required=True, help="the blind source policy")
    ap.add_argument("--task", default="incline")
    ap.add_argument("--target", type=float, default=0.7, help="average reward to reach")
    ap.add_argument("--budget", type=float, default=600.0, help="training seconds per run")
    ap.add_argument("--eval-every", type=float, default=30.0)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--algo", default="ppo")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    source, manifest = artifact.load_policy(args.init)
    sighted = source if source.spec.sighted else inject(source, ["terrain"], seed=args.seed)
    torch.manual_seed(args.seed)
    scratch = ActorCritic(sighted.spec)  # the same design, fresh weights
    ev = {"episodes": args.episodes, "seconds": args.seconds}
    holds = lambda r: r["avg_reward"] >= args.target  # noqa: E731
    runs = {}
    for name, pol in (("transfer", sighted), ("scratch", scratch)):
        runs[name] = train_until(pol, args.task, args.algo, args.seed, args.budget,
                                 args.eval_every, holds, ev)
    t, s = runs["transfer"], runs["scratch"]
    out = {
        "benchmark": "transfer",
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "source": {"path": args.init, "sha256": manifest["sha256"], "tasks": manifest["tasks"]},
        "task": args.task, "target_avg_reward": args.target, "algo": args.algo,
        "seed": args.seed, "budget_s": args.budget, "evaluation": ev,
        "results": runs,
        "samples_ratio_scratch_over_transfer": (
            s["samples"] / max(t["samples"], 1) if t["samples"] is not None
            and s["samples"] is not None else None
        ),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
