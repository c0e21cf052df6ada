"""benchmarks/scaling_figure.py: the 3/4/5-task figure made from run records alone.

The run records here are synthetic (made in tmp_path): metrics files with known values,
small untrained policies, an index as the run store writes it. The figures the script
writes are recomputed here from those inputs, independently of its code.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

TASKS = ["flat", "incline", "steps"]
EPISODES, SECONDS = 2, 0.2
#: training reward per task and seed; seed 0's steps rises along the step
LEVELS = {"0": {"flat": 0.2, "incline": 0.4}, "1": {"flat": 0.4, "incline": 0.6}}
SAMPLES = list(range(1000, 10001, 1000))


def _steps_value(seed: str, x: int) -> float:
    return x / 20000 if seed == "0" else 0.8


def _policy(path: Path, seed: int) -> dict:
    from plaid_cli.policy.artifact import save_policy
    from plaid_cli.policy.networks import ActorCritic, NetworkSpec

    torch.manual_seed(seed)
    pol = ActorCritic(NetworkSpec(hidden=(16, 8)))
    with torch.no_grad():  # an untrained actor acts the reference pose: make each its own
        for p in pol.actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return save_policy(path, pol, tasks=TASKS)


def _rows(seed: str, distill: bool) -> list[dict]:
    rows = []
    for k, x in enumerate(SAMPLES):
        row = {"samples": x, "updates": k + 1, "charts/avg_reward": 0.5}
        for t in TASKS:
            row[f"charts/avg_reward/{t}"] = (_steps_value(seed, x) if t == "steps"
                                             else LEVELS[seed][t])
        if distill:
            row["charts/expert_acted"] = 1.0 - x / 10000
        rows.append(row)
    return rows


def _run(models: Path, method: str, seed: str, step: str, kind: str, policy: bool,
         expert: str | None = None) -> Path:
    from plaid_cli.curriculum.plan import file_sha256

    d = models / method / seed
    d.mkdir(parents=True)
    steps: dict = {}
    if expert:
        steps[expert] = {"kind": "learn", "tasks": ["steps"], "parents": [],
                         "artifact": f"{expert}.pt", "samples": 5000,
                         "started": "2026-01-01T00:00:00+00:00",
                         "finished": "2026-01-01T00:10:00+00:00"}
    rec = {"kind": kind, "tasks": TASKS, "parents": [expert] if expert else [],
           "artifact": f"{step}.pt", "samples": SAMPLES[-1],
           "started": "2026-01-01T01:00:00+00:00", "finished": "2026-01-01T02:00:00+00:00",
           "evaluation": {t: {"avg_reward": 0.5, "episodes": 10, "seconds": 20.0}
                          for t in TASKS}}
    if policy:
        man = _policy(d / f"{step}.pt", int(seed) + len(method))
        rec.update(sha256=man["sha256"], artifact_sha256=file_sha256(d / f"{step}.pt"))
    steps[step] = rec
    (d / f"{step}.metrics.jsonl").write_text(
        "".join(json.dumps(r) + "\n" for r in _rows(seed, kind == "distill")))
    (d / "index.json").write_text(json.dumps(
        {"format": 2, "curriculum": method, "seed": int(seed), "steps": steps}))
    return d


@pytest.fixture
def records(tmp_path):
    models = tmp_path / "models"
    _run(models, "multitasker", "0", "learn-flat+incline+steps", "learn", policy=True)
    _run(models, "multitasker", "1", "learn-flat+incline+steps", "learn", policy=False)
    _run(models, "plaid_reset_std", "0", "distill-flat+incline+steps", "distill",
         policy=True, expert="learn-steps")
    _run(models, "plaid_reset_std", "1", "distill-flat+incline+steps", "distill",
         policy=True, expert="learn-steps")
    return models


def _main(models: Path, out: Path, *extra: str) -> dict:
    import scaling_figure

    return scaling_figure.main(["--models", str(models), "--methods",
                                "multitasker,plaid_reset_std", "--episodes", str(EPISODES),
                                "--seconds", str(SECONDS), "--bins", "5",
                                "--out-dir", str(out), *extra])


def test_the_figure_holds_the_records_curves_and_todays_evaluations(records, tmp_path,
                                                                    capsys):
    from plaid_cli.evaluate import SPLITS, evaluate
    from plaid_cli.policy import artifact

    out = tmp_path / "out"
    data = _main(records, out)
    assert data == json.loads((out / "scaling.json").read_text())
    summary = json.loads(capsys.readouterr().out)
    assert summary["average_over_tasks"]["multitasker"] == {"3": {
        "mean": data["methods"]["multitasker"]["stages"]["3"]["eval"]["average"]["mean"],
        "std_over_seeds": None, "seeds": ["0"]}}
    assert (data["split"], data["split_seed"]) == ("validation", SPLITS["validation"])
    assert (data["episodes"], data["seconds"]) == (EPISODES, SECONDS)
    assert "--episodes 2" in data["command"]

    mt = data["methods"]["multitasker"]["stages"]
    assert set(mt) == {"3"}  # no 4- or 5-task step in these records
    st = mt["3"]
    assert st["tasks"] == TASKS and st["curve_seeds"] == ["0", "1"]
    assert st["eval_seeds"] == ["0"]
    assert st["seeds"]["1"]["policy_committed"] is False
    assert st["seeds"]["1"]["policy_missing"] == "artifact missing"

    # curves: mean and sample std over the two seeds, the mean over the tasks
    c = st["curve"]
    assert c["samples"] == SAMPLES[-1] and len(c["x"]) == 5
    assert c["tasks"]["flat"]["mean"] == [0.3] * 5
    assert c["tasks"]["flat"]["std"] == [round(math.sqrt(0.02), 3)] * 5
    assert c["tasks"]["flat"]["n"] == [2] * 5
    # the last 10 % of the samples: rows 9,000 and 10,000
    end0 = np.mean([_steps_value("0", x) for x in (9000, 10000)])
    assert c["end_of_training"]["steps"]["mean"] == round((end0 + 0.8) / 2, 4)
    assert "expert_acted" not in c
    pl = data["methods"]["plaid_reset_std"]["stages"]["3"]
    assert pl["curve"]["expert_acted"]["mean"][0] > pl["curve"]["expert_acted"]["mean"][-1]
    assert pl["seeds"]["0"]["expert_steps"] == ["learn-steps"]
    assert pl["seeds"]["0"]["expert_samples"] == 5000

    # evaluations: the project's evaluate, on the validation split, every task so far
    pol, man = artifact.load_policy(records / "multitasker" / "0" /
                                    "learn-flat+incline+steps.pt")
    ev = st["seeds"]["0"]["evaluation"]
    for t in TASKS:
        r = evaluate(pol, t, episodes=EPISODES, seconds=SECONDS, seed=SPLITS["validation"])
        assert ev[t]["avg_reward"] == round(r["avg_reward"], 4)
        assert ev[t]["falls"] == r["falls"] and ev[t]["episodes"] == EPISODES
        assert ev[t]["at_training"] is None  # recorded at 10 x 20 s, not these settings
        cached = data["evaluations"][man["sha256"]][f"{t}|validation|2x0.2s|paper"]
        assert cached["split"] == "validation" and cached["seed"] == SPLITS["validation"]
        assert len(cached["per_episode_avg_reward"]) == EPISODES
    assert st["eval"]["average"]["mean"] == round(
        np.mean([st["seeds"]["0"]["evaluation"][t]["avg_reward"] for t in TASKS]), 4)
    two = [np.mean([pl["seeds"][s]["evaluation"][t]["avg_reward"] for t in TASKS])
           for s in ("0", "1")]
    assert pl["eval"]["average"]["std_over_seeds"] == round(float(np.std(two, ddof=1)), 4)

    md = (out / "scaling.md").read_text()
    e = ev["flat"]
    assert (f"| MultiTasker, seed 0 | {e['avg_reward']:.3f} ± {e['avg_reward_se']:.3f} "
            f"({e['falls']}/{EPISODES}) |") in md
    assert "PLAID (std reset; shipped), mean of 2 seeds" in md
    assert "seed 1 (artifact missing" in md and "## 3 tasks: flat, incline, steps" in md
    assert "## 4 tasks" not in md
    png = (out / "scaling.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and 5_000 < len(png) < 200_000


def test_a_rerun_evaluates_only_a_changed_policy(records, tmp_path, monkeypatch):
    import scaling_figure
    from plaid_cli.curriculum.plan import file_sha256

    out = tmp_path / "out"
    first = _main(records, out, "--no-png")
    assert not (out / "scaling.png").exists()
    calls = []

    def counted(*a, **k):
        calls.append(a[1])
        raise AssertionError("evaluated again")

    monkeypatch.setattr(scaling_figure, "evaluate", counted)
    again = _main(records, out, "--no-png")
    assert calls == [] and again["methods"] == first["methods"]

    # a new policy in multitasker/0 (the index says so): its three tasks, nothing else
    d = records / "multitasker" / "0"
    man = _policy(d / "learn-flat+incline+steps.pt", 99)
    idx = json.loads((d / "index.json").read_text())
    idx["steps"]["learn-flat+incline+steps"].update(
        sha256=man["sha256"], artifact_sha256=file_sha256(d / "learn-flat+incline+steps.pt"))
    (d / "index.json").write_text(json.dumps(idx))
    monkeypatch.undo()
    seen = []
    real = scaling_figure.evaluate

    def spy(*a, **k):
        seen.append(a[1])
        return real(*a, **k)

    monkeypatch.setattr(scaling_figure, "evaluate", spy)
    third = _main(records, out, "--no-png")
    assert seen == TASKS
    old = first["methods"]["multitasker"]["stages"]["3"]["seeds"]["0"]["sha256"]
    assert old not in third["evaluations"] and man["sha256"] in third["evaluations"]
    assert (third["methods"]["plaid_reset_std"] == first["methods"]["plaid_reset_std"])


def test_missing_records_are_a_clear_error(tmp_path, capsys):
    import scaling_figure

    with pytest.raises(SystemExit) as e:
        scaling_figure.main(["--models", str(tmp_path / "nowhere"), "--methods",
                             "multitasker", "--out-dir", str(tmp_path / "out")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "nowhere/multitasker" in err and "index.json" in err
    assert not (tmp_path / "out" / "scaling.md").exists()
