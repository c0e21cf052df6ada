"""``--json``: each command's one shape (the README's "JSON output"), on stdout alone, so
that ``plaid ... --json | jq`` works; progress and notices stay on stderr."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FLAT = ROOT / "models" / "flat.pt"
TINY = ["--set", "num_envs=4", "--set", "horizon=32", "--set", "minibatch=64"]
DTINY = [*TINY[:2], "--set", "horizon=16", "--set", "minibatch=64", "--set", "updates_per_iter=2"]
CURRICULUM = """\
version: 1
name: tinyjson
defaults:
  learner: ppo
  settings: {num_envs: 4, horizon: 32, minibatch: 64}
  seeds: [0]
  eval: {episodes: 1, seconds: 0.5}
steps:
  - id: flat
    learn: {task: flat, budget: 128}
  - id: flat-sighted
    inject: {from: flat, features: [terrain]}
  - id: eval
    evaluate: {policies: [flat-sighted], tasks: [flat]}
"""
#: what train, distill and inject --json print about the file they wrote
WRITTEN = {"file", "sha256", "tasks", "features", "learner", "samples", "wall_time_s",
           "evaluation"}


def stdout_json(p):
    """The JSON on stdout: all of stdout, nothing before or after it."""
    return json.loads(p.stdout)


@pytest.fixture(scope="module")
def ran(tmp_path_factory, plaid):
    """A tiny curriculum: its plan before the run, the run, and its plan after."""
    d = tmp_path_factory.mktemp("json")
    (d / "c.yaml").write_text(CURRICULUM)
    before = stdout_json(plaid("plan", "c.yaml", "--runs", "runs", "--json", cwd=d))
    p = plaid("run", "c.yaml", "--runs", "runs", "--json", cwd=d)
    after = stdout_json(plaid("plan", "c.yaml", "--runs", "runs", "--json", cwd=d))
    return d, before, p, after


def test_plan_json_per_seed_its_dir_and_steps(ran):
    _, before, _, after = ran
    (seed,) = before
    assert set(seed) == {"curriculum", "seed", "dir", "steps"}
    assert seed["curriculum"] == "tinyjson" and seed["seed"] == 0
    assert Path(seed["dir"]) == Path("runs/tinyjson/0")
    flat, sighted, ev = seed["steps"]
    assert set(flat) == {"id", "kind", "inputs", "samples", "status", "reason", "detail",
                         "fingerprint"}
    assert (flat["id"], flat["kind"], flat["inputs"], flat["samples"]) == ("flat", "learn", [],
                                                                          128)
    assert (sighted["kind"], sighted["inputs"], sighted["samples"]) == ("inject", ["flat"], None)
    assert ev["kind"] == "evaluate" and ev["inputs"] == ["flat-sighted"]
    assert {(s["status"], s["reason"]) for s in seed["steps"]} == {("run", "missing")}
    assert {(s["status"], s["reason"]) for s in after[0]["steps"]} == {("skip", "cached")}
    assert [s["fingerprint"] for s in after[0]["steps"]] == [s["fingerprint"]
                                                             for s in seed["steps"]]


def test_run_json_the_runs_final_state_with_progress_on_stderr(ran):
    d, _, p, _ = ran
    res = stdout_json(p)
    assert set(res) == {"runs", "wall_s", "report"}
    assert res["report"] is None and res["wall_s"] > 0
    (r,) = res["runs"]
    assert {"dir", "curriculum", "seed", "steps", "versions", "holder"} <= set(r)
    assert Path(r["dir"]) == Path("runs/tinyjson/0") and r["holder"] is None
    states = {s["step"]: s for s in r["steps"]}
    assert list(states) == ["flat", "flat-sighted", "eval"]
    assert {s["state"] for s in r["steps"]} == {"done"}
    assert states["flat"]["samples"] >= 128 and states["flat"]["kind"] == "learn"
    assert "done in" in p.stderr and "flat" in p.stderr  # the lines went to stderr
    assert (d / "runs" / "tinyjson" / "0" / "flat-sighted.pt").is_file()


def test_status_json_is_run_json_s_rows(ran, plaid):
    d, _, p, _ = ran
    (st,) = stdout_json(plaid("status", "runs/tinyjson/0", "--json", cwd=d))
    (r,) = stdout_json(p)["runs"]
    assert [(s["step"], s["state"], s["samples"]) for s in st["steps"]] == [
        (s["step"], s["state"], s["samples"]) for s in r["steps"]]


def test_prune_json(ran, plaid):
    d = ran[0]
    assert stdout_json(plaid("prune", "runs/tinyjson/0", "--dry-run", "--json", cwd=d)) == [
        {"dir": "runs/tinyjson/0", "dry_run": True, "removed": []}]


def test_models_list_json_rows_and_unreadable_files(ran, plaid):
    d = ran[0]
    (d / "runs" / "junk.pt").write_bytes(b"not a policy")
    rows = stdout_json(plaid("models", "list", "runs", "--json", cwd=d))
    by_name = {Path(r["file"]).name: r for r in rows}
    assert set(by_name) >= {"flat.pt", "flat-sighted.pt", "junk.pt"}
    assert set(by_name["junk.pt"]) == {"file", "error"}
    sighted = by_name["flat-sighted.pt"]
    assert set(sighted) == {"file", "sha256", "tasks", "features", "learner", "samples"}
    assert sighted["features"] == ["character", "terrain"] and sighted["tasks"] == ["flat"]
    shown = stdout_json(plaid("models", "show", d / sighted["file"], "--json"))
    assert shown["sha256"] == sighted["sha256"] and len(sighted["sha256"]) == 64


def test_validate_json_ok_and_not(plaid, tmp_path):
    ok = stdout_json(plaid("validate", "curricula/quickstart.yaml", "--json", cwd=ROOT))
    assert ok == {"file": "curricula/quickstart.yaml", "ok": True, "curriculum": "quickstart",
                  "steps": ["flat-sighted", "incline", "flat+incline", "eval"], "seeds": [0],
                  "error": None}
    bad = tmp_path / "bad.yaml"
    bad.write_text(CURRICULUM.replace("from: flat,", "from: nowhere,"))
    p = plaid("validate", bad, "--json", check=False)
    res = stdout_json(p)
    assert p.returncode == 2 and res["ok"] is False and "nowhere" in res["error"]
    assert set(res) == set(ok) and res["steps"] == [] and res["curriculum"] is None
    assert "nowhere" in p.stderr  # the error is said on stderr as without --json


def test_plan_json_is_for_the_table_format(plaid):
    p = plaid("plan", "curricula/quickstart.yaml", "--format", "dot", "--json", cwd=ROOT,
              check=False)
    assert p.returncode == 2 and p.stdout == "" and "--json" in p.stderr


def test_train_json_the_file_written(plaid, tmp_path):
    out = tmp_path / "t.pt"
    p = plaid("train", "--task", "flat", "--samples", 256, *TINY, "-o", out,
              "--eval-episodes", 1, "--json")
    res = stdout_json(p)
    assert set(res) == WRITTEN and res["file"] == str(out)
    assert res["samples"] >= 256 and res["learner"] == "ppo" and res["wall_time_s"] > 0
    assert set(res["evaluation"]) == {"flat"} and "avg_reward" in res["evaluation"]["flat"]
    assert res["sha256"] == stdout_json(plaid("models", "show", out, "--json"))["sha256"]


def test_distill_json_the_student_written(plaid, tmp_path):
    out = tmp_path / "s.pt"
    res = stdout_json(plaid("distill", "--experts", f"flat={FLAT}", "--samples", 128, *DTINY,
                            "-o", out, "--eval-episodes", 0, "--json"))
    assert set(res) == WRITTEN and res["file"] == str(out) and res["learner"] == "distill"
    assert res["tasks"] == ["flat"] and res["evaluation"] == {}


def test_inject_json_names_its_parent(plaid, tmp_path):
    out = tmp_path / "sighted.pt"
    res = stdout_json(plaid("inject", FLAT, "-o", out, "--json"))
    parent = stdout_json(plaid("models", "show", FLAT, "--json"))
    assert set(res) == WRITTEN | {"parent_sha256"} and res["parent_sha256"] == parent["sha256"]
    assert res["features"] == ["character", "terrain"] and res["sha256"] != parent["sha256"]


def test_eval_json_dash_prints_the_rows_on_stdout(plaid, tmp_path):
    p = plaid("eval", FLAT, "--tasks", "flat", "--episodes", 1, "--seconds", 0.5, "--json", "-",
              cwd=tmp_path)
    (row,) = stdout_json(p)
    assert row["task"] == "flat" and row["policy"] == str(FLAT) and row["episodes"] == 1
    assert {"avg_reward", "avg_reward_se", "falls", "split", "seed"} <= set(row)
    assert not (tmp_path / "-").exists()
