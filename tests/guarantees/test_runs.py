"""What plaid promises about run directories (README, "What plaid guarantees"): a finished
result is never destroyed by a run with other settings (it is kept by fingerprint and
restored without retraining), two curriculum files never share a run directory, a run
directory works on its own when copied, a kill at any point loses no finished work, and
concurrent runs under one --runs root stay consistent."""

from __future__ import annotations

import errno
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from test_runner import explicit, read_index


def _sha(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _plan(plaid, cur: Path, *extra, cwd: Path) -> str:
    return plaid("plan", cur, "--runs", "runs", *extra, cwd=cwd).stdout


@pytest.fixture
def tiny_run(plaid, tmp_path):
    """A finished tiny curriculum: (the file, its run directory)."""
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    plaid("run", cur, "--runs", "runs", "-q", cwd=tmp_path)
    return cur, tmp_path / "runs" / "tiny" / "0"


def test_other_settings_keep_the_finished_version_and_restore_it(plaid, tmp_path, tiny_run):
    cur, run = tiny_run
    first = read_index(run)["flat"]
    sha = _sha(run / "flat.pt")
    rows = (run / "flat.metrics.jsonl").read_text()
    # an experiment with other settings on one step
    plaid("run", cur, "--runs", "runs", "--set", "flat.budget=384", "--only", "flat", "-q",
          cwd=tmp_path)
    now = read_index(run)["flat"]
    assert now["samples"] == 384 and now["fingerprint"] != first["fingerprint"]
    kept = run / "versions" / "flat" / first["fingerprint"][:16]
    assert _sha(kept / "flat.pt") == sha and (kept / "flat.metrics.jsonl").read_text() == rows
    st = json.loads(plaid("status", run, "--json", cwd=tmp_path).stdout)[0]
    assert [(v["step"], v["fingerprint"], v["state"]) for v in st["versions"]] == \
        [("flat", first["fingerprint"], "kept")]
    # the file's own settings again: restored, not retrained; everything after it cached
    plan = _plan(plaid, cur, cwd=tmp_path)
    assert "restore" in plan and plan.count("cached") == 4, plan
    out = plaid("run", cur, "--runs", "runs", cwd=tmp_path).stdout
    assert "kept version" in out
    idx = read_index(run)
    assert idx["flat"]["fingerprint"] == first["fingerprint"] and _sha(run / "flat.pt") == sha
    assert idx["flat"]["artifact"] == "flat.pt"
    assert (run / "flat.metrics.jsonl").read_text() == rows
    assert all(r["finished"] for r in idx.values())
    plan = _plan(plaid, cur, cwd=tmp_path)
    assert plan.count("cached") == 5, plan
    # the 384-sample version is now the kept one; prune removes it, never the current
    assert (run / "versions" / "flat" / now["fingerprint"][:16] / "flat.pt").is_file()
    dry = plaid("prune", run, "--dry-run", cwd=tmp_path).stdout
    assert "would remove 1 kept version" in dry and (run / "versions").is_dir()
    plaid("prune", run, cwd=tmp_path)
    assert not (run / "versions").exists() and _sha(run / "flat.pt") == sha
    assert _plan(plaid, cur, cwd=tmp_path).count("cached") == 5


def test_a_second_file_with_the_same_name_is_refused(plaid, tmp_path, tiny_run):
    cur, run = tiny_run
    other = tmp_path / "other.yaml"
    other.write_text(explicit(budget=384))  # also `name: tiny`
    before = _sha(run / "flat.pt")
    for cmd in ("run", "plan"):
        p = plaid(cmd, other, "--runs", "runs", cwd=tmp_path, check=False)
        assert p.returncode == 2, p.stderr
        assert str(other) in p.stderr and str(cur) in p.stderr and "name:" in p.stderr
    assert _sha(run / "flat.pt") == before


def test_a_copied_run_directory_uses_its_own_files(plaid, tmp_path, tiny_run):
    cur, run = tiny_run
    shutil.copytree(tmp_path / "runs", tmp_path / "copy")
    copy = tmp_path / "copy" / "tiny" / "0"
    (copy / "both.pt").unlink()
    plan = plaid("plan", cur, "--runs", "copy", cwd=tmp_path).stdout
    assert "artifact missing" in plan
    p = plaid("eval", "tiny:both", "--runs", "copy", "--episodes", 1, "--seconds", 0.2,
              cwd=tmp_path, check=False)
    assert p.returncode == 2 and "copy/tiny/0/both.pt" in p.stderr, p.stderr
    assert all("/" not in r["artifact"] for r in read_index(copy).values())


def test_a_format_1_index_is_migrated_on_read(tmp_path, tiny_run):
    from plaid_cli.runner.store import RunStore

    _, run = tiny_run
    data = json.loads((run / "index.json").read_text())
    data["format"] = 1
    for sid, rec in data["steps"].items():  # as format 1 wrote them: where the run was
        rec["artifact"] = str(run / rec["artifact"])  # made, which still exists
    moved = tmp_path / "moved" / "tiny" / "0"
    shutil.copytree(run, moved)
    (moved / "index.json").write_text(json.dumps(data))
    store = RunStore(moved)
    assert store.artifact_file("flat") == moved / "flat.pt"
    assert all(store.verify(s) is None for s in store.records)
    assert store.records["flat"]["fingerprint"] == data["steps"]["flat"]["fingerprint"]


def test_a_kill_between_artifact_and_index_recovers_without_retraining(plaid, tmp_path,
                                                                       tiny_run):
    cur, run = tiny_run
    data = json.loads((run / "index.json").read_text())
    sha = _sha(run / "both.pt")
    for key in ("finished", "artifact_sha256", "sha256", "samples"):  # as after a kill
        data["steps"]["both"].pop(key)
    (run / "index.json").write_text(json.dumps(data))
    (run / ".both.pt.4242.x1y2.tmp").write_bytes(b"half a policy")  # a killed writer's
    assert "recover" in _plan(plaid, cur, cwd=tmp_path)
    plaid("run", cur, "--runs", "runs", "-q", cwd=tmp_path)
    rec = read_index(run)["both"]
    assert rec["finished"] and rec["recovered"] and _sha(run / "both.pt") == sha
    assert rec["samples"] == 128
    assert not list(run.glob(".*.tmp"))


def test_an_unwritable_index_is_an_environment_fault(plaid, tmp_path, tiny_run):
    cur, run = tiny_run
    before = (run / "index.json").read_bytes()
    pre = ("import errno, os; from plaid_cli import fileio; real = os.replace\n"
           "def deny(a, b):\n"
           "    if str(b).endswith('index.json'): raise OSError(errno.EROFS, 'Read-only file system')\n"
           "    return real(a, b)\n"
           "fileio.os.replace = deny")
    p = plaid("run", cur, "--runs", "runs", "--set", "flat.budget=384", cwd=tmp_path,
              check=False, pre=pre)
    assert p.returncode == 4, p.stderr
    assert "index.json" in p.stderr and "read-only" in p.stderr
    assert (run / "index.json").read_bytes() == before
    assert not list(run.glob(".*.tmp"))


@pytest.mark.parametrize("content, says", [
    (b'{"format": 2, "steps": {"a": {"kind": "learn"}}}\xff\xfe', "not UTF-8"),
    (b'{"format": 2, "steps": {"a": {"kind": "learn", "finished": "x", "samples": "lots"}}}',
     "'samples' is a str"),
    (b'{"format": 99, "steps": {}}', "newer plaid"),
])
def test_a_damaged_index_is_a_clear_error(plaid, tmp_path, content, says):
    run = tmp_path / "runs" / "x" / "0"
    run.mkdir(parents=True)
    (run / "index.json").write_bytes(content)
    for cmd in (["status", run], ["report", run, "-o", tmp_path / "rep", "--no-gif"]):
        p = plaid(*cmd, cwd=tmp_path, check=False)
        assert p.returncode == 2, p.stderr
        assert says in p.stderr and "index.json" in p.stderr
    assert (run / "index.json").read_bytes() == content


def test_concurrent_runs_under_one_root_stay_consistent(plaid, tmp_path):
    """Three curricula with the same first step, run at once, then a fourth that reuses it:
    every run finishes, every record verifies, the reuse copies a complete artifact."""
    from plaid_cli.runner.store import RunStore

    procs = []
    for name in ("a", "b", "c", "d"):
        f = tmp_path / f"{name}.yaml"
        f.write_text(explicit().replace("name: tiny", f"name: {name}"))
        if name != "d":
            procs.append(plaid.start("run", f, "--runs", "runs", "-q", cwd=tmp_path))
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0 and "Traceback" not in err, err
    p = plaid("run", tmp_path / "d.yaml", "--runs", "runs", cwd=tmp_path)
    assert "reus" in p.stdout
    fps = set()
    for name in "abcd":
        store = RunStore(tmp_path / "runs" / name / "0")
        assert all(r.get("finished") and store.verify(s) is None
                   for s, r in store.records.items())
        fps.add(store.records["flat"]["fingerprint"])
    assert len(fps) == 1
    assert read_index(tmp_path / "runs" / "d" / "0")["flat"].get("reused_from")


def test_a_damaged_checkpoint_does_not_wedge_a_run(plaid, tmp_path, tiny_run):
    cur, run = tiny_run
    data = json.loads((run / "index.json").read_text())
    for key in ("finished", "artifact_sha256", "sha256", "samples"):  # interrupted, as by kill
        data["steps"]["flat"].pop(key)
    (run / "index.json").write_text(json.dumps(data))
    (run / "flat.pt").unlink()
    (run / "flat.ckpt.pt").write_bytes(b"PK\x03\x04 cut short by a full disk")
    p = plaid("run", cur, "--runs", "runs", "-q", cwd=tmp_path)
    assert "flat.ckpt.pt" in p.stderr and "moved it aside" in p.stderr, p.stderr
    assert list(run.glob("flat.ckpt.pt.damaged*")) and not (run / "flat.ckpt.pt").exists()
    assert read_index(run)["flat"]["finished"] and (run / "flat.pt").is_file()
    assert _plan(plaid, cur, cwd=tmp_path).count("cached") == 5


def test_prune_never_removes_anything_outside_versions(tmp_path, tiny_run):
    from plaid_cli.runner.store import RunStore

    _, run = tiny_run
    data = json.loads((run / "index.json").read_text())
    # a hand-edited kept version that names the run directory's own artifact
    data["versions"] = {"flat": {"0" * 64: dict(data["steps"]["flat"], artifact="flat.pt")}}
    (run / "index.json").write_text(json.dumps(data))
    before = sorted(p.name for p in run.iterdir())
    store = RunStore(run, lock_command="test")
    try:
        assert store.prune() == []
    finally:
        store.unlock()
    assert sorted(p.name for p in run.iterdir()) == before
    assert "versions" not in json.loads((run / "index.json").read_text())


def test_a_step_retrained_because_its_parent_was_keeps_its_finished_version(plaid, tmp_path,
                                                                          tiny_run):
    cur, run = tiny_run
    before = read_index(run)["both"]
    sha = _sha(run / "both.pt")
    (run / "flat.pt").unlink()  # flat retrains (same settings), so every step after it does
    plaid("run", cur, "--runs", "runs", "-q", cwd=tmp_path)
    key = f"{before['fingerprint']}@{sha[:12]}"
    kept = run / "versions" / "both" / f"{before['fingerprint'][:16]}-{sha[:12]}" / "both.pt"
    assert kept.is_file() and _sha(kept) == sha
    st = json.loads(plaid("status", run, "--json", cwd=tmp_path).stdout)[0]
    assert any(v["step"] == "both" and v["fingerprint"] == key and v["state"].startswith("kept")
               for v in st["versions"]), st["versions"]
    assert _plan(plaid, cur, cwd=tmp_path).count("cached") == 5  # the new ones are current
