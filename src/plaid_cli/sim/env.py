"""The Gymnasium env: one biped on one task, registered as ``plaid/Biped2D-<Terrain>-v0``.

It is ``VecBiped`` with one simulation and no auto-reset, so it has exactly the batched
env's semantics (see ``vec.py``). Any Gymnasium-compatible library can train on it:

    import gymnasium as gym, plaid_cli.sim  # registers the ids
    env = gym.make("plaid/Biped2D-Gaps-v0", features=("character", "terrain"))

The time limit is Gymnasium's: every registered spec has ``max_episode_steps=256`` (the
training episodes, 8.5 s), so ``gym.make`` wraps the env in ``TimeLimit(256)``, and
``gym.make(id, max_episode_steps=N)`` changes it (``-1``: none). The env made by
``gym.make`` has no limit of its own (nothing truncates twice); ``BipedEnv``'s own
``max_steps`` is for building it directly, and ``gym.make(id, max_steps=N)`` is refused
with a message naming ``max_episode_steps`` (the env cannot see the TimeLimit put around
it, so it could not tell whether the two agree). An episode is also truncated, at any
limit, 5 m before the end of the terrain (150 m). ``gym.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point")`` gives the batched env (``vector_env.py``).

Two action modes:

- ``action_mode="absolute"`` (default): the action is one PD target angle (rad) per joint,
  in ``[JOINT_LOW, JOINT_HIGH]``.
- ``action_mode="residual"``: the action ``a`` (one number per joint, space [-1, 1]) is an
  offset from the reference clip's pose at the current phase, in units of each joint's
  half range: the PD target is ``mid + half * (prior(phase) + residual_scale * a)``,
  clipped to the joint limits, where ``prior`` is the clip's pose in the same normalised
  units (``sim.actions``). It is plaid's own ``action_prior: reference``: with
  ``residual_scale = 1`` a residual action is exactly what the actor network of an
  ``ActorCritic`` adds to that prior, and the PD targets are the same bit for bit. A zero
  action tracks the clip (which alone falls within about a second: the learner supplies
  the balance). Actions outside [-1, 1] are not refused; their targets are clipped to the
  joint limits, as in absolute mode.
"""

from __future__ import annotations

import numbers
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

from ..errors import ConfigError, SimulationError
from . import actions, biped, observations as obs_mod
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
        max_steps: the env's own time limit in control steps (30 per second); default
            None: none (``gym.make`` adds Gymnasium's ``TimeLimit`` of the spec's 256 steps;
            see the module docstring). Pass 256 for the training limit without ``gym.make``.
        render_mode: "rgb_array" for ``render()`` frames (a headless 2D side view).
        action_mode: "absolute" (PD target angles, rad) or "residual" (normalised offsets
            from the reference pose at the current phase; see the module docstring).
        residual_scale: residual mode: half ranges per unit of action (default 1, plaid's
            own policy units; smaller values give finer control and less reach).
    """

    ACTION_MODES = ("absolute", "residual")

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(biped.CONTROL_HZ)}

    def __init__(
        self,
        task: str | TaskSpec = "flat",
        terrain_params: dict[str, Any] | None = None,
        reward: str | RewardConfig = "paper",
        features: Sequence[str] = ("character", "terrain"),
        max_steps: int | None = None,
        render_mode: str | None = None,
        action_mode: str = "absolute",
        residual_scale: float = 1.0,
    ):
        check_action_mode(action_mode, residual_scale)
        self.action_mode = action_mode
        self.residual_scale = float(residual_scale)
        spec = get_task(task, terrain_params)
        cfg = reward_config(reward)
        self._vec = VecBiped(1, spec, reward=cfg, max_steps=time_limit(max_steps, "max_steps"),
                             autoreset=False)
        self.task = spec
        self.features = obs_mod.check_groups(features)
        self._index = obs_mod.select_index(self.features)
        self.observation_space, self.action_space = single_spaces(self.features, action_mode)
        self.render_mode = render_mode
        self._renderer = None
        #: the full observation (every group) the next action answers; residual targets
        #: read its phase, as a policy with the reference prior does
        self._obs = self._vec.observe()[0]

    @property
    def full_obs(self) -> np.ndarray:
        """The full observation (every feature group, ``OBS_DIM`` numbers) the next action
        answers; ``reset``/``step`` return its ``features`` entries only."""
        return self._obs.copy()

    @property
    def targets(self) -> np.ndarray:
        """The PD targets (rad, one per joint) the last action applied, clipped to the
        joint limits."""
        return self._vec.targets[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._vec.seed(0, seed)
        obs = self._vec.reset_all()
        self._obs = obs[0]
        return obs[0, self._index], {}

    def step(self, action):
        if self.action_mode == "residual":
            targets = residual_targets(self._obs[None], action, self.residual_scale, single=True)
        else:
            targets = (np.asarray(action, dtype=np.float64).reshape(1, -1)
                       if np.ndim(action) == 1 else action)
        r = self._vec.step(targets)
        self._obs = r.obs[0]
        info = {
            "reward_terms": {k: float(v[0]) for k, v in r.terms.items()},
            "fall": bool(r.fall[0]),
            "unstable": bool(r.unstable[0]),
            "x": float(self._vec.root_x[0]),
        }  # the batched env's infos carry the same keys (vector_env.step_infos)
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
        from .terrain import GRID

        focus = (float(self._vec.root_x[0]), float(self._vec.root_z[0]) + 0.6)
        return self._renderer.frame(xpos, xmat, GRID, self._vec.heights[0], focus=focus)


#: the registered specs' ``max_episode_steps``: the training episodes (256 actions, 8.5 s)
MAX_EPISODE_STEPS = 256
#: "no time limit" for ``VecBiped``, which takes a number: more steps than any run takes
NO_TIME_LIMIT = 2**62


def time_limit(steps, name: str) -> int:
    """A time limit in control steps as ``VecBiped`` takes it: a positive integer, or
    ``None`` (or ``-1``, ``gym.make``'s word for it) for none."""
    if steps is None or (isinstance(steps, numbers.Integral) and steps == -1):
        return NO_TIME_LIMIT
    if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 1:
        raise ConfigError(f"{name} must be a positive whole number of control steps (30 per "
                          f"second), or None for no limit; got {steps!r}")
    return int(steps)


def check_action_mode(action_mode: str, residual_scale) -> None:
    """The action mode and residual scale, as ``BipedEnv`` and the batched env take them."""
    if action_mode not in BipedEnv.ACTION_MODES:
        raise ConfigError(
            f"action_mode must be 'absolute' (PD target angles) or 'residual' (offsets "
            f"from the reference pose), got {action_mode!r}"
        )
    if not (isinstance(residual_scale, numbers.Real) and not isinstance(residual_scale, bool)
            and 0 < residual_scale < np.inf):
        raise ConfigError(
            f"residual_scale must be a positive number of joint half ranges per unit of "
            f"action, got {residual_scale!r}"
        )
    if action_mode == "absolute" and residual_scale != 1.0:
        raise ConfigError(
            "residual_scale applies to action_mode='residual' only; "
            "pass action_mode='residual' with it"
        )


def reward_config(reward: str | RewardConfig) -> RewardConfig:
    return reward if isinstance(reward, RewardConfig) else make_reward_config(reward)


def single_spaces(features: tuple[str, ...], action_mode: str):
    """One env's observation space (the features' entries, within their bounds) and action
    space (PD targets within the joint limits, or residuals in [-1, 1])."""
    index = obs_mod.select_index(features)
    observation_space = gym.spaces.Box(
        obs_mod.LOW[index].astype(np.float32), obs_mod.HIGH[index].astype(np.float32),
        dtype=np.float32,
    )
    if action_mode == "residual":
        action_space = gym.spaces.Box(-1.0, 1.0, (len(biped.JOINTS),), np.float32)
    else:
        action_space = gym.spaces.Box(
            biped.JOINT_LOW.astype(np.float32), biped.JOINT_HIGH.astype(np.float32),
            dtype=np.float32,
        )
    return observation_space, action_space


def residual_targets(full_obs: np.ndarray, action, scale: float, single: bool = False):
    """PD targets (n, 11) for residual actions at full observations (n, OBS_DIM): a clear
    error for a wrong shape (``single``: one env's ``(11,)`` is accepted too) or NaN."""
    a = np.asarray(action, dtype=np.float64)
    n, j = len(full_obs), len(biped.JOINTS)
    if a.shape != (n, j) and not (single and a.shape == (j,)):
        want = f"({j},)" if single else f"({n}, {j})"
        raise SimulationError(
            f"action has shape {a.shape}; expected {want}: one offset per joint "
            f"{list(biped.JOINTS)} from the reference pose, in half ranges (residual mode)"
        )
    if not np.isfinite(a).all():
        raise SimulationError(f"action contains NaN or inf: {a.reshape(-1).tolist()[:22]}")
    return actions.residual_targets(full_obs, a.reshape(n, j), scale)


def make_registered(**kwargs) -> BipedEnv:
    """The registered ids' entry point: ``BipedEnv`` with no time limit of its own (the
    spec's ``TimeLimit`` is the one), refusing ``max_steps``."""
    refuse_max_steps(kwargs)
    return BipedEnv(**kwargs)


make_registered.metadata = BipedEnv.metadata  # gym.make reads the render modes here


def refuse_max_steps(kwargs: dict) -> None:
    if "max_steps" in kwargs:
        raise ConfigError(
            f"max_steps={kwargs['max_steps']!r} is not an option of the registered plaid "
            "envs: their time limit is Gymnasium's, the spec's max_episode_steps "
            f"({MAX_EPISODE_STEPS} control steps). Pass gym.make(id, max_episode_steps=N) "
            "(or gym.make_vec(id, ..., max_episode_steps=N)); -1 means no limit."
        )


def register_envs() -> None:
    """Register one versioned id per built-in task (idempotent): the single env, Gymnasium's
    ``TimeLimit`` of 256 steps, and the batched env for ``gym.make_vec``."""
    for name, spec in BUILTIN_TASKS.items():
        eid = env_id(spec.terrain)
        if eid not in gym.registry:
            gym.register(id=eid, entry_point=f"{__name__}:make_registered",
                         kwargs={"task": name}, max_episode_steps=MAX_EPISODE_STEPS,
                         vector_entry_point="plaid_cli.sim.vector_env:PlaidVectorEnv")
