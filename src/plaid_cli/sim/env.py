"""The Gymnasium env: one biped on one task, registered as ``plaid/Biped2D-<Terrain>-v0``.

It is ``VecBiped`` with one simulation and no auto-reset, so it has exactly the batched
env's semantics (see ``vec.py``). Any Gymnasium-compatible library can train on it:

    import gymnasium as gym, plaid_cli.sim  # registers the ids
    env = gym.make("plaid/Biped2D-Gaps-v0", features=("character", "terrain"))
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np

from . import biped, observations as obs_mod
from .rewards import RewardConfig, make_reward_config
from .tasks import BUILTIN_TASKS, TaskSpec, env_id, get_task
from .vec import VecBiped


class BipedEnv(gym.Env):
    """A planar biped walking over procedurally generated terrain.

    Args:
        task: a built-in task name or a TaskSpec.
        terrain_params: overrides of the terrain's parameters (validated).
        reward: ``paper`` or ``terrainrl``, or a RewardConfig.
        features: observation groups, ("character",) blind or ("character", "terrain").
        max_steps: time limit in control steps (30 per second); default 256 (training).
        render_mode: "rgb_array" for ``render()`` frames (a headless 2D side view).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(biped.CONTROL_HZ)}

    def __init__(
        self,
        task: str | TaskSpec = "flat",
        terrain_params: dict[str, Any] | None = None,
        reward: str | RewardConfig = "paper",
        features: Sequence[str] = ("character", "terrain"),
        max_steps: int = 256,
        render_mode: str | None = None,
    ):
        spec = get_task(task, terrain_params)
        cfg = reward if isinstance(reward, RewardConfig) else make_reward_config(reward)
        self._vec = VecBiped(1, spec, reward=cfg, max_steps=max_steps, autoreset=False)
        self.task = spec
        self.features = obs_mod.check_groups(features)
        self._index = obs_mod.select_index(self.features)
        self.observation_space = gym.spaces.Box(
            obs_mod.LOW[self._index].astype(np.float32),
            obs_mod.HIGH[self._index].astype(np.float32),
            dtype=np.float32,
        )
        self.action_space = gym.spaces.Box(
            biped.JOINT_LOW.astype(np.float32), biped.JOINT_HIGH.astype(np.float32),
            dtype=np.float32,
        )
        self.render_mode = render_mode
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._vec.seed(0, seed)
        obs = self._vec.reset_all()
        return obs[0, self._index], {}

    def step(self, action):
        r = self._vec.step(np.asarray(action, dtype=np.float64).reshape(1, -1)
                           if np.ndim(action) == 1 else action)
        info = {
            "reward_terms": {k: float(v[0]) for k, v in r.terms.items()},
            "fall": bool(r.fall[0]),
            "unstable": bool(r.unstable[0]),
            "x": float(self._vec._qpos[0, 0]),
        }
        return (
            r.obs[0, self._index], float(r.reward[0]), bool(r.terminated[0]),
            bool(r.truncated[0]), info,
        )

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import SideViewRenderer

        if self._renderer is None:
            self._renderer = SideViewRenderer(self._vec.models[0])
        xpos, xmat = self._vec.geom_frames(0)
        q = self._vec._qpos[0]
        from .terrain import GRID

        return self._renderer.frame(
            xpos, xmat, GRID, self._vec.heights[0], focus=(float(q[0]), float(q[1]) + 0.6)
        )


def register_envs() -> None:
    """Register one versioned id per built-in task (idempotent)."""
    for name, spec in BUILTIN_TASKS.items():
        eid = env_id(spec.terrain)
        if eid not in gym.registry:
            gym.register(id=eid, entry_point=BipedEnv, kwargs={"task": name})
