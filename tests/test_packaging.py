"""plaid as an installed package: the wheel carries the built-in curricula and the shipped
policies, `plaid run NAME` takes a built-in curriculum, and a wheel's quickstart runs from
an empty folder (its models/flat.pt written from the package)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from plaid_cli import shipped
from plaid_cli.errors import ArtifactError, ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_the_package_list_is_every_package_under_src():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(conf["packages"])
    found = {".".join(p.parent.relative_to(ROOT / "src").parts)
             for p in (ROOT / "src").rglob("__init__.py")}
    assert found <= listed, f"add {sorted(found - listed)} to [tool.setuptools] packages"
    data = listed - found
    assert data == {"plaid_cli.shipped_curricula", "plaid_cli.shipped_models"}
    for pkg in data:  # each data package is mapped to a folder of the repository
        assert (ROOT / conf["package-dir"][pkg]).is_dir()


def test_builtin_names_resolve_and_paths_stay_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path, builtin = shipped.curriculum_path(Path("quickstart"))
    assert builtin and path == ROOT / "curricula" / "quickstart.yaml"
    assert set(shipped.builtin_curricula()) >= {"quickstart", "plaid", "multitasker"}
    (tmp_path / "quickstart").write_text("a file of that name wins\n")
    assert shipped.curriculum_path(Path("quickstart")) == (Path("quickstart"), False)
    for given in ("mine.yaml", "sub/quickstart"):  # a path is never a built-in name
        assert shipped.curriculum_path(Path(given)) == (Path(given), False)
    with pytest.raises(ConfigError, match="did you mean 'quickstart'"):
        shipped.curriculum_path(Path("quikstart"))


def test_a_missing_shipped_policy_is_written_and_others_are_left(tmp_path):
    written = shipped.provide_inputs(
        [Path("models/flat.pt"), Path("models/none.pt"), Path("elsewhere/flat.pt")], tmp_path)
    assert written == [Path("models/flat.pt")]
    assert (tmp_path / "models/flat.pt").read_bytes() == (ROOT / "models/flat.pt").read_bytes()
    assert not (tmp_path / "elsewhere").exists() and not (tmp_path / "models/none.pt").exists()
    (tmp_path / "models/flat.pt").write_bytes(b"the user's own file")
    assert shipped.provide_inputs([Path("models/flat.pt")], tmp_path) == []
    assert (tmp_path / "models/flat.pt").read_bytes() == b"the user's own file"


def test_a_damaged_shipped_copy_is_refused(tmp_path, monkeypatch):
    models = tmp_path / "pkg"
    models.mkdir()
    data = bytearray((ROOT / "models/flat.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (models / "flat.pt").write_bytes(bytes(data))
    monkeypatch.setattr(shipped, "models_dir", lambda: models)
    with pytest.raises(ArtifactError, match="shipped copy of models/flat.pt"):
        shipped.provide_inputs([Path("models/flat.pt")], tmp_path / "work")
    assert not (tmp_path / "work/models/flat.pt").exists()


def test_validate_by_name_in_an_empty_folder_writes_the_shipped_input(tmp_path, plaid):
    p = plaid("validate", "quickstart", "--json", cwd=tmp_path)
    assert json.loads(p.stdout)["ok"] is True
    assert "models/flat.pt was missing" in p.stderr
    assert (tmp_path / "models/flat.pt").is_file()


def test_the_wheel_runs_the_quickstart_from_an_empty_folder(tmp_path):
    """Build the wheel, install it into a folder of its own (the venv's torch, MuJoCo...
    serve as its dependencies), and run the built-in quickstart at the smoke budget from an
    empty folder: nothing of the checkout is read."""
    src = tmp_path / "src-copy"  # built from a copy: a build leaves build/ behind
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "src", src / "src", ignore=shutil.ignore_patterns(
        "__pycache__", "*.egg-info"))
    shutil.copytree(ROOT / "curricula", src / "curricula")
    (src / "models").mkdir()
    for name in ("flat.pt", "plaid.pt", "README.md"):
        shutil.copy(ROOT / "models" / name, src / "models" / name)
    (src / "models/plaid_long").mkdir()  # a run record beside them is left out
    (src / "models/plaid_long/index.json").write_text("{}")
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", wheels, src], check=True, cwd=tmp_path,
                   capture_output=True, text=True)
    (wheel,) = wheels.glob("plaid_cli-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "plaid_cli/shipped_curricula/quickstart.yaml" in names
    assert "plaid_cli/shipped_curricula/base/long_transfers.yaml" in names  # extends: works
    assert {"plaid_cli/shipped_models/flat.pt", "plaid_cli/shipped_models/plaid.pt"} <= set(names)
    assert not [n for n in names if n.startswith("plaid_cli/shipped_models/") and "/" in
                n.removeprefix("plaid_cli/shipped_models/")]  # no run record went in
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    site, wheel], check=True, capture_output=True, text=True)
    work = tmp_path / "empty"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site), "OMP_WAIT_POLICY": "PASSIVE"}
    p = subprocess.run([sys.executable, "-m", "plaid_cli", "run", "quickstart", "--budget",
                        "smoke", "--json"], cwd=work, env=env, capture_output=True, text=True,
                       timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    assert str(site) in p.stderr  # the notice names the installed copy it wrote from
    run = json.loads(p.stdout)
    assert (work / "models/quickstart/0/index.json").is_file()
    assert (work / "models/flat.pt").read_bytes() == (ROOT / "models/flat.pt").read_bytes()
    (status,) = run["runs"]
    assert status["curriculum"] == "quickstart"
    assert all(s["state"].startswith("done") for s in status["steps"]), status["steps"]


def test_no_checkpoint_or_live_file_is_committed_under_models():
    """Run records keep finished results only: no checkpoint, lock or temporary file is
    ever committed (they are git-ignored; this catches a forced add)."""
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    p = subprocess.run([git, "-C", ROOT, "ls-files", "models"], capture_output=True,
                       text=True)
    if p.returncode != 0:
        pytest.skip(f"git ls-files failed: {p.stderr.strip()}")
    names = p.stdout.split()
    assert names, "models/ holds no committed file"
    bad = [n for n in names if n.endswith((".ckpt.pt", ".ckpt.prev.pt", ".lock", ".tmp"))
           or n.rsplit("/", 1)[-1] == "lock" or ".damaged" in n or "/versions/" in n]
    assert not bad, f"not run records: {bad[:5]}"
