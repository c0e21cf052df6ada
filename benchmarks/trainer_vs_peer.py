"""End-to-end PPO training throughput: plaid's PPO against Stable-Baselines3's; prints JSON.

Both learn on the flat biped from the same 51-dim ``character`` observation, with the
same networks (actor and critic: separate MLPs 512x256, ReLU) and the same batch
settings, taken from plaid's ``PPOSettings`` defaults and passed to SB3 as

    n_envs = num_envs, n_steps = horizon, batch_size = minibatch, n_epochs = epochs,
    gamma, gae_lambda = lam, clip_range = clip, learning_rate = lr, vf_coef,
    ent_coef, max_grad_norm, and no KL early stopping (target_kl=None on both sides),

so that every update does all its epochs. Measured in one run, one after the other:

- ``plaid``: ``PPO`` on ``VecBiped`` (N bipeds stepped on MuJoCo's thread pool);
  torch uses 1 thread for rollouts and ``update_threads`` (default 2) for updates, as
  ``plaid train`` does;
- ``sb3_dummy``: SB3 ``PPO`` on a ``DummyVecEnv`` of N ``plaid/Biped2D-Flat-v0`` envs
  (stepped one after the other in this process);
- ``sb3_subproc``: SB3 ``PPO`` on a ``SubprocVecEnv`` of the same N envs. SB3 runs one
  worker process per env (it cannot put several envs in one worker), so this is N
  processes sharing the machine's cores.

SB3 uses torch's default thread count (the number of cores) unless ``--sb3-threads``
says otherwise. Each learner first warms up (``--warmup`` seconds, at least one full
update), then is timed over whole updates (collection + update) for ``--seconds`` of
wall-clock, or for ``--updates`` updates when that is given. samples/s = env transitions
in the timed updates / their wall-clock. The peer figure is the faster SB3 variant, and
``ratio_plaid_over_sb3`` = plaid samples/s / peer samples/s.

Not the same between the two (they do not change the work per sample much): plaid's
policy normalises its inputs (running mean/std) and adds the reference pose to its mean
action; SB3's does neither. The mean episode length in the timed window is reported for
each, since resets (new terrains) cost time and a learner whose biped falls sooner does
more of them.

Needs Stable-Baselines3 (``pip install -e '.[bench]'``). Usage:

    python benchmarks/trainer_vs_peer.py [--seconds 60] [--warmup 10] [--updates K]
        [--num-envs 32] [--vec-envs dummy subproc] [--sb3-threads 2] [--seed 0]

Also in the JSON: ``physics_bound_steps_per_s``, the physics of plaid's timed window
replayed right after it by ``mujoco.batch`` alone (the same PD targets every step and the
same restart states: ``common.PhysicsRecorder`` / ``replay``), and
``ratio_plaid_over_physics`` = plaid samples/s / that figure.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

import plaid_cli.sim  # noqa: E402,F401  (registers the env ids)
from plaid_cli.learn.ppo import PPO, PPOSettings  # noqa: E402
from plaid_cli.policy.networks import ActorCritic, NetworkSpec  # noqa: E402
from plaid_cli.sim import biped  # noqa: E402
from plaid_cli.sim.tasks import env_id  # noqa: E402
from plaid_cli.sim.vec import VecBiped  # noqa: E402
from common import PhysicsRecorder, replay  # noqa: E402  (benchmarks/common.py)

TASK = "flat"
FEATURES = ("character",)
ENV_ID = env_id(TASK)
HIDDEN = [512, 256]
DEFAULT_THREADS = torch.get_num_threads()  # before anything here changes it


def make_env():
    """One Gymnasium env (module level, so that SubprocVecEnv workers can build it)."""
    import plaid_cli.sim  # noqa: F401  (registers the ids in a fresh worker process)

    return gym.make(ENV_ID, features=FEATURES)


class Window:
    """Times whole updates: a warm-up, then ``seconds`` of wall-clock or ``updates``
    updates. ``mark(samples)`` is called at every update boundary; returns True to stop."""

    def __init__(self, warmup: float, seconds: float, updates: int | None):
        self.warmup, self.seconds, self.updates = warmup, seconds, updates
        self.t_start = time.perf_counter()
        self.boundaries = 0
        self.t0 = self.s0 = self.t1 = self.s1 = None
        self.timed_updates = 0
        self.episode_lengths: list[float] = []

    @property
    def measuring(self) -> bool:
        return self.t0 is not None and self.t1 is None

    def mark(self, samples: int) -> bool:
        now = time.perf_counter()
        self.boundaries += 1
        if self.t0 is None:
            # boundary 1 is before the first update; need at least one full update done
            if self.boundaries >= 2 and now - self.t_start >= self.warmup:
                self.t0, self.s0 = now, samples
            return False
        self.timed_updates += 1
        done = (
            self.timed_updates >= self.updates if self.updates is not None
            else now - self.t0 >= self.seconds
        )
        if done:
            self.t1, self.s1 = now, samples
        return done

    def result(self) -> dict:
        wall = self.t1 - self.t0
        lengths = self.episode_lengths
        return {
            "timed_updates": self.timed_updates,
            "samples": int(self.s1 - self.s0),
            "wall_s": round(wall, 3),
            "samples_per_s": round((self.s1 - self.s0) / wall, 1),
            "episodes": len(lengths),
            "mean_episode_length": round(float(np.mean(lengths)), 1) if lengths else None,
        }


# ---------------------------------------------------------------- plaid


def run_plaid(settings: PPOSettings, window: Window, seed: int) -> dict:
    torch.manual_seed(seed)
    torch.set_num_threads(1)  # rollouts; PPO switches to update_threads for updates
    env = VecBiped(settings.num_envs, TASK, seed=seed)
    policy = ActorCritic(NetworkSpec(features=FEATURES, hidden=tuple(HIDDEN)))
    learner = PPO(policy, env, settings, seed=seed)
    rec = PhysicsRecorder(env)
    window.t_start = time.perf_counter()
    window.mark(learner.samples)
    collect = []
    try:
        while True:
            measuring = window.measuring
            if measuring and not rec.recording:
                rec.start()
            m = learner.iterate()
            if measuring:
                n = int(m.get("charts/episodes", 0))
                window.episode_lengths += [m["charts/episode_length"]] * n
                collect.append(m["charts/collect_fraction"])
            if window.mark(learner.samples):
                break
    finally:
        rec.stop()
        env.close()
    out = window.result()
    out["recording"] = rec
    out["collect_fraction"] = round(float(np.mean(collect)), 3) if collect else None
    out["torch_threads"] = {"rollout": 1, "update": settings.update_threads}
    return out


# ---------------------------------------------------------------- Stable-Baselines3


def run_sb3(kind: str, settings: PPOSettings, window: Window, seed: int, threads: int) -> dict:
    from stable_baselines3 import PPO as SB3PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    class Timer(BaseCallback):
        """Update boundaries are rollout starts; stopping aborts the next rollout."""

        def __init__(self):
            super().__init__()
            self.stop = False

        def _on_rollout_start(self) -> None:
            self.stop = window.mark(self.num_timesteps)

        def _on_step(self) -> bool:
            if self.stop:
                return False
            if window.measuring:
                for info in self.locals.get("infos", ()):
                    if "episode" in info:
                        window.episode_lengths.append(float(info["episode"]["l"]))
            return True

    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    vec_cls = {"dummy": DummyVecEnv, "subproc": SubprocVecEnv}[kind]
    venv = make_vec_env(make_env, n_envs=settings.num_envs, seed=seed, vec_env_cls=vec_cls)
    # exploration std: plaid's init_std in normalised units, in radians (mean half-range)
    half = float(np.mean((biped.JOINT_HIGH - biped.JOINT_LOW) / 2))
    log_std_init = math.log(NetworkSpec().init_std * half)
    try:
        model = SB3PPO(
            "MlpPolicy", venv,
            n_steps=settings.horizon, batch_size=settings.minibatch, n_epochs=settings.epochs,
            gamma=settings.gamma, gae_lambda=settings.lam, clip_range=settings.clip,
            learning_rate=settings.lr, vf_coef=settings.vf_coef, ent_coef=settings.ent_coef,
            max_grad_norm=settings.max_grad_norm, target_kl=None,
            policy_kwargs=dict(
                net_arch=dict(pi=HIDDEN, vf=HIDDEN), activation_fn=torch.nn.ReLU,
                log_std_init=log_std_init,
            ),
            device="cpu", seed=seed, verbose=0,
        )
        window.t_start = time.perf_counter()
        model.learn(total_timesteps=10**12, callback=Timer(), progress_bar=False)
    finally:
        venv.close()
    out = window.result()
    out["torch_threads"] = threads
    out["vec_env"] = vec_cls.__name__
    out["processes"] = settings.num_envs if kind == "subproc" else 1
    out["log_std_init"] = round(log_std_init, 4)
    return out


# ---------------------------------------------------------------- main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="timed wall-clock per learner")
    ap.add_argument("--warmup", type=float, default=10.0, help="warm-up seconds per learner")
    ap.add_argument("--updates", type=int, default=None,
                    help="time this many updates instead of --seconds")
    ap.add_argument("--num-envs", type=int, default=None, help="default: PPOSettings'")
    ap.add_argument("--vec-envs", nargs="+", choices=["dummy", "subproc"],
                    default=["dummy", "subproc"], help="SB3 vectorised envs to run")
    ap.add_argument("--sb3-threads", type=int, default=DEFAULT_THREADS,
                    help=f"torch threads for SB3 (default: torch's default, {DEFAULT_THREADS})")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    try:
        import stable_baselines3
    except ImportError as exc:
        print(json.dumps({
            "benchmark": "trainer_vs_peer",
            "error": f"Stable-Baselines3 is not importable ({exc}); "
                     "install it with: pip install -e '.[bench]'",
        }, indent=2))
        return 1

    overrides = {"target_kl": None}
    if args.num_envs is not None:
        overrides["num_envs"] = args.num_envs
    settings = PPOSettings(**overrides)

    out = {
        "benchmark": "trainer_vs_peer",
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "machine": platform.machine(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "torch_default_threads": DEFAULT_THREADS,
            "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gym.__version__,
            "mujoco": mujoco.__version__,
        },
        "settings": {
            "env_id": ENV_ID,
            "features": list(FEATURES),
            "obs_dim": int(make_env().observation_space.shape[0]),
            "network": {"actor": HIDDEN, "critic": HIDDEN, "activation": "relu",
                        "shared": False},
            "num_envs": settings.num_envs,
            "horizon": settings.horizon,
            "samples_per_update": settings.num_envs * settings.horizon,
            "minibatch": settings.minibatch,
            "epochs": settings.epochs,
            "gamma": settings.gamma,
            "lam": settings.lam,
            "clip": settings.clip,
            "lr": settings.lr,
            "vf_coef": settings.vf_coef,
            "ent_coef": settings.ent_coef,
            "max_grad_norm": settings.max_grad_norm,
            "target_kl": None,
            "timing": (f"{args.updates} updates" if args.updates is not None
                       else f"{args.seconds} s"),
            "warmup_s": args.warmup,
            "seed": args.seed,
        },
    }

    def window() -> Window:
        return Window(args.warmup, args.seconds, args.updates)

    out["plaid"] = run_plaid(settings, window(), args.seed)
    # the physics of plaid's timed window, replayed by mujoco.batch alone right after it
    bound = replay(out["plaid"].pop("recording"))
    out["physics_bound_steps_per_s"] = round(bound["steps_per_s"], 1)
    out["ratio_plaid_over_physics"] = round(
        out["plaid"]["samples_per_s"] / bound["steps_per_s"], 3)
    sb3 = {}
    for kind in args.vec_envs:
        try:
            sb3[kind] = run_sb3(kind, settings, window(), args.seed, args.sb3_threads)
        except Exception as exc:  # one variant failing (e.g. memory) should not lose the rest
            sb3[kind] = {"error": f"{type(exc).__name__}: {exc}"}
        out[f"sb3_{kind}"] = sb3[kind]
    ok = {k: v for k, v in sb3.items() if "samples_per_s" in v}
    if ok:
        best = max(ok, key=lambda k: ok[k]["samples_per_s"])
        out["peer"] = f"sb3_{best}"
        out["peer_samples_per_s"] = ok[best]["samples_per_s"]
        out["plaid_samples_per_s"] = out["plaid"]["samples_per_s"]
        out["ratio_plaid_over_sb3"] = round(
            out["plaid"]["samples_per_s"] / ok[best]["samples_per_s"], 3
        )
    print(json.dumps(out, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
