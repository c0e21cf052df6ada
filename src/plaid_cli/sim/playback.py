"""Animations of the biped over a generated terrain: the reference motion played
kinematically, or an episode of a controller (a policy) simulated.

``plaid render --task T`` shows the reference before any policy exists: the clip's poses,
the pelvis carried at the clip's height above the local ground (the highest ground under
the feet, so the character walks over gaps instead of dipping into them).
``plaid render POLICY`` shows one deterministic episode of the policy
(``policy.playback`` binds a policy network to :func:`episode_frames`).

Both follow the pelvis with one camera (:class:`Camera`): half a metre ahead of it, at a
smoothed height above the ground, so that steps do not jerk the view.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from . import biped, terrain as terrain_mod
from .reference import set_pose, walk_clip
from .tasks import get_task
from .vec import VecBiped

#: a controller: full observations (n, OBS_DIM) -> PD targets (n, 11)
Controller = Callable[[np.ndarray], np.ndarray]


class Camera:
    """Where the view centres: ``AHEAD`` m in front of the pelvis, ``HEIGHT`` m above
    the ground, the height following the ground with ``SMOOTHING`` per frame."""

    AHEAD = 0.5
    HEIGHT = 0.6
    SMOOTHING = 0.15

    def __init__(self) -> None:
        self.z: float | None = None

    def focus(self, x: float, ground: float) -> tuple[float, float]:
        """The focus for a pelvis at ``x`` over ground at height ``ground``."""
        target = ground + self.HEIGHT
        self.z = target if self.z is None else self.z + self.SMOOTHING * (target - self.z)
        return (x + self.AHEAD, self.z)


def reference_frames(
    task: str = "flat",
    seconds: float = 4.0,
    seed: int = 0,
    fps: float = 30.0,
    width: int = 640,
    height: int = 360,
    terrain_params: dict | None = None,
) -> list[np.ndarray]:
    """RGB frames of the reference walk on task's terrain (seeded, deterministic)."""
    from .render import SideViewRenderer

    spec = get_task(task, terrain_params)
    model = biped.load_model()
    ter = terrain_mod.generate(spec.terrain, spec.terrain_params(), np.random.default_rng(seed))
    ter.apply(model)
    data = mujoco.MjData(model)
    ids = biped.Ids(model)
    clip = walk_clip()
    renderer = SideViewRenderer(model, width=width, height=height)
    camera = Camera()
    frames = []
    for t in np.arange(0.0, seconds, 1.0 / fps):
        s = clip.sample(np.array([t]))
        x = float(s.root_x[0])
        ground = float(ter.height_at(np.linspace(x - 0.3, x + 0.3, 13)).max())
        set_pose(model, data, ids, s.joints[0], float(s.root_z[0]) + ground,
                 float(s.root_pitch[0]), root_x=x)
        frames.append(
            renderer.frame(
                data.geom_xpos, data.geom_xmat, terrain_mod.GRID, ter.heights,
                focus=camera.focus(x, ground), text=f"{spec.name}  reference  t={t:4.2f}s",
            )
        )
    return frames


def episode_frames(
    act: Controller, task: str = "flat", seconds: float = 10.0, seed: int = 0,
    fps: float = 30.0, width: int = 640, height: int = 360,
) -> list[np.ndarray]:
    """RGB frames of one episode of ``act`` on task's terrain; it stops half a second
    after a fall (or at once if the episode ends otherwise)."""
    from .render import SideViewRenderer

    steps = int(seconds * biped.CONTROL_HZ)
    env = VecBiped(1, task, max_steps=steps, seed=seed, autoreset=False)
    renderer = SideViewRenderer(env.models[0], width=width, height=height)
    camera = Camera()
    obs = env.observe()
    frames, after = [], None
    every = max(1, int(round(biped.CONTROL_HZ / fps)))
    for k in range(steps):
        r = env.step(act(obs))
        obs = r.obs
        x = float(env.root_x[0])
        focus = camera.focus(x, float(env.terrains[0].height_at(np.array([x]))[0]))
        if k % every == 0:
            xpos, xmat = env.geom_frames(0)
            v = float(env.root_vx[0])
            frames.append(renderer.frame(
                xpos, xmat, terrain_mod.GRID, env.heights[0], focus=focus,
                text=f"{task}  t={(k + 1) / biped.CONTROL_HZ:5.2f}s  x={x:5.1f} m  v={v:4.2f} m/s"
                + ("  FELL" if after is not None else ""),
            ))
        if r.done[0] and after is None:
            after = 0
        if after is not None:
            after += 1
            if after > biped.CONTROL_HZ / 2 or not r.terminated[0]:
                break
    return frames


def render_frames(frames: list[np.ndarray], out: str | Path, fps: float) -> Path:
    """Write frames to out (.gif, or .mp4 with imageio)."""
    from .render import save_animation

    return save_animation(frames, out, fps=fps)


def render_reference(out: str | Path, task: str = "flat", seconds: float = 4.0, seed: int = 0,
                     fps: float = 30.0) -> Path:
    """Write the reference walk on task's terrain to out (.gif, or .mp4 with imageio)."""
    return render_frames(reference_frames(task, seconds=seconds, seed=seed, fps=fps), out, fps)
