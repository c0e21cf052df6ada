"""What plaid promises about the files commands write (README, "What plaid guarantees"):
no command writes over one of its own inputs; an existing file at an output path is
refused without --force; a report refreshes only a page plaid report wrote; names that
place a file inside a folder are plain names; and bad requests are refused before any
work starts."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
FLAT = REPO / "models" / "flat.pt"


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.fixture
def policy(tmp_path) -> Path:
    p = tmp_path / "a.pt"
    shutil.copyfile(FLAT, p)
    return p


def test_inject_never_writes_over_its_input(plaid, tmp_path, policy):
    before = _sha(policy)
    for extra in ([], ["--force"]):
        p = plaid("inject", policy, "-o", policy, *extra, cwd=tmp_path, check=False)
        assert p.returncode == 2 and "also an input" in p.stderr, p.stderr
    assert _sha(policy) == before


def test_an_existing_output_is_refused_without_force(plaid, tmp_path, policy):
    taken = tmp_path / "taken"
    taken.write_text("mine")
    cases = [
        ["inject", policy, "-o", taken],
        ["eval", policy, "--episodes", 1, "--seconds", 0.2, "--json", taken],
        ["render", "--seconds", 0.2, "-o", taken],
    ]
    for args in cases:
        p = plaid(*args, cwd=tmp_path, check=False)
        assert p.returncode == 2, (args, p.stderr)
        assert str(taken) in p.stderr and "--force" in p.stderr
        assert taken.read_text() == "mine"
    p = plaid("eval", policy, "--episodes", 1, "--seconds", 0.2, "--json", taken, "--force",
              cwd=tmp_path)
    assert taken.read_text().startswith("[")


def test_an_output_that_is_a_folder_is_refused_at_once(plaid, tmp_path, policy):
    (tmp_path / "d").mkdir()
    p = plaid("inject", policy, "-o", tmp_path / "d", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "is a folder" in p.stderr


def test_a_report_stays_inside_its_folder_and_refreshes_only_its_own_page(plaid, tmp_path):
    run = REPO / "models" / "plaid" / "0"
    rep = tmp_path / "rep"
    for name in ("../x.md", str(tmp_path / "abs.md"), "a/b.md", ".hidden.md"):
        p = plaid("report", run, "-o", rep, "--name", name, "--no-gif", cwd=tmp_path,
                  check=False)
        assert p.returncode == 2 and "plain name" in p.stderr, p.stderr
    assert not (tmp_path / "x.md").exists() and not (tmp_path / "abs.md").exists()
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    p = plaid("report", run, "-o", afile, "--no-gif", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "is a file" in p.stderr
    rep.mkdir()
    (rep / "report.md").write_text("my notes\n")
    p = plaid("report", run, "-o", rep, "--no-gif", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "not written by plaid report" in p.stderr
    assert (rep / "report.md").read_text() == "my notes\n"
    ours = tmp_path / "ours"
    for _ in range(2):  # plaid's own page is refreshed
        plaid("report", run, "-o", ours, "--no-gif", cwd=tmp_path)
    assert "# plaid report" in (ours / "report.md").read_text()
    cur = REPO / "curricula" / "quickstart.yaml"
    p = plaid("run", cur, "--runs", tmp_path / "runs", "--report", rep, cwd=tmp_path,
              check=False)
    assert p.returncode == 2 and "not written by plaid report" in p.stderr
    assert not (tmp_path / "runs").exists()  # refused before anything ran


def test_validate_refuses_a_missing_input_file(plaid, tmp_path):
    cur = tmp_path / "c.yaml"
    cur.write_text("version: 1\nname: c\nsteps:\n  - id: x\n"
                   "    learn: {task: incline, from: nowhere.pt, budget: 256}\n")
    p = plaid("validate", cur, cwd=tmp_path, check=False)
    assert p.returncode == 2 and "nowhere.pt" in p.stderr and f"{cur}:" in p.stderr


def test_eval_with_no_task_is_refused(plaid, tmp_path, policy):
    p = plaid("eval", policy, "--tasks", "", cwd=tmp_path, check=False)
    assert p.returncode == 2 and "--tasks" in p.stderr
