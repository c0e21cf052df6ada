"""docs/ARCHITECTURE.md's checklist "Add a terrain", followed from a test: a toy terrain
kind (sinusoidal bumps) is registered from here, without editing src/, and the biped walks
on it through the same code paths as a built-in terrain: parameters validated, a course
generated, a batched env and a Gymnasium env built, reset and stepped, the terrain
features observed, a policy trained and evaluated on it. The registration is undone after
each test (monkeypatch)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from pydantic import BaseModel, ConfigDict, Field

from plaid_cli.errors import ConfigError
from plaid_cli.sim import biped, observations, terrain
from plaid_cli.sim.env import BipedEnv
from plaid_cli.sim.tasks import TaskSpec, env_id, get_task
from plaid_cli.sim.vec import VecBiped

KIND = "bumps"


# -- step 1: the parameter model ---------------------------------------------------------
class BumpsParams(BaseModel):
    """Smooth bumps: ground height ``amplitude * (1 - cos(2 pi u / wavelength)) / 2`` at
    distance ``u`` past the start zone."""

    model_config = ConfigDict(extra="forbid")
    amplitude: float = Field(0.05, ge=0.0, le=0.5, description="m, bump height")
    wavelength: float = Field(2.0, gt=0.2, le=20.0, description="m, bump to bump")


# -- step 2: the generator: heights over local distances u, and the height at `length` ----
def local_bumps(u: np.ndarray, length: float, p: BumpsParams, rng: np.random.Generator):
    def h(x):
        return p.amplitude * (1 - np.cos(2 * math.pi * np.asarray(x) / p.wavelength)) / 2

    return h(u), float(h(length))


# -- step 3: register both (and the words plaid env list prints) --------------------------
@pytest.fixture
def bumps():
    terrain.register(KIND, BumpsParams, local_bumps, layout="smooth bumps, 5 cm high, 2 m apart",
                     summary="bumps 5 cm, every 2 m")
    # step 4: a task on it (a TaskSpec; BUILTIN_TASKS would make it a built-in task)
    yield TaskSpec(name="bumpy", terrain=KIND)
    terrain.unregister(KIND)
    assert KIND not in terrain.TERRAINS


def test_registration_refuses_to_replace_a_kind(bumps):
    with pytest.raises(ConfigError, match="already registered"):
        terrain.register("steps", BumpsParams, local_bumps, "x", "x")
    with pytest.raises(ConfigError, match="built in"):
        terrain.unregister("gaps")
    assert terrain.TERRAINS["steps"] is not BumpsParams


def test_parameters_are_validated_like_a_builtin_terrains(bumps):
    assert terrain.make_params(KIND, {"amplitude": 0.1}).amplitude == 0.1
    with pytest.raises(ConfigError, match="unknown parameter 'height'.*amplitude"):
        terrain.make_params(KIND, {"height": 0.1})
    with pytest.raises(ConfigError, match="'amplitude'"):
        terrain.make_params(KIND, {"amplitude": 2.0})
    assert terrain.describe(KIND).startswith("smooth bumps")
    spec = get_task(bumps)
    assert spec.terrain_params() == BumpsParams()


def test_the_course_is_flat_then_bumps(bumps):
    ter = terrain.generate(KIND, None, np.random.default_rng(0))
    start = terrain.GRID <= terrain.START_FLAT
    assert np.all(ter.heights[start] == 0)
    u = terrain.GRID[~start] - terrain.START_FLAT
    assert np.allclose(ter.heights[~start], local_bumps(u, 1.0, BumpsParams(), None)[0])
    assert ter.heights.max() == pytest.approx(0.05, abs=1e-6)
    data, _ = ter.hfield()  # fits the MuJoCo heightfield
    assert data.shape == (terrain.NROW * terrain.NCOL,)


def test_the_batched_env_walks_on_it_and_sees_it(bumps):
    vec = VecBiped(2, [bumps, "flat"], seed=0)
    obs = vec.reset_all()
    assert obs.shape == (2, observations.OBS_DIM) and np.isfinite(obs).all()
    assert vec.heights[0].max() == pytest.approx(0.05, abs=1e-6)
    assert not vec.heights[1].any()
    pose = np.tile((biped.JOINT_LOW + biped.JOINT_HIGH) / 2, (2, 1))
    for _ in range(10):
        r = vec.step(pose)
        assert np.isfinite(r.obs).all() and np.isfinite(r.reward).all()
    # the terrain features are this course's heights ahead, relative to the ground below
    seen = r.obs[0, observations.N_CHARACTER:]  # the terrain group follows the character's
    want = terrain.Terrain(KIND, vec.heights[0]).features(vec.root_x[:1])[0]
    assert seen.shape == (50,) and np.allclose(seen, want, atol=1e-6)
    assert np.ptp(seen) > 0.01  # it sees bumps


def test_a_gymnasium_id_for_it(bumps):
    eid = env_id(KIND)
    assert eid == "plaid/Biped2D-Bumps-v0"
    gym.register(id=eid, entry_point=BipedEnv, kwargs={"task": bumps})
    try:
        env = gym.make(eid, features=("character", "terrain"))
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        for _ in range(5):
            obs, reward, term, trunc, info = env.step(env.action_space.sample())
            assert np.isfinite(obs).all() and 0.0 <= reward <= 1.0
        env.close()
    finally:
        del gym.registry[eid]


def test_a_policy_trains_on_it_and_is_evaluated_on_it(bumps, tmp_path):
    from plaid_cli.learn.train import TrainConfig, train
    from plaid_cli.policy import artifact

    out = tmp_path / "bumpy.pt"
    m = train(TrainConfig(out=out, tasks=[bumps], samples=256, eval_episodes=1,
                          eval_seconds=0.5,
                          settings={"num_envs": 4, "horizon": 32, "minibatch": 64}))
    assert m["tasks"] == ["bumpy"] and m["samples"] == 256
    assert m["evaluation"]["bumpy"]["episodes"] == 1
    assert artifact.read_manifest(out)["sha256"] == m["sha256"]
