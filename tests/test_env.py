"""Contract tests of the simulator over every terrain: model, determinism, observations,
stability, torque limits, falls, terrain features, reward terms, residual actions and bad
input."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import plaid_cli.sim  # noqa: F401  (registers env ids)
from plaid_cli.errors import ConfigError, SimulationError
from plaid_cli.sim import actions, biped, observations as obs_mod, terrain as terrain_mod
from plaid_cli.sim.rewards import PRESETS, RewardConfig
from plaid_cli.sim.tasks import BUILTIN_TASKS, env_id
from plaid_cli.sim.vec import VecBiped

TASKS = list(BUILTIN_TASKS)


def random_actions(rng, n):
    return rng.uniform(biped.JOINT_LOW, biped.JOINT_HIGH, size=(n, len(biped.JOINTS)))


def test_model_elements_are_named_and_match_the_table():
    m = biped.load_model()
    assert m.nbody == 13 and m.nu == 11 and m.nq == 14
    for name in biped.BODIES:
        assert m.body(name).id > 0
    ids = biped.Ids(m)
    assert np.allclose(m.actuator_gainprm[ids.actuator, 0], biped.KP)
    assert np.allclose(-m.actuator_biasprm[ids.actuator, 2], biped.KD)
    assert np.allclose(m.actuator_forcerange[ids.actuator, 1], biped.TORQUE_LIMIT)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert abs(m.opt.timestep * biped.PHYSICS_HZ - 1) < 1e-9
    assert abs(m.body_subtreemass[m.body("torso").id] - 49.0) < 1e-9  # code's 49 kg
    for g in range(m.ngeom):
        assert m.geom(g).name, f"geom {g} has no name"


@pytest.mark.parametrize("task", TASKS)
def test_reset_and_step_are_deterministic_per_seed(task):
    def run(seed):
        env = VecBiped(2, task, seed=seed)
        rng = np.random.default_rng(123)
        trace = [env.observe()]
        for _ in range(20):
            trace.append(env.step(random_actions(rng, 2)).obs)
        return np.stack(trace), env.heights.copy()

    a, ha = run(5)
    b, hb = run(5)
    c, _ = run(6)
    assert np.array_equal(a, b) and np.array_equal(ha, hb)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("task", TASKS)
def test_long_random_rollouts_stay_finite_and_in_bounds(task):
    env = VecBiped(4, task, seed=1)
    rng = np.random.default_rng(0)
    obs = env.reset_all()
    assert obs.shape == (4, obs_mod.OBS_DIM) and obs.dtype == np.float32
    episodes = 0
    for _ in range(300):
        r = env.step(random_actions(rng, 4))
        for arr in (r.obs, r.reward, *r.terms.values()):
            assert np.isfinite(arr).all()
        assert (r.obs >= obs_mod.LOW - 1e-6).all() and (r.obs <= obs_mod.HIGH + 1e-6).all()
        assert ((r.reward >= 0) & (r.reward <= 1 + 1e-9)).all()
        assert not r.unstable.any()
        episodes += len(r.episodes)
    assert episodes > 0  # random PD targets make it fall, and it is reset


def test_torque_never_exceeds_its_limit_at_any_substep():
    m = biped.load_model()
    terrain_mod.generate("steps", None, np.random.default_rng(0)).apply(m)
    d = mujoco.MjData(m)
    ids = biped.Ids(m)
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(0)
    peak = np.zeros(len(biped.JOINTS))
    for _ in range(60):
        # bang-bang targets at the joint limits ask for far more than the limits
        d.ctrl[ids.actuator] = np.where(rng.random(11) < 0.5, biped.JOINT_LOW, biped.JOINT_HIGH)
        for _ in range(biped.SUBSTEPS):
            mujoco.mj_step(m, d)
            f = np.abs(d.actuator_force[ids.actuator])
            assert (f <= biped.TORQUE_LIMIT + 1e-9).all()
            peak = np.maximum(peak, f)
    # the limits were actually reached (the test would pass vacuously otherwise)
    assert (peak >= biped.TORQUE_LIMIT - 1e-6).sum() >= 6


def test_unactuated_biped_falls_and_the_episode_ends():
    env = VecBiped(1, "flat", seed=0, autoreset=False)
    m = env.models[0]
    m.actuator_gainprm[:, 0] = 0.0
    m.actuator_biasprm[:, :3] = 0.0
    env.reset_all()
    for step in range(150):
        r = env.step(np.zeros((1, 11)))
        if r.terminated[0]:
            break
    assert r.terminated[0] and r.fall[0] and not r.unstable[0]
    assert r.reward[0] == 0.0
    assert step < 90  # a limp 49 kg body hits the ground within 3 s


def test_time_limit_truncates():
    env = VecBiped(1, "flat", seed=0, max_steps=5, autoreset=False)
    env.reset_all()
    hold = np.clip(env._ctrl.copy(), biped.JOINT_LOW, biped.JOINT_HIGH)
    for _ in range(5):
        r = env.step(hold)
    assert r.truncated[0] or r.terminated[0]
    if not r.terminated[0]:
        assert r.truncated[0] and env.steps[0] == 5


def test_initial_state_comes_from_the_clip():
    env = VecBiped(3, "flat", seed=4)
    q = env._qpos
    s = env.clip.sample(env.clip_t0)
    assert np.allclose(q[:, env.ids.joint_qpos], s.joints)
    assert len(set(np.round(env.clip_t0, 6))) == 3  # random phases
    # feet on the ground: nothing penetrates by more than a few millimetres
    for i in range(3):
        d = env.batch.get_data(i)
        mujoco.mj_forward(env.models[i], d)
        assert all(d.contact[k].dist > -0.005 for k in range(d.ncon))


def test_body_velocities_match_mujoco():
    env = VecBiped(1, "flat", seed=2)
    rng = np.random.default_rng(1)
    for _ in range(5):
        env.step(random_actions(rng, 1) * 0.3)
    ours = env._body_velocities()[0]
    d = env.batch.get_data(0)
    m = env.models[0]
    mujoco.mj_forward(m, d)
    res = np.zeros(6)
    for k, b in enumerate(env.ids.body):
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, int(b), res, 0)
        assert np.allclose(ours[k], res[[3, 5]], atol=1e-6)
        assert abs(res[4]) < 1e-9  # planar: no lateral velocity


def test_terrain_features_on_a_hand_made_layout():
    env = VecBiped(1, "flat", seed=0)
    # a 0.3 m step up at x = 1.0 and a 0.5 m deep pit from 2.0 to 2.5
    h = np.zeros(terrain_mod.NCOL)
    g = terrain_mod.GRID
    h[g >= 1.0] = 0.3
    h[(g >= 2.0) & (g < 2.5)] = -0.5
    env.heights[0] = h
    obs = env.observe()[0]
    feat = obs[obs_mod.group_slices()["terrain"]]
    xs = env._qpos[0, 0] + obs_mod.TERRAIN_OFFSETS
    expected = np.interp(xs, g, h) - np.interp(env._qpos[0, 0], g, h)
    assert np.allclose(feat, expected, atol=1e-6)
    # by hand: 0.5 m behind to 3 m ahead, so the last samples see the pit edge then 0.3
    assert feat[0] == pytest.approx(0.0, abs=1e-6)
    assert feat[-1] == pytest.approx(0.3, abs=1e-6)
    assert feat.min() == pytest.approx(-0.5, abs=1e-6)
    assert obs[0] == pytest.approx(env._qpos[0, 1] + biped.PELVIS_Z0, abs=1e-5)


@pytest.mark.parametrize("preset", list(PRESETS))
def test_reward_total_is_the_weighted_sum_of_its_terms(preset):
    cfg = RewardConfig(preset=preset)
    env = VecBiped(4, "slopes", reward=cfg, seed=3)
    w = cfg.resolved_weights()
    assert abs(sum(w.values()) - 1) < 1e-12 and set(w) == set(PRESETS[preset])
    rng = np.random.default_rng(0)
    for _ in range(30):
        r = env.step(env._ctrl + 0.05 * rng.standard_normal((4, 11)))
        assert set(r.terms) == set(w)
        for t in r.terms.values():
            assert ((t >= 0) & (t <= 1)).all()
        total = sum(w[k] * r.terms[k] for k in w)
        alive = ~r.terminated
        assert np.allclose(r.reward[alive], total[alive])
        assert (r.reward[r.terminated] == 0).all()


def test_reward_weights_override():
    cfg = RewardConfig(weights={"velocity": 0.0, "pose": 1.0, "joint_velocity": 0.0, "torque": 0.0})
    env = VecBiped(2, "flat", reward=cfg, seed=0)
    r = env.step(env._ctrl.copy())
    alive = ~r.terminated
    assert np.allclose(r.reward[alive], r.terms["pose"][alive])
    with pytest.raises(ValueError):
        RewardConfig(weights={"nope": 1.0})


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
    with pytest.raises(ConfigError, match="unknown task 'gapz'.*gaps"):
        VecBiped(1, "gapz")
    with pytest.raises(ConfigError, match="width_min"):
        gym.make(env_id("gaps"), terrain_params={"width_min": -1.0})
    env = VecBiped(2, "flat")
    with pytest.raises(SimulationError, match=r"shape \(3,\).*\(2, 11\)"):
        env.step(np.zeros(3))
    bad = np.zeros((2, 11))
    bad[1, 4] = np.nan
    with pytest.raises(SimulationError, match="NaN"):
        env.step(bad)
    with pytest.raises(ConfigError, match="feature group"):
        gym.make(env_id("flat"), features=("character", "lidar"))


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
    ctrl = env.unwrapped._vec._ctrl
    episodes = 0
    for _ in range(120):
        # beyond the box on purpose: targets are clipped to the joint limits, not refused
        a = 1.5 * env.action_space.sample()
        obs, r, term, trunc, _ = env.step(a)
        assert env.observation_space.contains(obs) and 0 <= r <= 1
        assert (ctrl[0] >= biped.JOINT_LOW).all() and (ctrl[0] <= biped.JOINT_HIGH).all()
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
        expected = np.clip(ac.act(u._obs[None])[0], biped.JOINT_LOW, biped.JOINT_HIGH)
        _, _, term, trunc, _ = env.step(np.zeros(11, dtype=np.float32))
        assert np.array_equal(u._vec._ctrl[0], expected)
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
        o = torch.as_tensor(u._obs[None])
        with torch.no_grad():
            net = ac.actor(*ac._inputs(o))[0].numpy()
        assert np.abs(net).max() > 0.01  # not the zero-action case again
        expected = np.clip(ac.act(u._obs[None])[0], biped.JOINT_LOW, biped.JOINT_HIGH)
        _, _, term, trunc, _ = env.step(net)
        assert np.array_equal(u._vec._ctrl[0], expected)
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
            out.append(env.unwrapped._vec._ctrl[0].copy())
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
