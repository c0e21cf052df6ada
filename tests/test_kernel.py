"""The compiled step (sim/kernel.py) against its numpy reference: the same observations,
reward terms, rewards, episode ends, episode records and resets, bit for bit, over every
terrain and both reward presets; the arithmetic claims it rests on; how the
implementation is chosen; its cache directory where the package is read-only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plaid_cli.errors import ConfigError, SimulationError
from plaid_cli.sim import biped, kernel as K, rewards
from plaid_cli.sim.tasks import BUILTIN_TASKS
from plaid_cli.sim.vec import KERNEL_ENV, VecBiped

TASKS = list(BUILTIN_TASKS)


def pair(n: int, task: str, preset: str, **kw) -> tuple[VecBiped, VecBiped]:
    cfg = rewards.RewardConfig(preset=preset)
    return tuple(VecBiped(n, task, reward=cfg, kernel=k, **kw) for k in ("numpy", "compiled"))


def assert_same_step(a, b) -> None:
    for f in ("obs", "reward", "terminated", "truncated", "fall", "unstable"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), f
    assert list(a.terms) == list(b.terms)
    for k in a.terms:
        assert np.array_equal(a.terms[k], b.terms[k], equal_nan=True), k
    assert a.episodes == b.episodes
    assert (a.final_obs is None) == (b.final_obs is None)
    if a.final_obs is not None:
        assert np.array_equal(a.final_obs, b.final_obs)


@pytest.mark.parametrize("preset", ["paper", "terrainrl"])
@pytest.mark.parametrize("task", TASKS)
def test_compiled_step_is_the_numpy_step_bit_for_bit(task, preset):
    """Random PD targets (float64 and, as a policy hands them, float32) through falls,
    time limits (max_steps 20) and auto-resets onto new terrains."""
    ref, fast = pair(6, task, preset, seed=11, max_steps=20)
    assert np.array_equal(ref.observe(), fast.observe())
    rng = np.random.default_rng(7)
    mid, half = (ref.action_low + ref.action_high) / 2, (ref.action_high - ref.action_low) / 2
    ends = {"terminated": 0, "truncated": 0}
    for t in range(80):
        a = mid + half * np.tanh(1.5 * rng.standard_normal((6, 11)))
        if t % 2:
            a = a.astype(np.float32)
        ra, rb = ref.step(a), fast.step(a)
        assert_same_step(ra, rb)
        ends["terminated"] += int(ra.terminated.sum())
        ends["truncated"] += int(ra.truncated.sum())
        assert np.array_equal(ref.batch.bind("qpos"), fast.batch.bind("qpos"))
        assert np.array_equal(ref.steps, fast.steps)
        assert np.array_equal(ref.ep_return, fast.ep_return)
    assert np.array_equal(ref.heights, fast.heights)
    # both kinds of episode end happened, so both were compared
    assert ends["terminated"] > 0 and ends["truncated"] > 0, ends
    assert set(ra.terms) == set(rewards.PRESETS[preset])


@pytest.mark.parametrize("preset", ["paper", "terrainrl"])
def test_broken_states_are_handled_alike(preset):
    """NaN and runaway states (the observation's NaN and inf handling, the unstable
    flag) and a failed physics step, fed straight to the step after the physics."""
    envs = pair(4, "steps", preset, seed=2)
    for env in envs:
        q, v = env.batch.bind("qpos"), env.batch.bind("qvel")
        q[1, env.ids.joint_qpos[3]] = np.nan
        v[2, env.ids.root_vx] = 1e300  # past MAX_QVEL
        v[0, env.ids.joint_dof[0]] = np.inf
    failed = np.array([False, False, False, True])
    ra, rb = (env._finish(failed.copy()) for env in envs)
    assert_same_step(ra, rb)
    assert ra.unstable.all() and ra.terminated.all() and not ra.reward.any()
    assert np.isfinite(rb.final_obs).all()


def test_observe_takes_rows_as_numpy_indexing_does():
    ref, fast = pair(5, "gaps", "paper", seed=4)
    for rows in (None, [3, 1], np.array([4]), slice(1, 4), [-1], np.array([True, False] * 2 + [True])):
        assert np.array_equal(ref.observe(rows), fast.observe(rows)), rows
    with pytest.raises(IndexError):
        fast.observe([5])


def test_gym_env_matches_env_zero_of_a_compiled_batch():
    """The Gymnasium env (one simulation, no auto-reset) on the default (compiled) path
    has the rewards of env 0 of a batch, now that the reward's weighted sums do not go
    through a BLAS product whose order depends on the batch size."""
    from plaid_cli.sim.env import BipedEnv

    single = BipedEnv("flat", features=("character", "terrain"))
    single.reset(seed=0)
    vec = VecBiped(3, "flat", seed=0, autoreset=False)
    assert single._vec.kernel == vec.kernel == "compiled"
    rng = np.random.default_rng(1)
    for _ in range(15):
        a = rng.uniform(biped.JOINT_LOW, biped.JOINT_HIGH, size=(3, 11))
        o, r, term, trunc, info = single.step(a[0])
        rv = vec.step(a)
        assert np.array_equal(o, rv.obs[0]) and r == rv.reward[0]
        assert info["reward_terms"] == {k: float(x[0]) for k, x in rv.terms.items()}
        if term or trunc:
            break


def test_bad_actions_get_the_same_errors_on_both_paths():
    for env in pair(2, "flat", "paper"):
        with pytest.raises(SimulationError, match=r"shape \(3,\).*\(2, 11\)"):
            env.step(np.zeros(3))
        bad = np.zeros((2, 11), dtype=np.float32)
        bad[1, 4] = np.nan
        with pytest.raises(SimulationError, match=r"NaN or inf \(env rows \[1\]\)"):
            env.step(bad)
        before = env.targets
        with pytest.raises(SimulationError):
            env.step(np.full((2, 11), np.inf))
        assert np.array_equal(env.targets, before)  # nothing applied
        env.step([[0.0] * 11] * 2)  # lists still work


def test_the_implementation_is_chosen_by_argument_then_environment(monkeypatch):
    monkeypatch.delenv(KERNEL_ENV, raising=False)
    assert VecBiped(1).kernel == "compiled"
    monkeypatch.setenv(KERNEL_ENV, "numpy")
    assert VecBiped(1).kernel == "numpy" and VecBiped(1)._k is None
    assert VecBiped(1, kernel="compiled").kernel == "compiled"
    monkeypatch.setenv(KERNEL_ENV, "fortran")
    with pytest.raises(ConfigError, match=r"\$PLAID_STEP_KERNEL = 'fortran'.*'numpy'"):
        VecBiped(1)
    with pytest.raises(ConfigError, match=r"kernel = 'cuda'"):
        VecBiped(1, kernel="cuda")


@pytest.mark.parametrize("n", [1, 2, 7, 8, 9, 11, 12, 15, 16, 17, 40, 128])
def test_pairwise_is_the_order_of_numpys_add_reduce(n):
    """The kernel's sums: numpy's pairwise order along a contiguous axis (a sequential
    sum differs from it in the last bit for most of these rows)."""
    rng = np.random.default_rng(n)
    a = rng.standard_normal((400, n)) ** 2 * rng.uniform(0, 3, n)
    expect = np.add.reduce(a, axis=1)
    got = np.array([K._pairwise(row, n) for row in a])
    assert np.array_equal(got, expect)
    if n >= 9:
        sequential = np.array([sum(row.tolist()) for row in a])
        assert not np.array_equal(sequential, expect)


def test_mod1_is_numpys_remainder():
    x = np.concatenate([np.random.default_rng(0).uniform(-40, 40, 5000),
                        [0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 3.0, -2.5]])
    got = np.array([K._mod1(v) for v in x])
    assert np.array_equal(got, np.mod(x, 1.0))
    assert np.array_equal(np.signbit(got), np.signbit(np.mod(x, 1.0)))


def test_libm_functions_are_numpys_here():
    """exp, sin and cos in the kernel are the C library's; numpy's float64 loops give the
    same bits on this machine. (A numpy build with its own vectorised float64 exp or sin,
    on AVX-512 say, could differ in the last place; then this test names it.)"""
    import numba

    @numba.njit
    def f(x, out):
        for i in range(x.shape[0]):
            out[0, i], out[1, i], out[2, i] = math.exp(-x[i]), math.sin(x[i]), math.cos(x[i])

    x = np.random.default_rng(3).uniform(0, 30, 20000)
    out = np.empty((3, x.size))
    f(x, out)
    assert np.array_equal(out[0], np.exp(-x))
    assert np.array_equal(out[1], np.sin(x)) and np.array_equal(out[2], np.cos(x))


def test_cache_goes_to_a_temporary_directory_when_nothing_else_is_writable(monkeypatch):
    import numba

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)
    monkeypatch.setattr(K.os, "access", lambda path, mode: False)
    K._cache_dir()
    assert "plaid-numba-" in numba.config.CACHE_DIR
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/somewhere")
    K._cache_dir()  # the user's choice stands
    assert numba.config.CACHE_DIR == ""
