"""TensorBoard events, only when asked for: ``plaid train`` / ``distill`` / ``run`` write
the metrics rows as scalars (read back here with tensorboard's EventAccumulator), one run
per training; resume hides what a killed run logged after its checkpoint; a missing
tensorboard package is one clear message."""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from plaid_cli.curriculum import MemoryStore, compile_curriculum, loads, plan
from plaid_cli.errors import ConfigError, PlaidError
from plaid_cli.learn import tblog
from plaid_cli.learn.train import Interrupted, TrainConfig, train

needs_tb = pytest.mark.skipif(importlib.util.find_spec("tensorboard") is None,
                              reason='tensorboard is not installed (pip install -e ".[tensorboard]")')
TINY = {"num_envs": 4, "horizon": 16, "minibatch": 32}
EVENTS = "events.out.tfevents.*"


@pytest.fixture(autouse=True)
def _no_inherited_dir(monkeypatch):
    monkeypatch.delenv(tblog.ENV_VAR, raising=False)


def scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    ea.Reload()
    return {t: [(e.step, e.value) for e in ea.Scalars(t)] for t in ea.Tags()["scalars"]}


def rows_of(out: Path) -> list[dict]:
    return [json.loads(ln) for ln in out.with_name(out.stem + ".metrics.jsonl").read_text()
            .splitlines()]


def assert_events_match_rows(run_dir: Path, rows: list[dict]) -> None:
    got = scalars(run_dir)
    numeric = {k for r in rows for k, v in r.items()
               if k != "samples" and isinstance(v, (int, float))}
    assert set(got) == numeric
    assert any(k.startswith("charts/") for k in got) and any(k.startswith("losses/") for k in got)
    for k, events in got.items():
        want = [(r["samples"], np.float32(r[k])) for r in rows if k in r]
        assert [s for s, _ in events] == [s for s, _ in want], k
        assert np.array_equal([v for _, v in events], [v for _, v in want]), k


def cfg(out: Path, **kw) -> TrainConfig:
    return TrainConfig(out=out, samples=192, settings=dict(TINY), eval_episodes=0, **kw)


@needs_tb
def test_train_writes_events_only_when_asked_and_a_fresh_run_replaces_them(tmp_path):
    train(cfg(tmp_path / "plain" / "a.pt"))
    assert not list(tmp_path.rglob(EVENTS))  # no option, no environment: no events

    out = tmp_path / "b.pt"
    train(cfg(out, tensorboard=tmp_path / "tb"))
    run = tmp_path / "tb" / "b"
    assert len(list(run.glob(EVENTS))) == 1
    assert_events_match_rows(run, rows_of(out))
    assert len(rows_of(out)) == 3  # 192 samples = 3 updates of 4 x 16

    # the same run name, afresh (replacing the policy is asked for: force)
    train(cfg(out, tensorboard=tmp_path / "tb", seed=1), force=True)
    assert len(list(run.glob(EVENTS))) == 1
    assert_events_match_rows(run, rows_of(out))


@needs_tb
def test_resume_hides_events_logged_after_the_checkpoint(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    out, tb = tmp_path / "r.pt", tmp_path / "tb"
    seen = []

    def stop_after_two(row):
        seen.append(row)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(Interrupted):
        train(cfg(out, tensorboard=tb), on_update=stop_after_two)
    ckpt_samples = seen[-1]["samples"]
    # what a run killed after its checkpoint leaves: events the resumed run redoes
    stale = tmp_path / "stale"
    w = SummaryWriter(str(stale))
    w.add_scalar("charts/reward_per_step", 123.0, ckpt_samples + 1)
    w.close()
    (f,) = stale.glob(EVENTS)
    f.rename(tb / "r" / "events.out.tfevents.0000000001.stale")

    train(cfg(out, tensorboard=tb), resume=True)
    rows = rows_of(out)
    assert rows[-1]["samples"] == 192 and len(rows) == 3
    assert_events_match_rows(tb / "r", rows)  # the stale 123 is gone, nothing twice


@needs_tb
def test_cli_distill_and_run_write_one_run_per_step(tmp_path, plaid):
    flat = tmp_path / "flat.pt"
    tiny = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    plaid("train", "--task", "flat", "--samples", 64, *tiny, "-o", flat, "--eval-episodes", 0,
          "--tensorboard", tmp_path / "tb")
    assert_events_match_rows(tmp_path / "tb" / "flat", rows_of(flat))
    d = tmp_path / "d.pt"
    plaid("distill", "--experts", f"flat={flat}", "--samples", 64, *tiny, "-o", d,
          "--eval-episodes", 0, "--tensorboard", tmp_path / "tb")
    got = scalars(tmp_path / "tb" / "d")
    assert "charts/beta" in got
    assert_events_match_rows(tmp_path / "tb" / "d", rows_of(d))

    cur = tmp_path / "tiny.yaml"
    cur.write_text(f"""
version: 1
name: tiny
defaults:
  settings: {json.dumps(TINY)}
  distill_settings: {json.dumps(TINY)}
  eval: {{episodes: 1, seconds: 0.2}}
  tensorboard: from-file
  seeds: [3]
steps:
  - id: walk
    learn: {{task: flat, budget: 64}}
  - id: both
    distill: {{experts: {{flat: walk, incline: walk}}, init: walk, budget: 64}}
""")
    plaid("run", cur, "--runs", "runs", "--jobs", 2, cwd=tmp_path)  # steps in processes
    run = tmp_path / "runs" / "tiny" / "3"
    for step in ("walk", "both"):
        assert_events_match_rows(tmp_path / "from-file" / "tiny" / "3" / step,
                                 rows_of(run / f"{step}.pt"))
    # the flag wins over the file; a changed folder is no new fingerprint (all cached)
    p = plaid("run", cur, "--runs", "runs", "--tensorboard", "flag", cwd=tmp_path)
    assert p.stdout.count("cached") == 2 and not (tmp_path / "flag").exists()
    plaid("run", cur, "--runs", "runs2", "--no-reuse", "--tensorboard", "flag", cwd=tmp_path)
    assert (tmp_path / "flag" / "tiny" / "3" / "walk").is_dir()
    assert len(list((tmp_path / "from-file").rglob(EVENTS))) == 2


def test_missing_tensorboard_is_one_clear_message(tmp_path, plaid):
    hide = "sys.modules['torch.utils.tensorboard'] = None"
    p = plaid("train", "--task", "flat", "--samples", 64, "-o", tmp_path / "x.pt",
              "--tensorboard", tmp_path / "tb", check=False, pre=hide)
    assert p.returncode == 2
    assert 'pip install "plaid-cli[tensorboard]"' in p.stderr
    assert not (tmp_path / "x.metrics.csv").exists()  # refused before any training
    cur = tmp_path / "c.yaml"
    cur.write_text("version: 1\ndefaults: {tensorboard: tb}\nsteps:\n"
                   "  - id: a\n    learn: {task: flat, budget: 64}\n")
    p = plaid("run", cur, "--runs", "runs", check=False, pre=hide, cwd=tmp_path)
    assert p.returncode == 2 and "tensorboard package is not installed" in p.stderr
    assert not (tmp_path / "runs").exists()


def test_require_and_exported(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    with pytest.raises(PlaidError, match=r"not installed; install it with pip install"):
        tblog.require()
    with tblog.exported(None):  # nothing asked: no package needed, nothing set
        assert tblog.ENV_VAR not in os.environ
    monkeypatch.delitem(sys.modules, "torch.utils.tensorboard")
    if importlib.util.find_spec("tensorboard") is not None:
        with tblog.exported("rel"):
            assert os.environ[tblog.ENV_VAR] == str(Path("rel").resolve())
            assert tblog.root_dir(None) == Path("rel").resolve()
        assert tblog.ENV_VAR not in os.environ and tblog.root_dir(None) is None
    assert tblog.run_name(Path("x/flat.pt"), {}, 0) == "flat"
    assert tblog.run_name(Path("x/a.pt"), {"curriculum": "c", "step": "s"}, 2) == "c/2/s"


def test_curriculum_tensorboard_default_is_validated_and_not_fingerprinted():
    base = "version: 1\n{d}steps:\n  - id: a\n    learn: {{task: flat}}\n"
    fp = [{p.step.id: p.fingerprint for p in plan(compile_curriculum(loads(t, "c")),
                                                  MemoryStore())}
          for t in (base.format(d=""), base.format(d="defaults: {tensorboard: runs/tb}\n"))]
    assert fp[0] == fp[1]
    assert loads(base.format(d="defaults: {tensorboard: tb}\n"), "c").defaults.tensorboard == "tb"
    with pytest.raises(ConfigError, match="tensorboard"):
        loads(base.format(d="defaults: {tensorboard: 3}\n"), "c")
