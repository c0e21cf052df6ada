"""``--budget`` / ``--set`` overrides: the same fingerprints as the same value written in
the file (a run started one way resumes the other way), and located errors that name the
flag."""

from __future__ import annotations

import pytest

from plaid_cli.curriculum.overrides import parse_overrides
from plaid_cli.curriculum.schema import BUILTIN_BUDGETS
from plaid_cli.errors import ConfigError
from plaid_cli.runner.execute import prepare

from test_runner import TINY, explicit

STRATEGY = """
version: 1
name: s
strategy: plaid
order: [flat, incline, steps]
defaults:
  budget: {budget}
  settings: {settings}
  eval: {{episodes: {episodes}, seconds: 1}}
"""


def fingerprints(tmp_path, text, budget=None, sets=None, name="c.yaml"):
    f = tmp_path / name
    f.write_text(text)
    _, runs = prepare(f, tmp_path / "runs", None, tmp_path,
                      overrides=parse_overrides(sets, budget), reuse=False)
    return {p.step.id: p.fingerprint for p in runs[0].planned}


def strategy(budget, settings=TINY, episodes=2):
    return STRATEGY.format(budget=budget, settings=settings, episodes=episodes)


def test_budget_override_fingerprints_like_the_file(tmp_path):
    tiers = list(BUILTIN_BUDGETS)  # whatever tiers exist: the first, overridden to the last
    a, b = tiers[0], tiers[-1]
    overridden = fingerprints(tmp_path, strategy(a), budget=b)
    written = fingerprints(tmp_path, strategy(b))
    assert overridden == written
    assert fingerprints(tmp_path, strategy(a)) != written  # the override changed something
    # a sample count, by --budget or --set
    assert fingerprints(tmp_path, strategy(a), budget="4096") == \
        fingerprints(tmp_path, strategy(4096))
    assert fingerprints(tmp_path, strategy(a), sets=["budget=4096"]) == \
        fingerprints(tmp_path, strategy(4096))


def test_setting_and_eval_overrides_fingerprint_like_the_file(tmp_path):
    base = strategy("smoke")
    edited = strategy("smoke", settings="{num_envs: 4, horizon: 32, minibatch: 64, "
                      "lr: 0.0001}", episodes=3)
    over = fingerprints(tmp_path, base, sets=["lr=0.0001", "eval.episodes=3"])
    assert over == fingerprints(tmp_path, edited)
    assert over != fingerprints(tmp_path, base)
    # settings.K says the same as a bare K
    assert fingerprints(tmp_path, base, sets=["settings.lr=0.0001", "episodes=3"]) == over


def test_step_override_changes_that_step_and_what_depends_on_it(tmp_path):
    base = fingerprints(tmp_path, explicit())
    over = fingerprints(tmp_path, explicit(), sets=["incline.budget=512"])
    changed = {s for s in base if base[s] != over[s]}
    assert changed == {"incline", "both", "eval"}
    # the same as writing it into that step of the file
    edited = explicit().replace("from: flat-sighted, budget: 128", "from: flat-sighted, "
                                "budget: 512")
    assert over == fingerprints(tmp_path, edited)
    # a strategy's expanded step can be overridden by its id too
    s0 = fingerprints(tmp_path, strategy("smoke"))
    s1 = fingerprints(tmp_path, strategy("smoke"), sets=["learn-incline.lr=0.0001"])
    assert {s for s in s0 if s0[s] != s1[s]} == {
        "learn-incline", "distill-flat+incline", "learn-steps", "distill-flat+incline+steps",
        "eval"}


@pytest.mark.parametrize("flags, words", [
    (["--set", "lrr=1"], ["--set lrr=1", "unknown setting 'lrr'", "did you mean 'lr'"]),
    (["--set", "lr=-1"], ["--set lr=-1", "lr"]),
    (["--budget", "smok"], ["--budget smok", "defaults.budget", "did you mean 'smoke'"]),
    (["--set", "incline.budget=tiny"], ["--set incline.budget=tiny", "unknown budget"]),
    (["--set", "incln.budget=1"], ["--set incln.budget=1", "unknown step 'incln'",
                                    "did you mean 'incline'"]),
    (["--set", "eval.budget=1"], ["--set eval.budget=1", "evaluate step"]),
    (["--set", "eval.episodes=0"], ["--set eval.episodes=0", "defaults.eval.episodes"]),
    (["--set", "reward=nice"], ["--set reward=nice", "defaults.reward"]),
    (["--set", "budget"], ["--set budget", "KEY=VALUE"]),
])
def test_bad_override_is_a_located_error(plaid, tmp_path, flags, words):
    cur = tmp_path / "tiny.yaml"
    cur.write_text(explicit())
    for cmd in ("plan", "run") if flags[1] == "lrr=1" else ("run",):
        p = plaid(cmd, cur, "--runs", "runs", *flags, cwd=tmp_path, check=False)
        assert p.returncode == 2, p.stderr
        assert all(w in p.stderr for w in words), p.stderr
    assert not (tmp_path / "runs").exists()  # nothing ran


def test_parse_overrides_reads_json_values_and_step_keys():
    o = parse_overrides(["lr=1e-4", "incline.settings.lr=0.5", "flat+incline.budget=10",
                         "reward=paper"], budget="1_000")
    assert [(x.step, x.key, x.value) for x in o] == [
        (None, "budget", 1000), (None, "lr", 1e-4), ("incline", "settings.lr", 0.5),
        ("flat+incline", "budget", 10), (None, "reward", "paper")]
    with pytest.raises(ConfigError, match="--set =1"):
        parse_overrides(["=1"])


def test_bare_setting_goes_to_the_learner_first_then_distillation(tmp_path):
    base = strategy("smoke")
    assert fingerprints(tmp_path, base, sets=["loss=kl"]) == \
        fingerprints(tmp_path, base, sets=["distill_settings.loss=kl"])
    over = fingerprints(tmp_path, base, sets=["loss=kl"])
    plain = fingerprints(tmp_path, base)
    assert {s for s in plain if plain[s] != over[s]} == {
        "distill-flat+incline", "learn-steps", "distill-flat+incline+steps", "eval"}
