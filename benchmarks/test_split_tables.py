"""Markdown tables of ``docs/results/test_split.json`` (made by evaluate_test_split.py).

    python benchmarks/test_split_tables.py [docs/results/test_split.json] \
        [--md docs/results/test_split.md]

Per method (a run directory's curriculum, ``models/<method>/<seed>``): the final policy's
average reward per task on the *test* split (mean over seeds ± their std; per seed with
the evaluation's standard error and falls), the mixed terrain crossed, the paper's 100 s
episodes, and retention against each task's expert, where those phases have run. The
validation figures the tables so far used (each run's own ``eval`` step: 10 episodes x
20 s on the validation seed) stand beside them. Only what the JSON holds is shown; a
method missing a phase says so.
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import defaultdict
from pathlib import Path

TASKS = ("flat", "incline", "steps", "slopes", "gaps")


def _validation(run: str) -> dict[str, float]:
    """The run's own evaluation (validation split) of its final policy, per task."""
    idx = json.loads((Path(run) / "index.json").read_text())["steps"]
    evals = [s for s, r in idx.items() if r.get("kind") == "evaluate" and r.get("finished")]
    data = json.loads((Path(run) / f"{evals[-1]}.json").read_text())["results"]
    final = data[-1]["policy"]
    return {r["task"]: r["avg_reward"] for r in data if r["policy"] == final}


def _ms(values: list[float]) -> str:
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.3f}"
    return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"


def tables(data: dict) -> str:
    by: dict[str, dict[str, dict]] = defaultdict(dict)
    for run, entries in data["runs"].items():
        method, seed = Path(run).parent.name, Path(run).name
        by[method][seed] = {"run": run, **entries}
    some = next(iter(next(iter(by.values())).values()))
    short = next((k.split("/")[2] for k in some if k.startswith("final/flat/")), "20s")
    made = data.get("commands") or [data.get("command", "?")]
    out = [f"Test split (terrain seeds from {data['seed']:,}), evaluation only: no policy, "
           "default or setting was chosen on it. Made by " + "; then ".join(
               f"`{c}`" for c in made) + ".",
           "", f"### Final policy, {short} episodes (mean over seeds ± std over seeds)", "",
           "| method (seeds) | " + " | ".join(TASKS) + " | average | validation average "
           "(10 x 20 s) | falls per seed |", "|---" * (len(TASKS) + 4) + "|"]
    per_seed = ["", "### Per seed: average reward ± its standard error over the episodes "
                "(falls)", "", "| run | " + " | ".join(TASKS) + " |",
                "|---" * (len(TASKS) + 1) + "|"]
    for method, seeds in by.items():
        cells, avgs, vals, falls = [], [], [], []
        for t in TASKS:
            cells.append(_ms([s[f"final/{t}/{short}"]["avg_reward"] for s in seeds.values()
                              if f"final/{t}/{short}" in s]))
        for seed, s in sorted(seeds.items()):
            got = [s[f"final/{t}/{short}"] for t in TASKS if f"final/{t}/{short}" in s]
            if len(got) == len(TASKS):
                avgs.append(statistics.mean(e["avg_reward"] for e in got))
                falls.append(f"{sum(e['falls'] for e in got)}/{sum(e['episodes'] for e in got)}")
                v = _validation(s["run"])
                vals.append(statistics.mean(v[t] for t in TASKS))
            per_seed.append(f"| {s['run']} | " + " | ".join(
                f"{s[k]['avg_reward']:.3f} ± {s[k]['avg_reward_se']:.3f} ({s[k]['falls']})"
                if (k := f"final/{t}/{short}") in s else "—" for t in TASKS) + " |")
        out.append(f"| {method} ({', '.join(sorted(seeds))}) | " + " | ".join(cells)
                   + f" | {_ms(avgs)} | {_ms(vals)} | {', '.join(falls) or '—'} |")
    out += per_seed
    mixed = [(m, s) for m, seeds in by.items() for s in [seeds]
             if any(k.startswith("final/mixed/") for e in seeds.values() for k in e)]
    if mixed:
        out += ["", "### Mixed terrain, zero-shot (crossed without a fall, per seed)", "",
                "| method | crossed per seed | mean distance m |", "|---|---|---|"]
        for method, seeds in mixed:
            got = [(seed, e) for seed, s in sorted(seeds.items()) for k, e in s.items()
                   if isinstance(e, dict) and k.startswith("final/mixed/")]
            out.append(f"| {method} | " + ", ".join(f"{e['crossed']}/{e['episodes']}"
                                                     for _, e in got)
                       + f" ({got[0][1]['seconds']:g} s) | "
                       + _ms([e["distance"] for _, e in got]) + " |")
    longs = [(m, seeds) for m, seeds in by.items()
             if any(k.endswith("/100s") for s in seeds.values() for k in s)]
    if longs:
        out += ["", "### The paper's episodes: up to 100 s (falls per task and seed; mean "
                "time survived s)", "", "| run | " + " | ".join(TASKS) + " |",
                "|---" * (len(TASKS) + 1) + "|"]
        for method, seeds in longs:
            for seed, s in sorted(seeds.items()):
                out.append(f"| {s['run']} | " + " | ".join(
                    f"{s[k]['falls']}/{s[k]['episodes']} ({s[k]['time_survived']:.0f} s)"
                    if (k := f"final/{t}/100s") in s else "—" for t in TASKS) + " |")
    rets = [(m, seeds) for m, seeds in by.items()
            if any(k.startswith("expert/") for s in seeds.values() for k in s)]
    if rets:
        out += ["", f"### Retention on the test split: final / expert ({short})", "",
                "| run | " + " | ".join(TASKS) + " |", "|---" * (len(TASKS) + 1) + "|"]
        for method, seeds in rets:
            for seed, s in sorted(seeds.items()):
                out.append(f"| {s['run']} | " + " | ".join(
                    f"{s[f'final/{t}/{short}']['avg_reward'] / s[k]['avg_reward']:.1%}"
                    if (k := f"expert/{t}/{short}") in s and f"final/{t}/{short}" in s
                    else "—" for t in TASKS) + " |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("json", type=Path, nargs="?", default=Path("docs/results/test_split.json"))
    ap.add_argument("--md", type=Path, help="also write the tables here")
    args = ap.parse_args(argv)
    md = tables(json.loads(args.json.read_text()))
    if args.md:
        args.md.write_text(md)
    print(md)
    return md


if __name__ == "__main__":
    main()
