"""benchmarks/common.py's physics recorder: a replay by mujoco.batch alone redoes the
physics a VecBiped did (the same targets, the same restarts), so the benchmarks' "physics
bound" simulates the states the pipeline simulated."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from common import PhysicsRecorder, replay  # noqa: E402

from plaid_cli.sim.vec import VecBiped  # noqa: E402


def drive(env: VecBiped, steps: int, seed: int = 0) -> int:
    rng = np.random.default_rng(seed)
    mid = (env.action_low + env.action_high) / 2
    half = (env.action_high - env.action_low) / 2
    episodes = 0
    for _ in range(steps):
        r = env.step(mid + half * np.tanh(0.3 * rng.standard_normal((env.num_envs, env.act_dim))))
        episodes += len(r.episodes)
    return episodes


def test_replay_follows_the_recorded_trajectory_through_its_restarts(monkeypatch):
    env = VecBiped(4, "flat", seed=0)
    rec = PhysicsRecorder(env)
    drive(env, 5)  # not recorded
    rec.start()
    episodes = drive(env, 80)
    rec.stop()
    drive(env, 5)  # not recorded either
    assert len(rec.ctrls) == 80 and episodes > 0 and rec.resets
    assert sum(len(r[0]) for r in rec.resets.values()) == episodes
    end = env.batch.bind("qpos").copy()

    seen = {}
    close = VecBiped.close

    def keep(self):
        seen["qpos"] = self.batch.bind("qpos").copy()
        close(self)

    monkeypatch.setattr(VecBiped, "close", keep)
    out = replay(rec)
    assert out["steps"] == 80 and out["steps_per_s"] > 0
    # the replayed biped ends where the recorded one was 5 steps before its end: near it
    # (not bit-equal: the replay does not clear the solver's warm start at a restart)
    env2 = VecBiped(4, "flat", seed=0)  # the recorded run again, stopped where recording did
    drive(env2, 5)
    drive(env2, 80)
    at_end_of_recording = env2.batch.bind("qpos").copy()
    assert np.abs(seen["qpos"] - at_end_of_recording).max() < 0.1
    assert not np.allclose(seen["qpos"], end)  # and the check above is not vacuous


def test_replay_refuses_an_empty_recording():
    rec = PhysicsRecorder(VecBiped(2, "flat", seed=0))
    with pytest.raises(ValueError, match="nothing was recorded"):
        replay(rec)


def test_train_until_can_budget_and_evaluate_by_samples():
    """``max_samples`` ends training at the first iterate past it, and
    ``eval_every_samples`` puts the evaluations on a sample schedule (not a clock)."""
    from common import train_until

    from plaid_cli.policy.networks import ActorCritic, NetworkSpec

    policy = ActorCritic(NetworkSpec(features=("character",)))
    per_iterate = 4 * 8  # num_envs x steps_per_iterate
    r = train_until(
        policy, "flat", "ptd", 0, budget=1e9, eval_every=1e9, holds=lambda _: False,
        eval_kw={"episodes": 1, "seconds": 0.2},
        settings={"num_envs": 4, "steps_per_iterate": 8, "learning_starts": 0,
                  "update_threads": 1},
        max_samples=5 * per_iterate, eval_every_samples=2 * per_iterate,
    )
    assert r["result"] == "not reached"
    assert r["training"]["samples"] == 5 * per_iterate
    # at 0, then at 64 and 128 samples, and once more at the end (160)
    assert [e["samples"] for e in r["evaluations"]] == [0, 64, 128, 160]


def test_profile_ppo_splits_the_timed_wall_clock_into_parts_that_do_not_overlap():
    import profile_ppo  # benchmarks/profile_ppo.py

    out = profile_ppo.profile(seconds=0.3, warmup=0.0, num_envs=4, seed=0)
    sec = out["seconds"]
    assert set(sec) == {"physics", "observation_reward", "resets", "action_checks",
                        "policy_forward", "collection_other", "update", "other"}
    assert out["env_steps"] > 0 and out["timed_updates"] >= 1 and out["samples"] > 0
    assert sec["physics"] > 0 and sec["update"] > 0 and sec["policy_forward"] > 0
    assert all(v >= 0 for k, v in sec.items() if k != "other")
    # a call timed twice (the critic inside the update, say) would make the rest negative;
    # the parts are rounded to 1 ms
    assert sec["other"] >= -0.005
    assert abs(sum(out["share"].values()) - 1.0) < 0.01


def test_a_replay_in_pieces_is_the_replay_in_one():
    """sim_throughput replays each slice of a pipeline right after it: piece by piece, the
    replay ends in the state of the whole replay."""
    from common import Replayer

    env = VecBiped(5, "flat", seed=2)
    rec = PhysicsRecorder(env)
    rec.start()
    assert drive(env, 60) > 0
    rec.stop()
    whole, pieces = Replayer(5), Replayer(5)
    whole.run(rec)
    # what a replay reads of a recording, fed rec's steps a piece at a time
    part = SimpleNamespace(initial=rec.initial, ctrls=[], resets={})
    for k, c in enumerate(rec.ctrls):
        part.ctrls.append(c)
        if k in rec.resets:
            part.resets[k] = rec.resets[k]
        if k % 17 == 16:
            pieces.run(part)
    pieces.run(part)
    assert whole.steps == pieces.steps == 60 and rec.resets
    assert np.array_equal(whole.qpos, pieces.qpos)
    assert not np.array_equal(whole.qpos, rec.initial[0])  # it moved


def test_sim_throughput_reports_every_measure():
    import sim_throughput  # benchmarks/sim_throughput.py

    row = sim_throughput.measure(4, "flat", seconds=0.4, rounds=2)
    for key in ("a_physics", "b_pipeline", "a2_replay", "b0_env", "a0_replay"):
        assert row[f"{key}_steps_per_s"] > 0, key
    assert row["ratio_b_over_a2"] > 0 and row["ratio_b0_over_a0"] > 0
    assert row["mean_episode_length"] > 0


def test_sb3_vec_env_measures_each_vec_env_in_turn():
    pytest.importorskip("stable_baselines3")
    import sb3_vec_env  # benchmarks/sb3_vec_env.py

    row = sb3_vec_env.measure(2, samples=64, rounds=1)
    assert set(row["results"]) == {"plaid", "dummy", "subproc"}
    for kind, r in row["results"].items():
        assert r["samples_per_s"] > 0 and r["rollout_samples_per_s"] >= r["samples_per_s"]
    assert row["results"]["dummy"]["samples_per_s_over_dummy"] == 1.0
    assert row["samples_per_round"] == 64 and row["n_steps"] == 32


def test_sim_throughput_measures_each_kernel_side_by_side():
    import sim_throughput  # benchmarks/sim_throughput.py

    row = sim_throughput.measure(3, "flat", seconds=0.4, rounds=2, kernels=("compiled", "numpy"))
    assert set(row["by_kernel"]) == {"compiled", "numpy"} and row["kernel"] == "compiled"
    for k, m in row["by_kernel"].items():
        assert m["b0_env_steps_per_s"] > 0 and m["ratio_b0_over_a0"] > 0, k
        assert m["b0_after_physics_cpu_us_per_step"] > 0 and m["b_policy_cpu_us_per_step"] > 0
    assert row["b0_env_steps_per_s"] == row["by_kernel"]["compiled"]["b0_env_steps_per_s"]


def test_profile_ppo_runs_on_the_kernel_it_is_given():
    import profile_ppo  # benchmarks/profile_ppo.py

    out = profile_ppo.profile(seconds=0.2, warmup=0.0, num_envs=2, seed=0, kernel="numpy")
    assert out["kernel"] == "numpy" and out["env_steps"] > 0
