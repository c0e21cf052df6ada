"""A tiny end-to-end ``plaid train`` + ``plaid eval`` + ``plaid models show`` + ``plaid
render`` through the CLI, and interrupting (Ctrl-C, kill -9) and resuming a real run."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
import torch

from plaid_cli.policy import artifact

TINY = ["--set", "num_envs=4", "--set", "horizon=32", "--set", "minibatch=64"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory, plaid):
    out = tmp_path_factory.mktemp("train") / "flat.pt"
    plaid("train", "--task", "flat", "--samples", 512, *TINY, "-o", out, "--eval-episodes", 1)
    return out


def test_train_writes_a_policy_with_its_manifest(trained, plaid):
    m = json.loads(plaid("models", "show", trained, "--json").stdout)
    assert m["learner"] == "ppo" and m["tasks"] == ["flat"] and m["samples"] >= 512
    assert m["command"].startswith("plaid train --task flat")
    assert m["settings"]["num_envs"] == 4 and "flat" in m["evaluation"]
    assert len(m["sha256"]) == 64
    assert (trained.parent / "flat.metrics.csv").read_text().startswith("samples,")
    rows = (trained.parent / "flat.metrics.jsonl").read_text().splitlines()
    assert json.loads(rows[-1])["samples"] == m["samples"]
    assert not (trained.parent / "flat.ckpt.pt").exists()
    assert "ppo" in plaid("models", "show", trained).stdout


def test_eval_prints_a_table_and_json(trained, tmp_path, plaid):
    js = tmp_path / "eval.json"
    p = plaid("eval", trained, "--tasks", "flat,gaps", "--episodes", 2, "--seconds", 1,
              "--json", js)
    assert "reward" in p.stdout and "gaps" in p.stdout
    res = json.loads(js.read_text())
    assert [r["task"] for r in res] == ["flat", "gaps"]
    for r in res:
        assert 0 <= r["avg_reward"] <= 1 and r["episodes"] == 2
        assert {"distance", "speed", "falls", "time_survived", "joint_error"} <= set(r)


def test_render_a_policy(trained, tmp_path, plaid):
    out = tmp_path / "walk.gif"
    plaid("render", trained, "--task", "flat", "-o", out, "--seconds", 1)
    assert out.stat().st_size > 1000


def test_transfer_with_reset_std(trained, tmp_path, plaid):
    """--reset-std restarts a transferred policy's exploration at the given std (a few
    hundred samples of training move it only a little); without --from it is refused."""
    out = tmp_path / "reset.pt"
    plaid("train", "--task", "incline", "--from", trained, "--reset-std", 0.5,
          "--samples", 128, *TINY, "-o", out, "--eval-episodes", 1)
    for path, want in ((trained, 0.2), (out, 0.5)):
        policy, _ = artifact.load_policy(path)
        assert float(torch.exp(policy.log_std.detach()).mean()) == pytest.approx(want, rel=0.05)
    p = plaid("train", "--task", "flat", "--reset-std", 0.5, "--samples", 128, *TINY,
              "-o", tmp_path / "x.pt", check=False)
    assert p.returncode == 2 and "--from" in p.stderr and not (tmp_path / "x.pt").exists()


def test_bad_policy_files_are_clear_errors(tmp_path, plaid):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a policy at all")
    for path in (bad, tmp_path / "missing.pt"):
        p = plaid("eval", path, "--episodes", 1, "--seconds", 0.1, check=False)
        assert p.returncode == 2 and str(path) in p.stderr.replace("\n", "")
    p = plaid("train", "--task", "flat", "--algo", "sac", "-o", tmp_path / "x.pt", check=False)
    assert p.returncode == 2 and "sac" in p.stderr
    p = plaid("train", "--task", "flat", "--set", "horizon=-3", "-o", tmp_path / "x.pt",
              check=False)
    assert p.returncode == 2 and "horizon" in p.stderr


def _rows(out: Path) -> list[dict]:
    f = out.with_name(out.stem + ".metrics.jsonl")
    if not f.exists():
        return []
    return [json.loads(line) for line in f.read_text().splitlines() if line.strip()]


def _wait_for(pred, timeout=120):
    t0 = time.time()
    while not pred():
        assert time.time() - t0 < timeout, "timed out"
        time.sleep(0.2)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupt_then_resume_loses_nothing(tmp_path, sig, plaid):
    out = tmp_path / "run.pt"
    ckpt = tmp_path / "run.ckpt.pt"
    proc = plaid.start("train", "--task", "flat", "--samples", 10_000_000, *TINY, "-o", out,
                       "--checkpoint-every", 1, "--eval-episodes", 0)
    # wait for a periodic checkpoint (every 1 s) and a few updates
    _wait_for(lambda: ckpt.exists() and len(_rows(out)) >= 4)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "--resume" in stderr and "Traceback" not in stderr
    assert ckpt.exists() and not out.exists()
    ck = json.loads(plaid("models", "show", ckpt, "--json").stdout)
    done = ck["samples"]
    assert done > 0
    # without --resume the interrupted run is protected
    p = plaid("train", "--task", "flat", *TINY, "-o", out, check=False)
    assert p.returncode == 2 and "--resume" in p.stderr
    plaid("train", "--task", "flat", "--samples", done + 256, *TINY, "-o", out,
          "--resume", "--eval-episodes", "0")
    m = json.loads(plaid("models", "show", out, "--json").stdout)
    assert m["samples"] >= done + 256
    # the resumed run starts where the checkpoint left off: no update is counted twice or
    # missing, also when kill -9 had logged updates after the last checkpoint
    samples = [r["samples"] for r in _rows(out)]
    assert samples == list(range(128, m["samples"] + 1, 128))
    assert not ckpt.exists()
