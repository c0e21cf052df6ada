"""PPO with GAE, clipped objective and minibatch epochs (Schulman et al. 2017).

Reads top to bottom like CleanRL's ``ppo_continuous_action.py``: collect ``horizon``
steps from every env of the batched biped, compute GAE advantages (time-limit
truncations bootstrap from the value of the final observation), then ``epochs`` passes of
shuffled minibatches over the clipped surrogate, a value regression and an optional
entropy bonus, with early stopping on the approximate KL.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from pydantic import Field

from ..limits import EPOCHS_MAX, LEARNING_RATE_MAX, MINIBATCH_MAX, STD_MAX
from ..policy.networks import ActorCritic
from ..sim.vec import VecBiped
from .base import Horizon, Learner, LearnerSettings, torch_threads
from .rollout import Step


class PPOSettings(LearnerSettings):
    """PPO hyperparameters; defaults tuned for the flat walker on a 2-core CPU."""

    horizon: Horizon = Field(64, description="steps per env per update")
    epochs: int = Field(5, ge=1, le=EPOCHS_MAX, description="passes over each batch")
    minibatch: int = Field(512, ge=8, le=MINIBATCH_MAX, description="samples per gradient step")
    lr: float = Field(3e-4, gt=0, le=LEARNING_RATE_MAX, description="Adam learning rate")
    lam: float = Field(0.95, ge=0, le=1, description="GAE lambda")
    clip: float = Field(0.2, gt=0, description="policy ratio clip")
    vf_coef: float = Field(0.5, ge=0, description="value loss weight")
    ent_coef: float = Field(0.0, ge=0, description="entropy bonus weight")
    max_grad_norm: float = Field(0.5, gt=0, description="gradient norm clip")
    target_kl: float | None = Field(0.05, gt=0, description="stop the epochs above this KL")
    min_std: float = Field(0.02, gt=0, le=STD_MAX, description="floor of the exploration std")


def gae(
    rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_value: torch.Tensor,
    gamma: float, lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns, (T, N) each. dones[t] = episode ended after step t (its
    reward already includes any truncation bootstrap), so nothing flows across it."""
    T = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(last_value)
    for t in reversed(range(T)):
        next_value = last_value if t == T - 1 else values[t + 1]
        nonterminal = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_value * nonterminal - values[t]
        last = delta + gamma * lam * nonterminal * last
        adv[t] = last
    return adv, adv + values


def clipped_loss(
    new_logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor, clip: float
) -> torch.Tensor:
    """PPO's clipped surrogate, to minimise."""
    ratio = torch.exp(new_logp - old_logp)
    return -torch.min(ratio * adv, torch.clamp(ratio, 1 - clip, 1 + clip) * adv).mean()


class PPO(Learner):
    name = "ppo"

    def __init__(self, policy: ActorCritic, env: VecBiped, settings: PPOSettings, seed: int = 0):
        super().__init__(policy, env, settings, seed)
        self.opt = torch.optim.Adam(policy.parameters(), lr=settings.lr, eps=1e-5)

    @staticmethod
    def value_scale(settings: PPOSettings) -> float:
        return 1.0  # the critic regresses returns of the reward as it is

    #: the exploration noise of one collection, drawn in bulk (``_draw_noise``), one
    #: (N, ACT_DIM) slice per step, and the std it is scaled by (fixed while collecting)
    _noise = None
    _std = None

    def _draw_noise(self, steps: int) -> None:
        """Draw the collection's noise at once where that is the per-step draws' stream.

        torch's CPU normal sampler fills blocks of 16 numbers and redoes a last, partial
        block, so ``steps`` draws of N x ACT_DIM numbers are one draw of all of them, to
        the bit and with the generator left in the same state, exactly when N x ACT_DIM
        is a multiple of 16 (N = 16, 32, 48, ... with 11 joints). Other sizes keep one
        draw per step: the random stream, and so every result, is the same either way.
        """
        n, a = self.env.num_envs, self.env.act_dim
        self._std = self.policy.std().detach()
        self._noise = (iter(torch.randn((steps, n, a), generator=self.generator))
                       if (n * a) % 16 == 0 else None)

    def _act(self, obs: torch.Tensor) -> tuple[torch.Tensor, tuple]:
        """A sample of the policy's Gaussian, with its mean (for the log-probability, taken
        once per rollout) and the critic's values of ``obs``: one pass of the inputs for
        both networks."""
        mean, value = self.policy.mean_and_value(obs)
        if self._noise is not None:
            noise = next(self._noise)
        else:
            noise = torch.randn(mean.shape, generator=self.generator)
        std = self._std if self._std is not None else self.policy.std()
        return mean + std * noise, (mean, value)

    def iterate(self) -> dict[str, float]:
        s: PPOSettings = self.settings
        pol = self.policy
        T, N = s.horizon, self.env.num_envs
        t0 = time.perf_counter()
        mean_buf, val_buf = torch.zeros((T, N, self.env.act_dim)), torch.zeros((T, N))
        rew_buf, done_buf = torch.zeros((T, N)), torch.zeros((T, N))

        def record(step: Step) -> None:
            t, r = step.t, step.result
            mean_buf[t], val_buf[t] = step.info
            rew = rew_buf[t]
            rew.copy_(torch.from_numpy(r.reward))  # float32, rounded as as_tensor rounds
            if r.final_obs is not None:
                if r.truncated.any():  # time limit: the episode would go on; bootstrap
                    idx = np.flatnonzero(r.truncated)
                    fin = torch.from_numpy(r.final_obs[idx])
                    rew[idx] += s.gamma * pol.value(fin)
                done_buf[t].copy_(torch.from_numpy(r.terminated | r.truncated))
            # (no episode ended: done_buf[t] keeps its zeros)

        self._draw_noise(T)
        try:
            seen = self.rollout.collect(T, self._act, record)
        finally:
            self._noise = self._std = None
        with torch.no_grad():
            last_value = pol.value(self.rollout.obs)
            # the behaviour policy's log-probabilities, for the whole rollout at once (the
            # checks are the env's: it refuses non-finite actions)
            logp_buf = torch.distributions.Normal(
                mean_buf, pol.std(), validate_args=False).log_prob(seen.action).sum(-1)
        t_collect = time.perf_counter() - t0
        adv, ret = gae(rew_buf, val_buf, done_buf, last_value, s.gamma, s.lam)

        with torch_threads(s.update_threads):
            metrics = self._update(
                seen.obs.reshape(T * N, -1), seen.action.reshape(T * N, -1),
                logp_buf.reshape(-1), adv.reshape(-1), ret.reshape(-1),
            )
            # after the update, so that the old log-probabilities above stay exact
            pol.update_norm(seen.obs)
        self.samples += T * N  # counted once updated: an interrupted iteration is redone
        self.updates += 1
        dt = time.perf_counter() - t0
        metrics.update(self.stats.drain())
        metrics.update(
            {
                "charts/samples_per_s": T * N / dt,
                "charts/collect_fraction": t_collect / dt,
                "charts/std": float(pol.std().mean().detach()),
                "charts/mean_reward": float(rew_buf.mean()),
            }
        )
        return metrics

    def _update(self, obs, act, old_logp, adv, ret) -> dict[str, float]:
        s: PPOSettings = self.settings
        pol = self.policy
        n = obs.shape[0]
        mb = min(s.minibatch, n)
        stats = {"losses/policy": 0.0, "losses/value": 0.0, "losses/entropy": 0.0,
                 "losses/approx_kl": 0.0, "losses/clipfrac": 0.0}
        steps = 0
        stop = False
        for _ in range(s.epochs):
            perm = torch.randperm(n, generator=self.generator)
            for start in range(0, n - mb + 1, mb):
                i = perm[start : start + mb]
                dist = pol.dist(obs[i])
                logp = dist.log_prob(act[i]).sum(-1)
                a = adv[i]
                a = (a - a.mean()) / (a.std() + 1e-8)
                pg = clipped_loss(logp, old_logp[i], a, s.clip)
                v_loss = 0.5 * ((pol.value(obs[i]) - ret[i]) ** 2).mean()
                ent = dist.entropy().sum(-1).mean()
                loss = pg + s.vf_coef * v_loss - s.ent_coef * ent
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(pol.parameters(), s.max_grad_norm)
                self.opt.step()
                with torch.no_grad():
                    pol.log_std.clamp_(min=float(np.log(s.min_std)))
                    log_ratio = logp.detach() - old_logp[i]
                    kl = float(((log_ratio.exp() - 1) - log_ratio).mean())
                    clipfrac = float(((log_ratio.exp() - 1).abs() > s.clip).float().mean())
                for k, v in (("losses/policy", pg.item()), ("losses/value", v_loss.item()),
                             ("losses/entropy", ent.item()), ("losses/approx_kl", kl),
                             ("losses/clipfrac", clipfrac)):
                    stats[k] += v
                steps += 1
                if s.target_kl is not None and kl > s.target_kl:
                    stop = True
                    break
            if stop:
                break
        out = {k: v / max(steps, 1) for k, v in stats.items()}
        out["losses/minibatches"] = float(steps)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "optimizer": self.opt.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.opt.load_state_dict(state["optimizer"])
