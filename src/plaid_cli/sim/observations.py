"""Observation feature groups: what each entry means, its units and its bounds.

A policy declares the groups it reads (``character`` for a blind policy, ``character`` +
``terrain`` for a sighted one); the batched env always produces every group, concatenated
in ``GROUP_ORDER``, so that networks with different inputs (a blind expert and a sighted
student in distillation) read their own slices of one observation.

``character`` (51 numbers, FACTS.md "Observations"):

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

Values are clipped into their bounds (documented above, enforced by ``LOW``/``HIGH``) so
that an exploding simulation cannot feed a network numbers it has never seen; such a
simulation is also terminated as unstable by the env.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .biped import BODIES

N_TERRAIN = 50
TERRAIN_BEHIND = 0.5  # m behind the pelvis, first sample
TERRAIN_AHEAD = 3.0  # m ahead of the pelvis, last sample
#: sample offsets along x relative to the pelvis
TERRAIN_OFFSETS = np.linspace(-TERRAIN_BEHIND, TERRAIN_AHEAD, N_TERRAIN)


def _character_names() -> list[str]:
    names = ["root_height"]
    names += [f"body_pos.{b}.{c}" for b in BODIES for c in "xz"]
    names += [f"body_vel.{b}.{c}" for b in BODIES for c in "xz"]
    names += ["phase.sin", "phase.cos"]
    return names


GROUP_NAMES: dict[str, list[str]] = {
    "character": _character_names(),
    "terrain": [f"terrain.{o:+.3f}" for o in TERRAIN_OFFSETS],
}
GROUP_ORDER = ("character", "terrain")
GROUP_SIZE = {g: len(n) for g, n in GROUP_NAMES.items()}
N_CHARACTER = GROUP_SIZE["character"]
OBS_DIM = sum(GROUP_SIZE.values())


def _bounds() -> tuple[np.ndarray, np.ndarray]:
    nb = len(BODIES)
    hi_c = np.concatenate([[3.0], np.full(2 * nb, 2.0), np.full(2 * nb, 20.0), [1.0, 1.0]])
    hi_t = np.full(N_TERRAIN, 4.0)
    hi = np.concatenate([hi_c, hi_t])
    return -hi, hi


LOW, HIGH = _bounds()


def group_slices() -> dict[str, slice]:
    """Slice of each group in the full observation."""
    out, start = {}, 0
    for g in GROUP_ORDER:
        out[g] = slice(start, start + GROUP_SIZE[g])
        start += GROUP_SIZE[g]
    return out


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
    u = np.clip((xs - x_min) / dx, 0.0, k - 1.000001)
    i = u.astype(np.intp)
    f = u - i
    rows = np.arange(n)[:, None]
    return heights[rows, i] * (1.0 - f) + heights[rows, i + 1] * f


def terrain_features(
    heights: np.ndarray, x_min: float, dx: float, root_x: np.ndarray,
    offsets: np.ndarray = TERRAIN_OFFSETS,
) -> tuple[np.ndarray, np.ndarray]:
    """(ground under each root (N,), ground at ``root_x + offsets`` relative to it (N, M))."""
    xs = np.concatenate([root_x[:, None], root_x[:, None] + offsets[None, :]], axis=1)
    h = ground_heights(heights, x_min, dx, xs)
    return h[:, 0], h[:, 1:] - h[:, :1]
