"""Reference motions: keyframed clips, their smooth interpolation, and the kinematic character.

A :class:`Clip` is a list of keyframes (joint angles in :data:`biped.JOINTS` order plus the
planar root: forward x, pelvis height z, pitch) with per-frame durations, in the
TerrainRLSim / DeepMimic sense: frame ``i`` starts at ``sum(frame_dt[:i])`` and the last
frame marks the end of the clip, so the clip lasts ``sum(frame_dt[:-1])`` and the last
frame's own duration is never used. For a looping clip the last frame is the first pose one
cycle later: only its root x is read (it gives the advance per cycle); its pose is taken to
be frame 0's, so the loop is seamless even when a file's closing frame drifts a little.

:meth:`Clip.sample` evaluates a cubic Hermite interpolant with Catmull-Rom tangents
(periodic for loops), so angles and their analytic velocities are continuous, also across
the loop seam. Two sources of clips exist: :func:`load_terrainrl_clip` (the JSON motion
files of TerrainRLSim) and :func:`walk_clip` (a walk authored for this project).
:class:`ReferenceCharacter` turns a clip into the body, foot and centre-of-mass targets
that the imitation reward compares against, precomputed on a phase grid.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from plaid_cli.errors import ConfigError
from plaid_cli.sim import biped

N_JOINTS = len(biped.JOINTS)
#: numbers per frame in a TerrainRLSim biped file: duration, root x y z, quaternion w x y z,
#: then the 11 joint angles
TERRAINRL_ROW = 8 + N_JOINTS


class _Cubic:
    """Piecewise cubic Hermite curves with Catmull-Rom tangents, vectorised over time.

    ``times`` (K,) are increasing knot times starting at 0 and ``values`` (K, C) the
    channels at them. With ``period`` the curve is periodic (knot K-1 joins knot 0 at
    ``period``); without, ``times[-1]`` is the end and the end tangents are one-sided.
    """

    def __init__(self, times: np.ndarray, values: np.ndarray, period: float | None):
        t = np.asarray(times, dtype=np.float64)
        p = np.asarray(values, dtype=np.float64)
        if period is not None:
            # Neighbours across the seam sit one period away, which keeps the tangent at
            # the seam the same on both sides: that is what makes velocities continuous.
            t_prev = np.concatenate([[t[-1] - period], t[:-1]])
            t_next = np.concatenate([t[1:], [period]])
            p_prev = np.roll(p, 1, axis=0)
            p_next = np.roll(p, -1, axis=0)
            tangent = (p_next - p_prev) / (t_next - t_prev)[:, None]
            self.start = t
            self.h = t_next - t
            self.p0, self.p1 = p, p_next
            self.m0, self.m1 = tangent, np.roll(tangent, -1, axis=0)
        else:
            tangent = np.empty_like(p)
            tangent[0] = (p[1] - p[0]) / (t[1] - t[0])
            tangent[-1] = (p[-1] - p[-2]) / (t[-1] - t[-2])
            tangent[1:-1] = (p[2:] - p[:-2]) / (t[2:] - t[:-2])[:, None]
            self.start = t[:-1]
            self.h = np.diff(t)
            self.p0, self.p1 = p[:-1], p[1:]
            self.m0, self.m1 = tangent[:-1], tangent[1:]

        # p0, m0, p1, m1 of every segment side by side, for one gather per call
        self._knots = np.stack([self.p0, self.m0, self.p1, self.m1], axis=1)

    def __call__(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values and time derivatives at ``tau`` (any shape, inside one period / the span)."""
        tau = np.asarray(tau, dtype=np.float64)
        seg = np.searchsorted(self.start, tau, side="right") - 1
        seg = np.minimum(np.maximum(seg, 0), len(self.start) - 1)
        h = self.h[seg]
        s = np.minimum(np.maximum((tau - self.start[seg]) / h, 0.0), 1.0)[..., None]
        h = h[..., None]
        s2 = s * s
        s3 = s2 * s
        # the Hermite basis (value, then slope x h) as c3 s^3 + c2 s^2 + c1 s + c0, summed
        # in that order: each is the textbook polynomial to the last bit
        basis = ((_HERMITE[0] * s3 + _HERMITE[1] * s2) + _HERMITE[2] * s) + _HERMITE[3]
        g = self._knots.take(seg, axis=0)  # (..., 4, C): p0, m0, p1, m1; a copy, always
        g[..., 1::2, :] *= h[..., None]
        lead = basis.shape[:-1]
        both = np.add.reduce(basis.reshape(lead + (2, 4, 1)) * g[..., None, :, :], axis=-2)
        return both[..., 0, :], both[..., 1, :] / h


#: coefficients of s^3, s^2, s, 1 of the cubic Hermite basis functions for p0, m0, p1, m1
#: (value), then of their derivatives in s (slope x h)
_HERMITE = np.array([
    [2.0, 1.0, -2.0, 1.0, 0.0, 0.0, 0.0, 0.0],
    [-3.0, -2.0, 3.0, -1.0, 6.0, 3.0, -6.0, 3.0],
    [0.0, 1.0, 0.0, 0.0, -6.0, -4.0, 6.0, -2.0],
    [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
])


@dataclass(frozen=True)
class ClipSample:
    """A clip evaluated at times ``t`` of shape S: joints (*S, 11), the rest shape S."""

    joints: np.ndarray
    joint_vel: np.ndarray
    root_x: np.ndarray
    root_z: np.ndarray
    root_pitch: np.ndarray
    root_vx: np.ndarray
    root_vz: np.ndarray
    root_vpitch: np.ndarray


def _frozen(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Clip:
    """A keyframed reference motion (see the module docstring for the frame semantics).

    ``frame_dt`` (F,) frame durations (s; the last one is unused), ``joints`` (F, 11) joint
    angles in :data:`biped.JOINTS` order (rad), ``root_x`` / ``root_z`` (F,) pelvis forward
    position and height above flat ground (m), ``root_pitch`` (F,) (rad, counter-clockwise
    positive). Arrays are copied and made read-only. Equality is identity (arrays inside).
    """

    frame_dt: np.ndarray
    joints: np.ndarray
    root_x: np.ndarray
    root_z: np.ndarray
    root_pitch: np.ndarray
    loop: bool
    name: str
    _curve: _Cubic = field(init=False, repr=False)
    _duration: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("frame_dt", "joints", "root_x", "root_z", "root_pitch"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        n = self.frame_dt.shape[0] if self.frame_dt.ndim == 1 else -1
        if n < 2:
            raise ValueError(f"clip {self.name!r}: need a 1-D frame_dt with at least 2 frames")
        if self.joints.shape != (n, N_JOINTS):
            raise ValueError(f"clip {self.name!r}: joints must be ({n}, {N_JOINTS})")
        for name in ("root_x", "root_z", "root_pitch"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"clip {self.name!r}: {name} must have shape ({n},)")
        if not np.all(self.frame_dt[:-1] > 0):
            raise ValueError(f"clip {self.name!r}: frame durations must be positive")
        # read every control step by the env: computed once (the arrays are read-only)
        object.__setattr__(self, "_duration", float(np.sum(self.frame_dt[:-1])))
        times = np.concatenate([[0.0], np.cumsum(self.frame_dt[:-1])])
        # root x as a linear trend plus a residual: for a loop the residual is periodic,
        # so x accumulates across cycles while its velocity stays continuous at the seam.
        residual = self.root_x - self.root_x[0] - self.advance * times / self.duration
        channels = np.column_stack([self.joints, self.root_z, self.root_pitch, residual])
        if self.loop:
            curve = _Cubic(times[:-1], channels[:-1], period=self.duration)
        else:
            curve = _Cubic(times, channels, period=None)
        object.__setattr__(self, "_curve", curve)

    @property
    def n_frames(self) -> int:
        """Number of frames, the closing frame of a loop included."""
        return int(self.frame_dt.shape[0])

    @property
    def duration(self) -> float:
        """Length of the clip (of one cycle for loops), seconds."""
        return self._duration

    @property
    def advance(self) -> float:
        """Root forward displacement over the clip (one cycle for loops), metres."""
        return float(self.root_x[-1] - self.root_x[0])

    @property
    def forward_speed(self) -> float:
        """Mean forward speed of the root, m/s."""
        return self.advance / self.duration

    def phase(self, t: float | np.ndarray) -> float | np.ndarray:
        """Phase in [0, 1): t / duration modulo 1 for loops; clamped to [0, 1] otherwise."""
        p = np.asarray(t, dtype=np.float64) / self.duration
        if self.loop:
            p = np.mod(p, 1.0)
            # mod of a tiny negative number rounds up to exactly 1.0
            p = np.where(p >= 1.0, 0.0, p)
        else:
            p = np.clip(p, 0.0, 1.0)
        return float(p) if p.ndim == 0 else p

    def sample(self, t: float | np.ndarray) -> ClipSample:
        """The interpolated pose and its velocities at times ``t`` (seconds, any shape).

        Loops repeat forever with root x accumulating one advance per cycle; other clips
        hold their first / last pose (with zero velocity) outside [0, duration].
        """
        t = np.asarray(t, dtype=np.float64)
        T = self.duration
        if self.loop:  # always moving
            tau = np.mod(t, T)
            trend_t = t
            value, slope = self._curve(tau)
            speed = self.forward_speed
        else:
            tau = np.clip(t, 0.0, T)
            moving = (t >= 0.0) & (t <= T)
            trend_t = tau
            value, slope = self._curve(tau)
            slope = np.where(moving[..., None], slope, 0.0)
            speed = np.where(moving, self.forward_speed, 0.0)
        return ClipSample(
            joints=value[..., :N_JOINTS],
            joint_vel=slope[..., :N_JOINTS],
            root_x=self.root_x[0] + self.forward_speed * trend_t + value[..., N_JOINTS + 2],
            root_z=value[..., N_JOINTS],
            root_pitch=value[..., N_JOINTS + 1],
            root_vx=speed + slope[..., N_JOINTS + 2],
            root_vz=slope[..., N_JOINTS],
            root_vpitch=slope[..., N_JOINTS + 1],
        )


# --------------------------------------------------------------------------- TerrainRLSim


def _bad(path: Path, what: str) -> ConfigError:
    return ConfigError(
        f"reference motion file {path}: {what}. A TerrainRLSim biped motion is JSON "
        f'{{"Loop": true|false, "Frames": [[duration, root x, root y (up), root z, '
        f"qw, qx, qy, qz, then {N_JOINTS} joint angles], ...]}} with {TERRAINRL_ROW} "
        "numbers per frame and at least 2 frames."
    )


def load_terrainrl_clip(path: str | Path) -> Clip:
    """Read a TerrainRLSim / DeepMimic JSON motion of the planar biped.

    Each frame is ``[duration, root_x, root_y (up), root_z (lateral), qw, qx, qy, qz,
    j0..j10]`` with the joints in :data:`biped.JOINTS` order and our sign convention. Root
    height is the file's y, pitch the rotation about the file's z (our lateral) axis,
    ``2 atan2(qz, qw)``; the lateral position is ignored. ``"Loop"`` is a boolean (or the
    newer format's ``"wrap"`` / ``"none"``). The last frame's duration is not used (it may
    be 0); all others must be positive. Any problem raises :class:`ConfigError`.
    """
    path = Path(path)
    doc = _read_json_object(path)
    for key in ("Loop", "Frames"):
        if key not in doc:
            raise _bad(path, f'the key "{key}" is missing')
    loop_field = doc["Loop"]
    if isinstance(loop_field, bool):
        loop = loop_field
    elif loop_field in ("wrap", "none"):
        loop = loop_field == "wrap"
    else:
        raise _bad(path, f'"Loop" must be true or false, not {loop_field!r}')
    rows = _terrainrl_rows(path, doc["Frames"])
    qw, qz = rows[:, 4], rows[:, 7]
    pitch = 2.0 * np.arctan2(qz, qw)
    pitch = np.mod(pitch + np.pi, 2 * np.pi) - np.pi  # q and -q are the same rotation
    return Clip(
        frame_dt=rows[:, 0],
        joints=rows[:, 8:],
        root_x=rows[:, 1],
        root_z=rows[:, 2],
        root_pitch=pitch,
        loop=loop,
        name=path.stem,
    )


def _read_json_object(path: Path) -> dict:
    """The JSON object in ``path``, or a ConfigError naming the file and the problem."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise _bad(path, f"cannot be read ({exc})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        where = f"line {exc.lineno}, column {exc.colno}"
        raise _bad(path, f"is not valid JSON ({exc.msg} at {where})") from None
    if not isinstance(doc, dict):
        raise _bad(path, "the top level is not a JSON object")
    return doc


def _terrainrl_rows(path: Path, frames: Any) -> np.ndarray:
    """The ``"Frames"`` of a TerrainRLSim motion as a checked (F, TERRAINRL_ROW) array."""
    if not isinstance(frames, list) or len(frames) < 2:
        raise _bad(path, '"Frames" must be a list of at least 2 frames')
    rows = np.empty((len(frames), TERRAINRL_ROW))
    last = len(frames) - 1
    for i, row in enumerate(frames):
        if not isinstance(row, list) or len(row) != TERRAINRL_ROW:
            got = f"{len(row)} numbers" if isinstance(row, list) else f"a {type(row).__name__}"
            raise _bad(path, f"frame {i} has {got}, expected {TERRAINRL_ROW}")
        for j, v in enumerate(row):
            # bool is an int subclass in Python: reject it explicitly
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise _bad(path, f"frame {i}, entry {j} is {v!r}, not a number")
            if not math.isfinite(v):
                raise _bad(path, f"frame {i}, entry {j} is {v!r}, not a finite number")
        rows[i] = row
        if rows[i, 0] < 0 or (i < last and rows[i, 0] == 0):
            raise _bad(path, f"frame {i} has duration {rows[i, 0]!r}; durations must be positive")
        if not np.any(rows[i, 4:8]):
            raise _bad(path, f"frame {i} has an all-zero root quaternion")
    return rows


# --------------------------------------------------------------------------- authored walk

#: right-leg keyframes of :func:`walk_clip` at phases 0, 0.05, ..., 0.95 (rad)
_WALK_HIP = (0.42, 0.41, 0.37, 0.312, 0.216, 0.112, 0.012, -0.076, -0.134, -0.18,
             -0.21, -0.20, -0.14, -0.02, 0.12, 0.26, 0.38, 0.45, 0.46, 0.44)
_WALK_KNEE = (-0.05, -0.20, -0.28, -0.30, -0.25, -0.18, -0.12, -0.08, -0.10, -0.25,
              -0.52, -0.72, -0.88, -1.02, -1.10, -1.02, -0.82, -0.50, -0.20, -0.07)
_WALK_ANKLE = (0.0, -0.10, -0.08, -0.02, 0.03, 0.06, 0.09, 0.11, 0.13, 0.15,
               0.16, 0.0, -0.20, -0.15, -0.02, 0.06, 0.10, 0.06, 0.02, 0.0)
WALK_SPEED = 1.0  # m/s
WALK_CYCLE = 1.0  # s
#: frames per cycle of the stored clip (even, so the half-cycle shift is a whole frame count)
WALK_FRAMES = 100


def _foot_corners(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """World (x, z) of the 8 corners of each foot box, shape (feet, 8, 2), after FK."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    out = []
    for g in geoms:
        local = signs * model.geom_size[g]
        world = data.geom_xpos[g] + local @ data.geom_xmat[g].reshape(3, 3).T
        out.append(world[:, [0, 2]])
    return np.array(out)


def set_pose(
    model: mujoco.MjModel, data: mujoco.MjData, ids: biped.Ids,
    joints: np.ndarray, root_z: float, root_pitch: float, root_x: float = 0.0,
) -> None:
    """Write a clip pose into ``data.qpos`` and run forward kinematics.

    ``root_z`` is the pelvis height; the MJCF's root slide joint is an offset from the
    torso body's default height, so that is subtracted here.
    """
    data.qpos[:] = 0.0
    data.qpos[ids.root_qpos] = (root_x, root_z - model.body("torso").pos[2], root_pitch)
    data.qpos[ids.joint_qpos] = joints
    mujoco.mj_kinematics(model, data)


def lowest_foot_points(
    joints: np.ndarray, root_z: np.ndarray, root_pitch: np.ndarray,
    model: mujoco.MjModel | None = None,
) -> np.ndarray:
    """Lowest world z of each foot box (F, 2) for poses (F, 11) with the root at x = 0."""
    model = biped.load_model() if model is None else model
    data = mujoco.MjData(model)
    ids = biped.Ids(model)
    geoms = np.array([model.geom(f).id for f in biped.FEET])
    out = np.empty((len(joints), len(geoms)))
    for k, (q, z, pitch) in enumerate(zip(joints, root_z, root_pitch)):
        set_pose(model, data, ids, q, z, pitch)
        out[k] = _foot_corners(model, data, geoms)[..., 1].min(axis=1)
    return out


@lru_cache(maxsize=1)
def walk_clip() -> Clip:
    """A 1.0 s, 1.0 m/s looping walk authored for this project (phase 0 = right heel strike).

    Design. The right leg is keyframed every 5 % of the cycle after the shape of human
    sagittal gait curves: the hip is flexed +0.42 rad at heel strike, extends almost
    linearly through stance to -0.21 rad at opposite heel strike (50 %) and swings forward
    to +0.46 rad in late swing; the knee is nearly straight at heel strike (-0.05), flexes
    to -0.30 in loading response, straightens to -0.08 in mid-stance, flexes through
    pre-swing (toe-off at ~55 %) to its peak -1.10 rad at 70 % and extends before the next
    heel strike; the ankle plantarflexes -0.10 after heel strike, dorsiflexes to +0.16 by
    the end of stance, plantarflexes to -0.20 at push-off and returns near neutral in swing
    (slightly dorsiflexed for toe clearance). The mid-stance hip keyframes (15-40 %) were
    solved offline so that the flat stance foot moves backward at exactly the walking speed
    relative to the pelvis (no foot slip with a constant-speed root); the pre-swing knee
    was chosen so that both feet touch at heel strike (double support).

    The left leg is the right leg half a cycle later; the arms swing opposite to the legs
    (shoulder -0.3 cos(2 pi phase), so the right arm is back at right heel strike, elbows
    0.3 - 0.1 cos(2 pi phase), more flexed when the arm is forward); neck and root pitch 0.
    The keyframes are resampled to :data:`WALK_FRAMES` frames per cycle, and each frame's
    pelvis height is set by MuJoCo forward kinematics so that the lowest corner of the two
    foot boxes touches z = 0 (the stance foot on flat ground). The resulting step is ~0.6 m
    between ankles at heel strike, the pelvis bobs ~4 cm (lowest in double support), and
    the swing foot clears the ground by more than 1 cm in mid-swing. Root x advances at
    :data:`WALK_SPEED`.
    """
    n_keys = len(_WALK_HIP)
    key_t = np.arange(n_keys) * (WALK_CYCLE / n_keys)
    right_leg = _Cubic(key_t, np.column_stack([_WALK_HIP, _WALK_KNEE, _WALK_ANKLE]), WALK_CYCLE)
    phase = np.arange(WALK_FRAMES) / WALK_FRAMES
    leg_r, _ = right_leg(phase * WALK_CYCLE)
    half = WALK_FRAMES // 2
    # frame k of the left side is frame k + F/2 of the right side: half a cycle shifted
    leg_l = np.roll(leg_r, -half, axis=0)
    shoulder_r = -0.3 * np.cos(2 * np.pi * phase)
    elbow_r = 0.3 - 0.1 * np.cos(2 * np.pi * phase)
    arm_r = np.column_stack([shoulder_r, elbow_r])
    arm_l = np.roll(arm_r, -half, axis=0)
    joints = np.column_stack([leg_r, leg_l, arm_r, arm_l, np.zeros(WALK_FRAMES)])
    pitch = np.zeros(WALK_FRAMES)
    # pelvis height: put the lowest foot corner on z = 0 (FK with the pelvis at z = 0)
    root_z = -lowest_foot_points(joints, np.zeros(WALK_FRAMES), pitch).min(axis=1)
    # the closing frame: frame 0 one cycle later
    frame_dt = np.full(WALK_FRAMES + 1, WALK_CYCLE / WALK_FRAMES)
    root_x = WALK_SPEED * np.arange(WALK_FRAMES + 1) * (WALK_CYCLE / WALK_FRAMES)
    return Clip(
        frame_dt=frame_dt,
        joints=np.vstack([joints, joints[:1]]),
        root_x=root_x,
        root_z=np.append(root_z, root_z[0]),
        root_pitch=np.append(pitch, pitch[0]),
        loop=True,
        name="walk",
    )


# --------------------------------------------------------------------------- character


class ReferenceCharacter:
    """The kinematic reference character of a clip, precomputed on a phase grid.

    For ``grid`` phases per cycle (plus the end point for non-looping clips) the clip pose
    is placed by MuJoCo forward kinematics with the root at x = 0, z = root_z, pitch =
    root_pitch, and the following are stored (x, z components, metres):

    - ``body_pos`` (G, 12, 2): origins of the :data:`biped.BODIES` frames relative to the root;
    - ``end_effector`` (G, 2, 2): the :data:`biped.FEET` frame origins relative to the root;
    - ``com`` (G, 2): centre of mass relative to the root;
    - ``com_vel`` (G, 2): world centre-of-mass velocity (finite difference of ``com`` over
      the grid plus the root's velocity);
    - ``root_z`` (G,): pelvis height;
    - ``joints``, ``joint_vel`` (G, 11), ``root_pitch``, ``root_vpitch`` (G,): the clip.

    :meth:`at` interpolates them linearly at any phases.
    """

    def __init__(self, clip: Clip, model: mujoco.MjModel | None = None, grid: int = 200):
        if grid < 2:
            raise ValueError("ReferenceCharacter needs a grid of at least 2 phases")
        self.clip = clip
        self.grid = grid
        model = biped.load_model() if model is None else model
        data = mujoco.MjData(model)
        ids = biped.Ids(model)
        n_points = grid if clip.loop else grid + 1
        self.phases = np.arange(n_points) / grid
        dt = clip.duration / grid
        s = clip.sample(self.phases * clip.duration)
        mass = ids.body_mass
        body_pos = np.empty((n_points, len(biped.BODIES), 2))
        com = np.empty((n_points, 2))
        for k in range(n_points):
            set_pose(model, data, ids, s.joints[k], s.root_z[k], s.root_pitch[k])
            rel = data.xpos[ids.body][:, [0, 2]] - (0.0, s.root_z[k])
            body_pos[k] = rel
            com_rel = data.xipos[ids.body][:, [0, 2]] - (0.0, s.root_z[k])
            com[k] = mass @ com_rel / mass.sum()
        if clip.loop:
            com_rate = (np.roll(com, -1, axis=0) - np.roll(com, 1, axis=0)) / (2 * dt)
        else:
            com_rate = np.gradient(com, dt, axis=0)
        root_vel = np.column_stack([s.root_vx, s.root_vz])
        feet = [biped.BODIES.index(f) for f in biped.FEET]
        self.tables: dict[str, np.ndarray] = {
            "body_pos": body_pos,
            "end_effector": body_pos[:, feet],
            "com": com,
            "com_vel": com_rate + root_vel,
            "root_z": np.asarray(s.root_z, dtype=np.float64),
            # the clip itself, so the env's per-step reward needs one table lookup
            "joints": np.asarray(s.joints, dtype=np.float64),
            "joint_vel": np.asarray(s.joint_vel, dtype=np.float64),
            "root_pitch": np.asarray(s.root_pitch, dtype=np.float64),
            "root_vpitch": np.asarray(s.root_vpitch, dtype=np.float64),
        }
        self._stack_cache: dict[tuple[str, ...], tuple[np.ndarray, list]] = {}

    def at(self, phase: float | np.ndarray, keys=None) -> dict[str, np.ndarray]:
        """The tables at ``phase`` (shape (N,) or scalar), linearly interpolated.

        Loops wrap the phase modulo 1; other clips clamp it to [0, 1]. Each result has the
        phase's shape followed by the table's trailing shape.
        """
        p = np.asarray(phase, dtype=np.float64)
        keys = tuple(keys or self.tables)
        flat = self.at_stacked(p, keys)
        return {key: flat[..., cols].reshape(p.shape + self.tables[key].shape[1:])
                for key, cols in self.columns(keys).items()}

    def columns(self, keys: tuple[str, ...]) -> dict[str, slice]:
        """Each key's columns in :meth:`at_stacked`'s result (its flattened trailing shape),
        in the order of ``keys``."""
        return {key: slice(a, b) for key, (a, b) in zip(keys, self._stacked(keys)[1])}

    def at_stacked(self, phase: np.ndarray, keys: tuple[str, ...]) -> np.ndarray:
        """The tables of ``keys`` at ``phase`` side by side, (*phase.shape, D) (the columns
        of each: :meth:`columns`): :meth:`at` without the dict, for the env's per-step
        reward."""
        p = np.asarray(phase, dtype=np.float64)
        if self.clip.loop:
            x = np.mod(p, 1.0) * self.grid
            fl = np.floor(x)
            i0 = fl.astype(np.int64) % self.grid
            i1 = (i0 + 1) % self.grid
            w = x - fl
        else:
            x = np.clip(p, 0.0, 1.0) * self.grid
            i0 = np.minimum(np.floor(x).astype(np.int64), self.grid - 1)
            i1 = i0 + 1
            w = x - i0
        stacked = self._stacked(keys)[0]
        wk = w[..., None]
        # one gather for all keys: the same elementwise arithmetic as key by key
        return (1.0 - wk) * stacked[i0] + wk * stacked[i1]

    def _stacked(self, keys: tuple[str, ...]) -> tuple[np.ndarray, list[tuple[int, int]]]:
        """The tables of keys side by side as one (G, D) array, and each key's columns."""
        hit = self._stack_cache.get(keys)
        if hit is None:
            cols = [self.tables[k].reshape(self.tables[k].shape[0], -1) for k in keys]
            edges = np.cumsum([0] + [c.shape[1] for c in cols])
            hit = (np.ascontiguousarray(np.concatenate(cols, axis=1)),
                   list(zip(edges[:-1].tolist(), edges[1:].tolist())))
            self._stack_cache[keys] = hit
        return hit


@lru_cache(maxsize=4)
def reference_character(clip: Clip, grid: int = 1000) -> ReferenceCharacter:
    """A shared ReferenceCharacter per clip (a 1 ms grid for a 1 s cycle)."""
    return ReferenceCharacter(clip, grid=grid)
