"""Evaluation splits: *validation* (every decision) and *test* (reporting only) draw their
terrains from disjoint seeds, every evaluation says which it used, with its standard
error, and the test-split re-evaluation of committed runs resumes without redoing work."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))


def test_the_splits_are_disjoint_from_each_other_and_from_training_seeds():
    from plaid_cli import limits
    from plaid_cli.evaluate import SPLITS, split_name, split_seed

    v, t = split_seed("validation"), split_seed("test")
    # episode i of a split runs on seed + i, up to the episode bound
    assert v + limits.EVAL_EPISODES_MAX <= t
    assert split_name(v) == "validation" and split_name(t) == "test"
    assert split_name(7) == "seed 7" and set(SPLITS) == {"validation", "test"}
    with pytest.raises(ValueError, match="validation, test"):
        split_seed("train")


def test_an_evaluation_says_its_split_and_standard_error():
    import numpy as np

    from plaid_cli.evaluate import SPLITS, evaluate
    from plaid_cli.policy import artifact

    pol, _ = artifact.load_policy(REPO / "models" / "flat.pt")
    val = evaluate(pol, "gaps", episodes=3, seconds=1.0)
    test = evaluate(pol, "gaps", episodes=3, seconds=1.0, seed=SPLITS["test"])
    assert (val["split"], test["split"]) == ("validation", "test")
    assert val["per_episode"]["avg_reward"] != test["per_episode"]["avg_reward"]
    per = np.array(test["per_episode"]["avg_reward"])
    assert math.isclose(test["avg_reward_se"], per.std(ddof=1) / math.sqrt(3), abs_tol=1e-4)


def test_plaid_eval_uses_the_split_asked_for(plaid, tmp_path):
    out = tmp_path / "e.json"
    p = plaid("eval", REPO / "models" / "flat.pt", "--tasks", "steps", "--episodes", 2,
              "--seconds", 0.5, "--split", "test", "--json", out)
    assert "test split" in p.stdout
    (r,) = json.loads(out.read_text())
    assert r["split"] == "test" and r["seed"] == 2_000_003 and "avg_reward_se" in r
    p = plaid("eval", REPO / "models" / "flat.pt", "--split", "train", check=False)
    assert p.returncode == 2 and "validation" in p.stderr


def test_the_test_split_reevaluation_resumes_without_redoing_work(tmp_path, monkeypatch):
    import evaluate_test_split as test_split

    run = REPO / "models" / "plaid_reset_std" / "0"
    out = tmp_path / "t.json"
    args = [str(run), "--episodes", "2", "--seconds", "0.3", "--phases", "final,experts",
            "--out", str(out)]
    first = test_split.main(args)
    entries = first["runs"][run.as_posix()]
    tasks = ("flat", "incline", "steps", "slopes", "gaps")
    assert {f"final/{t}/0.3s" for t in tasks} | {f"expert/{t}/0.3s" for t in tasks} == \
        set(entries)
    assert all(e["split"] == "test" and e["episodes"] == 2 for e in entries.values())

    def refuse(*a, **k):
        raise AssertionError("evaluated again")

    monkeypatch.setattr(test_split, "evaluate", refuse)
    again = test_split.main(args)
    assert again["runs"] == first["runs"]


def test_the_test_split_tables_show_what_the_json_holds(tmp_path):
    import evaluate_test_split
    import test_split_tables

    run = REPO / "models" / "plaid_reset_std" / "0"
    data = evaluate_test_split.main([str(run), "--episodes", "2", "--seconds", "0.3",
                                     "--phases", "final", "--out", str(tmp_path / "t.json")])
    md = test_split_tables.tables(data)
    entries = data["runs"][run.as_posix()]
    mean = sum(entries[f"final/{t}/0.3s"]["avg_reward"] for t in test_split_tables.TASKS) / 5
    assert "| plaid_reset_std (0) |" in md  # the method: the run's curriculum folder
    assert f"{mean:.3f}" in md and "Mixed terrain" not in md and "Retention" not in md
    falls = sum(entries[f"final/{t}/0.3s"]["falls"] for t in test_split_tables.TASKS)
    assert f"{falls}/10" in md
