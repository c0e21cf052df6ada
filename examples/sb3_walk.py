"""Stable-Baselines3 PPO learns to walk on plaid's residual-action env; plaid judges it.

An outside learner, used as its own users use it: SB3's ``PPO("MlpPolicy", ...)`` with
all its default hyperparameters except the env count (``--n-envs``, default 1) and the
network size (``net_arch=[512, 256]``, the paper's), on ``plaid/Biped2D-Flat-v0`` with
``action_mode="residual"`` (the action is an offset from the reference clip's pose at the
current phase, ``--residual-scale`` joint half ranges per unit, default 0.5) and blind
features (``character``), its envs batched in plaid's SB3 VecEnv
(``plaid_cli.sb3.PlaidVecEnv``; ``--vec-env dummy`` for SB3's ``make_vec_env``, which
learns the same weights, step by step slower). Nothing of plaid's own learners is used. ``--ppo KEY=VALUE`` changes one
of SB3's PPO settings: ``--ppo gamma=0.95`` (the task's discount, the paper's and plaid's,
where SB3's default is 0.99) walked in a quarter to a half of the samples (README).

Every ``--eval-every`` seconds of training the current SB3 policy is evaluated by plaid's
own evaluator, ``plaid_cli.evaluate.evaluate(policy, "flat", episodes=10, seconds=20)``
(the SB3 policy's deterministic action, turned into PD targets by the env's own residual
arithmetic), and tested with the walking criterion of ``benchmarks/time_to_walk.py``
(``WalkCriterion``: no falls, speed within 20 % of 1 m/s, avg_reward >= 0.7). Training
stops at the first success, or after ``--budget`` seconds of training (evaluations
excluded, as in ``time_to_walk.py``). Prints JSON: ``walked`` (true / false), ``samples``
and ``wall_s`` at the first success (null if not reached), ``evaluation`` (the figures at
success or at the end), every evaluation, the training totals and SB3's settings; one
progress line per evaluation goes to stderr.

Usage (``pip install -e ".[sb3]"`` first):

    python examples/sb3_walk.py [--budget 600] [--eval-every 30] [--n-envs 1] [--seed 0]
        [--vec-env plaid|dummy]
        [--residual-scale 0.5] [--ppo KEY=VALUE ...] [--normalize]

``--n-steps``, ``--max-samples``, ``--eval-episodes`` and ``--eval-seconds`` exist for a
quick smoke run; a measurement leaves them at their defaults (SB3's ``n_steps``, and the
criterion's 10 episodes of 20 s).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import asdict

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402

try:
    import stable_baselines3
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize
except ImportError:
    sys.exit(
        "examples/sb3_walk.py needs Stable-Baselines3, which is not installed; install it "
        'with: pip install -e ".[sb3]" (or pip install stable-baselines3)'
    )

import mujoco  # noqa: E402
import torch  # noqa: E402

import plaid_cli.sim  # noqa: E402,F401  (registers the env ids)
from plaid_cli.evaluate import WalkCriterion, evaluate  # noqa: E402
from plaid_cli.sb3 import PlaidVecEnv  # noqa: E402
from plaid_cli.sim import actions, observations as obs_mod  # noqa: E402
from plaid_cli.sim.tasks import get_task  # noqa: E402

TASK = "flat"
FEATURES = ("character",)
NET_ARCH = [512, 256]
FIGURES = ("avg_reward", "speed", "falls", "joint_error", "time_survived", "distance")
PPO_SETTINGS = ("learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda",
                "ent_coef", "vf_coef", "max_grad_norm", "target_kl")


class ResidualSB3Policy:
    """An SB3 model as a plaid policy: ``act(full observations) -> PD targets (rad)``.

    It reads the env's features out of plaid's full observation, takes SB3's deterministic
    action (clipped to the action space, as SB3 does when it steps an env) and applies
    the residual env's own arithmetic (``sim.actions.residual_targets``)."""

    def __init__(self, model, features=FEATURES, residual_scale: float = 1.0, normalizer=None):
        self.model = model
        self.index = obs_mod.select_index(features)
        self.residual_scale = residual_scale
        self.normalizer = normalizer  # a VecNormalize whose statistics the model sees

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = obs[:, self.index]
        if self.normalizer is not None:
            x = self.normalizer.normalize_obs(x)
        a, _ = self.model.predict(x, deterministic=True)
        return actions.residual_targets(obs, a, self.residual_scale)


def figures(r: dict) -> dict:
    return {k: (round(r[k], 4) if isinstance(r[k], float) else r[k]) for k in FIGURES}


class WalkCheck(BaseCallback):
    """Training clock (evaluations excluded), periodic evaluations, stop on success."""

    def __init__(self, policy: ResidualSB3Policy, budget: float, eval_every: float,
                 eval_kw: dict):
        super().__init__()
        self.walker, self.budget, self.eval_every, self.eval_kw = (
            policy, budget, eval_every, eval_kw)
        self.holds = WalkCriterion().holds
        self.t0 = self.eval_s = 0.0
        self.next_eval = eval_every
        self.evaluations: list[dict] = []
        self.success: dict | None = None
        self.evaluated_updates = -1

    def train_s(self) -> float:
        return time.perf_counter() - self.t0 - self.eval_s

    def check(self) -> None:
        """Evaluate the current policy (once per policy update) and record the result."""
        updates = self.model._n_updates
        if updates == self.evaluated_updates:
            return
        self.evaluated_updates = updates
        train_s = self.train_s()
        t = time.perf_counter()
        r = evaluate(self.walker, TASK, **self.eval_kw)
        self.eval_s += time.perf_counter() - t
        row = {"samples": int(self.model.num_timesteps), "wall_s": round(train_s, 2),
               **figures(r), "holds": self.holds(r)}
        self.evaluations.append(row)
        print(f"[sb3_walk] {row['wall_s']:7.1f} s {row['samples']:>9,} samples: avg_reward "
              f"{row['avg_reward']:.3f}, speed {row['speed']:.2f} m/s, falls {row['falls']}"
              f"{' -> walks' if row['holds'] else ''}", file=sys.stderr, flush=True)
        if row["holds"] and self.success is None:
            self.success = row

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()
        self.check()  # the untrained policy (the reference pose alone), as time_to_walk does

    def _on_rollout_start(self) -> None:  # right after an update: a new policy
        if self.success is None and self.train_s() >= self.next_eval:
            self.next_eval = self.train_s() + self.eval_every
            self.check()

    def _on_step(self) -> bool:
        return self.success is None and self.train_s() < self.budget


def ppo_setting(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` for one of SB3 PPO's keyword arguments; VALUE is read as YAML."""
    import yaml

    key, sep, value = text.partition("=")
    if not sep or key not in PPO_SETTINGS:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected KEY=VALUE with KEY one of {', '.join(PPO_SETTINGS)}")
    return key, yaml.safe_load(value)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=600.0,
                    help="training seconds (evaluations excluded); default 600")
    ap.add_argument("--eval-every", type=float, default=30.0,
                    help="training seconds between evaluations; default 30")
    ap.add_argument("--n-envs", type=int, default=1, help="SB3 envs; default 1")
    ap.add_argument("--vec-env", choices=("plaid", "dummy"), default="plaid",
                    help="plaid: the envs batched (plaid_cli.sb3.PlaidVecEnv, default); "
                    "dummy: SB3's make_vec_env (a DummyVecEnv of single envs)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--residual-scale", type=float, default=0.5,
                    help="joint half ranges per unit of action; default 0.5 (1 = plaid's own "
                    "units)")
    ap.add_argument("--n-steps", type=int, default=None,
                    help="SB3 rollout steps per env (default: SB3's own, 2048); smoke runs only")
    ap.add_argument("--max-samples", type=int, default=10**12,
                    help="stop after this many samples too (SB3 total_timesteps)")
    ap.add_argument("--normalize", action="store_true",
                    help="wrap the envs in SB3's VecNormalize (observations only), as RL Zoo "
                    "does for MuJoCo envs; the evaluation reads the same statistics")
    ap.add_argument("--ppo", type=ppo_setting, action="append", default=[], metavar="KEY=VALUE",
                    help="change one of SB3 PPO's settings (repeatable; a measurement of "
                    "SB3's defaults leaves them alone): e.g. --ppo gamma=0.95, the task's discount")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--eval-seconds", type=float, default=20.0)
    args = ap.parse_args(argv)
    for name in ("budget", "eval_every", "residual_scale", "eval_seconds"):
        if not getattr(args, name) > 0:
            ap.error(f"--{name.replace('_', '-')} must be positive")
    for name in ("n_envs", "max_samples", "eval_episodes"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1")
    if args.n_steps is not None and args.n_steps < 2:
        ap.error("--n-steps must be at least 2")

    env_kwargs = {"features": FEATURES, "action_mode": "residual",
                  "residual_scale": args.residual_scale}
    torch.manual_seed(args.seed)
    if args.vec_env == "plaid":
        venv = PlaidVecEnv(args.n_envs, TASK, **env_kwargs)
    else:
        venv = make_vec_env(get_task(TASK).env_id, n_envs=args.n_envs, seed=args.seed,
                            env_kwargs=env_kwargs)
    if args.normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False)
    ppo_kw = {} if args.n_steps is None else {"n_steps": args.n_steps}
    ppo_kw.update(args.ppo)
    model = PPO("MlpPolicy", venv, policy_kwargs={"net_arch": NET_ARCH}, seed=args.seed,
                verbose=0, **ppo_kw)
    walker = ResidualSB3Policy(model, FEATURES, args.residual_scale,
                               venv if args.normalize else None)
    eval_kw = {"episodes": args.eval_episodes, "seconds": args.eval_seconds}
    cb = WalkCheck(walker, args.budget, args.eval_every, eval_kw)
    try:
        model.learn(total_timesteps=args.max_samples, callback=cb)
        if cb.success is None:
            cb.check()  # the figures at the end of the budget (if the policy changed)
    finally:
        venv.close()
    train_s = cb.train_s()

    last = cb.evaluations[-1]
    out = {
        "example": "sb3_walk",
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version(), "torch": torch.__version__,
                    "mujoco": mujoco.__version__,
                    "stable_baselines3": stable_baselines3.__version__},
        "task": TASK,
        "env": {"id": get_task(TASK).env_id, **env_kwargs, "features": list(FEATURES),
                "vec_normalize": "observations" if args.normalize else None},
        "sb3": {"algo": "PPO", "policy": "MlpPolicy", "n_envs": args.n_envs,
                "vec_env": args.vec_env,
                "net_arch": NET_ARCH, "device": str(model.device),
                **{k: _plain(getattr(model, k)) for k in PPO_SETTINGS},
                "clip_range": _plain(model.clip_range(1.0))},
        "seed": args.seed,
        "budget_s": args.budget,
        "eval_every_s": args.eval_every,
        "evaluation_settings": {"task": TASK, **eval_kw},
        "criterion": asdict(WalkCriterion()),
        "walked": cb.success is not None,
        "samples": cb.success["samples"] if cb.success else None,
        "wall_s": cb.success["wall_s"] if cb.success else None,
        "evaluation": {k: (cb.success or last)[k] for k in FIGURES},
        "training": {"wall_s": round(train_s, 2), "samples": int(model.num_timesteps),
                     "updates": int(model._n_updates), "eval_wall_s": round(cb.eval_s, 2)},
        "evaluations": cb.evaluations,
    }
    print(json.dumps(out, indent=2))
    return out


def _plain(v):
    """A setting as JSON: numbers as they are, a schedule by its value at the start."""
    if callable(v):
        v = v(1.0)
    return v if v is None or isinstance(v, (bool, int, float, str)) else float(v)


if __name__ == "__main__":
    main()
