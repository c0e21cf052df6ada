"""Ray scaling: the same small curriculum through ``plaid run`` on 1 and 2 local Ray nodes
of 1 CPU each, and locally with ``--jobs 1`` and ``--jobs 2``; wall-clock side by side,
printed as JSON.

The curriculum is the Parallel baseline on two tasks (``learn-flat`` and
``learn-incline`` from scratch, independent of each other, then one distillation and an
evaluation): the two learners are what a second node (or a second local process) can run
at once. Each configuration runs the curriculum afresh in its own temporary runs folder,
with the same seed and settings; the Ray ones start a ``ray.cluster_utils.Cluster`` with
that many 1-CPU nodes (object store 100 MB each) in this process, and ``plaid run
--executor ray --address ... --step-cpus 1`` joins it as a separate driver. ``wall_s`` is
the whole ``plaid run`` command (start-up, connecting, planning, every step, writing);
``steps_wall_s`` the steps' own training wall-clock summed from the run index (what the
run would take on one CPU without overheads). Needs the ``ray`` extra. Usage:

    python benchmarks/ray_scaling.py [--learn 3200] [--distill 640] [--seed 0]
        [--configs local-1 local-2 ray-1 ray-2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

CURRICULUM = """
version: 1
name: scaling
strategy: parallel
order: [flat, incline]
defaults:
  budget: bench
  seeds: [{seed}]
  settings: {{num_envs: 4, horizon: 32, minibatch: 64}}
  distill_settings: {{num_envs: 4, horizon: 16, minibatch: 64, updates_per_iter: 2}}
  eval: {{episodes: 1, seconds: 1.0}}
budgets: {{bench: {{learn: {learn}, transfer: {learn}, distill: {distill}}}}}
"""


def run_once(cur: Path, runs: Path, args: list[str]) -> dict:
    cmd = [sys.executable, "-m", "plaid_cli.cli", "run", str(cur), "--runs", str(runs),
           "--quiet", *args]
    t0 = time.monotonic()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr}")
    idx = json.loads(next(runs.glob("*/*/index.json")).read_text())["steps"]
    return {"wall_s": round(wall, 1),
            "steps_wall_s": round(sum(r.get("wall_time_s", 0) for r in idx.values()), 1),
            "samples": sum(r.get("samples", 0) for r in idx.values()),
            "nodes_used": sorted({r["node"] for r in idx.values() if r.get("node")})}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--learn", type=int, default=3200, help="samples per learn step")
    ap.add_argument("--distill", type=int, default=640, help="samples of the distillation")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--configs", nargs="+", default=["local-1", "local-2", "ray-1", "ray-2"])
    a = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory(prefix="plaid-ray-scaling-") as tmp:
        cur = Path(tmp) / "scaling.yaml"
        cur.write_text(CURRICULUM.format(seed=a.seed, learn=a.learn, distill=a.distill))
        for name in a.configs:
            kind, n = name.split("-")
            runs = Path(tmp) / name
            if kind == "local":
                results[name] = {"executor": "local", "jobs": int(n),
                                 **run_once(cur, runs, ["--jobs", n])}
                continue
            from ray.cluster_utils import Cluster

            mb = 2**20
            c = Cluster(initialize_head=True, head_node_args=dict(
                num_cpus=1, object_store_memory=100 * mb, include_dashboard=False))
            try:
                for _ in range(int(n) - 1):
                    c.add_node(num_cpus=1, object_store_memory=100 * mb)
                c.wait_for_nodes()
                results[name] = {"executor": "ray", "nodes": int(n), "cpus_per_node": 1,
                                 **run_once(cur, runs, ["--executor", "ray", "--address",
                                                        c.address, "--step-cpus", "1"])}
            finally:
                c.shutdown()
    print(json.dumps({"curriculum": "parallel [flat, incline] + distill + eval",
                      "learn_samples": a.learn, "distill_samples": a.distill,
                      "seed": a.seed, "cpus": os.cpu_count(),
                      "python": platform.python_version(), "results": results}, indent=2))


if __name__ == "__main__":
    main()
