"""SB3 PPO's samples/s on plaid's env through three VecEnvs, side by side; prints JSON.

- ``plaid``: ``plaid_cli.sb3.PlaidVecEnv``, the N bipeds batched on MuJoCo's thread pool;
- ``dummy``: SB3's ``make_vec_env`` (``DummyVecEnv``), N single envs stepped in turn;
- ``subproc``: ``make_vec_env(..., vec_env_cls=SubprocVecEnv)``, one process per env.

Each is one PPO model (``"MlpPolicy"``, ``net_arch=[512, 256]`` as examples/sb3_walk.py,
SB3's other defaults but ``n_steps``: ``--samples`` per round / ``--envs``), on
``plaid/Biped2D-Flat-v0`` with residual actions and blind features. The machine's speed
drifts, so the measures take turns: each of ``--rounds`` rounds runs ``model.learn`` of
``--samples`` samples on each VecEnv in turn (after one untimed warm-up round), and the
figures are totals over the rounds. Per VecEnv: ``samples_per_s`` (rollouts and updates)
and ``rollout_samples_per_s`` (the rollouts alone: stepping the envs and the policy's
forward passes), and each one's ratio to ``dummy``'s. Usage:

    python benchmarks/sb3_vec_env.py [--envs 8] [--samples 2048] [--rounds 3]
        [--kinds plaid dummy subproc]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import mujoco  # noqa: E402
import stable_baselines3  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import SubprocVecEnv  # noqa: E402

from plaid_cli.sb3 import PlaidVecEnv  # noqa: E402

#: "module:id": gym.make imports plaid_cli.sim (which registers the ids) first, in the
#: subprocesses too
ENV_ID = "plaid_cli.sim:plaid/Biped2D-Flat-v0"
ENV_KW = {"features": ("character",), "action_mode": "residual", "residual_scale": 0.5}
KINDS = ("plaid", "dummy", "subproc")


class RolloutClock(BaseCallback):
    """Wall time spent collecting rollouts (from each rollout's start to its end)."""

    def __init__(self):
        super().__init__()
        self.seconds = 0.0
        self._t = 0.0

    def _on_rollout_start(self) -> None:
        self._t = time.perf_counter()

    def _on_rollout_end(self) -> None:
        self.seconds += time.perf_counter() - self._t

    def _on_step(self) -> bool:
        return True


def make(kind: str, n: int, seed: int):
    if kind == "plaid":
        return PlaidVecEnv(n, "flat", **ENV_KW)
    cls = SubprocVecEnv if kind == "subproc" else None
    return make_vec_env(ENV_ID, n_envs=n, seed=seed, env_kwargs=ENV_KW, vec_env_cls=cls)


def measure(envs: int, samples: int, rounds: int, kinds=KINDS, seed: int = 0) -> dict:
    n_steps = max(2, samples // envs)
    models, clocks, wall = {}, {}, {}
    for kind in kinds:
        models[kind] = PPO("MlpPolicy", make(kind, envs, seed), n_steps=n_steps,
                           policy_kwargs={"net_arch": [512, 256]}, seed=seed, verbose=0)
        models[kind].learn(n_steps * envs)  # warm-up: untimed
        clocks[kind], wall[kind] = RolloutClock(), 0.0
    per_round = n_steps * envs
    for _ in range(rounds):
        for kind in kinds:
            t = time.perf_counter()
            models[kind].learn(per_round, callback=clocks[kind], reset_num_timesteps=False)
            wall[kind] += time.perf_counter() - t
    for m in models.values():
        m.env.close()
    total = per_round * rounds
    out = {kind: {"samples_per_s": round(total / wall[kind], 1),
                  "rollout_samples_per_s": round(total / clocks[kind].seconds, 1),
                  "wall_s": round(wall[kind], 2)} for kind in kinds}
    if "dummy" in out:
        for kind in kinds:
            for key in ("samples_per_s", "rollout_samples_per_s"):
                out[kind][f"{key}_over_dummy"] = round(out[kind][key] / out["dummy"][key], 3)
    return {"envs": envs, "n_steps": n_steps, "samples_per_round": per_round,
            "rounds": rounds, "results": out}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--samples", type=int, default=2048, help="samples per round per VecEnv")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    for name in ("envs", "samples", "rounds"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be at least 1")
    out = {"benchmark": "sb3_vec_env",
           "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                       "torch": torch.__version__, "mujoco": mujoco.__version__,
                       "stable_baselines3": stable_baselines3.__version__,
                       "torch_threads": torch.get_num_threads()},
           "env": {"id": ENV_ID.split(":")[1], **ENV_KW, "features": list(ENV_KW["features"])},
           **measure(args.envs, args.samples, args.rounds, tuple(args.kinds), args.seed)}
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
