"""PPO's samples/s with its envs in one batch and in lanes, side by side; prints JSON.

Two PPO learners with the same settings but ``lanes`` (one batch, ``VecBiped``, against
``VecLanes`` blocks each collected on a thread of its own) train on flat ground, and take
turns: one whole iteration (collection + update) of each, then the next, ``--rounds``
times after ``--warmup`` iterations each. Each learner's samples/s is its samples over
its own iterations' wall-clock, so the two see the same stretches of the machine's time
(its speed drifts by tens of percent within minutes). Usage:

    python benchmarks/ppo_lanes.py [--num-envs 16 32] [--lanes 1 2] [--rounds 30]
        [--warmup 2] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import mujoco  # noqa: E402
import torch  # noqa: E402

from plaid_cli.learn.ppo import PPO, PPOSettings  # noqa: E402
from plaid_cli.policy.networks import ActorCritic, NetworkSpec  # noqa: E402
from plaid_cli.sim.lanes import make_env  # noqa: E402


def compare(num_envs: int, lanes: list[int], rounds: int, warmup: int, seed: int) -> dict:
    learners = {}
    for k in lanes:
        torch.manual_seed(seed)
        s = PPOSettings(num_envs=num_envs, lanes=k)
        env = make_env(num_envs, "flat", lanes=k, seed=seed)
        learner = PPO(ActorCritic(NetworkSpec(features=("character",))), env, s, seed=seed)
        for _ in range(warmup):
            learner.iterate()
        learners[k] = {"learner": learner, "seconds": 0.0, "samples": 0}
    for _ in range(rounds):
        for rec in learners.values():
            n0, t0 = rec["learner"].samples, time.perf_counter()
            rec["learner"].iterate()
            rec["seconds"] += time.perf_counter() - t0
            rec["samples"] += rec["learner"].samples - n0
    rates = {k: rec["samples"] / rec["seconds"] for k, rec in learners.items()}
    base = rates[lanes[0]]
    return {
        "num_envs": num_envs,
        "samples_per_s": {str(k): round(v, 1) for k, v in rates.items()},
        f"ratio_over_lanes_{lanes[0]}": {str(k): round(v / base, 3) for k, v in rates.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, nargs="+", default=[16, 32])
    ap.add_argument("--lanes", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=30, help="timed iterations of each")
    ap.add_argument("--warmup", type=int, default=2, help="untimed iterations of each")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)  # rollouts; PPO switches to update_threads for updates
    out = {
        "benchmark": "ppo_lanes",
        "machine": {"cpus": os.cpu_count(), "machine": platform.machine(),
                    "torch": torch.__version__, "mujoco": mujoco.__version__},
        "settings": {"task": "flat", "features": ["character"], "rounds": args.rounds,
                     "warmup": args.warmup, "seed": args.seed,
                     "ppo": PPOSettings().model_dump(exclude={"num_envs", "lanes"})},
        "results": [compare(n, args.lanes, args.rounds, args.warmup, args.seed)
                    for n in args.num_envs],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
