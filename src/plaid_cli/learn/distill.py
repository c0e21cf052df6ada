"""Multi-task DAgger distillation of experts into one student (Berseth et al. 2018, 4.2).

- The batched env's envs are split across the experts' tasks (uniformly, or
  ``prioritised``: more envs for the tasks where the student is furthest from its expert).
- In each env, the action applied comes from that task's expert with probability beta,
  else from the student; beta is annealed 1 -> 0 over ``anneal_updates`` gradient updates
  (paper: 10,000; by default 60 % of the updates the sample budget gives, so the student
  acts alone for the last 40 % whatever the budget), and the exploration noise with it.
- ``weighting="prioritised"`` moves envs to the tasks the student imitates worst; an env
  changes task only at its next reset, and every sample is labelled by the expert of the
  terrain it was taken on.
- The training target is always the task expert's action *mean* for the visited state
  (MSE on the mean, the paper; or ``loss="kl"``, the KL divergence between the expert's and
  the student's Gaussians, the paper's named future work). The critic is regressed toward
  the expert critic's value in the same step.
- Samples go to an aggregate buffer (DAgger's data aggregation, bounded to the most recent
  ``buffer_size``) from which minibatches are drawn.
- Experts may read fewer features than the student (a blind flat expert and a sighted
  incline expert into a sighted student): each network selects its own groups from one
  observation. A student that cannot read a feature an expert reads is refused.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from pydantic import Field

from ..errors import ConfigError
from ..limits import BUFFER_SAMPLES_MAX, LEARNING_RATE_MAX, MINIBATCH_MAX, UPDATES_MAX
from ..policy.networks import ActorCritic
from ..sim.tasks import get_task
from ..sim.vec import VecBiped
from .base import Horizon, Learner, LearnerSettings, torch_threads
from .buffer import RingBuffer
from .rollout import Step


class DistillSettings(LearnerSettings):
    """DAgger distillation settings."""

    horizon: Horizon = Field(32, description="env steps per env per iteration")
    updates_per_iter: int = Field(16, ge=1, le=UPDATES_MAX,
                                  description="gradient steps per iteration")
    minibatch: int = Field(512, ge=8, le=MINIBATCH_MAX, description="samples per gradient step")
    lr: float = Field(3e-4, gt=0, le=LEARNING_RATE_MAX, description="Adam learning rate")
    anneal_updates: int | None = Field(
        None, ge=1, le=UPDATES_MAX,
        description="updates for beta 1 -> 0 (paper: 10,000); default: anneal_fraction of "
        "the updates the step's sample budget gives",
    )
    anneal_fraction: float = Field(
        0.6, gt=0, le=1,
        description="with anneal_updates unset, beta reaches 0 at this fraction of the budget",
    )
    noise: float = Field(1.0, ge=0, description="exploration std, x the acting policy's std, x beta")
    loss: Literal["mse", "kl"] = Field("mse", description="mse on the mean (paper) or kl")
    critic_coef: float = Field(0.5, ge=0, description="weight of the critic regression")
    buffer_size: int = Field(100_000, ge=1000, le=BUFFER_SAMPLES_MAX,
                             description="aggregated samples kept")
    weighting: Literal["uniform", "prioritised"] = "uniform"
    min_share: float = Field(0.25, ge=0, le=1, description="prioritised: floor, x uniform share")


@dataclass
class Expert:
    task: str
    policy: ActorCritic
    sha256: str


def check_experts(student: ActorCritic, experts: list[Expert], student_name: str) -> None:
    """The student must read every feature its experts read; one expert per task."""
    tasks = [e.task for e in experts]
    if len(set(tasks)) != len(tasks):
        raise ConfigError(f"one expert per task, got tasks {tasks}")
    for e in experts:
        missing = [f for f in e.policy.spec.features if f not in student.spec.features]
        if missing:
            raise ConfigError(
                f"the student ({student_name}) reads {list(student.spec.features)} but the "
                f"{e.task} expert reads {list(e.policy.spec.features)}: it cannot imitate "
                f"an expert that sees {missing}. Inject them first, e.g. "
                f"`plaid inject {student_name} --features {','.join(missing)} -o student.pt`"
            )
        if e.policy.action_mid.shape != student.action_mid.shape or not torch.equal(
            e.policy.action_half, student.action_half
        ):
            raise ConfigError(
                f"the {e.task} expert's action space differs from the student's "
                f"({tuple(e.policy.action_mid.shape)} vs {tuple(student.action_mid.shape)})"
            )


def budget_updates(settings: DistillSettings, samples: int) -> int:
    """The gradient updates a distillation of ``samples`` env samples makes."""
    per_iter = settings.horizon * settings.num_envs
    return -(-int(samples) // per_iter) * settings.updates_per_iter


def anneal_updates_for(settings: DistillSettings, samples: int | None) -> int:
    """Updates over which beta goes 1 -> 0: ``anneal_updates`` when set, else
    ``anneal_fraction`` of the updates that ``samples`` buys (the paper's 10,000 when no
    budget is known)."""
    if settings.anneal_updates is not None:
        return settings.anneal_updates
    if samples is None:
        return 10_000
    return max(1, round(settings.anneal_fraction * budget_updates(settings, samples)))


def beta_schedule(update: int, anneal_updates: int) -> float:
    """Probability of acting with the expert: 1 at update 0, linearly to 0."""
    return float(max(0.0, 1.0 - update / anneal_updates))


def distill_loss(
    student_mean: torch.Tensor, expert_mean: torch.Tensor, student_std: torch.Tensor,
    expert_std: torch.Tensor, kind: str,
) -> torch.Tensor:
    """MSE between the means, or KL(expert || student) of the diagonal Gaussians."""
    if kind == "mse":
        return ((student_mean - expert_mean) ** 2).mean()
    var_s, var_e = student_std**2, expert_std**2
    kl = torch.log(student_std / expert_std) + (var_e + (expert_mean - student_mean) ** 2) / (
        2 * var_s
    ) - 0.5
    return kl.sum(-1).mean()


def allocation(losses: np.ndarray, n_envs: int, min_share: float) -> np.ndarray:
    """Envs per task ∝ recent loss, each at least min_share of the uniform share."""
    k = len(losses)
    w = np.maximum(np.nan_to_num(losses, nan=1.0), 1e-12)
    w = w / w.sum()
    w = np.maximum(w, min_share / k)
    w = w / w.sum()
    counts = np.floor(w * n_envs).astype(int)
    counts = np.maximum(counts, 1)
    while counts.sum() > n_envs:
        counts[np.argmax(counts)] -= 1
    while counts.sum() < n_envs:
        counts[np.argmax(w * n_envs - counts)] += 1
    return counts


class Distiller(Learner):
    """DAgger distillation; the learners' ``iterate``/``state_dict`` interface."""

    name = "distill"

    def __init__(
        self, student: ActorCritic, experts: list[Expert], env: VecBiped,
        settings: DistillSettings, seed: int = 0, samples: int | None = None,
    ):
        super().__init__(student, env, settings, seed)
        #: beta's schedule length; ``samples`` is the run's budget (see anneal_updates_for)
        self.anneal_updates = anneal_updates_for(settings, samples)
        self.experts = experts
        self.task_index = {e.task: i for i, e in enumerate(experts)}
        self._specs = {t.name: t for t in env.tasks}  # custom tasks too, for reallocation
        self.opt = torch.optim.Adam(student.parameters(), lr=settings.lr)
        # the aggregate: visited states, labelled by the expert of the task they were on
        self.buffer = RingBuffer(
            settings.buffer_size,
            {"obs": (env.obs_dim,), "mean": (env.act_dim,), "std": (env.act_dim,),
             "value": (), "task": ()},
            dtypes={"task": torch.long},
        )
        self.task_loss = np.full(len(experts), np.nan)

    # -- which env belongs to which expert
    def env_expert(self) -> np.ndarray:
        return np.array([self.task_index[t.name] for t in self.env.tasks])

    def _reallocate(self) -> None:
        s = self.settings
        if s.weighting != "prioritised" or np.isnan(self.task_loss).all():
            return
        counts = allocation(self.task_loss, self.env.num_envs, s.min_share)
        tasks = [e.task for e, c in zip(self.experts, counts) for _ in range(c)]
        for i, t in enumerate(tasks):  # each takes effect at that env's next reset
            self.env.set_task(i, self._specs.get(t) or get_task(t))

    @torch.no_grad()
    def _targets(self, obs: torch.Tensor, which: np.ndarray):
        mean = torch.zeros((obs.shape[0], self.env.act_dim))
        std = torch.zeros_like(mean)
        value = torch.zeros(obs.shape[0])
        for k, e in enumerate(self.experts):
            rows = torch.as_tensor(np.flatnonzero(which == k))
            if len(rows):
                o = obs[rows]
                mean[rows] = e.policy.mean(o)
                std[rows] = e.policy.std()
                value[rows] = e.policy.value(o)
        return mean, std, value

    def _act(self, obs: torch.Tensor, beta: float) -> tuple[torch.Tensor, torch.Tensor]:
        """Label the states with their task experts' targets (into the aggregate), then
        act: each env with its expert with probability beta, else with the student, plus
        noise (x beta). Returns the actions and which envs the experts drove."""
        s: DistillSettings = self.settings
        student = self.policy
        # the expert of the task each env is on now: a reallocated env changes task (and
        # terrain) only when it resets, which can be mid-horizon
        which = self.env_expert()
        e_mean, e_std, e_value = self._targets(obs, which)
        self.buffer.add(obs=obs, mean=e_mean, std=e_std, value=e_value,
                        task=torch.as_tensor(which))
        use_expert = torch.rand(self.env.num_envs, generator=self.generator) < beta
        mean = torch.where(use_expert[:, None], e_mean, student.mean(obs))
        std = torch.where(use_expert[:, None], e_std, student.std().expand_as(e_std))
        noise = torch.randn(mean.shape, generator=self.generator)
        return mean + s.noise * beta * std * noise, use_expert

    def iterate(self) -> dict[str, float]:
        s: DistillSettings = self.settings
        N = self.env.num_envs
        t0 = time.perf_counter()
        beta = beta_schedule(self.updates, self.anneal_updates)
        expert_acted = 0.0

        def record(step: Step) -> None:
            nonlocal expert_acted
            expert_acted += float(step.info.float().mean())

        seen = self.rollout.collect(s.horizon, lambda obs: self._act(obs, beta), record)
        self.samples += s.horizon * N
        t_collect = time.perf_counter() - t0
        with torch_threads(s.update_threads):
            metrics = self._update()
            self.policy.update_norm(seen.obs)  # this iteration's observations
        self._reallocate()
        dt = time.perf_counter() - t0
        metrics.update(self.stats.drain())
        metrics.update({
            "charts/beta": beta,
            "charts/expert_acted": expert_acted / s.horizon,
            "charts/samples_per_s": s.horizon * N / dt,
            "charts/collect_fraction": t_collect / dt,
            "charts/buffer_size": float(len(self.buffer)),
        })
        for e, loss in zip(self.experts, self.task_loss):
            metrics[f"losses/distill_{e.task}"] = float(loss)
        return metrics

    def _update(self) -> dict[str, float]:
        s = self.settings
        pol = self.policy
        tot_a = tot_c = 0.0
        per_task = np.zeros(len(self.experts))
        per_count = np.zeros(len(self.experts))
        buf = self.buffer
        for _ in range(s.updates_per_iter):
            b = buf.gather(buf.sample_index(min(s.minibatch, len(buf)), self.generator))
            mean = pol.mean(b["obs"])
            loss_a = distill_loss(mean, b["mean"], pol.std(), b["std"], s.loss)
            loss_c = ((pol.value(b["obs"]) - b["value"]) ** 2).mean()
            loss = loss_a + s.critic_coef * loss_c
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(pol.parameters(), 1.0)
            self.opt.step()
            self.updates += 1
            tot_a += loss_a.item()
            tot_c += loss_c.item()
            with torch.no_grad():
                err = ((mean - b["mean"]) ** 2).mean(-1)
                task = b["task"].numpy()
                np.add.at(per_task, task, err.numpy())
                np.add.at(per_count, task, 1)
        seen = per_count > 0
        fresh = np.where(seen, per_task / np.maximum(per_count, 1), np.nan)
        self.task_loss = np.where(
            np.isnan(self.task_loss), fresh,
            np.where(seen, 0.7 * self.task_loss + 0.3 * fresh, self.task_loss),
        )
        n = s.updates_per_iter
        return {"losses/distill": tot_a / n, "losses/critic": tot_c / n}

    def state_dict(self) -> dict[str, Any]:
        # the buffer's position and size stand beside its rows ("pos", "size": the
        # checkpoint layout distillation has always written)
        buf = self.buffer.state_dict()
        return {
            **super().state_dict(), "optimizer": self.opt.state_dict(),
            "pos": buf["ptr"], "size": buf["size"],
            "buffer": {k: buf[k] for k in self.buffer.fields},
            "task_loss": [float(x) for x in self.task_loss],
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        super().load_state_dict(st)
        self.opt.load_state_dict(st["optimizer"])
        self.buffer.load_state_dict({**st["buffer"], "ptr": st["pos"], "size": st["size"]})
        self.task_loss = np.array(st["task_loss"], dtype=float)
