"""Stable-Baselines3 on plaid's batched env: ``PlaidVecEnv``, an SB3 ``VecEnv`` over
``VecBiped`` (through ``sim.vector_env.PlaidVectorEnv``).

    from stable_baselines3 import PPO
    from plaid_cli.sb3 import PlaidVecEnv

    venv = PlaidVecEnv(16, "flat", features=("character",), action_mode="residual")
    PPO("MlpPolicy", venv, seed=0).learn(100_000).save("walker.zip")
    # plaid eval --sb3 walker.zip  (scores it with plaid's evaluation)

SB3's ``make_vec_env`` steps N single envs one after another in a ``DummyVecEnv`` (or in N
processes, ``SubprocVecEnv``); this steps the N bipeds together on MuJoCo's thread pool.
It takes the single env's keyword arguments and ``max_episode_steps`` (default 256, the
registered specs' limit), and gives SB3 what ``make_vec_env`` over the single env gives
it, seeded alike: the same observations, float32 rewards, dones, ``terminal_observation``
and ``TimeLimit.truncated`` infos, and Monitor's ``episode`` info (``r``, ``l``, ``t``) at
each episode's end, so PPO trained on either learns the same weights
(``tests/test_sb3.py``). Env i's stream starts at ``seed + i`` (SB3's ``VecEnv.seed``).

This module imports Stable-Baselines3 (and so torch); nothing else in plaid imports it,
and the simulator (``sim/``) stays free of both.
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .sim.tasks import TaskSpec
from .sim.vector_env import PlaidVectorEnv


class PlaidVecEnv(VecEnv):
    """``num_envs`` bipeds on one task, batched, as an SB3 ``VecEnv``.

    Args: ``num_envs``, ``task`` and the keyword arguments of ``PlaidVectorEnv``
    (``features``, ``action_mode``, ``residual_scale``, ``reward``, ``terrain_params``,
    ``max_episode_steps``, ``nthread``).

    The N envs are one batched simulation, so ``get_attr``, ``set_attr`` and ``env_method``
    act on that one batched env (``PlaidVectorEnv``) and repeat its answer per index;
    ``env_is_wrapped(Monitor)`` is True (its ``episode`` info is reported), any other
    wrapper False.
    """

    def __init__(self, num_envs: int = 1, task: str | TaskSpec = "flat", **kwargs: Any):
        self.venv = PlaidVectorEnv(num_envs, task, **kwargs)
        super().__init__(num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._t0 = time.time()

    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.venv.reset(seed=seeds)  # C order (vector_env.PlaidVectorEnv.reset)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        r = self.venv.step_batch(self._actions)
        index = self.venv.index
        infos: list[dict[str, Any]] = [
            {"TimeLimit.truncated": bool(tr)} for tr in r.truncated.tolist()]
        for e in r.episodes:
            i = e["env"]
            infos[i]["terminal_observation"] = r.final_obs[i, index]
            infos[i]["episode"] = {"r": round(e["return"], 6), "l": e["length"],
                                   "t": round(time.time() - self._t0, 6)}
        # C order, as DummyVecEnv's buffers (PlaidVectorEnv.observations says why)
        return self.venv.observations(r.obs), r.reward.astype(np.float32), r.done, infos

    def close(self) -> None:
        self.venv.close()

    def _count(self, indices: VecEnvIndices) -> int:
        return len(list(self._get_indices(indices)))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * self._count(indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if self._count(indices) != self.num_envs:
            raise ValueError(f"set_attr({attr_name!r}): the {self.num_envs} envs are one "
                             "batched simulation; set an attribute of all of them or none")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None,
                   **method_kwargs) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * self._count(indices)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [wrapper_class is Monitor] * self._count(indices)

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs
