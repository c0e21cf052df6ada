"""The batched env over every terrain: determinism, stability, episode ends (falls,
time limits), the initial state, body velocities, the state accessors and bad input."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from plaid_cli.errors import SimulationError
from plaid_cli.sim import biped, observations as obs_mod
from plaid_cli.sim.tasks import BUILTIN_TASKS
from plaid_cli.sim.vec import VecBiped

TASKS = list(BUILTIN_TASKS)


def random_actions(rng, n):
    return rng.uniform(biped.JOINT_LOW, biped.JOINT_HIGH, size=(n, len(biped.JOINTS)))


def limp_env(max_steps: int = 256) -> VecBiped:
    """One unactuated biped on flat ground (no PD torques): it falls within 3 s."""
    env = VecBiped(1, "flat", seed=0, max_steps=max_steps, autoreset=False)
    m = env.models[0]
    m.actuator_gainprm[:, 0] = 0.0
    m.actuator_biasprm[:, :3] = 0.0
    env.reset_all()
    return env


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


def _first_fall(env: VecBiped, limit: int = 150) -> int:
    """Steps until env 0 (stepped with zero targets) terminates."""
    for step in range(1, limit + 1):
        r = env.step(np.zeros((1, 11)))
        if r.terminated[0]:
            assert r.fall[0] and not r.unstable[0] and not r.truncated[0]
            return step
    raise AssertionError(f"no fall within {limit} steps")


def test_unactuated_biped_falls_and_the_episode_ends():
    env = limp_env()
    step = _first_fall(env)
    assert step < 90  # a limp 49 kg body hits the ground within 3 s
    assert env.steps[0] == step


def test_time_limit_truncates_an_episode_that_did_not_fall():
    env = VecBiped(1, "flat", seed=0, max_steps=5, autoreset=False)
    hold = env.targets  # the clip's initial pose: it stands for a sixth of a second
    for k in range(1, 6):
        r = env.step(hold)
        assert not r.terminated[0], "it fell: this test needs an episode that does not"
        assert r.truncated[0] == (k == 5) and r.done[0] == (k == 5)
    assert env.steps[0] == 5
    assert [(e["length"], e["fall"]) for e in r.episodes] == [(5, False)]


def test_a_fall_on_the_last_step_is_a_termination_not_a_truncation():
    step = _first_fall(limp_env())
    env = limp_env(max_steps=step)
    for _ in range(step - 1):
        r = env.step(np.zeros((1, 11)))
        assert not r.done[0]
    r = env.step(np.zeros((1, 11)))
    assert r.terminated[0] and r.fall[0] and not r.truncated[0]
    assert r.episodes[0]["fall"] and r.episodes[0]["length"] == step


def test_autoreset_starts_a_new_episode_and_keeps_the_final_observation():
    env = VecBiped(2, "flat", seed=0, max_steps=3)
    for _ in range(3):
        r = env.step(env.targets)
    assert r.truncated.all() and r.final_obs is not None
    assert (env.steps == 0).all() and (env.root_x == 0).all()
    assert not np.array_equal(r.obs, r.final_obs)
    assert np.array_equal(r.obs, env.observe())


def test_initial_state_comes_from_the_clip():
    env = VecBiped(3, "flat", seed=4)
    s = env.clip.sample(env.clip_t0)
    assert np.allclose(env.joint_angles, s.joints)
    assert np.allclose(env.root_z, s.root_z - biped.PELVIS_Z0) and (env.root_x == 0).all()
    assert np.allclose(env.root_vx, s.root_vx)
    assert len(set(np.round(env.clip_t0, 6))) == 3  # random phases
    # feet on the ground: nothing penetrates by more than a few millimetres
    for i in range(3):
        d = env.batch.get_data(i)
        mujoco.mj_forward(env.models[i], d)
        assert all(d.contact[k].dist > -0.005 for k in range(d.ncon))


def test_state_accessors_are_copies_of_the_simulation_state():
    env = VecBiped(2, "incline", seed=1)
    rng = np.random.default_rng(2)
    for _ in range(10):
        env.step(random_actions(rng, 2) * 0.2 + 0.1)
    for i in range(2):
        d = env.batch.get_data(i)
        assert env.root_x[i] == d.qpos[env.ids.root_x] != 0
        assert env.root_z[i] == d.qpos[env.ids.root_z]
        assert env.root_vx[i] == d.qvel[env.ids.root_vx]
        assert np.array_equal(env.joint_angles[i], d.qpos[env.ids.joint_qpos])
        assert np.array_equal(env.targets[i], d.ctrl)
    x = env.root_x
    x[:] = 99.0  # a copy: writing to it changes nothing
    assert not (env.root_x == 99.0).any()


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


def test_bad_input_gets_clear_errors():
    from plaid_cli.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown task 'gapz'.*gaps"):
        VecBiped(1, "gapz")
    env = VecBiped(2, "flat")
    with pytest.raises(SimulationError, match=r"shape \(3,\).*\(2, 11\)"):
        env.step(np.zeros(3))
    bad = np.zeros((2, 11))
    bad[1, 4] = np.nan
    with pytest.raises(SimulationError, match="NaN"):
        env.step(bad)
    with pytest.raises(SimulationError, match="num_envs"):
        VecBiped(0)


@pytest.mark.parametrize("task", ["flat", "gaps"])
def test_every_reset_leaves_the_new_terrain_in_the_model(task, monkeypatch):
    from plaid_cli.sim import terrain as terrain_mod

    applied = []
    apply = terrain_mod.Terrain.apply
    monkeypatch.setattr(terrain_mod.Terrain, "apply",
                        lambda self, model: (applied.append(self), apply(self, model)))
    env = VecBiped(2, task, seed=3)
    model = env.models[0]
    hid = model.hfield("terrain").id
    adr = int(model.hfield_adr[hid])
    for _ in range(4):
        env._reset(np.array([0]))
        data, geom_z = env.terrains[0].hfield()
        assert np.array_equal(model.hfield_data[adr:adr + data.size], data)
        assert model.geom_pos[model.geom("terrain").id, 2] == geom_z
    # flat ground is written once; random gaps at every reset
    assert len(applied) == (2 if task == "flat" else 2 + 4)


def test_index_runs_become_slices_and_blocks_index_both_ways():
    from plaid_cli.sim.vec import _cells, _span

    assert _span(np.array([3, 4, 5])) == slice(3, 6)
    for scattered in ([2, 4], [5, 4, 3], []):
        np.testing.assert_array_equal(_span(np.array(scattered, dtype=int)), scattered)
    a, b = np.zeros((4, 6)), np.zeros((4, 6))
    rows = np.array([0, 2])
    a[_cells(rows, _span(np.array([1, 2, 3])))] = [[1, 2, 3], [4, 5, 6]]
    b[_cells(rows, np.array([1, 2, 3]))] = [[1, 2, 3], [4, 5, 6]]
    np.testing.assert_array_equal(a, b)
    assert a[2, 3] == 6 and a[1].sum() == 0
