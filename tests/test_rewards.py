"""Reward terms: presets, weights, the total as the weighted sum, falls and settings."""

from __future__ import annotations

import numpy as np
import pytest

from plaid_cli.errors import ConfigError
from plaid_cli.sim.rewards import PRESETS, RewardConfig, make_reward_config
from plaid_cli.sim.vec import VecBiped
from test_vec_env import limp_env


@pytest.mark.parametrize("preset", list(PRESETS))
def test_reward_total_is_the_weighted_sum_of_its_terms(preset):
    cfg = RewardConfig(preset=preset)
    env = VecBiped(4, "slopes", reward=cfg, seed=3)
    w = cfg.resolved_weights()
    assert abs(sum(w.values()) - 1) < 1e-12 and set(w) == set(PRESETS[preset])
    rng = np.random.default_rng(0)
    for _ in range(30):
        r = env.step(env.targets + 0.05 * rng.standard_normal((4, 11)))
        assert set(r.terms) == set(w)
        for t in r.terms.values():
            assert ((t >= 0) & (t <= 1)).all()
        total = sum(w[k] * r.terms[k] for k in w)
        alive = ~r.terminated
        assert np.allclose(r.reward[alive], total[alive])
        assert (r.reward[r.terminated] == 0).all()
    assert 0 < r.reward.max() < 1


def test_a_falling_step_earns_nothing():
    env = limp_env()
    r = next(r for r in (env.step(np.zeros((1, 11))) for _ in range(150)) if r.terminated[0])
    assert r.fall[0] and r.reward[0] == 0.0
    # the terms still describe the state; the fall, not the terms, zeroed the total
    w = RewardConfig().resolved_weights()
    assert sum(w[k] * r.terms[k][0] for k in w) > 0.01


def test_reward_weights_override():
    cfg = RewardConfig(weights={"velocity": 0.0, "pose": 1.0, "joint_velocity": 0.0, "torque": 0.0})
    env = VecBiped(2, "flat", reward=cfg, seed=0)
    r = env.step(env.targets)
    alive = ~r.terminated
    assert alive.any()
    assert np.allclose(r.reward[alive], r.terms["pose"][alive])
    with pytest.raises(ValueError):
        RewardConfig(weights={"nope": 1.0})


def test_bad_reward_settings_are_one_clear_error():
    with pytest.raises(ConfigError, match="target_speed"):
        make_reward_config("paper", target_speed=-1.0)
    with pytest.raises(ConfigError, match="unknown reward term"):
        make_reward_config("terrainrl", weights={"velocity": 1.0})
    with pytest.raises(ConfigError, match="must not all be 0"):
        make_reward_config("paper", weights={k: 0.0 for k in PRESETS["paper"]})
