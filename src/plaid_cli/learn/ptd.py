"""PTD: the paper's Positive-Temporal-Difference actor-critic (CACLA, Van Hasselt 2012).

Reads top to bottom like the paper's method section (section 3.1, "Reinforcement
Learning": "we use the PTD update proposed by vanHasselt2012"). The update rule is the
paper's; the numbers are those of its original code (its Theano learner, RL-Framework;
the paper gives few) except where batching for two cores needed others, said below:

- *collection*: every env of the batched biped acts each step; with probability ε per env
  per step the action is exploratory, the mean plus Gaussian noise of a fixed,
  state-independent std (``noise_std`` = 0.3 normalised units = 0.15 x the joint range,
  the code; the paper's 0.1 x range is 0.2; truncated at ``noise_truncation`` = 3 σ),
  otherwise the mean itself. ε anneals linearly 0.2 -> 0.1 (paper).
- *replay*: transitions (obs, action, reward, next obs, terminal flag, exploratory flag)
  go into a preallocated ring buffer (20,000, code). A time-limit truncation is not
  terminal: its next obs is the episode's final observation, and the critic bootstraps
  through it.
- *updates*: one minibatch of ``batch_size`` per ``samples_per_update`` new samples,
  drawn uniformly from the buffer. They run in a block after each ``steps_per_iterate``
  collection steps, on ``update_threads`` threads (collection and updates each use both
  cores). Optimiser Adam (code; the paper's SGD with momentum is ``optimizer: sgd``),
  critic lr 1e-3, L2 1e-5 (code). Critic: TD(0) regression toward ``y = r * reward_scale
  + γ V'(s') (1 - done)`` (reward scale 1 - γ, code) with a target critic ``V'`` copied
  every ``target_update`` updates. Actor: with ``δ = y - V(s)``, regress the mean toward
  the stored action on the samples with δ > 0 (advantage = 1[δ > 0], the paper's PTD).
  ``actor_rows: explored_positive`` (default) uses the explored δ > 0 rows, the paper's
  "toward the explored action"; ``positive`` every δ > 0 row (a non-explored row's action
  is the mean it was collected with, so those rows pull the mean back toward the older
  policies in the buffer).
- *batching* (plaid's, not the code's): minibatches of 256 per 16 new samples (each
  sample replayed 16 times on average; the code: 32 per 8, 4 times), the target copied
  every 50 updates (code: 500) and actor lr 3e-4 (code: 1e-4). On flat ground
  (``benchmarks/time_to_walk.py``, figures in the README): with the code's 32 / 8 / 500 /
  1e-4 and every δ > 0 row the walker still fell within 3.3-4.5 s after 500k samples;
  with these and the explored rows it walks after 155k-173k samples (seeds 0 and 1).
  The code's numbers stay settable:
  ``batch_size=32 samples_per_update=8 target_update=500 actor_lr=1e-4
  actor_rows=positive``.
"""

from __future__ import annotations

import copy
import time
from typing import Any, Literal

import numpy as np
import torch
from pydantic import Field, ValidationInfo, field_validator
from pydantic_core import PydanticCustomError

from ..limits import (BUFFER_SAMPLES_MAX, LEARNING_RATE_MAX, MINIBATCH_MAX, ROLLOUT_SAMPLES_MAX,
                      SAMPLES_MAX, STD_MAX, UPDATES_MAX)
from ..policy.networks import ActorCritic
from ..sim.vec import StepResult, VecBiped
from .base import Learner, LearnerSettings, torch_threads
from .buffer import RingBuffer
from .rollout import Step


class PTDSettings(LearnerSettings):
    """PTD hyperparameters; defaults are the paper's original code's unless said."""

    steps_per_iterate: int = Field(
        32, ge=1, le=ROLLOUT_SAMPLES_MAX,
        description="env steps (of all envs) collected before a block of updates"
    )
    buffer_size: int = Field(20_000, ge=1, le=BUFFER_SAMPLES_MAX,
                             description="replay capacity, samples (code)")
    batch_size: int = Field(256, ge=1, le=MINIBATCH_MAX,
                            description="samples per minibatch update (code: 32)")
    samples_per_update: int = Field(16, ge=1, le=ROLLOUT_SAMPLES_MAX,
                                    description="new samples per update (code: 8)")
    learning_starts: int = Field(
        1_000, ge=0, description="samples in the buffer before updates begin (not in paper)"
    )
    target_update: int = Field(
        50, ge=1, le=UPDATES_MAX, description="updates between target copies (code: 500)")
    actor_lr: float = Field(3e-4, gt=0, le=LEARNING_RATE_MAX,
                            description="actor learning rate (code: 1e-4)")
    critic_lr: float = Field(1e-3, gt=0, le=LEARNING_RATE_MAX,
                             description="critic learning rate (code)")
    weight_decay: float = Field(1e-5, ge=0, description="L2 weight decay (code)")
    optimizer: Literal["sgd", "adam"] = Field(
        "adam", description="adam (original code) or sgd with momentum (paper)"
    )
    momentum: float = Field(0.9, ge=0, lt=1, description="SGD momentum (paper; sgd only)")
    actor_rows: Literal["positive", "explored_positive"] = Field(
        "explored_positive",
        description="rows the actor regresses on: the explored δ > 0 rows (the paper's and "
        "CACLA's rule) or every δ > 0 row (the code's reading)",
    )
    reward_scale: float | None = Field(
        None, gt=0, description="reward multiplier; None = 1 - gamma (code)"
    )
    epsilon_start: float = Field(0.2, ge=0, le=1, description="initial exploration rate")
    epsilon_end: float = Field(0.1, ge=0, le=1, description="final exploration rate")
    epsilon_anneal_samples: int = Field(
        100_000, ge=1, le=SAMPLES_MAX, description="samples (env transitions) over which ε anneals"
    )
    noise_std: float | None = Field(
        0.3, gt=0, le=STD_MAX,
        description="exploration std, normalised action units (0.3 = 0.15 x range, code; "
        "0.2 = 0.1 x range, paper); None = the policy's std",
    )
    noise_truncation: float | None = Field(
        3.0, gt=0, description="truncate exploration noise at this many σ; None = off"
    )

    @field_validator("batch_size", "learning_starts")
    @classmethod
    def _fits_the_buffer(cls, value: int, info: ValidationInfo) -> int:
        # updates wait for max(learning_starts, batch_size) samples in the buffer, which
        # never holds more than buffer_size: past it, PTD would never update
        size = info.data.get("buffer_size")
        if size is not None and value > size:
            raise PydanticCustomError(
                "beyond_buffer", "{f} = {v} is more than buffer_size = {b}, which the buffer "
                "never holds, so no update would ever run",
                {"f": info.field_name, "v": value, "b": size})
        return value

    @property
    def scale(self) -> float:
        """The reward multiplier in use (the code's 1 - γ unless set)."""
        return self.reward_scale if self.reward_scale is not None else 1.0 - self.gamma


def replay_buffer(capacity: int, obs_dim: int, act_dim: int) -> RingBuffer:
    """PTD's replay memory: transitions (obs, action, reward, next obs, terminal flag,
    exploratory flag) in a ring buffer of ``capacity`` samples."""
    return RingBuffer(
        capacity,
        {"obs": (obs_dim,), "act": (act_dim,), "rew": (), "next_obs": (obs_dim,), "done": (),
         "explored": ()},
        dtypes={"explored": torch.bool},
    )


class PTD(Learner):
    """Positive-Temporal-Difference actor-critic with ε-exploration and a replay buffer."""

    name = "ptd"

    def __init__(self, policy: ActorCritic, env: VecBiped, settings: PTDSettings, seed: int = 0):
        super().__init__(policy, env, settings, seed)
        s = settings
        # the std stays fixed in PTD: only the mean (actor) and the critic are optimised
        self.actor_opt = self._make_opt(policy.actor.parameters(), s.actor_lr)
        self.critic_opt = self._make_opt(policy.critic.parameters(), s.critic_lr)
        self.target_critic = copy.deepcopy(policy.critic).requires_grad_(False)
        self.buffer = replay_buffer(s.buffer_size, env.obs_dim, env.act_dim)
        self.credit = 0  # new samples not yet paid for by an update
        self._batch = self.buffer.empty_batch(s.batch_size)  # the preallocated minibatch

    @staticmethod
    def value_scale(settings: PTDSettings) -> float:
        return settings.scale  # TD targets of the reward times reward_scale

    def _make_opt(self, params, lr: float) -> torch.optim.Optimizer:
        s: PTDSettings = self.settings
        if s.optimizer == "sgd":
            return torch.optim.SGD(params, lr=lr, momentum=s.momentum, weight_decay=s.weight_decay)
        # fused: one kernel per step for all tensors, ~2.4x faster than the per-tensor loop
        # on the CPU for these small networks (the update is the same up to rounding)
        return torch.optim.Adam(params, lr=lr, weight_decay=s.weight_decay, fused=True)

    # ------------------------------------------------------------ schedule
    def epsilon(self, samples: int | None = None) -> float:
        """Exploration probability after ``samples`` env transitions (default: now); linear
        from epsilon_start to epsilon_end over epsilon_anneal_samples, then constant.
        (Paper: 0.2 -> 0.1 over 100k iterations; one iteration = one sample here.)"""
        s: PTDSettings = self.settings
        n = self.samples if samples is None else samples
        f = min(max(n / s.epsilon_anneal_samples, 0.0), 1.0)
        return s.epsilon_start + f * (s.epsilon_end - s.epsilon_start)

    @property
    def updates_per_step(self) -> float:
        """Minibatch updates per env step: num_envs / samples_per_update (32 envs -> 4)."""
        s: PTDSettings = self.settings
        return self.env.num_envs / s.samples_per_update

    def noise_std(self) -> torch.Tensor:
        """The exploration std per action dimension (normalised units)."""
        s: PTDSettings = self.settings
        if s.noise_std is None:
            return self.policy.std().detach()
        return torch.full((self.env.act_dim,), s.noise_std)

    # ------------------------------------------------------------ collection
    @torch.no_grad()
    def explore(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised actions for obs (N, OBS_DIM) and which rows explored (ε-greedy around
        the mean, truncated Gaussian noise of ``noise_std``); clamped to [-1, 1], the joint
        range the env clips to, so the stored action is the applied one."""
        s: PTDSettings = self.settings
        g = self.generator
        mean = self.policy.mean(obs)
        explored = torch.rand(mean.shape[0], generator=g) < self.epsilon()
        noise = torch.randn(mean.shape, generator=g)
        if s.noise_truncation is not None:  # resample beyond the truncation (code: 3σ)
            bad = noise.abs() > s.noise_truncation
            while bad.any():
                noise[bad] = torch.randn(int(bad.sum()), generator=g)
                bad = noise.abs() > s.noise_truncation
        a = torch.where(explored.unsqueeze(-1), mean + self.noise_std() * noise, mean)
        return a.clamp_(-1.0, 1.0), explored

    @staticmethod
    def next_obs(r: StepResult) -> torch.Tensor:
        """s' per env: the final observation where an episode ended (time limits bootstrap
        through it; terminal rows do not bootstrap at all), else the new observation."""
        if r.final_obs is None:
            return torch.as_tensor(r.obs)
        done = r.done[:, None]
        return torch.as_tensor(np.where(done, r.final_obs, r.obs).astype(np.float32))

    # ------------------------------------------------------------ iterate
    def iterate(self) -> dict[str, float]:
        """Collect ``steps_per_iterate`` steps of every env (1 torch thread; MuJoCo has the
        cores), then run the updates those samples pay for (``credit //
        samples_per_update``, counted once the buffer holds ``learning_starts``) in one
        block on ``update_threads`` threads."""
        s: PTDSettings = self.settings
        T, N = s.steps_per_iterate, self.env.num_envs
        t0 = time.perf_counter()
        eps0 = self.epsilon()
        sums = self._collect(T)
        tu = time.perf_counter()
        metrics = self._update_block()
        t_end = time.perf_counter()
        dt = t_end - t0
        metrics.update(self.stats.drain())
        metrics.update(
            {
                "charts/epsilon": eps0,
                "charts/explored_fraction": sums["explored"] / (T * N),
                "charts/samples_per_s": T * N / dt,
                "charts/update_fraction": (t_end - tu) / dt,
                "charts/buffer_size": float(len(self.buffer)),
                "charts/std": float(self.noise_std().mean()),
                "charts/mean_reward": sums["reward"] / (T * N),
            }
        )
        return metrics

    def _collect(self, steps: int) -> dict[str, float]:
        """``steps`` steps of every env into the replay buffer, earning update credit once
        the buffer is big enough; returns the sums of the rewards and of the exploratory
        actions."""
        s: PTDSettings = self.settings
        sums = {"reward": 0.0, "explored": 0.0}

        def record(step: Step) -> None:
            r, explored = step.result, step.info
            rew = torch.as_tensor(r.reward, dtype=torch.float32)
            self.buffer.add(
                obs=step.obs, act=step.action, rew=rew, next_obs=self.next_obs(r),
                done=torch.as_tensor(r.terminated, dtype=torch.float32), explored=explored,
            )
            sums["reward"] += float(rew.sum())
            sums["explored"] += float(explored.sum())
            self.samples += self.env.num_envs  # each step: ε follows it
            if len(self.buffer) >= max(s.learning_starts, s.batch_size):
                self.credit += self.env.num_envs

        seen = self.rollout.collect(steps, self.explore, record)
        self.policy.update_norm(seen.obs)  # fold the new observations into the input statistics
        return sums

    def _update_block(self) -> dict[str, float]:
        """The minibatch updates the credit pays for; their mean losses."""
        s: PTDSettings = self.settings
        acc = {"critic": 0.0, "actor": 0.0, "explored": 0.0, "positive": 0.0, "value": 0.0,
               "actor_samples": 0.0, "batch": 0.0}
        n_upd = n_actor = 0
        if self.credit >= s.samples_per_update:
            with torch_threads(s.update_threads):
                while self.credit >= s.samples_per_update:
                    self.credit -= s.samples_per_update
                    m = self.update()
                    n_upd += 1
                    n_actor += m["actor_samples"] > 0
                    for k in acc:
                        acc[k] += m[k]
        return {
            "losses/critic": acc["critic"] / max(n_upd, 1),
            "losses/actor": acc["actor"] / max(n_actor, 1),
            # of the rows the actor could use (explored ones / all), those with δ > 0
            "losses/positive_fraction": acc["positive"] / max(acc["explored"], 1.0),
            "losses/actor_fraction": acc["actor_samples"] / max(acc["batch"], 1.0),
            "losses/value": acc["value"] / max(n_upd, 1),
            "losses/minibatches": float(n_upd),
        }

    # ------------------------------------------------------------ updates
    @torch.no_grad()
    def td_target(
        self, rew: torch.Tensor, next_obs: torch.Tensor, done: torch.Tensor
    ) -> torch.Tensor:
        """y = r * reward_scale + γ V'(s') (1 - done), V' the target critic (code)."""
        s: PTDSettings = self.settings
        c, t = self.policy._inputs(next_obs)
        v_next = self.target_critic(c, t).squeeze(-1)
        return rew * s.scale + s.gamma * v_next * (1.0 - done)

    def _critic_step(
        self, obs: torch.Tensor, rew: torch.Tensor, next_obs: torch.Tensor, done: torch.Tensor
    ) -> tuple[float, torch.Tensor, torch.Tensor]:
        """One TD(0) regression step of the critic (loss ½(y - V(s))², paper eq.).
        Returns the loss, δ = y - V(s) before the step, and V(s)."""
        y = self.td_target(rew, next_obs, done)
        v = self.policy.value(obs)
        loss = 0.5 * ((y - v) ** 2).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        v = v.detach()
        return float(loss.detach()), y - v, v

    def _actor_step(self, obs: torch.Tensor, act: torch.Tensor, positive: torch.Tensor) -> float:
        """One regression step of the mean toward ``act`` on the rows where ``positive``
        (the rows ``actor_rows`` picks: the PTD advantage 1[δ > 0]); MSE over those rows.
        Returns the loss (0.0, and no step, when no row is positive)."""
        if not bool(positive.any()):
            return 0.0
        o, a = obs[positive], act[positive]
        loss = ((self.policy.mean(o) - a) ** 2).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return float(loss.detach())

    def update(self, index: torch.Tensor | None = None) -> dict[str, float]:
        """One minibatch update (critic, then actor from the same δ, as CACLA) on buffer
        rows ``index`` (default: batch_size uniform draws); copies the target critic every
        target_update updates."""
        s: PTDSettings = self.settings
        buf = self.buffer
        if index is None:
            index = buf.sample_index(s.batch_size, self.generator)
        # into the preallocated minibatch where it fits
        b = buf.gather(index, out=self._batch if index.shape[0] == s.batch_size else None)
        c_loss, delta, v = self._critic_step(b["obs"], b["rew"], b["next_obs"], b["done"])
        positive = delta > 0
        expl = b["explored"]
        train = positive & expl if s.actor_rows == "explored_positive" else positive
        a_loss = self._actor_step(b["obs"], b["act"], train)
        self.updates += 1
        if self.updates % s.target_update == 0:
            self.target_critic.load_state_dict(self.policy.critic.state_dict())
        return {
            "critic": c_loss, "actor": a_loss, "value": float(v.mean()),
            "explored": float(expl.sum()), "positive": float((positive & expl).sum()),
            "actor_samples": float(train.sum()), "batch": float(index.shape[0]),
        }

    # ------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        return {
            **super().state_dict(),
            "actor_optimizer": self.actor_opt.state_dict(),
            "critic_optimizer": self.critic_opt.state_dict(),
            "target_critic": {k: v.clone() for k, v in self.target_critic.state_dict().items()},
            "buffer": self.buffer.state_dict(),
            "credit": self.credit,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.actor_opt.load_state_dict(state["actor_optimizer"])
        self.critic_opt.load_state_dict(state["critic_optimizer"])
        self.target_critic.load_state_dict(state["target_critic"])
        self.buffer.load_state_dict(state["buffer"])
        self.credit = int(state["credit"])
