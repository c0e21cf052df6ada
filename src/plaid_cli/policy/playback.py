"""Render a policy walking on a generated terrain (``plaid render POLICY``).

The episode, the camera and the drawing are ``sim.playback``'s (shared with the
reference motion's animation); this module only drives it with a policy network.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..sim.playback import episode_frames, render_frames
from .networks import ActorCritic


def policy_frames(
    policy: ActorCritic, task: str = "flat", seconds: float = 10.0, seed: int = 0,
    fps: float = 30.0, width: int = 640, height: int = 360,
) -> list[np.ndarray]:
    """RGB frames of one deterministic episode (it stops half a second after a fall)."""
    torch.set_num_threads(1)
    return episode_frames(policy.act, task, seconds, seed, fps=fps, width=width, height=height)


def render_policy(policy: ActorCritic, out: str | Path, task: str | list[str] = "flat",
                  seconds: float = 10.0, seed: int = 0, fps: float = 15.0) -> Path:
    """Write a GIF (or MP4) of the policy on task's terrain; with several tasks, one
    episode on each in turn (each frame names its task)."""
    tasks = [task] if isinstance(task, str) else list(task)
    frames: list[np.ndarray] = []
    for t in tasks:
        frames += policy_frames(policy, t, seconds, seed, fps=fps)
    return render_frames(frames, out, fps)
