"""``plaid models card``: a Hugging Face-style folder whose metadata is the manifest's."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

from plaid_cli.errors import ArtifactError, PlaidError
from plaid_cli.policy import card
from plaid_cli.policy.artifact import read_manifest, save_policy
from plaid_cli.policy.networks import ActorCritic, NetworkSpec

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "models" / "plaid_reset_std" / "0" / "distill-flat+incline+steps+slopes+gaps.pt"


def _row(task: str, reward: float, split: str = "validation", se: float = 0.01) -> dict:
    return {"task": task, "episodes": 4, "seconds": 2.0, "split": split,
            "seed": 1_000_003 if split == "validation" else 2_000_003, "avg_reward": reward,
            "avg_reward_se": se, "falls": 1}


@pytest.fixture
def policy(tmp_path) -> Path:
    torch.manual_seed(0)
    path = tmp_path / "walker.pt"
    save_policy(path, ActorCritic(NetworkSpec(hidden=(16, 8))), tasks=["flat", "incline"],
                learner="ppo", samples=4096,
                evaluation={"incline": _row("incline", 0.5), "flat": _row("flat", 0.75)},
                lineage={"curriculum": "demo", "step": "learn-flat"},
                command="plaid train --task flat -o walker.pt")
    return path


def _front(page: Path) -> tuple[dict, str]:
    text = page.read_text()
    assert text.startswith("---\n")
    meta, body = text[4:].split("\n---\n", 1)
    return yaml.safe_load(meta), body


def test_the_card_holds_the_manifest_results_and_a_copy(policy, tmp_path):
    page = card.write_card(policy, tmp_path / "card")
    assert page == tmp_path / "card" / "README.md"
    copy = tmp_path / "card" / "walker.pt"
    assert copy.read_bytes() == policy.read_bytes()
    meta, body = _front(page)
    assert meta["library_name"] == "plaid"
    assert {"reinforcement-learning", "ppo", "terrain-flat", "terrain-incline"} <= set(meta["tags"])
    (entry,) = meta["model-index"]
    assert entry["name"] == "walker"
    got = [(r["dataset"]["name"], r["dataset"]["type"], r["dataset"]["split"],
            r["metrics"][0]["value"]) for r in entry["results"]]
    # in the manifest's task order, one per task and split, values as recorded
    assert got == [("flat (validation split)", "plaid/Biped2D-Flat-v0", "validation", 0.75),
                   ("incline (validation split)", "plaid/Biped2D-Incline-v0", "validation", 0.5)]
    assert entry["results"][0]["metrics"][1] == {"type": "falls", "value": 1,
                                                  "name": "falls in 4 episodes",
                                                  "verified": False}
    m = read_manifest(policy)
    assert "plaid train --task flat -o walker.pt" in body
    assert "curriculum `demo`" in body and "step `learn-flat`" in body
    assert m["sha256"] in body
    if m["provenance"]["commit"]:
        assert f"plaid commit: `{m['provenance']['commit']}`" in body
    assert f"torch {m['provenance']['torch']}" in body
    assert "| flat | validation | 4 x 2 s | 0.750 ± 0.010 | 1 |" in body


def test_no_recorded_evaluation_gives_no_model_index(tmp_path):
    path = tmp_path / "bare.pt"
    save_policy(path, ActorCritic(NetworkSpec(hidden=(16, 8))), tasks=["flat"])
    meta, body = _front(card.write_card(path, tmp_path / "c"))
    assert "model-index" not in meta
    assert "No evaluation was recorded" in body and "--eval" in body


def test_eval_adds_test_split_results(policy, tmp_path):
    page = card.write_card(policy, tmp_path / "card", evaluate=True, episodes=2, seconds=0.2)
    meta, body = _front(page)
    splits = [(r["dataset"]["name"], r["dataset"]["split"])
              for r in meta["model-index"][0]["results"]]
    assert ("flat (test split)", "test") in splits and ("incline (test split)", "test") in splits
    assert "| flat | test | 2 x 0.2 s |" in body and "plaid models card --eval" in body
    # the copy is the policy unchanged: an evaluation for the card is not written into it
    assert (tmp_path / "card" / "walker.pt").read_bytes() == policy.read_bytes()


def test_it_refuses_to_overwrite_without_force(policy, tmp_path, plaid):
    out = tmp_path / "card"
    plaid("models", "card", policy, "-o", out)
    (out / "README.md").write_text("mine\n")
    r = plaid("models", "card", policy, "-o", out, check=False)
    assert r.returncode == 2 and "--force" in r.stderr
    assert (out / "README.md").read_text() == "mine\n"
    plaid("models", "card", policy, "-o", out, "--force")
    assert (out / "README.md").read_text().startswith("---\n")


def test_bad_outputs_and_inputs_are_refused_before_writing(policy, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(PlaidError, match="is a file; a model card is a folder"):
        card.write_card(policy, afile)
    with pytest.raises(PlaidError, match="also an input"):  # the card folder is the policy's
        card.write_card(policy, policy.parent, force=True)
    broken = tmp_path / "broken.pt"
    broken.write_bytes(policy.read_bytes()[:200])
    with pytest.raises(ArtifactError):
        card.write_card(broken, tmp_path / "c2")
    assert not (tmp_path / "c2").exists()


@pytest.mark.skipif(not COMMITTED.exists(), reason="committed run records not in this checkout")
def test_a_committed_run_policy_names_its_curriculum_file(tmp_path):
    meta, body = _front(card.write_card(COMMITTED, tmp_path / "card"))
    assert "file `curricula/plaid_reset_std.yaml`, seed 0" in body
    assert len(meta["model-index"][0]["results"]) == 5
    assert "Rows without a recorded split" in body  # recorded before splits existed
    assert "not recorded (the file predates them)" in body
