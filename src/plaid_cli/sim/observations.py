"""Observation feature groups: what each entry means, its units and its bounds.

A policy declares the groups it reads (``character`` for a blind policy, ``character`` +
``terrain`` for a sighted one); the batched env always produces every group, concatenated
in ``GROUP_ORDER``, so that networks with different inputs (a blind expert and a sighted
student in distillation) read their own slices of one observation.

``character`` (51 numbers; the paper's appendix, "Agent design", gives 50, the relative
positions and velocities of the links; the original code has 54, with a 4-bin one-hot of
the phase):

====================  =====  ==========================================  ===============
entries               count  meaning                                     bounds
====================  =====  ==========================================  ===============
root_height           1      pelvis height above the ground under it, m  [-3, 3]
body_pos.<body>.x/z   24     body centre of mass minus pelvis, world     [-2, 2] m
                             axes (the planar heading frame), 12 bodies
body_vel.<body>.x/z   24     body centre-of-mass linear velocity, m/s    [-20, 20] m/s
phase.sin/cos         2      sin/cos(2 pi phase) of the reference clip   [-1, 1]
====================  =====  ==========================================  ===============

``terrain`` (50 numbers): ground heights at 50 points equally spaced from 0.5 m behind to
3 m ahead of the pelvis, minus the ground height under the pelvis; bounds [-4, 4] m.

The table above is ``FEATURES``, which ``LOW``, ``HIGH``, ``SLICES`` and the group sizes
come from (tests/test_observations.py checks this text against it). Values are clipped
into their bounds so that an exploding simulation cannot feed a network numbers it has
never seen; such a simulation is also terminated as unstable by the env.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .biped import BODIES

N_TERRAIN = 50
TERRAIN_BEHIND = 0.5  # m behind the pelvis, first sample
TERRAIN_AHEAD = 3.0  # m ahead of the pelvis, last sample
#: sample offsets along x relative to the pelvis
TERRAIN_OFFSETS = np.linspace(-TERRAIN_BEHIND, TERRAIN_AHEAD, N_TERRAIN)


@dataclass(frozen=True)
class Feature:
    """One run of entries of the observation: its group, entry names and bound."""

    name: str
    group: str
    names: tuple[str, ...]
    #: values are clipped into [-bound, bound]
    bound: float


#: the feature table: every entry of the full observation, in order (groups contiguous,
#: in GROUP_ORDER). The layout, the bounds and every slice below come from it.
FEATURES: tuple[Feature, ...] = (
    Feature("root_height", "character", ("root_height",), 3.0),
    Feature("body_pos", "character", tuple(f"body_pos.{b}.{c}" for b in BODIES for c in "xz"),
            2.0),
    Feature("body_vel", "character", tuple(f"body_vel.{b}.{c}" for b in BODIES for c in "xz"),
            20.0),
    Feature("phase", "character", ("phase.sin", "phase.cos"), 1.0),
    Feature("terrain", "terrain", tuple(f"terrain.{o:+.3f}" for o in TERRAIN_OFFSETS), 4.0),
)
GROUP_ORDER = ("character", "terrain")
GROUP_NAMES: dict[str, list[str]] = {
    g: [n for f in FEATURES if f.group == g for n in f.names] for g in GROUP_ORDER
}
GROUP_SIZE = {g: len(n) for g, n in GROUP_NAMES.items()}
N_CHARACTER = GROUP_SIZE["character"]
OBS_DIM = sum(GROUP_SIZE.values())
#: entry name -> its index in the full observation
INDEX: dict[str, int] = {n: i for i, n in enumerate(n for f in FEATURES for n in f.names)}


def _consecutive(lengths: dict[str, int]) -> dict[str, slice]:
    """Slices of runs of the given lengths laid end to end, in the dict's order."""
    out, start = {}, 0
    for key, n in lengths.items():
        out[key] = slice(start, start + n)
        start += n
    return out


#: feature name (``root_height``, ``body_pos``, ``body_vel``, ``phase``, ``terrain``) ->
#: its slice of the full observation
SLICES: dict[str, slice] = _consecutive({f.name: len(f.names) for f in FEATURES})
HIGH = np.concatenate([np.full(len(f.names), f.bound) for f in FEATURES])
LOW = -HIGH


def group_slices() -> dict[str, slice]:
    """Slice of each group in the full observation."""
    return _consecutive({g: GROUP_SIZE[g] for g in GROUP_ORDER})


def check_groups(groups) -> tuple[str, ...]:
    """Validate a feature-group list; returns it in canonical order."""
    groups = tuple(groups)
    unknown = [g for g in groups if g not in GROUP_SIZE]
    if unknown:
        raise ConfigError(
            f"unknown feature group(s) {unknown}; known groups are {list(GROUP_ORDER)}"
        )
    if "character" not in groups:
        raise ConfigError("every policy reads the 'character' feature group")
    return tuple(g for g in GROUP_ORDER if g in groups)


def select_index(groups) -> np.ndarray:
    """Indices into the full observation of the given groups, in canonical order."""
    sl = group_slices()
    return np.concatenate([np.arange(OBS_DIM)[sl[g]] for g in check_groups(groups)])


def ground_heights(heights: np.ndarray, x_min: float, dx: float, xs: np.ndarray) -> np.ndarray:
    """Ground heights at xs (N, M) of each env's profile (heights (N, K) on the grid
    ``x_min + dx * k``; a broadcast view of one profile works too). Linear along x: the
    same surface MuJoCo's heightfield has; x outside the grid takes the edge value."""
    n, k = heights.shape
    # maximum then minimum: np.clip, without its Python wrapper (this runs every step)
    u = np.minimum(np.maximum((xs - x_min) / dx, 0.0), k - 1.000001)
    i = u.astype(np.intp)
    f = u - i
    if heights.strides[0] == 0:  # one profile for every row
        flat = heights[0]
    else:  # index each row's profile in the flattened (N * K) array
        flat = np.ascontiguousarray(heights).reshape(-1)
        i += np.arange(0, n * k, k)[:, None]
    return flat.take(i) * (1.0 - f) + flat.take(i + 1) * f


#: where the terrain features sample the ground, relative to the pelvis: under it (0),
#: then at the observation's offsets
_GROUND_POINTS = np.concatenate([[0.0], TERRAIN_OFFSETS])


def terrain_features(
    heights: np.ndarray, x_min: float, dx: float, root_x: np.ndarray,
    offsets: np.ndarray = TERRAIN_OFFSETS,
) -> tuple[np.ndarray, np.ndarray]:
    """(ground under each root (N,), ground at ``root_x + offsets`` relative to it (N, M))."""
    points = _GROUND_POINTS if offsets is TERRAIN_OFFSETS else np.concatenate([[0.0], offsets])
    h = ground_heights(heights, x_min, dx, root_x[:, None] + points)
    return h[:, 0], h[:, 1:] - h[:, :1]
