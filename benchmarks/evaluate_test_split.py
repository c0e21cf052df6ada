"""Committed run records re-evaluated on the *test* split (evaluation only, no training).

    python benchmarks/evaluate_test_split.py models/plaid_reset_std/{0,1,2} models/plaid/{0,1,2} ... \
        [--episodes 50] [--seconds 20] [--long-seconds 100] [--long-episodes 50] \
        [--mixed-episodes 10] [--mixed-seconds 60] [--phases final,mixed,experts,long] \
        [--out docs/results/test_split.json]

Every figure of the committed tables so far came from the *validation* split (the seed the
defaults and probes were chosen on). This script scores the same final policies on the
*test* split (``plaid_cli.evaluate.SPLITS``), with enough episodes that the evaluation's
own noise (its standard error, reported) is small beside the differences being ranked:

- ``final``: each run's final policy (the one its ``evaluate`` step scored) on each of its
  tasks, ``--episodes`` x ``--seconds``;
- ``mixed``: that policy on the mixed terrain, zero-shot, ``--mixed-episodes`` x
  ``--mixed-seconds``;
- ``experts``: each task's expert (the run's first learn step on it, where its policy is
  committed), as ``final``, for retention = final / expert;
- ``long``: the final policy with the paper's episodes of up to ``--long-seconds`` (100 s),
  ``--long-episodes`` per task: falls, time survived and the distance walked before a fall.

The phases run in the order given, every run before the next phase, so the cheapest and
widest figures come first. The JSON is rewritten (atomically) after every evaluation and an
evaluation already in it is not run again: a stopped run continues with the same command.
Each entry records its policy's sha256, so a policy that changed is evaluated afresh.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from plaid_cli import fileio  # noqa: E402
from plaid_cli.evaluate import SPLITS, evaluate  # noqa: E402
from plaid_cli.policy import artifact  # noqa: E402
from plaid_cli.runner.store import RunStore  # noqa: E402
from plaid_cli.sim.rewards import make_reward_config  # noqa: E402

PHASES = ("final", "mixed", "experts", "long")
#: the reward preset the committed runs trained and were scored with (the default)
REWARD = "paper"
FIGURES = ("avg_reward", "avg_reward_se", "falls", "episodes", "seconds", "distance",
           "time_survived", "speed", "split", "seed")


def final_of(store: RunStore) -> tuple[str, Path, list[str]] | None:
    """(step id, file, tasks) of the policy the run's last evaluate step scored."""
    evals = [s for s, r in store.records.items()
             if r.get("kind") == "evaluate" and r.get("finished")]
    if not evals:
        return None
    data = json.loads(store.artifact_file(evals[-1]).read_text())
    step = data["results"][-1]["policy"]
    tasks = list(dict.fromkeys(r["task"] for r in data["results"] if r["policy"] == step))
    return step, store.artifact_file(step), tasks


def experts_of(store: RunStore) -> dict[str, str]:
    """task -> the first finished learn step that trained on that task alone."""
    out: dict[str, str] = {}
    for sid, rec in store.records.items():
        if rec.get("kind") == "learn" and rec.get("finished") and len(rec.get("tasks", [])) == 1:
            out.setdefault(rec["tasks"][0], sid)
    return out


class Results:
    """The JSON file, rewritten after every entry."""

    def __init__(self, path: Path):
        self.path = path
        self.data: dict = {"split": "test", "seed": SPLITS["test"], "runs": {}}
        if path.exists():
            self.data = json.loads(path.read_text())

    def get(self, run: str, key: str, sha: str) -> dict | None:
        e = self.data["runs"].get(run, {}).get(key)
        return e if e is not None and e.get("sha256") == sha else None

    def put(self, run: str, key: str, entry: dict) -> None:
        self.data["runs"].setdefault(run, {})[key] = entry
        fileio.write_json(self.path, self.data)


def _score(results: Results, run: str, key: str, path: Path, task: str, episodes: int,
           seconds: float, reward: str, extra: dict) -> dict:
    sha = artifact.read_manifest(path)["sha256"]
    done = results.get(run, key, sha)
    if done is not None:
        return done
    pol, _ = artifact.load_policy(path)
    t0 = time.monotonic()
    r = evaluate(pol, task, episodes=episodes, seconds=seconds, seed=SPLITS["test"],
                 reward=make_reward_config(reward))
    entry = {k: r[k] for k in FIGURES}
    fell = r["per_episode"]["fell"]
    dist = r["per_episode"]["distance"]
    entry.update(task=task, sha256=sha, policy=str(path), reward=reward, **extra,
                 crossed=int(len(fell) - sum(fell)),
                 distance_before_fall=(round(sum(d for d, f in zip(dist, fell) if f)
                                             / max(sum(fell), 1), 3) if any(fell) else None),
                 eval_wall_s=round(time.monotonic() - t0, 1))
    results.put(run, key, entry)
    print(f"{run} {key}: {entry['avg_reward']:.3f} ± {entry['avg_reward_se']:.3f}, falls "
          f"{entry['falls']}/{episodes} ({entry['eval_wall_s']:.0f} s)", file=sys.stderr,
          flush=True)
    return entry


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run directories, e.g. models/plaid/0")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--long-episodes", type=int, default=50)
    ap.add_argument("--long-seconds", type=float, default=100.0)
    ap.add_argument("--mixed-episodes", type=int, default=10)
    ap.add_argument("--mixed-seconds", type=float, default=60.0)
    ap.add_argument("--phases", default=",".join(PHASES),
                    help=f"comma-separated, in order: {', '.join(PHASES)}")
    ap.add_argument("--out", type=Path, default=Path("docs/results/test_split.json"))
    args = ap.parse_args(argv)
    phases = [p for p in args.phases.split(",") if p]
    unknown = [p for p in phases if p not in PHASES]
    if unknown:
        ap.error(f"unknown phases {unknown}; the phases are {', '.join(PHASES)}")
    import torch

    torch.set_num_threads(1)
    results = Results(args.out)
    command = "python " + " ".join(
        ["benchmarks/evaluate_test_split.py", *(argv if argv is not None else sys.argv[1:])])
    # every invocation that added to the file, in order (a later one may add phases)
    commands = results.data.setdefault("commands", [])
    old = results.data.pop("command", None)  # files of the first version kept one
    if old is not None and old not in commands:
        commands.insert(0, old)
    if command not in commands:
        commands.append(command)
    stores = {}
    for d in args.runs:
        store = RunStore(d)
        if final_of(store) is None:
            print(f"{d}: no finished evaluate step; skipped", file=sys.stderr)
            continue
        stores[d.as_posix()] = store
    for phase in phases:
        for run, store in stores.items():
            step, path, tasks = final_of(store)
            reward = REWARD
            if phase == "final":
                for t in tasks:
                    _score(results, run, f"final/{t}/{args.seconds:g}s", path, t,
                           args.episodes, args.seconds, reward, {"step": step})
            elif phase == "mixed":
                _score(results, run, f"final/mixed/{args.mixed_seconds:g}s", path, "mixed",
                       args.mixed_episodes, args.mixed_seconds, reward, {"step": step})
            elif phase == "long":
                for t in tasks:
                    _score(results, run, f"final/{t}/{args.long_seconds:g}s", path, t,
                           args.long_episodes, args.long_seconds, reward, {"step": step})
            elif phase == "experts":
                for t, sid in experts_of(store).items():
                    if t in tasks and store.verify(sid) is None:
                        _score(results, run, f"expert/{t}/{args.seconds:g}s",
                               store.artifact_file(sid), t, args.episodes, args.seconds,
                               reward, {"step": sid})
    return results.data


if __name__ == "__main__":
    main()
