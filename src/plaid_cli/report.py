"""``plaid report RUN_DIR... -o report/``: Markdown and PNG plots for finished runs.

A run directory is ``<out>/<curriculum>/<seed>`` (its ``index.json``); runs of the same
curriculum are one *method*, their seeds averaged (mean ± std). The report has:

- learning curves per method: reward per step of the training episodes against the
  cumulative samples of the curriculum's chain, transfer (learn) and distillation phases
  in different colours (the paper's Figure 3);
- the final-policy table: average reward per task of the last evaluated policy, and the
  mean, next to the paper's Table 2 numbers where the method is one of the paper's;
- the forgetting table: relative change of that final average reward versus the policy at
  the end of the task's own training (the first learn step that trained on the task;
  0 = none, -1 = all forgotten), next to the paper's Table 1;
- a GIF of each method's final policy on the mixed terrain (``--gif``).
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from .errors import PlaidError

#: Berseth et al. 2018, Table 2 (final policy, average reward) and Table 1 (forgetting)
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


def load_run(run_dir: Path) -> dict[str, Any]:
    idx = run_dir / "index.json"
    if not idx.exists():
        raise PlaidError(f"{run_dir} is not a plaid run directory (no index.json); give "
                         "directories like models/<curriculum>/<seed>")
    from .runner.store import read_index

    data = read_index(idx)  # the run store's reader: a damaged index is a clear error
    return {"dir": run_dir, "curriculum": data.get("curriculum", run_dir.parent.name),
            "seed": data.get("seed"), "steps": data["steps"]}


def _order(steps: dict[str, dict]) -> list[str]:
    """Step ids in the order they started (the chain's order)."""
    return sorted(steps, key=lambda s: steps[s].get("started", ""))


def curve(run: dict) -> list[dict]:
    """Training rows over the run's learn/distill steps in order: cumulative samples,
    the step, its phase, and the metrics row (``charts/avg_reward[/<task>]``)."""
    out, offset = [], 0.0
    for sid in _order(run["steps"]):
        rec = run["steps"][sid]
        if rec.get("kind") not in ("learn", "distill") or not rec.get("finished"):
            continue
        f = Path(rec["artifact"]).with_suffix("")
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


def _task_series(c: list[dict], task: str) -> tuple[np.ndarray, np.ndarray]:
    pts = [(p["x"], p["row"][f"charts/avg_reward/{task}"]) for p in c
           if f"charts/avg_reward/{task}" in p["row"]]
    if not pts:
        return np.zeros(0), np.zeros(0)
    x, y = zip(*pts)
    return np.array(x), np.array(y)


def _phases(c: list[dict]) -> list[tuple[float, float, str]]:
    """(start, end, phase) intervals of the chain's steps."""
    spans: list[list] = []
    for p in c:
        if spans and spans[-1][3] == p["step"]:
            spans[-1][1] = p["x"]
        else:
            spans.append([spans[-1][1] if spans else 0.0, p["x"], p["phase"], p["step"]])
    return [(a, b, ph) for a, b, ph, _ in spans]


def final_and_own(run: dict) -> tuple[dict[str, float], dict[str, float]]:
    """Final policy's average reward per task, and each task's own-training figure."""
    final: dict[str, float] = {}
    evals = [s for s in _order(run["steps"]) if run["steps"][s].get("kind") == "evaluate"
             and run["steps"][s].get("finished")]
    if evals:
        res = json.loads(Path(run["steps"][evals[-1]]["artifact"]).read_text())["results"]
        last_policy = res[-1]["policy"]
        final = {r["task"]: r["avg_reward"] for r in res if r["policy"] == last_policy}
    own: dict[str, float] = {}
    for sid in _order(run["steps"]):
        rec = run["steps"][sid]
        # a learn step's own figures, or those an inject step carries from its parent
        if rec.get("kind") in ("learn", "inject") and rec.get("finished"):
            for task, r in (rec.get("evaluation") or {}).items():
                own.setdefault(task, r["avg_reward"] if isinstance(r, dict) else float(r))
    return final, own


def _mean_std(values: list[float]) -> str:
    if not values:
        return "—"
    a = np.array(values)
    return f"{a.mean():.3f}" + (f" ± {a.std():.3f}" if len(a) > 1 else "")


def _method(curriculum: str) -> str:
    return curriculum.replace("-", "_")


def make_report(run_dirs: list[Path], out: Path, gif: bool = True) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [load_run(Path(d)) for d in run_dirs]
    by_method: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        by_method[r["curriculum"]].append(r)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["# plaid report", "", f"Runs: {', '.join(str(r['dir']) for r in runs)}", ""]

    # learning curves: one panel per task, one line per method (mean ± std over seeds);
    # the first method's distillation phases shaded orange (the paper's Figure 3)
    curves = {m: [curve(r) for r in rs] for m, rs in by_method.items()}
    all_tasks = []
    for cs in curves.values():
        for c in cs:
            for p in c:
                for k in p["row"]:
                    if k.startswith("charts/avg_reward/") and k[18:] not in all_tasks:
                        all_tasks.append(k[18:])
    n = max(len(all_tasks), 1)
    fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 3.5), squeeze=False, sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, task in zip(axes[0], all_tasks):
        for k, (method, cs) in enumerate(curves.items()):
            series = [_task_series(c, task) for c in cs]
            series = [(x, y) for x, y in series if len(x)]
            if not series:
                continue
            col = colours[k % len(colours)]
            if k == 0:
                for a, b, ph in _phases(cs[0]):
                    if ph == "distill":
                        ax.axvspan(a, b, color="tab:orange", alpha=0.12, lw=0)
            xmax = min(x[-1] for x, _ in series)
            grid = np.linspace(min(x[0] for x, _ in series), xmax, 200)
            ys = np.array([np.interp(grid, x, y) for x, y in series])
            ax.plot(grid, ys.mean(0), color=col, lw=1.2, label=f"{method} ({len(series)})")
            if len(series) > 1:
                ax.fill_between(grid, ys.mean(0) - ys.std(0), ys.mean(0) + ys.std(0),
                                color=col, alpha=0.2)
        ax.set(title=task, xlabel="samples (cumulative over the curriculum)",
               ylabel="average reward", ylim=(0, 1))
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "learning_curves.png", dpi=100)
    plt.close(fig)
    lines += ["## Learning curves", "",
              "Average reward of the training episodes on each task (per step over the 256-step "
              "limit, a fall counting 0 for the rest), mean ± std over seeds (run count in the "
              "legend); orange background: distillation phases of the first method.", "",
              "![learning curves](learning_curves.png)", ""]

    # final-policy and forgetting tables
    tasks: list[str] = []
    finals, forgets = {}, {}
    for method, rs in by_method.items():
        per_task, per_forget = defaultdict(list), defaultdict(list)
        for r in rs:
            final, own = final_and_own(r)
            for t, v in final.items():
                per_task[t].append(v)
                if own.get(t):
                    per_forget[t].append(v / own[t] - 1.0)
                if t not in tasks:
                    tasks.append(t)
        finals[method], forgets[method] = per_task, per_forget
    for title, table, paper in (("Final policy: average reward per task (Table 2)", finals,
                                 PAPER_FINAL),
                                ("Forgetting: relative change vs the task's own training "
                                 "(Table 1)", forgets, PAPER_FORGETTING)):
        lines += [f"## {title}", "", "| method | " + " | ".join(tasks) + " | average |",
                  "|---|" + "---|" * (len(tasks) + 1)]
        for method, per_task in table.items():
            means = [float(np.mean(per_task[t])) for t in tasks if per_task.get(t)]
            lines.append(f"| {method} | " + " | ".join(_mean_std(per_task.get(t, []))
                                                     for t in tasks)
                         + f" | {np.mean(means):.3f} |" if means else f"| {method} | — |")
            pm = paper.get(_method(method))
            if pm:
                vals = [pm.get(t) for t in tasks]
                known = [v for v in vals if v is not None]
                lines.append(f"| {method} (paper) | " + " | ".join(
                    "—" if v is None else f"{v:.3f}" for v in vals)
                    + (f" | {np.mean(known):.3f} |" if known else " | — |"))
        lines.append("")

    if gif:
        from .policy import artifact
        from .policy.playback import render_policy

        lines += ["## Final policies on the mixed terrain", ""]
        for method, rs in by_method.items():
            r = rs[0]
            finals_ = [s for s in _order(r["steps"]) if r["steps"][s].get("kind") in
                       ("learn", "distill", "inject") and r["steps"][s].get("finished")]
            if not finals_:
                continue
            pol, _ = artifact.load_policy(r["steps"][finals_[-1]]["artifact"])
            name = f"{method}_mixed.gif"
            render_policy(pol, out / name, task="mixed", seconds=8.0, seed=0)
            lines += [f"{method} (`{finals_[-1]}`, seed {r['seed']}):", "", f"![{method}]({name})",
                      ""]
    md = out / "report.md"
    md.write_text("\n".join(lines) + "\n")
    return md
