"""Distillation of task experts into one student: retention per task, samples, wall time;
prints JSON.

Each expert is evaluated on its own task (``--episodes`` x ``--seconds``, the evaluation
seed); then a student (initialised from ``--init`` or the newest expert, as ``plaid
distill``) is distilled by multi-task DAgger and evaluated every ``--eval-every``
training seconds on every task, until it keeps ``--retention`` (default 95%) of each
expert's average reward, or ``--budget`` training seconds pass. Reports the samples and
training wall time at that point next to the samples each expert took to train (from its
manifest). Usage:

    python benchmarks/distill.py --experts flat=models/flat.pt incline=models/incline.pt
        [--retention 0.95] [--budget 900] [--eval-every 60] [--set key=value ...]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402

from plaid_cli.evaluate import evaluate  # noqa: E402
from plaid_cli.learn.base import make_settings  # noqa: E402
from plaid_cli.learn.distill import DistillSettings, Distiller, Expert, check_experts  # noqa: E402
from plaid_cli.cli_args import parse_set  # noqa: E402
from plaid_cli.learn.train import _split_tasks  # noqa: E402
from plaid_cli.policy import artifact  # noqa: E402
from plaid_cli.sim.vec import VecBiped  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experts", nargs="+", required=True, help="task=policy.pt ...")
    ap.add_argument("--init", default=None)
    ap.add_argument("--retention", type=float, default=0.95)
    ap.add_argument("--budget", type=float, default=900.0)
    ap.add_argument("--eval-every", type=float, default=60.0)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs="*", default=[])
    args = ap.parse_args()
    torch.set_num_threads(1)
    ev = {"episodes": args.episodes, "seconds": args.seconds}

    experts, expert_info = [], {}
    for item in args.experts:
        task, path = item.split("=", 1)
        pol, man = artifact.load_policy(path)
        experts.append(Expert(task, pol, man["sha256"]))
        r = evaluate(pol, task, **ev)
        expert_info[task] = {"path": path, "samples": man["samples"],
                             "wall_time_s": man["wall_time_s"], "avg_reward": r["avg_reward"],
                             "falls": r["falls"]}
    init = args.init or max((i.split("=", 1)[1] for i in args.experts),
                            key=lambda p: artifact.read_manifest(p)["created"])
    student, _ = artifact.load_policy(init)
    check_experts(student, experts, init)
    st = make_settings(DistillSettings, parse_set(args.set), "distill")
    tasks = [e.task for e in experts]
    env = VecBiped(st.num_envs, _split_tasks(tasks, st.num_envs), seed=args.seed)
    d = Distiller(student, experts, env, st, seed=args.seed)

    train_s, next_eval, evaluations, success = 0.0, args.eval_every, [], None
    while train_s < args.budget:
        t = time.perf_counter()
        d.iterate()
        train_s += time.perf_counter() - t
        if train_s >= next_eval or train_s >= args.budget:
            next_eval = train_s + args.eval_every
            row = {"samples": d.samples, "wall_s": round(train_s, 1), "tasks": {}}
            for task in tasks:
                r = evaluate(student, task, **ev)
                ret = r["avg_reward"] / max(expert_info[task]["avg_reward"], 1e-9)
                row["tasks"][task] = {"avg_reward": round(r["avg_reward"], 4),
                                      "retention": round(ret, 4), "falls": r["falls"]}
            evaluations.append(row)
            if all(v["retention"] >= args.retention for v in row["tasks"].values()):
                success = row
                break
    env.close()
    last = evaluations[-1] if evaluations else None
    out = {
        "benchmark": "distill",
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "experts": expert_info, "init": init, "settings": st.model_dump(mode="json"),
        "retention_target": args.retention, "evaluation": ev,
        "result": "reached" if success else "not reached",
        "samples": success["samples"] if success else None,
        "wall_s": success["wall_s"] if success else None,
        "final": last,
        "fewer_samples_than_each_expert": (
            all(success["samples"] < e["samples"] for e in expert_info.values())
            if success else None
        ),
        "evaluations": evaluations,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
