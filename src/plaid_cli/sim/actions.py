"""Normalised actions and the reference-pose prior: one implementation for the policy
networks (``action_prior: reference``) and the Gymnasium env's residual actions.

Normalised action units map [-1, 1] onto each joint's range::

    target = JOINT_MID + JOINT_HALF * a        # PD target angle, rad

so ``a = 0`` is the middle of the joint's range and ``a = +-1`` its limits.

The *reference prior* is the reference clip's joint pose at the observed clip phase, in
these units (:func:`prior_table` holds it on a 1 ms phase grid, :func:`reference_prior`
interpolates it at the phase read from an observation's ``phase.sin`` / ``phase.cos``).
A policy with ``action_prior = "reference"`` outputs ``prior + net(obs)``; the residual
env takes ``a`` and applies ``prior + residual_scale * a`` (:func:`residual_targets`), so a
residual action *is* such a network's output, and a zero action tracks the clip.

The prior is computed in torch float32 on both sides, with the very operations of the
networks, so the residual env's PD targets equal a policy's bit for bit: numpy's and
torch's float32 ``atan2`` differ in the last place for about a third of all inputs, so a
numpy copy of this arithmetic would not. :func:`reference_prior` uses only tensor methods (this
module imports no torch); :func:`residual_targets`, the env's entry point, imports torch
when first called.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import biped, observations as obs_mod

JOINT_MID = (biped.JOINT_LOW + biped.JOINT_HIGH) / 2
JOINT_HALF = (biped.JOINT_HIGH - biped.JOINT_LOW) / 2
#: where the clip phase is in an observation (the full layout, or character features)
PHASE_SIN = obs_mod.INDEX["phase.sin"]
PHASE_COS = obs_mod.INDEX["phase.cos"]


def prior_table() -> np.ndarray:
    """The reference clip's joint angles in normalised units on its phase grid, (G, 11)
    float32 (a new array each call: callers may own it, e.g. as a network buffer)."""
    from .reference import reference_character, walk_clip

    joints = reference_character(walk_clip()).tables["joints"]
    return ((joints - JOINT_MID) / JOINT_HALF).astype(np.float32)


def reference_prior(table: Any, obs: Any) -> Any:
    """The table's pose (normalised units) at the clip phase observed in ``obs``.

    ``table`` (G, 11) and ``obs`` (..., >= 51; the full observation or the character
    features) are torch tensors; the result has shape (..., 11). The phase is
    ``atan2(sin, cos) / 2 pi`` modulo 1, and the pose is linearly interpolated between
    the two nearest grid phases (the grid wraps around: the clip loops).
    """
    phase = obs[..., PHASE_SIN].atan2(obs[..., PHASE_COS]) / (2 * math.pi)
    g = table.shape[0]
    u = phase.remainder(1.0) * g
    i0 = u.floor().long() % g
    w = (u - u.floor()).unsqueeze(-1)
    return (1 - w) * table[i0] + w * table[(i0 + 1) % g]


def to_targets(a: Any, mid: Any, half: Any) -> Any:
    """Normalised actions -> PD target angles (rad): ``mid + half * a`` (any array type)."""
    return mid + half * a


class _Torch:
    """The float32 tensors of :func:`residual_targets`, made on first use."""

    table = mid = half = None

    @classmethod
    def get(cls):
        import torch

        if cls.table is None:
            cls.table = torch.as_tensor(prior_table())
            cls.mid = torch.as_tensor(JOINT_MID, dtype=torch.float32)
            cls.half = torch.as_tensor(JOINT_HALF, dtype=torch.float32)
        return torch, cls.table, cls.mid, cls.half


def residual_targets(obs: np.ndarray, action: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """PD targets (N, 11) float64 for residual actions (N, 11) at observations (N, >= 51).

    ``target = JOINT_MID + JOINT_HALF * (prior(phase) + scale * action)``, in float32 as a
    policy computes it (not yet clipped to the joint limits: the env clips every target).
    With ``scale = 1`` it is exactly what ``ActorCritic.act`` returns for a network whose
    output is ``action``.
    """
    torch, table, mid, half = _Torch.get()
    o = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    a = torch.as_tensor(np.asarray(action, dtype=np.float32))
    if scale != 1.0:
        a = a * scale
    with torch.no_grad():
        return to_targets(a + reference_prior(table, o), mid, half).numpy().astype(np.float64)
