"""Learn-step options for transfer-vs-scratch experiments (issue 9): ``network:`` (a fresh
network's action prior, initial std, hidden sizes) on a learn step from scratch, and
``reset_std:`` (the exploration std reset before training) on a learn step ``from`` a
policy. Without them, steps keep the fingerprints finished runs recorded."""

from __future__ import annotations

import json
import math

import numpy as np

import pytest
import torch
from curriculum_helpers import BASE, ROOT, by_id, compile_text, error_of, line_of

from plaid_cli.curriculum import compile_curriculum, load_curriculum
from plaid_cli.curriculum.plan import MemoryStore, plan
from plaid_cli.errors import ConfigError
from plaid_cli.learn.train import TrainConfig, Trainer, _policy_for, train
from plaid_cli.policy import artifact
from plaid_cli.sim import observations as obs_mod

TINY = {"num_envs": 4, "horizon": 32, "minibatch": 64}

# the values tests/test_plan.py pins: BASE has neither key
PINNED = {
    "flat": "db7ff3ef66caee5c8dc341fd17ddff16dc79e3e21724e9a874bb291d9d11508a",
    "flat-sighted": "e36d8cdb2ff757b0a7e05aeec8377dc532c62cc7ba4b342affd10af0ea84e48b",
    "incline": "8a02331ccf28d166bed722a8954ddb12eba831a1117ef83d1360cc4af2e239f4",
    "flat+incline": "c944f85635208444712e0aff26ebc5a1b3a00bc38460028101d1651814a6674e",
    "eval": "0a2c7ec78257c61b6e0481a6916b2b81cec50347eaef28366c5ffb37330a3495",
}

SCRATCH = "learn: {task: flat}"
TRANSFER = "learn: {task: steep, from: flat-sighted, budget: transfer}"


def fps(tmp_path, text):
    return {p.step.id: p.fingerprint for p in plan(compile_text(tmp_path, text), MemoryStore())}


# ---- schema and compile ----------------------------------------------------------------
def test_absent_keys_keep_fingerprints_and_params(tmp_path):
    assert fps(tmp_path, BASE) == PINNED
    for s in compile_text(tmp_path, BASE):
        assert "network" not in s.params and "reset_std" not in s.params
    # an empty network mapping says nothing either
    text = BASE.replace(SCRATCH, "learn: {task: flat, network: {}}")
    assert fps(tmp_path, text) == PINNED


def test_network_option_reaches_params_and_changes_fingerprints(tmp_path):
    text = BASE.replace(SCRATCH, "learn: {task: flat, network: {action_prior: none, "
                        "init_std: 0.3, hidden: [64, 32]}}")
    steps = by_id(compile_text(tmp_path, text))
    assert steps["flat"].params["network"] == {"action_prior": "none", "init_std": 0.3,
                                               "hidden": [64, 32]}
    b = fps(tmp_path, text)
    assert b["flat"] != PINNED["flat"]
    assert all(b[k] != PINNED[k] for k in PINNED)  # everything downstream of flat too


def test_reset_std_reaches_params_and_changes_only_downstream(tmp_path):
    text = BASE.replace(TRANSFER, TRANSFER[:-1] + ", reset_std: 0.2}")
    assert by_id(compile_text(tmp_path, text))["incline"].params["reset_std"] == 0.2
    b = fps(tmp_path, text)
    assert b["flat"] == PINNED["flat"] and b["flat-sighted"] == PINNED["flat-sighted"]
    assert b["incline"] != PINNED["incline"] and b["flat+incline"] != PINNED["flat+incline"]
    c = fps(tmp_path, text.replace("reset_std: 0.2", "reset_std: 0.3"))
    assert c["incline"] != b["incline"]


def test_defaults_reset_std_applies_to_every_transfer_only(tmp_path):
    """defaults.reset_std gives each transfer the same params (and fingerprint) as its own
    reset_std would; scratch steps keep theirs; a step's own value wins."""
    text = BASE.replace("  budget: smoke", "  budget: smoke\n  reset_std: 0.2")
    steps = by_id(compile_text(tmp_path, text))
    assert steps["incline"].params["reset_std"] == 0.2
    assert "reset_std" not in steps["flat"].params
    own = BASE.replace(TRANSFER, TRANSFER[:-1] + ", reset_std: 0.2}")
    assert fps(tmp_path, text) == fps(tmp_path, own)
    assert fps(tmp_path, text)["flat"] == PINNED["flat"]
    both = text.replace(TRANSFER, TRANSFER[:-1] + ", reset_std: 0.3}")
    assert by_id(compile_text(tmp_path, both))["incline"].params["reset_std"] == 0.3
    bad = BASE.replace("  budget: smoke", "  budget: smoke\n  reset_std: -1")
    msg = error_of(tmp_path, bad)
    assert "defaults.reset_std" in msg and f"c.yaml:{line_of(bad, 'reset_std')}" in msg, msg


def test_network_on_a_transfer_is_an_error_at_its_line(tmp_path):
    text = BASE.replace(TRANSFER, TRANSFER[:-1] + ", network: {action_prior: none}}")
    msg = error_of(tmp_path, text)
    assert f"c.yaml:{line_of(text, 'network:')}" in msg
    assert "step 'incline'" in msg and "learn.network" in msg and "inherits" in msg


def test_reset_std_from_scratch_is_an_error_at_its_line(tmp_path):
    text = BASE.replace(SCRATCH, "learn: {task: flat, reset_std: 0.2}")
    msg = error_of(tmp_path, text)
    assert f"c.yaml:{line_of(text, 'reset_std')}" in msg
    assert "step 'flat'" in msg and "learn.reset_std" in msg


@pytest.mark.parametrize("bad, needle", [
    ("network: {action_prior: reference-pose}", "action_prior"),
    ("network: {action_prior: 1}", "action_prior"),
    ("network: {init_std: 0}", "init_std"),
    ("network: {init_std: '0.2'}", "init_std"),
    ("network: {hidden: [64]}", "hidden"),
    ("network: {hiden: [64, 32]}", "hiden"),
    ("network: none", "network"),
])
def test_bad_network_options_are_errors_at_their_line(tmp_path, bad, needle):
    text = BASE.replace(SCRATCH, f"learn: {{task: flat, {bad}}}")
    msg = error_of(tmp_path, text)
    assert needle in msg and f"c.yaml:{line_of(text, bad)}" in msg, msg


@pytest.mark.parametrize("bad", ["reset_std: 0", "reset_std: 3", "reset_std: big"])
def test_bad_reset_std_is_an_error(tmp_path, bad):
    text = BASE.replace(TRANSFER, TRANSFER[:-1] + f", {bad}}}")
    msg = error_of(tmp_path, text)
    assert "reset_std" in msg and f"c.yaml:{line_of(text, bad)}" in msg, msg


def test_shipped_experiment_compiles(tmp_path):
    cur = load_curriculum(ROOT / "curricula" / "transfer_vs_scratch.yaml")
    assert cur.defaults.seeds == [0, 1, 2]
    steps = {s.id: s for s in compile_curriculum(cur, seed=1)}
    budgets = {s.params["samples"] for s in steps.values() if s.kind == "learn"}
    assert len(budgets) == 1  # transfer and scratch at the same budget
    assert steps["none-scratch-incline"].params["network"] == {"action_prior": "none"}
    assert steps["none-learn-flat"].params["network"] == {"action_prior": "none"}
    assert "network" not in steps["ref-scratch-steps"].params
    assert steps["ref-transfer-incline-std"].params["reset_std"] == 0.2
    assert steps["ref-transfer-incline"].inputs == ("models/plaid/0/inject-terrain.pt",)
    assert steps["ref-transfer-steps"].inputs == ("models/plaid/0/distill-flat+incline.pt",)
    assert steps["ref-scratch-incline"].params["features"] == ["character", "terrain"]


# ---- the options reach the network -------------------------------------------------------
def _cfg(tmp_path, name, **kw):
    return TrainConfig(out=tmp_path / f"{name}.pt", tasks=["flat"], samples=128, seed=0,
                       settings=dict(TINY), eval_episodes=0, **kw)


def test_network_option_builds_that_network(tmp_path):
    m = train(_cfg(tmp_path, "none", network={"action_prior": "none", "init_std": 0.3,
                                                "hidden": [32, 16]}))
    assert m["network"]["action_prior"] == "none" and m["network"]["init_std"] == 0.3
    assert m["network"]["hidden"] == [32, 16]
    pol, man = artifact.load_policy(tmp_path / "none.pt")
    assert pol.spec.action_prior == "none" and man["network"]["action_prior"] == "none"
    # without options: the defaults, as before
    default = train(_cfg(tmp_path, "default"))
    assert default["network"]["action_prior"] == "reference"
    assert default["network"]["init_std"] == 0.2


def test_reset_std_sets_the_std_at_the_start_of_training(tmp_path):
    src = _cfg(tmp_path, "src", network={"init_std": 0.5})
    train(src)
    t = Trainer(_cfg(tmp_path, "reset", init=src.out, reset_std=0.2))
    t.setup(t.check_files(resume=False, force=True))
    assert torch.allclose(t.learner.policy.std(), torch.full_like(t.learner.policy.std(), 0.2))
    kept = Trainer(_cfg(tmp_path, "kept", init=src.out))
    kept.setup(kept.check_files(resume=False, force=True))
    src_pol, _ = artifact.load_policy(src.out)
    assert torch.equal(kept.learner.policy.log_std, src_pol.log_std)
    kept.env.close()
    t.env.close()


def test_a_transferred_critic_is_put_into_the_new_learners_units(tmp_path):
    src = _cfg(tmp_path, "ppo_src")
    train(src)  # a PPO policy: its critic values returns of the reward as it is
    ppo_pol, _ = artifact.load_policy(src.out)
    obs = torch.randn(5, obs_mod.OBS_DIM)
    v_ppo = ppo_pol.value(obs)

    def to(algo, settings):
        pol, _ = _policy_for(TrainConfig(out=tmp_path / f"{algo}.pt", tasks=["flat"],
                                         samples=128, init=src.out, algo=algo,
                                         settings=settings))
        return pol

    # PTD's TD targets are the reward times 1 - gamma (0.05 at its default gamma 0.95)
    ptd = to("ptd", {})
    torch.testing.assert_close(ptd.value(obs), 0.05 * v_ppo, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(to("ptd", {"reward_scale": 0.5}).value(obs), 0.5 * v_ppo,
                               rtol=1e-5, atol=1e-7)
    # same learner, same units: the critic is left as it is; so is the actor, always
    assert torch.equal(to("ppo", dict(TINY)).value(obs), v_ppo)
    assert torch.equal(ptd.mean(obs), ppo_pol.mean(obs))


def test_train_config_rejects_misplaced_options(tmp_path):
    with pytest.raises(ConfigError, match="reset_std"):
        _policy_for(_cfg(tmp_path, "a", reset_std=0.2))
    src = _cfg(tmp_path, "src")
    train(src)
    with pytest.raises(ConfigError, match="inherits"):
        _policy_for(_cfg(tmp_path, "b", init=src.out, network={"action_prior": "none"}))
    with pytest.raises(ConfigError, match="network"):
        _policy_for(_cfg(tmp_path, "c", network={"action_prior": "sideways"}))


def test_run_threads_the_options_through(plaid, tmp_path):
    cur = tmp_path / "opts.yaml"
    cur.write_text(f"""
version: 1
name: opts
defaults:
  settings: {json.dumps(TINY)}
  eval: {{episodes: 1, seconds: 0.5}}
steps:
  - id: flat
    learn: {{task: flat, budget: 128, network: {{action_prior: none, init_std: 0.5}}}}
  - id: sighted
    inject: {{from: flat, features: [terrain]}}
  - id: incline
    learn: {{task: incline, from: sighted, budget: 128, reset_std: 0.2}}
""")
    plaid("run", cur, "--runs", "runs", cwd=tmp_path)
    run = tmp_path / "runs" / "opts" / "0"
    flat, _ = artifact.load_policy(run / "flat.pt")
    incline, _ = artifact.load_policy(run / "incline.pt")
    assert flat.spec.action_prior == "none" and incline.spec.action_prior == "none"
    # one small update after the reset: the std is near 0.2, far from the source's 0.5
    assert abs(float(incline.std().detach().mean()) - 0.2) < 0.05
    assert abs(float(flat.std().detach().mean()) - 0.5) < 0.1
    assert math.isclose(flat.spec.init_std, 0.5)


@pytest.mark.parametrize("algo", ["ppo", "ptd"])
def test_episode_steps_is_the_training_episodes_time_limit(tmp_path, algo):
    """episode_steps reaches the env: with 8-action episodes every env is cut at its 8th
    action (truncated, not a fall), and the setting is recorded in the manifest."""
    settings = dict(TINY) if algo == "ppo" else {"num_envs": 4}
    settings["episode_steps"] = 8
    t = Trainer(TrainConfig(out=tmp_path / f"{algo}.pt", tasks=["flat"], samples=128, seed=0,
                            algo=algo, settings=settings, eval_episodes=0))
    t.setup(t.check_files(resume=False, force=True))
    env = t.env
    assert env.max_steps == 8
    env.reset_all(seed=0)
    a = np.zeros((env.num_envs, env.act_dim), dtype=np.float32)
    cut = []
    for _ in range(8):
        r = env.step(a)
        cut.append(bool(r.truncated.all()))
    assert cut == [False] * 7 + [True]
    env.close()
    m = train(TrainConfig(out=tmp_path / f"{algo}2.pt", tasks=["flat"], samples=128, seed=0,
                          algo=algo, settings=settings, eval_episodes=0))
    assert m["settings"]["episode_steps"] == 8
