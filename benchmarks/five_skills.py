"""The five-skill result of a PLAID run: the final policy against each task's own expert.

    python benchmarks/five_skills.py models/plaid/0 [--policy models/plaid.pt] \
        [--episodes 10] [--seconds 20] [--mixed-seconds 60] [--md docs/plaid_result.md]

For every task of the run's final evaluation step it evaluates, on the evaluation seed
(never a training seed):

- the final integrated policy (``--policy``, default: the policy the run's ``eval`` step
  evaluated) and the task's *expert*: the first learn step of the run that trained on that
  task (the policy at the end of the task's own training);
- under both reward presets, ``paper`` and ``terrainrl`` (the same episodes, rescored);
- retention = final / expert average reward (the paper's Table 1 "forgetting" is
  final - expert, relative: retention - 1);

and the final policy on the *mixed* terrain zero-shot for ``--mixed-seconds`` per episode
(falls, and the distance walked before a fall). Prints JSON; ``--md`` also writes the
Markdown tables the README quotes. The run's own per-step samples and wall-clock come
from its ``index.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from plaid_cli.evaluate import EVAL_SEED, evaluate  # noqa: E402
from plaid_cli.policy import artifact  # noqa: E402
from plaid_cli.runner.store import read_index  # noqa: E402
from plaid_cli.sim.rewards import make_reward_config  # noqa: E402

PRESETS = ("paper", "terrainrl")


def experts_of(steps: dict[str, dict]) -> dict[str, str]:
    """task -> id of the first finished learn step that trained on it (index order)."""
    out: dict[str, str] = {}
    for sid, rec in steps.items():
        if rec.get("kind") == "learn" and rec.get("finished"):
            for t in rec.get("tasks", []):
                out.setdefault(t, sid)
    return out


def final_of(run: Path, steps: dict[str, dict]) -> tuple[Path, list[str]]:
    """The policy the run's evaluation step evaluated, and its tasks."""
    evals = [sid for sid, r in steps.items() if r.get("kind") == "evaluate" and r.get("finished")]
    if not evals:
        sys.exit(f"error: {run} has no finished evaluation step; finish the run first")
    data = json.loads((run / f"{evals[-1]}.json").read_text())
    policy = data["results"][0]["policy"]
    tasks = list(dict.fromkeys(r["task"] for r in data["results"]))
    return run / f"{policy}.pt", tasks


def scored(policy, task: str, episodes: int, seconds: float) -> dict:
    """One evaluation, its average reward under every preset (same episodes)."""
    out = None
    for name in PRESETS:
        r = evaluate(policy, task, episodes=episodes, seconds=seconds, seed=EVAL_SEED,
                     reward=make_reward_config(name))
        if out is None:
            out = {k: r[k] for k in ("avg_reward", "falls", "distance", "speed",
                                     "time_survived", "per_episode")}
            out["avg_reward"] = {}
        out["avg_reward"][name] = round(r["avg_reward"], 4)
    return out


def markdown(res: dict) -> str:
    lines = [
        f"Final policy `{res['policy']}` against each task's expert, {res['episodes']} "
        f"episodes x {res['seconds']:g} s per task, evaluation seed {EVAL_SEED}.",
        "",
        "| task | final (paper) | expert (paper) | retention | final (terrainrl) "
        "| expert (terrainrl) | retention | falls final | falls expert |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for t, r in res["tasks"].items():
        f, e = r["final"], r["expert"]
        row = [t]
        for name in PRESETS:
            row += [f"{f['avg_reward'][name]:.3f}", f"{e['avg_reward'][name]:.3f}",
                    f"{r['retention'][name]:.1%}"]
        row += [f"{f['falls']}/{res['episodes']}", f"{e['falls']}/{res['episodes']}"]
        lines.append("| " + " | ".join(row) + " |")
    m = res["mixed"]
    d = m["per_episode"]["distance"]
    lines += [
        "",
        f"Mixed terrain, zero-shot, {res['episodes']} episodes x {res['mixed_seconds']:g} s: "
        f"{m['crossed']}/{res['episodes']} walked the whole time without falling, "
        f"{m['falls']} fell; distance walked per episode (m): "
        + ", ".join(f"{x:.1f}" for x in d) + ".",
        "",
        "| step | kind | samples | wall-clock s |",
        "|---|---|---|---|",
    ]
    for sid, s in res["steps"].items():
        lines.append(f"| {sid} | {s['kind']} | {s['samples']:,} | {s['wall_time_s']:.0f} |")
    tot = res["total"]
    lines.append(f"| **total** | | {tot['samples']:,} | {tot['wall_time_s']:.0f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="a run directory, e.g. models/plaid/0")
    ap.add_argument("--policy", type=Path, help="the final policy (default: the eval step's)")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--mixed-seconds", type=float, default=60.0)
    ap.add_argument("--md", type=Path, help="also write the Markdown tables here")
    args = ap.parse_args(argv)

    steps = read_index(args.run / "index.json")["steps"]
    final_path, tasks = final_of(args.run, steps)
    final_path = args.policy or final_path
    final, _ = artifact.load_policy(final_path)
    experts = experts_of(steps)
    res: dict = {"run": str(args.run), "policy": str(final_path), "episodes": args.episodes,
                 "seconds": args.seconds, "mixed_seconds": args.mixed_seconds, "tasks": {}}
    for t in tasks:
        expert, _ = artifact.load_policy(args.run / f"{experts[t]}.pt")
        f = scored(final, t, args.episodes, args.seconds)
        e = scored(expert, t, args.episodes, args.seconds)
        res["tasks"][t] = {
            "expert_step": experts[t], "final": f, "expert": e,
            "retention": {n: round(f["avg_reward"][n] / max(e["avg_reward"][n], 1e-9), 4)
                          for n in PRESETS},
        }
    m = scored(final, "mixed", args.episodes, args.mixed_seconds)
    m["crossed"] = sum(not fell for fell in m["per_episode"]["fell"])
    res["mixed"] = m
    res["steps"] = {sid: {"kind": r["kind"], "samples": int(r.get("samples", 0)),
                          "wall_time_s": float(r.get("wall_time_s", 0.0))}
                    for sid, r in steps.items() if r.get("finished")}
    res["total"] = {"samples": sum(s["samples"] for s in res["steps"].values()),
                    "wall_time_s": round(sum(s["wall_time_s"] for s in res["steps"].values()), 1)}
    if args.md:
        args.md.parent.mkdir(parents=True, exist_ok=True)
        args.md.write_text(markdown(res))
    print(json.dumps(res, indent=2))
    return res


if __name__ == "__main__":
    main()
