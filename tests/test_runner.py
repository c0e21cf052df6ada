"""The runner: a real curriculum through ``plaid run``, caching on the second run, plans
that say why, every strategy at the smoke budget, and kill -9 in the middle then resume."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

TINY = "{num_envs: 4, horizon: 32, minibatch: 64}"
DTINY = "{num_envs: 4, horizon: 16, minibatch: 64, updates_per_iter: 2}"


def explicit(budget=256, settings=TINY):
    return f"""
version: 1
name: tiny
defaults:
  learner: ppo
  settings: {settings}
  distill_settings: {DTINY}
  seeds: [0]
  eval: {{episodes: 1, seconds: 0.5}}
steps:
  - id: flat
    learn: {{task: flat, budget: {budget}}}
  - id: flat-sighted
    inject: {{from: flat, features: [terrain]}}
  - id: incline
    learn: {{task: incline, from: flat-sighted, budget: 128}}
  - id: both
    distill: {{experts: {{flat: flat, incline: incline}}, init: incline, budget: 128}}
  - id: eval
    evaluate: {{policies: [both], tasks: [flat, incline]}}
"""


def read_index(d: Path) -> dict:
    return json.loads((d / "index.json").read_text())["steps"]


def test_run_then_rerun_is_cached_and_plans_say_why(plaid, tmp_path):
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    p = plaid("run", cur, "--runs", "runs", "--report", "rep", cwd=tmp_path)
    run = tmp_path / "runs" / "tiny" / "0"
    idx = read_index(run)
    assert set(idx) == {"flat", "flat-sighted", "incline", "both", "eval"}
    assert all(r.get("finished") for r in idx.values())
    for sid in ("flat", "flat-sighted", "incline", "both"):
        assert (run / f"{sid}.pt").is_file()
    res = json.loads((run / "eval.json").read_text())["results"]
    assert [r["task"] for r in res] == ["flat", "incline"]
    m = json.loads(plaid("models", "show", run / "both.pt", "--json", cwd=tmp_path).stdout)
    assert m["lineage"]["step"] == "both" and m["lineage"]["curriculum"] == "tiny"
    # each step's artifact names the fingerprint its run record has
    for sid in ("flat", "flat-sighted", "incline", "both"):
        lin = json.loads(plaid("models", "show", run / f"{sid}.pt", "--json",
                               cwd=tmp_path).stdout)["lineage"]
        assert lin["fingerprint"] == idx[sid]["fingerprint"] and len(lin["fingerprint"]) == 64
    assert set(m["lineage"]["experts"]) == {"flat", "incline"}
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "Final policy" in report and "Forgetting" in report
    assert (tmp_path / "rep" / "learning_curves.png").stat().st_size > 1000
    # plaid eval accepts a run step as well as a file
    plaid("eval", "tiny:both", "--runs", "runs", "--episodes", 1, "--seconds", 0.2, cwd=tmp_path)

    finished = {k: v["finished"] for k, v in idx.items()}
    t0 = time.monotonic()
    p = plaid("run", cur, "--runs", "runs", cwd=tmp_path)
    assert time.monotonic() - t0 < 60
    assert p.stdout.count("cached") == 5 and "▶" not in p.stdout
    assert {k: v["finished"] for k, v in read_index(run).items()} == finished

    # a changed setting reruns that step and, through it, its descendants
    cur.write_text(explicit(budget=384))
    p = plaid("plan", cur, "--runs", "runs", cwd=tmp_path).stdout
    rows = {line.split("│")[1].strip(): line for line in p.splitlines() if "│" in line}
    assert "settings changed" in rows["flat"] and "parent changed" in rows["incline"]
    assert "parent changed" in rows["eval"]
    mer = plaid("plan", cur, "--runs", "runs", "--format", "mermaid", cwd=tmp_path).stdout
    assert all(s in mer for s in ("flat-sighted", "incline", "both", "eval"))


@pytest.mark.parametrize("strategy", ["plaid", "multitasker", "parallel", "tl_only"])
def test_every_strategy_runs_at_the_smoke_budget(plaid, tmp_path, strategy):
    cur = tmp_path / f"{strategy}.yaml"
    cur.write_text(f"""
version: 1
name: {strategy}
strategy: {strategy}
order: [flat, incline]
defaults:
  budget: smoke
  settings: {TINY}
  distill_settings: {DTINY}
  eval: {{episodes: 1, seconds: 0.5}}
""")
    extra = []
    if strategy == "parallel":  # independent learn steps, two at a time
        extra = ["--jobs", 2]
    if strategy == "tl_only":  # one run directory per seed
        extra = ["--seed", 0, "--seed", 1]
    plaid("run", cur, "--runs", "runs", *extra, cwd=tmp_path)
    for seed in ([0, 1] if strategy == "tl_only" else [0]):
        idx = read_index(tmp_path / "runs" / strategy / str(seed))
        assert idx and all(r.get("finished") for r in idx.values())
        kinds = {r["kind"] for r in idx.values()}
        assert "evaluate" in kinds and "learn" in kinds
        if strategy in ("plaid", "parallel"):
            assert "distill" in kinds


def test_bad_curriculum_is_a_clear_error(plaid, tmp_path):
    cur = tmp_path / "bad.yaml"
    cur.write_text(explicit().replace("from: flat-sighted", "from: flat-sightd"))
    p = plaid("run", cur, cwd=tmp_path, check=False)
    assert p.returncode == 2 and "bad.yaml:" in p.stderr and "flat-sighted" in p.stderr


def test_kill_9_in_a_long_learn_step_then_resume(plaid, tmp_path):
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit(budget=12_800))
    run = tmp_path / "runs" / "tiny" / "0"
    proc = plaid.start("run", cur, "--runs", "runs", "--checkpoint-every", "1", cwd=tmp_path,
                       output=False)
    ckpt = run / "flat.ckpt.pt"
    t0 = time.time()
    while not ckpt.exists():
        assert time.time() - t0 < 240 and proc.poll() is None
        time.sleep(0.2)
    time.sleep(1.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    idx = read_index(run)
    assert idx["flat"].get("started") and not idx["flat"].get("finished")
    assert not (run / "flat.pt").exists()  # no half artifact
    p = plaid("plan", cur, "--runs", "runs", cwd=tmp_path).stdout
    assert "incomplete" in p
    p = plaid("run", cur, "--runs", "runs", "--checkpoint-every", "1", cwd=tmp_path)
    assert "resuming" in p.stdout
    idx = read_index(run)
    assert all(r.get("finished") for r in idx.values())
    rows = [json.loads(line) for line in (run / "flat.metrics.jsonl").read_text().splitlines()]
    samples = [r["samples"] for r in rows]
    assert samples == list(range(128, 12_800 + 1, 128))  # nothing lost, nothing twice


def test_only_runs_the_chosen_steps_and_what_they_use(plaid, tmp_path):
    """--only incline runs flat, flat-sighted and incline and leaves the distillation and
    the evaluation to the next run, which finds the three cached; an id that is not a step
    is refused, naming the closest one."""
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    p = plaid("plan", cur, "--runs", "runs", "--only", "incline", cwd=tmp_path)
    assert p.stdout.count("not selected") == 2
    plaid("run", cur, "--runs", "runs", "--only", "incline", "-q", cwd=tmp_path)
    idx = read_index(tmp_path / "runs" / "tiny" / "0")
    assert {k for k, v in idx.items() if v.get("finished")} == {"flat", "flat-sighted",
                                                                 "incline"}
    assert "both" not in idx and "eval" not in idx
    p = plaid("run", cur, "--runs", "runs", cwd=tmp_path)
    assert p.stdout.count("cached") == 3 and "▶ both" in p.stdout
    assert all(r.get("finished") for r in read_index(tmp_path / "runs" / "tiny" / "0").values())
    bad = plaid("run", cur, "--runs", "runs", "--only", "inclin", cwd=tmp_path, check=False)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr
    assert "--only 'inclin' is not a step" in bad.stderr and "'incline'" in bad.stderr
