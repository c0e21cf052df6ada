"""Runs under faults: one run per directory (an OS lock), a verified cache, a damaged
index, SIGINT / SIGTERM in sequential and --jobs mode with exact resume, reuse of finished
steps across curricula, and `plaid status`."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_runner import DTINY, TINY, explicit, read_index


def rows(run: Path, step: str) -> list[int]:
    f = run / f"{step}.metrics.jsonl"
    if not f.exists():
        return []
    return [json.loads(line)["samples"] for line in f.read_text().splitlines() if line.strip()]


def wait_for(cond, proc, limit=240.0):
    t0 = time.time()
    while not cond():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < limit
        time.sleep(0.1)


def parallel(learn: int, distill: int = 1280) -> str:
    """The parallel strategy over flat and incline with `learn` samples per learner."""
    return f"""
version: 1
name: par
strategy: parallel
order: [flat, incline]
defaults:
  budget: test
  settings: {TINY}
  distill_settings: {DTINY}
  eval: {{episodes: 1, seconds: 0.5}}
budgets: {{test: {{learn: {learn}, transfer: {learn}, distill: {distill}}}}}
"""


# Learn steps long enough that neither worker can finish while the test starts two more
# `plaid` processes between seeing both steps' first rows and sending the signal (at 3200
# samples one step did finish first on CI once).
PAR_LEARN = 9600


@pytest.mark.parametrize("sig, jobs", [(signal.SIGINT, 1), (signal.SIGTERM, 1),
                                       (signal.SIGINT, 2), (signal.SIGTERM, 2)])
def test_signal_checkpoints_running_steps_and_rerun_resumes_exactly(plaid, tmp_path, sig, jobs):
    if jobs == 1:
        cur, name, learn, budget = tmp_path / "tiny.yaml", "tiny", ["flat"], 6400
        cur.write_text(explicit(budget=budget))
    else:
        cur, name, learn, budget = tmp_path / "par.yaml", "par", ["learn-flat",
                                                                 "learn-incline"], PAR_LEARN
        cur.write_text(parallel(PAR_LEARN))
    run = tmp_path / "runs" / name / "0"
    proc = plaid.start("run", cur, "--runs", "runs", "--jobs", jobs, cwd=tmp_path)
    wait_for(lambda: all(rows(run, s) for s in learn), proc)
    if sig == signal.SIGINT and jobs == 2:
        # while it runs: a second run of the same directory is refused at once, naming the
        # holder; status says who runs what
        p = plaid("run", cur, "--runs", "runs", "--jobs", jobs, cwd=tmp_path, check=False)
        assert p.returncode == 3, p.stderr
        assert f"pid {proc.pid}" in p.stderr and socket.gethostname() in p.stderr
        assert "started 20" in p.stderr
        st = json.loads(plaid("status", run, "--json", cwd=tmp_path).stdout)[0]
        states = {s["step"]: s["state"] for s in st["steps"]}
        assert all(states[s].startswith(f"running (pid {proc.pid}") for s in learn), states
    os.kill(proc.pid, sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == (130 if sig == signal.SIGINT else 143), err
    assert "Traceback" not in err
    assert f"Run `plaid run {cur}" in err and "again" in err, err
    idx = read_index(run)
    for s in learn:
        assert not idx[s].get("finished") and (run / f"{s}.ckpt.pt").exists()
        assert 0 < len(rows(run, s)) < budget // 128
    if sig == signal.SIGTERM:
        st = json.loads(plaid("status", run, "--json", cwd=tmp_path).stdout)[0]
        states = {s["step"]: s["state"] for s in st["steps"]}
        assert all(states[s] == "interrupted" for s in learn)
    p = plaid("run", cur, "--runs", "runs", "--jobs", jobs, cwd=tmp_path)
    assert "resuming" in p.stdout
    idx = read_index(run)
    assert all(r.get("finished") for r in idx.values())
    for s in learn:  # nothing lost, nothing twice
        assert rows(run, s) == list(range(128, budget + 1, 128))
        assert idx[s]["samples"] == budget


def test_lock_dies_with_its_process(tmp_path):
    from plaid_cli.runner.store import RunLocked, RunStore

    d = tmp_path / "runs" / "x" / "0"
    code = ("import sys, time; from plaid_cli.runner.store import RunStore; "
            "RunStore(sys.argv[1], lock_command='test').save(); print('locked', flush=True); "
            "time.sleep(600)")
    p = subprocess.Popen([sys.executable, "-c", code, str(d)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "locked"
        with pytest.raises(RunLocked, match=f"pid {p.pid}"):
            RunStore(d, lock_command="second")
        assert RunStore(d).holder()["pid"] == p.pid
    finally:
        p.kill()  # kill -9: no clean-up code runs
        p.wait()
    s = RunStore(d, lock_command="third")  # no stale lock
    assert s.holder() is None or s.holder()["pid"] == os.getpid()
    s.unlock()
    assert RunStore(d).holder() is None


def table_rows(text: str) -> dict[str, str]:
    return {line.split("│")[1].strip(): line for line in text.splitlines() if "│" in line}


def test_changed_or_missing_artifact_reruns_with_what_depends_on_it(plaid, tmp_path):
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    plaid("run", cur, "--runs", "runs", cwd=tmp_path)
    run = tmp_path / "runs" / "tiny" / "0"
    idx = read_index(run)
    assert all(len(r["artifact_sha256"]) == 64 for r in idx.values())  # .pt and .json
    # truncate a finished policy
    data = (run / "flat-sighted.pt").read_bytes()
    (run / "flat-sighted.pt").write_bytes(data[:1000])
    plan = table_rows(plaid("plan", cur, "--runs", "runs", cwd=tmp_path).stdout)
    assert "cached" in plan["flat"]
    assert "artifact changed on disk" in plan["flat-sighted"]
    assert all("parent changed" in plan[s] for s in ("incline", "both", "eval"))
    # an evaluation's file gone
    (run / "eval.json").unlink()
    plan = table_rows(plaid("plan", cur, "--runs", "runs", cwd=tmp_path).stdout)
    assert "artifact changed on disk" in plan["flat-sighted"]
    p = plaid("run", cur, "--runs", "runs", cwd=tmp_path)
    assert "▶ flat " not in p.stdout and "▶ flat-sighted" in p.stdout
    new = read_index(run)
    assert new["flat"]["finished"] == idx["flat"]["finished"]
    assert all(new[s]["finished"] >= idx[s]["finished"] for s in new)
    assert (run / "eval.json").exists()
    assert "cached" in table_rows(plaid("plan", cur, "--runs", "runs", cwd=tmp_path).stdout)[
        "eval"]
    (run / "eval.json").unlink()
    plan = table_rows(plaid("plan", cur, "--runs", "runs", cwd=tmp_path).stdout)
    assert "artifact missing" in plan["eval"] and "cached" in plan["both"]
    # a record from before artifact_sha256: the policy's manifest hash still catches damage
    raw = json.loads((run / "index.json").read_text())
    for rec in raw["steps"].values():
        rec.pop("artifact_sha256", None)
    (run / "index.json").write_text(json.dumps(raw))
    plan = table_rows(plaid("plan", cur, "--runs", "runs", cwd=tmp_path).stdout)
    assert "cached" in plan["flat"] and "cached" in plan["incline"]
    (run / "incline.pt").write_bytes((run / "incline.pt").read_bytes()[:1000])
    plan = table_rows(plaid("plan", cur, "--runs", "runs", cwd=tmp_path).stdout)
    assert "artifact changed on disk" in plan["incline"] and "cached" in plan["flat"]


@pytest.mark.parametrize("text, words", [
    ("{not json", ["index.json", "invalid JSON"]),
    ('{"format": 1, "steps": []}', ["index.json", "'steps'"]),
    ('{"format": 99, "steps": {}}', ["index.json", "format 99"]),
    ('{"steps": {"flat": {"fingerprint": 3}}}', ["step 'flat'", "fingerprint"]),
])
def test_tampered_index_is_a_clear_error(plaid, tmp_path, text, words):
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    run = tmp_path / "runs" / "tiny" / "0"
    run.mkdir(parents=True)
    (run / "index.json").write_text(text)
    cmds = [("plan", cur, "--runs", "runs")]
    if "not json" in text:  # every reader of the index says the same
        cmds += [("run", cur, "--runs", "runs"), ("status", run), ("report", run, "-o", "rep")]
    for cmd in cmds:
        p = plaid(*cmd, cwd=tmp_path, check=False)
        assert p.returncode == 2 and all(w in p.stderr for w in words), (cmd, p.stderr)
        assert "move it away" in p.stderr or "format" in p.stderr


def test_finished_step_is_reused_across_curricula(plaid, tmp_path):
    a = tmp_path / "a.yaml"
    a.write_text(explicit())
    b = tmp_path / "b.yaml"  # same first two steps under other ids, then its own
    b.write_text(explicit().replace("name: tiny", "name: other")
                 .replace("id: flat\n", "id: walk\n").replace("from: flat,", "from: walk,")
                 .replace("flat: flat,", "flat: walk,").replace("budget: 128}", "budget: 256}"))
    plaid("run", a, "--runs", "runs", cwd=tmp_path)
    plan = table_rows(plaid("plan", b, "--runs", "runs", cwd=tmp_path).stdout)
    assert "reused from tiny/0/flat" in plan["walk"]
    assert "reused from tiny/0/flat-sighted" in plan["flat-sighted"]
    assert "reused" not in plan["incline"]  # another budget: its own
    assert "reused" not in table_rows(plaid("plan", b, "--runs", "runs", "--no-reuse",
                                            cwd=tmp_path).stdout)["walk"]
    p = plaid("run", b, "--runs", "runs", cwd=tmp_path)
    assert "reusing tiny/0/flat" in p.stdout
    ia, ib = read_index(tmp_path / "runs" / "tiny" / "0"), read_index(tmp_path / "runs" /
                                                                       "other" / "0")
    assert ib["walk"]["reused_from"] == "tiny/0/flat"
    assert ib["walk"]["artifact_sha256"] == ia["flat"]["artifact_sha256"]
    assert ib["walk"]["samples"] == ia["flat"]["samples"]
    assert (tmp_path / "runs" / "other" / "0" / "walk.metrics.jsonl").exists()
    assert all(r.get("finished") for r in ib.values())
    # the reused copy is this run's own: cached next time, and verified like any other
    assert "cached" in table_rows(plaid("plan", b, "--runs", "runs", cwd=tmp_path).stdout)[
        "walk"]
    st = json.loads(plaid("status", b, "--runs", "runs", "--json", cwd=tmp_path).stdout)[0]
    assert {s["step"]: s["state"] for s in st["steps"]}["walk"] == \
        "done (reused from tiny/0/flat)"


def test_status_of_a_finished_and_a_changed_run(plaid, tmp_path):
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    plaid("run", cur, "--runs", "runs", "--budget", "256", cwd=tmp_path)
    run = tmp_path / "runs" / "tiny" / "0"
    st = json.loads(plaid("status", run, "--json", cwd=tmp_path).stdout)[0]
    assert st["holder"] is None
    steps = {s["step"]: s for s in st["steps"]}
    assert all(s["state"] == "done" for s in steps.values())  # its --budget remembered
    assert steps["flat"]["samples"] == 256 and steps["flat"]["wall_time_s"] > 0
    assert "flat" in steps["flat"]["evaluation"]
    text = plaid("status", cur, "--runs", "runs", cwd=tmp_path).stdout
    assert "not running" in text and "done" in text
    # (the recorded --budget wins over the file's step budgets: change a setting instead)
    cur.write_text(explicit(settings="{num_envs: 4, horizon: 64, minibatch: 64}"))
    st = json.loads(plaid("status", run, "--json", cwd=tmp_path).stdout)[0]
    states = {s["step"]: s["state"] for s in st["steps"]}
    assert states["flat"] == "pending (settings changed)"
    assert states["flat-sighted"] == "pending (parent changed)"
    p = plaid("status", tmp_path / "nowhere", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "run directory" in p.stderr
