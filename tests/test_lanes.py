"""Envs in lanes (``sim/lanes.py``) and the collection that drives each lane from a thread
of its own (``Rollout.collect(lanes=True)``): the same trajectories, episode records and
random streams as one batch (bit for bit, rewards to rounding); errors and interrupts in
a lane reach the caller; PPO in lanes is reproducible."""

from __future__ import annotations

import hashlib
import threading

import numpy as np
import pytest
import torch

from plaid_cli.errors import SimulationError
from plaid_cli.learn.ppo import PPO, PPOSettings
from plaid_cli.learn.rollout import Rollout
from plaid_cli.policy.networks import ActorCritic, NetworkSpec
from plaid_cli.sim import biped
from plaid_cli.sim.lanes import VecLanes, lane_rows, make_env
from plaid_cli.sim.vec import VecBiped

TASKS = ["flat", "incline", "steps", "gaps", "slopes"]


def test_lane_rows_cover_the_batch_in_even_contiguous_blocks():
    assert lane_rows(10, 3) == [slice(0, 4), slice(4, 7), slice(7, 10)]
    assert lane_rows(32, 2) == [slice(0, 16), slice(16, 32)]
    assert lane_rows(2, 5) == [slice(0, 1), slice(1, 2)]  # never an empty lane
    assert lane_rows(7, 1) == [slice(0, 7)]
    assert isinstance(make_env(4, "flat", lanes=1), VecBiped)
    assert isinstance(make_env(1, "flat", lanes=2), VecBiped)
    assert isinstance(make_env(4, "flat", lanes=2), VecLanes)


def same_episodes(a: list[dict], b: list[dict]) -> bool:
    """Equal records; returns to rounding (their rewards may differ in the last bit)."""
    strip = [{k: v for k, v in e.items() if k != "return"} for e in (*a, *b)]
    return (strip[:len(a)] == strip[len(a):]
            and np.allclose([e["return"] for e in a], [e["return"] for e in b],
                            rtol=1e-12, atol=0))


def test_lanes_step_the_same_trajectories_as_one_batch():
    """Mixed tasks, random actions that make the bipeds fall (auto-resets, new terrains),
    a time limit: observations, ends and episode records are identical, rewards equal to
    rounding (BLAS's matrix-vector products in the reward's weighted sums may group rows
    differently by batch size; the reward feeds nothing the physics sees)."""
    n, tasks = 7, [TASKS[i % len(TASKS)] for i in range(7)]
    one = VecBiped(n, tasks, seed=3, max_steps=40)
    lanes = VecLanes(n, tasks, seed=3, max_steps=40, lanes=3)
    assert [t.name for t in lanes.tasks] == tasks
    assert np.array_equal(one.observe(), lanes.observe())
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(90):
        a = rng.uniform(biped.JOINT_LOW, biped.JOINT_HIGH, size=(n, len(biped.JOINTS)))
        r1, r2 = one.step(a), lanes.step(a)
        for name in ("obs", "terminated", "truncated", "fall", "unstable"):
            assert np.array_equal(getattr(r1, name), getattr(r2, name)), name
        np.testing.assert_allclose(r1.reward, r2.reward, rtol=1e-12, atol=0)
        assert r1.terms.keys() == r2.terms.keys()
        for k in r1.terms:
            np.testing.assert_allclose(r1.terms[k], r2.terms[k], rtol=1e-12, atol=0)
        if r1.final_obs is not None:
            assert np.array_equal(r1.final_obs[r1.done], r2.final_obs[r2.done])
        # env indices of the batch, in its order
        assert same_episodes(r1.episodes, r2.episodes)
        episodes += len(r1.episodes)
    assert episodes > n  # the comparison went through resets
    assert np.array_equal(one.heights, np.concatenate([ln.heights for ln in lanes.lanes]))
    for name in ("root_x", "root_z", "root_vx", "joint_angles", "targets"):
        assert np.array_equal(getattr(one, name), getattr(lanes, name)), name


def test_lanes_delegate_seeds_tasks_and_random_streams_by_batch_index():
    lanes = VecLanes(5, "flat", seed=10, lanes=2)
    one = VecBiped(5, "flat", seed=10)
    # env i's stream is default_rng(seed + i), whichever lane holds it
    assert [g.bit_generator.state for g in lanes.rngs] == [
        g.bit_generator.state for g in one.rngs]
    lanes.rngs[4].bit_generator.state = one.rngs[0].bit_generator.state  # the lane's own
    assert lanes.lanes[1].rngs[1].bit_generator.state == one.rngs[0].bit_generator.state
    one = VecBiped(5, "flat", seed=10)
    for env in (lanes, one):
        env.set_task(4, "gaps")
        env.set_task(1, "steps")
    assert {i: t.name for i, t in lanes.pending_tasks.items()} == {1: "steps", 4: "gaps"}
    assert lanes.lanes[1].pending_tasks.keys() == {1}
    # a reseeded reset takes the pending tasks, env by env as the batch does
    assert np.array_equal(lanes.reset_all(seed=7), one.reset_all(seed=7))
    assert [t.name for t in lanes.tasks] == ["flat", "steps", "flat", "flat", "gaps"]
    assert lanes.pending_tasks == {}
    lanes.seed(3, 99)
    assert lanes.lanes[1].rngs[0].bit_generator.state == (
        np.random.default_rng(99).bit_generator.state)
    with pytest.raises(SimulationError, match="outside"):
        lanes.set_task(5, "flat")
    with pytest.raises(SimulationError, match="shape"):
        lanes.step(np.zeros((4, len(biped.JOINTS))))


class Squash:
    """A stand-in policy's ``to_env`` (the Rollout only needs that)."""

    def to_env(self, a: torch.Tensor) -> torch.Tensor:
        mid = torch.as_tensor((biped.JOINT_LOW + biped.JOINT_HIGH) / 2)
        half = torch.as_tensor((biped.JOINT_HIGH - biped.JOINT_LOW) / 2)
        return mid + half * torch.tanh(a.double())


def collect(env, lanes: bool, steps: int = 60):
    """A row-wise act (each row's action depends on its row only, as exactly in any
    grouping), noise drawn up front, and a record of every step's rows."""
    n = env.num_envs
    noise = 0.8 * torch.randn((steps, n, len(biped.JOINTS)),
                              generator=torch.Generator().manual_seed(0))
    rewards = torch.zeros((steps, n))
    threads = set()

    def act(obs, rows, t):
        threads.add(threading.current_thread().name)
        return torch.tanh(obs[:, :len(biped.JOINTS)]) + noise[t, rows], rows

    def record(step):
        assert step.info == step.rows
        rewards[step.t, step.rows] = torch.as_tensor(step.result.reward, dtype=torch.float32)

    rollout = Rollout(env, Squash())
    seen = rollout.collect(steps, act, record, lanes=lanes)
    return seen, rewards, rollout, threads


def test_a_collection_in_lane_threads_is_the_collection_of_one_batch():
    tasks = [TASKS[i % 3] for i in range(6)]
    one = collect(VecBiped(6, tasks, seed=1), lanes=False)
    many = collect(VecLanes(6, tasks, seed=1, lanes=2), lanes=True)
    assert len(many[3]) == 2 and len(one[3]) == 1  # two threads drove the lanes
    assert torch.equal(one[0].obs, many[0].obs) and torch.equal(one[0].action, many[0].action)
    torch.testing.assert_close(one[1], many[1], rtol=1e-6, atol=0)  # rewards, float32
    assert torch.equal(one[2].obs, many[2].obs)  # where the next collection starts
    assert one[2].stats.items and same_episodes(one[2].stats.items, many[2].stats.items)
    # lanes=False on an env in lanes steps it on the caller's thread, with the same result
    seq = collect(VecLanes(6, tasks, seed=1, lanes=2), lanes=False)
    assert len(seq[3]) == 1 and torch.equal(seq[0].obs, one[0].obs)


def test_an_error_in_a_lane_reaches_the_caller_and_stops_the_lanes():
    env = VecLanes(4, "flat", seed=0, lanes=2)
    calls = []

    def act(obs, rows, t):
        calls.append((rows.start, t))
        if rows.start > 0 and t == 3:
            raise RuntimeError("lane trouble")
        return torch.zeros((obs.shape[0], len(biped.JOINTS))), None

    rollout = Rollout(env, Squash())
    before = threading.active_count()
    with pytest.raises(RuntimeError, match="lane trouble"):
        rollout.collect(500, act, lambda step: None, lanes=True)
    assert threading.active_count() == before  # no lane left running
    assert max(t for start, t in calls if start == 0) < 499  # lane 0 stopped early too


def test_an_interrupt_on_the_caller_thread_stops_every_lane():
    env = VecLanes(4, "flat", seed=0, lanes=2)

    def act(obs, rows, t):
        if rows.start == 0 and t == 5:
            raise KeyboardInterrupt  # as Ctrl-C arrives on the main thread
        return torch.zeros((obs.shape[0], len(biped.JOINTS))), None

    before = threading.active_count()
    with pytest.raises(KeyboardInterrupt):
        Rollout(env, Squash()).collect(500, act, lambda step: None, lanes=True)
    assert threading.active_count() == before


def ppo_hash(lanes: int) -> str:
    torch.manual_seed(0)
    s = PPOSettings(num_envs=4, horizon=16, minibatch=32, epochs=2, update_threads=1,
                    lanes=lanes)
    policy = ActorCritic(NetworkSpec(features=("character", "terrain")))
    learner = PPO(policy, make_env(4, "incline", lanes=lanes, seed=0), s, seed=0)
    for _ in range(2):
        learner.iterate()
    h = hashlib.sha256()
    for v in policy.state_dict().values():
        h.update(v.numpy().tobytes())
    return h.hexdigest()


def test_ppo_in_lanes_is_reproducible_and_learns_from_every_row():
    assert ppo_hash(2) == ppo_hash(2)
    # the noise is drawn before the collection, so one lane and two draw the same; the
    # two differ only where the network's float sums are grouped by rows differently
    torch.manual_seed(0)
    s1, s2 = (PPOSettings(num_envs=4, horizon=8, lanes=k) for k in (1, 2))
    p1 = ActorCritic(NetworkSpec(features=("character",)))
    p2 = ActorCritic(NetworkSpec(features=("character",)))
    p2.load_state_dict(p1.state_dict())
    l1 = PPO(p1, make_env(4, "flat", lanes=1, seed=0), s1, seed=0)
    l2 = PPO(p2, make_env(4, "flat", lanes=2, seed=0), s2, seed=0)
    m1, m2 = l1.iterate(), l2.iterate()
    assert torch.equal(l1._noise, l2._noise)
    assert m1["charts/mean_reward"] == pytest.approx(m2["charts/mean_reward"], rel=1e-3)
    assert l2.samples == 4 * 8
