"""Provenance: every newly saved manifest records the library versions and plaid's commit;
older files (the committed ones) load unchanged; git's absence or slowness never fails a
save."""

from __future__ import annotations

import io
import json
import os
import platform
import shutil
import stat
import subprocess
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from rich.console import Console

import plaid_cli
from plaid_cli.policy import provenance as prov
from plaid_cli.policy.artifact import read_manifest, save_checkpoint, save_policy
from plaid_cli.policy.networks import ActorCritic, NetworkSpec
from plaid_cli.ui import manifest_table

ROOT = Path(__file__).resolve().parent.parent
HAS_GIT = shutil.which("git") is not None


def _git(root: Path, *args: str) -> str:
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    return subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True,
                          text=True, env=env).stdout.strip()


@pytest.fixture
def checkout(tmp_path) -> Path:
    """A git checkout laid out like plaid's: pyproject.toml, src/plaid_cli, README."""
    if not HAS_GIT:
        pytest.skip("git is not installed")
    root = tmp_path / "plaid"
    (root / "src" / "plaid_cli").mkdir(parents=True)
    (root / "src" / "plaid_cli" / "__init__.py").write_text("")
    (root / "pyproject.toml").write_text("[project]\nname = 'plaid-cli'\n")
    (root / "README.md").write_text("plaid\n")
    _git(root, "init", "-q")
    _git(root, "add", "-A")
    _git(root, "commit", "-q", "-m", "first")
    return root


def _policy() -> ActorCritic:
    torch.manual_seed(0)
    return ActorCritic(NetworkSpec(hidden=(16, 8)))


def test_the_versions_are_this_process_libraries():
    p = prov.collect(root=None)
    assert list(p) == list(prov.KEYS)
    assert p["python"] == platform.python_version()
    assert p["plaid"] == plaid_cli.__version__
    assert p["torch"] == torch.__version__
    assert p["numpy"] == np.__version__
    assert p["mujoco"] == mujoco.__version__


def test_a_clean_checkout_records_its_commit(checkout):
    head = _git(checkout, "rev-parse", "HEAD")
    assert prov.git_state(checkout) == {"commit": head, "dirty": False, "src_dirty": False}
    assert prov.source_root(checkout / "src" / "plaid_cli") == checkout


def test_changes_outside_and_under_src_are_told_apart(checkout):
    (checkout / "README.md").write_text("changed\n")
    state = prov.git_state(checkout)
    assert (state["dirty"], state["src_dirty"]) == (True, False)
    (checkout / "src" / "plaid_cli" / "new.py").write_text("x = 1\n")  # untracked counts
    assert prov.git_state(checkout)["src_dirty"] is True
    _git(checkout, "add", "-A")
    _git(checkout, "commit", "-q", "-m", "second")
    _git(checkout, "mv", "src/plaid_cli/new.py", "src/plaid_cli/renamed.py")  # a rename
    state = prov.git_state(checkout)
    assert state == {"commit": _git(checkout, "rev-parse", "HEAD"), "dirty": True,
                     "src_dirty": True}


def test_ignored_files_are_not_changes(checkout):
    (checkout / ".gitignore").write_text("*.pyc\n")
    _git(checkout, "add", ".gitignore")
    _git(checkout, "commit", "-q", "-m", "ignore")
    (checkout / "src" / "plaid_cli" / "x.pyc").write_bytes(b"\0")
    assert prov.git_state(checkout)["dirty"] is False


def test_outside_a_checkout_the_git_fields_are_null(tmp_path, checkout):
    installed = tmp_path / "site-packages" / "plaid_cli"
    installed.mkdir(parents=True)
    assert prov.source_root(installed) is None  # an installed copy: not "src"
    bare = tmp_path / "nogit"
    (bare / "src" / "plaid_cli").mkdir(parents=True)
    (bare / "pyproject.toml").write_text("")
    assert prov.source_root(bare / "src" / "plaid_cli") is None  # no .git
    # a folder git does not know as a repository: git fails, the fields are null
    shutil.rmtree(checkout / ".git")
    (checkout / ".git").write_text("gitdir: /nonexistent\n")
    assert prov.git_state(checkout) == {"commit": None, "dirty": None, "src_dirty": None}


def test_a_missing_or_hanging_git_never_fails_a_save(tmp_path, checkout, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))  # no git at all
    assert prov.git_state(checkout) == {"commit": None, "dirty": None, "src_dirty": None}
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "git").write_text("#!/bin/sh\nexec sleep 30\n")  # a git that never answers
    (fake / "git").chmod(stat.S_IRWXU)
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}/bin{os.pathsep}/usr/bin")
    assert prov.git_state(checkout, timeout=0.3) == {"commit": None, "dirty": None,
                                                      "src_dirty": None}
    # and the save itself: provenance computed with no git on PATH
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.setattr(prov, "source_root", lambda *a: checkout)
    section = prov.collect()
    assert section["commit"] is None and section["torch"] == torch.__version__


def test_a_saved_policy_records_it_and_its_hash_covers_it(tmp_path):
    m = save_policy(tmp_path / "p.pt", _policy(), tasks=["flat"])
    assert m["provenance"] == prov.provenance()
    assert m["format_version"] == 3  # a new optional field: older plaids read the file
    assert read_manifest(tmp_path / "p.pt")["provenance"] == m["provenance"]
    c = save_checkpoint(tmp_path / "c.pt", _policy(), {"step": 1})
    assert c["provenance"] == m["provenance"]
    # the content hash covers the section like every manifest field: edited, refused
    raw = torch.load(tmp_path / "p.pt", weights_only=True)
    man = json.loads(raw["manifest"])
    man["provenance"]["commit"] = "0" * 40
    raw["manifest"] = json.dumps(man)
    torch.save(raw, tmp_path / "q.pt")
    from plaid_cli.errors import ArtifactError

    with pytest.raises(ArtifactError, match="tampered"):
        read_manifest(tmp_path / "q.pt")


@pytest.mark.skipif(prov.source_root() is None, reason="not run from plaid's checkout")
def test_run_from_this_checkout_it_names_this_commit():
    if not HAS_GIT:
        pytest.skip("git is not installed")
    p = prov.collect()
    assert p["commit"] == _git(ROOT, "rev-parse", "HEAD")
    assert isinstance(p["dirty"], bool) and isinstance(p["src_dirty"], bool)
    assert p["dirty"] or not p["src_dirty"]


def test_committed_artifacts_load_unchanged_without_it():
    files = sorted((ROOT / "models").glob("*.pt"))
    if not files:
        pytest.skip("no committed policies in this checkout")
    for f in files:
        m = read_manifest(f)  # hash-checked as written
        assert "provenance" not in m
        console = Console(file=io.StringIO(), width=200)
        console.print(manifest_table(m, f))
        assert "not recorded (written before plaid recorded it)" in console.file.getvalue()


def test_models_show_displays_it(plaid, tmp_path):
    save_policy(tmp_path / "p.pt", _policy(), tasks=["flat"])
    p = prov.provenance()
    r = plaid("models", "show", tmp_path / "p.pt")
    assert f"torch {p['torch']}" in r.stdout and f"mujoco {p['mujoco']}" in r.stdout
    assert f"python {p['python']}" in r.stdout
    assert (p["commit"] or "not recorded") in r.stdout
    shown = json.loads(plaid("models", "show", tmp_path / "p.pt", "--json").stdout)
    assert shown["provenance"] == p
