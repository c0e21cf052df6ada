"""Gymnasium's time limit on the registered specs, and ``gym.make_vec`` over the batched env
(``sim/vector_env.py``): the same episodes as Gymnasium's own sync vector env over the
single env, judged with Gymnasium's ``data_equivalence``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.utils.passive_env_checker import check_obs
from gymnasium.vector import AutoresetMode

import plaid_cli.sim  # noqa: F401  (registers the ids)
from plaid_cli.errors import ConfigError
from plaid_cli.sim.env import MAX_EPISODE_STEPS, BipedEnv
from plaid_cli.sim.tasks import BUILTIN_TASKS, env_id
from plaid_cli.sim.vector_env import PlaidVectorEnv

IDS = [env_id(t.terrain) for t in BUILTIN_TASKS.values()]


def make_both(eid: str, n: int, **kw):
    ours = gym.make_vec(eid, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    sync = gym.make_vec(eid, num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kw)
    return ours, sync


# ---------------------------------------------------------------- the time limit
@pytest.mark.parametrize("eid", IDS)
def test_every_spec_has_the_training_time_limit_and_both_entry_points(eid):
    spec = gym.spec(eid)
    assert spec.max_episode_steps == MAX_EPISODE_STEPS == 256
    assert spec.vector_entry_point is not None and spec.entry_point is not None


def limits(env) -> list[int]:
    """The TimeLimit wrappers' limits around env, outermost first."""
    out = []
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            out.append(env._max_episode_steps)
        env = env.env
    return out


def test_gym_make_truncates_by_gymnasiums_time_limit_only():
    env = gym.make("plaid/Biped2D-Flat-v0")
    assert limits(env) == [256] and env.spec.max_episode_steps == 256
    # the env inside has no limit of its own: nothing truncates twice
    assert env.unwrapped._vec.max_steps > 10**15
    assert limits(gym.make("plaid/Biped2D-Flat-v0", max_episode_steps=-1)) == []


def test_the_time_limit_ends_an_episode_at_its_step():
    env = gym.make("plaid/Biped2D-Flat-v0", max_episode_steps=7)
    env.reset(seed=0)
    u = env.unwrapped
    flags = []
    for _ in range(7):
        _, _, term, trunc, _ = env.step(u.targets)  # hold the pose: no fall in 7 steps
        flags.append((term, trunc))
    assert flags == [(False, False)] * 6 + [(False, True)]
    assert u._vec.steps[0] == 7  # the env itself would have gone on


def test_max_steps_through_gym_make_is_refused_naming_max_episode_steps():
    for make in (lambda: gym.make("plaid/Biped2D-Flat-v0", max_steps=600),
                 lambda: gym.make_vec("plaid/Biped2D-Flat-v0", num_envs=2,
                                      vectorization_mode="vector_entry_point", max_steps=600)):
        with pytest.raises(ConfigError, match="max_episode_steps") as e:
            make()
        assert "max_steps=600" in str(e.value)


def test_biped_env_built_directly_keeps_its_own_limit_when_given_one():
    env = BipedEnv("flat", max_steps=3)
    env.reset(seed=0)
    assert [env.step(env.targets)[3] for _ in range(3)] == [False, False, True]
    for bad in (0, 2.5, True, "256"):
        with pytest.raises(ConfigError, match="max_steps must be a positive whole number"):
            BipedEnv("flat", max_steps=bad)


# ---------------------------------------------------------------- the batched env
def test_make_vec_gives_the_batched_env_with_its_autoreset_mode_declared():
    envs = gym.make_vec("plaid/Biped2D-Gaps-v0", num_envs=4,
                        vectorization_mode="vector_entry_point", features=("character",))
    u = envs.unwrapped
    assert isinstance(u, PlaidVectorEnv) and isinstance(u, gym.vector.VectorEnv)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert u.vec.num_envs == 4 and u.task.name == "gaps" and u.vec.max_steps == 256
    assert envs.spec.kwargs["max_episode_steps"] == 256
    single = gym.make("plaid/Biped2D-Gaps-v0", features=("character",))
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space == gym.vector.utils.batch_space(single.observation_space, 4)
    obs, info = envs.reset(seed=0)
    assert obs.shape == (4, 51) and info == {}
    check_obs(obs, envs.observation_space, "reset")  # Gymnasium's own observation checks
    obs, reward, term, trunc, info = envs.step(envs.action_space.sample())
    check_obs(obs, envs.observation_space, "step")
    assert reward.dtype == np.float64 and term.dtype == trunc.dtype == np.bool_
    envs.close()


def test_the_single_env_still_passes_gymnasiums_env_checker():
    check_env(gym.make("plaid/Biped2D-Steps-v0").unwrapped, skip_render_check=True)


@pytest.mark.parametrize("kw, fall_at_the_limit", [
    ({"max_episode_steps": 20}, False),
    ({"max_episode_steps": 45, "action_mode": "residual", "features": ("character",),
      "residual_scale": 0.5}, True),
], ids=["absolute", "residual"])
def test_the_same_episodes_as_gymnasiums_sync_vector_env(kw, fall_at_the_limit):
    """Step for step: observations, terminations, truncations and the finished episodes'
    last observations exactly; rewards and infos (whose reward terms are reduced over a
    batch, a last bit apart) by Gymnasium's data_equivalence, and within 1e-12. The
    residual run meets a fall on the limit's step (terminated and truncated, as TimeLimit
    says)."""
    ours, sync = make_both("plaid/Biped2D-Steps-v0", 3, **kw)
    assert data_equivalence(ours.reset(seed=5), sync.reset(seed=5), exact=True)
    ours.action_space.seed(0)
    ends = {"terminated": 0, "truncated": 0, "both": 0}
    for t in range(150):
        action = ours.action_space.sample()
        a, b = ours.step(action), sync.step(action)
        for i in (0, 2, 3):
            assert data_equivalence(a[i], b[i], exact=True), (t, i)
        assert data_equivalence(a[1], b[1]) and data_equivalence(a[4], b[4]), t
        assert np.abs(a[1] - b[1]).max() <= 1e-12
        if "final_obs" in a[4]:
            assert data_equivalence(a[4]["final_obs"], b[4]["final_obs"], exact=True)
            assert np.array_equal(a[4]["_final_obs"], a[2] | a[3])
        ends["terminated"] += a[2].sum()
        ends["truncated"] += a[3].sum()
        ends["both"] += (a[2] & a[3]).sum()
    assert ends["terminated"] > 0 and ends["truncated"] > 0  # both kinds of end were met
    assert (ends["both"] > 0) == fall_at_the_limit
    # an unseeded reset continues each env's stream (seeded 5 + i above) in both alike
    assert data_equivalence(ours.reset(), sync.reset(), exact=True)
    seeds = [7, None, 9]
    assert data_equivalence(ours.reset(seed=seeds), sync.reset(seed=seeds), exact=True)


def test_a_finished_env_starts_its_next_episode_in_the_same_step():
    envs = gym.make_vec("plaid/Biped2D-Flat-v0", num_envs=2,
                        vectorization_mode="vector_entry_point", max_episode_steps=3)
    obs, _ = envs.reset(seed=1)
    hold = envs.unwrapped.vec.targets
    for _ in range(2):
        obs, _, term, trunc, info = envs.step(hold)
        assert not (term | trunc).any() and "final_obs" not in info
    new, _, term, trunc, info = envs.step(hold)
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all() and info["_final_info"].all()
    assert "x" not in info  # every env finished: no episode goes on
    assert (info["final_info"]["x"] > 0).all()  # the finished episodes' positions
    for i in range(2):  # the new episode's first observation, the old one's last
        assert not np.array_equal(new[i], info["final_obs"][i])
    assert np.array_equal(envs.unwrapped.vec.steps, [0, 0])


def test_bad_options_of_the_batched_env_are_refused_clearly():
    eid = "plaid/Biped2D-Flat-v0"
    cases = [({"render_mode": "rgb_array"}, "does not render"),
             ({"max_episode_steps": 0}, "max_episode_steps must be a positive whole"),
             ({"action_mode": "delta"}, "action_mode must be"),
             ({"featurez": ("character",)}, "unknown option")]
    for kw, message in cases:
        with pytest.raises(ConfigError, match=message):
            gym.make_vec(eid, num_envs=2, vectorization_mode="vector_entry_point", **kw)
    envs = gym.make_vec(eid, num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(ConfigError, match="reset_mask"):
        envs.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(ConfigError, match="3 seeds for 2 envs"):
        envs.reset(seed=[1, 2, 3])
