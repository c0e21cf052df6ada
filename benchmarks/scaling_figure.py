"""The paper's scaling figure: MultiTasker and PLAID integrating 3, 4 and 5 tasks.

    python benchmarks/scaling_figure.py [--models models] \
        [--methods multitasker,plaid_reset_std,plaid] [--split validation] \
        [--episodes 10] [--seconds 20] [--bins 25] [--out-dir docs/results] [--no-png]

From the committed run records only (no training). For each method (``models/<method>/*``)
and each integration stage, the step that holds 3, 4 or 5 tasks (MultiTasker: the learn
step ``learn-flat+incline+steps`` and its successors; PLAID: the distill step
``distill-flat+incline+steps`` and its successors; found by kind and task count, not by
name):

- its learning curve: the step's metrics rows (``<step>.metrics.jsonl``, read with
  ``plaid_cli.report.curve``), per task (``charts/avg_reward/<task>``: the training
  episodes' reward per step over the 256-step limit, a fall counting 0 for the rest) and
  averaged over the stage's tasks, in ``--bins`` bins of the step's samples, mean and
  sample std over the seeds that have the file; for distillation also
  ``charts/expert_acted`` (the share of actions the experts took: DAgger's rollouts are
  driven by the experts at first, so its training reward is not the student's alone);
- its policy, where the file is committed and intact, evaluated with
  ``plaid_cli.evaluate.evaluate`` on every task of the stage (``--episodes`` x ``--seconds``
  on ``--split``, the run's reward preset).

Writes ``scaling.json`` (every number, the command, the evaluation settings),
``scaling.md`` (a table per stage and a reading) and ``scaling.png`` in ``--out-dir``.
Evaluations are cached in the JSON under the policy's sha256 and its settings, and the
JSON is rewritten after each one: a rerun (or a stopped run continued) evaluates only what
is missing, and a policy whose bytes changed is evaluated afresh. Stdout: a JSON summary
(the average over the tasks so far, per method and stage).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402

from plaid_cli import fileio, report  # noqa: E402
from plaid_cli.errors import PlaidError  # noqa: E402
from plaid_cli.evaluate import SPLITS, evaluate, split_seed  # noqa: E402

#: the stages of the paper's figure: the number of tasks integrated
STAGES = (3, 4, 5)
METHODS = ("multitasker", "plaid_reset_std", "plaid")
LABELS = {
    "multitasker": "MultiTasker",
    "plaid_reset_std": "PLAID (std reset; shipped)",
    "plaid": "PLAID (inherited std)",
}
TASK_ORDER = ("flat", "incline", "steps", "slopes", "gaps")
FIGURES = ("avg_reward", "avg_reward_se", "falls", "episodes", "seconds", "split", "seed",
           "distance", "time_survived", "speed")
#: the share of the step's samples at its end whose rows make the "end of training" figure
END_FRACTION = 0.1


def _num(x: float | None, digits: int = 4) -> float | None:
    """A JSON number: rounded, NaN as null."""
    return None if x is None or not math.isfinite(x) else round(float(x), digits)


def _seed_key(d: Path) -> tuple:
    return (0, int(d.name), "") if d.name.isdigit() else (1, 0, d.name)


def run_dirs(models: Path, method: str) -> list[Path]:
    base = models / method
    if not base.is_dir():
        raise PlaidError(f"{base}: no run records of {method!r} (expected run directories "
                         f"{base}/<seed>/index.json)")
    dirs = sorted((d for d in base.iterdir() if (d / "index.json").is_file()), key=_seed_key)
    if not dirs:
        raise PlaidError(f"{base}: no run directory with an index.json in it")
    return dirs


def integration_steps(run: report.RunSummary) -> dict[int, str]:
    """Number of tasks -> the finished step that integrates them: a distill step, or a
    learn step on two tasks or more (a MultiTasker stage)."""
    out: dict[int, str] = {}
    for sid in sorted(run.steps, key=lambda s: run.steps[s].get("started", "")):
        rec = run.steps[sid]
        n = len(rec.get("tasks") or [])
        if not rec.get("finished") or n not in STAGES:
            continue
        if rec.get("kind") == "distill" or (rec.get("kind") == "learn" and n >= 2):
            if n in out:
                raise PlaidError(f"{run.dir}/index.json: steps {out[n]!r} and {sid!r} both "
                                 f"integrate {n} tasks; which is the stage is ambiguous")
            out[n] = sid
    return out


# ---------------------------------------------------------------------------------------
# curves


def _binned(xs: np.ndarray, ys: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of ys per bin of xs (bins closed on the right, the first one on both sides);
    NaN for an empty bin."""
    out = np.full(len(edges) - 1, np.nan)
    if len(xs) == 0:
        return out
    idx = np.clip(np.searchsorted(edges, xs, side="left") - 1, 0, len(edges) - 2)
    for b in range(len(out)):
        sel = idx == b
        if sel.any():
            out[b] = ys[sel].mean()
    return out


def _series(rows: list[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
    pts = [(r["samples"], r[key]) for r in rows if key in r]
    return (np.array([p[0] for p in pts], dtype=float), np.array([p[1] for p in pts],
                                                                 dtype=float))


def _over_seeds(per_seed: list[np.ndarray]) -> dict:
    a = np.array(per_seed)
    n = np.sum(np.isfinite(a), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, np.nansum(a, axis=0) / np.maximum(n, 1), np.nan)
        dev = np.where(np.isfinite(a), a - mean, 0.0)
        std = np.where(n > 1, np.sqrt((dev ** 2).sum(0) / np.maximum(n - 1, 1)), np.nan)
    return {"mean": [_num(v, 3) for v in mean], "std": [_num(v, 3) for v in std],
            "n": [int(v) for v in n]}


def _end_value(xs: np.ndarray, ys: np.ndarray, end: float) -> float:
    sel = xs >= (1.0 - END_FRACTION) * end
    return float(ys[sel].mean()) if sel.any() else math.nan


def stage_curves(rows_by_seed: dict[str, list[dict]], tasks: list[str], bins: int) -> dict:
    """The stage's binned curves over the seeds given (seed -> its metrics rows)."""
    end = max(rows[-1]["samples"] for rows in rows_by_seed.values())
    edges = np.linspace(0.0, float(end), bins + 1)
    per_task: dict[str, list[np.ndarray]] = {t: [] for t in tasks}
    average, acted, at_end = [], [], {t: [] for t in tasks}
    for rows in rows_by_seed.values():
        seed_end = float(rows[-1]["samples"])
        for t in tasks:
            xs, ys = _series(rows, f"charts/avg_reward/{t}")
            per_task[t].append(_binned(xs, ys, edges))
            at_end[t].append(_end_value(xs, ys, seed_end))
        # the mean over the stage's tasks, in the bins where every task has a value
        average.append(np.array([per_task[t][-1] for t in tasks]).mean(0))
        xs, ys = _series(rows, "charts/expert_acted")
        if len(xs):
            acted.append(_binned(xs, ys, edges))
    out = {
        "samples": int(end),
        "x": [int(round(v)) for v in (edges[:-1] + edges[1:]) / 2],
        "tasks": {t: _over_seeds(per_task[t]) for t in tasks},
        "average": _over_seeds(average),
        "end_of_training": {},
    }
    for t in tasks:
        v = np.array(at_end[t])
        v = v[np.isfinite(v)]
        out["end_of_training"][t] = {
            "mean": _num(v.mean()) if len(v) else None,
            "std": _num(v.std(ddof=1)) if len(v) > 1 else None, "n": int(len(v))}
    if acted:
        out["expert_acted"] = _over_seeds(acted)
    return out


# ---------------------------------------------------------------------------------------
# evaluations


class Results:
    """The JSON file; evaluations cached by policy sha256, rewritten after each one."""

    def __init__(self, path: Path):
        self.path = path
        self.data: dict = {}
        if path.exists():
            try:
                self.data = json.loads(path.read_text())
            except (OSError, ValueError) as e:
                raise PlaidError(f"{path}: cannot read the earlier results ({e}); move it "
                                 "away to start afresh") from None
        self.cache: dict = self.data.get("evaluations") or {}
        self.data["evaluations"] = self.cache

    def save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fileio.write_text(self.path, dumps(self.data))


def _leaf(v) -> bool:
    return not isinstance(v, (dict, list))


def _dump(v, ind: int) -> str:
    if isinstance(v, list) and all(_leaf(x) for x in v):
        return json.dumps(v)
    if isinstance(v, dict) and all(_leaf(x) or isinstance(x, list) and all(map(_leaf, x))
                                   for x in v.values()):
        one = json.dumps(v)
        if len(one) <= 400:  # an evaluation entry, a seed's figures
            return one
    pad, inner = " " * ind, " " * (ind + 1)
    if isinstance(v, list):
        return "[\n" + ",\n".join(inner + _dump(x, ind + 1) for x in v) + "\n" + pad + "]"
    if isinstance(v, dict):
        if not v:
            return "{}"
        return "{\n" + ",\n".join(f"{inner}{json.dumps(k)}: {_dump(x, ind + 1)}"
                                   for k, x in v.items()) + "\n" + pad + "}"
    return json.dumps(v)


def dumps(data: dict) -> str:
    """Indented JSON with each list of scalars, and each mapping of scalars and such lists
    up to 400 characters, on one line (the curves would otherwise take a line per
    number)."""
    return _dump(data, 0) + "\n"


def _eval_key(task: str, split: str, episodes: int, seconds: float, reward: str) -> str:
    return f"{task}|{split}|{episodes}x{seconds:g}s|{reward}"


def evaluate_policy(results: Results, path: Path, tasks: list[str], *, split: str,
                    episodes: int, seconds: float, reward: str, label: str) -> dict:
    """task -> evaluation entry of the policy at path (from the cache when there)."""
    from plaid_cli.policy import artifact
    from plaid_cli.sim.rewards import make_reward_config

    sha = artifact.read_manifest(path)["sha256"]
    mine = results.cache.setdefault(sha, {})
    out, pol = {}, None
    for t in tasks:
        key = _eval_key(t, split, episodes, seconds, reward)
        if key not in mine:
            if pol is None:
                pol, _ = artifact.load_policy(path)
            t0 = time.monotonic()
            r = evaluate(pol, t, episodes=episodes, seconds=seconds, seed=split_seed(split),
                         reward=make_reward_config(reward))
            entry = {k: (_num(r[k], 5) if isinstance(r[k], float) else r[k])
                     for k in FIGURES}
            entry.update(per_episode_avg_reward=r["per_episode"]["avg_reward"],
                         eval_wall_s=round(time.monotonic() - t0, 1))
            mine[key] = entry
            results.save()
            print(f"{label} {t}: {entry['avg_reward']:.3f} ± {entry['avg_reward_se']:.3f}, "
                  f"falls {entry['falls']}/{episodes} ({entry['eval_wall_s']:.0f} s)",
                  file=sys.stderr, flush=True)
        out[t] = dict(mine[key], sha256=sha)
    return out


def _at_training(own: dict | None, episodes: int, seconds: float, split: str) -> float | None:
    """The step's own evaluation of the task when it was trained, where its settings are
    these (training evaluates on the validation split)."""
    if not isinstance(own, dict) or split != "validation":
        return None
    if own.get("episodes") != episodes or own.get("seconds") != seconds:
        return None
    return _num(own["avg_reward"])


def _summary(per_seed: dict[str, dict[str, dict]], tasks: list[str]) -> dict:
    """Over the evaluated seeds: per task mean and std over seeds, falls and episodes
    summed; the average over tasks per seed, then its mean and std."""
    if not per_seed:
        return {}
    out: dict = {"tasks": {}, "seeds": list(per_seed)}
    for t in tasks:
        v = np.array([e[t]["avg_reward"] for e in per_seed.values()])
        out["tasks"][t] = {
            "avg_reward": _num(v.mean()), "std_over_seeds": _num(v.std(ddof=1))
            if len(v) > 1 else None,
            "falls": int(sum(e[t]["falls"] for e in per_seed.values())),
            "episodes": int(sum(e[t]["episodes"] for e in per_seed.values()))}
    avg = np.array([np.mean([e[t]["avg_reward"] for t in tasks]) for e in per_seed.values()])
    out["average"] = {"per_seed": {s: _num(a) for s, a in zip(per_seed, avg)},
                      "mean": _num(avg.mean()),
                      "std_over_seeds": _num(avg.std(ddof=1)) if len(avg) > 1 else None}
    return out


# ---------------------------------------------------------------------------------------
# the whole


def _seed_info(r: report.RunSummary, sid: str, tasks: list[str], rows: list[dict],
               results: Results, settings: dict) -> dict:
    """One seed's part of a stage: the step, what it cost, its policy's evaluation."""
    from plaid_cli.runner.store import RunStore

    rec = r.steps[sid]
    # what the stage cost: the step, and the single-task experts it distilled that were
    # trained for it (PLAID's transfer to the new task)
    experts = [p for p in rec.get("parents") or []
               if (r.steps.get(p) or {}).get("kind") == "learn"
               and len(r.steps[p].get("tasks") or []) == 1]
    store = RunStore(r.dir)
    why = store.verify(sid)
    info: dict = {"run": r.dir.as_posix(), "step": sid, "samples": rec.get("samples"),
                  "expert_steps": experts,
                  "expert_samples": sum(int(r.steps[p].get("samples") or 0) for p in experts),
                  "curve": bool(rows), "policy": store.artifact_file(sid).as_posix(),
                  "policy_committed": why is None}
    if why is not None:
        info["policy_missing"] = why
        return info
    reward = r.reward if r.reward != "unknown" else "paper"
    ev = evaluate_policy(results, store.artifact_file(sid), tasks, reward=reward,
                         label=f"{info['run']} {sid}", **settings)
    own = rec.get("evaluation") or {}  # the step's own evaluation when it was trained
    info["sha256"] = next(iter(ev.values()))["sha256"]
    info["evaluation"] = {
        t: {"avg_reward": _num(e["avg_reward"]), "avg_reward_se": _num(e["avg_reward_se"]),
            "falls": e["falls"], "episodes": e["episodes"],
            "at_training": _at_training(own.get(t), **settings)}
        for t, e in ev.items()}
    return info


def _stage(method: str, runs: list[report.RunSummary], n: int, results: Results,
           settings: dict, bins: int) -> dict | None:
    """The n-task stage of a method over its runs; None where no run has one."""
    steps = {r.dir: integration_steps(r) for r in runs}
    have = [r for r in runs if n in steps[r.dir]]
    if not have:
        return None
    tasks_sets = {tuple(r.steps[steps[r.dir][n]]["tasks"]) for r in have}
    if len(tasks_sets) > 1:
        raise PlaidError(f"{method}: the {n}-task stage holds other tasks in other seeds "
                         f"({sorted(tasks_sets)}); compare like with like")
    tasks = list(next(iter(tasks_sets)))
    st: dict = {"tasks": tasks, "steps": sorted({steps[r.dir][n] for r in have}),
                "seeds": {}}
    rows_by_seed = {}
    for r in have:
        sid = steps[r.dir][n]
        rows = [p["row"] for p in report.curve(r) if p["step"] == sid]
        if rows:
            rows_by_seed[str(r.seed)] = rows
        st["seeds"][str(r.seed)] = _seed_info(r, sid, tasks, rows, results, settings)
    st["curve_seeds"] = list(rows_by_seed)
    st["eval_seeds"] = [s for s, i in st["seeds"].items() if i["policy_committed"]]
    st["no_stage"] = [r.dir.as_posix() for r in runs if n not in steps[r.dir]]
    if rows_by_seed:
        st["curve"] = stage_curves(rows_by_seed, tasks, bins)
    st["eval"] = _summary({s: st["seeds"][s]["evaluation"] for s in st["eval_seeds"]}, tasks)
    return st


def build(models: Path, methods: list[str], out_dir: Path, split: str, episodes: int,
          seconds: float, bins: int, command: str) -> dict:
    split_seed(split)  # a ValueError naming the splits
    results = Results(out_dir / "scaling.json")
    data = results.data
    data.update(command=command, split=split, split_seed=SPLITS[split], episodes=episodes,
                seconds=seconds, bins=bins, end_fraction=END_FRACTION, stages=list(STAGES))
    data["methods"] = {}
    settings = {"split": split, "episodes": episodes, "seconds": seconds}
    for method in methods:
        runs = [report.load_run(d) for d in run_dirs(models, method)]
        m = data["methods"][method] = {"label": LABELS.get(method, method),
                                       "runs": [r.dir.as_posix() for r in runs],
                                       "stages": {}}
        for n in STAGES:
            st = _stage(method, runs, n, results, settings, bins)
            if st is not None:
                m["stages"][str(n)] = st
    # only the evaluations some stage uses now (a changed policy's old ones go)
    used = {i["sha256"] for m in data["methods"].values() for st in m["stages"].values()
            for i in st["seeds"].values() if "sha256" in i}
    for sha in [s for s in results.cache if s not in used]:
        del results.cache[sha]
    results.save()
    return data


# ---------------------------------------------------------------------------------------
# the page and the figure


def _ms(mean: float | None, spread: float | None) -> str:
    if mean is None:
        return "—"
    return f"{mean:.3f}" if spread is None else f"{mean:.3f} ± {spread:.3f}"


def _seeds(seeds: list[str]) -> str:
    if not seeds:
        return "no seed"
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(seeds)


def _seeds_line(method: str, st: dict) -> str:
    miss = [f"{s} ({i['policy_missing']}: `{i['policy']}`)" for s, i in st["seeds"].items()
            if not i["policy_committed"]]
    line = (f"- {LABELS.get(method, method)}: curves over {_seeds(st['curve_seeds'])}; "
            f"evaluated: {_seeds(st['eval_seeds'])}")
    if miss:
        line += "; not evaluated: seed " + "; seed ".join(miss)
    if st.get("no_stage"):
        line += "; no such stage in " + ", ".join(f"`{d}`" for d in st["no_stage"])
    return line + "."


def _stage_table(data: dict, n: int) -> list[str]:
    tasks = next(m["stages"][str(n)]["tasks"] for m in data["methods"].values()
                 if str(n) in m["stages"])
    out = ["| method, seed | " + " | ".join(tasks) + " | average |",
           "|---" * (len(tasks) + 2) + "|"]
    for method, m in data["methods"].items():
        st = m["stages"].get(str(n))
        if st is None:
            continue
        label = LABELS.get(method, method)
        for s in st["eval_seeds"]:
            ev = st["seeds"][s]["evaluation"]
            cells = [f"{ev[t]['avg_reward']:.3f} ± {ev[t]['avg_reward_se']:.3f} "
                     f"({ev[t]['falls']}/{ev[t]['episodes']})" for t in tasks]
            out.append(f"| {label}, seed {s} | " + " | ".join(cells) +
                       f" | {st['eval']['average']['per_seed'][s]:.3f} |")
        if len(st["eval_seeds"]) > 1:
            e = st["eval"]
            cells = [f"{_ms(e['tasks'][t]['avg_reward'], e['tasks'][t]['std_over_seeds'])} "
                     f"({e['tasks'][t]['falls']}/{e['tasks'][t]['episodes']})" for t in tasks]
            out.append(f"| {label}, mean of {len(st['eval_seeds'])} seeds | " +
                       " | ".join(cells) + " | " +
                       _ms(e["average"]["mean"], e["average"]["std_over_seeds"]) + " |")
    out += ["", f"Training reward over the last {END_FRACTION:.0%} of each stage's samples "
            "(mean ± std over the seeds with curves):", "",
            "| method (seeds) | samples of the step (+ its new expert) | " +
            " | ".join(tasks) + " |", "|---" * (len(tasks) + 2) + "|"]
    for method, m in data["methods"].items():
        st = m["stages"].get(str(n))
        if st is None or "curve" not in st:
            continue
        c = st["curve"]
        cells = [_ms(c["end_of_training"][t]["mean"], c["end_of_training"][t]["std"])
                 for t in tasks]
        one = next(iter(st["seeds"].values()))
        cost = f"{c['samples']:,}"
        if one["expert_samples"]:
            cost += f" (+ {one['expert_samples']:,}: {', '.join(one['expert_steps'])})"
        out.append(f"| {LABELS.get(method, method)} ({len(st['curve_seeds'])}) | {cost} | "
                   + " | ".join(cells) + " |")
    return out


def _overview(data: dict) -> list[str]:
    out = ["| method | " + " | ".join(f"{n} tasks" for n in STAGES) + " |",
           "|---" * (len(STAGES) + 1) + "|"]
    for method, m in data["methods"].items():
        cells = []
        for n in STAGES:
            st = m["stages"].get(str(n))
            if not st or not st["eval"]:
                cells.append("—")
                continue
            e = st["eval"]
            falls = sum(v["falls"] for v in e["tasks"].values())
            eps = sum(v["episodes"] for v in e["tasks"].values())
            cells.append(f"{_ms(e['average']['mean'], e['average']['std_over_seeds'])} "
                         f"(falls {falls}/{eps}; {_seeds(st['eval_seeds'])})")
        out.append(f"| {LABELS.get(method, method)} | " + " | ".join(cells) + " |")
    return out


def _at_training_gap(data: dict) -> tuple[int, int, float] | None:
    """(pairs, pairs within 0.0005, largest difference) of the evaluations against the
    steps' own ones at training."""
    gaps = [abs(e["avg_reward"] - e["at_training"]) for m in data["methods"].values()
            for st in m["stages"].values() for i in st["seeds"].values()
            for e in (i.get("evaluation") or {}).values() if e.get("at_training") is not None]
    if not gaps:
        return None
    return len(gaps), sum(g < 0.0005 for g in gaps), max(gaps)


def _change(a: float, b: float) -> str:
    d = b - a
    return "unchanged" if abs(d) < 0.0005 else f"{'up' if d > 0 else 'down'} {abs(d):.3f}"


def _method_sentence(m: dict) -> str | None:
    """A method's three stages in words; None unless all three were evaluated."""
    sts = [m["stages"].get(str(n)) for n in STAGES]
    if not all(st and st["eval"] for st in sts):
        return None
    avg = [st["eval"]["average"]["mean"] for st in sts]
    falls = [sum(v["falls"] for v in st["eval"]["tasks"].values()) for st in sts]
    eps = [sum(v["episodes"] for v in st["eval"]["tasks"].values()) for st in sts]
    added = [st["tasks"][-1] for st in sts]
    newest = ", ".join(f"{t} {st['eval']['tasks'][t]['avg_reward']:.3f}"
                       for t, st in zip(added, sts))
    last = sts[-1]["eval"]["tasks"]
    worst = min(sts[-1]["tasks"], key=lambda t: last[t]["avg_reward"])
    out = (f"{m['label']} (evaluated seeds {', '.join('/'.join(st['eval_seeds']) for st in sts)}"
           f" at 3, 4, 5 tasks): the average over the tasks so far is {avg[0]:.3f}, "
           f"{avg[1]:.3f}, {avg[2]:.3f} ({_change(avg[0], avg[1])} from 3 to 4 tasks, "
           f"{_change(avg[1], avg[2])} from 4 to 5), with {falls[0]}/{eps[0]}, "
           f"{falls[1]}/{eps[1]} and {falls[2]}/{eps[2]} falls; the task each stage added "
           f"scores {newest}; at 5 tasks its lowest task is {worst} "
           f"({last[worst]['avg_reward']:.3f}, {last[worst]['falls']}/{last[worst]['episodes']}"
           " falls).")
    if "curve" in sts[-1]:
        c = sts[-1]["curve"]["end_of_training"]
        lo = min(c, key=lambda t: c[t]["mean"] if c[t]["mean"] is not None else math.inf)
        out += (f" In training, over the end of the 5-task stage, its lowest task is {lo} "
                f"({c[lo]['mean']:.3f}).")
    return out


def _pair_sentence(m: dict, base: dict) -> str | None:
    """The method minus MultiTasker, stage by stage, with a Welch interval over seeds."""
    parts = []
    for n in map(str, STAGES):
        a, b = m["stages"].get(n), base["stages"].get(n)
        if not (a and b and a["eval"] and b["eval"]):
            continue
        d = a["eval"]["average"]["mean"] - b["eval"]["average"]["mean"]
        iv = report.welch_interval(list(a["eval"]["average"]["per_seed"].values()),
                                   list(b["eval"]["average"]["per_seed"].values()))
        na, nb = len(a["eval_seeds"]), len(b["eval_seeds"])
        if iv is None:
            sep = f"{na} vs {nb} seeds: no interval, one seed on a side"
        else:
            sep = (f"95 % Welch interval [{iv[1]:+.3f}, {iv[2]:+.3f}] at {na} vs {nb} seeds, "
                   + ("which contains 0" if iv[1] <= 0 <= iv[2] else "which excludes 0"))
        parts.append(f"{n} tasks {d:+.3f} ({sep})")
    if not parts:
        return None
    return (f"{m['label']} minus MultiTasker, average over the tasks so far: "
            + "; ".join(parts) + ".")


def reading(data: dict) -> str:
    """The page's reading, in words made from the numbers (no figure is typed in)."""
    out = ["The paper: \"when learning a fourth or more tasks the method [MultiTasker] "
           "struggles\" and \"[PLAID] appears to scale better with respect to the number of "
           "skills being integrated\". What these records give:"]
    out += [s for m in data["methods"].values() if (s := _method_sentence(m))]
    base = data["methods"].get("multitasker")
    if base is not None:
        out += [s for k, m in data["methods"].items()
                if k != "multitasker" and (s := _pair_sentence(m, base))]
    return "\n\n".join(out)


def _intro(data: dict) -> list[str]:
    all_curves = all(set(st["curve_seeds"]) == set(st["seeds"])
                     for m in data["methods"].values() for st in m["stages"].values())
    return [
        "# Scaling with the number of tasks: MultiTasker against PLAID",
        "",
        "The counterpart of the paper's figure in its section \"Distilling Multiple "
        "Policies\" (MultiTasker and PLAID on 3, 4 and 5 tasks). Made from the committed "
        f"run records, with no training, by `{data['command']}`; every number is in "
        "[scaling.json](scaling.json).",
        "",
        "![scaling](scaling.png)",
        "",
        "Curves: each stage step's training episodes (`charts/avg_reward/<task>` of its "
        "metrics file: reward per step over the 256-step limit, a fall counting 0 for the "
        f"rest), in {data['bins']} bins of the step's own samples, mean ± std over the seeds "
        "with the file; the black line is the mean over the stage's tasks. In a "
        "distillation the experts drive a share of the rollouts (dotted grey: "
        "`charts/expert_acted`), so its training reward is that of the mixture, not of the "
        "student alone, until that share reaches 0. The markers right of each panel are "
        f"the stage's policy evaluated on every task so far ({data['episodes']} episodes x "
        f"{data['seconds']:g} s per task, *{data['split']}* split, terrain seeds from "
        f"{data['split_seed']:,}, the policy's mean action), one marker per evaluated seed, "
        "with its standard error over the episodes. The two measure different things: "
        "training episodes explore and end at 256 actions (8.5 s), the evaluations act "
        f"with the mean action for {data['seconds']:g} s, so a task a policy falls on "
        "scores lower in them. "
        "The x axes differ: a MultiTasker stage "
        "is one learn step; a PLAID stage is one distillation, after a transfer to the new "
        "task whose samples are not on its axis (the tables give both).",
        "",
        "## Which seeds each panel has",
        "",
        "A curve needs the step's metrics file, an evaluation the step's policy file"
        + ("; every seed's metrics files are in the repository, the stages' policy files "
           "only for the seeds listed as evaluated:" if all_curves else ":"),
        "",
    ]


def markdown(data: dict) -> str:
    split = data["split"]
    out = _intro(data)
    for n in STAGES:
        out.append(f"{n} tasks:")
        out.append("")
        for method, m in data["methods"].items():
            if str(n) in m["stages"]:
                out.append(_seeds_line(method, m["stages"][str(n)]))
        out.append("")
    out += ["## Average over the tasks so far", "",
            f"The stage's policy, {split} split; mean over the evaluated seeds ± their std "
            "(one seed: no spread), falls over all its episodes.", ""]
    out += _overview(data)
    gap = _at_training_gap(data)
    if gap is not None:
        out += ["", f"These settings ({data['episodes']} x {data['seconds']:g} s, validation) "
                "are also what each step evaluated when it was trained (`evaluation` in its "
                "run's index.json, kept in the JSON as `at_training`). Of the "
                f"{gap[0]} task evaluations that have one, {gap[1]} agree with it within "
                f"0.0005 and the largest difference is {gap[2]:.3f} (the cause is not "
                "investigated here). The tables show today's evaluation."]
    out += ["", "## What it shows", "", reading(data)]
    for n in STAGES:
        if not any(str(n) in m["stages"] for m in data["methods"].values()):
            continue
        st0 = next(m["stages"][str(n)] for m in data["methods"].values()
                   if str(n) in m["stages"])
        out += ["", f"## {n} tasks: {', '.join(st0['tasks'])}", "",
                "Average reward ± its standard error over the episodes (falls/episodes), "
                f"{split} split.", ""]
        out += _stage_table(data, n)
    return "\n".join(out) + "\n"


def _arr(v: list) -> np.ndarray:
    return np.array([np.nan if a is None else a for a in v], dtype=float)


def _panel(ax, label: str, n: int, st: dict, colours: dict) -> None:
    """One stage: its curves, and its evaluations right of the curves' end."""
    c = st["curve"]
    x = np.array(c["x"], dtype=float) / 1e3
    end = c["samples"] / 1e3
    for t in st["tasks"]:
        col = colours.get(t, "grey")
        mean, sd = _arr(c["tasks"][t]["mean"]), _arr(c["tasks"][t]["std"])
        ax.plot(x, mean, color=col, lw=1.0)
        ax.fill_between(x, mean - sd, mean + sd, color=col, alpha=0.15, lw=0)
    ax.plot(x, _arr(c["average"]["mean"]), color="black", lw=1.6)
    if "expert_acted" in c:
        ax.plot(x, _arr(c["expert_acted"]["mean"]), color="grey", lw=1.0, ls=":")
    ax.axvline(end, color="grey", lw=0.6)
    for k, s in enumerate(st["eval_seeds"]):
        ev = st["seeds"][s]["evaluation"]
        for t in st["tasks"]:
            ax.errorbar(end * (1.04 + 0.05 * k), ev[t]["avg_reward"],
                        yerr=ev[t]["avg_reward_se"], fmt="o", ms=3,
                        color=colours.get(t, "grey"), lw=0.8)
    ax.set_xlim(0, end * (1.04 + 0.05 * max(len(st["eval_seeds"]), 1)))
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(f"{label}: {n} tasks\ncurves: seeds {','.join(st['curve_seeds'])}; "
                 f"evaluated: seeds {','.join(st['eval_seeds']) or 'none'}", fontsize=8)
    ax.tick_params(labelsize=7)


def plot(data: dict, path: Path) -> None:
    """Rows: methods; columns: 3, 4, 5 tasks. A palette PNG (a few times smaller than
    matplotlib's RGBA at the same size)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from PIL import Image

    methods = list(data["methods"])
    colours = dict(zip(TASK_ORDER, plt.get_cmap("tab10").colors))
    fig, axes = plt.subplots(len(methods), len(STAGES), figsize=(4.3 * len(STAGES),
                             2.9 * len(methods) + 0.5), squeeze=False)
    for row, method in enumerate(methods):
        m = data["methods"][method]
        for col, n in enumerate(STAGES):
            ax, st = axes[row][col], m["stages"].get(str(n))
            if st is None or "curve" not in st:
                ax.axis("off")
                ax.text(0.5, 0.5, f"{m['label']}: no {n}-task stage", ha="center",
                        transform=ax.transAxes)
                continue
            _panel(ax, m["label"], n, st, colours)
            if row == len(methods) - 1:
                ax.set_xlabel("samples of the stage (thousands)", fontsize=8)
            if col == 0:
                ax.set_ylabel("average reward", fontsize=8)
    handles = [Line2D([], [], color=colours[t], lw=1.5, label=t) for t in TASK_ORDER]
    handles += [Line2D([], [], color="black", lw=1.6, label="mean over the stage's tasks"),
                Line2D([], [], color="grey", lw=1.0, ls=":", label="share of actions by the "
                       "experts (distillation)"),
                Line2D([], [], color="grey", marker="o", ms=3, ls="",
                       label=f"policy evaluated ({data['split']}, {data['episodes']} x "
                             f"{data['seconds']:g} s), one per seed")]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, dpi=80, format="png")
    plt.close(fig)
    buf.seek(0)
    img = Image.open(buf).convert("RGB").quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    out = io.BytesIO()
    img.save(out, format="png", optimize=True)
    fileio.write_bytes(path, out.getvalue())


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=Path, default=Path("models"),
                    help="folder of run records, <models>/<method>/<seed>")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--split", default="validation", help=", ".join(SPLITS))
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--bins", type=int, default=25)
    ap.add_argument("--out-dir", type=Path, default=Path("docs/results"))
    ap.add_argument("--no-png", action="store_true",
                    help="write the JSON and the page only (the figure is kept as it is)")
    args = ap.parse_args(argv)
    if args.split not in SPLITS:
        ap.error(f"unknown split {args.split!r}; the splits are {', '.join(SPLITS)}")
    if args.episodes < 2 or args.seconds <= 0 or args.bins < 1:
        ap.error("--episodes must be at least 2 (a standard error needs two), --seconds and "
                 "--bins positive")
    import torch

    torch.set_num_threads(1)
    command = "python " + " ".join(
        ["benchmarks/scaling_figure.py", *(argv if argv is not None else sys.argv[1:])])
    try:
        data = build(args.models, [m for m in args.methods.split(",") if m], args.out_dir,
                     args.split, args.episodes, args.seconds, args.bins, command)
    except (PlaidError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    fileio.write_text(args.out_dir / "scaling.md", markdown(data))
    if not args.no_png:
        plot(data, args.out_dir / "scaling.png")
    print(f"wrote {args.out_dir / 'scaling.json'}, scaling.md"
          + ("" if args.no_png else ", scaling.png"), file=sys.stderr)
    print(dumps(headline(data)), end="")
    return data


def headline(data: dict) -> dict:
    """What stdout gets: per method and stage, the average over the tasks so far."""
    return {"split": data["split"], "episodes": data["episodes"], "seconds": data["seconds"],
            "average_over_tasks": {
                method: {n: {"mean": st["eval"]["average"]["mean"],
                             "std_over_seeds": st["eval"]["average"]["std_over_seeds"],
                             "seeds": st["eval_seeds"]}
                         for n, st in m["stages"].items() if st["eval"]}
                for method, m in data["methods"].items()}}


if __name__ == "__main__":
    main()
