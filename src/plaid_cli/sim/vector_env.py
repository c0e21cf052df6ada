"""The batched env as a Gymnasium ``VectorEnv``: ``gym.make_vec`` over ``VecBiped``.

    import gymnasium as gym, plaid_cli.sim  # registers the ids
    envs = gym.make_vec("plaid/Biped2D-Flat-v0", num_envs=16,
                        vectorization_mode="vector_entry_point", features=("character",))

N bipeds stepped together on MuJoCo's thread pool (``vec.py``), where Gymnasium's own
``"sync"`` mode steps N single envs one after another. It takes the single env's keyword
arguments (``task``, ``terrain_params``, ``reward``, ``features``, ``action_mode``,
``residual_scale``) and ``max_episode_steps`` (``gym.make_vec`` passes the spec's 256;
``-1`` or None: no limit), and gives the same episodes as
``gym.make_vec(id, num_envs=N, vectorization_mode="sync",
vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})`` seeded alike:
the same observations, rewards, terminations, truncations and infos, step for step
(``tests/test_vector_env.py`` checks it with Gymnasium's ``check_environments_match``).

Autoreset: ``AutoresetMode.SAME_STEP`` (``metadata["autoreset_mode"]``). A step that ends
an env's episode resets it at once: the step returns the new episode's first observation
for it, with the last observation of the finished one in ``infos["final_obs"]`` (an object
array, None for the other envs) and its info in ``infos["final_info"]`` (masked by
``infos["_final_info"]``), as Gymnasium's sync vector env does in that mode; the
top-level info entries (``reward_terms``, ``fall``, ``unstable``, ``x``) are those of the
envs whose episode goes on, masked by ``infos["_<key>"]``. Partial resets
(``options={"reset_mask": ...}``) and the other autoreset modes are not offered: they
would need ``VecBiped`` to reset some of its envs from outside, which it does not expose.

Seeds: ``reset(seed=s)`` starts env i's stream at ``s + i`` (a list seeds each env; None
entries keep their stream), as the sync vector env seeds its single envs; an unseeded
``reset()`` continues the streams (env i's from ``i`` at construction). Where an episode
ends by a simulation blow-up (``unstable``), ``final_info["x"]`` is 0, where the single env
reports the exploded position (``VecBiped`` reports the episode's distance so).

An episode that ends by a fall on its last allowed step is both terminated and truncated,
as Gymnasium's ``TimeLimit`` reports it (``VecBiped`` itself calls it terminated only).
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from ..errors import ConfigError
from . import biped, observations as obs_mod
from .env import (
    check_action_mode, refuse_max_steps, residual_targets, reward_config, single_spaces,
    time_limit,
)
from .rewards import RewardConfig
from .tasks import TaskSpec, get_task
from .vec import StepResult, VecBiped


class PlaidVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` bipeds on one task, batched (see the module docstring).

    Args: those of ``BipedEnv`` (``task``, ``terrain_params``, ``reward``, ``features``,
    ``action_mode``, ``residual_scale``), with ``max_episode_steps`` (default 256) for its
    ``max_steps``, and ``nthread``: MuJoCo's threads (default min(num_envs, CPU count)).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP,
                "render_fps": int(biped.CONTROL_HZ)}

    def __init__(
        self,
        num_envs: int = 1,
        task: str | TaskSpec = "flat",
        terrain_params: dict[str, Any] | None = None,
        reward: str | RewardConfig = "paper",
        features: Sequence[str] = ("character", "terrain"),
        max_episode_steps: int | None = 256,
        action_mode: str = "absolute",
        residual_scale: float = 1.0,
        render_mode: str | None = None,
        nthread: int | None = None,
        **kwargs,
    ):
        refuse_max_steps(kwargs)
        if kwargs:
            raise ConfigError(f"unknown option(s) {sorted(kwargs)} of plaid's batched env; "
                              "it takes task, terrain_params, reward, features, action_mode, "
                              "residual_scale, max_episode_steps and nthread")
        if render_mode is not None:
            raise ConfigError(
                f"render_mode={render_mode!r}: the batched env does not render; make one env "
                "with gym.make(id, render_mode='rgb_array') to draw it")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ConfigError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        check_action_mode(action_mode, residual_scale)
        self.action_mode = action_mode
        self.residual_scale = float(residual_scale)
        self.task = get_task(task, terrain_params)
        self.features = obs_mod.check_groups(features)
        self.index = obs_mod.select_index(self.features)
        self.max_episode_steps = max_episode_steps
        self.vec = VecBiped(num_envs, self.task, reward=reward_config(reward),
                            max_steps=time_limit(max_episode_steps, "max_episode_steps"),
                            autoreset=True, nthread=nthread)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = single_spaces(
            self.features, action_mode)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        #: the full observations (every group, OBS_DIM numbers) the next actions answer
        self.full_obs = self.vec.observe()

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict | None = None):
        """New episodes in every env; infos are empty, as the single env's."""
        if options and "reset_mask" in options:
            raise ConfigError(
                "options['reset_mask']: plaid's batched env resets every env together (its "
                "finished envs reset themselves in step, AutoresetMode.SAME_STEP)")
        if seed is None or isinstance(seed, (int, np.integer)):
            super().reset(seed=None if seed is None else int(seed))
            self.full_obs = self.vec.reset_all(None if seed is None else int(seed))
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ConfigError(f"got {len(seeds)} seeds for {self.num_envs} envs")
            super().reset(seed=None)
            for i, s in enumerate(seeds):
                if s is not None:
                    self.vec.seed(i, int(s))
            self.full_obs = self.vec.reset_all()
        return self.observations(self.full_obs), {}

    def observations(self, full_obs: np.ndarray) -> np.ndarray:
        """The features' entries of full observations, a new array in C order (a column
        selection alone is laid out column-major, and torch's matrix products round
        differently by layout: a network would not act exactly as on the single envs')."""
        return np.ascontiguousarray(full_obs[:, self.index])

    def step_batch(self, actions) -> StepResult:
        """One step of every env, as ``VecBiped`` reports it (full observations, finished
        envs already reset); ``step`` and the SB3 adapter (``plaid_cli.sb3``) read it."""
        if self.action_mode == "residual":
            targets = residual_targets(self.full_obs, actions, self.residual_scale)
        else:
            targets = actions
        r = self.vec.step(targets)
        self.full_obs = r.obs
        return r

    def step(self, actions):
        r = self.step_batch(actions)
        truncated = r.truncated.copy()
        for e in r.episodes:  # a fall on the last step is truncated too, as by TimeLimit
            truncated[e["env"]] |= e["length"] >= self.vec.max_steps
        return (self.observations(r.obs), r.reward.astype(np.float64), r.terminated.copy(),
                truncated, self.step_infos(r))

    def step_infos(self, r: StepResult) -> dict:
        """The infos of a step, in Gymnasium's vector layout (module docstring)."""
        done = r.done
        x = self.vec.root_x  # of the new episode where done: the finished ones' come below
        if done.any():
            for e in r.episodes:
                x[e["env"]] = e["distance"]
        infos: dict[str, Any] = {}
        if not done.all():
            infos.update(_masked(r, x, ~done))
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = r.final_obs[i, self.index]
            infos.update(final_obs=final_obs, _final_obs=done.copy(),
                         final_info=_masked(r, x, done), _final_info=done.copy())
        return infos

    def close_extras(self, **kwargs) -> None:
        self.vec.close()


def _masked(r: StepResult, x: np.ndarray, mask: np.ndarray) -> dict:
    """The single env's info entries of the envs in mask (0 / False elsewhere), each with
    its ``_key`` mask, as Gymnasium's vector envs gather their single envs' infos."""
    terms = {}
    for k, v in r.terms.items():
        terms[k] = np.where(mask, v, 0.0)
        terms[f"_{k}"] = mask.copy()
    out = {"reward_terms": terms, "_reward_terms": mask.copy()}
    for k, v in (("fall", r.fall), ("unstable", r.unstable), ("x", x)):
        out[k] = np.where(mask, v, np.zeros_like(v))
        out[f"_{k}"] = mask.copy()
    return out
