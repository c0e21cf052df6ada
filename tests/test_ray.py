"""`plaid run --executor ray` on a real local Ray cluster of two 1-CPU nodes
(``ray.cluster_utils.Cluster``; the ``plaid run`` under test is a separate driver that
joins it with ``--address``): the same artifacts as a local run, the verified cache and
the lock, independent steps on different nodes at once, a killed worker and a lost node
retried by Ray and resumed from their checkpoints. Skipped without Ray (the ``ray``
extra), except the checks that need none."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from test_run_safety import parallel, rows
from test_runner import explicit, read_index


def content(path: Path) -> tuple:
    """A policy file's contents minus what differs between any two runs: when and by
    which command line it was made, its wall time, and the manifest hashes covering them
    (its own, and its parents' in its lineage)."""
    import torch

    from plaid_cli.policy import artifact

    man = {k: v for k, v in artifact.read_manifest(path).items()
           if k not in ("wall_time_s", "sha256", "created", "command")}
    lin = man["lineage"]
    lin["parents"] = len(lin.get("parents", []))
    lin["experts"] = sorted(lin.get("experts", {}))
    d = torch.load(path, weights_only=False)
    return json.dumps(man, sort_keys=True, default=str), dict(d["state_dict"])


def same(a: Path, b: Path) -> bool:
    import torch

    (ma, sa), (mb, sb) = content(a), content(b)
    return ma == mb and sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


# -- no Ray needed -----------------------------------------------------------------------
def test_without_ray_a_clear_message(plaid, tmp_path):
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    p = plaid("run", cur, "--executor", "ray", cwd=tmp_path, check=False, timeout=120,
              pre="sys.modules['ray'] = None")
    assert p.returncode == 2, p.stderr
    assert 'pip install "plaid-cli[ray]"' in p.stderr
    assert not (tmp_path / "models").exists()  # nothing planned or locked


def test_step_cpus_forms():
    from plaid_cli.errors import PlaidError
    from plaid_cli.runner.ray_executor import parse_step_cpus

    assert parse_step_cpus(None) == (2.0, {})
    assert parse_step_cpus(["1", "flat=0.5", "eval=3"]) == (1.0, {"flat": 0.5, "eval": 3.0})
    for bad in ("0", "x", "=2", "flat=", "flat=-1"):
        with pytest.raises(PlaidError, match="--step-cpus"):
            parse_step_cpus([bad])


def test_ray_options_need_ray_executor(plaid, tmp_path):
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    p = plaid("run", cur, "--address", "auto", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "are for --executor ray" in p.stderr


# -- a real two-node cluster -------------------------------------------------------------
MB = 2**20


@pytest.fixture(scope="module")
def cluster():
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args=dict(
        num_cpus=1, object_store_memory=100 * MB, include_dashboard=False))
    try:
        worker = c.add_node(num_cpus=1, object_store_memory=100 * MB)
        c.wait_for_nodes()
        yield c, worker
    finally:
        c.shutdown()


def ray_run(plaid, cur: Path, cwd: Path, address: str, *args, check=True):
    return plaid("run", cur, "--runs", "runs", "--executor", "ray", "--address", address,
                 *args, cwd=cwd, check=check, timeout=300)


def test_ray_run_equals_local_and_keeps_cache_and_lock(plaid, tmp_path, cluster):
    c, _ = cluster
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    plaid("run", cur, "--runs", "local", "-q", cwd=tmp_path)
    p = ray_run(plaid, cur, tmp_path, c.address, "--step-cpus", "1", "--step-cpus", "eval=1")
    run, loc = tmp_path / "runs" / "tiny" / "0", tmp_path / "local" / "tiny" / "0"
    idx = read_index(run)
    assert all(r.get("finished") and r["attempts"] == 1 and r["node"] for r in idx.values())
    # driver-writes: the same files in the run store, whichever node ran which step
    for sid in ("flat", "flat-sighted", "incline", "both"):
        assert same(run / f"{sid}.pt", loc / f"{sid}.pt"), sid
    for sid in ("flat", "incline", "both"):
        assert rows(run, sid) == rows(loc, sid)
    strip = lambda f: [{k: v for k, v in r.items() if k != "sha256"}  # noqa: E731
                       for r in json.loads(f.read_text())["results"]]
    assert strip(run / "eval.json") == strip(loc / "eval.json")
    assert p.stdout.count("↳") == 5 and " on node " in p.stdout
    assert not (run / ".ray").exists()  # scratch folders cleaned
    # the verified cache: all cached (Ray not even started), then a changed artifact reruns
    p = ray_run(plaid, cur, tmp_path, c.address, "--step-cpus", "1")
    assert "▶" not in p.stdout and p.stdout.count("cached") == 5
    (run / "eval.json").write_text("{}")
    p = ray_run(plaid, cur, tmp_path, c.address, "--step-cpus", "1")
    assert p.stdout.count("▶") == 1 and "▶ eval" in p.stdout
    assert strip(run / "eval.json") == strip(loc / "eval.json")
    # a step asking for more CPUs than any node has: a clear error, not a hang
    (run / "eval.json").write_text("{}")
    p = ray_run(plaid, cur, tmp_path, c.address, check=False)
    assert p.returncode == 2 and "largest node of the Ray cluster has 1" in p.stderr
    # the lock holds for Ray runs too
    from plaid_cli.runner.store import RunStore

    held = RunStore(run, lock_command="a test")
    try:
        p = ray_run(plaid, cur, tmp_path, c.address, "--step-cpus", "1", check=False)
        assert p.returncode == 3 and "in use by another plaid run" in p.stderr
    finally:
        held.unlock()


def _wait(cond, proc, limit=180.0):
    t0 = time.time()
    while not cond():
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"plaid run ended early ({proc.returncode}): {out}\n{err}")
        assert time.time() - t0 < limit, "timed out"
        time.sleep(0.1)


def test_killed_worker_and_lost_node_are_retried_and_resume(plaid, tmp_path, cluster):
    """Parallel's two learners run at once, one per node; then the worker node is removed
    and the head's worker process is killed (-9) mid-step: Ray retries both, each resumes
    from its checkpoint, and nothing is lost or run twice. (Resuming resets the envs'
    episodes, so the resumed weights differ from an uninterrupted run's; the sample rows,
    the counts and every other step's handling are checked instead.)"""
    c, worker = cluster
    budget = 3200
    cur = tmp_path / "par.yaml"
    cur.write_text(parallel(budget, distill=256))
    run = tmp_path / "runs" / "par" / "0"
    learn = ["learn-flat", "learn-incline"]
    proc = plaid.start("run", cur, "--runs", "runs", "--executor", "ray", "--address",
                       c.address, "--step-cpus", "1", "--checkpoint-every", "0.5", cwd=tmp_path)
    try:
        scratch = {s: run / ".ray" / s for s in learn}

        def placed() -> dict:
            out = {}
            for s, w in scratch.items():
                try:
                    out[s] = json.loads((w / "worker.json").read_text())
                except (OSError, ValueError):
                    pass
            return out

        _wait(lambda: len(placed()) == 2 and all(
            (w / f"{s}.ckpt.pt").exists() for s, w in scratch.items()), proc)
        where = placed()
        by_node = {w["node_id"]: s for s, w in where.items()}
        assert set(by_node) == {c.head_node.node_id, worker.node_id}  # one per node
        on_head = by_node[c.head_node.node_id]
        pid = where[on_head]["pid"]
        # only a process this test's cluster started: the Ray worker running our task
        assert "ray::" in Path(f"/proc/{pid}/cmdline").read_text(errors="replace")
        c.remove_node(worker)
        os.kill(pid, 9)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out + err
    assert "Traceback" not in err
    assert f"{worker.node_id[:8]} left the cluster" in out, out
    assert out.count("(retry 1, from its checkpoint at") == 2, out
    idx = read_index(run)
    assert all(r.get("finished") for r in idx.values())
    for s in learn:
        assert idx[s]["attempts"] == 2 and 0 < idx[s]["resumed_at"] < budget
        assert idx[s]["samples"] == budget
        assert rows(run, s) == list(range(128, budget + 1, 128))  # nothing lost or twice
        assert idx[s]["node"].endswith(c.head_node.node_id[:8])
    assert not (run / ".ray").exists()
