"""Simulator throughput, measured side by side in one run; prints JSON.

(a) physics bound: N envs advanced by ``mujoco.batch`` alone (constant PD targets, no
    per-env Python), restored to their initial states at the pipeline's mean episode
    length so that both see the same mix of standing and falling states;
(b) the training pipeline: ``VecBiped.step`` (observations, reward terms, termination,
    auto-resets with new terrains) plus one batched forward of a 512x256 MLP policy;
(b0) the env pipeline alone: ``VecBiped.step`` on actions drawn before the clock starts
    (the same squashed noise around the mid pose as (b)'s, without the network);
(a2) the same physics as (b), replayed: ``mujoco.batch`` alone redoes the PD targets
    (b) applied at every step and restarts its episodes from the states (b) restarted
    them from (``common.PhysicsRecorder`` / ``replay``; flat ground only), so (a2) and
    (b) simulate the same states; (a)'s constant targets give other states (standing
    or lying), which cost differently; (a0) is the same replay of (b0)'s physics;
(c) the Gymnasium env stepped one at a time (``gym.make``), random actions.

Control steps/s for each (one control step = 1/30 s of simulated time = 20 physics
steps) and the ratios (b)/(a), (b)/(a2) and (b0)/(a0). Usage:

    python benchmarks/sim_throughput.py [--task flat] [--envs 8 16 32] [--seconds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

import plaid_cli.sim  # noqa: E402,F401  (registers the env ids)
from plaid_cli.sim import biped  # noqa: E402
from plaid_cli.sim.tasks import env_id  # noqa: E402
from plaid_cli.sim.vec import VecBiped  # noqa: E402
from common import PhysicsRecorder, replay  # noqa: E402  (benchmarks/common.py)


def mlp(n_in: int, n_out: int) -> torch.nn.Module:
    return torch.nn.Sequential(
        torch.nn.Linear(n_in, 512), torch.nn.ReLU(),
        torch.nn.Linear(512, 256), torch.nn.ReLU(),
        torch.nn.Linear(256, n_out),
    )


def pipeline(n: int, task: str, seconds: float, policy: bool = True) -> dict:
    """(b) with ``policy``, else (b0): the actions come from a pool drawn beforehand."""
    env = VecBiped(n, task, seed=0)
    rec = PhysicsRecorder(env)
    mid = (env.action_low + env.action_high) / 2
    half = (env.action_high - env.action_low) / 2
    rng = np.random.default_rng(0)
    if policy:
        net = mlp(env.obs_dim, env.act_dim)
    else:
        pool = [mid + half * np.tanh(0.3 * rng.standard_normal((n, env.act_dim)))
                for _ in range(64)]
    obs = env.reset_all()
    steps = episodes = ep_len = 0
    rec.start()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if policy:
            with torch.no_grad():
                mean = net(torch.from_numpy(obs)).numpy()
            a = mid + half * np.tanh(mean + 0.3 * rng.standard_normal(mean.shape))
        else:
            a = pool[steps % len(pool)]
        r = env.step(a)
        obs = r.obs
        steps += 1
        for e in r.episodes:
            episodes += 1
            ep_len += e["length"]
    dt = time.perf_counter() - t0
    rec.stop()
    return {"steps_per_s": steps * n / dt, "mean_episode_length": ep_len / max(episodes, 1),
            "recording": rec}


def physics_bound(n: int, task: str, seconds: float, episode_len: float) -> dict:
    env = VecBiped(n, task, seed=0)
    b = env.batch
    state = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
    init = [s.copy() for s in state]
    period = max(1, int(round(episode_len)))
    vel = int(mujoco.mjtStage.mjSTAGE_VEL)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if steps % period == 0:
            for s, s0 in zip(state, init):
                s[:] = s0
        b.step(nstep=biped.SUBSTEPS, stage=vel)
        steps += 1
    dt = time.perf_counter() - t0
    return {"steps_per_s": steps * n / dt}


def single_gym(task: str, seconds: float) -> dict:
    env = gym.make(env_id(task))
    env.reset(seed=0)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        steps += 1
        if term or trunc:
            env.reset()
    return {"steps_per_s": steps / (time.perf_counter() - t0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="flat")
    ap.add_argument("--envs", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    out = {
        "benchmark": "sim_throughput",
        "task": args.task,
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
        "mujoco": mujoco.__version__,
        "control_hz": biped.CONTROL_HZ,
        "physics_hz": biped.PHYSICS_HZ,
        "results": [],
    }
    for n in args.envs:
        pipe = pipeline(n, args.task, args.seconds)
        phys = physics_bound(n, args.task, args.seconds, pipe["mean_episode_length"])
        same = replay(pipe["recording"], args.task) if args.task == "flat" else None
        env_only = pipeline(n, args.task, args.seconds, policy=False)
        same0 = replay(env_only["recording"], args.task) if args.task == "flat" else None
        out["results"].append(
            {
                "envs": n,
                "a_physics_steps_per_s": round(phys["steps_per_s"], 1),
                "b_pipeline_steps_per_s": round(pipe["steps_per_s"], 1),
                "ratio_b_over_a": round(pipe["steps_per_s"] / phys["steps_per_s"], 3),
                "mean_episode_length": round(pipe["mean_episode_length"], 1),
                "a2_replay_steps_per_s": round(same["steps_per_s"], 1) if same else None,
                "ratio_b_over_a2": (round(pipe["steps_per_s"] / same["steps_per_s"], 3)
                                    if same else None),
                "b0_env_steps_per_s": round(env_only["steps_per_s"], 1),
                "b0_mean_episode_length": round(env_only["mean_episode_length"], 1),
                "a0_replay_steps_per_s": round(same0["steps_per_s"], 1) if same0 else None,
                "ratio_b0_over_a0": (round(env_only["steps_per_s"] / same0["steps_per_s"], 3)
                                     if same0 else None),
            }
        )
    out["c_gym_single_steps_per_s"] = round(single_gym(args.task, args.seconds)["steps_per_s"], 1)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
