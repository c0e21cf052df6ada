"""Simulator throughput, measured side by side in one run; prints JSON.

(a) physics bound: N envs advanced by ``mujoco.batch`` alone (constant PD targets, no
    per-env Python), restored to their initial states at the pipeline's mean episode
    length (in an untimed first slice of (b)) so that both see the same mix of standing
    and falling states;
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

``--kernels compiled numpy`` measures (b), (b0) and their replays once for each
implementation of the step after the physics (``VecBiped(kernel=...)``: the compiled
step and its numpy reference), in the same rounds; the top-level figures are the first
kernel's, and ``by_kernel`` holds each one's.

Control steps/s for each (one control step = 1/30 s of simulated time = 20 physics
steps) and the ratios (b)/(a), (b)/(a2) and (b0)/(a0). Beside them, the CPU time of the
calling thread per control step of (b0) spent after the physics (``VecBiped._finish``:
observations, rewards, episode ends, resets) and of (b) in the policy network and its
noise: thread CPU time, which other processes on the machine inflate far less than they
do wall-clock, so that it compares implementations on a busy machine too.

The machine's speed drifts by tens of percent within minutes, so the measures take
turns: ``--seconds`` of each are split into ``--rounds`` slices, and each round runs a
slice of (a), (b) and (b0) in turn, each pipeline's slice followed at once by the
replay of the physics it just did. Every measure thus sees the same stretches of the
machine's time, and each replay the minute its pipeline ran in. Usage:

    python benchmarks/sim_throughput.py [--task flat] [--envs 8 16 32] [--seconds 5]
        [--rounds 5] [--kernels compiled numpy]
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
from plaid_cli.sim.vec import KERNELS, VecBiped  # noqa: E402
from common import PhysicsRecorder, Replayer  # noqa: E402  (benchmarks/common.py)


def mlp(n_in: int, n_out: int) -> torch.nn.Module:
    return torch.nn.Sequential(
        torch.nn.Linear(n_in, 512), torch.nn.ReLU(),
        torch.nn.Linear(512, 256), torch.nn.ReLU(),
        torch.nn.Linear(256, n_out),
    )


class Measure:
    """One measure, run in slices: ``run(seconds)`` goes on where the last slice stopped
    and adds to ``steps`` (control steps of all envs) and ``seconds``."""

    n: int
    steps = 0
    seconds = 0.0
    episodes = 0
    ep_len = 0

    def run(self, seconds: float) -> None:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            self.steps += self.advance()
        self.seconds += time.perf_counter() - t0

    def advance(self) -> int:
        raise NotImplementedError

    def count(self, episodes: list[dict]) -> None:
        for e in episodes:
            self.episodes += 1
            self.ep_len += e["length"]

    @property
    def steps_per_s(self) -> float:
        return self.steps * self.n / self.seconds

    @property
    def mean_episode_length(self) -> float:
        return self.ep_len / max(self.episodes, 1)


class Pipeline(Measure):
    """(b) with ``policy``, else (b0): the actions come from a pool drawn beforehand."""

    def __init__(self, n: int, task: str, policy: bool = True, kernel: str | None = None):
        self.n = n
        self.env = env = VecBiped(n, task, seed=0, kernel=kernel)
        self.rec = PhysicsRecorder(env)
        self.mid = (env.action_low + env.action_high) / 2
        self.half = (env.action_high - env.action_low) / 2
        self.rng = rng = np.random.default_rng(0)
        self.net = mlp(env.obs_dim, env.act_dim) if policy else None
        if not policy:
            self.pool = [self.mid + self.half * np.tanh(0.3 * rng.standard_normal((n, env.act_dim)))
                         for _ in range(64)]
        self.obs = env.reset_all()
        self.rec.start()
        self.after_physics_cpu = self.policy_cpu = 0.0
        finish = env._finish

        def timed_finish(failed):
            t = time.thread_time()
            try:
                return finish(failed)
            finally:
                self.after_physics_cpu += time.thread_time() - t

        env._finish = timed_finish

    def advance(self) -> int:
        if self.net is not None:
            t = time.thread_time()
            with torch.no_grad():
                mean = self.net(torch.from_numpy(self.obs)).numpy()
            a = self.mid + self.half * np.tanh(mean + 0.3 * self.rng.standard_normal(mean.shape))
            self.policy_cpu += time.thread_time() - t
        else:
            a = self.pool[self.steps % len(self.pool)]
        r = self.env.step(a)
        self.obs = r.obs
        self.count(r.episodes)
        return 1


class PhysicsBound(Measure):
    """(a): constant PD targets, restored to the initial states every ``period`` steps."""

    def __init__(self, n: int, task: str, period: float):
        self.n = n
        self.env = VecBiped(n, task, seed=0)
        b = self.env.batch
        self.state = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.init = [s.copy() for s in self.state]
        self.period = max(1, int(round(period)))
        self.vel = int(mujoco.mjtStage.mjSTAGE_VEL)

    def advance(self) -> int:
        if self.steps % self.period == 0:
            for s, s0 in zip(self.state, self.init):
                s[:] = s0
        self.env.batch.step(nstep=biped.SUBSTEPS, stage=self.vel)
        return 1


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


def measure(n: int, task: str, seconds: float, rounds: int,
            kernels: tuple[str, ...] = ("compiled",)) -> dict:
    """(a), (b), (b0) and the replays, in turns (module docstring); (b), (b0) and their
    replays once per kernel."""
    pipes = {k: (Pipeline(n, task, kernel=k), Pipeline(n, task, policy=False, kernel=k))
             for k in kernels}
    warm = min(1.0, seconds / rounds)
    first = pipes[kernels[0]][0]
    # untimed: the first pipeline's mean episode length sets (a)'s period; every pipeline
    # runs a little first (its compiled code loaded, its first resets done)
    for pair in pipes.values():
        for m in pair:
            m.run(warm if m is first else min(0.2, warm))
    period = first.mean_episode_length if first.episodes else 32
    for pair in pipes.values():
        for m in pair:
            m.steps = m.seconds = m.episodes = m.ep_len = 0
            m.after_physics_cpu = m.policy_cpu = 0.0
            m.rec.start()
    a = PhysicsBound(n, task, period)
    flat = task == "flat"  # a replay meets the recorded ground only where it is the same
    # each pipeline with the replay of its physics (none off flat ground)
    pairs = [(m, Replayer(n, task) if flat else None) for pair in pipes.values() for m in pair]
    piece = seconds / rounds
    for _ in range(rounds):
        a.run(piece)
        for m, rep in pairs:
            m.run(piece)
            if rep is not None:
                rep.run(m.rec)

    def rate(x) -> float:
        return round(x.steps_per_s, 1)

    def ratio(x, y) -> float | None:
        return round(x.steps_per_s / y.steps_per_s, 3) if y is not None else None

    replay = dict(pairs)
    by_kernel = {}
    for k, (b, b0) in pipes.items():
        a2, a0 = replay[b], replay[b0]
        by_kernel[k] = {
            "b_pipeline_steps_per_s": rate(b),
            "ratio_b_over_a": ratio(b, a),
            "mean_episode_length": round(b.mean_episode_length, 1),
            "a2_replay_steps_per_s": rate(a2) if a2 else None,
            "ratio_b_over_a2": ratio(b, a2),
            "b0_env_steps_per_s": rate(b0),
            "b0_mean_episode_length": round(b0.mean_episode_length, 1),
            "a0_replay_steps_per_s": rate(a0) if a0 else None,
            "ratio_b0_over_a0": ratio(b0, a0),
            "b0_after_physics_cpu_us_per_step": round(b0.after_physics_cpu / b0.steps * 1e6, 1),
            "b_after_physics_cpu_us_per_step": round(b.after_physics_cpu / b.steps * 1e6, 1),
            "b_policy_cpu_us_per_step": round(b.policy_cpu / b.steps * 1e6, 1),
        }
    out = {"envs": n, "kernel": kernels[0], "a_physics_steps_per_s": rate(a),
           **by_kernel[kernels[0]]}
    if len(kernels) > 1:
        out["by_kernel"] = by_kernel
    for m in (a, *replay, *replay.values()):
        if m is not None:
            m.env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="flat")
    ap.add_argument("--envs", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--seconds", type=float, default=5.0, help="timed seconds of each measure")
    ap.add_argument("--rounds", type=int, default=5, help="turns the seconds are split into")
    ap.add_argument("--kernels", nargs="+", default=["compiled"], choices=list(KERNELS),
                    help="step implementations to measure (b) and (b0) with, side by side")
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
        "seconds": args.seconds,
        "rounds": args.rounds,
        "kernels": args.kernels,
        "results": [measure(n, args.task, args.seconds, args.rounds, tuple(args.kernels))
                    for n in args.envs],
    }
    out["c_gym_single_steps_per_s"] = round(single_gym(args.task, args.seconds)["steps_per_s"], 1)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
