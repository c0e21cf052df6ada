"""Per-step rewards as named terms, each in [0, 1], with weights summing to 1.

Two presets:

- ``paper`` (default): the three terms of Berseth et al. 2018 (appendix, "Agent design";
  the paper gives no weights or scales) — forward velocity toward the target speed,
  imitation of the reference pose (joint angles and angular velocities, split into two
  terms), and a torque penalty expressed as a [0, 1] term.
- ``terrainrl``: the original TerrainRLSim code's five imitation terms and weights
  (pose, joint velocity, end effectors, root height, centre-of-mass velocity).

Every term is ``exp(-scale * error)``; the total is ``sum(weight * term)`` and so lies in
[0, 1]. A fall zeroes the step's reward (the env applies that). Weights and scales are
keywords with defaults, overridable per curriculum step, in the Gymnasium style.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..errors import ConfigError
from .biped import JOINTS, TORQUE_LIMIT

# Per-joint imitation weights of the original code: root orientation 1, ankles 0.2, other
# joints 0.3, normalised to sum to 1. Index 0 is the root pitch, then JOINTS order.
_RAW_POSE_WEIGHTS = np.array([1.0] + [0.2 if j.startswith("ankle") else 0.3 for j in JOINTS])
POSE_WEIGHTS = _RAW_POSE_WEIGHTS / _RAW_POSE_WEIGHTS.sum()

#: the terms of each preset (name -> default weight); scales are in RewardConfig
PRESETS: dict[str, dict[str, float]] = {
    "paper": {"velocity": 0.3, "pose": 0.5, "joint_velocity": 0.1, "torque": 0.1},
    "terrainrl": {
        "pose": 0.5,
        "joint_velocity": 0.05,
        "end_effector": 0.15,
        "root_height": 0.1,
        "com_velocity": 0.2,
    },
}


class RewardConfig(BaseModel):
    """Which preset, its weights (defaults from PRESETS) and the error scales."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    preset: Literal["paper", "terrainrl"] = "paper"
    weights: dict[str, float] | None = Field(
        None, description="term -> weight; omitted terms keep the preset's weight"
    )
    target_speed: float = Field(1.0, ge=0.0, le=5.0,
                                description="m/s, the paper's appendix, Agent design")
    velocity_scale: float = Field(2.0, gt=0, description="exp(-s * (v - target)^2), v in m/s")
    pose_scale: float = Field(2.0, gt=0, description="exp(-s * weighted sum of rad^2)")
    joint_velocity_scale: float = Field(
        0.1, gt=0, description="exp(-s * weighted sum of (rad/s)^2) (paper preset)"
    )
    terrainrl_joint_velocity_scale: float = Field(0.005, gt=0, description="original code")
    torque_scale: float = Field(2.0, gt=0, description="exp(-s * mean (tau/limit)^2)")
    end_effector_scale: float = Field(40.0, gt=0, description="exp(-s * sum of m^2)")
    root_height_scale: float = Field(10.0, gt=0, description="exp(-s * m^2)")
    com_velocity_scale: float = Field(1.0, gt=0, description="exp(-s * |dv|^2)")

    @model_validator(mode="after")
    def _check_weights(self) -> "RewardConfig":
        if self.weights:
            unknown = set(self.weights) - set(PRESETS[self.preset])
            if unknown:
                raise ValueError(
                    f"unknown reward term(s) {sorted(unknown)} for preset {self.preset!r}; "
                    f"its terms are {sorted(PRESETS[self.preset])}"
                )
            if any(w < 0 for w in self.weights.values()):
                raise ValueError("reward weights must be >= 0")
            if sum({**PRESETS[self.preset], **self.weights}.values()) <= 0:
                raise ValueError("reward weights must not all be 0")
        return self

    def resolved_weights(self) -> dict[str, float]:
        """The preset's weights with overrides applied, normalised to sum to 1."""
        w = dict(PRESETS[self.preset])
        w.update(self.weights or {})
        total = sum(w.values())
        return {k: v / total for k, v in w.items()}


def make_reward_config(preset: str = "paper", **overrides) -> RewardConfig:
    """A RewardConfig, with pydantic's errors turned into one ConfigError paragraph."""
    from pydantic import ValidationError

    try:
        return RewardConfig(preset=preset, **overrides)
    except ValidationError as exc:
        parts = [
            f"{'.'.join(str(p) for p in e['loc']) or 'reward'}: {e['msg']}" for e in exc.errors()
        ]
        raise ConfigError("invalid reward settings: " + "; ".join(parts)) from None


class RewardInputs:
    """What the reward needs for N envs at one control step (all numpy, leading axis N).

    ``pose`` is the simulated character's root pitch followed by its joint angles in
    :data:`JOINTS` order (N, 12), ``pose_vel`` their rates; ``ref_*`` are the reference
    clip's at the same phase. Positions of the end effectors are relative to the pelvis.
    """

    __slots__ = (
        "pose", "ref_pose", "pose_vel", "ref_pose_vel", "com_vel", "ref_com_vel", "torque",
        "root_height", "ref_root_height", "feet", "ref_feet",
    )

    def __init__(self, **kw):
        for k in self.__slots__:
            setattr(self, k, kw.get(k))


def compute(
    cfg: RewardConfig, x: RewardInputs, weights: dict[str, float] | None = None
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Total reward (N,) and the named terms (each (N,) in [0, 1]).

    ``weights`` is ``cfg.resolved_weights()``, for a caller that computes it once.
    """
    weights = cfg.resolved_weights() if weights is None else weights
    terms: dict[str, np.ndarray] = {}
    # pose and joint-velocity errors include the root pitch as joint 0, as the original code;
    # weighted sums as add.reduce (numpy's pairwise order, the compiled step's too), not a
    # matrix product, whose order is the BLAS kernel's and differs with the batch size
    dq = x.pose - x.ref_pose
    pose_err = np.add.reduce(dq * dq * POSE_WEIGHTS, axis=1)
    dw = x.pose_vel - x.ref_pose_vel
    vel_err = np.add.reduce(dw * dw * POSE_WEIGHTS, axis=1)
    terms["pose"] = np.exp(-cfg.pose_scale * pose_err)
    if cfg.preset == "paper":
        dv = x.com_vel[:, 0] - cfg.target_speed
        terms["velocity"] = np.exp(-cfg.velocity_scale * dv * dv)
        terms["joint_velocity"] = np.exp(-cfg.joint_velocity_scale * vel_err)
        tau = x.torque / TORQUE_LIMIT
        # the mean over joints, as add.reduce and a division (np.mean's own arithmetic)
        terms["torque"] = np.exp(-cfg.torque_scale * (np.add.reduce(tau * tau, axis=1)
                                                      / tau.shape[1]))
    else:
        terms["joint_velocity"] = np.exp(-cfg.terrainrl_joint_velocity_scale * vel_err)
        d_ee = x.feet - x.ref_feet  # (N, 2 feet, 2 coords)
        terms["end_effector"] = np.exp(-cfg.end_effector_scale * np.sum(d_ee * d_ee, axis=(1, 2)))
        dh = x.root_height - x.ref_root_height
        terms["root_height"] = np.exp(-cfg.root_height_scale * dh * dh)
        dc = x.com_vel - x.ref_com_vel
        terms["com_velocity"] = np.exp(-cfg.com_velocity_scale * np.sum(dc * dc, axis=1))
    total = sum(weights[k] * terms[k] for k in weights)
    return total, terms
