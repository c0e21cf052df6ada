"""The comparison report: its tables are computed from run records, and regenerate exactly.

The fixture (tests/fixtures/report) holds real smoke-budget run records of two strategies
and two seeds; the expected figures here are recomputed from its JSON files independently
of the report's code.
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from plaid_cli import report, stats
from plaid_cli.errors import PlaidError

FIXTURE = Path(__file__).parent / "fixtures" / "report"
ROOT = Path(__file__).resolve().parent.parent


def _runs(base: Path) -> list[Path]:
    return sorted(base.glob("runs/*/*"))


def _eval_rows(run: Path) -> dict[str, dict]:
    res = json.loads((run / "eval.json").read_text())["results"]
    last = res[-1]["policy"]
    return {r["task"]: r for r in res if r["policy"] == last}


def _own(run: Path) -> dict[str, float]:
    idx = json.loads((run / "index.json").read_text())["steps"]
    own: dict[str, float] = {}
    for sid in sorted(idx, key=lambda s: idx[s]["started"]):
        rec = idx[sid]
        if rec["kind"] in ("learn", "inject"):
            for t, r in (rec.get("evaluation") or {}).items():
                own.setdefault(t, r["avg_reward"])
    return own


def _cell(values: list[float]) -> str:
    a = np.array(values)
    return f"{a.mean():.3f} ± {a.std(ddof=1):.3f}"


def _row(md: str, label: str) -> list[str]:
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == label:
            return cells[1:]
    raise AssertionError(f"no row {label!r} in:\n{md}")


def _section(md: str, heading: str) -> str:
    return md.split(heading, 1)[1].split("###", 1)[0]


def test_final_and_forgetting_tables_are_computed_from_the_records():
    md = report.tables([report.load_run(r) for r in _runs(FIXTURE)])
    for method in ("plaid", "multitasker"):
        runs = sorted((FIXTURE / "runs" / method).glob("*"))
        evals = [_eval_rows(r) for r in runs]
        owns = [_own(r) for r in runs]
        final = _row(_section(md, "Table 2"), f"{method} (2 seeds)")
        forget = _row(_section(md, "Table 1"), f"{method} (2 seeds)")
        for k, task in enumerate(report.PAPER_TASKS):
            if task not in evals[0]:
                assert final[k] == "—" and forget[k] == "—"
                continue
            assert final[k] == _cell([e[task]["avg_reward"] for e in evals])
            assert forget[k] == _cell([e[task]["avg_reward"] / o[task] - 1
                                       for e, o in zip(evals, owns)])
        per_seed = [np.mean([e[t]["avg_reward"] for t in e]) for e in evals]
        assert final[-2] == _cell(per_seed)
        # the IQM of the (seed, task) rewards, by hand: sorted, a quarter cut at each end
        pooled = sorted(e[t]["avg_reward"] for e in evals for t in e)
        cut = len(pooled) // 4
        iqm = float(np.mean(pooled[cut:len(pooled) - cut]))
        _, lo, hi = stats.iqm_interval([[e[t]["avg_reward"] for e in evals]
                                        for t in report.PAPER_TASKS if t in evals[0]])
        assert final[-1] == f"{iqm:.3f} [{lo:.3f}, {hi:.3f}]"
        assert lo <= iqm <= hi
        falls = _row(_section(md, "Falls"), f"{method} (2 seeds)")
        assert falls[0] == " ".join(f"{e['flat']['falls']}/{e['flat']['episodes']}"
                                    for e in evals)


def test_paper_rows_cover_all_five_tasks_when_the_runs_cover_two():
    md = report.tables([report.load_run(r) for r in _runs(FIXTURE)])
    assert _row(_section(md, "Table 2"), "plaid (paper: PTD, its own reward scale, 5 seeds)") == [
        "0.891", "0.800", "0.666", "0.602", "0.529", "0.698", "—"]  # no IQM of the paper's
    assert _row(_section(md, "Table 1"), "multitasker (paper: PTD, its own reward scale, 5 seeds)") == [
        "-0.001", "-0.053", "-0.030", "0.119", "0.000", "0.009"]


def test_a_changed_record_changes_the_table(tmp_path):
    base = tmp_path / "fx"
    shutil.copytree(FIXTURE, base)
    f = base / "runs" / "plaid" / "0" / "eval.json"
    data = json.loads(f.read_text())
    for r in data["results"]:
        if r["task"] == "flat":
            r["avg_reward"] = 0.5
    f.write_text(json.dumps(data))
    before = report.tables([report.load_run(r) for r in _runs(FIXTURE)])
    after = report.tables([report.load_run(r) for r in _runs(base)])
    other = _eval_rows(base / "runs" / "plaid" / "1")["flat"]["avg_reward"]
    assert _row(_section(after, "Table 2"), "plaid (2 seeds)")[0] == _cell([0.5, other])
    assert _row(_section(before, "Table 2"), "plaid (2 seeds)")[0] != _cell([0.5, other])


def test_the_report_regenerates_byte_for_byte(tmp_path):
    dirs = _runs(FIXTURE)
    a = report.make_report(dirs, tmp_path / "a", gif=False, name="README.md")
    b = report.make_report(dirs, tmp_path / "b", gif=False, name="README.md")
    assert a.read_bytes() == b.read_bytes()
    assert (tmp_path / "a" / "learning_curves.png").stat().st_size > 10_000
    assert report.tables([report.load_run(d) for d in dirs]) in a.read_text()


def test_the_pairwise_reading_is_welch_on_the_per_seed_averages():
    md = report.tables([report.load_run(r) for r in _runs(FIXTURE)])
    avg = {m: [float(np.mean([e[t]["avg_reward"] for e in [_eval_rows(r)] for t in e]))
               for r in sorted((FIXTURE / "runs" / m).glob("*"))]
           for m in ("plaid", "multitasker")}
    diff, lo, hi = report.welch_interval(avg["plaid"], avg["multitasker"])
    cells = _row(_section(md, "PLAID against"), "plaid − multitasker")
    assert cells[0] == f"{diff:+.3f}"
    assert cells[1] == f"[{lo:+.3f}, {hi:+.3f}]"
    assert cells[4] == report.verdict((diff, lo, hi), +1, (2, 2))
    # P(PLAID > MultiTasker) by hand: per task the share of seed pairs PLAID wins (ties 1/2)
    rows = {m: [_eval_rows(r) for r in sorted((FIXTURE / "runs" / m).glob("*"))]
            for m in ("plaid", "multitasker")}
    tasks = [t for t in report.PAPER_TASKS if t in rows["plaid"][0]]
    per_task = []
    for t in tasks:
        wins = [(x[t]["avg_reward"] > y[t]["avg_reward"]) + 0.5 * (x[t]["avg_reward"]
                                                                    == y[t]["avg_reward"])
                for x in rows["plaid"] for y in rows["multitasker"]]
        per_task.append(np.mean(wins))
    p, plo, phi = stats.improvement_interval(
        *[[[e[t]["avg_reward"] for e in rows[m]] for t in tasks] for m in ("plaid", "multitasker")])
    assert p == pytest.approx(np.mean(per_task))
    assert cells[2] == f"{p:.2f} [{plo:.2f}, {phi:.2f}]"


def test_welch_interval_by_hand():
    # equal variances (1) and sizes (3): se = sqrt(2/3), df = 4, t = 2.7764451 (exact)
    diff, lo, hi = report.welch_interval([1, 2, 3], [4, 5, 6])
    half = 2.7764451051977987 * math.sqrt(2 / 3)
    assert diff == pytest.approx(-3.0)
    assert (lo, hi) == (pytest.approx(-3 - half), pytest.approx(-3 + half))
    assert report.verdict((diff, lo, hi), +1, (3, 3)) == "refuted"
    assert report.verdict((diff, lo, hi), -1, (3, 3)) == "reproduced"
    assert report.verdict((0.1, -0.2, 0.4), +1, (3, 3)).startswith("not separable")
    assert report.welch_interval([1.0], [2.0, 3.0]) is None
    assert report.verdict(None, +1, (1, 2)).startswith("not separable")


def test_t_quantiles_are_exact_and_fall_with_df():
    # the printed tables' values, to their 3 decimals; fractional df need no interpolation
    assert stats.t_quantile(4) == pytest.approx(2.776, abs=5e-4)
    assert stats.t_quantile(1) == pytest.approx(12.706, abs=5e-4)
    assert stats.t_quantile(1e9) == pytest.approx(1.960, abs=1e-3)
    qs = [stats.t_quantile(df) for df in np.linspace(1, 200, 400)]
    assert all(a > b for a, b in zip(qs, qs[1:]))
    assert 3.182 > stats.t_quantile(3.5) > 2.776


def test_a_stored_mixed_evaluation_shows_only_for_its_own_policy(tmp_path):
    base = tmp_path / "fx"
    shutil.copytree(FIXTURE, base)
    run = base / "runs" / "plaid" / "0"
    sha = _eval_rows(run)["flat"]["sha256"]
    stored = {"sha256": sha, "episodes": 4, "seconds": 60, "crossed": 3, "falls": 1,
              "distance": 41.25, "avg_reward": 0.7}
    (run / report.MIXED_FILE).write_text(json.dumps(stored))
    (base / "runs" / "plaid" / "1" / report.MIXED_FILE).write_text(
        json.dumps({**stored, "sha256": "0" * 64}))  # made for another policy: ignored
    md = report.tables([report.load_run(r) for r in _runs(base)])
    mixed = _section(md, "Mixed terrain")
    assert "| plaid | 0 | 3/4 (60 s) | 41.2 | 0.700 |" in mixed
    assert "| plaid | 1 | not evaluated | — | — |" in mixed


def test_unfinished_runs_are_listed_but_left_out(tmp_path):
    base = tmp_path / "fx"
    shutil.copytree(FIXTURE, base)
    idx = base / "runs" / "multitasker" / "1" / "index.json"
    data = json.loads(idx.read_text())
    del data["steps"]["eval"]["finished"]
    idx.write_text(json.dumps(data))
    md = report.tables([report.load_run(r) for r in _runs(base)])
    assert _row(_section(md, "Table 2"), "multitasker (1 seed)")
    assert "unfinished: left out" in _section(md, "### Runs")


def test_a_directory_without_a_run_record_is_a_clear_error(tmp_path):
    with pytest.raises(PlaidError, match="not a plaid run directory"):
        report.load_run(tmp_path)


def test_the_committed_results_regenerate_from_the_committed_run_records():
    """docs/results/README.md holds exactly the tables its run records give today."""
    readme = ROOT / "docs" / "results" / "README.md"
    if not readme.exists():
        pytest.skip("no docs/results/README.md in this checkout")
    text = readme.read_text()
    runs = re.findall(r"^\| \S+ \| \S+ \| `([^`]+)` \|", text.split("### Runs", 1)[1], re.M)
    assert runs, "the results page lists no run records"
    missing = [r for r in runs if not (ROOT / r / "index.json").exists()]
    if missing:
        pytest.skip(f"run records not in this checkout: {missing}")
    import os

    cwd = os.getcwd()
    os.chdir(ROOT)  # the page names its runs relative to the project root
    try:
        md = report.tables([report.load_run(Path(r)) for r in runs])
    finally:
        os.chdir(cwd)
    assert md in text


def test_cli_report_writes_the_page_and_refuses_a_non_run(plaid, tmp_path):
    p = plaid("report", *_runs(FIXTURE), "-o", tmp_path / "rep", "--no-gif", "--name",
              "README.md")
    page = (tmp_path / "rep" / "README.md").read_text()
    assert report.tables([report.load_run(r) for r in _runs(FIXTURE)]) in page
    assert "README.md" in p.stdout
    bad = plaid("report", tmp_path, "-o", tmp_path / "x", "--no-gif", check=False)
    assert bad.returncode != 0 and "not a plaid run directory" in bad.stderr + bad.stdout


def _learn_record(run: Path, step: str, task: str, parents: list[str], fp: str,
                  curve: list[float], result: float, falls: int, started: str) -> dict:
    """A finished learn step on one task: its metrics rows (128 samples each) on disk and
    its index entry."""
    rows = [{"samples": 128 * (i + 1), "charts/avg_reward": 0.0,
             f"charts/avg_reward/{task}": y} for i, y in enumerate(curve)]
    (run / f"{step}.metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return {"kind": "learn", "fingerprint": fp, "parents": parents, "tasks": [task],
            "artifact": f"models/x/{step}.pt", "started": started,
            "finished": started, "samples": 128 * len(curve),
            "evaluation": {task: {"avg_reward": result, "falls": falls, "episodes": 10}}}


def _record(base: Path, method: str, seed: int, steps: dict) -> Path:
    run = base / method / str(seed)
    run.mkdir(parents=True)
    recs = {sid: _learn_record(run, sid, **kw) for sid, kw in steps.items()}
    (run / "index.json").write_text(json.dumps({"format": 1, "curriculum": method,
                                                "seed": seed, "steps": recs}))
    return run


def test_transfer_against_scratch_is_computed_from_the_learn_steps(tmp_path):
    """Jumpstart, mean, samples to the level and the Welch differences, by hand; a step
    reused by a second run (same fingerprint) counts once; a task learned only one way
    (flat) is left out."""
    up = [0.5, 0.6, 0.7, 0.8, 0.9, 0.9, 0.9, 0.9]      # rolling mean of 5 hits 0.8 at row 7
    slow = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]    # never gets there
    slow2 = [0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.0, 1.0]   # row 7: mean(.5 .7 .9 1 1) = .82
    flat = dict(step="learn-flat", task="flat", parents=[], curve=up, result=0.9, falls=0,
                started="1")
    runs = []
    for seed, (res, f) in enumerate([(0.90, 0), (0.80, 2)]):
        runs.append(_record(tmp_path, "plaid", seed, {
            "learn-flat": {**{k: v for k, v in flat.items() if k != "step"}, "fp": f"f{seed}"},
            "learn-incline": dict(task="incline", parents=["inject-terrain"], fp=f"t{seed}",
                                  curve=up, result=res, falls=f, started="2")}))
    for seed, (res, c) in enumerate([(0.95, slow), (0.85, slow2)]):
        runs.append(_record(tmp_path, "parallel", seed, {
            "learn-incline": dict(task="incline", parents=[], fp=f"s{seed}", curve=c,
                                  result=res, falls=0, started="2")}))
    # a curriculum comparing its own pair: none-transfer-* against none-scratch-*
    for seed in (0, 1):
        runs.append(_record(tmp_path, "tvs", seed, {
            "none-transfer-incline": dict(task="incline", parents=["none-inject-terrain"],
                                          fp=f"nt{seed}", curve=up, result=0.7, falls=1,
                                          started="2"),
            "none-scratch-incline": dict(task="incline", parents=[], fp=f"ns{seed}",
                                         curve=slow, result=0.6 + 0.1 * seed, falls=3,
                                         started="3")}))
    # tl_only seed 0 reused plaid seed 0's incline transfer: the same fingerprint
    runs.append(_record(tmp_path, "tl_only", 0, {
        "learn-incline": dict(task="incline", parents=["inject-terrain"], fp="t0", curve=up,
                              result=0.90, falls=0, started="2")}))
    summaries = [report.load_run(r) for r in runs]
    steps = report.new_task_steps(summaries)
    assert sorted((s.method, s.task, s.seed) for s in steps if s.method != "tvs") == [
        ("parallel", "incline", 0), ("parallel", "incline", 1), ("plaid", "flat", 0),
        ("plaid", "flat", 1), ("plaid", "incline", 0), ("plaid", "incline", 1)]
    t = next(s for s in steps if s.method == "plaid" and s.task == "incline")
    assert t.start == "transfer from inject-terrain"
    assert t.jumpstart == pytest.approx(0.7) and t.mean == pytest.approx(np.mean(up))
    assert t.to_level == 7 * 128
    by_seed = {s.seed: s for s in steps if s.method == "parallel"}
    assert by_seed[0].to_level is None and by_seed[1].to_level == 7 * 128
    assert by_seed[0].start == "scratch"

    md = "\n".join(report._transfer_table(summaries))
    assert "| flat |" not in md and "tl_only" not in md
    row = _row(md, "incline")  # the first incline row: plaid's transfer
    assert row[:4] == ["plaid", "learn-incline", "transfer from inject-terrain", "2"]
    assert row[4] == "0.700 ± 0.000" and row[7] == "0.850 ± 0.071" and row[8] == "0/10 2/10"
    assert row[6] == "896 ± 0 (n 2)"

    def diff_row(start: str) -> list[str]:
        line = next(x for x in md.splitlines() if x.startswith(start))
        return [c.strip() for c in line.strip().strip("|").split("|")]

    d, lo, hi = report.welch_interval([0.90, 0.80], [0.95, 0.85])
    cells = diff_row("| incline | plaid: learn-incline |")
    assert cells[2] == "parallel: learn-incline"  # no scratch of its own: the strategies'
    assert cells[3] == f"{d:+,.3f} [{lo:+,.3f}, {hi:+,.3f}]"
    assert "too few seeds" in cells[5]  # only one scratch seed reached the level
    d, lo, hi = report.welch_interval([0.7, 0.7], [0.6, 0.7])
    cells = diff_row("| incline | tvs: none-transfer-incline |")
    assert cells[2] == "tvs: none-scratch-incline"  # its own family, not Parallel's
    assert cells[3] == f"{d:+,.3f} [{lo:+,.3f}, {hi:+,.3f}]"
    # the transfer reached the level on both seeds, its scratch on neither: said in words
    assert cells[4] == ("— (only transfer reached 0.8: transfer on 2 of 2 seeds, "
                        "scratch on 0 of 2)")
    assert cells[5].startswith("speed: transfer better; result:")


def test_what_was_run_is_read_from_the_runs_curriculum(tmp_path, monkeypatch):
    """The 'What was run' table: learner, action form, budget tier and training episode
    lengths from the curriculum file the index names, with the overrides it records."""
    monkeypatch.chdir(ROOT)
    ran = report._what_ran({"file": "curricula/plaid_long.yaml", "seed": 0, "overrides": []})
    assert ran == {"learner": "ppo", "action": "reference", "budget": "hour",
                   "episodes": "256 actions (8.5 s), 3,072 actions (102.4 s)"}
    paper = report._what_ran({"file": "curricula/paper/plaid.yaml", "seed": 0,
                              "overrides": ["--budget smoke"]})
    assert paper["learner"] == "ptd" and paper["action"] == "none"
    assert paper["budget"] == "smoke"
    gone = report._what_ran({"file": str(tmp_path / "gone.yaml"), "seed": 0})
    assert set(gone.values()) == {"not recorded"}
    md = report.tables([report.load_run(ROOT / "models" / "plaid_reset_std" / "0")])
    row = next(ln for ln in md.splitlines() if ln.startswith("| plaid_reset_std | "))
    assert row.split(" | ")[1:5] == ["ppo", "reference", "hour", "256 actions (8.5 s)"]
