"""examples/sb3_walk.py: a few hundred steps of SB3 PPO on the residual env, judged by
plaid's evaluator (skipped without Stable-Baselines3: ``pip install -e ".[sb3]"``)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import plaid_cli.sim  # noqa: E402,F401
from plaid_cli.sim import biped  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sb3_walk.py"


def load_example():
    spec = importlib.util.spec_from_file_location("sb3_walk", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_sb3_walk_runs_briefly_and_prints_its_figures(capsys):
    ex = load_example()
    out = ex.main(["--n-envs", "2", "--n-steps", "64", "--max-samples", "256",
                   "--eval-episodes", "2", "--eval-seconds", "2", "--eval-every", "0.001"])
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(json.dumps(out))
    assert out["walked"] is False and out["samples"] is None and out["wall_s"] is None
    assert out["training"]["samples"] == 256 and out["training"]["wall_s"] > 0
    assert out["env"]["action_mode"] == "residual" and out["env"]["features"] == ["character"]
    sb3 = out["sb3"]
    assert sb3["net_arch"] == [512, 256] and sb3["n_envs"] == 2 and sb3["n_steps"] == 64
    assert sb3["vec_env"] == "plaid"  # the batched env by default
    assert sb3["batch_size"] == 64 and sb3["learning_rate"] == 3e-4  # SB3's defaults
    assert sb3["gamma"] == 0.99 and out["env"]["residual_scale"] == 0.5  # SB3's; the example's
    evals = out["evaluations"]
    # the untrained policy first, then one per policy update, the last at the end
    assert [e["samples"] for e in evals] == [0, 128, 256]
    assert out["evaluation"] == {k: evals[-1][k] for k in ex.FIGURES}
    assert out["evaluation"]["falls"] == 2  # the clip's pose alone falls within 2 s
    assert out["criterion"] == {"speed": 1.0, "speed_tolerance": 0.2, "min_reward": 0.7}


def test_the_evaluated_policy_applies_the_targets_the_env_applies_in_training():
    from stable_baselines3 import PPO

    ex = load_example()
    env = gym.make("plaid/Biped2D-Flat-v0", features=("character",), action_mode="residual",
                   residual_scale=0.5)
    model = PPO("MlpPolicy", env, n_steps=64, seed=0)
    walker = ex.ResidualSB3Policy(model, ("character",), residual_scale=0.5)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    for _ in range(20):
        targets = walker.act(u.full_obs[None])[0]
        a, _ = model.predict(obs, deterministic=True)
        obs, _, term, trunc, _ = env.step(a)
        assert np.array_equal(u.targets, np.clip(targets, biped.JOINT_LOW, biped.JOINT_HIGH))
        if term or trunc:
            obs, _ = env.reset()


def test_bad_arguments_are_refused_in_one_line(capsys):
    ex = load_example()
    with pytest.raises(SystemExit) as e:
        ex.main(["--residual-scale", "0"])
    assert e.value.code == 2
    assert "--residual-scale must be positive" in capsys.readouterr().err


def test_ppo_settings_change_only_what_is_named_and_are_recorded(capsys):
    ex = load_example()
    out = ex.main(["--n-envs", "1", "--n-steps", "64", "--max-samples", "64",
                   "--eval-episodes", "1", "--eval-seconds", "1", "--ppo", "gamma=0.95",
                   "--ppo", "ent_coef=0.01", "--vec-env", "dummy"])
    capsys.readouterr()
    sb3 = out["sb3"]
    assert sb3["gamma"] == 0.95 and sb3["ent_coef"] == 0.01
    assert sb3["gae_lambda"] == 0.95 and sb3["n_epochs"] == 10  # the rest stay SB3's
    assert out["env"]["vec_normalize"] is None
    assert sb3["vec_env"] == "dummy"


def test_unknown_ppo_setting_is_refused(capsys):
    ex = load_example()
    with pytest.raises(SystemExit) as e:
        ex.main(["--ppo", "gama=0.95"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "'gama=0.95'" in err and "gamma" in err


def test_normalized_observations_reach_the_evaluated_policy_too():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    ex = load_example()
    venv = VecNormalize(make_vec_env("plaid/Biped2D-Flat-v0", n_envs=1, seed=0, env_kwargs={
        "features": ("character",), "action_mode": "residual"}), norm_reward=False)
    model = PPO("MlpPolicy", venv, n_steps=64, seed=0).learn(64)
    walker = ex.ResidualSB3Policy(model, ("character",), normalizer=venv)
    env = gym.make("plaid/Biped2D-Flat-v0", features=("character",), action_mode="residual")
    obs, _ = env.reset(seed=3)
    full = env.unwrapped.full_obs[None]
    expect, _ = model.predict(venv.normalize_obs(obs[None]), deterministic=True)
    raw, _ = model.predict(obs[None], deterministic=True)
    assert not np.allclose(expect, raw)  # the statistics matter after 64 samples
    from plaid_cli.sim import actions
    assert np.array_equal(walker.act(full), actions.residual_targets(full, expect))
