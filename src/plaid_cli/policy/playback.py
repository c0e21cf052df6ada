"""Render a policy walking on a generated terrain (``plaid render POLICY``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..sim import biped, terrain as terrain_mod
from ..sim.vec import VecBiped
from .networks import ActorCritic


def policy_frames(
    policy: ActorCritic, task: str = "flat", seconds: float = 10.0, seed: int = 0,
    fps: float = 30.0, width: int = 640, height: int = 360,
) -> list[np.ndarray]:
    """RGB frames of one deterministic episode (it stops half a second after a fall)."""
    from ..sim.render import SideViewRenderer

    env = VecBiped(1, task, max_steps=int(seconds * biped.CONTROL_HZ), seed=seed, autoreset=False)
    renderer = SideViewRenderer(env.models[0], width=width, height=height)
    obs = env.observe()
    frames, cam_z, after = [], None, None
    every = max(1, int(round(biped.CONTROL_HZ / fps)))
    torch.set_num_threads(1)
    for k in range(int(seconds * biped.CONTROL_HZ)):
        r = env.step(policy.act(obs))
        obs = r.obs
        q = env._qpos[0]
        x = float(q[0])
        ground = float(env.terrains[0].height_at(np.array([x]))[0])
        cam_z = ground + 0.6 if cam_z is None else cam_z + 0.15 * (ground + 0.6 - cam_z)
        if k % every == 0:
            xpos, xmat = env.geom_frames(0)
            v = float(env._qvel[0, 0])
            frames.append(renderer.frame(
                xpos, xmat, terrain_mod.GRID, env.heights[0], focus=(x + 0.5, cam_z),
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


def render_policy(policy: ActorCritic, out: str | Path, task: str | list[str] = "flat",
                  seconds: float = 10.0, seed: int = 0, fps: float = 15.0) -> Path:
    """Write a GIF (or MP4) of the policy on task's terrain; with several tasks, one
    episode on each in turn (each frame names its task)."""
    from ..sim.render import save_animation

    tasks = [task] if isinstance(task, str) else list(task)
    frames: list[np.ndarray] = []
    for t in tasks:
        frames += policy_frames(policy, t, seconds, seed, fps=fps)
    return save_animation(frames, out, fps=fps)
