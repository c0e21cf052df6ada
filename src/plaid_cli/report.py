"""``plaid report RUN_DIR... -o report/``: the comparison of finished runs, in Markdown + PNG.

A run directory is ``<runs>/<curriculum>/<seed>`` (its ``index.json``); the runs of one
curriculum are one *method*, their seeds aggregated as mean ± sample std. The report has:

- learning curves per task (the paper's Figures 3-4): reward per step of the training
  episodes against the cumulative samples of each method's chain, mean ± std band over
  seeds, every method on one axis, the distillation phases marked;
- Table 2: the final policy's average reward per task (the run's ``evaluate`` step), its
  mean over the tasks and the IQM of the (seed, task) rewards with its stratified
  bootstrap interval, with the paper's numbers in the same table;
- Table 1: forgetting, the final policy's average reward relative to the one measured at
  the end of the task's own training (``final / own - 1``: 0 none, -1 all forgotten);
- the falls of each final policy per task;
- PLAID against each baseline: the difference of the mean final average reward, its 95 %
  Welch interval over seeds (Student's t from scipy), the probability of improvement
  P(PLAID > baseline) with its stratified bootstrap interval (:mod:`plaid_cli.stats`), and
  whether that reproduces the paper's ordering;
- the cost of each method: samples and wall-clock summed over its steps;
- the final policy on the *mixed* terrain, zero-shot (never trained on): how many episodes
  cross the whole time without falling and the distance walked; the evaluation is stored
  beside the run (``mixed_zero_shot.json``, tied to the policy's sha256) so the report can
  be regenerated from committed run records without simulating again;
- learning a new task by transfer against learning it from scratch: every learn step on a
  single task (once per fingerprint), its jumpstart, training reward, samples to a reward
  level and its own evaluation, and transfer − scratch with Welch intervals per task;
- a GIF of each method's final policy on the mixed terrain (``gif=True``).

The tables are a pure function of the run records (:func:`tables`), so regenerating the
report from the same records gives byte-identical tables.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import PlaidError
# welch_interval is the report's too (report.welch_interval): the pairs and transfer tables
from .stats import RESAMPLES, improvement_interval, iqm_interval, welch_interval

#: the paper's five tasks, in its order (section 5, Results)
PAPER_TASKS = ("flat", "incline", "steps", "slopes", "gaps")

#: Berseth et al. 2018, Table 2 (final policy, average reward) and Table 1 (forgetting);
#: the paper reports no table figures for Parallel (it appears in Figures 3-4 only)
PAPER_FINAL = {
    "plaid": {"flat": 0.891, "incline": 0.800, "steps": 0.666, "slopes": 0.602, "gaps": 0.529},
    "tl_only": {"flat": 0.790, "incline": 0.662, "steps": 0.615, "slopes": 0.543, "gaps": 0.626},
    "tl_only_distill": {"flat": 0.903, "incline": 0.719, "steps": 0.781, "slopes": 0.671,
                        "gaps": 0.543},
    "multitasker": {"flat": 0.844, "incline": 0.757, "steps": 0.677, "slopes": 0.656,
                    "gaps": 0.504},
}
PAPER_FORGETTING = {
    "plaid": {"flat": 0.054, "incline": 0.155, "steps": 0.001, "slopes": 0.043, "gaps": -0.083},
    "tl_only": {"flat": -0.065, "incline": -0.044, "steps": -0.235, "slopes": -0.242,
                "gaps": 0.0},
    "tl_only_distill": {"flat": 0.068, "incline": 0.039, "steps": -0.030, "slopes": -0.062,
                        "gaps": -0.133},
    "multitasker": {"flat": -0.001, "incline": -0.053, "steps": -0.030, "slopes": 0.119,
                    "gaps": 0.0},
}
#: the averages as the paper prints them (its Table 1 averages are not the mean of its five
#: columns; they are quoted, not recomputed)
PAPER_AVERAGE = {
    "final": {"plaid": 0.698, "tl_only": 0.647, "tl_only_distill": 0.723, "multitasker": 0.688},
    "forgetting": {"plaid": 0.063, "tl_only": -0.147, "tl_only_distill": -0.024,
                   "multitasker": 0.009},
}
#: the paper's ordering of PLAID against each baseline on the final policy (+1: PLAID
#: higher), and where it comes from
PAPER_ORDER = {
    "multitasker": (+1, "Table 2 average 0.698 vs 0.688"),
    "tl_only": (+1, "Table 2 average 0.698 vs 0.647"),
    "tl_only_distill": (-1, "Table 2 average 0.698 vs 0.723"),
    "parallel": (+1, "section 5.1: Parallel 'leading to a less skilled policy'; no table figure"),
}
#: display order of the methods (others follow, by name)
METHOD_ORDER = ("plaid", "multitasker", "parallel", "tl_only", "tl_only_distill")
MIXED_FILE = "mixed_zero_shot.json"

def verdict(interval: tuple[float, float, float] | None, paper_sign: int, n: tuple[int, int]
            ) -> str:
    """reproduced / refuted / not separable, for a difference PLAID - baseline."""
    if interval is None:
        return (f"not separable: {min(n)} seed(s) on one side, an interval needs at least 2 "
                "per method")
    _, lo, hi = interval
    if lo > 0 or hi < 0:
        sign = 1 if lo > 0 else -1
        return "reproduced" if sign == paper_sign else "refuted"
    return f"not separable at {n[0]} vs {n[1]} seeds (the interval contains 0)"


@dataclass
class RunSummary:
    """What the tables need from one run record."""

    dir: Path
    method: str
    seed: Any
    final_policy: str | None = None
    final_sha: str | None = None
    final: dict[str, dict] = field(default_factory=dict)  # task -> evaluation row
    own: dict[str, float] = field(default_factory=dict)   # task -> avg reward after own training
    samples: int = 0
    wall_s: float = 0.0
    steps: dict[str, dict] = field(default_factory=dict)
    reward: str = "unknown"
    mixed: dict | None = None
    #: learner, action form, budget, training episode length: :func:`_what_ran`
    ran: dict[str, str] = field(default_factory=dict)

    def average(self, tasks: list[str]) -> float | None:
        vals = [self.final[t]["avg_reward"] for t in tasks if t in self.final]
        return float(np.mean(vals)) if vals else None


def _order(steps: dict[str, dict]) -> list[str]:
    """Step ids in the order they started (the chain's order)."""
    return sorted(steps, key=lambda s: steps[s].get("started", ""))


def _local(run_dir: Path, artifact: str) -> Path:
    """A step's file, found in its run directory whatever directory the run was made from."""
    return run_dir / Path(artifact).name


def _reward_preset(run_dir: Path, data: dict) -> str:
    """The curriculum's reward preset, read from its file when the file is at hand."""
    import yaml

    name = str(data.get("file") or "")
    root = run_dir.parent.parent.parent  # <root>/<runs>/<curriculum>/<seed>
    for f in (Path(name), root / name, root / Path(name).name):
        if name and f.is_file():
            try:
                doc = yaml.safe_load(f.read_text()) or {}
                return str((doc.get("defaults") or {}).get("reward", "paper"))
            except yaml.YAMLError:
                break
    return "unknown"


def _trains(kind: Any) -> bool:
    """Whether a step of this kind trains (the curriculum's specs say; imported when asked,
    as the report imports no other part when it is imported)."""
    from .curriculum.specs import trains

    return isinstance(kind, str) and trains(kind)


PAPER_LABEL = "paper: PTD, its own reward scale, 5 seeds"
"""How the paper's rows are labelled: its learner, reward scale and seed count differ."""

_UNKNOWN = "not recorded"


def _what_ran(data: dict) -> dict[str, str]:
    """What a run trained with, read from its curriculum file as its index names it (and
    the overrides the index records): the learners of its learn steps, the action form of
    its fresh networks, its budget tier and its training episode lengths. A file that is
    gone or no longer compiles gives "not recorded"."""
    from .curriculum import compile_curriculum, load_curriculum
    from .curriculum.overrides import apply_overrides, parse_overrides
    from .errors import ConfigError

    out = dict.fromkeys(("learner", "action", "budget", "episodes"), _UNKNOWN)
    file = data.get("file")
    if not isinstance(file, str) or not Path(file).is_file():
        return out
    try:
        cur = load_curriculum(file)
        budget = [t.split(" ", 1)[1] for t in data.get("overrides") or []
                  if t.startswith("--budget ")]
        sets = [t.split(" ", 1)[1] for t in data.get("overrides") or []
                if t.startswith("--set ")]
        cur, per_step = apply_overrides(cur, parse_overrides(sets, budget[-1] if budget
                                                             else None))
        steps = compile_curriculum(cur, seed=data.get("seed"), step_overrides=per_step)
    except (ConfigError, OSError, ValueError, IndexError):
        return out
    learns = [st for st in steps if st.kind == "learn"]
    trained = [st for st in steps if _trains(st.kind)]
    out["learner"] = ", ".join(dict.fromkeys(st.params["learner"] for st in learns)) or "—"
    fresh = [st for st in learns if st.params.get("from") is None]
    forms = dict.fromkeys((st.params.get("network") or {}).get("action_prior", "reference")
                          for st in fresh)
    out["action"] = ", ".join(forms) if fresh else "inherited"
    out["budget"] = str(cur.defaults.budget)
    lengths = dict.fromkeys(int((st.params.get("settings") or {}).get("episode_steps", 256))
                            for st in trained)
    out["episodes"] = ", ".join(f"{n:,} actions ({n / 30:.1f} s)" for n in sorted(lengths))
    return out


def _ran_table(by: dict[str, list[RunSummary]]) -> list[str]:
    """What each method's runs trained and were evaluated with."""
    lines = ["| method | learner | action form | budget tier | training episodes | "
             "evaluation |", "|---|---|---|---|---|---|"]
    for method, rs in by.items():
        cells = []
        for key in ("learner", "action", "budget", "episodes"):
            vals = list(dict.fromkeys(r.ran.get(key, _UNKNOWN) for r in rs))
            cells.append(" / ".join(vals))
        rows = [row for r in rs for row in r.final.values()]
        evs = dict.fromkeys(f"{row['episodes']} x {row['seconds']:g} s, "
                            f"{row.get('split', 'validation')} split" for row in rows)
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {' / '.join(evs) or '—'} |")
    return lines


def load_run(run_dir: Path) -> RunSummary:
    """Read one run record (index, evaluation, stored mixed evaluation) into a summary."""
    run_dir = Path(run_dir)
    idx = run_dir / "index.json"
    if not idx.exists():
        raise PlaidError(f"{run_dir} is not a plaid run directory (no index.json); give "
                         "directories like models/<curriculum>/<seed>")
    from .runner.store import read_index

    data = read_index(idx)  # the run store's reader: a damaged index is a clear error
    steps = data["steps"]
    s = RunSummary(dir=run_dir, method=str(data.get("curriculum", run_dir.parent.name)),
                   seed=data.get("seed"), steps=steps, reward=_reward_preset(run_dir, data),
                   ran=_what_ran(data))
    for sid in _order(steps):
        rec = steps[sid]
        if not rec.get("finished"):
            continue
        s.samples += int(rec.get("samples") or 0)
        s.wall_s += float(rec.get("wall_time_s") or 0.0)
        # a learn step's own figures, or those an inject step carries from its parent
        if rec.get("kind") in ("learn", "inject"):
            for task, r in (rec.get("evaluation") or {}).items():
                s.own.setdefault(task, r["avg_reward"] if isinstance(r, dict) else float(r))
    evals = [sid for sid in _order(steps) if steps[sid].get("kind") == "evaluate"
             and steps[sid].get("finished")]
    if evals:
        f = _local(run_dir, steps[evals[-1]]["artifact"])
        try:
            res = json.loads(f.read_text())["results"]
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
            raise PlaidError(f"{f}: cannot read the run's evaluation ({e}); rerun the "
                             "evaluate step with `plaid run`") from None
        s.final_policy, s.final_sha = res[-1]["policy"], res[-1].get("sha256")
        s.final = {r["task"]: r for r in res if r["policy"] == s.final_policy}
    s.mixed = _stored_mixed(s)
    return s


def _stored_mixed(s: RunSummary) -> dict | None:
    f = s.dir / MIXED_FILE
    if not f.exists() or s.final_sha is None:
        return None
    try:
        data = json.loads(f.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if data.get("sha256") == s.final_sha else None  # stale: another policy


def evaluate_mixed(s: RunSummary, episodes: int = 10, seconds: float = 60.0) -> dict:
    """The final policy on the mixed terrain (zero-shot), stored beside the run record."""
    from .evaluate import EVAL_SEED, evaluate
    from .policy import artifact
    from .sim.rewards import make_reward_config

    pol, _ = artifact.load_policy(_local(s.dir, f"{s.final_policy}.pt"))
    reward = make_reward_config(s.reward if s.reward != "unknown" else "paper")
    r = evaluate(pol, "mixed", episodes=episodes, seconds=seconds, seed=EVAL_SEED,
                 reward=reward)
    fell = r["per_episode"]["fell"]
    data = {"policy": s.final_policy, "sha256": s.final_sha, "task": "mixed",
            "episodes": episodes, "seconds": seconds, "seed": EVAL_SEED, "reward": s.reward,
            "avg_reward": round(r["avg_reward"], 4), "falls": int(sum(fell)),
            "crossed": int(len(fell) - sum(fell)), "distance": round(r["distance"], 3),
            "time_survived": round(r["time_survived"], 3),
            "per_episode_distance": r["per_episode"]["distance"], "fell": fell}
    from . import fileio

    fileio.write_text(s.dir / MIXED_FILE, json.dumps(data, indent=2) + "\n")
    s.mixed = data
    return data


# ---------------------------------------------------------------------------------------
# tables


def _fmt(values: list[float], digits: int = 3) -> str:
    """mean ± sample std (the mean alone for one value); digits=0: thousands separated."""
    if not values:
        return "—"
    a = np.asarray(values, float)
    spec = f",.{digits}f" if digits == 0 else f".{digits}f"
    text = format(float(a.mean()), spec)
    return text + (f" ± {format(float(a.std(ddof=1)), spec)}" if len(a) > 1 else "")


def _methods(runs: list[RunSummary]) -> dict[str, list[RunSummary]]:
    by: dict[str, list[RunSummary]] = defaultdict(list)
    for r in sorted(runs, key=lambda r: (str(r.method), str(r.seed))):
        by[r.method].append(r)
    rank = {m: i for i, m in enumerate(METHOD_ORDER)}
    return dict(sorted(by.items(), key=lambda kv: (rank.get(kv[0], len(rank)), kv[0])))


def _tasks(runs: list[RunSummary]) -> list[str]:
    extra = [t for r in runs for t in r.final if t not in PAPER_TASKS]
    return list(PAPER_TASKS) + list(dict.fromkeys(extra))


def _label(method: str, rs: list[RunSummary]) -> str:
    return f"{method} ({len(rs)} seed{'s' if len(rs) != 1 else ''})"


def _scores(rs: list[RunSummary], tasks: list[str], value=None) -> tuple[list[str], list]:
    """The (task, run) scores of a method for IQM and P(improvement): the tasks every one
    of its runs has a value for, each with one score per run."""
    value = value or _final
    common = [t for t in tasks if all(value(r, t) is not None for r in rs)]
    return common, [[value(r, t) for r in rs] for t in common]


def _iqm_cell(rs: list[RunSummary], tasks: list[str], value) -> str:
    """IQM of a method's (run, task) scores, with its stratified bootstrap interval when it
    has at least 2 runs."""
    common, scores = _scores(rs, tasks, value)
    if not common:
        return "—"
    est, lo, hi = iqm_interval(scores)
    return f"{est:.3f}" + (f" [{lo:.3f}, {hi:.3f}]" if len(rs) > 1 else " (1 run)")


def _value_table(by, tasks, value, paper: dict, paper_avg: dict, digits: int = 3,
                 iqm: bool = False) -> list[str]:
    """Rows: every method's mean ± std per task and of its per-seed task average; ``iqm``:
    and the IQM of its (run, task) scores with its 95 % stratified bootstrap interval."""
    lines = ["| method | " + " | ".join(tasks) + " | average |"
             + (" IQM [95 % CI] |" if iqm else ""),
             "|---|" + "---|" * (len(tasks) + 1 + iqm)]
    for method, rs in by.items():
        cells, avgs = [], []
        for t in tasks:
            cells.append(_fmt([v for r in rs if (v := value(r, t)) is not None], digits))
        for r in rs:
            per = [v for t in tasks if (v := value(r, t)) is not None]
            if per:
                avgs.append(float(np.mean(per)))
        lines.append(f"| {_label(method, rs)} | " + " | ".join(cells) + f" | {_fmt(avgs, digits)} |"
                     + (f" {_iqm_cell(rs, tasks, value)} |" if iqm else ""))
        if method in paper:
            pv = [paper[method].get(t) for t in tasks]
            lines.append(f"| {method} ({PAPER_LABEL}) | " + " | ".join(
                "—" if v is None else f"{v:.3f}" for v in pv)
                + f" | {paper_avg[method]:.3f} |" + (" — |" if iqm else ""))
    return lines


def _final(r: RunSummary, t: str) -> float | None:
    return r.final[t]["avg_reward"] if t in r.final else None


def _forgetting(r: RunSummary, t: str) -> float | None:
    if t not in r.final or not r.own.get(t):
        return None
    return r.final[t]["avg_reward"] / r.own[t] - 1.0


def _falls_table(by, tasks) -> list[str]:
    lines = ["| method | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
    for method, rs in by.items():
        cells = []
        for t in tasks:
            rows = [r.final[t] for r in rs if t in r.final]
            if not rows:
                cells.append("—")
            elif len(rows) == 1:
                cells.append(f"{rows[0]['falls']}/{rows[0]['episodes']}")
            else:
                cells.append(" ".join(f"{x['falls']}/{x['episodes']}" for x in rows))
        lines.append(f"| {_label(method, rs)} | " + " | ".join(cells) + " |")
    return lines


def _pairs_table(by, tasks) -> list[str]:
    if "plaid" not in by:
        return ["No PLAID runs among these: the pairwise comparison needs them."]
    base = [a for r in by["plaid"] if (a := r.average(tasks)) is not None]
    lines = ["| PLAID − baseline | difference | 95 % interval (Welch) | P(PLAID > baseline) "
             "[95 % CI] | paper | reading |",
             "|---|---|---|---|---|---|"]
    for method, rs in by.items():
        if method == "plaid":
            continue
        other = [a for r in rs if (a := r.average(tasks)) is not None]
        if not base or not other:
            continue
        iv = welch_interval(base, other)
        sign, source = PAPER_ORDER.get(method, (0, "the paper does not rank it"))
        diff = float(np.mean(base) - np.mean(other))
        ci = "—" if iv is None else f"[{iv[1]:+.3f}, {iv[2]:+.3f}]"
        reading = ("the paper does not rank this pair" if sign == 0
                   else verdict(iv, sign, (len(base), len(other))))
        lines.append(f"| plaid − {method} | {diff:+.3f} | {ci} | "
                     f"{_improvement_cell(by['plaid'], rs, tasks)} | "
                     f"{'PLAID higher' if sign > 0 else 'PLAID lower' if sign < 0 else '—'} "
                     f"({source}) | {reading} |")
    return lines


def _improvement_cell(xs: list[RunSummary], ys: list[RunSummary], tasks: list[str]) -> str:
    """P(X > Y) over the tasks both methods' runs all have, with its stratified bootstrap
    interval."""
    common = [t for t in _scores(xs, tasks)[0] if t in _scores(ys, tasks)[0]]
    if not common:
        return "—"
    p, lo, hi = improvement_interval(_scores(xs, common)[1], _scores(ys, common)[1])
    return f"{p:.2f} [{lo:.2f}, {hi:.2f}]"


def _cost_table(by) -> list[str]:
    lines = ["| method | samples | wall-clock (s) | training steps |", "|---|---|---|---|"]
    big = {"parallel": " (five tasks from scratch: more samples by design)"}
    for method, rs in by.items():
        n = [sum(1 for s in r.steps.values() if _trains(s.get("kind")))
             for r in rs]
        lines.append(f"| {_label(method, rs)}{big.get(method, '')} | "
                     f"{_fmt([r.samples for r in rs], 0)} | "
                     f"{_fmt([r.wall_s for r in rs], 0)} | {_fmt(n, 0)} |")
    return lines


def _mixed_table(by) -> list[str]:
    lines = ["| method | seed | crossed without falling | distance (m) | avg reward |",
             "|---|---|---|---|---|"]
    for method, rs in by.items():
        for r in rs:
            m = r.mixed
            if m is None:
                lines.append(f"| {method} | {r.seed} | not evaluated | — | — |")
            else:
                lines.append(f"| {method} | {r.seed} | {m['crossed']}/{m['episodes']} "
                             f"({m['seconds']:g} s) | {m['distance']:.1f} | "
                             f"{m['avg_reward']:.3f} |")
    return lines


# ---------------------------------------------------------------------------------------
# learning a new task: transfer against scratch

#: a learn step's training curve has "reached" LEVEL when the mean of its last LEVEL_ROWS
#: metrics rows is at or above it
LEVEL, LEVEL_ROWS = 0.8, 5


@dataclass
class NewTask:
    """One learn step on a single task, as the transfer-vs-scratch table needs it."""

    task: str
    method: str
    seed: Any
    step: str
    start: str            # "scratch" or "transfer from <parent step>"
    avg_reward: float     # the step's own evaluation of its result
    falls: int
    episodes: int
    jumpstart: float      # training reward over the first LEVEL_ROWS rows
    mean: float           # training reward averaged over the whole step (area / budget)
    to_level: int | None  # samples until the curve reached LEVEL (None: never)


def _training_rewards(run: RunSummary, rec: dict, task: str) -> tuple[list[int], list[float]]:
    f = _local(run.dir, rec["artifact"]).with_suffix("")
    metrics = f.with_name(f.name + ".metrics.jsonl")
    xs, ys = [], []
    if metrics.exists():
        for line in metrics.read_text().splitlines():
            row = json.loads(line)
            y = row.get(f"charts/avg_reward/{task}", row.get("charts/avg_reward"))
            if y is not None:
                xs.append(int(row["samples"]))
                ys.append(float(y))
    return xs, ys


def new_task_steps(runs: list[RunSummary]) -> list[NewTask]:
    """Every finished single-task learn step with a training curve, once per fingerprint
    (a step reused by another run counts for the first method in display order)."""
    out, seen = [], set()
    for method, rs in _methods(runs).items():
        for r in rs:
            for sid in _order(r.steps):
                rec = r.steps[sid]
                tasks = rec.get("tasks") or []
                if (rec.get("kind") != "learn" or not rec.get("finished") or len(tasks) != 1
                        or rec.get("fingerprint") in seen):
                    continue
                task = tasks[0]
                ev = (rec.get("evaluation") or {}).get(task)
                xs, ys = _training_rewards(r, rec, task)
                if not isinstance(ev, dict) or len(ys) < LEVEL_ROWS:
                    continue
                seen.add(rec.get("fingerprint"))
                roll = [float(np.mean(ys[max(0, i - LEVEL_ROWS + 1):i + 1]))
                        for i in range(len(ys))]
                hit = next((x for x, y in zip(xs, roll) if y >= LEVEL), None)
                parents = rec.get("parents") or []
                out.append(NewTask(
                    task=task, method=method, seed=r.seed, step=sid,
                    start=f"transfer from {parents[0]}" if parents else "scratch",
                    avg_reward=float(ev["avg_reward"]), falls=int(ev["falls"]),
                    episodes=int(ev["episodes"]), jumpstart=float(np.mean(ys[:LEVEL_ROWS])),
                    mean=float(np.mean(ys)), to_level=hit))
    return out


def _family(step_id: str) -> str:
    """The part of a step id before "transfer" or "scratch" ("none-" of
    "none-transfer-incline"); "" when it has neither word (a strategy's "learn-incline")."""
    cut = [i for w in ("transfer", "scratch") if (i := step_id.find(w)) >= 0]
    return step_id[:min(cut)] if cut else ""


def _scratch_for(t: str, method: str, family: str,
                 groups: dict[tuple[str, str, str], list[NewTask]]) -> list[NewTask]:
    """What a transfer is compared with: the scratch steps of its own curriculum in its
    family (``<x>-scratch-…`` for ``<x>-transfer-…``), else the strategies' scratch
    learners on the task (the Parallel baseline's ``learn-<task>``)."""
    def scratch(keep) -> list[NewTask]:
        return [s for (task, m, sid), g in groups.items() for s in g
                if task == t and g[0].start == "scratch" and keep(m, _family(sid))]
    return (scratch(lambda m, fam: m == method and fam == family)
            or scratch(lambda m, fam: fam == ""))


def _transfer_table(runs: list[RunSummary]) -> list[str]:
    steps = new_task_steps(runs)
    groups: dict[tuple[str, str, str], list[NewTask]] = defaultdict(list)
    for s in steps:  # one group per task, curriculum and step id: its seeds
        groups[(s.task, s.method, s.step)].append(s)
    # only the tasks that were learned both ways
    tasks = [t for t in dict.fromkeys(s.task for s in steps)
             if {g[0].start == "scratch" for k, g in groups.items() if k[0] == t}
             == {True, False}]
    if not tasks:
        return ["No task among these runs was learned both by transfer and from scratch."]
    lines = [f"Each learn step on one task, once per fingerprint (a step another run reused "
             f"counts once), finished runs or not. *Jumpstart*: training reward over the "
             f"first {LEVEL_ROWS} rows; *mean*: training reward averaged over the step "
             f"(area under the curve / budget); *to {LEVEL}*: samples until the mean of the "
             f"last {LEVEL_ROWS} rows reached {LEVEL} (n: how many seeds got there); "
             "*result*: the step's own evaluation of its policy. The training reward is "
             "measured with exploration noise, so a policy with a smaller std scores higher "
             "on it at the same mean action; the result column has no noise.", "",
             f"| task | method | step | start | seeds | jumpstart | mean | to {LEVEL} "
             "(samples) | result | falls |", "|---|---|---|---|---|---|---|---|---|---|"]
    for t in tasks:
        for (task, method, sid), g in groups.items():
            if task != t:
                continue
            hits = [s.to_level for s in g if s.to_level is not None]
            lines.append(
                f"| {t} | {method} | {sid} | {g[0].start} | {len(g)} | "
                f"{_fmt([s.jumpstart for s in g])} | {_fmt([s.mean for s in g])} | "
                f"{_fmt(hits, 0)} (n {len(hits)}) | {_fmt([s.avg_reward for s in g])} | "
                + " ".join(f"{s.falls}/{s.episodes}" for s in g) + " |")
    lines += ["", "Transfer − scratch, 95 % Welch interval over seeds. Each transfer is "
              "compared with the scratch steps of its own curriculum named like it "
              "(`<x>-transfer-…` against `<x>-scratch-…`), or else with the strategies' "
              "scratch learners of the task (Parallel's `learn-<task>`). Result: the step's "
              f"evaluation; to {LEVEL}: samples, negative = transfer faster, over the seeds "
              "that got there.", "",
              f"| task | transfer (method: step) | against | result difference | to {LEVEL} "
              "difference | reading |", "|---|---|---|---|---|---|"]
    for t in tasks:
        for (task, method, sid), g in groups.items():
            if task != t or g[0].start == "scratch":
                continue
            scratch = _scratch_for(t, method, _family(sid), groups)
            if not scratch:
                continue
            against = ", ".join(dict.fromkeys(f"{s.method}: {s.step}" for s in scratch))
            res = welch_interval([s.avg_reward for s in g], [s.avg_reward for s in scratch])
            hit_t = [s.to_level for s in g if s.to_level is not None]
            hit_s = [s.to_level for s in scratch if s.to_level is not None]
            lvl = welch_interval(hit_t, hit_s)
            only = _only_one_reached(len(g), len(hit_t), len(scratch), len(hit_s))
            speed_cell = _diff(lvl, 0)
            if lvl is None and only:
                speed_cell = (f"— (only {only} reached {LEVEL}: transfer on {len(hit_t)} of "
                              f"{len(g)} seeds, scratch on {len(hit_s)} of {len(scratch)})")
            lines.append(f"| {t} | {method}: {sid} | {against} | {_diff(res, 3)} | "
                         f"{speed_cell} | {_transfer_reading(res, lvl, only)} |")
    return lines


def _only_one_reached(n_t: int, hits_t: int, n_s: int, hits_s: int) -> str | None:
    """"transfer" or "scratch" when that side reached the level on at least 2 seeds and the
    other on none of at least 2 (a difference in samples cannot be taken); else None."""
    if n_t < 2 or n_s < 2:
        return None
    if hits_t >= 2 and not hits_s:
        return "transfer"
    if hits_s >= 2 and not hits_t:
        return "scratch"
    return None


def _diff(iv: tuple[float, float, float] | None, digits: int) -> str:
    if iv is None:
        return "— (fewer than 2 seeds a side)"
    spec = f"+,.{digits}f"
    return f"{format(iv[0], spec)} [{format(iv[1], spec)}, {format(iv[2], spec)}]"


def _transfer_reading(res, lvl, only: str | None = None) -> str:
    def side(iv, better_if_negative: bool, what: str) -> str:
        if iv is None and what == "speed" and only:
            return f"speed: transfer {'better' if only == 'transfer' else 'worse'}"
        if iv is None:
            return f"{what}: too few seeds"
        _, lo, hi = iv
        if lo <= 0 <= hi:
            return f"{what}: not separable"
        better = (hi < 0) if better_if_negative else (lo > 0)
        return f"{what}: transfer {'better' if better else 'worse'}"
    return side(lvl, True, "speed") + "; " + side(res, False, "result")


def tables(all_runs: list[RunSummary]) -> str:
    """Every table of the report, as Markdown: a pure function of the run records.

    Runs whose ``evaluate`` step has not finished are listed but left out of the figures.
    """
    runs = [r for r in all_runs if r.final]
    by, tasks = _methods(runs), _tasks(runs)
    rewards = sorted({r.reward for r in runs})
    ev = next((row for r in runs for row in r.final.values()), None)
    setting = (f"{ev['episodes']} episodes x {ev['seconds']:g} s per task" if ev else
               "no evaluation")
    splits = sorted({row.get("split", "validation") for r in runs for row in r.final.values()})
    out = [f"Reward preset: {', '.join(rewards)}. Final policy: the policy each run's "
           f"`evaluate` step evaluated, {setting}, on the {' and '.join(splits) or 'validation'}"
           " split. Mean ± sample std over seeds; a method's average is the mean over its "
           "seeds of the per-seed mean over tasks. The paper's rows "
           f"({PAPER_LABEL}) are quoted for orientation: its learner (PTD), reward scale, "
           "budget and episode length are not plaid's.", "",
           "### What was run", ""]
    out += _ran_table(by)
    out += ["", "Learner: of the learn steps (distillation is DAgger in every method). Action "
            "form: `reference` adds the reference clip's pose to the network's output (not in "
            "the paper), `none` outputs the PD targets themselves (the paper's form). Training "
            "episodes: the time limit of the learn and distill steps' episodes.", "",
            "### Final policy: average reward per task (Table 2)", ""]
    out += _value_table(by, tasks, _final, PAPER_FINAL, PAPER_AVERAGE["final"], iqm=True)
    out += ["", "IQM: the interquartile mean of a method's (seed, task) final rewards (the "
            "middle 50 % averaged, robust to one outlying seed), with a 95 % stratified "
            f"bootstrap interval ({RESAMPLES:,} resamples of the seeds within each task, "
            "fixed generator seed); Agarwal et al. 2021. With 2-3 seeds the bootstrap has "
            "few distinct resamples: read it as a summary of these seeds, not of the method."]
    out += ["", "### Forgetting: final / own training − 1 (Table 1)", ""]
    out += _value_table(by, tasks, _forgetting, PAPER_FORGETTING, PAPER_AVERAGE["forgetting"])
    out += ["", "The paper's averages are quoted as printed (its Table 1 averages differ from "
            "the mean of its five columns)."]
    out += ["", "### Falls of the final policy (per seed)", ""]
    out += _falls_table(by, tasks)
    out += ["", "### PLAID against each baseline (difference of the average final reward)", ""]
    out += _pairs_table(by, tasks)
    out += ["", "P(PLAID > baseline): the chance that a PLAID seed's final reward on a task "
            "is above a baseline seed's, averaged over the tasks (ties count 1/2; "
            "Agarwal et al. 2021), with its 95 % stratified bootstrap interval; 0.5 is no "
            "difference."]
    out += ["", "### Cost (summed over each run's steps, reused steps included)", ""]
    out += _cost_table(by)
    out += ["", "### Mixed terrain, zero-shot", ""]
    out += _mixed_table(by)
    out += ["", "### Learning a new task: transfer against scratch", ""]
    out += _transfer_table(all_runs)
    out += ["", "### Runs", "", "| method | seed | run record | final policy | sha256 |",
            "|---|---|---|---|---|"]
    for method, rs in _methods(all_runs).items():
        for r in rs:
            final = f"`{r.final_policy}`" if r.final else "unfinished: left out"
            out.append(f"| {method} | {r.seed} | `{r.dir.as_posix()}` | {final} | "
                       f"{(r.final_sha or '—')[:12]} |")
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------------------
# curves and the report file


def curve(run: RunSummary) -> list[dict]:
    """Training rows over the run's learn/distill steps in order: cumulative samples,
    the step, its phase, and the metrics row (``charts/avg_reward[/<task>]``)."""
    out, offset = [], 0.0
    for sid in _order(run.steps):
        rec = run.steps[sid]
        if not _trains(rec.get("kind")) or not rec.get("finished"):
            continue
        f = _local(run.dir, rec["artifact"]).with_suffix("")
        metrics = f.with_name(f.name + ".metrics.jsonl")
        if not metrics.exists():
            continue
        last = 0.0
        for line in metrics.read_text().splitlines():
            row = json.loads(line)
            out.append({"x": offset + row["samples"], "step": sid, "row": row,
                        "phase": "distill" if rec["kind"] == "distill" else "transfer"})
            last = row["samples"]
        offset += last
    return out


def _task_series(c: list[dict], task: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """One task's training curve, one (x, y) segment per step that trained on it."""
    key = f"charts/avg_reward/{task}"
    segments: dict[str, list[tuple[float, float]]] = {}
    for p in c:
        if key in p["row"]:
            segments.setdefault(p["step"], []).append((p["x"], p["row"][key]))
    return [(np.array([a for a, _ in pts]), np.array([b for _, b in pts]))
            for pts in segments.values()]


def _on_grid(segments: list[tuple[np.ndarray, np.ndarray]], grid: np.ndarray) -> np.ndarray:
    """The segments interpolated onto grid; NaN where no segment covers it (a line then
    breaks between steps instead of joining them)."""
    out = np.full(grid.shape, np.nan)
    for x, y in segments:
        inside = (grid >= x[0]) & (grid <= x[-1])
        out[inside] = np.interp(grid[inside], x, y)
    return out


def _phases(c: list[dict]) -> list[tuple[float, float, str]]:
    """(start, end, phase) intervals of the chain's steps."""
    spans: list[list] = []
    for p in c:
        if spans and spans[-1][3] == p["step"]:
            spans[-1][1] = p["x"]
        else:
            spans.append([spans[-1][1] if spans else 0.0, p["x"], p["phase"], p["step"]])
    return [(a, b, ph) for a, b, ph, _ in spans]


def plot_curves(by: dict[str, list[RunSummary]], path: Path) -> None:
    """Per-task learning curves, mean ± std over seeds; each method's distillation phases
    drawn as a bar of its colour under the axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = {m: [curve(r) for r in rs] for m, rs in by.items()}
    tasks = [t for t in _tasks([r for rs in by.values() for r in rs])
             if any(_task_series(c, t) for cs in curves.values() for c in cs)]
    n = max(len(tasks), 1)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, task in zip(axes.flat, tasks):
        for k, (method, cs) in enumerate(curves.items()):
            series = [s for s in (_task_series(c, task) for c in cs) if s]
            if not series:
                continue
            col = colours[k % len(colours)]
            lo = min(seg[0][0] for s in series for seg in s)
            hi = max(seg[0][-1] for s in series for seg in s)
            grid = np.linspace(lo, hi, 600)
            ys = np.array([_on_grid(s, grid) for s in series])  # NaN: a seed not training it
            mean = ys.mean(0)
            ax.plot(grid, mean, color=col, lw=1.0, label=f"{method} ({len(series)})")
            if len(series) > 1:
                sd = ys.std(0, ddof=1)
                ax.fill_between(grid, mean - sd, mean + sd, color=col, alpha=0.2, lw=0)
            for a, b, ph in _phases(cs[0]):
                if ph == "distill":
                    ax.plot([a, b], [0.02 + 0.025 * k] * 2, color=col, lw=3,
                            solid_capstyle="butt")
        ax.set(title=task, xlabel="samples (cumulative over the method's chain)",
               ylabel="average reward", ylim=(0, 1))
        ax.grid(alpha=0.3)
        ax.legend(loc="center right", fontsize=7)
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    fig.tight_layout()
    from . import fileio

    # through the one atomic write: a reader never sees half a PNG
    fileio.atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=90,
                                                    metadata={"Software": None}))
    plt.close(fig)


def make_report(run_dirs: list[Path], out: Path, gif: bool = True, mixed: bool = False,
                mixed_episodes: int = 10, mixed_seconds: float = 60.0,
                name: str = "report.md", force: bool = False) -> Path:
    """Write ``out/<name>`` with the curves, the tables and (``gif``) the mixed GIFs.

    mixed: evaluate the final policies on the mixed terrain where no stored evaluation of
    that policy exists yet (stored beside each run record); without it, only stored ones
    are shown.
    """
    from . import fileio
    from .outputs import REPORT_MARK, check_report

    md = check_report(out, name, force)  # before any work: a page plaid did not write stays
    runs = [load_run(Path(d)) for d in run_dirs]
    if mixed:
        for r in runs:
            if r.mixed is None and r.final_policy is not None:
                evaluate_mixed(r, mixed_episodes, mixed_seconds)
    by = _methods(runs)
    out.mkdir(parents=True, exist_ok=True)
    plot_curves(by, out / "learning_curves.png")
    lines = [REPORT_MARK, "# plaid report", "",
             "Made by `plaid report` from the run records below; the tables are computed "
             "from their `index.json` and evaluation files.", "",
             "## Learning curves", "",
             "Average reward of the training episodes on each task (per step over the "
             "256-step limit, a fall counting 0 for the rest), mean ± std over seeds (run "
             "count in the legend), against the samples each method had used so far; the "
             "bars at the bottom mark each method's distillation phases (first seed).", "",
             "![learning curves](learning_curves.png)", "", "## Tables", "",
             tables(runs)]
    if gif:
        lines += _gifs(by, out)
    fileio.write_text(md, "\n".join(lines) + "\n")
    return md


def _gifs(by: dict[str, list[RunSummary]], out: Path) -> list[str]:
    from .policy import artifact
    from .evaluate import EVAL_SEED
    from .policy.playback import render_policy

    lines = ["## Final policies on the mixed terrain", ""]
    for method, rs in by.items():
        r = rs[0]
        if r.final_policy is None:
            continue
        pol, _ = artifact.load_policy(_local(r.dir, f"{r.final_policy}.pt"))
        gif_name = f"{method}_mixed.gif"
        render_policy(pol, out / gif_name, task="mixed", seconds=8.0, seed=EVAL_SEED)
        lines += [f"{method} (`{r.final_policy}`, seed {r.seed}):", "",
                  f"![{method}]({gif_name})", ""]
    return lines
