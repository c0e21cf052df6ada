"""A curriculum can use the paper's learner end to end: ``defaults: {learner: ptd}`` at the
smoke budget through ``plaid run`` (learn, inject, transfer, distil, evaluate)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

PTD_TINY = "{num_envs: 4, steps_per_iterate: 16, learning_starts: 256}"
DTINY = "{num_envs: 4, horizon: 16, minibatch: 64, updates_per_iter: 2}"


def test_plaid_curriculum_with_ptd_at_the_smoke_budget(tmp_path: Path):
    cur = tmp_path / "ptd.yaml"
    cur.write_text(f"""
version: 1
name: ptd
strategy: plaid
order: [flat, incline]
defaults:
  learner: ptd
  budget: smoke
  settings: {PTD_TINY}
  distill_settings: {DTINY}
  eval: {{episodes: 1, seconds: 0.5}}
""")
    env = dict(os.environ, OMP_WAIT_POLICY="PASSIVE")
    p = subprocess.run([sys.executable, "-m", "plaid_cli.cli", "run", str(cur), "--runs", "runs"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert p.returncode == 0, p.stderr + p.stdout
    assert "Traceback" not in p.stderr
    run = tmp_path / "runs" / "ptd" / "0"
    idx = json.loads((run / "index.json").read_text())["steps"]
    assert idx and all(r.get("finished") for r in idx.values())
    kinds = {r["kind"] for r in idx.values()}
    assert {"learn", "distill", "evaluate"} <= kinds
    learns = [sid for sid, r in idx.items() if r["kind"] == "learn"]
    assert len(learns) >= 2  # flat from scratch, incline by transfer
    for sid in learns:
        assert (run / f"{sid}.pt").is_file()
        m = json.loads(subprocess.run(
            [sys.executable, "-m", "plaid_cli.cli", "models", "show", str(run / f"{sid}.pt"),
             "--json"], cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env,
            check=True).stdout)
        assert m["learner"] == "ptd", sid  # the manifest records the learner
