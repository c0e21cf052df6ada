"""Play the reference motion kinematically over a generated terrain and render it.

This is what ``plaid render --task T`` shows before any policy exists: the clip's poses,
the pelvis carried at the clip's height above the local ground (the highest ground under
the feet, so the character walks over gaps instead of dipping into them).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from . import biped, terrain as terrain_mod
from .reference import walk_clip
from .tasks import get_task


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
    frames = []
    cam_z = None
    for t in np.arange(0.0, seconds, 1.0 / fps):
        s = clip.sample(np.array([t]))
        x = float(s.root_x[0])
        ground = float(ter.height_at(np.linspace(x - 0.3, x + 0.3, 13)).max())
        data.qpos[ids.root_qpos] = [x, float(s.root_z[0]) + ground - biped.PELVIS_Z0,
                                    float(s.root_pitch[0])]
        data.qpos[ids.joint_qpos] = s.joints[0]
        mujoco.mj_kinematics(model, data)
        # smooth the camera height so steps do not jerk the view
        target_z = ground + 0.6
        cam_z = target_z if cam_z is None else cam_z + 0.15 * (target_z - cam_z)
        frames.append(
            renderer.frame(
                data.geom_xpos, data.geom_xmat, terrain_mod.GRID, ter.heights,
                focus=(x + 0.5, cam_z), text=f"{spec.name}  reference  t={t:4.2f}s",
            )
        )
    return frames


def render_reference(out: str | Path, task: str = "flat", seconds: float = 4.0, seed: int = 0,
                     fps: float = 30.0) -> Path:
    """Write the reference walk on task's terrain to out (.gif, or .mp4 with imageio)."""
    from .render import save_animation

    frames = reference_frames(task, seconds=seconds, seed=seed, fps=fps)
    return save_animation(frames, out, fps=fps)
