"""The Gymnasium env: the same trajectories as the batched env, the env checker, blind
features, residual actions and bad input (the batched env itself: test_vec_env.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import plaid_cli.sim  # noqa: F401  (registers env ids)
from plaid_cli.errors import ConfigError, SimulationError
from plaid_cli.sim import actions, biped, observations as obs_mod
from plaid_cli.sim.rewards import PRESETS, RewardConfig
from plaid_cli.sim.tasks import BUILTIN_TASKS, env_id
from plaid_cli.sim.vec import VecBiped
from test_vec_env import random_actions


def test_every_builtin_task_has_a_registered_id():
    for name, spec in BUILTIN_TASKS.items():
        env = gym.make(env_id(spec.terrain))
        assert env.unwrapped.task.name == name


@pytest.mark.parametrize("task", ["flat", "gaps"])
def test_batched_env_matches_the_gymnasium_env(task):
    n, seed = 3, 11
    vec = VecBiped(n, task, seed=seed, autoreset=False)
    rng = np.random.default_rng(7)
    actions = [random_actions(rng, n) * 0.5 + 0.25 for _ in range(15)]
    vec_obs = [vec.reset_all(seed=seed)] + [vec.step(a).obs for a in actions]
    for i in range(n):
        env = gym.make(env_id(task), features=("character", "terrain"))
        o, _ = env.reset(seed=seed + i)
        single = [o]
        for a in actions:
            o, *_ = env.step(a[i])
            single.append(o)
        assert np.array_equal(np.stack(single), np.stack(vec_obs)[:, i])


def test_gymnasium_env_checker_and_blind_features():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("plaid/Biped2D-Steps-v0", features=("character",))
    assert env.observation_space.shape == (obs_mod.N_CHARACTER,)
    check_env(env.unwrapped, skip_render_check=True)
    o, _ = env.reset(seed=0)
    o2, r, term, trunc, info = env.step(env.action_space.sample())
    assert o2.shape == (obs_mod.N_CHARACTER,) and 0 <= r <= 1
    assert set(info["reward_terms"]) == set(PRESETS["paper"])


def test_bad_input_gets_clear_errors():
    with pytest.raises(ConfigError, match="width_min"):
        gym.make(env_id("gaps"), terrain_params={"width_min": -1.0})
    with pytest.raises(ConfigError, match="feature group"):
        gym.make(env_id("flat"), features=("character", "lidar"))


def test_info_reports_the_position_and_the_reward_terms():
    env = gym.make(env_id("flat"), features=("character",)).unwrapped
    env.reset(seed=0)
    _, r, _, _, info = env.step(env.targets)
    assert 0 < info["x"] < 0.1  # one 1/30 s step forward at about 1 m/s
    w = RewardConfig().resolved_weights()  # the paper preset, the default
    assert r == pytest.approx(sum(w[k] * info["reward_terms"][k] for k in w))


# ------------------------------------------------------------------ residual actions
def residual_env(task="flat", features=("character",), **kw):
    return gym.make(env_id(task), features=features, action_mode="residual", **kw)


def test_residual_env_spaces_and_bounds():
    env = residual_env("slopes", features=("character", "terrain"))
    box = env.action_space
    assert box.shape == (11,) and box.dtype == np.float32
    assert (box.low == -1).all() and (box.high == 1).all()
    assert env.observation_space.shape == (obs_mod.OBS_DIM,)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=3)
    episodes = 0
    for _ in range(120):
        # beyond the box on purpose: targets are clipped to the joint limits, not refused
        a = 1.5 * env.action_space.sample()
        obs, r, term, trunc, _ = env.step(a)
        assert env.observation_space.contains(obs) and 0 <= r <= 1
        ctrl = env.unwrapped.targets
        assert (ctrl >= biped.JOINT_LOW).all() and (ctrl <= biped.JOINT_HIGH).all()
        if term or trunc:
            episodes += 1
            obs, _ = env.reset()
    assert episodes > 0  # random offsets of up to 1.5 half ranges make it fall


def test_residual_env_is_deterministic_per_seed_and_differs_from_absolute():
    def run(seed, mode="residual"):
        env = gym.make(env_id("steps"), features=("character",), action_mode=mode)
        rng = np.random.default_rng(5)
        o, _ = env.reset(seed=seed)
        trace = [o]
        for _ in range(20):
            a = rng.uniform(-0.2, 0.2, 11)
            if mode == "absolute":
                a = actions.JOINT_MID + actions.JOINT_HALF * a
            trace.append(env.step(a)[0])
        return np.stack(trace)

    a, b, c = run(4), run(4), run(5)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # the same numbers as absolute normalised targets (no prior): another trajectory
    assert not np.array_equal(a, run(4, "absolute"))


@pytest.mark.parametrize("features", [("character",), ("character", "terrain")])
def test_residual_env_passes_the_gymnasium_env_checker(features):
    from gymnasium.utils.env_checker import check_env

    check_env(residual_env("gaps", features=features).unwrapped, skip_render_check=True)


def _zero_net_policy(features):
    import torch

    from plaid_cli.policy.networks import ActorCritic, NetworkSpec

    torch.manual_seed(0)
    ac = ActorCritic(NetworkSpec(features=features))
    with torch.no_grad():
        ac.actor.out.weight.zero_()
        ac.actor.out.bias.zero_()
    return ac


def test_residual_zero_action_applies_exactly_the_targets_of_a_zero_network_policy():
    ac = _zero_net_policy(("character",))
    env = residual_env("flat")
    env.reset(seed=2)
    u = env.unwrapped
    seen = []
    for _ in range(90):  # several episodes: the clip alone falls within about a second
        expected = np.clip(ac.act(u.full_obs[None])[0], biped.JOINT_LOW, biped.JOINT_HIGH)
        _, _, term, trunc, _ = env.step(np.zeros(11, dtype=np.float32))
        assert np.array_equal(u.targets, expected)
        seen.append(expected)
        if term or trunc:
            env.reset()
    seen = np.array(seen)
    # the targets follow the clip's phase (not a constant pose, not the joints' mid range)
    assert np.ptp(seen, axis=0).max() > 0.5
    assert not np.allclose(seen, actions.JOINT_MID)


def test_residual_action_is_what_the_actor_network_adds_to_the_prior():
    import torch

    torch.manual_seed(1)
    from plaid_cli.policy.networks import ActorCritic, NetworkSpec

    ac = ActorCritic(NetworkSpec(features=("character", "terrain")))
    with torch.no_grad():
        ac.actor.out.weight.mul_(100.0)  # undo the small init: offsets of a few hundredths
    env = residual_env("incline", features=("character", "terrain"))
    env.reset(seed=0)
    u = env.unwrapped
    for _ in range(30):
        o = torch.as_tensor(u.full_obs[None])
        with torch.no_grad():
            net = ac.actor(*ac._inputs(o))[0].numpy()
        assert np.abs(net).max() > 0.01  # not the zero-action case again
        expected = np.clip(ac.act(u.full_obs[None])[0], biped.JOINT_LOW, biped.JOINT_HIGH)
        _, _, term, trunc, _ = env.step(net)
        assert np.array_equal(u.targets, expected)
        if term or trunc:
            env.reset()


def test_residual_scale_multiplies_the_offset():
    a = np.random.default_rng(0).uniform(-1, 1, (10, 11)).astype(np.float32)

    def targets(scale, action):
        env = residual_env("flat", residual_scale=scale)
        env.reset(seed=1)
        out = []
        for x in action:
            env.step(x)
            out.append(env.unwrapped.targets)
        return np.array(out)

    assert np.array_equal(targets(0.5, a), targets(1.0, a * 0.5))
    assert not np.array_equal(targets(0.5, a), targets(1.0, a))


def test_residual_env_bad_input_gets_clear_errors():
    with pytest.raises(ConfigError, match="action_mode must be 'absolute'.*'residual'.*'delta'"):
        gym.make(env_id("flat"), action_mode="delta")
    for bad in (0, -1.0, float("nan"), float("inf"), "0.5", True):
        with pytest.raises(ConfigError, match="residual_scale must be a positive number"):
            residual_env(residual_scale=bad)
    with pytest.raises(ConfigError, match="residual_scale applies to action_mode='residual'"):
        gym.make(env_id("flat"), residual_scale=0.5)
    env = residual_env().unwrapped
    env.reset(seed=0)
    with pytest.raises(SimulationError, match=r"shape \(3,\).*\(11,\).*residual"):
        env.step(np.zeros(3))
    bad = np.zeros(11)
    bad[4] = np.nan
    with pytest.raises(SimulationError, match="NaN"):
        env.step(bad)
