"""Input injection (Berseth et al. 2018, section 5.2 and the appendix): add feature groups to a policy
without changing what it computes.

The new network is the old design plus the new input branch. Every old weight is copied;
the new branch's own layers (conv1d and dense of the terrain branch) are initialised
randomly, so gradients reach them; the weights that connect the branch into the old
hidden layers are set to exactly 0 (``init="zero"``, the paper), so at injection the new
policy and its critic compute exactly the old functions. ``init="small"`` uses the
original code's 0.01 x random instead, which changes the function slightly.

The observation normaliser keeps the old statistics for the old inputs and starts the
new ones fresh (mean 0, variance 1, sample count 0), so they adapt from the first
observations. The forward pass applies the old inputs' columns as their own linear map
(``networks.Trunk``), so the injected policy's outputs are bit-identical to the old ones.
"""

from __future__ import annotations

from typing import Literal, Sequence

import torch

from ..errors import ConfigError
from ..sim import observations as obs_mod
from .networks import ActorCritic, NetworkSpec

SMALL_INIT = 0.01


def inject(
    policy: ActorCritic,
    features: Sequence[str],
    init: Literal["zero", "small"] = "zero",
    seed: int = 0,
) -> ActorCritic:
    """A new policy that also reads ``features`` and computes what ``policy`` computes."""
    features = tuple(features)
    unknown = [f for f in features if f not in obs_mod.GROUP_SIZE]
    if unknown:
        raise ConfigError(
            f"cannot inject unknown feature group(s) {unknown}; known groups are "
            f"{list(obs_mod.GROUP_ORDER)}"
        )
    present = [f for f in features if f in policy.spec.features]
    if present:
        raise ConfigError(
            f"the policy already reads {present}; it reads {list(policy.spec.features)}, "
            "so there is nothing to inject"
        )
    if init not in ("zero", "small"):
        raise ConfigError(f"injection init must be 'zero' or 'small', not {init!r}")
    if features != ("terrain",):
        raise ConfigError(f"plaid can inject the 'terrain' group only (asked: {list(features)})")
    old_spec = policy.spec
    spec: NetworkSpec = old_spec.with_features(old_spec.features + features)
    torch.manual_seed(seed)
    new = ActorCritic(spec)
    nc = obs_mod.N_CHARACTER
    h1 = old_spec.hidden[0]
    with torch.no_grad():
        new.log_std.copy_(policy.log_std)
        for name in ("actor", "critic"):
            old_t, new_t = getattr(policy, name), getattr(new, name)
            # columns of the old inputs are the old weights; the new columns connect the
            # terrain branch into the hidden layers: 0 (function kept) or small random
            for layer, n_old in ((new_t.l1, nc), (new_t.l2, h1)):
                old_layer = getattr(old_t, "l1" if layer is new_t.l1 else "l2")
                if init == "zero":
                    layer.weight[:, n_old:] = 0.0
                else:
                    layer.weight[:, n_old:] = SMALL_INIT * torch.randn_like(layer.weight[:, n_old:])
                layer.weight[:, :n_old] = old_layer.weight
                layer.bias.copy_(old_layer.bias)
            new_t.out.load_state_dict(old_t.out.state_dict())
        # normaliser: the old statistics for the old inputs; the new inputs start fresh
        # (count 0), so their statistics come from the first observations folded in and
        # are not held near mean 0 / var 1 by the old inputs' sample count
        new.norm.reset(slice(None))
        new.norm.mean[:nc] = policy.norm.mean[:nc]
        new.norm.var[:nc] = policy.norm.var[:nc]
        new.norm.count[:nc] = policy.norm.count[:nc]
    return new


def connecting_weights(policy: ActorCritic) -> list[torch.Tensor]:
    """The weights that connect the terrain branch into the hidden layers (for tests and
    for checking that gradients reach the injected inputs)."""
    nc, h1 = obs_mod.N_CHARACTER, policy.spec.hidden[0]
    out = []
    for t in (policy.actor, policy.critic):
        out += [t.l1.weight[:, nc:], t.l2.weight[:, h1:]]
    return out
