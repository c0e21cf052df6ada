"""Actor-critic networks: blind and sighted (Berseth et al. 2018, section 5 and appendix).

- *blind*: an MLP 512 x 256, ReLU, linear output, reading the ``character`` features;
- *sighted*: the blind design plus a terrain branch (conv1d over the 50 heights, 8 filters
  of width 3, then dense 32, ReLU) whose output is concatenated into *both* hidden layers.

The actor and the critic are two such networks. The policy is Gaussian with a
state-dependent mean and a state-independent standard deviation, both in *normalised*
action units: ``a_env = mid + half * a`` maps [-1, 1] onto each joint's range, so the
paper's exploration std of 0.1 x range is ``init_std = 0.2``.

Because a sighted network whose terrain weights into the hidden layers are zero computes
exactly the blind network's function, input injection (``policy/inject.py``) only adds
columns. Every network reads the *full* observation of the env and selects its own feature
groups, so a blind expert and a sighted student read one observation in distillation.

``action_prior = "reference"`` (default) adds the reference clip's pose at the observed
phase to the mean (a feed-forward term; the network learns the feedback), computed by
``sim.actions.reference_prior``, which the Gymnasium env's residual actions share. It is not in the
paper, whose policies output PD targets directly ("none"); it shortens learning to walk
from hours to minutes on a CPU, and is recorded in every artifact's network spec.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import nn
from torch.nn import functional as F

from ..limits import HIDDEN_WIDTH_MAX, STD_MAX
from ..sim import actions as sim_actions, biped, observations as obs_mod

ACT_DIM = len(biped.JOINTS)
Width = Annotated[int, Field(ge=1, le=HIDDEN_WIDTH_MAX)]
"""Units of a layer (bounded: two hidden layers of 10^8 units would be a 20 GB network)."""


class NetworkSpec(BaseModel):
    """The design of an actor-critic; stored in every policy artifact. Its sizes are
    bounded (:mod:`plaid_cli.limits`), so a design that cannot be allocated is refused
    before a network is built."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    features: tuple[str, ...] = Field(("character",), description="observation groups read")
    hidden: tuple[Width, Width] = Field((512, 256), description="hidden layer sizes (paper)")
    terrain_filters: Width = Field(8, description="conv1d filters of the terrain branch")
    terrain_kernel: int = Field(3, ge=1, le=obs_mod.N_TERRAIN, description="conv1d width")
    terrain_dense: Width = Field(32, description="dense units of the terrain branch")
    init_std: float = Field(0.2, gt=0, le=STD_MAX, description="initial std, normalised units")
    action_prior: Literal["none", "reference"] = "reference"

    @property
    def sighted(self) -> bool:
        return "terrain" in self.features

    def with_features(self, features) -> "NetworkSpec":
        return self.model_copy(update={"features": obs_mod.check_groups(features)})


def normalize_spec(spec: NetworkSpec) -> NetworkSpec:
    """Canonical feature order, validated (raises ConfigError on unknown groups)."""
    return spec.with_features(spec.features)


class RunningNorm(nn.Module):
    """Running mean / variance of the inputs (parallel Welford), saved with the policy.

    Each input keeps its own sample count, so inputs added by injection start fresh
    (count 0: their statistics are those of the first batch folded in) while the old
    inputs keep theirs.
    """

    def __init__(self, dim: int, clip: float = 10.0):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.full((dim,), 1e-4, dtype=torch.float64))
        self.clip = clip

    def reset(self, rows: slice) -> None:
        """Forget the statistics of inputs ``rows`` (mean 0, var 1, count 0)."""
        with torch.no_grad():
            self.mean[rows], self.var[rows], self.count[rows] = 0.0, 1.0, 0.0

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, x.shape[-1]).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0, unbiased=False)
        tot = self.count + n
        delta = b_mean - self.mean
        self.mean += delta * n / tot
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / tot
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        std = torch.sqrt(self.var + 1e-8).to(x.dtype)
        return torch.clamp((x - self.mean.to(x.dtype)) / std, -self.clip, self.clip)


class Trunk(nn.Module):
    """One MLP (actor or critic), with the terrain branch concatenated into both layers."""

    def __init__(self, n_out: int, spec: NetworkSpec):
        super().__init__()
        h1, h2 = spec.hidden
        extra = spec.terrain_dense if spec.sighted else 0
        self.sighted = spec.sighted
        if spec.sighted:
            self.conv = nn.Conv1d(1, spec.terrain_filters, spec.terrain_kernel)
            n_conv = spec.terrain_filters * (obs_mod.N_TERRAIN - spec.terrain_kernel + 1)
            self.dense = nn.Linear(n_conv, spec.terrain_dense)
        self.l1 = nn.Linear(obs_mod.N_CHARACTER + extra, h1)
        self.l2 = nn.Linear(h1 + extra, h2)
        self.out = nn.Linear(h2, n_out)

    @staticmethod
    def _layer(layer: nn.Linear, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``layer(cat([x, z]))`` as the blind layer on ``x`` plus the branch's own term.

        The columns that read ``x`` are applied as a linear map of their own (a contiguous
        copy, the very shape and layout of the blind network's weight) to a contiguous
        ``x`` (the character columns of the inputs are a strided view, and a strided
        input can take another GEMM path: at batch size 3 its sums differed in the last
        bit on one CPU), so with the branch's columns at zero (input injection) the result
        is bit-identical to the blind network's on any backend, batch size and thread
        count: the added term is exactly 0.
        """
        n = x.shape[-1]
        w = layer.weight
        return F.linear(x.contiguous(), w[:, :n].contiguous(), layer.bias) + F.linear(z, w[:, n:])

    def forward(self, c: torch.Tensor, t: torch.Tensor | None) -> torch.Tensor:
        if self.sighted:
            z = torch.relu(self.dense(torch.relu(self.conv(t.unsqueeze(1))).flatten(1)))
            h = torch.relu(self._layer(self.l1, c, z))
            h = torch.relu(self._layer(self.l2, h, z))
        else:
            h = torch.relu(self.l2(torch.relu(self.l1(c))))
        return self.out(h)


class ActorCritic(nn.Module):
    """Gaussian actor and value critic over the feature groups of ``spec``."""

    def __init__(self, spec: NetworkSpec | None = None):
        super().__init__()
        spec = normalize_spec(spec or NetworkSpec())
        self.spec = spec
        self.register_buffer("index", torch.as_tensor(obs_mod.select_index(spec.features)))
        self.norm = RunningNorm(len(self.index))
        self.actor = Trunk(ACT_DIM, spec)
        self.critic = Trunk(1, spec)
        self.log_std = nn.Parameter(torch.full((ACT_DIM,), math.log(spec.init_std)))
        mid = torch.as_tensor(sim_actions.JOINT_MID, dtype=torch.float32)
        self.register_buffer("action_mid", mid)
        self.register_buffer(
            "action_half", torch.as_tensor(sim_actions.JOINT_HALF, dtype=torch.float32))
        if spec.action_prior == "reference":
            self.register_buffer("prior", torch.as_tensor(sim_actions.prior_table()))
        else:
            self.prior = None
        # small last layers: the initial mean is the prior, the initial value near 0
        with torch.no_grad():
            self.actor.out.weight.mul_(0.01)
            self.actor.out.bias.zero_()

    # -- inputs
    @property
    def obs_dim(self) -> int:
        return obs_mod.OBS_DIM

    def _inputs(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        x = self.norm(obs.index_select(-1, self.index))
        c = x[..., : obs_mod.N_CHARACTER]
        t = x[..., obs_mod.N_CHARACTER :] if self.spec.sighted else None
        return c, t

    def _prior(self, obs: torch.Tensor) -> torch.Tensor | float:
        if self.prior is None:
            return 0.0
        return sim_actions.reference_prior(self.prior, obs)

    def update_norm(self, obs: torch.Tensor) -> None:
        """Fold observations (…, OBS_DIM) into the running input statistics."""
        self.norm.update(obs.index_select(-1, self.index))

    # -- outputs (normalised action units)
    def mean(self, obs: torch.Tensor) -> torch.Tensor:
        c, t = self._inputs(obs)
        return self.actor(c, t) + self._prior(obs)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        c, t = self._inputs(obs)
        return self.critic(c, t).squeeze(-1)

    def mean_and_value(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``mean(obs)`` and ``value(obs)`` with the inputs normalised once, for rollouts."""
        c, t = self._inputs(obs)
        return self.actor(c, t) + self._prior(obs), self.critic(c, t).squeeze(-1)

    def std(self) -> torch.Tensor:
        return self.log_std.exp()

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.mean(obs), self.std())

    def to_env(self, a: torch.Tensor) -> torch.Tensor:
        """Normalised actions -> PD target angles (rad)."""
        return sim_actions.to_targets(a, self.action_mid, self.action_half)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """PD targets (rad) for observations (N, OBS_DIM) — the evaluation path."""
        o = torch.as_tensor(obs, dtype=torch.float32)
        a = self.mean(o)
        if not deterministic:
            a = a + self.std() * torch.randn_like(a)
        return self.to_env(a).numpy().astype(np.float64)
